//! The default ray caster: exact slab tests over the boxes in range, each restricted to
//! the beams inside the angle the box covers.
//!
//! Per scan, every box (walls, parked cars, the dynamic `others`) is moved into its own
//! frame once: the EV origin `p` in box coordinates and the rotation taking EV-frame beam
//! directions into box coordinates. A box farther than `range_max_m` from the origin is
//! dropped. For the rest, the two silhouette corners give the angular interval the box
//! covers as seen from the origin (two `atan2`), widened to whole beams on both sides, and
//! only those beams are tested. Boxes are visited nearest first, so a beam whose current
//! range is below a box's distance skips that box with one comparison. The ray-box test
//! itself is the exact slab test in the box frame, in `f64`; ranges are stored as `f32`.
//!
//! The benchmark (`cargo bench -p seg-lidar`) compares this with parry2d's `Bvh` over the
//! static boxes and with parry2d's `Cuboid` ray cast against every box
//! ([`crate::reference`]); the tests check that all three agree to 1e-4 m.

use crate::scan::Scan;
use crate::{LidarConfig, LidarError};
use seg_world::{Obb, Pose2, VehicleParams, VehicleState, World};

/// The box-centre pose of a car (the lidar origin and the EV frame of the state).
pub fn box_center(state: &VehicleState, params: &VehicleParams) -> Pose2 {
    state.pose.advanced(params.center_offset_m())
}

/// A simulated 2D lidar with precomputed beam directions.
#[derive(Clone, Debug)]
pub struct Lidar {
    cfg: LidarConfig,
    /// Unit direction `(cos, sin)` of every beam in the EV frame.
    dirs: Vec<[f64; 2]>,
}

/// One box prepared for a scan: everything in the box's own frame.
#[derive(Clone, Copy, Debug)]
struct Prepared {
    /// Distance from the origin to the box (0 when the origin is inside).
    dmin_m: f64,
    /// The origin in box coordinates.
    px: f64,
    py: f64,
    /// `cos`/`sin` of `ego_yaw - box_yaw`: rotates EV-frame directions into the box frame.
    ca: f64,
    sa: f64,
    hx: f64,
    hy: f64,
    /// First beam to test (in `0..L`) and how many (at most `L`, wrapping).
    first_beam: usize,
    beam_count: usize,
}

impl Lidar {
    /// Validates the configuration and precomputes the beam directions.
    pub fn new(cfg: LidarConfig) -> Result<Self, LidarError> {
        cfg.validate()?;
        let inc = cfg.angle_increment_rad();
        let dirs = (0..cfg.beams)
            .map(|i| {
                let (s, c) = (i as f64 * inc).sin_cos();
                [c, s]
            })
            .collect();
        Ok(Self { cfg, dirs })
    }

    pub fn config(&self) -> &LidarConfig {
        &self.cfg
    }

    /// Number of beams `L`.
    pub fn beams(&self) -> usize {
        self.dirs.len()
    }

    /// Unit direction `(cos, sin)` of every beam in the EV frame.
    pub fn beam_dirs(&self) -> &[[f64; 2]] {
        &self.dirs
    }

    /// A scan with every beam at `range_max_m` (nothing hit), in this lidar's layout.
    pub fn empty_scan(&self) -> Scan {
        Scan {
            ranges_m: vec![self.cfg.range_max_m as f32; self.dirs.len()],
            angle_min_rad: 0.0,
            angle_increment_rad: self.cfg.angle_increment_rad() as f32,
            range_min_m: self.cfg.range_min_m as f32,
            range_max_m: self.cfg.range_max_m as f32,
        }
    }

    /// Scans from `ego_center` (the EV box-centre pose) against the world's walls and
    /// parked cars and the dynamic boxes `others` (the OV's footprint; never the EV's).
    pub fn scan(&self, world: &World, ego_center: &Pose2, others: &[Obb]) -> Scan {
        let mut out = self.empty_scan();
        self.scan_into(world, ego_center, others, &mut out);
        out
    }

    /// [`Lidar::scan`] into an existing scan, reusing its buffer.
    pub fn scan_into(&self, world: &World, ego_center: &Pose2, others: &[Obb], out: &mut Scan) {
        let boxes = world.obstacles().iter().map(|o| &o.obb).chain(others);
        self.cast(boxes, ego_center, out);
    }

    /// Scans against exactly the boxes given (no world), e.g. for tests.
    pub fn scan_boxes(&self, boxes: &[Obb], ego_center: &Pose2) -> Scan {
        let mut out = self.empty_scan();
        self.cast(boxes.iter(), ego_center, &mut out);
        out
    }

    fn cast<'a>(&self, boxes: impl Iterator<Item = &'a Obb>, ego: &Pose2, out: &mut Scan) {
        let n = self.dirs.len();
        let range_max = self.cfg.range_max_m;
        out.ranges_m.clear();
        out.ranges_m.resize(n, range_max as f32);
        out.angle_min_rad = 0.0;
        out.angle_increment_rad = self.cfg.angle_increment_rad() as f32;
        out.range_min_m = self.cfg.range_min_m as f32;
        out.range_max_m = range_max as f32;

        let (se, ce) = ego.yaw_rad.sin_cos();
        let inv_inc = n as f64 / std::f64::consts::TAU;
        let mut prepared: Vec<Prepared> = boxes
            .filter_map(|b| prepare(b, ego, se, ce, range_max, inv_inc, n))
            .collect();
        prepared.sort_unstable_by(|a, b| a.dmin_m.total_cmp(&b.dmin_m));

        // Work in f64, store f32 once at the end.
        let mut best = vec![range_max; n];
        for p in &prepared {
            let end = p.first_beam + p.beam_count;
            let (a, b) = if end <= n { (p.first_beam..end, 0..0) } else { (p.first_beam..n, 0..end - n) };
            for i in a.chain(b) {
                let r = &mut best[i];
                if p.dmin_m > *r {
                    continue;
                }
                let [ux, uy] = self.dirs[i];
                let dx = p.ca * ux - p.sa * uy;
                let dy = p.sa * ux + p.ca * uy;
                if let Some(t) = slab(p.px, p.py, dx, dy, p.hx, p.hy, *r) {
                    *r = t;
                }
            }
        }
        let range_min = self.cfg.range_min_m;
        for (o, &r) in out.ranges_m.iter_mut().zip(&best) {
            *o = r.max(range_min) as f32;
        }
    }
}

/// Moves `b` into its own frame and finds the beams that can hit it; `None` when the box
/// is out of range.
fn prepare(b: &Obb, ego: &Pose2, se: f64, ce: f64, range_max: f64, inv_inc: f64, n: usize) -> Option<Prepared> {
    let (sb, cb) = b.center.yaw_rad.sin_cos();
    let (hx, hy) = (b.half_length_m, b.half_width_m);
    let wx = ego.x_m - b.center.x_m;
    let wy = ego.y_m - b.center.y_m;
    let px = cb * wx + sb * wy;
    let py = -sb * wx + cb * wy;
    let ex = (px.abs() - hx).max(0.0);
    let ey = (py.abs() - hy).max(0.0);
    let dmin_m = ex.hypot(ey);
    if dmin_m > range_max {
        return None;
    }
    // cos/sin of alpha = ego_yaw - box_yaw.
    let ca = ce * cb + se * sb;
    let sa = se * cb - ce * sb;
    let (first_beam, beam_count) = if dmin_m == 0.0 {
        // Origin inside or on the box: every beam starts in it (range 0).
        (0, n)
    } else {
        // The two silhouette corners, in box coordinates.
        let sx = px.signum();
        let sy = py.signum();
        let (q1, q2) = if ex > 0.0 && ey > 0.0 {
            ([sx * hx, -sy * hy], [-sx * hx, sy * hy])
        } else if ex > 0.0 {
            ([sx * hx, hy], [sx * hx, -hy])
        } else {
            ([hx, sy * hy], [-hx, sy * hy])
        };
        let a1 = (q1[1] - py).atan2(q1[0] - px);
        let a2 = (q2[1] - py).atan2(q2[0] - px);
        // The box spans less than pi seen from outside: the short arc between the two.
        let d = seg_world::wrap_angle(a2 - a1);
        let lo_box = if d >= 0.0 { a1 } else { a2 };
        // Box-frame angle -> EV-frame angle: subtract alpha.
        let alpha = sa.atan2(ca);
        let lo = ((lo_box - alpha) * inv_inc).floor();
        let hi = ((lo_box + d.abs() - alpha) * inv_inc).ceil();
        let count = (hi - lo) as usize + 1;
        if count >= n {
            (0, n)
        } else {
            ((lo as i64).rem_euclid(n as i64) as usize, count)
        }
    };
    Some(Prepared { dmin_m, px, py, ca, sa, hx, hy, first_beam, beam_count })
}

/// Exact ray-box slab test in the box frame: the entry distance of the ray
/// `p + t d, t >= 0` into the box `[-hx, hx] x [-hy, hy]` if it is at most `t_max`
/// (0 when `p` is inside).
#[inline]
fn slab(px: f64, py: f64, dx: f64, dy: f64, hx: f64, hy: f64, t_max: f64) -> Option<f64> {
    let mut t0 = 0.0f64;
    let mut t1 = t_max;
    if dx == 0.0 {
        if px.abs() > hx {
            return None;
        }
    } else {
        let inv = 1.0 / dx;
        let a = (-hx - px) * inv;
        let b = (hx - px) * inv;
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    if dy == 0.0 {
        if py.abs() > hy {
            return None;
        }
    } else {
        let inv = 1.0 / dy;
        let a = (-hy - py) * inv;
        let b = (hy - py) * inv;
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 <= t1).then_some(t0)
}
