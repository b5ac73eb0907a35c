//! The discrete action grid (paper §III): `N1 x N2 x N3` equally spaced values per
//! dimension over `[-1, 1]`, default `11 x 11 x 2 = 242` actions.
//!
//! Index layout: `index = (i1 * N2 + i2) * N3 + i3`. Projection of a continuous action
//! onto the grid is per-dimension rounding, which for a Cartesian grid is the exact
//! Euclidean nearest neighbour (paper eq. 3).

use crate::SimError;
use crate::vehicle::Action;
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

    /// The atoms `(i1, i2, i3)` of grid index `index` (the inverse of
    /// [`Self::index_of`]); `None` past the end.
    pub fn atoms(&self, index: u16) -> Option<[u16; 3]> {
        if usize::from(index) >= self.len() {
            return None;
        }
        Some([index / (self.n[2] * self.n[1]), (index / self.n[2]) % self.n[1], index % self.n[2]])
    }

    /// The action of grid index `index`; `None` past the end.
    pub fn action(&self, index: u16) -> Option<Action> {
        let [i1, i2, i3] = self.atoms(index)?;
        Some(Action::new(self.atom(0, i1), self.atom(1, i2), self.atom(2, i3)))
    }

    /// Index of the atoms `(i1, i2, i3)`.
    pub fn index_of(&self, i: [u16; 3]) -> u16 {
        (i[0] * self.n[1] + i[1]) * self.n[2] + i[2]
    }

    /// Projects a continuous action onto the grid: `(index, grid action)`.
    pub fn project(&self, a: Action) -> (u16, Action) {
        let arr = a.to_array();
        let idx =
            self.index_of([self.nearest_atom(0, arr[0]), self.nearest_atom(1, arr[1]), self.nearest_atom(2, arr[2])]);
        let act = self.action(idx).unwrap_or_default();
        (idx, act)
    }
}

/// How a continuous action becomes the executed grid action (every executed action is
/// a grid action either way).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Executor {
    /// The nearest grid action, tick by tick (the paper's `Pi`, eq. 3).
    #[default]
    Nearest,
    /// Error diffusion (first-order sigma-delta) on acceleration and steering: each tick
    /// adds the previous tick's rounding error (at most half an atom) before rounding,
    /// so that the executed atoms average to the continuous actions; the gear is the
    /// nearest. A continuous steering of 0.05 (a quarter of an atom) is executed as one
    /// tick of 0.2 in four, not as 0 every tick.
    ErrorDiffusion,
}

/// An [`Executor`] with its state (the carried rounding error): one per car and episode.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Quantizer {
    executor: Executor,
    carry: [f64; 2],
}

impl Quantizer {
    /// A quantizer with nothing carried.
    pub fn new(executor: Executor) -> Self {
        Self { executor, carry: [0.0; 2] }
    }

    /// Its executor.
    pub fn executor(&self) -> Executor {
        self.executor
    }

    /// Forgets the carried error (at an episode's start).
    pub fn reset(&mut self) {
        self.carry = [0.0; 2];
    }

    /// The executed grid action of the continuous action `a` (clamped to `[-1, 1]`):
    /// `(index, grid action)`.
    pub fn project(&mut self, grid: &ActionGrid, a: Action) -> (u16, Action) {
        let a = a.clamped();
        match self.executor {
            Executor::Nearest => grid.project(a),
            Executor::ErrorDiffusion => {
                let arr = a.to_array();
                let mut atoms = [0u16; 3];
                for d in 0..2 {
                    let half = 1.0 / f64::from(grid.n[d] - 1);
                    let u = arr[d] + self.carry[d];
                    atoms[d] = grid.nearest_atom(d, u);
                    self.carry[d] = (u - grid.atom(d, atoms[d])).clamp(-half, half);
                }
                atoms[2] = grid.nearest_atom(2, arr[2]);
                let idx = grid.index_of(atoms);
                (idx, grid.action(idx).unwrap_or_default())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn error_diffusion_averages_to_the_continuous_action_on_the_grid() {
        let g = ActionGrid::default();
        let mut q = Quantizer::new(Executor::ErrorDiffusion);
        let mut nearest = Quantizer::new(Executor::Nearest);
        let a = Action::new(0.05, -0.33, 0.7);
        let (mut sum_a, mut sum_s) = (0.0, 0.0);
        for _ in 0..400 {
            let (i, x) = q.project(&g, a);
            assert_eq!(g.action(i), Some(x), "on the grid");
            assert_eq!(x.gear, 1.0);
            sum_a += x.accel;
            sum_s += x.steer;
            assert_eq!(nearest.project(&g, a).1, Action::new(0.0, -0.4, 1.0));
        }
        assert!((sum_a / 400.0 - 0.05).abs() < 1e-3, "accel mean {}", sum_a / 400.0);
        assert!((sum_s / 400.0 + 0.33).abs() < 1e-3, "steer mean {}", sum_s / 400.0);
        // At the grid's ends the carry stays bounded: back inside at once.
        let mut q = Quantizer::new(Executor::ErrorDiffusion);
        for _ in 0..50 {
            q.project(&g, Action::new(1.0, -1.0, -1.0));
        }
        assert_eq!(q.project(&g, Action::new(0.0, 0.0, 1.0)).1, Action::new(0.0, 0.0, 1.0));
        q.reset();
        assert_eq!(q, Quantizer::new(Executor::ErrorDiffusion));
    }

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
            assert_eq!(g.index_of(g.atoms(i).expect("in range")), i, "atoms invert index_of");
        }
        assert_eq!((g.atoms(241), g.atoms(242)), (Some([10, 10, 1]), None));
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
