//! The default ray caster: exact slab tests over the boxes in range, each restricted to
//! the beams inside the angle the box covers.
//!
//! Per scan, every box (walls, parked cars, the dynamic `others`) is moved into its own
//! frame once: the EV origin `p` in box coordinates and the rotation taking EV-frame beam
//! directions into box coordinates. A box farther than `range_max_m` from the origin is
//! dropped. For the rest, the two silhouette corners give the angular interval the box
//! covers as seen from the origin (two fast `atan2`, error < 2e-5 rad), widened by
//! [`INTERVAL_MARGIN_RAD`] and rounded out to whole beams, so it is a superset of the beams
//! that can hit the box; only those beams are tested. The ray-box test is the exact slab
//! test in the box frame, in `f64`, written without branches so that the compiler
//! vectorises the loop over a box's beams; the ranges are stored as `f32` at the end.
//!
//! The benchmark (`cargo bench -p seg-lidar`) compares this with parry2d's `Bvh` over the
//! static boxes and with parry2d's `Cuboid` ray cast against every box
//! ([`crate::reference`]); the tests check all three against an independent exact
//! reference.

use crate::scan::Scan;
use crate::{LidarConfig, LidarError};
use seg_world::{Obb, Pose2, VehicleParams, VehicleState, World};
use std::f64::consts::{PI, TAU};

/// The box-centre pose of a car (the lidar origin and the EV frame of the state).
pub fn box_center(state: &VehicleState, params: &VehicleParams) -> Pose2 {
    state.pose.advanced(params.center_offset_m())
}

/// How far the angular interval of a box is widened on each side before it is rounded
/// out to whole beams: five times the error bound of [`fast_atan2`].
pub const INTERVAL_MARGIN_RAD: f64 = 1e-4;

/// A simulated 2D lidar with precomputed beam directions.
#[derive(Clone, Debug)]
pub struct Lidar {
    cfg: LidarConfig,
    /// `cos` of every beam angle in the EV frame.
    cos: Vec<f64>,
    /// `sin` of every beam angle in the EV frame.
    sin: Vec<f64>,
}

impl Lidar {
    /// Validates the configuration and precomputes the beam directions.
    pub fn new(cfg: LidarConfig) -> Result<Self, LidarError> {
        cfg.validate()?;
        let inc = cfg.angle_increment_rad();
        let (sin, cos) = (0..cfg.beams).map(|i| (i as f64 * inc).sin_cos()).unzip();
        Ok(Self { cfg, cos, sin })
    }

    pub fn config(&self) -> &LidarConfig {
        &self.cfg
    }

    /// Number of beams `L`.
    pub fn beams(&self) -> usize {
        self.cos.len()
    }

    /// Unit direction `(cos, sin)` of beam `i` in the EV frame.
    pub fn beam_dir(&self, i: usize) -> [f64; 2] {
        [self.cos[i], self.sin[i]]
    }

    /// A scan with every beam at `range_max_m` (nothing hit), in this lidar's layout.
    pub fn empty_scan(&self) -> Scan {
        Scan {
            ranges_m: vec![self.cfg.range_max_m as f32; self.beams()],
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
        let n = self.beams();
        let range_max = self.cfg.range_max_m;
        let (se, ce) = ego.yaw_rad.sin_cos();
        // Work in f64, store f32 once at the end.
        let mut best = vec![range_max; n];
        for b in boxes {
            self.cast_box(b, ego, se, ce, &mut best);
        }
        out.ranges_m.clear();
        let range_min = self.cfg.range_min_m;
        out.ranges_m.extend(best.iter().map(|&r| r.max(range_min) as f32));
        out.angle_min_rad = 0.0;
        out.angle_increment_rad = self.cfg.angle_increment_rad() as f32;
        out.range_min_m = range_min as f32;
        out.range_max_m = range_max as f32;
    }

    /// Lowers `best` on the beams that hit `b`.
    fn cast_box(&self, b: &Obb, ego: &Pose2, se: f64, ce: f64, best: &mut [f64]) {
        let n = best.len();
        let (sb, cb) = if b.center.yaw_rad == 0.0 { (0.0, 1.0) } else { b.center.yaw_rad.sin_cos() };
        let (hx, hy) = (b.half_length_m, b.half_width_m);
        let wx = ego.x_m - b.center.x_m;
        let wy = ego.y_m - b.center.y_m;
        // The origin in box coordinates, and how far outside each slab it lies.
        let px = cb * wx + sb * wy;
        let py = -sb * wx + cb * wy;
        let ex = (px.abs() - hx).max(0.0);
        let ey = (py.abs() - hy).max(0.0);
        let range_max = self.cfg.range_max_m;
        if ex * ex + ey * ey > range_max * range_max {
            return;
        }
        if ex == 0.0 && ey == 0.0 {
            // Origin inside or on the box: every beam starts in it (range 0).
            best.fill(0.0);
            return;
        }
        // cos/sin of alpha = ego_yaw - box_yaw: box coordinates = R(alpha) * EV coordinates.
        let ca = ce * cb + se * sb;
        let sa = se * cb - ce * sb;
        // The two silhouette corners, in box coordinates.
        let (sx, sy) = (px.signum(), py.signum());
        let (q1, q2) = if ex > 0.0 && ey > 0.0 {
            ([sx * hx, -sy * hy], [-sx * hx, sy * hy])
        } else if ex > 0.0 {
            ([sx * hx, hy], [sx * hx, -hy])
        } else {
            ([hx, sy * hy], [-hx, sy * hy])
        };
        // Their EV-frame angles seen from the origin (R(-alpha) * (q - p)).
        let ev_angle = |q: [f64; 2]| {
            let (vx, vy) = (q[0] - px, q[1] - py);
            fast_atan2(-sa * vx + ca * vy, ca * vx + sa * vy)
        };
        let (a1, a2) = (ev_angle(q1), ev_angle(q2));
        // The box spans less than pi seen from outside: the short arc between the two.
        // (a2 - a1 lies in [-2 pi, 2 pi]; wrap it to (-pi, pi] without fmod.)
        let mut d = a2 - a1;
        if d > PI {
            d -= TAU;
        } else if d <= -PI {
            d += TAU;
        }
        let lo = if d >= 0.0 { a1 } else { a2 };
        let inv_inc = n as f64 / TAU;
        let first = floor_i64((lo - INTERVAL_MARGIN_RAD) * inv_inc);
        let last = ceil_i64((lo + d.abs() + INTERVAL_MARGIN_RAD) * inv_inc);
        let count = (last - first) as usize + 1;
        let k = SlabBox { px, py, ca, sa, hx, hy };
        if count >= n {
            k.cast(&self.cos, &self.sin, best);
            return;
        }
        let start = first.rem_euclid(n as i64) as usize;
        let end = start + count;
        if end <= n {
            k.cast(&self.cos[start..end], &self.sin[start..end], &mut best[start..end]);
        } else {
            k.cast(&self.cos[start..], &self.sin[start..], &mut best[start..]);
            k.cast(&self.cos[..end - n], &self.sin[..end - n], &mut best[..end - n]);
        }
    }
}

/// A box prepared for the slab test: the ray origin `(px, py)` in box coordinates, the
/// rotation from EV-frame directions into box coordinates, the half extents.
#[derive(Clone, Copy, Debug)]
struct SlabBox {
    px: f64,
    py: f64,
    ca: f64,
    sa: f64,
    hx: f64,
    hy: f64,
}

impl SlabBox {
    /// Exact slab test of every beam `(cos[i], sin[i])` (EV frame); lowers `best[i]` to
    /// the entry distance where the beam enters the box nearer than `best[i]`.
    ///
    /// Branch-free so that it vectorises: a zero direction component gives infinite
    /// slab distances, which the comparisons handle (a ray parallel to a slab and
    /// outside it never satisfies `t0 <= t1`).
    #[inline]
    fn cast(&self, cos: &[f64], sin: &[f64], best: &mut [f64]) {
        let &Self { px, py, ca, sa, hx, hy } = self;
        for ((&ux, &uy), r) in cos.iter().zip(sin).zip(best) {
            let dx = ca * ux - sa * uy;
            let dy = sa * ux + ca * uy;
            let (ix, iy) = (1.0 / dx, 1.0 / dy);
            let (ax, bx) = ((-hx - px) * ix, (hx - px) * ix);
            let (ay, by) = ((-hy - py) * iy, (hy - py) * iy);
            let t0 = max(0.0, max(min(ax, bx), min(ay, by)));
            let t1 = min(max(ax, bx), max(ay, by));
            *r = if t0 <= t1 && t0 < *r { t0 } else { *r };
        }
    }
}

/// `x.floor()` as an integer (inline; `f64::floor` is a libm call without SSE4.1).
#[inline]
fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

/// `x.ceil()` as an integer.
#[inline]
fn ceil_i64(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) < x { i + 1 } else { i }
}

#[inline]
fn min(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

#[inline]
fn max(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// `atan2(y, x)` to within 2e-5 rad (measured: 1.15e-5; a degree-9 odd minimax polynomial on `[0, 1]`
/// and octant reduction), about 4x faster than libm's. Returns a value in `[-pi, pi]`;
/// `(0, 0)` gives 0.
pub fn fast_atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::FRAC_PI_2;
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den) = if ax >= ay { (ay, ax) } else { (ax, ay) };
    if den == 0.0 {
        return 0.0;
    }
    let a = num / den;
    let s = a * a;
    let mut r = ((((0.020_835_1 * s - 0.085_133) * s + 0.180_141) * s - 0.330_299_5) * s + 0.999_866) * a;
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 { -r } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_error_is_below_2e_5() {
        let mut worst = 0.0f64;
        let n = 100_000;
        for k in 0..n {
            let t = -std::f64::consts::PI + std::f64::consts::TAU * (f64::from(k) + 0.5) / f64::from(n);
            for r in [1e-3, 1.0, 70.0] {
                let (y, x) = (r * t.sin(), r * t.cos());
                let e = seg_world::wrap_angle(fast_atan2(y, x) - y.atan2(x)).abs();
                worst = worst.max(e);
            }
        }
        assert!(worst < 2e-5, "worst error {worst}");
        assert!(worst * 5.0 <= INTERVAL_MARGIN_RAD);
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
        for x in [-3.5, -3.0, -0.2, 0.0, 0.7, 2.0, 1e6] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
            assert_eq!(ceil_i64(x), x.ceil() as i64, "{x}");
        }
        assert!((fast_atan2(0.0, -1.0) - std::f64::consts::PI).abs() < 1e-5);
    }
}
