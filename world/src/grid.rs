//! The discrete action grid (paper §III): `N1 x N2 x N3` equally spaced values per
//! dimension over `[-1, 1]`, default `11 x 11 x 2 = 242` actions.
//!
//! Index layout: `index = (i1 * N2 + i2) * N3 + i3`. Projection of a continuous action
//! onto the grid is per-dimension rounding, which for a Cartesian grid is the exact
//! Euclidean nearest neighbour (paper eq. 3).

use crate::vehicle::Action;
use crate::SimError;
use serde::{Deserialize, Serialize};

/// The grid's shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionGrid {
    /// Atoms per dimension: acceleration, steering, gear.
    pub n: [u16; 3],
}

impl Default for ActionGrid {
    fn default() -> Self {
        Self { n: [11, 11, 2] }
    }
}

impl ActionGrid {
    /// A grid with `n[i] >= 2` atoms per dimension.
    pub fn new(n: [u16; 3]) -> Result<Self, SimError> {
        if n.iter().any(|&k| k < 2) {
            return Err(SimError::Config(format!("action grid needs >= 2 atoms per dimension, got {n:?}")));
        }
        if n.iter().map(|&k| u32::from(k)).product::<u32>() > u32::from(u16::MAX) {
            return Err(SimError::Config(format!("action grid {n:?} has more than 65535 actions")));
        }
        Ok(Self { n })
    }

    /// Number of actions.
    pub fn len(&self) -> usize {
        self.n.iter().map(|&k| usize::from(k)).product()
    }

    /// Always false: a grid has at least 2 x 2 x 2 actions.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Value of atom `j` of dimension `d`: `2 j / (N_d - 1) - 1`.
    pub fn atom(&self, d: usize, j: u16) -> f64 {
        2.0 * f64::from(j) / f64::from(self.n[d] - 1) - 1.0
    }

    /// Nearest atom index of `v` in dimension `d` (values outside `[-1, 1]` clamp; NaN -> 0.0).
    pub fn nearest_atom(&self, d: usize, v: f64) -> u16 {
        let v = if v.is_nan() { 0.0 } else { v.clamp(-1.0, 1.0) };
        let k = f64::from(self.n[d] - 1);
        ((v + 1.0) * 0.5 * k).round() as u16
    }

    /// The action of grid index `index`; `None` past the end.
    pub fn action(&self, index: u16) -> Option<Action> {
        if usize::from(index) >= self.len() {
            return None;
        }
        let i3 = index % self.n[2];
        let i2 = (index / self.n[2]) % self.n[1];
        let i1 = index / (self.n[2] * self.n[1]);
        Some(Action::new(self.atom(0, i1), self.atom(1, i2), self.atom(2, i3)))
    }

    /// Index of the atoms `(i1, i2, i3)`.
    pub fn index_of(&self, i: [u16; 3]) -> u16 {
        (i[0] * self.n[1] + i[1]) * self.n[2] + i[2]
    }

    /// Projects a continuous action onto the grid: `(index, grid action)`.
    pub fn project(&self, a: Action) -> (u16, Action) {
        let arr = a.to_array();
        let idx = self.index_of([
            self.nearest_atom(0, arr[0]),
            self.nearest_atom(1, arr[1]),
            self.nearest_atom(2, arr[2]),
        ]);
        let act = self.action(idx).unwrap_or_default();
        (idx, act)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn default_grid_has_242_actions_with_exact_ends() {
        let g = ActionGrid::default();
        assert_eq!(g.len(), 242);
        assert_eq!(g.action(0), Some(Action::new(-1.0, -1.0, -1.0)));
        assert_eq!(g.action(241), Some(Action::new(1.0, 1.0, 1.0)));
        assert_eq!(g.action(242), None);
        for i in 0..242u16 {
            let a = g.action(i).expect("in range");
            assert_eq!(g.project(a).0, i);
        }
    }

    proptest! {
        #[test]
        fn projection_is_exact_nearest_neighbour(a in -1.5f64..1.5, b in -1.5f64..1.5, c in -1.5f64..1.5) {
            let g = ActionGrid::default();
            let q = Action::new(a, b, c).clamped();
            let (_, p) = g.project(q);
            let d = |x: Action| {
                let (u, v) = (x.to_array(), q.to_array());
                (0..3).map(|k| (u[k] - v[k]).powi(2)).sum::<f64>()
            };
            let best = (0..242u16).map(|i| d(g.action(i).expect("in range"))).fold(f64::INFINITY, f64::min);
            prop_assert!(d(p) <= best + 1e-12);
        }
    }
}
