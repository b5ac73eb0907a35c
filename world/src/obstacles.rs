//! Static world: the lot's walls plus the parked cars of one scenario, with a uniform
//! grid for culling so that a footprint or a ray only meets the few boxes near it.

use crate::geometry::Obb;
use crate::lot::Lot;
use serde::{Deserialize, Serialize};

/// The two driven cars.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Agent {
    /// The ego vehicle (EV), the one that learns.
    Ego,
    /// The other vehicle (OV), driven by an expert.
    Ov,
}

/// What a collision was with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ObstacleKind {
    /// A wall or curb of the lot.
    Wall,
    /// A static car parked in slot `slot`.
    ParkedCar {
        /// The slot, 1-based.
        slot: u8,
    },
    /// The other driven vehicle.
    Vehicle(Agent),
}

/// One static box of the world.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StaticObstacle {
    /// What it is.
    pub kind: ObstacleKind,
    /// Its box.
    pub obb: Obb,
}

/// Grid cell size for culling, metres.
const CELL_M: f64 = 4.0;

/// The lot with its parked cars.
#[derive(Clone, Debug)]
pub struct World {
    lot: Lot,
    obstacles: Vec<StaticObstacle>,
    origin: [f64; 2],
    dims: [usize; 2],
    /// Obstacle indices per cell, row-major.
    cells: Vec<Vec<u32>>,
    /// Cached axis-aligned bounds `(min, max)` of each obstacle, same order.
    aabbs: Vec<([f64; 2], [f64; 2])>,
}

impl World {
    /// Builds the world from the lot and the parked cars `(slot, footprint)`.
    pub fn new(lot: Lot, parked: &[(u8, Obb)]) -> Self {
        let mut obstacles: Vec<StaticObstacle> =
            lot.walls().iter().map(|&obb| StaticObstacle { kind: ObstacleKind::Wall, obb }).collect();
        obstacles
            .extend(parked.iter().map(|&(slot, obb)| StaticObstacle { kind: ObstacleKind::ParkedCar { slot }, obb }));
        let (min, max) = lot.bounds();
        let origin = [min[0] - CELL_M, min[1] - CELL_M];
        let dims =
            [((max[0] - origin[0]) / CELL_M).ceil() as usize + 2, ((max[1] - origin[1]) / CELL_M).ceil() as usize + 2];
        let mut cells = vec![Vec::new(); dims[0] * dims[1]];
        let aabbs = obstacles.iter().map(|o| o.obb.aabb()).collect();
        let mut w = Self { lot, obstacles: Vec::new(), origin, dims, cells: Vec::new(), aabbs };
        for (i, o) in obstacles.iter().enumerate() {
            let (a, b) = o.obb.aabb();
            let (c0, c1) = w.cell_range(a, b);
            for cy in c0[1]..=c1[1] {
                for cx in c0[0]..=c1[0] {
                    cells[cy * dims[0] + cx].push(i as u32);
                }
            }
        }
        w.obstacles = obstacles;
        w.cells = cells;
        w
    }

    /// The lot this world was built on.
    pub fn lot(&self) -> &Lot {
        &self.lot
    }

    /// Walls first, then parked cars.
    pub fn obstacles(&self) -> &[StaticObstacle] {
        &self.obstacles
    }

    /// Inclusive cell index range covering an AABB (clamped to the grid).
    fn cell_range(&self, min: [f64; 2], max: [f64; 2]) -> ([usize; 2], [usize; 2]) {
        let f = |v: f64, o: f64, n: usize| (((v - o) / CELL_M).floor().max(0.0) as usize).min(n - 1);
        (
            [f(min[0], self.origin[0], self.dims[0]), f(min[1], self.origin[1], self.dims[1])],
            [f(max[0], self.origin[0], self.dims[0]), f(max[1], self.origin[1], self.dims[1])],
        )
    }

    /// Calls `f` on the index of every obstacle whose cells touch the AABB (may repeat).
    pub fn for_each_candidate(&self, min: [f64; 2], max: [f64; 2], mut f: impl FnMut(usize) -> bool) {
        let (c0, c1) = self.cell_range(min, max);
        for cy in c0[1]..=c1[1] {
            for cx in c0[0]..=c1[0] {
                for &i in &self.cells[cy * self.dims[0] + cx] {
                    if !f(i as usize) {
                        return;
                    }
                }
            }
        }
    }

    /// Cached axis-aligned bounds `(min, max)` of obstacle `i` (as [`Obb::aabb`]).
    pub fn obstacle_aabb(&self, i: usize) -> ([f64; 2], [f64; 2]) {
        self.aabbs[i]
    }

    /// Exact test of `footprint` (with AABB `(a, b)`) against obstacle `i`.
    fn touches(&self, i: usize, footprint: &Obb, a: [f64; 2], b: [f64; 2]) -> bool {
        let (c, d) = self.aabbs[i];
        !(a[0] > d[0] || c[0] > b[0] || a[1] > d[1] || c[1] > b[1])
            && footprint.intersects_narrow(&self.obstacles[i].obb)
    }

    /// The first static obstacle the box touches, if any (walls before cars).
    pub fn first_collision(&self, footprint: &Obb) -> Option<StaticObstacle> {
        let (a, b) = footprint.aabb();
        let mut best: Option<usize> = None;
        self.for_each_candidate(a, b, |i| {
            if best.is_none_or(|j| i < j) && self.touches(i, footprint, a, b) {
                best = Some(i);
            }
            true
        });
        best.map(|i| self.obstacles[i])
    }

    /// Collects into `out` (cleared first) the indices of the obstacles whose bounds
    /// overlap the AABB `(min, max)`, each once, ascending (walls first). A broad phase
    /// for several tests in one region: see [`World::first_collision_among`].
    pub fn candidates_into(&self, min: [f64; 2], max: [f64; 2], out: &mut Vec<u32>) {
        out.clear();
        self.for_each_candidate(min, max, |i| {
            let (c, d) = self.aabbs[i];
            if !(min[0] > d[0] || c[0] > max[0] || min[1] > d[1] || c[1] > max[1]) {
                out.push(i as u32);
            }
            true
        });
        out.sort_unstable();
        out.dedup();
    }

    /// [`World::first_collision`] restricted to `candidates` (ascending indices from
    /// [`World::candidates_into`] over a region that contains the footprint's AABB):
    /// the same answer, without the grid walk.
    pub fn first_collision_among(&self, footprint: &Obb, candidates: &[u32]) -> Option<StaticObstacle> {
        if candidates.is_empty() {
            return None;
        }
        let (a, b) = footprint.aabb();
        candidates.iter().map(|&i| i as usize).find(|&i| self.touches(i, footprint, a, b)).map(|i| self.obstacles[i])
    }

    /// Whether the box touches any static obstacle.
    pub fn collides(&self, footprint: &Obb) -> bool {
        let (a, b) = footprint.aabb();
        let mut hit = false;
        self.for_each_candidate(a, b, |i| {
            hit = self.touches(i, footprint, a, b);
            !hit
        });
        hit
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{LotConfig, Pose2, VehicleParams};

    #[test]
    fn parked_car_in_empty_slot_is_free_and_wall_is_hit() {
        let lot = Lot::new(LotConfig::default()).expect("lot");
        let p = VehicleParams::default();
        let s15 = *lot.slot(15).expect("S15");
        let s14 = *lot.slot(14).expect("S14");
        let parked = [(14, p.footprint(&p.rear_axle_from_center(&s14.center)))];
        let world = World::new(lot, &parked);
        let fp = p.footprint(&p.rear_axle_from_center(&s15.center));
        assert!(world.first_collision(&fp).is_none());
        let into_wall = Obb::new(Pose2::new(s15.center.x_m, 9.0, 0.0), 1.0, 0.2);
        assert_eq!(world.first_collision(&into_wall).map(|o| o.kind), Some(ObstacleKind::Wall));
        let onto_car = Obb::new(s14.center, 0.5, 0.5);
        assert_eq!(world.first_collision(&onto_car).map(|o| o.kind), Some(ObstacleKind::ParkedCar { slot: 14 }));
        assert!(world.collides(&onto_car));
    }
}
