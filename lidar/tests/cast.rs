//! Ray-casting tests: analytic distances against single boxes, the EV never seeing
//! itself, the OV visible down the aisle, and agreement of the three casters.

// A test crate: its helpers (outside #[test] fns, which clippy.toml already covers) may
// unwrap too.
#![allow(clippy::unwrap_used)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use seg_lidar::fixtures::default_world;
use seg_lidar::reference::scan_boxes_parry_brute_force;
use seg_lidar::{Lidar, LidarConfig, ParryBvhScene, Scan, box_center, scan_parry_brute_force};
use seg_world::{Obb, Pose2, VehicleParams, VehicleState, World};
use std::f64::consts::PI;

const TOL_M: f64 = 1e-4;

fn lidar() -> Lidar {
    Lidar::new(LidarConfig::default()).unwrap()
}

fn deg(i: usize) -> f64 {
    (i as f64).to_radians()
}

/// Beam `i`'s signed angle in degrees, in (-180, 180].
fn signed_deg(i: usize) -> f64 {
    if i > 180 { i as f64 - 360.0 } else { i as f64 }
}

/// Checks `scan` against `expected(i)` (None = miss) for every beam, for the default
/// caster and the parry reference.
fn check_beams(boxes: &[Obb], ego: &Pose2, expected: impl Fn(usize) -> Option<f64>) {
    let l = lidar();
    let ours = l.scan_boxes(boxes, ego);
    let parry = scan_boxes_parry_brute_force(&l, boxes, ego);
    for (name, scan) in [("sector", &ours), ("parry", &parry)] {
        assert_eq!(scan.beams(), 360);
        for i in 0..360 {
            let want = expected(i).unwrap_or(80.0);
            let got = f64::from(scan.ranges_m[i]);
            assert!((got - want).abs() < TOL_M, "{name}: beam {i}: got {got}, want {want}");
        }
    }
}

#[test]
fn axis_aligned_box_straight_ahead() {
    // Near face at x = 9, |y| <= 2: beam theta hits at 9 / cos(theta) while 9 tan <= 2.
    let b = Obb::new(Pose2::new(10.0, 0.0, 0.0), 1.0, 2.0);
    check_beams(&[b], &Pose2::default(), |i| {
        let t = deg(i);
        (t.cos() > 0.0 && 9.0 * t.tan().abs() <= 2.0).then(|| 9.0 / t.cos())
    });
}

#[test]
fn axis_aligned_box_at_45_degrees() {
    // Box [9, 11]^2: the diagonal beam enters at the corner (9, 9).
    let b = Obb::from_aabb([9.0, 9.0], [11.0, 11.0]);
    let expected = |t: f64| -> Option<f64> {
        // Entry through x = 9 (y in [9, 11]) or y = 9 (x in [9, 11]).
        let (c, s) = (t.cos(), t.sin());
        if c <= 0.0 || s <= 0.0 {
            return None;
        }
        let tx = 9.0 / c;
        let ty = 9.0 / s;
        let te = tx.max(ty);
        let (x, y) = (te * c, te * s);
        (x <= 11.0 + 1e-12 && y <= 11.0 + 1e-12).then_some(te)
    };
    check_beams(&[b], &Pose2::default(), |i| expected(deg(i)));
    assert!((expected(deg(45)).unwrap() - 9.0 * 2f64.sqrt()).abs() < 1e-12);
    // The same from an EV turned by 45 degrees: its beam 0 is the diagonal.
    check_beams(&[b], &Pose2::new(0.0, 0.0, PI / 4.0), |i| expected(deg(i) + PI / 4.0));
}

#[test]
fn rotated_box_known_face_distance() {
    // A box turned by 30 degrees whose centre is 10 m out along 30 degrees: its face
    // toward the origin is 9 m away, normal to beam 30; beam 30 +- k hits it at
    // 9 / cos(k) while 9 tan(k) <= 3 (k <= 18).
    let b30 = deg(30);
    let b = Obb::new(Pose2::new(10.0 * b30.cos(), 10.0 * b30.sin(), b30), 1.0, 3.0);
    check_beams(&[b], &Pose2::default(), |i| {
        let k = (signed_deg(i) - 30.0).to_radians();
        (k.cos() > 0.0 && 9.0 * k.tan().abs() <= 3.0).then(|| 9.0 / k.cos())
    });
    let s = lidar().scan_boxes(&[b], &Pose2::default());
    assert!((f64::from(s.ranges_m[30]) - 9.0).abs() < TOL_M);
    assert_eq!(s.ranges_m[49], 80.0, "beam 49 misses");
}

#[test]
fn misses_and_out_of_range_report_range_max() {
    let l = lidar();
    let far = Obb::new(Pose2::new(100.0, 0.0, 0.3), 2.0, 2.0);
    let s = l.scan_boxes(&[far], &Pose2::default());
    assert!(s.ranges_m.iter().all(|&r| r == 80.0));
    assert!(l.scan_boxes(&[], &Pose2::new(3.0, 4.0, 1.0)).ranges_m.iter().all(|&r| r == 80.0));
    // Partly beyond range: the near face is at 79 m, hit; a box at 81 m is not.
    let edge = Obb::new(Pose2::new(80.0, 0.0, 0.0), 1.0, 1.0);
    let s = l.scan_boxes(&[edge], &Pose2::default());
    assert!((s.ranges_m[0] - 79.0).abs() < 1e-4);
    let beyond = Obb::new(Pose2::new(82.0, 0.0, 0.0), 1.0, 1.0);
    assert_eq!(l.scan_boxes(&[beyond], &Pose2::default()).ranges_m[0], 80.0);
}

#[test]
fn range_min_clamps_and_inside_reports_zero() {
    let l = Lidar::new(LidarConfig { range_min_m: 10.0, ..LidarConfig::default() }).unwrap();
    let b = Obb::new(Pose2::new(10.0, 0.0, 0.0), 1.0, 2.0);
    assert_eq!(l.scan_boxes(&[b], &Pose2::default()).ranges_m[0], 10.0);
    // An origin inside a box (only after a crash) sees 0 on every beam.
    let s = lidar().scan_boxes(&[b], &Pose2::new(10.0, 0.5, 0.2));
    assert!(s.ranges_m.iter().all(|&r| r == 0.0));
}

#[test]
fn nearest_of_several_boxes_wins() {
    let near = Obb::new(Pose2::new(5.0, 0.0, 0.0), 0.5, 0.5);
    let far = Obb::new(Pose2::new(20.0, 0.0, 0.0), 1.0, 5.0);
    let s = lidar().scan_boxes(&[far, near], &Pose2::default());
    assert!((s.ranges_m[0] - 4.5).abs() < 1e-5);
    assert!((f64::from(s.ranges_m[10]) - 19.0 / deg(10).cos()).abs() < TOL_M);
}

#[test]
fn scan_fills_the_laser_scan_layout() {
    let world = default_world(&[15, 17]).unwrap();
    let s = lidar().scan(&world, &Pose2::new(-9.0, 0.0, 0.0), &[]);
    let f = s.laser_scan_fields(0.1);
    assert_eq!(f.ranges.len(), 360);
    assert_eq!(f.angle_min, 0.0);
    assert!((f64::from(f.angle_increment) - deg(1)).abs() < 1e-7);
    assert!((f64::from(f.angle_max) - deg(359)).abs() < 1e-5);
    assert_eq!((f.range_min, f.range_max), (0.0, 80.0));
    // In the aisle every beam hits something (the lot is closed) within range.
    assert!(f.ranges.iter().all(|&r| r > 0.0 && r < 80.0));
}

fn ego_params() -> VehicleParams {
    VehicleParams::default()
}

/// Distance from a box centre to its own boundary along EV-frame angle `t`.
fn own_boundary_m(p: &VehicleParams, t: f64) -> f64 {
    let (hl, hw) = (0.5 * p.length_m, 0.5 * p.width_m);
    (hl / t.cos().abs()).min(hw / t.sin().abs())
}

#[test]
fn ev_never_sees_itself() {
    let world = default_world(&[15, 17]).unwrap();
    let p = ego_params();
    let region = world.lot().ev_start_region();
    let l = lidar();
    for (u, v) in [(0.0, 0.5), (0.5, 0.5), (1.0, 0.0), (1.0, 1.0), (0.3, 0.8)] {
        let [x, y] = region.lerp(u, v);
        let ego = Pose2::new(x, y, region.yaw_rad);
        let ov = Obb::new(Pose2::new(40.0, 0.0, PI), 2.35, 0.95);
        let s = l.scan(&world, &ego, &[ov]);
        for (i, &r) in s.ranges_m.iter().enumerate() {
            // The nearest obstacle (the end wall at a region corner) is 0.65 m off the body.
            let own = own_boundary_m(&p, deg(i));
            assert!(f64::from(r) > own + 0.3, "beam {i} at {ego:?}: {r} m, own body ends at {own} m");
        }
        // The test would notice: with the EV's own box in the set every beam reads 0.
        let own_box = Obb::new(ego, 0.5 * p.length_m, 0.5 * p.width_m);
        assert!(l.scan(&world, &ego, &[own_box]).ranges_m.iter().all(|&r| r == 0.0));
    }
    // Through the vehicle API: the EV's box centre is the origin.
    let state = VehicleState::at_rest(p.rear_axle_from_center(&Pose2::new(-9.0, 0.0, 0.0)));
    let c = box_center(&state, &p);
    assert!((c.x_m + 9.0).abs() < 1e-12 && c.y_m.abs() < 1e-12);
}

/// Beams on which the OV changes the scan (it is the nearest hit).
fn ov_beams(l: &Lidar, world: &World, ego: &Pose2, ov: &Obb) -> Vec<usize> {
    let without = l.scan(world, ego, &[]);
    let with = l.scan(world, ego, std::slice::from_ref(ov));
    (0..l.beams()).filter(|&i| with.ranges_m[i] < without.ranges_m[i]).collect()
}

#[test]
fn ov_at_the_far_end_of_the_aisle_is_visible() {
    let world = default_world(&[15, 17]).unwrap();
    let p = ego_params();
    let l = lidar();
    let ev_region = world.lot().ev_start_region();
    let ov_region = world.lot().ov_start_region();
    let ov_box = |x: f64, y: f64| Obb::new(Pose2::new(x, y, PI), 0.5 * p.length_m, 0.5 * p.width_m);

    // About 40 m: every EV start across the region (5 x 3 grid), the OV 40 m east of it
    // in the aisle, facing west, at three lateral offsets.
    let mut min40 = usize::MAX;
    for iu in 0..5 {
        for iv in 0..3 {
            let [x, y] = ev_region.lerp(f64::from(iu) / 4.0, f64::from(iv) / 2.0);
            let ego = Pose2::new(x, y, 0.0);
            for oy in [-1.25, 0.0, 1.25] {
                let ov = ov_box(x + 40.0, oy);
                let hits = ov_beams(&l, &world, &ego, &ov);
                assert!(hits.len() >= 2, "OV 40 m away hit by {hits:?} from {ego:?}");
                min40 = min40.min(hits.len());
            }
        }
    }

    // Farthest start: EV at the west end of its region, OV at the east end of its own
    // (~78 m). Whatever the lateral offsets, the OV is never invisible.
    let mut counts = Vec::new();
    for ey in [ev_region.min[1], 0.0, ev_region.max[1]] {
        for oy in [ov_region.min[1], 0.0, ov_region.max[1]] {
            let ego = Pose2::new(ev_region.min[0], ey, 0.0);
            let ov = ov_box(ov_region.max[0], oy);
            let hits = ov_beams(&l, &world, &ego, &ov);
            assert!(!hits.is_empty(), "OV at {ov:?} invisible from {ego:?}");
            counts.push(hits.len());
        }
    }
    let d = ov_region.max[0] - ev_region.min[0];
    eprintln!(
        "OV beams: >= {min40} at 40 m; at the farthest start ({d:.1} m between centres) \
         min {} max {} over 9 lateral combinations",
        counts.iter().min().unwrap(),
        counts.iter().max().unwrap()
    );
}

/// World-frame unit direction of beam `i` from `ego`.
fn beam_dir(l: &Lidar, ego: &Pose2, i: usize) -> [f64; 2] {
    let (s, c) = (ego.yaw_rad + i as f64 * l.config().angle_increment_rad()).sin_cos();
    [c, s]
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// An independent f64 reference: the nearest crossing of beam `i` with any box edge
/// (ray-segment intersection, no slabs), 0 when the origin is inside a box. Returns the
/// range (or None) and the sine of the angle between the beam and the edge it hits.
fn exact_hit(l: &Lidar, ego: &Pose2, boxes: &[Obb], i: usize) -> Option<(f64, f64)> {
    let o = [ego.x_m, ego.y_m];
    if boxes.iter().any(|b| b.contains_point(o)) {
        return Some((0.0, 1.0));
    }
    let d = beam_dir(l, ego, i);
    let mut best: Option<(f64, f64)> = None;
    for b in boxes {
        let c = b.corners();
        for k in 0..4 {
            let (p, q) = (c[k], c[(k + 1) % 4]);
            let e = [q[0] - p[0], q[1] - p[1]];
            let den = cross(d, e);
            if den == 0.0 {
                continue;
            }
            let ap = [p[0] - o[0], p[1] - o[1]];
            let t = cross(ap, e) / den;
            let s = cross(ap, d) / den;
            if t >= 0.0 && (0.0..=1.0).contains(&s) && best.is_none_or(|(bt, _)| t < bt) {
                let sin_inc = (den / e[0].hypot(e[1])).abs();
                best = Some((t, sin_inc));
            }
        }
    }
    best.filter(|&(t, _)| t <= l.config().range_max_m)
}

/// Whether beam `i` passes within `eps` of a corner of any box (a grazing beam: a hair
/// of rounding decides between the corner and what lies behind it).
fn grazes_a_corner(l: &Lidar, ego: &Pose2, boxes: &[Obb], i: usize, eps: f64) -> bool {
    let [c, s] = beam_dir(l, ego, i);
    boxes.iter().flat_map(Obb::corners).any(|[x, y]| {
        let (dx, dy) = (x - ego.x_m, y - ego.y_m);
        dx * c + dy * s > 0.0 && (dx * s - dy * c).abs() < eps
    })
}

/// Checks `scan` against [`exact_hit`] on every beam and returns how many beams needed
/// more than `TOL_M` and the largest error on the others.
///
/// `f32_world` says the caster works in f32 world coordinates (parry2d): its error then
/// grows as (coordinate rounding) / sin(incidence) at shallow hits and it may pick the
/// other side of a corner within 1e-3 m; the f64 caster gets `TOL_M` everywhere but on
/// beams within 1e-7 m of a corner.
fn check_exact(scan: &Scan, what: &str, l: &Lidar, ego: &Pose2, boxes: &[Obb], f32_world: bool) -> (usize, f64) {
    let rmax = l.config().range_max_m;
    let mut relaxed = 0;
    let mut worst = 0.0f64;
    for i in 0..scan.beams() {
        let got = f64::from(scan.ranges_m[i]);
        let (want, sin_inc) = exact_hit(l, ego, boxes, i).unwrap_or((rmax, 1.0));
        let err = (got - want).abs();
        if err < TOL_M {
            worst = worst.max(err);
            continue;
        }
        let corner_eps = if f32_world { 1e-3 } else { 1e-7 };
        if grazes_a_corner(l, ego, boxes, i, corner_eps) {
            relaxed += 1;
            continue;
        }
        let tol = if f32_world {
            let mag = ego.x_m.abs().max(ego.y_m.abs()) + want;
            let rounding = 4.0 * f64::from(f32::EPSILON) * mag;
            TOL_M + rounding / sin_inc.max(1e-9)
        } else {
            TOL_M
        };
        assert!(err < tol, "{what}: beam {i} from {ego:?}: got {got}, exact {want} (sin incidence {sin_inc})");
        relaxed += 1;
    }
    (relaxed, worst)
}

fn random_box(rng: &mut ChaCha8Rng, half_extent_m: f64) -> Obb {
    Obb::new(
        Pose2::new(
            rng.random_range(-half_extent_m..half_extent_m),
            rng.random_range(-half_extent_m..half_extent_m),
            rng.random_range(-PI..PI),
        ),
        rng.random_range(0.05..4.0),
        rng.random_range(0.05..4.0),
    )
}

#[test]
fn casters_match_the_exact_reference_on_random_boxes() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut beams_total = 0;
    let (mut relaxed_ours, mut relaxed_parry) = (0, 0);
    let (mut worst_ours, mut worst_parry) = (0.0f64, 0.0f64);
    for case in 0..300 {
        let beams = [1, 2, 7, 90, 360, 361, 1000][case % 7];
        let range_max_m = rng.random_range(5.0..100.0);
        let l = Lidar::new(LidarConfig { beams, range_max_m, range_min_m: 0.0 }).unwrap();
        let n = rng.random_range(0..40);
        let boxes: Vec<Obb> = (0..n).map(|_| random_box(&mut rng, 40.0)).collect();
        let ego = Pose2::new(rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0), rng.random_range(-4.0..4.0));
        let ours = l.scan_boxes(&boxes, &ego);
        let parry = scan_boxes_parry_brute_force(&l, &boxes, &ego);
        let (r, w) = check_exact(&ours, "sector", &l, &ego, &boxes, false);
        (relaxed_ours, worst_ours) = (relaxed_ours + r, worst_ours.max(w));
        let (r, w) = check_exact(&parry, "parry brute force", &l, &ego, &boxes, true);
        (relaxed_parry, worst_parry) = (relaxed_parry + r, worst_parry.max(w));
        beams_total += beams;
    }
    eprintln!(
        "random boxes: {beams_total} beams; beyond 1e-4 m: sector {relaxed_ours}, parry {relaxed_parry}; \
         largest other error: sector {worst_ours:.1e} m, parry {worst_parry:.1e} m"
    );
    assert!(relaxed_ours * 10_000 <= beams_total, "sector: {relaxed_ours} corner grazes");
    assert!(relaxed_parry * 1000 <= beams_total, "parry: {relaxed_parry} relaxed beams");
}

#[test]
fn all_casters_agree_in_the_lot() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let world = default_world(&[15, 17]).unwrap();
    let bvh = ParryBvhScene::new(&world);
    let l = lidar();
    let (min, max) = world.lot().bounds();
    let mut boxes: Vec<Obb> = world.obstacles().iter().map(|o| o.obb).collect();
    let statics = boxes.len();
    let (mut relaxed_ours, mut relaxed_parry) = (0, 0);
    let (mut worst_ours, mut worst_parry) = (0.0f64, 0.0f64);
    let scans = 200;
    for _ in 0..scans {
        let ego = Pose2::new(rng.random_range(min[0]..max[0]), rng.random_range(-3.5..3.5), rng.random_range(-PI..PI));
        let ov = Obb::new(
            Pose2::new(rng.random_range(min[0]..max[0]), rng.random_range(-3.0..3.0), rng.random_range(-PI..PI)),
            2.35,
            0.95,
        );
        boxes.truncate(statics);
        boxes.push(ov);
        let ours = l.scan(&world, &ego, &[ov]);
        let brute = scan_parry_brute_force(&l, &world, &ego, &[ov]);
        let tree = bvh.scan(&l, &ego, &[ov]);
        let (r, w) = check_exact(&ours, "sector", &l, &ego, &boxes, false);
        (relaxed_ours, worst_ours) = (relaxed_ours + r, worst_ours.max(w));
        for (scan, what) in [(&brute, "parry brute force"), (&tree, "parry bvh")] {
            let (r, w) = check_exact(scan, what, &l, &ego, &boxes, true);
            (relaxed_parry, worst_parry) = (relaxed_parry + r, worst_parry.max(w));
        }
        assert!(ours.ranges_m.iter().all(|r| (0.0..=80.0).contains(r)));
    }
    eprintln!(
        "lot: {} beams; beyond 1e-4 m: sector {relaxed_ours}, parry (both) {relaxed_parry}; \
         largest other error: sector {worst_ours:.1e} m, parry {worst_parry:.1e} m",
        scans * 360
    );
    assert!(relaxed_ours <= 2, "sector: {relaxed_ours} corner grazes");
    assert!(relaxed_parry <= 2 * scans * 360 / 1000, "parry: {relaxed_parry} relaxed beams");
}
