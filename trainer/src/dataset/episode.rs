//! One episode: consistency checks, the replay, and the terminal state.
//!
//! The lock-step protocol (nodes/node/README.md) publishes, per episode of `K` steps,
//! ticks `0..K` of every per-tick topic (the state *before* each step, the scan of that
//! state, the commands and the expert's decision, the status of the step) and an END
//! event with `ticks = K`. The state after the last step, `s_K`, is not published.
//! Transition `t` needs `s_t+1`, so the last one needs `s_K`: the builder replays the
//! episode in `seg_world::Env` from the START scenario with the recorded commands. The
//! replayed state before every step must equal the recorded one (within
//! `replay_tolerance`; bit-identical on the machine that recorded) and every replayed
//! step must end the way the recorded status says; then the replay's final state is
//! `s_K`, and its scan is cast with `seg_lidar::Lidar` in the scenario's static world
//! against the OV, as the lidar node does. The recast of tick `K - 1` is compared with
//! the recorded scan of tick `K - 1` to check that the lidar geometry matches.

use super::DatasetConfig;
use super::read::{
    EGO_CMD, EGO_EXPERT, EGO_SCAN, EGO_STATE, EPISODE, EpisodeMsgs, OV_CMD, OV_STATE, RecordedScan, STATUS, TickMsgs,
};
use super::summary::DropReason;
use seg_convert::{action_from_cmd, outcome_to_msg, scenario_from_msg, vehicle_state_from_msg};
use seg_lidar::{Lidar, LidarConfig, box_center};
use seg_msgs::{Outcome, StepStatus, TaskType};
use seg_world::{Env, Pose2, VehicleState, wrap_angle};
use std::collections::HashMap;
use std::hash::BuildHasher;

/// Why an episode is dropped, with the details (tick and topic where one is at fault).
#[derive(Clone, Debug, PartialEq)]
pub struct Rejected {
    /// The category (counted in the summary).
    pub reason: DropReason,
    /// In words.
    pub detail: String,
}

fn reject(reason: DropReason, detail: impl Into<String>) -> Rejected {
    Rejected { reason, detail: detail.into() }
}

/// What one step's recorded status says, as far as the data set needs it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepFacts {
    /// The EV collided (its own contact, or with the OV): `r_c`.
    pub ego_collision: bool,
    /// The outcome when this step ended the episode.
    pub outcome: Option<Outcome>,
    /// The recorded reward terms `(r_g, r_p, r_c, r_u)` (the recording's constants).
    pub recorded_terms: [f64; 4],
}

/// A checked episode with its terminal state.
#[derive(Clone, Debug)]
pub struct Assembled {
    /// Episode number in the recording.
    pub recorded_episode: u32,
    /// Scenario seed.
    pub seed: u64,
    /// Task type.
    pub task_type: TaskType,
    /// EV target slot.
    pub slot: u8,
    /// How it ended.
    pub outcome: Outcome,
    /// `K + 1` scans: ticks `0..K` as recorded, then the recast terminal scan.
    pub scans: Vec<Vec<f32>>,
    /// `range_max` of the scans.
    pub range_max: f32,
    /// `range_min` of the scans.
    pub range_min: f32,
    /// `K + 1` EV states: ticks `0..K` as recorded, then the replay's final state.
    pub ego: Vec<VehicleState>,
    /// `K` executed actions (`/ego/cmd`).
    pub executed: Vec<[f64; 3]>,
    /// `K` expert grid actions `a*` (`/ego/expert`).
    pub expert: Vec<[f64; 3]>,
    /// `K` continuous expert proposals `a~` (`/ego/expert`), clamped to `[-1, 1]`.
    pub proposal: Vec<[f64; 3]>,
    /// `K` noise flags (the executed action was a random one).
    pub noise: Vec<bool>,
    /// `K` steps' facts.
    pub steps: Vec<StepFacts>,
    /// The EV's target pose (slot centre, nose-in heading).
    pub target: Pose2,
    /// Largest replayed-vs-recorded state difference.
    pub replay_error: f64,
    /// Largest |recast - recorded| range of tick `K - 1`, metres.
    pub recast_error: f64,
}

impl Assembled {
    /// Steps `K` (= transitions).
    pub fn ticks(&self) -> usize {
        self.executed.len()
    }
}

/// Largest component difference of two kinematic states (yaw wrapped).
fn state_error(a: &VehicleState, b: &VehicleState) -> f64 {
    [
        (a.pose.x_m - b.pose.x_m).abs(),
        (a.pose.y_m - b.pose.y_m).abs(),
        wrap_angle(a.pose.yaw_rad - b.pose.yaw_rad).abs(),
        (a.speed_mps - b.speed_mps).abs(),
        (a.steer_rad - b.steer_rad).abs(),
        (a.accel_mps2 - b.accel_mps2).abs(),
    ]
    .into_iter()
    .fold(0.0, f64::max)
}

fn missing(tick: u32, topic: &str) -> Rejected {
    reject(DropReason::MissingMessage, format!("tick {tick}: no {topic} message"))
}

fn status_outcome(s: &StepStatus, tick: u32) -> Result<Option<Outcome>, Rejected> {
    s.outcome().map_err(|e| reject(DropReason::Inconsistent, format!("tick {tick}: {STATUS}: {e}")))
}

/// Checks one episode and builds its terminal state; `scans` gives up the scans it
/// uses. `Err` says why the episode is dropped.
pub fn assemble<S: BuildHasher>(
    number: u32,
    msgs: EpisodeMsgs,
    scans: &mut HashMap<u64, RecordedScan, S>,
    cfg: &DatasetConfig,
) -> Result<Assembled, Rejected> {
    let start = match msgs.starts.as_slice() {
        [s] => s,
        [] => return Err(reject(DropReason::NoStart, "no START event (the recording began during the episode)")),
        s => return Err(reject(DropReason::Inconsistent, format!("{} START events on {EPISODE}", s.len()))),
    };
    let end = match msgs.ends.as_slice() {
        [e] => e,
        [] => {
            let last = msgs.ticks.keys().next_back().map_or_else(|| "none".to_owned(), ToString::to_string);
            return Err(reject(
                DropReason::NoEnd,
                format!("no END event: the episode was cut off (last tick recorded: {last})"),
            ));
        }
        e => return Err(reject(DropReason::Inconsistent, format!("{} END events on {EPISODE}", e.len()))),
    };
    let k_ticks = end.ticks;
    if k_ticks == 0 {
        return Err(reject(DropReason::Inconsistent, "END event says 0 ticks"));
    }
    let outcome = match end.outcome() {
        Ok(Some(o)) => o,
        Ok(None) => return Err(reject(DropReason::Inconsistent, "END event has no outcome")),
        Err(e) => return Err(reject(DropReason::Inconsistent, format!("END event: {e}"))),
    };
    let task_type =
        start.scenario.task_type().map_err(|e| reject(DropReason::BadScenario, format!("START scenario: {e}")))?;
    let scenario = scenario_from_msg(&start.scenario)
        .map_err(|e| reject(DropReason::BadScenario, format!("START scenario: {e}")))?;
    let has_ov = scenario.ov_start.is_some();

    // Every per-tick message, exactly once. END's count is the file's word: reserve no
    // more than the ticks recorded (a corrupt count of 4e9 reserved terabytes).
    let reserve = (k_ticks as usize).min(msgs.ticks.len());
    let mut ticks: Vec<TickMsgs> = Vec::with_capacity(reserve);
    let mut tick_scans: Vec<RecordedScan> = Vec::with_capacity(reserve + 1);
    let mut by_tick = msgs.ticks;
    for k in 0..k_ticks {
        let t = by_tick.remove(&k).ok_or_else(|| missing(k, EGO_STATE))?;
        if let Some(topic) = t.duplicate {
            return Err(reject(DropReason::DuplicateMessage, format!("tick {k}: two {topic} messages")));
        }
        let (Some(_), Some(stamp)) = (&t.ego, t.stamp_ns) else {
            return Err(missing(k, EGO_STATE));
        };
        let scan = scans.remove(&stamp).ok_or_else(|| missing(k, EGO_SCAN))?;
        if scan.count > 1 {
            return Err(reject(DropReason::DuplicateMessage, format!("tick {k}: {} {EGO_SCAN} messages", scan.count)));
        }
        for (present, topic) in [
            (t.cmd.is_some(), EGO_CMD),
            (t.expert.is_some(), EGO_EXPERT),
            (t.status.is_some(), STATUS),
            (t.ov.is_some() || !has_ov, OV_STATE),
            (t.ov_cmd.is_some() || !has_ov, OV_CMD),
        ] {
            if !present {
                return Err(missing(k, topic));
            }
        }
        tick_scans.push(scan);
        ticks.push(t);
    }
    // Ticks past END's count (none under the protocol) are not used.
    if let Some(extra) = by_tick.keys().next() {
        tracing::debug!("episode {number}: messages of tick {extra} and later, past END's {k_ticks} ticks, not used");
    }

    // Status flags: done on the last tick only, with END's outcome.
    let mut steps = Vec::with_capacity(ticks.len());
    for (k, t) in (0..k_ticks).zip(&ticks) {
        let Some(s) = t.status.as_ref() else { return Err(missing(k, STATUS)) };
        let o = status_outcome(s, k)?;
        let last = k + 1 == k_ticks;
        if s.done != last || (last && o != Some(outcome)) || (!last && o.is_some()) {
            return Err(reject(
                DropReason::Inconsistent,
                format!(
                    "tick {k}: {STATUS} says done = {} with outcome {:?}; END says the episode ends after tick {} with {outcome:?}",
                    s.done,
                    o,
                    k_ticks - 1
                ),
            ));
        }
        steps.push(StepFacts {
            ego_collision: s.collision && s.collision_agent == StepStatus::AGENT_EGO,
            outcome: o,
            recorded_terms: [s.r_goal, s.r_progress, s.r_collision, s.r_unsafe],
        });
    }

    // Scan shape, the same on every tick.
    let beams = tick_scans[0].ranges.len();
    let (range_min, range_max) = (tick_scans[0].range_min, tick_scans[0].range_max);
    for (k, s) in (0..k_ticks).zip(&tick_scans) {
        if s.ranges.len() != beams || s.range_max != range_max || s.range_min != range_min {
            return Err(reject(
                DropReason::Inconsistent,
                format!(
                    "tick {k}: {EGO_SCAN} has {} beams, range [{}, {}] m; tick 0 had {beams}, [{range_min}, {range_max}] m",
                    s.ranges.len(),
                    s.range_min,
                    s.range_max
                ),
            ));
        }
    }

    // The replay.
    let ego: Vec<VehicleState> = ticks.iter().filter_map(|t| t.ego.as_ref()).map(vehicle_state_from_msg).collect();
    let ov: Vec<Option<VehicleState>> = ticks.iter().map(|t| t.ov.as_ref().map(vehicle_state_from_msg)).collect();
    let mut env = Env::with_scenario(cfg.env.clone(), &scenario)
        .map_err(|e| reject(DropReason::BadScenario, format!("the world rejects the START scenario: {e}")))?;
    let tol = cfg.replay_tolerance;
    let diverged = |k: u32, topic: &str, err: f64| {
        reject(
            DropReason::ReplayDiverged,
            format!(
                "tick {k}: the replayed {topic} differs from the recorded one by {err:.3e} (tolerance {tol:.1e}): \
                 the recording was made in another world (set `env.*` in the dataset config) or its commands \
                 are not the ones the simulator applied"
            ),
        )
    };
    let mut replay_error = 0.0f64;
    let mut check_states = |env: &Env, k: u32| -> Result<(), Rejected> {
        let i = k as usize;
        let e = state_error(env.ev(), &ego[i]);
        replay_error = replay_error.max(e);
        if e > tol {
            return Err(diverged(k, EGO_STATE, e));
        }
        if let (Some(a), Some(b)) = (env.ov(), ov[i].as_ref()) {
            let e = state_error(a, b);
            replay_error = replay_error.max(e);
            if e > tol {
                return Err(diverged(k, OV_STATE, e));
            }
        }
        Ok(())
    };
    check_states(&env, 0)?;
    let mut executed = Vec::with_capacity(ticks.len());
    let mut expert = Vec::with_capacity(ticks.len());
    let mut proposal = Vec::with_capacity(ticks.len());
    let mut noise = Vec::with_capacity(ticks.len());
    for (k, t) in (0..k_ticks).zip(&ticks) {
        let (Some(cmd), Some(x), Some(status)) = (&t.cmd, &t.expert, &t.status) else {
            return Err(missing(k, EGO_CMD));
        };
        let ev_action = action_from_cmd(cmd);
        let ov_action =
            if has_ov { Some(action_from_cmd(t.ov_cmd.as_ref().ok_or_else(|| missing(k, OV_CMD))?)) } else { None };
        let st = env.step(ev_action, ov_action);
        let same = st.collision.is_some() == status.collision
            && st.ev_parked == status.ev_parked
            && outcome_to_msg(st.done) == status.outcome;
        if !same {
            return Err(reject(
                DropReason::ReplayDiverged,
                format!(
                    "tick {k}: the replayed step gives collision {}, parked {}, outcome {:?}; the recorded {STATUS} \
                     says {}, {}, {:?}",
                    st.collision.is_some(),
                    st.ev_parked,
                    st.done,
                    status.collision,
                    status.ev_parked,
                    status_outcome(status, k)?
                ),
            ));
        }
        if k + 1 < k_ticks {
            check_states(&env, k + 1)?;
        }
        executed.push(ev_action.to_array());
        expert.push(x.expert_action);
        proposal.push(x.proposal.map(|v| v.clamp(-1.0, 1.0)));
        noise.push(x.noise);
    }
    let ev_final = *env.ev();
    let ov_final = env.ov().copied();

    // The terminal scan, and the check of the lidar geometry on the last recorded tick.
    let lidar = Lidar::new(LidarConfig { beams, range_max_m: f64::from(range_max), range_min_m: f64::from(range_min) })
        .map_err(|e| reject(DropReason::Inconsistent, format!("{EGO_SCAN} geometry: {e}")))?;
    let params = &cfg.env.vehicle;
    let cast = |ego: &VehicleState, ov: Option<&VehicleState>| {
        let others: Vec<_> = ov.map(|o| params.footprint(&o.pose)).into_iter().collect();
        lidar.scan(env.world(), &box_center(ego, params), &others).ranges_m
    };
    let last = ticks.len() - 1;
    let recast = cast(&ego[last], ov[last].as_ref());
    let recast_error =
        recast.iter().zip(&tick_scans[last].ranges).map(|(a, b)| f64::from((a - b).abs())).fold(0.0, f64::max);
    let terminal_scan = cast(&ev_final, ov_final.as_ref());

    let mut ego = ego;
    ego.push(ev_final);
    let mut scans_out: Vec<Vec<f32>> = tick_scans.into_iter().map(|s| s.ranges).collect();
    scans_out.push(terminal_scan);
    Ok(Assembled {
        recorded_episode: number,
        seed: scenario.seed,
        task_type,
        slot: scenario.ev_slot,
        outcome,
        scans: scans_out,
        range_max,
        range_min,
        ego,
        executed,
        expert,
        proposal,
        noise,
        steps,
        target: env.ev_target(),
        replay_error,
        recast_error,
    })
}
