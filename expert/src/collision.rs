//! Footprint collision checks for the planner: exact separating-axis tests of oriented
//! boxes in `f64`, behind a broad phase of x-buckets (the lot is long and narrow) and a
//! per-box AABB test.
//!
//! The checker is built from the [`World`] (walls and parked cars) plus any extra boxes
//! (e.g. a waiting vehicle), and answers "does this box touch anything?". Its exact test
//! agrees with [`Obb::intersects`] (parry2d, `f32`) up to `f32` rounding; touching counts
//! as contact in both. Anything outside the lot's bounds collides too, so that the search
//! cannot leave the walled lot.
//!
//! Vehicle footprints go through [`CollisionChecker::footprint_collides`], which first
//! asks a [`ClearanceMap`] (distance to the nearest obstacle on a 0.25 m grid): three
//! discs covering the footprint that are all clear of obstacles prove it free, and an
//! obstacle closer to the footprint centre than its half width proves a hit; only the
//! poses in between (close to something) pay for the exact test.

use seg_world::{Obb, ObstacleKind, Pose2, World};
use std::fmt;

/// What a box collides with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Blocker {
    /// A wall or a parked car of the world.
    World(ObstacleKind),
    /// The `i`-th extra obstacle given to the planner.
    Extra(usize),
    /// The box leaves the lot's bounds.
    OutOfBounds,
}

impl fmt::Display for Blocker {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Blocker::World(ObstacleKind::Wall) => write!(f, "a wall"),
            Blocker::World(ObstacleKind::ParkedCar { slot }) => write!(f, "the car parked in S{slot}"),
            Blocker::World(ObstacleKind::Vehicle(agent)) => write!(f, "the vehicle {agent:?}"),
            Blocker::Extra(i) => write!(f, "extra obstacle #{i}"),
            Blocker::OutOfBounds => write!(f, "the lot boundary (outside the lot)"),
        }
    }
}

/// An oriented box in the form the separating-axis test wants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxGeom {
    pub cx: f64,
    pub cy: f64,
    /// Cosine and sine of the box's yaw.
    pub cos: f64,
    pub sin: f64,
    pub half_length_m: f64,
    pub half_width_m: f64,
}

impl BoxGeom {
    pub fn from_obb(obb: &Obb) -> Self {
        let (sin, cos) = obb.center.yaw_rad.sin_cos();
        Self {
            cx: obb.center.x_m,
            cy: obb.center.y_m,
            cos,
            sin,
            half_length_m: obb.half_length_m,
            half_width_m: obb.half_width_m,
        }
    }

    /// Half extents of the axis-aligned bounds.
    pub fn aabb_half_extents(&self) -> [f64; 2] {
        let (c, s) = (self.cos.abs(), self.sin.abs());
        [c * self.half_length_m + s * self.half_width_m, s * self.half_length_m + c * self.half_width_m]
    }

    /// Exact overlap test (separating axis theorem); touching counts as overlap.
    pub fn overlaps(&self, b: &BoxGeom) -> bool {
        let a = self;
        let dx = b.cx - a.cx;
        let dy = b.cy - a.cy;
        // Dot products of the axes: a's x axis (ua), a's y axis (va), b's (ub, vb).
        let r00 = (a.cos * b.cos + a.sin * b.sin).abs();
        let r01 = (a.sin * b.cos - a.cos * b.sin).abs();
        let r10 = r01;
        let r11 = r00;
        let d = (dx * a.cos + dy * a.sin).abs();
        if d > a.half_length_m + b.half_length_m * r00 + b.half_width_m * r01 {
            return false;
        }
        let d = (dy * a.cos - dx * a.sin).abs();
        if d > a.half_width_m + b.half_length_m * r10 + b.half_width_m * r11 {
            return false;
        }
        let d = (dx * b.cos + dy * b.sin).abs();
        if d > b.half_length_m + a.half_length_m * r00 + a.half_width_m * r10 {
            return false;
        }
        let d = (dy * b.cos - dx * b.sin).abs();
        d <= b.half_width_m + a.half_length_m * r01 + a.half_width_m * r11
    }
}

/// A vehicle footprint relative to its rear axle, possibly inflated by a margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FootprintShape {
    /// Distance from the rear axle forward to the box centre.
    pub center_offset_m: f64,
    pub half_length_m: f64,
    pub half_width_m: f64,
    /// Offsets (from the rear axle, along the heading) of three discs that cover the box.
    disc_offsets_m: [f64; 3],
    /// Their common radius.
    disc_radius_m: f64,
}

impl FootprintShape {
    /// The footprint of `params`, grown by `margin_m` on every side.
    pub fn new(params: &seg_world::VehicleParams, margin_m: f64) -> Self {
        let (c, hl, hw) = (params.center_offset_m(), 0.5 * params.length_m + margin_m, 0.5 * params.width_m + margin_m);
        // Three discs on the axis, each covering a third of the box's length.
        let third = 2.0 * hl / 3.0;
        Self {
            center_offset_m: c,
            half_length_m: hl,
            half_width_m: hw,
            disc_offsets_m: [c - third, c, c + third],
            disc_radius_m: (0.5 * third).hypot(hw),
        }
    }

    /// The box at rear-axle position `(x, y)` with heading `(cos, sin)`.
    pub fn at(&self, x_m: f64, y_m: f64, cos: f64, sin: f64) -> BoxGeom {
        BoxGeom {
            cx: x_m + self.center_offset_m * cos,
            cy: y_m + self.center_offset_m * sin,
            cos,
            sin,
            half_length_m: self.half_length_m,
            half_width_m: self.half_width_m,
        }
    }

    /// Offsets (from the rear axle, along the heading) of the three covering discs.
    pub fn disc_offsets_m(&self) -> [f64; 3] {
        self.disc_offsets_m
    }

    /// Radius of the covering discs.
    pub fn disc_radius_m(&self) -> f64 {
        self.disc_radius_m
    }

    /// The box at a rear-axle pose.
    pub fn at_pose(&self, rear_axle: &Pose2) -> BoxGeom {
        let (s, c) = rear_axle.yaw_rad.sin_cos();
        self.at(rear_axle.x_m, rear_axle.y_m, c, s)
    }
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    geom: BoxGeom,
    min: [f64; 2],
    max: [f64; 2],
    first_bucket: u32,
    blocker: Blocker,
}

/// Width of a broad-phase bucket along x, metres.
const BUCKET_M: f64 = 2.0;
/// Resolution of the clearance map, metres.
pub const CLEARANCE_RESOLUTION_M: f64 = 0.25;
/// Clearances are exact up to this distance and capped there, metres.
pub const CLEARANCE_CAP_M: f64 = 2.0;

/// Distance from each cell centre to the nearest obstacle box (0 inside one) or to the
/// border of the bounds (outside is an obstacle too), capped at `cap_m`; points outside
/// the bounds have clearance 0.
#[derive(Clone, Debug)]
pub struct ClearanceMap {
    origin: [f64; 2],
    resolution_m: f64,
    nx: usize,
    ny: usize,
    dist_m: Vec<f32>,
}

impl ClearanceMap {
    /// Builds the map over `bounds` from the boxes.
    pub fn build<'a>(
        boxes: impl IntoIterator<Item = &'a BoxGeom>,
        bounds: ([f64; 2], [f64; 2]),
        resolution_m: f64,
        cap_m: f64,
    ) -> Self {
        let (min, max) = bounds;
        let nx = (((max[0] - min[0]) / resolution_m).ceil() as usize).max(1);
        let ny = (((max[1] - min[1]) / resolution_m).ceil() as usize).max(1);
        let mut dist_m = vec![0.0f32; nx * ny];
        for j in 0..ny {
            let y = min[1] + (j as f64 + 0.5) * resolution_m;
            for i in 0..nx {
                let x = min[0] + (i as f64 + 0.5) * resolution_m;
                let border = (x - min[0]).min(max[0] - x).min(y - min[1]).min(max[1] - y).max(0.0);
                dist_m[j * nx + i] = border.min(cap_m) as f32;
            }
        }
        let cell = |v: f64, o: f64, n: usize| (((v - o) / resolution_m).floor().max(0.0) as usize).min(n - 1);
        for b in boxes {
            let [ex, ey] = b.aabb_half_extents();
            let (i0, i1) = (cell(b.cx - ex - cap_m, min[0], nx), cell(b.cx + ex + cap_m, min[0], nx));
            let (j0, j1) = (cell(b.cy - ey - cap_m, min[1], ny), cell(b.cy + ey + cap_m, min[1], ny));
            for j in j0..=j1 {
                let y = min[1] + (j as f64 + 0.5) * resolution_m;
                let row = &mut dist_m[j * nx..(j + 1) * nx];
                for (i, d) in row.iter_mut().enumerate().take(i1 + 1).skip(i0) {
                    let x = min[0] + (i as f64 + 0.5) * resolution_m;
                    let v = point_box_distance(b, x, y) as f32;
                    if v < *d {
                        *d = v;
                    }
                }
            }
        }
        Self { origin: min, resolution_m, nx, ny, dist_m }
    }

    /// Grid shape `(origin, resolution, nx, ny)`.
    pub fn shape(&self) -> ([f64; 2], f64, usize, usize) {
        (self.origin, self.resolution_m, self.nx, self.ny)
    }

    /// Clearance of cell `(i, j)`.
    pub fn cell_m(&self, i: usize, j: usize) -> f64 {
        f64::from(self.dist_m[j * self.nx + i])
    }

    /// Clearance of the cell holding `(x, y)`: within half a cell diagonal of the true
    /// clearance of the point (capped); 0 outside the map.
    pub fn clearance_m(&self, x: f64, y: f64) -> f64 {
        let fx = (x - self.origin[0]) / self.resolution_m;
        let fy = (y - self.origin[1]) / self.resolution_m;
        if !(fx >= 0.0 && fy >= 0.0) {
            return 0.0;
        }
        let (i, j) = (fx as usize, fy as usize);
        if i >= self.nx || j >= self.ny {
            return 0.0;
        }
        f64::from(self.dist_m[j * self.nx + i])
    }

    /// Half the cell diagonal: the most a cell's clearance can differ from a point's in it.
    pub fn slack_m(&self) -> f64 {
        0.5 * std::f64::consts::SQRT_2 * self.resolution_m
    }
}

/// Euclidean distance from a point to a box (0 inside).
pub fn point_box_distance(b: &BoxGeom, x: f64, y: f64) -> f64 {
    let (dx, dy) = (x - b.cx, y - b.cy);
    let lx = (dx * b.cos + dy * b.sin).abs() - b.half_length_m;
    let ly = (dy * b.cos - dx * b.sin).abs() - b.half_width_m;
    lx.max(0.0).hypot(ly.max(0.0))
}

/// The obstacles of one plan, ready for fast box queries.
#[derive(Clone, Debug)]
pub struct CollisionChecker {
    entries: Vec<Entry>,
    bounds_min: [f64; 2],
    bounds_max: [f64; 2],
    bucket_x0: f64,
    /// Bucket `b` holds `indices[starts[b]..starts[b + 1]]`.
    starts: Vec<u32>,
    indices: Vec<u32>,
    clearance: ClearanceMap,
}

impl CollisionChecker {
    /// Walls and parked cars of `world`, plus `extra` boxes.
    pub fn new(world: &World, extra: &[Obb]) -> Self {
        let (bounds_min, bounds_max) = world.lot().bounds();
        let boxes = world
            .obstacles()
            .iter()
            .map(|o| (o.obb, Blocker::World(o.kind)))
            .chain(extra.iter().enumerate().map(|(i, o)| (*o, Blocker::Extra(i))));
        Self::from_boxes(boxes, bounds_min, bounds_max)
    }

    /// A checker over arbitrary boxes inside the given bounds.
    pub fn from_boxes(
        boxes: impl IntoIterator<Item = (Obb, Blocker)>,
        bounds_min: [f64; 2],
        bounds_max: [f64; 2],
    ) -> Self {
        let bucket_x0 = bounds_min[0];
        let n_buckets = (((bounds_max[0] - bounds_min[0]) / BUCKET_M).ceil() as usize).max(1);
        let bucket_of = |x: f64| (((x - bucket_x0) / BUCKET_M).floor().max(0.0) as usize).min(n_buckets - 1);
        let mut entries: Vec<Entry> = boxes
            .into_iter()
            .map(|(obb, blocker)| {
                let (min, max) = obb.aabb();
                Entry { geom: BoxGeom::from_obb(&obb), min, max, first_bucket: 0, blocker }
            })
            .collect();
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); n_buckets];
        for (i, e) in entries.iter_mut().enumerate() {
            let (b0, b1) = (bucket_of(e.min[0]), bucket_of(e.max[0]));
            e.first_bucket = b0 as u32;
            for list in &mut lists[b0..=b1] {
                list.push(i as u32);
            }
        }
        let mut starts = Vec::with_capacity(n_buckets + 1);
        let mut indices = Vec::new();
        for list in &lists {
            starts.push(indices.len() as u32);
            indices.extend_from_slice(list);
        }
        starts.push(indices.len() as u32);
        let clearance = ClearanceMap::build(
            entries.iter().map(|e| &e.geom),
            (bounds_min, bounds_max),
            CLEARANCE_RESOLUTION_M,
            CLEARANCE_CAP_M,
        );
        Self { entries, bounds_min, bounds_max, bucket_x0, starts, indices, clearance }
    }

    /// The clearance map of the obstacles.
    pub fn clearance(&self) -> &ClearanceMap {
        &self.clearance
    }

    /// Whether the footprint `shape` at rear-axle position `(x, y)` with heading
    /// `(cos, sin)` touches anything: the clearance map settles most poses, the exact
    /// test the rest. Same answer as `collides(&shape.at(x, y, cos, sin))`, only faster.
    pub fn footprint_collides(&self, shape: &FootprintShape, x: f64, y: f64, cos: f64, sin: f64) -> bool {
        let slack = self.clearance.slack_m();
        let need = shape.disc_radius_m + slack;
        let mut all_clear = true;
        for off in shape.disc_offsets_m {
            if self.clearance.clearance_m(x + off * cos, y + off * sin) < need {
                all_clear = false;
                break;
            }
        }
        if all_clear {
            return false;
        }
        let (cx, cy) = (x + shape.center_offset_m * cos, y + shape.center_offset_m * sin);
        if self.clearance.clearance_m(cx, cy) + slack < shape.half_width_m {
            return true;
        }
        self.collides(&shape.at(x, y, cos, sin))
    }

    /// Every obstacle box (world first, then the extra ones).
    pub fn boxes(&self) -> impl Iterator<Item = (&BoxGeom, Blocker)> {
        self.entries.iter().map(|e| (&e.geom, e.blocker))
    }

    /// The lot bounds `(min, max)`.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        (self.bounds_min, self.bounds_max)
    }

    /// The first obstacle (in bucket order) that `b` touches.
    pub fn first_blocker(&self, b: &BoxGeom) -> Option<Blocker> {
        let [ex, ey] = b.aabb_half_extents();
        let min = [b.cx - ex, b.cy - ey];
        let max = [b.cx + ex, b.cy + ey];
        if min[0] < self.bounds_min[0]
            || min[1] < self.bounds_min[1]
            || max[0] > self.bounds_max[0]
            || max[1] > self.bounds_max[1]
        {
            return Some(Blocker::OutOfBounds);
        }
        let n = self.starts.len() - 1;
        let bucket_of = |x: f64| (((x - self.bucket_x0) / BUCKET_M).floor().max(0.0) as usize).min(n - 1);
        let (b0, b1) = (bucket_of(min[0]), bucket_of(max[0]));
        for bucket in b0..=b1 {
            let range = self.starts[bucket] as usize..self.starts[bucket + 1] as usize;
            for &i in &self.indices[range] {
                let e = &self.entries[i as usize];
                // Each box is tested once: in the first queried bucket it occupies.
                if (e.first_bucket as usize).max(b0) != bucket {
                    continue;
                }
                if e.min[0] > max[0] || e.max[0] < min[0] || e.min[1] > max[1] || e.max[1] < min[1] {
                    continue;
                }
                if b.overlaps(&e.geom) {
                    return Some(e.blocker);
                }
            }
        }
        None
    }

    /// Whether `b` touches any obstacle or leaves the lot.
    pub fn collides(&self, b: &BoxGeom) -> bool {
        self.first_blocker(b).is_some()
    }

    /// Whether the [`Obb`] touches any obstacle or leaves the lot.
    pub fn collides_obb(&self, obb: &Obb) -> bool {
        self.collides(&BoxGeom::from_obb(obb))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use seg_world::{Lot, LotConfig, VehicleParams};

    proptest! {
        #[test]
        fn sat_agrees_with_parry(
            x in -4.0f64..4.0, y in -4.0f64..4.0, yaw_a in -3.2f64..3.2, yaw_b in -3.2f64..3.2,
            la in 0.1f64..3.0, wa in 0.1f64..2.0, lb in 0.1f64..3.0, wb in 0.1f64..2.0,
        ) {
            let a = Obb::new(Pose2::new(0.3, -0.2, yaw_a), la, wa);
            let b = Obb::new(Pose2::new(x, y, yaw_b), lb, wb);
            let ours = BoxGeom::from_obb(&a).overlaps(&BoxGeom::from_obb(&b));
            if ours != a.intersects(&b) {
                // Only allowed at (f32-)touching distance: a slightly grown or shrunk box
                // settles it the same way for both.
                let grown = BoxGeom::from_obb(&a.inflated(1e-3)).overlaps(&BoxGeom::from_obb(&b));
                let shrunk = BoxGeom::from_obb(&a.inflated(-1e-3)).overlaps(&BoxGeom::from_obb(&b));
                prop_assert!(grown && !shrunk, "disagreement away from contact: {:?} {:?}", a, b);
            }
        }
    }

    #[test]
    fn checker_agrees_with_the_world() {
        let lot = Lot::new(LotConfig::default()).expect("lot");
        let p = VehicleParams::default();
        let parked: Vec<(u8, Obb)> = lot
            .slots()
            .iter()
            .filter(|s| s.index % 3 != 0)
            .map(|s| (s.index, p.footprint(&p.rear_axle_from_center(&s.center))))
            .collect();
        let extra = [Obb::new(Pose2::new(20.0, 1.0, 0.3), 2.35, 0.95)];
        let world = World::new(lot, &parked);
        let checker = CollisionChecker::new(&world, &extra);
        let shape = FootprintShape::new(&p, 0.0);
        let inflated = FootprintShape::new(&p, 0.15);
        let (min, max) = world.lot().bounds();
        let mut seed = 7u64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % 1_000_000) as f64 / 1e6
        };
        let mut hits = 0;
        for _ in 0..20_000 {
            let pose = Pose2::new(
                min[0] + 3.0 + rnd() * (max[0] - min[0] - 6.0),
                min[1] + 3.0 + rnd() * (max[1] - min[1] - 6.0),
                rnd() * 6.4 - 3.2,
            );
            let fp = p.footprint(&pose);
            let (lo, hi) = fp.aabb();
            let outside = lo[0] < min[0] || lo[1] < min[1] || hi[0] > max[0] || hi[1] > max[1];
            let truth = outside || world.collides(&fp) || extra.iter().any(|e| e.intersects(&fp));
            let ours = checker.collides(&shape.at_pose(&pose));
            // The clearance-map shortcut answers exactly like the exact test.
            let (sin, cos) = pose.yaw_rad.sin_cos();
            for s in [shape, inflated] {
                assert_eq!(
                    checker.footprint_collides(&s, pose.x_m, pose.y_m, cos, sin),
                    checker.collides(&s.at_pose(&pose)),
                    "shortcut disagrees at {pose:?}"
                );
            }
            if ours != truth {
                // Must be a touching case.
                let g = checker.collides(&FootprintShape::new(&p, 1e-3).at_pose(&pose));
                let s = checker.collides(&FootprintShape::new(&p, -1e-3).at_pose(&pose));
                assert!(g && !s, "disagreement at {pose:?}: ours {ours}, world {truth}");
            }
            hits += usize::from(truth);
        }
        assert!(hits > 1000 && hits < 19_000, "{hits} hits: test poses are not mixed enough");
        // Outside the lot is a collision; the blocker is named.
        let out = shape.at_pose(&Pose2::new(max[0] + 5.0, 0.0, 0.0));
        assert_eq!(checker.first_blocker(&out), Some(Blocker::OutOfBounds));
        let on_extra = shape.at_pose(&Pose2::new(19.0, 1.0, 0.3));
        assert_eq!(checker.first_blocker(&on_extra), Some(Blocker::Extra(0)));
        assert_eq!(Blocker::World(ObstacleKind::ParkedCar { slot: 4 }).to_string(), "the car parked in S4");
    }
}
