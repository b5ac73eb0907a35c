//! The parry2d-based ray casters the default [`Lidar::scan`] was benchmarked against.
//!
//! Both cast in `f32` with parry2d's `Cuboid` ray cast (`RayCast::cast_ray`, solid):
//!
//! - [`scan_parry_brute_force`]: every beam against every box, no culling. Slow and
//!   obviously right; the tests use it as the reference for the other two.
//! - [`ParryBvhScene`]: parry2d's `Bvh` over the static boxes, built once per world, so a
//!   beam only visits the boxes whose AABB it crosses, nearest first; the dynamic boxes
//!   are cast one by one.
//!
//! Working in `f32` world coordinates (the lot spans about 100 m), both can be off by
//! more than 1e-4 m where a beam meets a face at a shallow angle (the coordinate rounding
//! divided by the sine of the incidence angle); `tests/cast.rs` checks them, and the
//! default caster, against an independent exact `f64` reference and counts those beams.
//!
//! Both follow the [`Scan`] conventions: a miss reports `range_max_m`, a hit nearer than
//! `range_min_m` reports `range_min_m`.

use crate::Lidar;
use crate::scan::Scan;
use parry2d::bounding_volume::Aabb;
use parry2d::math::{Pose, Vec2};
use parry2d::partitioning::{Bvh, BvhBuildStrategy};
use parry2d::query::{Ray, RayCast};
use parry2d::shape::Cuboid;
use seg_world::{Obb, Pose2, World};

/// World-frame `f32` rays of every beam from `ego` (EV box centre pose).
fn rays<'a>(lidar: &'a Lidar, ego: &Pose2) -> impl Iterator<Item = Ray> + 'a {
    let (s, c) = ego.yaw_rad.sin_cos();
    let origin = Vec2::new(ego.x_m as f32, ego.y_m as f32);
    (0..lidar.beams()).map(move |i| {
        let [ux, uy] = lidar.beam_dir(i);
        Ray::new(origin, Vec2::new((c * ux - s * uy) as f32, (s * ux + c * uy) as f32))
    })
}

fn parry_shape(b: &Obb) -> (Pose, Cuboid) {
    (b.parry_pose(), b.parry_cuboid())
}

/// Nearest hit of `ray` among `shapes` below `best`.
fn cast_all(shapes: &[(Pose, Cuboid)], ray: &Ray, mut best: f32) -> f32 {
    for (pose, cuboid) in shapes {
        if let Some(t) = cuboid.cast_ray(pose, ray, best, true) {
            best = best.min(t);
        }
    }
    best
}

/// Reference scan: parry2d's ray cast of every beam against every box (world and
/// `others`), with no culling at all.
pub fn scan_parry_brute_force(lidar: &Lidar, world: &World, ego_center: &Pose2, others: &[Obb]) -> Scan {
    let shapes: Vec<(Pose, Cuboid)> = world.obstacles().iter().map(|o| &o.obb).chain(others).map(parry_shape).collect();
    scan_shapes(lidar, &shapes, ego_center)
}

/// Reference scan against exactly the boxes given (no world).
pub fn scan_boxes_parry_brute_force(lidar: &Lidar, boxes: &[Obb], ego_center: &Pose2) -> Scan {
    let shapes: Vec<(Pose, Cuboid)> = boxes.iter().map(parry_shape).collect();
    scan_shapes(lidar, &shapes, ego_center)
}

fn scan_shapes(lidar: &Lidar, shapes: &[(Pose, Cuboid)], ego: &Pose2) -> Scan {
    let mut out = lidar.empty_scan();
    let (rmin, rmax) = (out.range_min_m, out.range_max_m);
    for (r, ray) in out.ranges_m.iter_mut().zip(rays(lidar, ego)) {
        *r = cast_all(shapes, &ray, rmax).max(rmin);
    }
    out
}

/// parry2d's `Bvh` over a world's static boxes (walls and parked cars).
#[derive(Clone)]
pub struct ParryBvhScene {
    bvh: Bvh,
    shapes: Vec<(Pose, Cuboid)>,
}

impl std::fmt::Debug for ParryBvhScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParryBvhScene").field("leaves", &self.shapes.len()).finish_non_exhaustive()
    }
}

impl ParryBvhScene {
    /// Builds the tree over the world's static boxes (once per world, not per scan).
    pub fn new(world: &World) -> Self {
        let shapes: Vec<(Pose, Cuboid)> = world.obstacles().iter().map(|o| parry_shape(&o.obb)).collect();
        // The f64 AABB rounded to f32 may be a hair smaller than the f32 box: pad it.
        let pad = 1e-3;
        let leaves: Vec<Aabb> = world
            .obstacles()
            .iter()
            .map(|o| {
                let (a, b) = o.obb.aabb();
                Aabb::new(
                    Vec2::new((a[0] - pad) as f32, (a[1] - pad) as f32),
                    Vec2::new((b[0] + pad) as f32, (b[1] + pad) as f32),
                )
            })
            .collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &leaves);
        Self { bvh, shapes }
    }

    /// Scans from `ego_center` against the static boxes (through the tree) and `others`.
    pub fn scan(&self, lidar: &Lidar, ego_center: &Pose2, others: &[Obb]) -> Scan {
        let dynamic: Vec<(Pose, Cuboid)> = others.iter().map(parry_shape).collect();
        let mut out = lidar.empty_scan();
        let (rmin, rmax) = (out.range_min_m, out.range_max_m);
        for (r, ray) in out.ranges_m.iter_mut().zip(rays(lidar, ego_center)) {
            let best = cast_all(&dynamic, &ray, rmax);
            let hit = self.bvh.cast_ray(&ray, best, |leaf, best_so_far| {
                let (pose, cuboid) = &self.shapes[leaf as usize];
                cuboid.cast_ray(pose, &ray, best_so_far, true)
            });
            *r = hit.map_or(best, |(_, t)| t.min(best)).max(rmin);
        }
        out
    }
}
