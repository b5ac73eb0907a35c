//! Ego-motion compensation: an older scan seen from where the lidar is now.
//!
//! A stack of raw scans taken while the EV drives differs from scan to scan almost
//! everywhere: the walls and parked cars shift with the EV's own motion, and a moving
//! car is a small part of that change. [`Warp::warp_into`] redraws an older scan in the
//! current lidar frame (the EV box centre and heading; the poses are the EV's own
//! odometry, the world poses the simulator reports), so that the differences of a
//! compensated stack are near zero on everything static and non-zero where something
//! moved: the other car's motion becomes its own cue (issue 14: a type ii OV that
//! stands and a type iii OV that is still on its way look alike in one scan).
//!
//! The older scan's hits are turned into points in the current frame; each pair of
//! neighbouring hits closer than [`JOIN_GAP_M`] is one piece of surface, drawn as a
//! segment into every current beam it crosses (the range where the beam meets it); a
//! single hit is drawn into its nearest beam. Each beam keeps its nearest range. A beam
//! nothing was drawn into (no older hit in that direction: a wall that came into view,
//! or open space) takes the current scan's range, so that it adds no difference.
//! Beams that read `range_max` are not hits and are never drawn.

use seg_world::Pose2;

/// Neighbouring hits of the older scan closer than this (metres, in the plane) are one
/// surface and are joined by a segment. Larger gaps are edges between objects (or a
/// surface seen so obliquely that its hits are far apart); their beams are left to the
/// fill.
pub const JOIN_GAP_M: f64 = 1.0;

/// Redraws older scans of `L` beams as seen from another lidar pose. Holds the beams'
/// directions and a buffer of points, so that a warp computes no beam angle and
/// allocates nothing (the policy driver warps `K - 1` scans every tick).
#[derive(Clone, Debug)]
pub struct Warp {
    /// `(cos, sin)` of every beam angle `i * 2 pi / L`.
    dirs: Vec<[f64; 2]>,
    /// The source scan's hits in the destination frame as `[x, y, angle, range]`
    /// (`None`: no hit): each angle computed once.
    points: Vec<Option<[f64; 4]>>,
}

impl Warp {
    /// A warp for scans of `beams` beams.
    pub fn new(beams: usize) -> Self {
        let inc = std::f64::consts::TAU / beams.max(1) as f64;
        let dirs = (0..beams)
            .map(|i| {
                let (s, c) = (i as f64 * inc).sin_cos();
                [c, s]
            })
            .collect();
        Self { dirs, points: vec![None; beams] }
    }

    /// Redraws `src` (a scan taken at lidar pose `src_pose`, world frame) as seen from
    /// `dst_pose`, into `out` (beam `i` at angle `i * 2 pi / L` of the lidar's heading).
    /// Beams nothing is drawn into take `fill[i]` (the current scan). Ranges at or
    /// above `range_max` are not hits. Every output range lies in `[range_min,
    /// range_max]`.
    ///
    /// # Panics
    /// If `src`, `fill` or `out` is not of this warp's beam count.
    #[allow(clippy::too_many_arguments)]
    pub fn warp_into(
        &mut self,
        src: &[f32],
        src_pose: &Pose2,
        dst_pose: &Pose2,
        fill: &[f32],
        range_min: f32,
        range_max: f32,
        out: &mut [f32],
    ) {
        let l = self.dirs.len();
        assert!(
            src.len() == l && fill.len() == l && out.len() == l,
            "warp of {l} beams given {} source beams, {} fill, {} out",
            src.len(),
            fill.len(),
            out.len()
        );
        if l == 0 {
            return;
        }
        out.fill(f32::INFINITY);
        let inc = std::f64::consts::TAU / l as f64;
        // The source frame in the destination frame.
        let rel = dst_pose.relative(src_pose);
        let (s, c) = rel.yaw_rad.sin_cos();
        for ((p, &r), &[ca, sa]) in self.points.iter_mut().zip(src).zip(&self.dirs) {
            *p = (r.is_finite() && r < range_max).then(|| {
                let (lx, ly) = (f64::from(r) * ca, f64::from(r) * sa);
                let (x, y) = (rel.x_m + c * lx - s * ly, rel.y_m + s * lx + c * ly);
                [x, y, y.atan2(x), x.hypot(y)]
            });
        }
        let beam = |k: i64| k.rem_euclid(l as i64) as usize;
        let mut keep = |b: usize, r: f64| {
            let r = r as f32;
            if r < out[b] {
                out[b] = r;
            }
        };
        for i in 0..l {
            let Some(a) = self.points[i] else { continue };
            let (pa, ra) = (a[2], a[3]);
            if ra > 1e-9 {
                keep(beam((pa / inc).round() as i64), ra);
            }
            // The segment to the next beam's hit (the last beam's neighbour is beam 0).
            let Some(b) = self.points[(i + 1) % l] else { continue };
            if l < 3 || (a[0] - b[0]).hypot(a[1] - b[1]) > JOIN_GAP_M {
                continue;
            }
            let span = seg_world::wrap_angle(b[2] - pa);
            // A segment that passes (nearly) through the origin has no sensible span.
            if span.abs() >= std::f64::consts::FRAC_PI_2 {
                continue;
            }
            let (lo, hi) = if span >= 0.0 { (pa, pa + span) } else { (pa + span, pa) };
            let d = [b[0] - a[0], b[1] - a[1]];
            let cross_ad = a[0] * d[1] - a[1] * d[0];
            let mut k = (lo / inc).ceil() as i64;
            while (k as f64) * inc <= hi {
                let [cu, su] = self.dirs[beam(k)];
                // The ray t * u meets a + s * d where t = (a x d) / (u x d).
                let cross_ud = cu * d[1] - su * d[0];
                if cross_ud.abs() > 1e-12 {
                    let t = cross_ad / cross_ud;
                    if t > 0.0 {
                        keep(beam(k), t);
                    }
                }
                k += 1;
            }
        }
        for (o, &f) in out.iter_mut().zip(fill) {
            *o = if o.is_finite() { o.clamp(range_min, range_max) } else { f };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Lidar, LidarConfig};
    use seg_world::Obb;

    /// A square room 20 m wide with one box in it.
    fn room() -> Vec<Obb> {
        let wall = |x: f64, y: f64, hx: f64, hy: f64| Obb::new(Pose2::new(x, y, 0.0), hx, hy);
        vec![
            wall(0.0, 10.5, 11.0, 0.5),
            wall(0.0, -10.5, 11.0, 0.5),
            wall(10.5, 0.0, 0.5, 11.0),
            wall(-10.5, 0.0, 0.5, 11.0),
            wall(4.0, 3.0, 1.0, 0.5),
        ]
    }

    fn scan(lidar: &Lidar, boxes: &[Obb], at: &Pose2) -> Vec<f32> {
        lidar.scan_boxes(boxes, at).ranges_m
    }

    fn median_abs_diff(a: &[f32], b: &[f32]) -> f32 {
        let mut d: Vec<f32> = a.iter().zip(b).map(|(x, y)| (x - y).abs()).collect();
        d.sort_by(f32::total_cmp);
        d[d.len() / 2]
    }

    #[test]
    fn a_static_world_warps_onto_the_current_scan() {
        let lidar = Lidar::new(LidarConfig::default()).unwrap();
        let world = room();
        let (p0, p1) = (Pose2::new(-2.0, -1.0, 0.1), Pose2::new(-1.4, -0.9, 0.16));
        let (s0, s1) = (scan(&lidar, &world, &p0), scan(&lidar, &world, &p1));
        let mut w = vec![0.0; s0.len()];
        Warp::new(s0.len()).warp_into(&s0, &p0, &p1, &s1, 0.0, 80.0, &mut w);
        // Raw, the EV's own motion changes most beams; warped, almost none.
        let raw = median_abs_diff(&s0, &s1);
        let warped = median_abs_diff(&w, &s1);
        assert!(raw > 0.2, "raw median difference {raw}");
        assert!(warped < 0.02, "warped median difference {warped}");
        let big = w.iter().zip(&s1).filter(|(a, b)| (*a - *b).abs() > 0.3).count();
        assert!(big <= 8, "{big} beams differ by more than 0.3 m");
    }

    #[test]
    fn the_same_pose_gives_the_scan_back() {
        let lidar = Lidar::new(LidarConfig::default()).unwrap();
        let p = Pose2::new(1.0, -2.0, 0.7);
        let s = scan(&lidar, &room(), &p);
        let mut w = vec![0.0; s.len()];
        Warp::new(s.len()).warp_into(&s, &p, &p, &vec![0.0; s.len()], 0.0, 80.0, &mut w);
        let worst = w.iter().zip(&s).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "worst {worst}");
    }

    #[test]
    fn a_moving_box_stands_out_after_the_warp() {
        let lidar = Lidar::new(LidarConfig::default()).unwrap();
        let car = |x: f64| Obb::new(Pose2::new(x, -5.0, 0.0), 2.3, 0.95);
        let before: Vec<Obb> = room().into_iter().chain([car(0.0)]).collect();
        let after: Vec<Obb> = room().into_iter().chain([car(0.6)]).collect();
        let (p0, p1) = (Pose2::new(-3.0, 0.0, 0.0), Pose2::new(-2.5, 0.0, 0.0));
        let (s0, s1) = (scan(&lidar, &before, &p0), scan(&lidar, &after, &p1));
        let mut w = vec![0.0; s0.len()];
        Warp::new(s0.len()).warp_into(&s0, &p0, &p1, &s1, 0.0, 80.0, &mut w);
        // The beams towards the car and its shadow (ahead and to the right of the EV:
        // about -60 degrees, beams near 300).
        let changed: Vec<usize> = (0..s1.len()).filter(|&i| (w[i] - s1[i]).abs() > 0.3).collect();
        assert!(!changed.is_empty(), "the moving car left no difference");
        assert!(changed.iter().all(|&i| (200..340).contains(&i)), "differences off the car: {changed:?}");
    }

    #[test]
    fn no_hit_beams_are_filled_and_ranges_clamped() {
        let src = vec![80.0f32; 8];
        let fill: Vec<f32> = (0..8).map(|i| i as f32).collect();
        let mut w = vec![0.0; 8];
        Warp::new(src.len()).warp_into(&src, &Pose2::default(), &Pose2::new(1.0, 0.0, 0.0), &fill, 0.5, 80.0, &mut w);
        assert_eq!(w, fill);
        // A hit behind the new origin at 0.2 m is clamped up to range_min.
        let mut src = vec![80.0f32; 8];
        src[0] = 1.2;
        Warp::new(src.len()).warp_into(&src, &Pose2::default(), &Pose2::new(1.0, 0.0, 0.0), &fill, 0.5, 80.0, &mut w);
        assert!((w[0] - 0.5).abs() < 1e-6, "{}", w[0]);
    }
}
