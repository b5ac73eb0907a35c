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
    Wall,
    /// A static car parked in slot `slot`.
    ParkedCar { slot: u8 },
    /// The other driven vehicle.
    Vehicle(Agent),
}

/// One static box of the world.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StaticObstacle {
    pub kind: ObstacleKind,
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
}

impl World {
    /// Builds the world from the lot and the parked cars `(slot, footprint)`.
    pub fn new(lot: Lot, parked: &[(u8, Obb)]) -> Self {
        let mut obstacles: Vec<StaticObstacle> = lot
            .walls()
            .iter()
            .map(|&obb| StaticObstacle { kind: ObstacleKind::Wall, obb })
            .collect();
        obstacles.extend(
            parked.iter().map(|&(slot, obb)| StaticObstacle { kind: ObstacleKind::ParkedCar { slot }, obb }),
        );
        let (min, max) = lot.bounds();
        let origin = [min[0] - CELL_M, min[1] - CELL_M];
        let dims = [
            ((max[0] - origin[0]) / CELL_M).ceil() as usize + 2,
            ((max[1] - origin[1]) / CELL_M).ceil() as usize + 2,
        ];
        let mut cells = vec![Vec::new(); dims[0] * dims[1]];
        let mut w = Self { lot, obstacles: Vec::new(), origin, dims, cells: Vec::new() };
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

    /// The first static obstacle the box touches, if any (walls before cars).
    pub fn first_collision(&self, footprint: &Obb) -> Option<StaticObstacle> {
        let (a, b) = footprint.aabb();
        let mut best: Option<usize> = None;
        self.for_each_candidate(a, b, |i| {
            if best.is_none_or(|j| i < j) && footprint.intersects(&self.obstacles[i].obb) {
                best = Some(i);
            }
            true
        });
        best.map(|i| self.obstacles[i])
    }

    /// Whether the box touches any static obstacle.
    pub fn collides(&self, footprint: &Obb) -> bool {
        let (a, b) = footprint.aabb();
        let mut hit = false;
        self.for_each_candidate(a, b, |i| {
            hit = footprint.intersects(&self.obstacles[i].obb);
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
        assert_eq!(
            world.first_collision(&onto_car).map(|o| o.kind),
            Some(ObstacleKind::ParkedCar { slot: 14 })
        );
        assert!(world.collides(&onto_car));
    }
}
