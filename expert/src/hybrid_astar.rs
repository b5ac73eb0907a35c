//! Hybrid A* (Dolgov, Thrun, Montemerlo & Diebel 2010) over the rear-axle state
//! `(x, y, yaw, gear)`, with a Reeds-Shepp analytic expansion.
//!
//! - **Motion primitives**: forward and reverse arcs of `primitive_length_m` at
//!   `steer_count` steering angles spread over `[-s, s]`, `s = steer_fraction * max
//!   steer` (headroom for the tracker), integrated exactly and precomputed once in the
//!   car's frame.
//! - **Discretisation**: the closed set is keyed on `(x cell, y cell, yaw bin, gear)`;
//!   each key keeps the cheapest continuous state that reached it.
//! - **Cost**: arc length, times `reverse_cost_factor` in reverse, plus
//!   `steer_cost_per_m * |steer| / s` per metre, `steer_change_cost` per full-range change
//!   of steering between primitives and `gear_switch_cost_m` per cusp.
//! - **Heuristic**: `heuristic_weight * max(Reeds-Shepp length without obstacles,
//!   2D grid Dijkstra distance from the goal over the rear axle's free space)`; the grid
//!   is built once per goal and obstacle set, and cached (see [`crate::heuristic`]). A
//!   start whose grid cell the Dijkstra does not reach is rejected at once
//!   ([`PlanError::Unreachable`]).
//! - **Analytic expansion**: every `analytic_interval` expansions, and at every expansion
//!   once the heuristic is below `analytic_near_goal_m`, the best Reeds-Shepp candidates
//!   to the goal (ranked by the same cost) are sampled densely and checked; the first
//!   collision-free one ends the search, so the path ends exactly at the goal.
//! - **Collisions**: the footprint inflated by `safety_margin_m` is checked at most
//!   `collision_step_m` apart along every primitive and analytic path. With the defaults
//!   (0.15 m margin, 0.1 m step) the inflated boxes cover the swept volume between samples:
//!   the farthest body point (the front corner, `rho = 3.9 m` from the rear axle) moves at
//!   most `step * (1 + rho / r) = 0.19 m` between samples, less than twice the margin, so
//!   the uninflated car never touches anything in between. When a start or goal lies
//!   inside the margin (a replan next to a car), the plan's margin shrinks to what that
//!   pose allows and the check spacing shrinks with it, keeping the cover.
//!
//! Bounded by `max_expansions`, a node count: the search, and so the plan, is a function of
//! its inputs alone, whatever the machine's load. `max_time_s` is only a safety net far
//! above any normal plan (a slow debug build under load); when it fires the result is
//! the distinct [`PlanError::TimedOut`], never a silently different plan. Failure is an
//! error value, never a hang.

use crate::collision::{Blocker, CollisionChecker, FootprintShape};
use crate::heuristic::GridHeuristic;
use crate::path::Path;
use crate::reeds_shepp::{self, CostModel, PathSample, RsPath, advance, append_samples};
use seg_world::{Gear, Obb, Pose2, VehicleParams, World, wrap_angle};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::collections::hash_map::DefaultHasher;
use std::f64::consts::PI;
use std::hash::{Hash, Hasher};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Which way the tree grows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SearchDirection {
    /// From the start toward the goal (Dolgov et al.).
    Forward,
    /// From the goal toward the start, on the time-reversed problem (gears swapped), and
    /// the result reversed. Leaving a tight slot is easy to find and the analytic
    /// expansion to a start in the open aisle succeeds early, so this is much faster for
    /// parking goals.
    Backward,
    /// Both trees, interleaved in slices (`first_tree_slice` expansions of the one rooted
    /// at the tighter of start and goal, then `second_tree_slice` of the other, and so
    /// on); the first to connect wins. A maneuver is found fastest
    /// by the tree rooted where it happens: in a tight slot (backward) or at a start that
    /// faces the wrong way (forward).
    Auto,
}

/// Planner settings. Lengths in metres, angles in radians.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Which way the tree grows (see [`SearchDirection`]).
    pub direction: SearchDirection,
    /// Fraction of the vehicle's max steering angle the plan may use (the rest is the
    /// tracker's headroom). Also sets the Reeds-Shepp radius.
    pub steer_fraction: f64,
    /// Steering values per gear, evenly spread over `[-s, s]` (odd: includes straight).
    pub steer_count: usize,
    /// Arc length of one motion primitive; at least the xy cell diagonal.
    pub primitive_length_m: f64,
    /// Cell size of the closed set.
    pub xy_resolution_m: f64,
    /// Yaw bins of the closed set.
    pub yaw_bins: usize,
    /// Cost multiplier on reverse arc length (>= 1).
    pub reverse_cost_factor: f64,
    /// Cost of one gear change (cusp), metres.
    pub gear_switch_cost_m: f64,
    /// Extra cost per metre driven at full planning lock (scaled by `|steer| / s`).
    pub steer_cost_per_m: f64,
    /// Cost of a full-range steering change `(2 s)` between primitives (scaled).
    pub steer_change_cost: f64,
    /// Weight on the heuristic (1 = A*, > 1 trades optimality for speed).
    pub heuristic_weight: f64,
    /// Footprint inflation for every collision check, metres (see the module docs).
    pub safety_margin_m: f64,
    /// Spacing of collision checks along primitives and analytic paths.
    pub collision_step_m: f64,
    /// Spacing of the output path's points.
    pub path_step_m: f64,
    /// The Reeds-Shepp heuristic is computed only within this distance of the search's
    /// target (beyond it the grid distance alone is used). The default covers the whole
    /// lot: the Reeds-Shepp term is what tells the search that leaving a slot toward a
    /// far target needs cusps, and it cut the hardest slots' expansions by 40x.
    pub rs_heuristic_range_m: f64,
    /// Try the analytic expansion every this many expansions...
    pub analytic_interval: usize,
    /// ...and at every expansion once the heuristic is below this.
    pub analytic_near_goal_m: f64,
    /// How many Reeds-Shepp candidates (cheapest first) one analytic expansion checks.
    pub analytic_candidates: usize,
    /// Gear runs shorter than this (a stop, a few centimetres, another stop) are legal
    /// but unpleasant to track...
    pub short_segment_m: f64,
    /// ...so each one adds this to an analytic candidate's cost.
    pub short_segment_cost_m: f64,
    /// `Auto`: expansions per turn of the tree rooted at the tighter end...
    pub first_tree_slice: usize,
    /// ...and of the other tree (which is only set up after the first's first turn).
    pub second_tree_slice: usize,
    /// Give up after this many expansions (both trees together): the search budget. It
    /// is a node count, so whether a plan is found, and which, does not depend on time.
    pub max_expansions: usize,
    /// Safety net only: give up after this much wall time, seconds, with
    /// [`PlanError::TimedOut`]. Far above any plan within `max_expansions` (50 000
    /// expansions take ~1.5 s in a release build), so it fires only on a badly
    /// overloaded machine or a misconfiguration, and then as an error, never as a
    /// different plan.
    pub max_time_s: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            direction: SearchDirection::Auto,
            steer_fraction: 0.9,
            steer_count: 7,
            primitive_length_m: 1.5,
            xy_resolution_m: 0.5,
            yaw_bins: 72,
            reverse_cost_factor: 1.5,
            gear_switch_cost_m: 4.0,
            steer_cost_per_m: 0.2,
            steer_change_cost: 0.5,
            heuristic_weight: 1.5,
            safety_margin_m: 0.15,
            collision_step_m: 0.1,
            path_step_m: 0.1,
            rs_heuristic_range_m: 200.0,
            analytic_interval: 5,
            analytic_near_goal_m: 10.0,
            analytic_candidates: 6,
            short_segment_m: 0.5,
            short_segment_cost_m: 8.0,
            first_tree_slice: 64,
            second_tree_slice: 16,
            max_expansions: 50_000,
            max_time_s: 30.0,
        }
    }
}

impl PlannerConfig {
    /// Checks ranges and consistency.
    pub fn validate(&self) -> Result<(), PlanError> {
        let positive = [
            ("steer_fraction", self.steer_fraction),
            ("primitive_length_m", self.primitive_length_m),
            ("xy_resolution_m", self.xy_resolution_m),
            ("collision_step_m", self.collision_step_m),
            ("path_step_m", self.path_step_m),
            ("heuristic_weight", self.heuristic_weight),
            ("max_time_s", self.max_time_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(PlanError::Config(format!("planner.{name} must be > 0, got {v}")));
            }
        }
        let non_negative = [
            ("gear_switch_cost_m", self.gear_switch_cost_m),
            ("steer_cost_per_m", self.steer_cost_per_m),
            ("steer_change_cost", self.steer_change_cost),
            ("safety_margin_m", self.safety_margin_m),
            ("rs_heuristic_range_m", self.rs_heuristic_range_m),
            ("analytic_near_goal_m", self.analytic_near_goal_m),
            ("short_segment_m", self.short_segment_m),
            ("short_segment_cost_m", self.short_segment_cost_m),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(PlanError::Config(format!("planner.{name} must be >= 0, got {v}")));
            }
        }
        if self.steer_fraction > 1.0 {
            return Err(PlanError::Config(format!("planner.steer_fraction must be <= 1, got {}", self.steer_fraction)));
        }
        if !(self.reverse_cost_factor.is_finite() && self.reverse_cost_factor >= 1.0) {
            return Err(PlanError::Config(format!(
                "planner.reverse_cost_factor must be >= 1, got {}",
                self.reverse_cost_factor
            )));
        }
        if self.steer_count == 0 || self.steer_count > 64 {
            return Err(PlanError::Config(format!("planner.steer_count must be in 1..=64, got {}", self.steer_count)));
        }
        if self.yaw_bins < 8 || self.yaw_bins > 4096 {
            return Err(PlanError::Config(format!("planner.yaw_bins must be in 8..=4096, got {}", self.yaw_bins)));
        }
        if self.primitive_length_m < self.xy_resolution_m * std::f64::consts::SQRT_2 {
            return Err(PlanError::Config(format!(
                "planner.primitive_length_m ({}) must be >= the xy cell diagonal ({:.3})",
                self.primitive_length_m,
                self.xy_resolution_m * std::f64::consts::SQRT_2
            )));
        }
        if self.analytic_interval == 0
            || self.analytic_candidates == 0
            || self.max_expansions == 0
            || self.first_tree_slice == 0
            || self.second_tree_slice == 0
        {
            return Err(PlanError::Config(
                "planner.analytic_interval, analytic_candidates, max_expansions, first_tree_slice and \
                 second_tree_slice must be >= 1"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// Why planning failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("invalid planner configuration: {0}")]
    Config(String),
    #[error("the {which} pose is not finite: {pose:?}")]
    NonFinitePose { which: &'static str, pose: Pose2 },
    #[error("the start pose {pose:?} collides with {blocker}")]
    StartInCollision { pose: Pose2, blocker: Blocker },
    #[error("the goal pose {pose:?} collides with {blocker}")]
    GoalInCollision { pose: Pose2, blocker: Blocker },
    #[error(
        "the goal {goal:?} is unreachable from {start:?}: the rear axle's free space (2D grid) does not connect them"
    )]
    Unreachable { start: Pose2, goal: Pose2 },
    #[error("no path found within the search budget: {expansions} expansions (max_expansions) in {elapsed:?}")]
    NotFound { expansions: usize, elapsed: Duration },
    /// The wall-clock safety net fired before the expansion budget was spent: the result
    /// would depend on the machine's speed, so it is an error of its own.
    #[error(
        "planning hit the wall-clock safety limit (planner.max_time_s = {limit_s} s) after {expansions} expansions in \
         {elapsed:?}, before the expansion budget: the machine is badly overloaded or max_time_s is too low"
    )]
    TimedOut { expansions: usize, elapsed: Duration, limit_s: f64 },
}

/// Figures of the last call to [`Planner::plan`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlanStats {
    pub expansions: usize,
    /// Search nodes created.
    pub nodes: usize,
    pub analytic_attempts: usize,
    /// Footprint checks done (primitives and analytic paths).
    pub footprint_checks: usize,
    pub elapsed: Duration,
    /// Time spent building the collision checker and the grid heuristic (zero when both
    /// came from the cache).
    pub precompute: Duration,
    /// The margin actually used: the configured one, shrunk as far as needed for the start
    /// and goal footprints to be free.
    pub margin_m: f64,
    /// The collision-check spacing used (finer than `collision_step_m` when the margin
    /// had to shrink).
    pub check_step_m: f64,
    /// The tree that found the path: `Forward` or `Backward` (`None` on failure).
    pub found_by: Option<SearchDirection>,
    /// Short gear runs replaced by a shortcut.
    pub polished: usize,
}

/// A motion primitive's pose in the frame of its start.
#[derive(Clone, Copy, Debug)]
struct RelPose {
    x: f64,
    y: f64,
    yaw: f64,
    cos: f64,
    sin: f64,
}

impl RelPose {
    fn from_pose(p: &Pose2) -> Self {
        let (sin, cos) = p.yaw_rad.sin_cos();
        Self { x: p.x_m, y: p.y_m, yaw: p.yaw_rad, cos, sin }
    }
}

#[derive(Clone, Debug)]
struct Primitive {
    gear: Gear,
    steer_index: u8,
    curvature_1pm: f64,
    length_m: f64,
    end: RelPose,
    /// Samples at most `collision_step_m` apart, the end pose first.
    checks: Vec<RelPose>,
    /// Length and steering cost (gear-switch and steering-change costs come on top), for
    /// the forward search and for the backward one (where this primitive's gear is the
    /// opposite of the car's).
    cost: [f64; 2],
}

const NO_PARENT: u32 = u32::MAX;
const NO_GEAR: u8 = 2;

/// What both search directions of one plan share.
#[derive(Clone, Copy)]
struct SearchContext<'a> {
    checker: &'a CollisionChecker,
    obstacles: u64,
    shape: FootprintShape,
    start: Pose2,
    goal: Pose2,
    t0: Instant,
}

/// How constrained a pose is: the negated least clearance (from the clearance map) over
/// the discs that cover the footprint. Larger = tighter.
fn tightness(checker: &CollisionChecker, shape: &FootprintShape, p: &Pose2) -> f64 {
    let (s, c) = p.yaw_rad.sin_cos();
    -shape
        .disc_offsets_m()
        .iter()
        .map(|off| checker.clearance().clearance_m(p.x_m + off * c, p.y_m + off * s))
        .fold(f64::INFINITY, f64::min)
}

#[derive(Clone, Copy, Debug)]
struct Node {
    pose: Pose2,
    g: f64,
    h: f64,
    /// Whether `h` includes the Reeds-Shepp term (it is added lazily, when popped).
    h_exact: bool,
    parent: u32,
    primitive: u16,
    gear: u8,
    steer_index: u8,
    key: u32,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct OpenItem {
    f: f64,
    node: u32,
}

impl Eq for OpenItem {}

impl Ord for OpenItem {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on f; ties go to the newer node (deeper, usually closer to the goal).
        other.f.total_cmp(&self.f).then(self.node.cmp(&other.node))
    }
}

impl PartialOrd for OpenItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

const CLOSED: u32 = 1 << 31;

/// Dense table of the discrete states: best node per key and the closed flag, reset in
/// O(1) per plan by a generation stamp.
#[derive(Clone, Debug, Default)]
struct StateTable {
    stamp: Vec<u32>,
    entry: Vec<u32>,
    generation: u32,
}

impl StateTable {
    fn reset(&mut self, size: usize) {
        if self.stamp.len() != size || self.generation == u32::MAX {
            self.stamp = vec![0; size];
            self.entry = vec![0; size];
            self.generation = 0;
        }
        self.generation += 1;
    }

    /// `(node, closed)` of a key, if any node reached it in this plan.
    fn get(&self, key: u32) -> Option<(u32, bool)> {
        let k = key as usize;
        (self.stamp[k] == self.generation).then(|| (self.entry[k] & !CLOSED, self.entry[k] & CLOSED != 0))
    }

    fn set_open(&mut self, key: u32, node: u32) {
        let k = key as usize;
        self.stamp[k] = self.generation;
        self.entry[k] = node;
    }

    fn close(&mut self, key: u32) {
        self.entry[key as usize] |= CLOSED;
    }
}

/// The Hybrid A* planner. Holds its precomputed primitives, reusable search buffers and a
/// cache of the last grid heuristic; one instance per car.
#[derive(Clone, Debug)]
pub struct Planner {
    cfg: PlannerConfig,
    params: VehicleParams,
    /// Turning radius at the planning steering limit (the Reeds-Shepp radius).
    radius_m: f64,
    planning_steer_rad: f64,
    primitives: Vec<Primitive>,
    /// The collision-check spacing the primitives were built for.
    primitive_step_m: f64,
    /// The forward (0) and backward (1) search trees, kept for their buffers.
    trees: [Tree; 2],
    /// The last collision checker and the last two grid heuristics, by fingerprint.
    checker_cache: Option<(u64, Arc<CollisionChecker>)>,
    grid_cache: [Option<(u64, Arc<GridHeuristic>)>; 2],
    stats: PlanStats,
}

/// One search tree: a direction, its target and its buffers.
#[derive(Clone, Debug, Default)]
struct Tree {
    /// Backward search (time-reversed problem, from the goal toward the start).
    flipped: bool,
    from: Pose2,
    to: Pose2,
    grid: Option<Arc<GridHeuristic>>,
    nodes: Vec<Node>,
    open: BinaryHeap<OpenItem>,
    table: StateTable,
    expansions: usize,
    /// The open list ran empty.
    exhausted: bool,
}

/// How a slice of search ended.
enum Step {
    Found(Path),
    Exhausted,
    Paused,
}

/// Geometry of the key grid of one plan.
#[derive(Clone, Copy, Debug)]
struct KeyGrid {
    origin: [f64; 2],
    inv_res: f64,
    nx: usize,
    ny: usize,
    yaw_bins: usize,
}

impl KeyGrid {
    fn size(&self) -> usize {
        self.nx * self.ny * self.yaw_bins * 2
    }

    fn key(&self, p: &Pose2, gear: u8) -> Option<u32> {
        let fx = (p.x_m - self.origin[0]) * self.inv_res;
        let fy = (p.y_m - self.origin[1]) * self.inv_res;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        if ix >= self.nx || iy >= self.ny {
            return None;
        }
        let t = (p.yaw_rad + PI) / (2.0 * PI) * self.yaw_bins as f64;
        let iyaw = (t.floor() as isize).rem_euclid(self.yaw_bins as isize) as usize;
        let g = usize::from(gear == 1);
        Some((((g * self.yaw_bins + iyaw) * self.ny + iy) * self.nx + ix) as u32)
    }
}

/// Gear runs (maximal stretches in one gear) of `rs` shorter than `min_m`; a first run
/// that continues the gear the node arrived in is never short.
fn short_gear_runs(rs: &RsPath, before: Option<Gear>, min_m: f64) -> usize {
    let mut count = 0;
    let mut run: Option<(Gear, f64)> = before.map(|g| (g, f64::INFINITY));
    for s in &rs.segments {
        run = match run {
            Some((g, len)) if g == s.gear => Some((g, len + s.length_m)),
            Some((_, len)) => {
                count += usize::from(len < min_m);
                Some((s.gear, s.length_m))
            }
            None => Some((s.gear, s.length_m)),
        };
    }
    count + usize::from(run.is_some_and(|(_, len)| len < min_m))
}

/// `(first, last)` point indices of the path's gear runs. A run's motion starts at the
/// point before `first` (the cusp), so its length is `s[last] - s[first - 1]`.
fn gear_runs(path: &Path) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let n = path.points.len();
    let mut start = usize::from(n > 1);
    for i in start + 1..=n {
        if i == n || path.points[i].gear != path.points[start].gear {
            out.push((start, i - 1));
            start = i;
        }
    }
    out
}

fn run_length(path: &Path, first: usize, last: usize) -> f64 {
    path.points[last].s_m - path.points[first.saturating_sub(1)].s_m
}

/// `path` with its points strictly between `a` and `b` replaced by `rs` driven from
/// point `a` (which must end at point `b`).
fn splice(path: &Path, a: usize, b: usize, rs: &RsPath, radius_m: f64, step_m: f64) -> Path {
    let mut samples: Vec<PathSample> = path.points[..=a].iter().map(|p| (p.pose, p.gear, p.curvature_1pm)).collect();
    let mut mid = rs.sample(&path.points[a].pose, radius_m, step_m);
    if let Some(last) = mid.last_mut() {
        // Exactly the old point (the analytic end is within rounding of it).
        last.0 = path.points[b].pose;
    }
    samples.extend(mid.into_iter().skip(1));
    samples.extend(path.points[b + 1..].iter().map(|p| (p.pose, p.gear, p.curvature_1pm)));
    if a == 0
        && let Some(&(_, g, k)) = samples.get(1)
    {
        samples[0].1 = g;
        samples[0].2 = k;
    }
    let mut out = Path::default();
    append_samples(&mut out, &samples);
    out
}

fn gear_of(code: u8) -> Option<Gear> {
    match code {
        0 => Some(Gear::Forward),
        1 => Some(Gear::Reverse),
        _ => None,
    }
}

fn gear_code(g: Gear) -> u8 {
    match g {
        Gear::Forward => 0,
        Gear::Reverse => 1,
    }
}

fn finite(p: &Pose2) -> bool {
    p.x_m.is_finite() && p.y_m.is_finite() && p.yaw_rad.is_finite()
}

impl Planner {
    /// A planner for a car with `params`; fails on an invalid configuration.
    pub fn new(cfg: PlannerConfig, params: &VehicleParams) -> Result<Self, PlanError> {
        cfg.validate()?;
        if !(params.wheelbase_m > 0.0 && params.max_steer_rad > 0.0 && params.max_steer_rad < PI / 2.0) {
            return Err(PlanError::Config(format!(
                "vehicle: need wheelbase_m > 0 and 0 < max_steer_rad < pi/2, got {} and {}",
                params.wheelbase_m, params.max_steer_rad
            )));
        }
        let planning_steer_rad = cfg.steer_fraction * params.max_steer_rad;
        let radius_m = params.wheelbase_m / planning_steer_rad.tan();
        let primitive_step_m = cfg.collision_step_m;
        let primitives = build_primitives(&cfg, params, planning_steer_rad, primitive_step_m);
        Ok(Self {
            cfg,
            params: params.clone(),
            radius_m,
            planning_steer_rad,
            primitives,
            primitive_step_m,
            trees: [Tree::default(), Tree { flipped: true, ..Tree::default() }],
            checker_cache: None,
            grid_cache: [None, None],
            stats: PlanStats::default(),
        })
    }

    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// The turning radius of the plan (rear axle, at the planning steering limit).
    pub fn turning_radius_m(&self) -> f64 {
        self.radius_m
    }

    /// The largest steering angle a plan uses.
    pub fn planning_steer_rad(&self) -> f64 {
        self.planning_steer_rad
    }

    /// Figures of the last plan (successful or not).
    pub fn last_stats(&self) -> &PlanStats {
        &self.stats
    }

    /// Forgets the cached collision checker and grid heuristics (the next plan builds
    /// them again, as for a new world). Only benchmarks need this: the caches are keyed
    /// on the obstacles and targets, so they are never stale.
    pub fn clear_caches(&mut self) {
        self.checker_cache = None;
        self.grid_cache = [None, None];
    }

    /// Plans a collision-free path of rear-axle poses from `start` to `goal` among the
    /// world's walls and parked cars and the `extra_obstacles` (e.g. a waiting vehicle).
    ///
    /// The path ends exactly at `goal` (up to rounding), with points at most
    /// `path_step_m` apart; a gear change between two points is a cusp. For a slot the
    /// goal is `params.rear_axle_from_center(&slot.center)`.
    pub fn plan(
        &mut self,
        world: &World,
        extra_obstacles: &[Obb],
        start: Pose2,
        goal: Pose2,
    ) -> Result<Path, PlanError> {
        let t0 = Instant::now();
        self.stats = PlanStats::default();
        let result = self.plan_inner(world, extra_obstacles, start, goal, t0);
        if let Err(e @ PlanError::TimedOut { .. }) = &result {
            // The safety net fired, not the budget: whoever gets this error now depends on
            // the machine's speed. Loud, so that it is never mistaken for "no path".
            tracing::warn!("planning from {start:?} to {goal:?}: {e}");
        }
        self.stats.elapsed = t0.elapsed();
        self.stats.nodes = self.trees.iter().map(|t| t.nodes.len()).sum();
        result
    }

    fn plan_inner(
        &mut self,
        world: &World,
        extra: &[Obb],
        start: Pose2,
        goal: Pose2,
        t0: Instant,
    ) -> Result<Path, PlanError> {
        for (which, pose) in [("start", start), ("goal", goal)] {
            if !finite(&pose) {
                return Err(PlanError::NonFinitePose { which, pose });
            }
        }
        let start = Pose2::new(start.x_m, start.y_m, wrap_angle(start.yaw_rad));
        let goal = Pose2::new(goal.x_m, goal.y_m, wrap_angle(goal.yaw_rad));
        let (obstacles, checker) = self.checker(world, extra);
        let exact = FootprintShape::new(&self.params, 0.0);
        if let Some(blocker) = checker.first_blocker(&exact.at_pose(&start)) {
            return Err(PlanError::StartInCollision { pose: start, blocker });
        }
        if let Some(blocker) = checker.first_blocker(&exact.at_pose(&goal)) {
            return Err(PlanError::GoalInCollision { pose: goal, blocker });
        }
        let margin_m = self.effective_margin(&checker, &[start, goal]);
        self.stats.margin_m = margin_m;
        let shape = FootprintShape::new(&self.params, margin_m);
        // Samples close enough that the inflated boxes cover the car between them.
        let step_m = self.check_step_m(margin_m);
        self.stats.check_step_m = step_m;
        if (step_m - self.primitive_step_m).abs() > 1e-12 {
            self.primitives = build_primitives(&self.cfg, &self.params, self.planning_steer_rad, step_m);
            self.primitive_step_m = step_m;
        }

        let deadline = t0 + Duration::from_secs_f64(self.cfg.max_time_s);
        // Root the first tree at the tighter end: it is where the search has to be careful.
        let backward_first = tightness(&checker, &shape, &goal) >= tightness(&checker, &shape, &start);
        let dirs: &[usize] = match self.cfg.direction {
            SearchDirection::Forward => &[0],
            SearchDirection::Backward => &[1],
            SearchDirection::Auto if backward_first => &[1, 0],
            SearchDirection::Auto => &[0, 1],
        };
        let ctx = SearchContext { checker: &checker, obstacles, shape, start, goal, t0 };
        let (bmin, bmax) = checker.bounds();
        let keys = KeyGrid {
            origin: bmin,
            inv_res: 1.0 / self.cfg.xy_resolution_m,
            nx: ((bmax[0] - bmin[0]) / self.cfg.xy_resolution_m).ceil() as usize + 1,
            ny: ((bmax[1] - bmin[1]) / self.cfg.xy_resolution_m).ceil() as usize + 1,
            yaw_bins: self.cfg.yaw_bins,
        };
        // Interleave the trees in slices; the first to connect wins. The second tree is
        // only set up when the first did not connect within its first slice (most plans).
        let slices =
            if dirs.len() > 1 { [self.cfg.first_tree_slice, self.cfg.second_tree_slice] } else { [usize::MAX; 2] };
        let mut started = [false; 2];
        loop {
            let mut active = false;
            for (k, &d) in dirs.iter().enumerate() {
                let slice = slices[k];
                if !started[d] {
                    self.init_tree(d, &ctx, &keys)?;
                    started[d] = true;
                }
                if self.trees[d].exhausted {
                    continue;
                }
                active = true;
                match self.step_tree(d, &ctx, &keys, slice, deadline)? {
                    Step::Found(path) => {
                        self.stats.found_by =
                            Some(if d == 1 { SearchDirection::Backward } else { SearchDirection::Forward });
                        return Ok(path);
                    }
                    Step::Exhausted => self.trees[d].exhausted = true,
                    Step::Paused => {}
                }
            }
            if !active {
                return Err(PlanError::NotFound { expansions: self.stats.expansions, elapsed: t0.elapsed() });
            }
        }
    }

    /// Resets tree `d` and puts its root in the open list.
    fn init_tree(&mut self, d: usize, ctx: &SearchContext<'_>, keys: &KeyGrid) -> Result<(), PlanError> {
        let flipped = d == 1;
        // The backward search solves the time-reversed problem: from the goal to the start.
        let (from, to) = if flipped { (ctx.goal, ctx.start) } else { (ctx.start, ctx.goal) };
        let grid = self.grid_heuristic(ctx.obstacles, ctx.checker, &to);
        let h2d = grid.distance_m(from.x_m, from.y_m);
        if h2d.is_infinite() {
            return Err(PlanError::Unreachable { start: ctx.start, goal: ctx.goal });
        }
        let Some(root_key) = keys.key(&from, 0) else {
            let blocker = Blocker::OutOfBounds;
            return Err(if flipped {
                PlanError::GoalInCollision { pose: ctx.goal, blocker }
            } else {
                PlanError::StartInCollision { pose: ctx.start, blocker }
            });
        };
        let h0 = self.heuristic_with(h2d, &from, &to, NO_GEAR, flipped);
        let w = self.cfg.heuristic_weight;
        let t = &mut self.trees[d];
        t.flipped = flipped;
        t.from = from;
        t.to = to;
        t.grid = Some(grid);
        t.table.reset(keys.size());
        t.nodes.clear();
        t.open.clear();
        t.expansions = 0;
        t.exhausted = false;
        t.nodes.push(Node {
            pose: from,
            g: 0.0,
            h: h0,
            h_exact: true,
            parent: NO_PARENT,
            primitive: u16::MAX,
            gear: NO_GEAR,
            steer_index: u8::MAX,
            key: root_key,
        });
        t.table.set_open(root_key, 0);
        t.open.push(OpenItem { f: w * h0, node: 0 });
        Ok(())
    }

    /// Runs up to `slice` expansions of tree `d`. Errors when the plan's expansion or
    /// time budget is spent.
    fn step_tree(
        &mut self,
        d: usize,
        ctx: &SearchContext<'_>,
        keys: &KeyGrid,
        slice: usize,
        deadline: Instant,
    ) -> Result<Step, PlanError> {
        let mut tree = std::mem::take(&mut self.trees[d]);
        let result = self.expand(&mut tree, ctx, keys, slice, deadline);
        self.trees[d] = tree;
        result
    }

    fn expand(
        &mut self,
        tree: &mut Tree,
        ctx: &SearchContext<'_>,
        keys: &KeyGrid,
        slice: usize,
        deadline: Instant,
    ) -> Result<Step, PlanError> {
        let checker = ctx.checker;
        let shape = &ctx.shape;
        let (flipped, to) = (tree.flipped, tree.to);
        let dir = usize::from(flipped);
        let Some(grid) = tree.grid.clone() else { return Ok(Step::Exhausted) };
        let w = self.cfg.heuristic_weight;
        let steer_span = (self.cfg.steer_count.max(2) - 1) as f64;
        let mut done_here = 0usize;
        while done_here < slice {
            let Some(item) = tree.open.pop() else { return Ok(Step::Exhausted) };
            let ni = item.node;
            let mut node = tree.nodes[ni as usize];
            match tree.table.get(node.key) {
                Some((best, false)) if best == ni => {}
                _ => continue,
            }
            if !node.h_exact {
                // Lazy heuristic: the Reeds-Shepp term only for nodes that reach the top.
                node.h = self.heuristic_with(node.h, &node.pose, &to, node.gear, flipped);
                node.h_exact = true;
                tree.nodes[ni as usize] = node;
                let f = node.g + w * node.h;
                if f > item.f + 1e-9 {
                    tree.open.push(OpenItem { f, node: ni });
                    continue;
                }
            }
            tree.table.close(node.key);
            tree.expansions += 1;
            done_here += 1;
            self.stats.expansions += 1;
            if self.stats.expansions > self.cfg.max_expansions {
                return Err(PlanError::NotFound { expansions: self.stats.expansions, elapsed: ctx.t0.elapsed() });
            }
            if self.stats.expansions.is_multiple_of(32) && Instant::now() > deadline {
                return Err(PlanError::TimedOut {
                    expansions: self.stats.expansions,
                    elapsed: ctx.t0.elapsed(),
                    limit_s: self.cfg.max_time_s,
                });
            }

            let analytic = node.h <= self.cfg.analytic_near_goal_m || tree.expansions % self.cfg.analytic_interval == 1;
            if analytic && let Some(rs) = self.analytic_expansion(checker, shape, &node, &to, flipped) {
                let path = self.build_path(tree, ni, &rs);
                return Ok(Step::Found(self.polish_short_runs(path, checker, shape)));
            }

            let (ps, pc) = node.pose.yaw_rad.sin_cos();
            for pi in 0..self.primitives.len() {
                let prim = &self.primitives[pi];
                let e = &prim.end;
                let child = Pose2::new(
                    node.pose.x_m + pc * e.x - ps * e.y,
                    node.pose.y_m + ps * e.x + pc * e.y,
                    wrap_angle(node.pose.yaw_rad + e.yaw),
                );
                let gear = gear_code(prim.gear);
                let Some(key) = keys.key(&child, gear) else { continue };
                let existing = tree.table.get(key);
                if matches!(existing, Some((_, true))) {
                    continue;
                }
                let mut g = node.g + prim.cost[dir];
                if node.gear != NO_GEAR {
                    if node.gear != gear {
                        g += self.cfg.gear_switch_cost_m;
                    }
                    let dsteer = (f64::from(node.steer_index) - f64::from(prim.steer_index)).abs();
                    g += self.cfg.steer_change_cost * dsteer / steer_span;
                }
                if let Some((other, _)) = existing
                    && tree.nodes[other as usize].g <= g
                {
                    continue;
                }
                let h2d = grid.distance_m(child.x_m, child.y_m);
                if h2d.is_infinite() {
                    continue;
                }
                // Collision checks along the arc (end pose first: the likeliest hit).
                let mut blocked = false;
                for r in &prim.checks {
                    let x = node.pose.x_m + pc * r.x - ps * r.y;
                    let y = node.pose.y_m + ps * r.x + pc * r.y;
                    let c = pc * r.cos - ps * r.sin;
                    let s = ps * r.cos + pc * r.sin;
                    self.stats.footprint_checks += 1;
                    if checker.footprint_collides(shape, x, y, c, s) {
                        blocked = true;
                        break;
                    }
                }
                if blocked {
                    continue;
                }
                let h_exact = child.distance(&to) > self.cfg.rs_heuristic_range_m;
                let idx = tree.nodes.len() as u32;
                tree.nodes.push(Node {
                    pose: child,
                    g,
                    h: h2d,
                    h_exact,
                    parent: ni,
                    primitive: pi as u16,
                    gear,
                    steer_index: prim.steer_index,
                    key,
                });
                tree.table.set_open(key, idx);
                tree.open.push(OpenItem { f: g + w * h2d, node: idx });
            }
        }
        Ok(Step::Paused)
    }

    /// The collision-check spacing for a margin: at most `collision_step_m`, and small
    /// enough that no body point moves more than twice the margin between two samples
    /// (`step * (1 + rho / r) <= 2 * margin`, `rho` the farthest body point from the rear
    /// axle, `r` the turning radius), so that the inflated sample boxes cover the car's
    /// swept area; never below 5 mm.
    fn check_step_m(&self, margin_m: f64) -> f64 {
        let p = &self.params;
        let rho = (p.length_m - p.rear_overhang_m).hypot(0.5 * p.width_m);
        let cover = 2.0 * margin_m / (1.0 + rho / self.radius_m);
        self.cfg.collision_step_m.min(cover).max(0.005)
    }

    /// The configured margin, shrunk (bisection) until every pose in `poses` is free.
    fn effective_margin(&self, checker: &CollisionChecker, poses: &[Pose2]) -> f64 {
        let mut margin = self.cfg.safety_margin_m;
        for p in poses {
            if !checker.collides(&FootprintShape::new(&self.params, margin).at_pose(p)) {
                continue;
            }
            let (mut lo, mut hi) = (0.0, margin);
            for _ in 0..12 {
                let mid = 0.5 * (lo + hi);
                if checker.collides(&FootprintShape::new(&self.params, mid).at_pose(p)) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            margin = lo;
        }
        margin
    }

    /// The collision checker of this obstacle set, from the cache when possible.
    fn checker(&mut self, world: &World, extra: &[Obb]) -> (u64, Arc<CollisionChecker>) {
        let mut hasher = DefaultHasher::new();
        let (bmin, bmax) = world.lot().bounds();
        for v in [bmin[0], bmin[1], bmax[0], bmax[1]] {
            v.to_bits().hash(&mut hasher);
        }
        for obb in world.obstacles().iter().map(|o| &o.obb).chain(extra) {
            for v in [obb.center.x_m, obb.center.y_m, obb.center.yaw_rad, obb.half_length_m, obb.half_width_m] {
                v.to_bits().hash(&mut hasher);
            }
        }
        extra.len().hash(&mut hasher);
        let fingerprint = hasher.finish();
        if let Some((fp, c)) = &self.checker_cache
            && *fp == fingerprint
        {
            return (fingerprint, Arc::clone(c));
        }
        let t = Instant::now();
        let checker = Arc::new(CollisionChecker::new(world, extra));
        self.stats.precompute += t.elapsed();
        self.checker_cache = Some((fingerprint, Arc::clone(&checker)));
        (fingerprint, checker)
    }

    /// The grid heuristic toward `target` over this obstacle set, from the cache when
    /// possible (the forward search reuses it for every start to the same goal).
    fn grid_heuristic(&mut self, obstacles: u64, checker: &CollisionChecker, target: &Pose2) -> Arc<GridHeuristic> {
        let map = checker.clearance();
        let free_radius = (0.5 * self.params.width_m).min(self.params.rear_overhang_m) - map.slack_m();
        let (origin, res, _, _) = map.shape();
        let cell = (((target.x_m - origin[0]) / res).floor() as i64, ((target.y_m - origin[1]) / res).floor() as i64);
        let mut hasher = DefaultHasher::new();
        (obstacles, cell, free_radius.to_bits()).hash(&mut hasher);
        let fingerprint = hasher.finish();
        for (fp, g) in self.grid_cache.iter().flatten() {
            if *fp == fingerprint {
                return Arc::clone(g);
            }
        }
        let t = Instant::now();
        let grid = Arc::new(GridHeuristic::new(map, free_radius, [target.x_m, target.y_m]));
        self.stats.precompute += t.elapsed();
        // Keep the two most recent (the forward and the backward target of a plan).
        self.grid_cache.swap(0, 1);
        self.grid_cache[0] = Some((fingerprint, Arc::clone(&grid)));
        grid
    }

    /// `max(h2d, cheapest Reeds-Shepp cost)` within `rs_heuristic_range_m` of `to`, else
    /// `h2d`. The Reeds-Shepp term prices each word with the planner's own cost model
    /// (reverse factor, cusps after the node's gear), which is far better informed near a
    /// slot than the bare length.
    fn heuristic_with(&self, h2d: f64, p: &Pose2, to: &Pose2, gear: u8, flipped: bool) -> f64 {
        if p.distance(to) > self.cfg.rs_heuristic_range_m {
            return h2d;
        }
        let model = self.cost_model(flipped, false);
        h2d.max(reeds_shepp::cheapest_cost(p, to, self.radius_m, &model, gear_of(gear)))
    }

    /// The cost model in search gears: in the backward search the car's reverse is the
    /// search's forward. `with_turn_cost` adds the steering cost (for ranking analytic
    /// candidates; the heuristic leaves it out, since the search's arcs need not be at
    /// full lock).
    fn cost_model(&self, flipped: bool, with_turn_cost: bool) -> CostModel {
        let c = &self.cfg;
        let (forward_factor, reverse_factor) =
            if flipped { (c.reverse_cost_factor, 1.0) } else { (1.0, c.reverse_cost_factor) };
        CostModel {
            forward_factor,
            reverse_factor,
            gear_switch_cost_m: c.gear_switch_cost_m,
            turn_cost_per_m: if with_turn_cost { c.steer_cost_per_m } else { 0.0 },
        }
    }

    /// Tries the cheapest Reeds-Shepp candidates from `node` to `to`.
    fn analytic_expansion(
        &mut self,
        checker: &CollisionChecker,
        shape: &FootprintShape,
        node: &Node,
        to: &Pose2,
        flipped: bool,
    ) -> Option<RsPath> {
        self.stats.analytic_attempts += 1;
        let model = self.cost_model(flipped, true);
        let mut cands: Vec<(f64, RsPath)> = reeds_shepp::candidates(&node.pose, to, self.radius_m)
            .into_iter()
            .map(|p| {
                let short = short_gear_runs(&p, gear_of(node.gear), self.cfg.short_segment_m);
                (model.cost(&p, gear_of(node.gear)) + self.cfg.short_segment_cost_m * short as f64, p)
            })
            .collect();
        cands.sort_by(|a, b| a.0.total_cmp(&b.0));
        cands
            .into_iter()
            .take(self.cfg.analytic_candidates)
            .find(|(_, rs)| self.rs_path_free(checker, shape, &node.pose, rs))
            .map(|(_, rs)| rs)
    }

    /// Checks an analytic path at most `collision_step_m` apart, coarse to fine (every
    /// 8th sample first, so that a hit is usually found after a few checks), computing
    /// only the poses it checks.
    fn rs_path_free(&mut self, checker: &CollisionChecker, shape: &FootprintShape, from: &Pose2, rs: &RsPath) -> bool {
        const STRIDE: usize = 8;
        let poser = rs.poser(from, self.radius_m);
        let n = (rs.length_m / self.primitive_step_m).ceil() as usize;
        if n == 0 {
            return true;
        }
        let ds = rs.length_m / n as f64;
        for phase in (1..=STRIDE).rev() {
            let mut k = phase;
            while k <= n {
                self.stats.footprint_checks += 1;
                let p = poser.pose_at(ds * k as f64);
                let (sin, cos) = p.yaw_rad.sin_cos();
                if checker.footprint_collides(shape, p.x_m, p.y_m, cos, sin) {
                    return false;
                }
                k += STRIDE;
            }
        }
        true
    }

    /// Replaces each gear run shorter than `short_segment_m` (a Reeds-Shepp connection's
    /// few-centimetre wiggle) together with some path around it by a collision-free
    /// Reeds-Shepp shortcut without short runs, when one of a few windows has one. The
    /// path's ends stay exactly where they were.
    fn polish_short_runs(&mut self, mut path: Path, checker: &CollisionChecker, shape: &FootprintShape) -> Path {
        const WINDOWS_M: [(f64, f64); 8] =
            [(0.0, 2.0), (0.0, 4.0), (2.0, 2.0), (2.0, 4.0), (4.0, 4.0), (0.0, 7.0), (4.0, 8.0), (8.0, 8.0)];
        let min_run = self.cfg.short_segment_m;
        let model = self.cost_model(false, true);
        // Each successful splice removes a short run; bound the work anyway.
        for _ in 0..4 {
            let runs = gear_runs(&path);
            let Some(&(r0, r1)) = runs.iter().find(|&&(a, b)| run_length(&path, a, b) < min_run) else {
                return path;
            };
            let short_before = runs.iter().filter(|&&(a, b)| run_length(&path, a, b) < min_run).count();
            let (s0, s1) = (path.points[r0].s_m, path.points[r1].s_m);
            let mut replaced = None;
            'windows: for (d0, d1) in WINDOWS_M {
                let a = path.points.iter().rposition(|p| p.s_m <= (s0 - d0).max(0.0)).unwrap_or(0);
                let b = path.points.iter().position(|p| p.s_m >= s1 + d1).unwrap_or(path.points.len() - 1);
                let before = (a > 0).then(|| path.points[a].gear);
                let mut cands: Vec<(f64, RsPath)> =
                    reeds_shepp::candidates(&path.points[a].pose, &path.points[b].pose, self.radius_m)
                        .into_iter()
                        .filter(|c| short_gear_runs(c, before, min_run) == 0)
                        .map(|c| (model.cost(&c, before), c))
                        .collect();
                cands.sort_by(|x, y| x.0.total_cmp(&y.0));
                for (_, c) in cands {
                    let candidate = splice(&path, a, b, &c, self.radius_m, self.cfg.path_step_m);
                    let runs = gear_runs(&candidate);
                    let short_after = runs.iter().filter(|&&(x, y)| run_length(&candidate, x, y) < min_run).count();
                    if short_after < short_before && self.rs_path_free(checker, shape, &path.points[a].pose, &c) {
                        replaced = Some(candidate);
                        break 'windows;
                    }
                }
            }
            match replaced {
                Some(p) => {
                    self.stats.polished += 1;
                    path = p;
                }
                None => return path,
            }
        }
        path
    }

    /// The path through the search tree to `last`, then the analytic path; reversed (and
    /// its gears swapped) for the backward search.
    fn build_path(&self, tree: &Tree, last: u32, rs: &RsPath) -> Path {
        let flipped = tree.flipped;
        let mut chain = Vec::new();
        let mut i = last;
        while i != NO_PARENT {
            chain.push(i);
            i = tree.nodes[i as usize].parent;
        }
        chain.reverse();
        let step = self.cfg.path_step_m;
        // Samples in search order: (pose, gear, curvature) of the motion into each pose.
        let mut samples: Vec<PathSample> = vec![(tree.nodes[chain[0] as usize].pose, Gear::Forward, 0.0)];
        for w in chain.windows(2) {
            let parent = tree.nodes[w[0] as usize].pose;
            let node = &tree.nodes[w[1] as usize];
            let prim = &self.primitives[usize::from(node.primitive)];
            let n = ((prim.length_m / step).ceil() as usize).max(1);
            let ds = prim.gear.sign() * prim.length_m / n as f64;
            for k in 1..n {
                samples.push((advance(&parent, prim.curvature_1pm, ds * k as f64), prim.gear, prim.curvature_1pm));
            }
            samples.push((node.pose, prim.gear, prim.curvature_1pm));
        }
        samples.extend(rs.sample(&tree.nodes[last as usize].pose, self.radius_m, step).into_iter().skip(1));
        if flipped {
            // Driving the samples backwards: the motion into old sample i is the reverse of
            // the motion into old sample i + 1 (same steering, the other gear).
            let other = |g: Gear| if g == Gear::Forward { Gear::Reverse } else { Gear::Forward };
            let n = samples.len();
            let mut rev: Vec<PathSample> = Vec::with_capacity(n);
            for i in (0..n).rev() {
                let (gear, kappa) = samples.get(i + 1).map_or((Gear::Forward, 0.0), |s| (other(s.1), s.2));
                rev.push((samples[i].0, gear, kappa));
            }
            samples = rev;
        }
        // Exactly the requested end poses (the analytic end is within rounding of its target).
        let (first, last) = if flipped { (tree.to, tree.from) } else { (tree.from, tree.to) };
        samples[0].0 = first;
        if let Some(l) = samples.last_mut() {
            l.0 = last;
        }
        // The first point carries the motion of the first step.
        if let Some(&(_, g, k)) = samples.get(1) {
            samples[0].1 = g;
            samples[0].2 = k;
        }
        let mut path = Path::default();
        append_samples(&mut path, &samples);
        path
    }
}

fn build_primitives(cfg: &PlannerConfig, params: &VehicleParams, steer_max_rad: f64, step_m: f64) -> Vec<Primitive> {
    let n = cfg.steer_count;
    let mut out = Vec::with_capacity(2 * n);
    for gear in [Gear::Forward, Gear::Reverse] {
        for i in 0..n {
            let steer = if n == 1 { 0.0 } else { -steer_max_rad + 2.0 * steer_max_rad * i as f64 / (n - 1) as f64 };
            let kappa = steer.tan() / params.wheelbase_m;
            let len = cfg.primitive_length_m;
            let o = Pose2::new(0.0, 0.0, 0.0);
            let m = ((len / step_m).ceil() as usize).max(1);
            let ds = gear.sign() * len / m as f64;
            let end = RelPose::from_pose(&advance(&o, kappa, gear.sign() * len));
            let mut checks = vec![end];
            checks.extend((1..m).map(|k| RelPose::from_pose(&advance(&o, kappa, ds * k as f64))));
            let steer_cost = cfg.steer_cost_per_m * len * steer.abs() / steer_max_rad;
            let (fwd, rev) = (len + steer_cost, len * cfg.reverse_cost_factor + steer_cost);
            let cost = if gear == Gear::Reverse { [rev, fwd] } else { [fwd, rev] };
            out.push(Primitive { gear, steer_index: i as u8, curvature_1pm: kappa, length_m: len, end, checks, cost });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_valid_and_round_trips_through_toml() {
        let cfg = PlannerConfig::default();
        cfg.validate().expect("default is valid");
        let text = toml::to_string(&cfg).expect("serialise");
        let back: PlannerConfig = toml::from_str(&text).expect("parse");
        assert_eq!(back, cfg);
        // Partial files take the defaults for the rest; unknown keys are errors.
        let partial: PlannerConfig =
            toml::from_str("direction = \"backward\"\nsafety_margin_m = 0.2").expect("partial");
        assert_eq!(partial.direction, SearchDirection::Backward);
        assert_eq!(partial.max_expansions, cfg.max_expansions);
        let err = toml::from_str::<PlannerConfig>("max_expansion = 3").expect_err("typo");
        assert!(err.to_string().contains("max_expansion"), "{err}");
        let bad = PlannerConfig { primitive_length_m: 0.3, ..PlannerConfig::default() };
        assert!(matches!(bad.validate(), Err(PlanError::Config(m)) if m.contains("primitive_length_m")));
        let bad = PlannerConfig { steer_fraction: 1.2, ..PlannerConfig::default() };
        assert!(Planner::new(bad, &VehicleParams::default()).is_err());
    }

    #[test]
    fn primitives_are_exact_arcs() {
        let params = VehicleParams::default();
        let p = Planner::new(PlannerConfig::default(), &params).expect("planner");
        assert_eq!(p.primitives.len(), 2 * p.cfg.steer_count);
        for prim in &p.primitives {
            // End poses lie on the circle of radius 1/kappa through the origin.
            if prim.curvature_1pm.abs() > 1e-9 {
                let r = 1.0 / prim.curvature_1pm;
                let d = prim.end.x.hypot(prim.end.y - r);
                assert!((d - r.abs()).abs() < 1e-9);
                assert!((prim.end.yaw - prim.gear.sign() * prim.length_m * prim.curvature_1pm).abs() < 1e-9);
            }
            // Consecutive checks are at most one step apart (sorted back by arc length).
            let mut pts: Vec<(f64, f64)> = prim.checks.iter().map(|c| (c.x, c.y)).collect();
            pts.push((0.0, 0.0));
            pts.sort_by(|a, b| (a.0.abs() + a.1.abs()).total_cmp(&(b.0.abs() + b.1.abs())));
            for w in pts.windows(2) {
                assert!((w[0].0 - w[1].0).hypot(w[0].1 - w[1].1) <= p.cfg.collision_step_m + 1e-9);
            }
        }
        assert!((p.turning_radius_m() - params.wheelbase_m / (0.9 * params.max_steer_rad).tan()).abs() < 1e-12);
    }
}
