//! The action grid on tensors: projection `Pi` of continuous actions onto the
//! `N1 x N2 x N3` grid (per-dimension rounding, the exact Euclidean nearest neighbour of
//! a Cartesian grid), the same as [`seg_world::ActionGrid::project`].

use seg_world::ActionGrid;
use tch::{Device, Kind, Tensor};

/// [`ActionGrid`] on tensors.
#[derive(Debug)]
pub struct GridProjector {
    grid: ActionGrid,
    /// `N_d - 1` per dimension.
    steps: [f64; 3],
    /// Every grid action, `[len, 3]`, row `i` = action of index `i`.
    table: Tensor,
}

impl GridProjector {
    /// The grid's tensors on `device`.
    pub fn new(grid: ActionGrid, device: Device) -> Self {
        let steps = grid.n.map(|k| f64::from(k - 1));
        let rows: Vec<f32> = (0..grid.len() as u16)
            .flat_map(|i| grid.action(i).map(seg_world::Action::to_array).unwrap_or_default().map(|v| v as f32))
            .collect();
        let table = Tensor::from_slice(&rows).view([grid.len() as i64, 3]).to_device(device);
        Self { grid, steps, table }
    }

    /// The grid.
    pub fn grid(&self) -> ActionGrid {
        self.grid
    }

    /// Number of grid actions.
    pub fn len(&self) -> i64 {
        self.grid.len() as i64
    }

    /// Always false (a grid has at least 8 actions).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Every grid action, `[len, 3]`, in index order.
    pub fn table(&self) -> &Tensor {
        &self.table
    }

    /// Grid index of each action, `[..., 3]` -> `[...]` (i64). Values outside `[-1, 1]`
    /// clamp, NaN counts as 0, halves round up (as `f64::round` does for the
    /// non-negative scaled value in [`ActionGrid::nearest_atom`]).
    pub fn index(&self, a: &Tensor) -> Tensor {
        let a = a.detach().nan_to_num(0.0, None::<f64>, None::<f64>).clamp(-1.0, 1.0);
        let mut index: Option<Tensor> = None;
        for (d, (&steps, &n)) in self.steps.iter().zip(&self.grid.n).enumerate() {
            let v = a.select(-1, d as i64);
            let j = ((v + 1.0) * (0.5 * steps) + 0.5).floor().clamp(0.0, steps).to_kind(Kind::Int64);
            index = Some(match index {
                None => j,
                Some(i) => i * i64::from(n) + j,
            });
        }
        index.unwrap_or_else(|| Tensor::zeros([0], (Kind::Int64, a.device())))
    }

    /// Grid actions of indices, `[...]` -> `[..., 3]`.
    pub fn action(&self, index: &Tensor) -> Tensor {
        let shape = index.size();
        let flat = self.table.index_select(0, &index.reshape([-1]));
        let mut out = shape;
        out.push(3);
        flat.view(out.as_slice())
    }

    /// `Pi(a)`: `(index [...], grid action [..., 3])`, no gradient.
    pub fn project(&self, a: &Tensor) -> (Tensor, Tensor) {
        let idx = self.index(a);
        let act = self.action(&idx);
        (idx, act)
    }

    /// `count` uniformly random grid actions per row: `[rows, count, 3]` (torch generator).
    pub fn uniform(&self, rows: i64, count: i64) -> Tensor {
        let idx = Tensor::randint(self.len(), [rows, count], (Kind::Int64, self.table.device()));
        self.action(&idx)
    }
}
