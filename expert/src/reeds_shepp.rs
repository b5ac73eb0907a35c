//! Reeds-Shepp curves: the shortest paths of a car that drives forward and backward at a
//! bounded turning radius, without obstacles (Reeds & Shepp 1990).
//!
//! The closed-form solutions are the formulas 8.1-8.11 of the paper, in the corrected form
//! that the OMPL and `PythonRobotics` implementations use. Eight base formulas are solved in
//! the normalised frame (start at the origin facing +x, unit radius) and each is
//! transformed into up to eight words:
//!
//! - *timeflip* `(x, y, phi) -> (-x, y, -phi)`: every segment drives the other way;
//! - *reflect* `(x, y, phi) -> (x, -y, -phi)`: left and right turns swap;
//! - *backwards* `(x, y, phi) -> (x cos phi + y sin phi, x sin phi - y cos phi, phi)`: the
//!   segments come in reverse order (only for the families that are not closed under it,
//!   CCC and CCSC).
//!
//! That gives the standard 48 words: CSC (8), CCC (12: C|C|C, C|CC, CC|C), CCCC (8),
//! CCSC (16) and CCSCC (4). [`candidates`] lists every word that solves a query,
//! [`shortest`] picks the shortest, [`shortest_length_m`] is the allocation-free length
//! used as the planner's non-holonomic heuristic.
//!
//! Conventions: a [`SegmentKind::Left`] segment always has steering curvature `+1/r`
//! (`dyaw / ds = +1/r` with `ds` the *signed* arc length), so reversing on a left arc
//! turns the car clockwise, exactly as the kinematic bicycle does with the wheel turned
//! left. Lengths are in metres, `length_m >= 0`, the sign lives in `gear`.

use crate::path::{Path, PathPoint};
use seg_world::{Gear, Pose2, wrap_angle};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

/// Tolerance of the closed-form solutions on the sign of a normalised length.
const ZERO: f64 = 10.0 * f64::EPSILON;
/// Normalised segments shorter than this are dropped from a word.
const MIN_SEGMENT: f64 = 1e-10;

/// The shape of one segment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SegmentKind {
    /// Arc at full lock to the left (curvature `+1/r`).
    Left,
    Straight,
    /// Arc at full lock to the right (curvature `-1/r`).
    Right,
}

impl SegmentKind {
    /// `+1` left, `0` straight, `-1` right: the curvature in units of `1/r`.
    pub fn turn_sign(self) -> f64 {
        match self {
            SegmentKind::Left => 1.0,
            SegmentKind::Straight => 0.0,
            SegmentKind::Right => -1.0,
        }
    }

    fn mirrored(self) -> Self {
        match self {
            SegmentKind::Left => SegmentKind::Right,
            SegmentKind::Straight => SegmentKind::Straight,
            SegmentKind::Right => SegmentKind::Left,
        }
    }
}

/// One segment of a Reeds-Shepp path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RsSegment {
    pub kind: SegmentKind,
    pub gear: Gear,
    /// Arc length, metres, `>= 0`.
    pub length_m: f64,
}

impl RsSegment {
    /// Arc length with the gear's sign (negative when reversing).
    pub fn signed_length_m(&self) -> f64 {
        self.gear.sign() * self.length_m
    }

    /// Steering curvature `dyaw / d(signed s)` on this segment, 1/m.
    pub fn curvature_1pm(&self, radius_m: f64) -> f64 {
        self.kind.turn_sign() / radius_m
    }
}

/// A Reeds-Shepp path: up to five segments, in driving order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RsPath {
    pub segments: Vec<RsSegment>,
    /// Total arc length, metres (sum of the segment lengths).
    pub length_m: f64,
}

/// One sample of a sampled path: rear-axle pose, gear and steering curvature (1/m) of the
/// motion that leads into it (for the first sample: of the first segment).
pub type PathSample = (Pose2, Gear, f64);

/// The pose reached from `pose` after `signed_length_m` of arc (negative = reversing) at
/// constant steering curvature `curvature_1pm` (exact, circular arc or straight line).
pub fn advance(pose: &Pose2, curvature_1pm: f64, signed_length_m: f64) -> Pose2 {
    let dyaw = curvature_1pm * signed_length_m;
    let (s0, c0) = pose.yaw_rad.sin_cos();
    if dyaw.abs() < 1e-9 {
        // Second-order expansion of the arc: exact to ~1e-18 m for |dyaw| < 1e-9.
        let (sm, cm) = (pose.yaw_rad + 0.5 * dyaw).sin_cos();
        return Pose2::new(
            pose.x_m + cm * signed_length_m,
            pose.y_m + sm * signed_length_m,
            wrap_angle(pose.yaw_rad + dyaw),
        );
    }
    let (s1, c1) = (pose.yaw_rad + dyaw).sin_cos();
    Pose2::new(
        pose.x_m + (s1 - s0) / curvature_1pm,
        pose.y_m + (c0 - c1) / curvature_1pm,
        wrap_angle(pose.yaw_rad + dyaw),
    )
}

impl RsPath {
    /// The pose at the end of the path driven from `start` with turning radius `radius_m`.
    pub fn end_pose(&self, start: &Pose2, radius_m: f64) -> Pose2 {
        self.segments.iter().fold(*start, |p, s| advance(&p, s.curvature_1pm(radius_m), s.signed_length_m()))
    }

    /// Number of gear changes along the path.
    pub fn cusp_count(&self) -> usize {
        self.segments.windows(2).filter(|w| w[0].gear != w[1].gear).count()
    }

    /// Total length driven in reverse, metres.
    pub fn reverse_length_m(&self) -> f64 {
        self.segments.iter().filter(|s| s.gear == Gear::Reverse).map(|s| s.length_m).sum()
    }

    /// Total length on arcs, metres.
    pub fn turning_length_m(&self) -> f64 {
        self.segments.iter().filter(|s| s.kind != SegmentKind::Straight).map(|s| s.length_m).sum()
    }

    /// Samples the path from `start`: the start pose, then every segment cut into equal
    /// steps of at most `step_m` (each segment's end pose is a sample). Consecutive samples
    /// are never further apart than `step_m` along the path. A non-positive or non-finite
    /// `step_m` is replaced by 0.1 m.
    pub fn sample(&self, start: &Pose2, radius_m: f64, step_m: f64) -> Vec<PathSample> {
        let step_m = if step_m.is_finite() && step_m > 0.0 { step_m } else { 0.1 };
        let mut out = Vec::with_capacity((self.length_m / step_m) as usize + self.segments.len() + 1);
        let first = self.segments.first().map_or((Gear::Forward, 0.0), |s| (s.gear, s.curvature_1pm(radius_m)));
        out.push((*start, first.0, first.1));
        let mut p0 = *start;
        for seg in &self.segments {
            let kappa = seg.curvature_1pm(radius_m);
            let n = ((seg.length_m / step_m).ceil() as usize).max(1);
            let ds = seg.signed_length_m() / n as f64;
            for k in 1..=n {
                out.push((advance(&p0, kappa, ds * k as f64), seg.gear, kappa));
            }
            p0 = advance(&p0, kappa, seg.signed_length_m());
        }
        out
    }

    /// A cursor for poses at arbitrary arc lengths along the path (O(segments) per pose,
    /// one `sin_cos`), for checks that stop at the first hit.
    pub fn poser(&self, start: &Pose2, radius_m: f64) -> RsPoser {
        let mut starts = [(*start, 0.0, 0.0, 0.0); 5];
        let mut p = *start;
        let mut s0 = 0.0;
        for (i, seg) in self.segments.iter().take(5).enumerate() {
            let kappa = seg.curvature_1pm(radius_m);
            starts[i] = (p, s0, kappa, seg.gear.sign());
            p = advance(&p, kappa, seg.signed_length_m());
            s0 += seg.length_m;
        }
        RsPoser { starts, n: self.segments.len().min(5), end: p, length_m: s0 }
    }

    /// The path as a [`Path`] sampled at most `step_m` apart, arc length from 0.
    pub fn to_path(&self, start: &Pose2, radius_m: f64, step_m: f64) -> Path {
        let mut path = Path::default();
        append_samples(&mut path, &self.sample(start, radius_m, step_m));
        path
    }
}

/// Poses along an [`RsPath`] by arc length (see [`RsPath::poser`]).
#[derive(Clone, Copy, Debug)]
pub struct RsPoser {
    /// Per segment: start pose, start arc length, curvature, gear sign.
    starts: [(Pose2, f64, f64, f64); 5],
    n: usize,
    end: Pose2,
    length_m: f64,
}

impl RsPoser {
    /// Total length, metres.
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// The pose `s_m` metres along the path (clamped to the path).
    pub fn pose_at(&self, s_m: f64) -> Pose2 {
        if s_m >= self.length_m || self.n == 0 {
            return if self.n == 0 { self.starts[0].0 } else { self.end };
        }
        let mut i = 0;
        while i + 1 < self.n && self.starts[i + 1].1 <= s_m {
            i += 1;
        }
        let (p, s0, kappa, sign) = self.starts[i];
        advance(&p, kappa, sign * (s_m - s0).max(0.0))
    }
}

/// Appends samples to a path, accumulating `s_m` from the distance along each step (exact
/// for arcs, from the yaw change). When `path` is not empty the first sample is taken to
/// be its last point and is skipped.
pub(crate) fn append_samples(path: &mut Path, samples: &[PathSample]) {
    let skip = usize::from(!path.points.is_empty());
    for &(pose, gear, kappa) in samples.iter().skip(skip) {
        let s_m = match path.points.last() {
            None => 0.0,
            Some(prev) => prev.s_m + arc_between(&prev.pose, &pose, kappa),
        };
        path.points.push(PathPoint { pose, gear, curvature_1pm: kappa, s_m });
    }
}

/// Arc length between two poses on one arc of curvature `kappa`.
fn arc_between(a: &Pose2, b: &Pose2, kappa: f64) -> f64 {
    let chord = a.distance(b);
    let dyaw = wrap_angle(b.yaw_rad - a.yaw_rad).abs();
    if kappa.abs() < 1e-12 || dyaw < 1e-9 { chord } else { dyaw / kappa.abs() }
}

/// A word in the normalised frame: up to five `(kind, signed length)` pairs.
#[derive(Clone, Copy, Debug)]
struct Word {
    kinds: [SegmentKind; 5],
    lens: [f64; 5],
    n: usize,
}

impl Word {
    fn new(segs: &[(SegmentKind, f64)]) -> Self {
        let mut w = Word { kinds: [SegmentKind::Straight; 5], lens: [0.0; 5], n: segs.len() };
        for (i, &(k, l)) in segs.iter().enumerate() {
            w.kinds[i] = k;
            w.lens[i] = l;
        }
        w
    }

    fn length(&self) -> f64 {
        self.lens[..self.n].iter().map(|l| l.abs()).sum()
    }

    fn timeflipped(mut self) -> Self {
        for l in &mut self.lens[..self.n] {
            *l = -*l;
        }
        self
    }

    fn reflected(mut self) -> Self {
        for k in &mut self.kinds[..self.n] {
            *k = k.mirrored();
        }
        self
    }

    fn reversed(mut self) -> Self {
        self.kinds[..self.n].reverse();
        self.lens[..self.n].reverse();
        self
    }

    fn to_path(self, radius_m: f64) -> RsPath {
        let segments: Vec<RsSegment> = (0..self.n)
            .filter(|&i| self.lens[i].abs() > MIN_SEGMENT)
            .map(|i| RsSegment {
                kind: self.kinds[i],
                gear: if self.lens[i] >= 0.0 { Gear::Forward } else { Gear::Reverse },
                length_m: self.lens[i].abs() * radius_m,
            })
            .collect();
        let length_m = segments.iter().map(|s| s.length_m).sum();
        RsPath { segments, length_m }
    }
}

/// Wraps into `(-pi, pi]`; fast for the small multiples of pi the formulas produce.
fn m2pi(a: f64) -> f64 {
    if a > PI {
        let b = a - 2.0 * PI;
        if b > PI { wrap_angle(a) } else { b }
    } else if a <= -PI {
        let b = a + 2.0 * PI;
        if b <= -PI { wrap_angle(a) } else { b }
    } else {
        a
    }
}

fn polar(x: f64, y: f64) -> (f64, f64) {
    (x.hypot(y), y.atan2(x))
}

/// Sines and cosines the helper of formulas 8.7 / 8.8 needs: of `u`, of `delta = u - v`
/// and the cosine of `v` (the callers know them in closed form).
#[derive(Clone, Copy)]
struct TauOmegaTrig {
    su: f64,
    cu: f64,
    sd: f64,
    cd: f64,
    cv: f64,
}

/// Helper of formulas 8.7 / 8.8.
fn tau_omega(u: f64, v: f64, trig: TauOmegaTrig, xi: f64, eta: f64, phi: f64) -> (f64, f64) {
    let TauOmegaTrig { su, cu, sd, cd, cv } = trig;
    let a = su - sd;
    let b = cu - cd - 1.0;
    let t1 = (eta * a - xi * b).atan2(xi * a + eta * b);
    let t2 = 2.0 * (cd - cv - cu) + 3.0;
    let tau = if t2 < 0.0 { m2pi(t1 + PI) } else { m2pi(t1) };
    (tau, m2pi(tau - u + v - phi))
}

/// Formula 8.1: L+ S+ L+.
fn lp_sp_lp(x: f64, y: f64, phi: f64, sp: f64, cp: f64) -> Option<Word> {
    let (u, t) = polar(x - sp, y - 1.0 + cp);
    let v = m2pi(phi - t);
    (t >= -ZERO && v >= -ZERO)
        .then(|| Word::new(&[(SegmentKind::Left, t), (SegmentKind::Straight, u), (SegmentKind::Left, v)]))
}

/// Formula 8.2: L+ S+ R+.
fn lp_sp_rp(x: f64, y: f64, phi: f64, sp: f64, cp: f64) -> Option<Word> {
    let (r1, t1) = polar(x + sp, y - 1.0 - cp);
    let r1sq = r1 * r1;
    if r1sq < 4.0 {
        return None;
    }
    let u = (r1sq - 4.0).sqrt();
    let t = m2pi(t1 + 2.0f64.atan2(u));
    let v = m2pi(t - phi);
    (t >= -ZERO && v >= -ZERO)
        .then(|| Word::new(&[(SegmentKind::Left, t), (SegmentKind::Straight, u), (SegmentKind::Right, v)]))
}

/// Formulas 8.3 / 8.4: L+ R- L (the last arc in either direction).
fn lp_rm_l(x: f64, y: f64, phi: f64, sp: f64, cp: f64) -> Option<Word> {
    let (r, theta) = polar(x - sp, y - 1.0 + cp);
    if r > 4.0 {
        return None;
    }
    let u = -2.0 * (0.25 * r).asin();
    let t = m2pi(theta + 0.5 * u + PI);
    let v = m2pi(phi - t + u);
    (t >= -ZERO && u <= ZERO)
        .then(|| Word::new(&[(SegmentKind::Left, t), (SegmentKind::Right, u), (SegmentKind::Left, v)]))
}

/// Formula 8.7: L+ R+u L-u R-.
fn lp_rup_lum_rm(x: f64, y: f64, phi: f64, sp: f64, cp: f64) -> Option<Word> {
    let xi = x + sp;
    let eta = y - 1.0 - cp;
    let rho = 0.25 * (2.0 + xi.hypot(eta));
    if rho > 1.0 {
        return None;
    }
    let u = rho.acos();
    // u in [0, pi/3] (rho >= 1/2): delta = 2u, cos v = cos u.
    let su = (1.0 - rho * rho).max(0.0).sqrt();
    let trig = TauOmegaTrig { su, cu: rho, sd: 2.0 * su * rho, cd: 2.0 * rho * rho - 1.0, cv: rho };
    let (t, v) = tau_omega(u, -u, trig, xi, eta, phi);
    (t >= -ZERO && v <= ZERO).then(|| {
        Word::new(&[(SegmentKind::Left, t), (SegmentKind::Right, u), (SegmentKind::Left, -u), (SegmentKind::Right, v)])
    })
}

/// Formula 8.8: L+ R-u L-u R+.
fn lp_rum_lum_rp(x: f64, y: f64, phi: f64, sp: f64, cp: f64) -> Option<Word> {
    let xi = x + sp;
    let eta = y - 1.0 - cp;
    let rho = (20.0 - xi * xi - eta * eta) / 16.0;
    if !(0.0..=1.0).contains(&rho) {
        return None;
    }
    let u = -rho.acos();
    if u < -FRAC_PI_2 {
        return None;
    }
    // u in [-pi/2, 0]: delta = 0, cos v = cos u.
    let su = -(1.0 - rho * rho).max(0.0).sqrt();
    let trig = TauOmegaTrig { su, cu: rho, sd: 0.0, cd: 1.0, cv: rho };
    let (t, v) = tau_omega(u, u, trig, xi, eta, phi);
    (t >= -ZERO && v >= -ZERO).then(|| {
        Word::new(&[(SegmentKind::Left, t), (SegmentKind::Right, u), (SegmentKind::Left, u), (SegmentKind::Right, v)])
    })
}

/// Formula 8.9: L+ R-(pi/2) S- L-.
fn lp_rm_sm_lm(x: f64, y: f64, phi: f64, sp: f64, cp: f64) -> Option<Word> {
    let (rho, theta) = polar(x - sp, y - 1.0 + cp);
    if rho < 2.0 {
        return None;
    }
    let r = (rho * rho - 4.0).sqrt();
    let u = 2.0 - r;
    let t = m2pi(theta + r.atan2(-2.0));
    let v = m2pi(phi - FRAC_PI_2 - t);
    (t >= -ZERO && u <= ZERO && v <= ZERO).then(|| {
        Word::new(&[
            (SegmentKind::Left, t),
            (SegmentKind::Right, -FRAC_PI_2),
            (SegmentKind::Straight, u),
            (SegmentKind::Left, v),
        ])
    })
}

/// Formula 8.10: L+ R-(pi/2) S- R-.
fn lp_rm_sm_rm(x: f64, y: f64, phi: f64, sp: f64, cp: f64) -> Option<Word> {
    let xi = x + sp;
    let eta = y - 1.0 - cp;
    let (rho, theta) = polar(-eta, xi);
    if rho < 2.0 {
        return None;
    }
    let t = theta;
    let u = 2.0 - rho;
    let v = m2pi(t + FRAC_PI_2 - phi);
    (t >= -ZERO && u <= ZERO && v <= ZERO).then(|| {
        Word::new(&[
            (SegmentKind::Left, t),
            (SegmentKind::Right, -FRAC_PI_2),
            (SegmentKind::Straight, u),
            (SegmentKind::Right, v),
        ])
    })
}

/// Formula 8.11: L+ R-(pi/2) S- L-(pi/2) R+.
fn lp_rm_s_lm_rp(x: f64, y: f64, phi: f64, sp: f64, cp: f64) -> Option<Word> {
    let xi = x + sp;
    let eta = y - 1.0 - cp;
    let (rho, _) = polar(xi, eta);
    if rho < 2.0 {
        return None;
    }
    let u = 4.0 - (rho * rho - 4.0).sqrt();
    if u > ZERO {
        return None;
    }
    let t = m2pi(((4.0 - u) * xi - 2.0 * eta).atan2(-2.0 * xi + (u - 4.0) * eta));
    let v = m2pi(t - phi);
    (t >= -ZERO && v >= -ZERO).then(|| {
        Word::new(&[
            (SegmentKind::Left, t),
            (SegmentKind::Right, -FRAC_PI_2),
            (SegmentKind::Straight, u),
            (SegmentKind::Left, -FRAC_PI_2),
            (SegmentKind::Right, v),
        ])
    })
}

/// A base formula: `(x, y, phi, sin phi, cos phi)` to its word, if it solves the query.
type Formula = fn(f64, f64, f64, f64, f64) -> Option<Word>;

/// The base formulas and whether their family needs the *backwards* variant.
const FORMULAS: [(Formula, bool); 8] = [
    (lp_sp_lp, false),
    (lp_sp_rp, false),
    (lp_rm_l, true),
    (lp_rup_lum_rm, false),
    (lp_rum_lum_rp, false),
    (lp_rm_sm_lm, true),
    (lp_rm_sm_rm, true),
    (lp_rm_s_lm_rp, false),
];

/// Calls `f` with every word that solves the normalised query `(x, y, phi)`.
fn for_each_word(x: f64, y: f64, phi: f64, mut f: impl FnMut(&Word)) {
    let (sp, cp) = phi.sin_cos();
    let xb = x * cp + y * sp;
    let yb = x * sp - y * cp;
    for (formula, backwards) in FORMULAS {
        let mut variants = |x: f64, y: f64, reverse: bool| {
            let run = |w: Word| if reverse { w.reversed() } else { w };
            if let Some(w) = formula(x, y, phi, sp, cp) {
                f(&run(w));
            }
            if let Some(w) = formula(-x, y, -phi, -sp, cp) {
                f(&run(w.timeflipped()));
            }
            if let Some(w) = formula(x, -y, -phi, -sp, cp) {
                f(&run(w.reflected()));
            }
            if let Some(w) = formula(-x, -y, phi, sp, cp) {
                f(&run(w.timeflipped().reflected()));
            }
        };
        variants(x, y, false);
        if backwards {
            variants(xb, yb, true);
        }
    }
}

/// The query `goal` seen from `start`, normalised by `radius_m`.
fn normalised(start: &Pose2, goal: &Pose2, radius_m: f64) -> (f64, f64, f64) {
    let rel = start.relative(goal);
    (rel.x_m / radius_m, rel.y_m / radius_m, rel.yaw_rad)
}

fn valid_query(start: &Pose2, goal: &Pose2, radius_m: f64) -> bool {
    let finite = |p: &Pose2| p.x_m.is_finite() && p.y_m.is_finite() && p.yaw_rad.is_finite();
    radius_m.is_finite() && radius_m > 0.0 && finite(start) && finite(goal)
}

/// Every Reeds-Shepp word that drives from `start` to `goal` at turning radius `radius_m`
/// (unsorted, possibly with equal-length duplicates). Empty for an invalid query
/// (non-finite poses, non-positive radius).
pub fn candidates(start: &Pose2, goal: &Pose2, radius_m: f64) -> Vec<RsPath> {
    if !valid_query(start, goal, radius_m) {
        return Vec::new();
    }
    let (x, y, phi) = normalised(start, goal, radius_m);
    let mut out = Vec::with_capacity(24);
    for_each_word(x, y, phi, |w| out.push(w.to_path(radius_m)));
    out
}

/// The shortest Reeds-Shepp path from `start` to `goal`; `None` only for an invalid query.
pub fn shortest(start: &Pose2, goal: &Pose2, radius_m: f64) -> Option<RsPath> {
    if !valid_query(start, goal, radius_m) {
        return None;
    }
    let (x, y, phi) = normalised(start, goal, radius_m);
    let mut best: Option<Word> = None;
    for_each_word(x, y, phi, |w| {
        if best.is_none_or(|b| w.length() < b.length()) {
            best = Some(*w);
        }
    });
    best.map(|w| w.to_path(radius_m))
}

/// Length of the shortest path, metres, without building it (`f64::INFINITY` for an
/// invalid query). Allocation-free: this is the planner's non-holonomic heuristic.
pub fn shortest_length_m(start: &Pose2, goal: &Pose2, radius_m: f64) -> f64 {
    if !valid_query(start, goal, radius_m) {
        return f64::INFINITY;
    }
    let (x, y, phi) = normalised(start, goal, radius_m);
    let mut best = f64::INFINITY;
    for_each_word(x, y, phi, |w| best = best.min(w.length()));
    best * radius_m
}

/// A planner's cost of a path: arc length times `forward_factor` or `reverse_factor`,
/// plus `turn_cost_per_m` per metre on arcs and `gear_switch_cost_m` per cusp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostModel {
    pub forward_factor: f64,
    pub reverse_factor: f64,
    pub gear_switch_cost_m: f64,
    pub turn_cost_per_m: f64,
}

impl CostModel {
    /// Pure length: every word costs its length.
    pub const LENGTH: CostModel =
        CostModel { forward_factor: 1.0, reverse_factor: 1.0, gear_switch_cost_m: 0.0, turn_cost_per_m: 0.0 };

    /// The cost of `path`, driven after motion in gear `before` (a first segment in the
    /// other gear is one more cusp).
    pub fn cost(&self, path: &RsPath, before: Option<Gear>) -> f64 {
        let mut cost = 0.0;
        let mut gear = before;
        for s in &path.segments {
            if gear.is_some_and(|g| g != s.gear) {
                cost += self.gear_switch_cost_m;
            }
            gear = Some(s.gear);
            let factor = if s.gear == Gear::Reverse { self.reverse_factor } else { self.forward_factor };
            cost += s.length_m * factor;
            if s.kind != SegmentKind::Straight {
                cost += self.turn_cost_per_m * s.length_m;
            }
        }
        cost
    }

    fn word_cost(&self, w: &Word, radius_m: f64, before: Option<Gear>) -> f64 {
        let mut cost = 0.0;
        let mut sign = before.map(Gear::sign);
        for i in 0..w.n {
            let l = w.lens[i];
            if l.abs() <= MIN_SEGMENT {
                continue;
            }
            let si = l.signum();
            if sign.is_some_and(|s| s != si) {
                cost += self.gear_switch_cost_m;
            }
            sign = Some(si);
            let len = l.abs() * radius_m;
            cost += len * if si < 0.0 { self.reverse_factor } else { self.forward_factor };
            if w.kinds[i] != SegmentKind::Straight {
                cost += self.turn_cost_per_m * len;
            }
        }
        cost
    }
}

/// The least [`CostModel`] cost over all Reeds-Shepp words from `start` to `goal`
/// (allocation-free; `f64::INFINITY` for an invalid query). With
/// [`CostModel::LENGTH`] this is [`shortest_length_m`].
pub fn cheapest_cost(start: &Pose2, goal: &Pose2, radius_m: f64, model: &CostModel, before: Option<Gear>) -> f64 {
    if !valid_query(start, goal, radius_m) {
        return f64::INFINITY;
    }
    let (x, y, phi) = normalised(start, goal, radius_m);
    let mut best = f64::INFINITY;
    for_each_word(x, y, phi, |w| best = best.min(model.word_cost(w, radius_m, before)));
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const R: f64 = 4.0;

    fn assert_reaches(path: &RsPath, start: &Pose2, goal: &Pose2, r: f64) {
        let end = path.end_pose(start, r);
        assert!(
            end.distance(goal) < 1e-6 && end.yaw_error(goal) < 1e-6,
            "{path:?} from {start:?} ends at {end:?}, not {goal:?}"
        );
    }

    fn queries() -> Vec<(Pose2, Pose2)> {
        let mut q = Vec::new();
        let starts = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(3.0, -2.0, 1.1), Pose2::new(-7.0, 4.0, -2.5)];
        for s in starts {
            for i in 0..12 {
                for j in 0..12 {
                    let a = f64::from(i) * 0.53;
                    let d = 0.3 + f64::from(j) * 1.7;
                    let yaw = f64::from(i * 7 + j * 3) * 0.37 - 3.0;
                    q.push((s, Pose2::new(s.x_m + d * a.cos(), s.y_m + d * a.sin(), yaw)));
                }
            }
        }
        q
    }

    fn word_name(p: &RsPath) -> String {
        use std::fmt::Write;
        p.segments.iter().fold(String::new(), |mut out, s| {
            let k = match s.kind {
                SegmentKind::Left => 'L',
                SegmentKind::Straight => 'S',
                SegmentKind::Right => 'R',
            };
            let _ = write!(out, "{k}{}", if s.gear == Gear::Forward { '+' } else { '-' });
            out
        })
    }

    #[test]
    fn all_48_words_occur_and_each_is_optimal_somewhere() {
        let mut words = std::collections::HashSet::new();
        let mut optimal = std::collections::HashSet::new();
        let o = Pose2::new(0.0, 0.0, 0.0);
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % 1_000_000) as f64 / 1e6
        };
        for _ in 0..100_000 {
            let g = Pose2::new(rnd() * 12.0 - 6.0, rnd() * 12.0 - 6.0, rnd() * 2.0 * PI - PI);
            for c in candidates(&o, &g, 1.0) {
                words.insert(word_name(&c));
            }
            optimal.insert(word_name(&shortest(&o, &g, 1.0).expect("path")));
        }
        assert_eq!(words.len(), 48, "{words:?}");
        assert_eq!(optimal.len(), 48, "{optimal:?}");
    }

    #[test]
    fn every_candidate_ends_at_the_goal() {
        for (s, g) in queries() {
            let cands = candidates(&s, &g, R);
            assert!(!cands.is_empty(), "no candidate for {s:?} -> {g:?}");
            for c in &cands {
                assert_reaches(c, &s, &g, R);
                assert!(c.segments.len() <= 5);
                let sum: f64 = c.segments.iter().map(|x| x.length_m).sum();
                assert!((sum - c.length_m).abs() < 1e-9);
                assert!(c.segments.iter().all(|x| x.length_m > 0.0));
            }
        }
    }

    #[test]
    fn shortest_is_never_longer_than_any_candidate() {
        for (s, g) in queries() {
            let best = shortest(&s, &g, R).expect("valid query");
            assert_reaches(&best, &s, &g, R);
            for c in candidates(&s, &g, R) {
                assert!(best.length_m <= c.length_m + 1e-9);
            }
            assert!((shortest_length_m(&s, &g, R) - best.length_m).abs() < 1e-9);
            // Never shorter than the straight-line distance.
            assert!(best.length_m >= s.distance(&g) - 1e-9);
        }
    }

    #[test]
    fn hand_checked_lengths() {
        let o = Pose2::new(0.0, 0.0, 0.0);
        // Straight line forward and in reverse: the Euclidean distance is a lower bound.
        let fwd = shortest(&o, &Pose2::new(7.5, 0.0, 0.0), R).expect("path");
        assert!((fwd.length_m - 7.5).abs() < 1e-9);
        assert_eq!(fwd.segments.len(), 1);
        assert_eq!((fwd.segments[0].kind, fwd.segments[0].gear), (SegmentKind::Straight, Gear::Forward));
        let rev = shortest(&o, &Pose2::new(-3.0, 0.0, 0.0), R).expect("path");
        assert!((rev.length_m - 3.0).abs() < 1e-9);
        assert_eq!((rev.segments[0].kind, rev.segments[0].gear), (SegmentKind::Straight, Gear::Reverse));
        // A quarter circle to the left: |dyaw| * r is a lower bound (every segment turns
        // at most 1/r per metre), reached by the arc itself.
        let q = shortest(&o, &Pose2::new(R, R, FRAC_PI_2), R).expect("path");
        assert!((q.length_m - FRAC_PI_2 * R).abs() < 1e-9, "{q:?}");
        assert_eq!((q.segments[0].kind, q.segments[0].gear), (SegmentKind::Left, Gear::Forward));
        // A quarter circle in reverse with the wheel turned left (yaw decreases).
        let qr = shortest(&o, &Pose2::new(-R, R, -FRAC_PI_2), R).expect("path");
        assert!((qr.length_m - FRAC_PI_2 * R).abs() < 1e-9, "{qr:?}");
        assert_eq!(qr.segments.len(), 1);
        assert_eq!((qr.segments[0].kind, qr.segments[0].gear), (SegmentKind::Left, Gear::Reverse));
        // U-turn into the lane 2r to the left: a half circle, pi r (same lower bound).
        let u = shortest(&o, &Pose2::new(0.0, 2.0 * R, PI), R).expect("path");
        assert!((u.length_m - PI * R).abs() < 1e-9, "{u:?}");
        // Straight, then a quarter turn: Dubins' L S, which no shorter word beats.
        let ls = shortest(&o, &Pose2::new(5.0 + R, R, FRAC_PI_2), R).expect("path");
        assert!((ls.length_m - (5.0 + FRAC_PI_2 * R)).abs() < 1e-9, "{ls:?}");
        // Same pose: zero length.
        let z = shortest(&o, &o, R).expect("path");
        assert!(z.length_m < 1e-9 && z.segments.is_empty());
    }

    #[test]
    fn cheapest_cost_matches_the_candidates() {
        let model =
            CostModel { forward_factor: 1.2, reverse_factor: 2.0, gear_switch_cost_m: 3.0, turn_cost_per_m: 0.5 };
        for (s, g) in queries().into_iter().step_by(7) {
            for before in [None, Some(Gear::Forward), Some(Gear::Reverse)] {
                let best = candidates(&s, &g, R).iter().map(|c| model.cost(c, before)).fold(f64::INFINITY, f64::min);
                let fast = cheapest_cost(&s, &g, R, &model, before);
                assert!((best - fast).abs() < 1e-9, "{best} vs {fast}");
            }
            let l = cheapest_cost(&s, &g, R, &CostModel::LENGTH, None);
            assert!((l - shortest_length_m(&s, &g, R)).abs() < 1e-9);
        }
        // A pure reverse of 3 m after forward motion: 3 * 2 + one cusp.
        let o = Pose2::new(0.0, 0.0, 0.0);
        let c = cheapest_cost(&o, &Pose2::new(-3.0, 0.0, 0.0), R, &model, Some(Gear::Forward));
        assert!((c - 9.0).abs() < 1e-9, "{c}");
        // 5 m forward: 5 * 1.2.
        let c = cheapest_cost(&o, &Pose2::new(5.0, 0.0, 0.0), R, &model, None);
        assert!((c - 6.0).abs() < 1e-9, "{c}");
    }

    #[test]
    fn invalid_queries_give_nothing() {
        let o = Pose2::new(0.0, 0.0, 0.0);
        assert!(shortest(&o, &Pose2::new(f64::NAN, 0.0, 0.0), R).is_none());
        assert!(candidates(&o, &Pose2::new(1.0, 0.0, 0.0), 0.0).is_empty());
        assert!(shortest_length_m(&o, &o, -1.0).is_infinite());
    }

    #[test]
    fn sampling_is_dense_and_ends_at_the_goal() {
        let s = Pose2::new(1.0, 2.0, 0.4);
        let g = Pose2::new(-3.0, 6.0, -2.0);
        let p = shortest(&s, &g, R).expect("path");
        let samples = p.sample(&s, R, 0.1);
        assert_eq!(samples[0].0, s);
        let last = samples.last().expect("samples").0;
        assert!(last.distance(&g) < 1e-6 && last.yaw_error(&g) < 1e-6);
        for w in samples.windows(2) {
            assert!(w[0].0.distance(&w[1].0) <= 0.1 + 1e-9);
        }
        let path = p.to_path(&s, R, 0.1);
        assert!((path.length_m() - p.length_m).abs() < 1e-6, "{} vs {}", path.length_m(), p.length_m);
        assert_eq!(path.cusp_count(), p.cusp_count());
        for w in path.points.windows(2) {
            assert!(w[1].s_m > w[0].s_m);
        }
    }

    proptest! {
        #[test]
        fn shortest_exists_and_reaches_the_goal(
            x in -30.0f64..30.0, y in -30.0f64..30.0, yaw in -PI..PI,
            sx in -5.0f64..5.0, sy in -5.0f64..5.0, syaw in -PI..PI, r in 1.0f64..8.0,
        ) {
            let s = Pose2::new(sx, sy, syaw);
            let g = Pose2::new(x, y, yaw);
            let p = shortest(&s, &g, r).expect("a Reeds-Shepp path always exists");
            let end = p.end_pose(&s, r);
            prop_assert!(end.distance(&g) < 1e-6 && end.yaw_error(&g) < 1e-6, "{:?} -> {:?}", p, end);
            for c in candidates(&s, &g, r) {
                let e = c.end_pose(&s, r);
                prop_assert!(e.distance(&g) < 1e-6 && e.yaw_error(&g) < 1e-6);
                prop_assert!(p.length_m <= c.length_m + 1e-9);
            }
        }

        #[test]
        fn reflection_and_time_reversal_preserve_the_length(
            x in -20.0f64..20.0, y in -20.0f64..20.0, yaw in -PI..PI, r in 1.0f64..8.0,
        ) {
            let o = Pose2::new(0.0, 0.0, 0.0);
            let g = Pose2::new(x, y, yaw);
            let l = shortest_length_m(&o, &g, r);
            // Mirror about the x axis: left and right swap.
            let mirrored = shortest_length_m(&o, &Pose2::new(x, -y, -yaw), r);
            // Time flip: the same path driven in the other gear.
            let flipped = shortest_length_m(&o, &Pose2::new(-x, y, -yaw), r);
            // Time reversal: from the goal back to the start.
            let back = shortest_length_m(&g, &o, r);
            prop_assert!((l - mirrored).abs() < 1e-7, "{} vs mirrored {}", l, mirrored);
            prop_assert!((l - flipped).abs() < 1e-7, "{} vs flipped {}", l, flipped);
            prop_assert!((l - back).abs() < 1e-7, "{} vs reversed {}", l, back);
        }
    }
}
