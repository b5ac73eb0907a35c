//! The planner's obstacle-aware heuristic: a 2D grid Dijkstra from the goal over the free
//! space of the rear axle (Dolgov et al. 2010, "non-holonomic-without-obstacles" is the
//! Reeds-Shepp length; this is the other half, "holonomic-with-obstacles").
//!
//! A cell is free when the distance from its centre to every obstacle is at least
//! `free_radius_m`. The planner uses `free_radius_m = min(half width, rear overhang) -
//! half cell diagonal`: the rear axle of a collision-free car is at least
//! `min(half width, rear overhang)` from every obstacle (it lies inside the footprint),
//! so every cell that holds a collision-free rear axle is free, every continuous route of
//! the rear axle is a route of the 8-connected grid, and "goal not reached by the
//! Dijkstra" soundly proves that no path exists.

use crate::collision::ClearanceMap;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Distances (metres) from the goal cell to every cell, `f32::INFINITY` where blocked or
/// disconnected from the goal.
#[derive(Clone, Debug)]
pub struct GridHeuristic {
    origin: [f64; 2],
    resolution_m: f64,
    nx: usize,
    ny: usize,
    dist_m: Vec<f32>,
    free: Vec<bool>,
}

impl GridHeuristic {
    /// The free-space grid of a clearance map (free: clearance `>= free_radius_m`) and
    /// the Dijkstra from `goal_xy`. The goal cell is always treated as free (the caller
    /// checks the goal footprint).
    pub fn new(clearance: &ClearanceMap, free_radius_m: f64, goal_xy: [f64; 2]) -> Self {
        let (origin, resolution_m, nx, ny) = clearance.shape();
        let r = free_radius_m.max(0.0);
        let mut free = vec![false; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                free[j * nx + i] = clearance.cell_m(i, j) >= r;
            }
        }
        let mut h = Self { origin, resolution_m, nx, ny, dist_m: vec![f32::INFINITY; nx * ny], free };
        if let Some(goal) = h.cell_index(goal_xy[0], goal_xy[1]) {
            h.free[goal] = true;
            h.dijkstra(goal);
        }
        h
    }

    fn dijkstra(&mut self, goal: usize) {
        let straight = self.resolution_m as f32;
        let diagonal = straight * std::f32::consts::SQRT_2;
        let (nx, ny) = (self.nx as isize, self.ny as isize);
        let mut heap = BinaryHeap::new();
        self.dist_m[goal] = 0.0;
        // Non-negative f32 order like their bit patterns, so the heap key is exact.
        heap.push(Reverse((0.0f32.to_bits(), goal as u32)));
        while let Some(Reverse((bits, c))) = heap.pop() {
            let d = f32::from_bits(bits);
            let c = c as usize;
            if d > self.dist_m[c] {
                continue;
            }
            let (ci, cj) = ((c % self.nx) as isize, (c / self.nx) as isize);
            for (di, dj) in [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1)] {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i >= nx || j >= ny {
                    continue;
                }
                let n = (j * nx + i) as usize;
                if !self.free[n] {
                    continue;
                }
                let nd = d + if di != 0 && dj != 0 { diagonal } else { straight };
                if nd < self.dist_m[n] {
                    self.dist_m[n] = nd;
                    heap.push(Reverse((nd.to_bits(), n as u32)));
                }
            }
        }
    }

    fn cell_index(&self, x: f64, y: f64) -> Option<usize> {
        let fx = (x - self.origin[0]) / self.resolution_m;
        let fy = (y - self.origin[1]) / self.resolution_m;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (i, j) = (fx as usize, fy as usize);
        (i < self.nx && j < self.ny).then_some(j * self.nx + i)
    }

    /// Grid distance (metres) from the goal to the cell holding `(x, y)`; infinite when
    /// that cell is blocked, disconnected from the goal or outside the grid.
    pub fn distance_m(&self, x: f64, y: f64) -> f64 {
        self.cell_index(x, y).map_or(f64::INFINITY, |c| f64::from(self.dist_m[c]))
    }

    /// Whether the cell holding `(x, y)` is free.
    pub fn is_free(&self, x: f64, y: f64) -> bool {
        self.cell_index(x, y).is_some_and(|c| self.free[c])
    }

    /// Grid resolution, metres.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collision::{BoxGeom, point_box_distance};
    use seg_world::{Obb, Pose2};

    fn wall(min: [f64; 2], max: [f64; 2]) -> BoxGeom {
        BoxGeom::from_obb(&Obb::from_aabb(min, max))
    }

    fn grid(walls: &[BoxGeom], goal: [f64; 2]) -> GridHeuristic {
        let map = ClearanceMap::build(walls, ([0.0, 0.0], [10.0, 10.0]), 0.25, 2.0);
        GridHeuristic::new(&map, 0.3, goal)
    }

    #[test]
    fn distances_go_around_a_wall() {
        // A 10 m x 10 m room with a wall from the bottom up to y = 8 at x = 5.
        let walls = [wall([4.9, 0.0], [5.1, 8.0])];
        let h = grid(&walls, [2.0, 2.0]);
        assert!(h.distance_m(2.0, 2.0) < 0.01);
        // Straight across would be 6 m; around the wall's end it is about 2 * hypot(3, 6.5).
        let d = h.distance_m(8.0, 2.0);
        assert!(d > 13.5 && d < 15.5, "{d}");
        assert!(h.distance_m(5.0, 4.0).is_infinite() && !h.is_free(5.0, 4.0));
        assert!(h.distance_m(-1.0, 4.0).is_infinite());
    }

    #[test]
    fn closed_room_is_unreachable() {
        let walls = [wall([4.9, 0.0], [5.1, 10.0])];
        let h = grid(&walls, [2.0, 2.0]);
        assert!(h.distance_m(8.0, 2.0).is_infinite());
        assert!(h.is_free(8.0, 2.0));
    }

    #[test]
    fn point_box_distance_matches_geometry() {
        let b = BoxGeom::from_obb(&Obb::new(Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2), 2.0, 1.0));
        // Rotated by 90 deg: extends +-1 in x and +-2 in y.
        assert!(point_box_distance(&b, 1.0, 1.0).abs() < 1e-12);
        assert!((point_box_distance(&b, 3.0, 1.0) - 1.0).abs() < 1e-12);
        assert!((point_box_distance(&b, 1.0, 4.0) - 1.0).abs() < 1e-12);
        // Beyond the corner (2, 3): 3 m out in x and in y.
        assert!((point_box_distance(&b, 5.0, 6.0) - 18f64.sqrt()).abs() < 1e-12);
    }
}
