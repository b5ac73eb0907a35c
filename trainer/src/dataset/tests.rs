//! Tests of the builder on recordings made in the test, without zenoh: in-process
//! episodes (`seg_eval::rollout::run_expert_episode`, plus two scripted ones for a
//! collision and a timeout) written to MCAP with seg-bag's writer exactly as the graph's
//! nodes publish them (nodes/node/README.md: per tick clock, states, scan, expert,
//! command, status; START before and END after the episode).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::too_many_lines)]

use super::build::{BuildOptions, BuildOutput, build, write};
use super::summary::{DropReason, read_summaries, render};
use super::{DatasetArgs, DatasetConfig, DatasetError, run_cli};
use crate::data::Dataset;
use seg_bag::{BagWriter, WriterOptions};
use seg_convert::{
    episode_result_to_msg, expert_action_to_msg, expert_command_to_msg, scenario_to_msg, step_status_to_msg,
    vehicle_state_to_msg,
};
use seg_eval::rollout::{EpisodeRecord, EpisodeSpec, RolloutConfig, TickRecord, run_expert_episode, scenario_seed};
use seg_expert::{DriverStatus, ExpertOutput};
use seg_lidar::observation::target_in_ev_frame;
use seg_lidar::{Lidar, LidarConfig, ObservationBuilder, ObservationConfig, Scan, box_center};
use seg_msgs::{Clock, ControlCommand, EpisodeEvent, ExpertAction, Header};
use seg_world::{Action, Agent, Env, EnvConfig, Gear, Outcome, Scenario, TaskType, reward};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const DT_NS: u64 = 100_000_000;

/// An episode as the test records it.
struct Ep {
    rec: EpisodeRecord,
    /// The scan of every tick, then of the final state.
    scans: Vec<Scan>,
}

fn lidar() -> Lidar {
    Lidar::new(LidarConfig::default()).unwrap()
}

/// The scans the lidar node publishes: cast from the EV box centre in the scenario's
/// static world against the OV.
fn scans_of(cfg: &EnvConfig, rec: &EpisodeRecord) -> Vec<Scan> {
    let env = Env::with_scenario(cfg.clone(), &rec.scenario).unwrap();
    let lidar = lidar();
    let p = &cfg.vehicle;
    let cast = |ev: &seg_world::VehicleState, ov: Option<&seg_world::VehicleState>| {
        let others: Vec<_> = ov.map(|o| p.footprint(&o.pose)).into_iter().collect();
        lidar.scan(env.world(), &box_center(ev, p), &others)
    };
    let mut out: Vec<Scan> = rec.ticks.iter().map(|t| cast(&t.ev, t.ov.as_ref())).collect();
    out.push(cast(&rec.ev_final, rec.ov_final.as_ref()));
    out
}

fn expert_output(executed: Action, expert: Action, noise: bool) -> ExpertOutput {
    let grid = seg_world::ActionGrid::default();
    ExpertOutput {
        proposal: expert,
        expert_index: grid.project(expert).0,
        expert_action: expert,
        executed_index: grid.project(executed).0,
        executed,
        noise,
        status: DriverStatus::Tracking,
        replans: 0,
        tracking: None,
    }
}

/// A scripted episode: `actions(tick)` for the EV, braking for the OV.
fn scripted(cfg: &EnvConfig, scenario: &Scenario, actions: impl Fn(u64) -> (Action, Action)) -> EpisodeRecord {
    let mut env = Env::with_scenario(cfg.clone(), scenario).unwrap();
    let mut ticks = Vec::new();
    while !env.done() {
        let k = env.tick();
        let (exec, star) = actions(k);
        let ov_out = env.ov().map(|_| expert_output(seg_world::env::HOLD, seg_world::env::HOLD, false));
        let (ev, ov) = (*env.ev(), env.ov().copied());
        let time_s = env.time_s();
        let status = env.step(exec, ov_out.map(|o| o.executed));
        ticks.push(TickRecord {
            tick: k,
            time_s,
            ev,
            ov,
            ev_out: expert_output(exec, star, exec != star),
            ov_out,
            status,
        });
    }
    EpisodeRecord {
        spec: EpisodeSpec { task_type: scenario.task_type, slot: scenario.ev_slot, index: 0, seed: scenario.seed },
        scenario: scenario.clone(),
        result: env.episode_result().cloned().unwrap(),
        ev_final: *env.ev(),
        ov_final: env.ov().copied(),
        ticks,
        ev_paths: Vec::new(),
        ov_paths: Vec::new(),
    }
}

/// Three expert episodes (types i, ii, iii), a scripted collision and a scripted
/// timeout, computed once for all tests.
fn episodes() -> &'static [Ep] {
    static EPS: OnceLock<Vec<Ep>> = OnceLock::new();
    EPS.get_or_init(|| {
        let cfg = RolloutConfig::default();
        let mut recs = Vec::new();
        for (i, t) in [TaskType::I, TaskType::Ii, TaskType::Iii].into_iter().enumerate() {
            let spec = EpisodeSpec { task_type: t, slot: 15, index: 0, seed: scenario_seed(7, t, 15, i as u32) };
            recs.push(run_expert_episode(&cfg, spec, true).unwrap());
        }
        // Full throttle, full left lock: into the north row within a few seconds.
        let sc = Scenario::generate(&cfg.env, 11, TaskType::Ii, 16).unwrap();
        recs.push(scripted(&cfg.env, &sc, |_| (Action::new(1.0, 1.0, 1.0), Action::new(-1.0, 0.0, 1.0))));
        // Standing still, 2 s time limit: a timeout after 20 ticks.
        let mut sc = Scenario::generate(&cfg.env, 12, TaskType::I, 15).unwrap();
        sc.time_limit_s = 2.0;
        recs.push(scripted(&cfg.env, &sc, |k| {
            let brake = Action::new(-1.0, 0.0, 1.0);
            (if k % 3 == 0 { Action::new(0.0, 0.2, 1.0) } else { brake }, brake)
        }));
        recs.into_iter().map(|rec| Ep { scans: scans_of(&cfg.env, &rec), rec }).collect()
    })
}

/// What to leave out of or change in a recording.
#[derive(Clone, Copy, Debug, Default)]
struct Faults {
    /// Skip the `/ego/scan` of (episode, tick).
    drop_scan: Option<(u32, u32)>,
    /// Record a different command than the one applied at (episode, tick).
    wrong_cmd: Option<(u32, u32)>,
    /// Stop after this many ticks of the last episode, flushing what came before (the
    /// returned offset is where the file then ended).
    cut_last_after: Option<u32>,
    /// (episode, ticks): record a first attempt of that episode which the sim aborts
    /// after that many ticks (its commands wrong, so that using them would show), then
    /// the episode again, as the sim's `episode_restarts` does.
    abort: Option<(u32, u32)>,
}

/// Writes `eps` as one recording (the sim's global tick runs on over episodes).
/// Returns the file size at the cut when `faults.cut_last_after` is set.
fn record(path: &Path, eps: &[Ep], faults: Faults) -> Option<u64> {
    let opts = WriterOptions { chunk_size: 16 * 1024, ..WriterOptions::default() };
    let mut w = BagWriter::create(path, opts).unwrap();
    let env_cfg = EnvConfig::default();
    let mut g = 0u64;
    let mut cut_at = None;
    for (e, ep) in eps.iter().enumerate() {
        let e = e as u32;
        let rec = &ep.rec;
        let header = |g: u64| Header::new(seg_msgs::Time::of_tick(g, DT_NS), "map");
        let ns = |g: u64| g * DT_NS;
        let sc = scenario_to_msg(&rec.scenario);
        let start_at = |g: u64| EpisodeEvent {
            header: header(g),
            episode: e,
            kind: EpisodeEvent::KIND_START,
            scenario: sc.clone(),
            ..EpisodeEvent::default()
        };
        if let Some((_, n)) = faults.abort.filter(|(a, _)| *a == e) {
            w.write_message("/episode", &start_at(g), ns(g)).unwrap();
            for (k, t) in rec.ticks.iter().take(n as usize).enumerate() {
                let (k, h) = (k as u32, header(g));
                let state = vehicle_state_to_msg(&t.ev, Agent::Ego, h.clone(), e, k, Gear::Forward);
                w.write_message("/ego/state", &state, ns(g)).unwrap();
                let mut cmd = expert_command_to_msg(&t.ev_out, h.clone(), e, k, ControlCommand::AGENT_EGO);
                cmd.accel = -cmd.accel - 0.5;
                w.write_message("/ego/cmd", &cmd, ns(g)).unwrap();
                g += 1;
            }
            // The unfinished tick's ego state, then the abort stamped with it.
            let t = &rec.ticks[n as usize];
            let h = header(g);
            let state = vehicle_state_to_msg(&t.ev, Agent::Ego, h.clone(), e, n, Gear::Forward);
            w.write_message("/ego/state", &state, ns(g)).unwrap();
            let abort = EpisodeEvent {
                header: h,
                episode: e,
                kind: EpisodeEvent::KIND_END,
                scenario: sc.clone(),
                outcome: EpisodeEvent::OUTCOME_ABORTED,
                ticks: n,
                ..EpisodeEvent::default()
            };
            w.write_message("/episode", &abort, ns(g)).unwrap();
            g += 1;
        }
        w.write_message("/episode", &start_at(g), ns(g)).unwrap();
        let (mut ev_gear, mut ov_gear) = (Gear::Forward, Gear::Forward);
        let last_episode = e as usize + 1 == eps.len();
        for (k, t) in rec.ticks.iter().enumerate() {
            let k = k as u32;
            if last_episode && faults.cut_last_after == Some(k) {
                w.flush().unwrap();
                cut_at = Some(std::fs::metadata(path).unwrap().len());
            }
            let h = header(g);
            w.write_message("/clock", &Clock { clock: seg_msgs::Time::of_tick(g, DT_NS) }, ns(g)).unwrap();
            w.write_message("/ego/state", &vehicle_state_to_msg(&t.ev, Agent::Ego, h.clone(), e, k, ev_gear), ns(g))
                .unwrap();
            if let Some(ov) = &t.ov {
                w.write_message("/ov/state", &vehicle_state_to_msg(ov, Agent::Ov, h.clone(), e, k, ov_gear), ns(g))
                    .unwrap();
            }
            if faults.drop_scan != Some((e, k)) {
                let scan = ep.scans[k as usize].to_msg(Header::new(seg_msgs::Time::of_tick(g, DT_NS), "ego"), 0.1);
                w.write_message("/ego/scan", &scan, ns(g)).unwrap();
            }
            w.write_message(
                "/ego/expert",
                &expert_action_to_msg(&t.ev_out, None, h.clone(), e, k, ExpertAction::AGENT_EGO),
                ns(g),
            )
            .unwrap();
            let mut cmd = expert_command_to_msg(&t.ev_out, h.clone(), e, k, ControlCommand::AGENT_EGO);
            if faults.wrong_cmd == Some((e, k)) {
                cmd.accel = if cmd.accel > 0.0 { -1.0 } else { 1.0 };
            }
            w.write_message("/ego/cmd", &cmd, ns(g)).unwrap();
            if let Some(o) = &t.ov_out {
                w.write_message(
                    "/ov/expert",
                    &expert_action_to_msg(o, None, h.clone(), e, k, ExpertAction::AGENT_OV),
                    ns(g),
                )
                .unwrap();
                w.write_message("/ov/cmd", &expert_command_to_msg(o, h.clone(), e, k, ControlCommand::AGENT_OV), ns(g))
                    .unwrap();
                ov_gear = Gear::from_action(o.executed.gear);
            }
            let r_unsafe = reward::unsafe_penalty(&env_cfg.reward, t.ev_out.executed, t.ev_out.expert_action);
            w.write_message("/status", &step_status_to_msg(&t.status, h, e, k, r_unsafe), ns(g)).unwrap();
            ev_gear = Gear::from_action(t.ev_out.executed.gear);
            g += 1;
        }
        let (outcome, metrics) = episode_result_to_msg(&rec.result);
        let end = EpisodeEvent {
            header: header(g - 1),
            episode: e,
            kind: EpisodeEvent::KIND_END,
            scenario: sc,
            outcome,
            metrics,
            ticks: rec.ticks.len() as u32,
        };
        w.write_message("/episode", &end, ns(g - 1)).unwrap();
    }
    w.finish().unwrap();
    cut_at
}

/// `eps` recorded with `faults` into `run.mcap` of a new temporary folder (kept alive
/// by the returned guard).
fn recorded(eps: &[Ep], faults: Faults) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    record(&path, eps, faults);
    (dir, path)
}

fn build_from(paths: &[PathBuf], sets: &[&str]) -> Result<BuildOutput, DatasetError> {
    let sets: Vec<String> = sets.iter().map(|s| (*s).to_owned()).collect();
    let cfg = DatasetConfig::load(None, &sets)?;
    build(paths, &cfg, &BuildOptions::default())
}

fn row3(v: &[f32], i: usize) -> [f32; 3] {
    [v[3 * i], v[3 * i + 1], v[3 * i + 2]]
}

/// The states `seg-lidar`'s builder (with `cfg`) makes from an episode's scans and
/// states: ticks `0..=n`, the last from the replayed final state.
fn builder_states(ep: &Ep, cfg: &ObservationConfig) -> Vec<seg_lidar::Observation> {
    let rec = &ep.rec;
    let n = rec.ticks.len();
    let vehicle = EnvConfig::default().vehicle;
    let target = Env::with_scenario(EnvConfig::default(), &rec.scenario).unwrap().ev_target();
    let mut ob = ObservationBuilder::new(cfg, &LidarConfig::default()).unwrap();
    (0..=n)
        .map(|t| {
            let ev = if t < n { rec.ticks[t].ev } else { rec.ev_final };
            ob.push(&ep.scans[t], &ev, &vehicle, &target).unwrap()
        })
        .collect()
}

/// With `motion_compensate`, every state has its own block of `K` frames, and those are
/// the stacks `seg-lidar`'s builder makes with compensation on (the policy's at run time).
#[test]
fn motion_compensated_stacks_are_the_builders() {
    let eps = episodes();
    let (_dir, path) = recorded(eps, Faults::default());
    let raw = build_from(std::slice::from_ref(&path), &[]).unwrap();
    let out = build_from(std::slice::from_ref(&path), &["motion_compensate=true"]).unwrap();
    let (m, a) = (&out.meta, &out.arrays);
    let (k, l) = (4usize, 360usize);
    let ticks: usize = eps.iter().map(|e| e.rec.ticks.len()).sum();
    assert!(m.motion_compensate && !raw.meta.motion_compensate);
    assert_eq!(m.transitions, ticks);
    assert_eq!(m.frames, (ticks + eps.len()) * k);
    // The rest of the data set is the raw build's.
    assert_eq!(
        (&a.pose, &a.action, &a.reward, &a.done),
        (&raw.arrays.pose, &raw.arrays.action, &raw.arrays.reward, &raw.arrays.done)
    );
    let obs_cfg = ObservationConfig { k, motion_compensate: true };
    let stack_of = |idx: &[i64]| -> Vec<f32> {
        idx.iter().flat_map(|&f| a.frames[f as usize * l..(f as usize + 1) * l].iter().copied()).collect()
    };
    let (mut row, mut moved, mut raw_diff, mut warped_diff) = (0usize, 0usize, 0.0f64, 0.0f64);
    for ep in eps {
        let rec = &ep.rec;
        let n = rec.ticks.len();
        let obs = builder_states(ep, &obs_cfg);
        for t in 0..n {
            let i = row + t;
            assert_eq!(stack_of(&a.obs_idx[i * k..(i + 1) * k]), obs[t].scans, "t {t}");
            assert_eq!(stack_of(&a.next_obs_idx[i * k..(i + 1) * k]), obs[t + 1].scans, "next t {t}");
            // Where the EV drives, the compensated difference of the last two scans is
            // much smaller than the raw one.
            if rec.ticks[t].ev.speed_mps.abs() > 1.0 && t >= 1 {
                let d = |s: &[f32]| {
                    s[(k - 1) * l..]
                        .iter()
                        .zip(&s[(k - 2) * l..(k - 1) * l])
                        .map(|(x, y)| f64::from((x - y).abs()))
                        .sum::<f64>()
                };
                let raw_stack = &raw.arrays.obs_idx[i * k..(i + 1) * k];
                let raw_s: Vec<f32> = raw_stack
                    .iter()
                    .flat_map(|&f| raw.arrays.frames[f as usize * l..(f as usize + 1) * l].iter().copied())
                    .collect();
                raw_diff += d(&raw_s);
                warped_diff += d(&obs[t].scans);
                moved += 1;
            }
        }
        row += n;
    }
    assert!(moved > 50, "{moved} moving states");
    assert!(warped_diff < 0.25 * raw_diff, "compensated {warped_diff} against raw {raw_diff}");
}

#[test]
fn transitions_states_rewards_and_done_flags_match_the_rollouts() {
    let eps = episodes();
    let outcomes: Vec<Outcome> = eps.iter().map(|e| e.rec.result.outcome).collect();
    assert_eq!(outcomes[3], Outcome::Collision, "the scripted crash");
    assert_eq!(outcomes[4], Outcome::Timeout, "the scripted standstill");
    let (dir, path) = recorded(eps, Faults::default());
    let out = build_from(std::slice::from_ref(&path), &[]).unwrap();
    let (m, a, s) = (&out.meta, &out.arrays, &out.summary);
    let k = 4usize;
    let l = 360usize;

    // Counts: one transition per tick, one frame per tick plus the terminal one.
    let ticks: usize = eps.iter().map(|e| e.rec.ticks.len()).sum();
    assert_eq!(m.transitions, ticks);
    assert_eq!(m.frames, ticks + eps.len());
    assert_eq!(m.episodes, eps.len());
    assert_eq!((m.k, m.l, m.range_max_m, m.dt_s), (k, l, 80.0, 0.1));
    assert_eq!(s.dropped.len(), 0, "{:?}", s.dropped);
    assert_eq!(s.checks.replay_max_state_error, 0.0, "the replay is bit-identical");
    assert_eq!(s.checks.terminal_scan_recast_max_abs_m, 0.0);
    assert_eq!(s.checks.recorded_reward_max_abs_diff, 0.0);
    assert_eq!(s.checks.off_grid_actions, 0);
    assert_eq!(m.episodes_per_task_type.get("i"), Some(&2));
    assert_eq!(m.episodes_per_task_type.get("ii"), Some(&2));
    assert_eq!(m.episodes_per_task_type.get("iii"), Some(&1));
    assert_eq!(s.outcomes_per_task_type["i"].get("timeout"), Some(&1));
    assert_eq!(s.outcomes_per_task_type["ii"].get("collision"), Some(&1));

    let vehicle = EnvConfig::default().vehicle;
    let rc = seg_world::RewardConfig::default();
    let mut row = 0usize;
    let mut frame0 = 0usize;
    for (ei, ep) in eps.iter().enumerate() {
        let rec = &ep.rec;
        let n = rec.ticks.len();
        let target = Env::with_scenario(EnvConfig::default(), &rec.scenario).unwrap().ev_target();
        let row_ = &s.episode_table[ei];
        assert_eq!((row_.first_transition, row_.first_frame, row_.ticks), (row, frame0, n));
        // The state builder of seg-lidar, fed the same scans, gives the same states.
        let obs = builder_states(ep, &ObservationConfig { k, ..ObservationConfig::default() });
        for t in 0..n {
            let i = row + t;
            let idx = &a.obs_idx[i * k..(i + 1) * k];
            let next = &a.next_obs_idx[i * k..(i + 1) * k];
            // K-stack padding at the start: the first scan repeated.
            let want: Vec<i64> = (0..k).map(|j| (frame0 + (t + j + 1).saturating_sub(k)) as i64).collect();
            assert_eq!(idx, want.as_slice(), "episode {ei} t {t}");
            if t == 0 {
                assert!(idx.iter().all(|&f| f == frame0 as i64));
            }
            let stack: Vec<f32> =
                idx.iter().flat_map(|&f| a.frames[f as usize * l..(f as usize + 1) * l].iter().copied()).collect();
            assert_eq!(stack, obs[t].scans, "stack of episode {ei} t {t}");
            assert_eq!(row3(&a.pose, i), obs[t].target_pose);
            assert_eq!(a.motion[3 * i..3 * i + 3], obs[t].ego_motion);
            // s_t+1 is the following tick's state (the replayed final state after the last step).
            let next_stack: Vec<f32> =
                next.iter().flat_map(|&f| a.frames[f as usize * l..(f as usize + 1) * l].iter().copied()).collect();
            assert_eq!(next_stack, obs[t + 1].scans, "next stack of episode {ei} t {t}");
            assert_eq!(row3(&a.next_pose, i), obs[t + 1].target_pose);
            assert_eq!(a.next_motion[3 * i..3 * i + 3], obs[t + 1].ego_motion);
            if t + 1 < n {
                assert_eq!(next, &a.obs_idx[(i + 1) * k..(i + 2) * k]);
                assert_eq!(row3(&a.next_pose, i), row3(&a.pose, i + 1));
            } else {
                let fin = target_in_ev_frame(&rec.ev_final, &vehicle, &target);
                assert_eq!(row3(&a.next_pose, i), fin);
            }
            // Actions.
            let tk = &rec.ticks[t];
            assert_eq!(row3(&a.action, i), tk.ev_out.executed.to_array().map(|x| x as f32));
            assert_eq!(a.action_index[i], i64::from(tk.ev_out.executed_index));
            assert_eq!(row3(&a.expert_action, i), tk.ev_out.expert_action.to_array().map(|x| x as f32));
            // Rewards: the world's own terms of the step, plus r_u.
            let r_u = reward::unsafe_penalty(&rc, tk.ev_out.executed, tk.ev_out.expert_action);
            let want = tk.status.reward.goal + tk.status.reward.progress + tk.status.reward.collision + r_u;
            assert_eq!(a.reward[i], want as f32, "reward of episode {ei} t {t}");
            // Done: on the last step of a parked or collided episode only.
            let last = t + 1 == n;
            let terminal = last && rec.result.outcome != Outcome::Timeout;
            assert_eq!(a.done[i], if terminal { 1.0 } else { 0.0 }, "done of episode {ei} t {t}");
            assert_eq!(a.episode[i], ei as i64);
            let want_type = match rec.scenario.task_type {
                TaskType::I => 0,
                TaskType::Ii => 1,
                TaskType::Iii => 2,
            };
            assert_eq!(a.task_type[i], want_type);
        }
        row += n;
        frame0 += n + 1;
    }
    // The timeout episode is never done; the collision gets -c_c on its last step.
    let crash = &s.episode_table[3];
    let last = crash.first_transition + crash.ticks - 1;
    assert!(a.reward[last] < -19.0, "{}", a.reward[last]);
    let timeout = &s.episode_table[4];
    assert!(a.done[timeout.first_transition..timeout.first_transition + timeout.ticks].iter().all(|&d| d == 0.0));

    // The file: the trainer loads it; the header carries both summaries.
    let file = dir.path().join("ds.safetensors");
    let bytes = write(&file, &out).unwrap();
    let ds = Dataset::load(&file).unwrap();
    assert_eq!(ds.meta, out.meta);
    assert_eq!(ds.len(), ticks);
    let (meta, build, size) = read_summaries(&file).unwrap();
    assert_eq!((meta, size), (out.meta.clone(), bytes));
    assert_eq!(build.as_ref(), Some(&out.summary));
    let text = render(&file, size, &out.meta, build.as_ref());
    assert!(text.contains("task type") && text.contains("progress") && text.contains("run.mcap"), "{text}");
    assert!(!dir.path().join("ds.safetensors.partial").exists());
}

/// An attempt the sim aborted and restarted (sim param `episode_restarts`: an END of
/// outcome ABORTED, then the episode again from its START) is dropped with all its
/// messages: the data set equals the one of the same episodes recorded without it.
#[test]
fn an_aborted_attempt_is_dropped_and_the_restart_is_used() {
    let dir = tempfile::tempdir().unwrap();
    let (plain, restarted) = (dir.path().join("plain.mcap"), dir.path().join("restarted.mcap"));
    record(&plain, &episodes()[..3], Faults::default());
    record(&restarted, &episodes()[..3], Faults { abort: Some((1, 40)), ..Faults::default() });
    let a = build_from(&[plain], &[]).unwrap();
    let b = build_from(&[restarted], &[]).unwrap();
    assert!(b.summary.dropped.is_empty(), "{:?}", b.summary.dropped);
    assert_eq!((a.meta.episodes, b.meta.episodes), (3, 3));
    assert_eq!(a.meta.transitions, b.meta.transitions);
    assert_eq!(a.arrays.action, b.arrays.action, "the aborted attempt's commands leaked in");
    assert_eq!(a.arrays.reward, b.arrays.reward);
    assert_eq!(a.arrays.pose, b.arrays.pose);
    assert_eq!(a.arrays.frames, b.arrays.frames);
}

#[test]
fn reward_constants_change_without_re_collecting() {
    let eps = episodes();
    let (_dir, path) = recorded(eps, Faults::default());
    let sets = ["reward.c_goal=50", "reward.c_unsafe=0.5", "reward.lambda=2", "reward.c_collision=10"];
    let out = build_from(&[path], &sets).unwrap();
    let rc = &out.meta.reward;
    assert_eq!((rc.c_goal, rc.c_unsafe, rc.lambda, rc.c_collision), (50.0, 0.5, 2.0, 10.0));
    assert_eq!(&out.summary.config.reward, rc);
    // The recording's own terms still check against env.reward (unchanged).
    assert_eq!(out.summary.checks.recorded_reward_max_abs_diff, 0.0);
    // Every reward is eqs. 8-12 with the new constants, from the world's own distances.
    let mut row = 0;
    for ep in eps {
        let env = Env::with_scenario(EnvConfig::default(), &ep.rec.scenario).unwrap();
        let d_total = env.initial_distance_m();
        for t in &ep.rec.ticks {
            let st = &t.status;
            let want = reward::goal(rc, st.done == Some(Outcome::Success))
                + reward::progress(rc, st.se2_distance_m, d_total)
                + reward::collision(rc, st.collision.is_some_and(|c| c.agent == Agent::Ego))
                + reward::unsafe_penalty(rc, t.ev_out.executed, t.ev_out.expert_action);
            assert_eq!(out.arrays.reward[row], want as f32, "row {row}");
            row += 1;
        }
    }
    let succ: Vec<_> = out.summary.episode_table.iter().filter(|r| r.outcome == "success").collect();
    assert!(!succ.is_empty(), "{:?}", out.summary.outcomes_per_task_type);
    for r in succ {
        assert!(out.arrays.reward[r.first_transition + r.ticks - 1] > 49.0);
    }
}

#[test]
fn a_truncated_file_warns_and_keeps_the_complete_episodes() {
    let eps = episodes();
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    record(&full, eps, Faults::default());
    let cut = dir.path().join("cut.mcap");
    let half = eps.last().unwrap().rec.ticks.len() as u32 / 2;
    let at = record(&cut, eps, Faults { cut_last_after: Some(half), ..Faults::default() }).unwrap();
    // A killed recorder: the file ends a little way into the next (unfinished) chunk.
    let bytes = std::fs::read(&cut).unwrap();
    std::fs::write(&cut, &bytes[..usize::try_from(at).unwrap() + 100]).unwrap();

    let whole = build_from(&[full], &[]).unwrap();
    let part = build_from(std::slice::from_ref(&cut), &[]).unwrap();
    let s = &part.summary;
    assert!(!s.sources[0].finalised && s.sources[0].lost_bytes > 0);
    let name = cut.display().to_string();
    assert!(s.warnings.iter().any(|w| w.contains(&name) && w.contains("not finalised")), "{:?}", s.warnings);
    // Every episode but the cut-off last one, each exactly as in the full file.
    assert_eq!(part.meta.episodes, eps.len() - 1);
    assert_eq!(s.dropped.len(), 1);
    assert_eq!((s.dropped[0].episode, s.dropped[0].reason), (eps.len() as u32 - 1, DropReason::NoEnd));
    assert!(s.warnings.iter().any(|w| w.contains("dropped (no_end)")), "{:?}", s.warnings);
    let n = part.meta.transitions;
    assert_eq!(n, eps[..eps.len() - 1].iter().map(|e| e.rec.ticks.len()).sum::<usize>());
    assert_eq!(part.arrays.reward, whole.arrays.reward[..n]);
    assert_eq!(part.arrays.obs_idx, whole.arrays.obs_idx[..4 * n]);
    assert_eq!(part.arrays.frames, whole.arrays.frames[..part.arrays.frames.len()]);
    // --strict refuses to drop it.
    let cfg = DatasetConfig::default();
    let e = build(&[cut], &cfg, &BuildOptions { strict: true, progress: false }).unwrap_err().to_string();
    assert!(e.contains("cut off") && e.contains("--strict"), "{e}");
}

#[test]
fn a_missing_file_or_empty_folder_is_an_error_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope/run.mcap");
    let e = build_from(std::slice::from_ref(&missing), &[]).unwrap_err().to_string();
    assert!(e.contains(&missing.display().to_string()), "{e}");
    let e = build_from(&[dir.path().to_path_buf()], &[]).unwrap_err().to_string();
    assert!(e.contains(&dir.path().display().to_string()) && e.contains(".mcap"), "{e}");
    assert!(matches!(build_from(&[], &[]), Err(DatasetError::NoInput)));
    let e = run_cli(&DatasetArgs {
        recordings: Vec::new(),
        out: None,
        info: Some(missing.clone()),
        config: None,
        sets: Vec::new(),
        strict: false,
        json: false,
        no_progress: true,
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains(&missing.display().to_string()), "{e}");
}

#[test]
fn a_missing_tick_message_drops_the_episode_naming_tick_and_topic() {
    let eps = episodes();
    let (_dir, path) = recorded(eps, Faults { drop_scan: Some((1, 5)), ..Faults::default() });
    let out = build_from(std::slice::from_ref(&path), &[]).unwrap();
    let s = &out.summary;
    assert_eq!(out.meta.episodes, eps.len() - 1);
    assert_eq!(s.dropped.len(), 1);
    let d = &s.dropped[0];
    assert_eq!((d.episode, d.reason), (1, DropReason::MissingMessage));
    assert!(d.detail.contains("tick 5") && d.detail.contains("/ego/scan"), "{}", d.detail);
    assert_eq!(s.dropped_per_reason.get("missing_message"), Some(&1));
    assert_eq!(s.sources[0].episodes_found, eps.len());
    assert_eq!(s.sources[0].episodes_used, eps.len() - 1);
    // The episode table skips it: the recorded episode numbers of the rows.
    let recorded: Vec<u32> = s.episode_table.iter().map(|r| r.recorded_episode).collect();
    assert_eq!(recorded, vec![0, 2, 3, 4]);
    let e = build(&[path], &DatasetConfig::default(), &BuildOptions { strict: true, progress: false })
        .unwrap_err()
        .to_string();
    assert!(e.contains("episode 1") && e.contains("tick 5") && e.contains("/ego/scan"), "{e}");
}

#[test]
fn commands_that_do_not_reproduce_the_states_drop_the_episode() {
    let eps = episodes();
    let (_dir, path) = recorded(&eps[..1], Faults { wrong_cmd: Some((0, 3)), ..Faults::default() });
    let e = build_from(std::slice::from_ref(&path), &[]).unwrap_err().to_string();
    assert!(e.contains("replay_diverged") || e.contains("replayed"), "{e}");
    let cfg = DatasetConfig::default();
    let e = build(&[path], &cfg, &BuildOptions { strict: true, progress: false }).unwrap_err().to_string();
    assert!(e.contains("tick 4") && e.contains("/ego/state"), "{e}");
}

#[test]
fn config_errors_name_the_key_and_files_load() {
    let e = DatasetConfig::load(None, &["reward.c_gaol=1".into()]).unwrap_err().to_string();
    assert!(e.contains("c_gaol"), "{e}");
    let e = DatasetConfig::load(None, &["k=1".into()]).unwrap_err().to_string();
    assert!(e.contains('k'), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("ds.toml");
    std::fs::write(&f, "k = 3\n[reward]\nc_goal = 40.0\n").unwrap();
    let c = DatasetConfig::load(Some(&f), &["reward.lambda=2".into()]).unwrap();
    assert_eq!((c.k, c.reward.c_goal, c.reward.lambda), (3, 40.0, 2.0));
    std::fs::write(&f, "k = 3\n[reward]\nc_gaol = 40.0\n").unwrap();
    let e = DatasetConfig::load(Some(&f), &[]).unwrap_err().to_string();
    assert!(e.contains("ds.toml") && e.contains("c_gaol"), "{e}");
}

#[test]
fn info_prints_the_summary_of_built_and_synthetic_files() {
    let eps = episodes();
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("run.mcap");
    record(&rec, &eps[3..], Faults::default());
    let out = dir.path().join("sub/ds.safetensors");
    let args = DatasetArgs {
        recordings: vec![dir.path().to_path_buf()],
        out: Some(out.clone()),
        info: None,
        config: None,
        sets: vec!["k=3".into()],
        strict: true,
        json: false,
        no_progress: true,
    };
    let text = run_cli(&args).unwrap();
    assert!(text.contains("K = 3") && text.contains("collision") && text.contains("timeout"), "{text}");
    let info = DatasetArgs { recordings: Vec::new(), out: None, info: Some(out.clone()), sets: Vec::new(), ..args };
    assert_eq!(run_cli(&info).unwrap(), text, "--info prints what the build printed");
    let json = run_cli(&DatasetArgs { json: true, ..info.clone() }).unwrap();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["seg_dataset"]["k"], 3);
    assert_eq!(v["seg_dataset_build"]["episodes"], 2);
    // A synthetic file (no build summary) still has an info.
    let (meta, arrays) = crate::synthetic::generate(&crate::synthetic::SynthConfig::default());
    let synth = dir.path().join("synth.safetensors");
    crate::data::write(&synth, &meta, &arrays).unwrap();
    let text = run_cli(&DatasetArgs { info: Some(synth), ..info }).unwrap();
    assert!(text.contains("no build summary"), "{text}");
}

/// The committed sample recording (made by the node graph), when it exists.
#[test]
fn builds_the_committed_sample_recording() {
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("../recordings/sample.mcap");
    if !sample.exists() {
        assert!(
            std::env::var_os("SEG_REQUIRE_SAMPLE").is_none(),
            "{} is missing and SEG_REQUIRE_SAMPLE is set",
            sample.display()
        );
        eprintln!("skipped: {} does not exist yet", sample.display());
        return;
    }
    let cfg = DatasetConfig::default();
    let out = build(&[sample], &cfg, &BuildOptions { strict: true, progress: false }).unwrap();
    assert!(out.meta.transitions > 0);
    assert_eq!(out.summary.checks.replay_max_state_error, 0.0);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("sample.safetensors");
    write(&file, &out).unwrap();
    let ds = Dataset::load(&file).unwrap();
    assert_eq!(ds.len(), out.meta.transitions);
}

/// Found by seg-fuzz (target `dataset-build`): an END event with a corrupt tick count
/// (4e9) made `assemble` reserve room for that many ticks, terabytes, before it found
/// the first missing one; the allocation failed and aborted the builder.
#[test]
fn regression_dataset_end_event_with_huge_tick_count() {
    use super::episode::assemble;
    use super::read::EpisodeMsgs;
    let scenario = seg_msgs::Scenario { task_type: seg_msgs::Scenario::TASK_TYPE_I, ..Default::default() };
    let start = EpisodeEvent { kind: EpisodeEvent::KIND_START, scenario, ..Default::default() };
    let end = EpisodeEvent {
        kind: EpisodeEvent::KIND_END,
        outcome: EpisodeEvent::OUTCOME_SUCCESS,
        ticks: u32::MAX,
        ..start.clone()
    };
    let msgs = EpisodeMsgs { starts: vec![start], ends: vec![end], ..EpisodeMsgs::default() };
    let r = assemble(0, msgs, &mut std::collections::HashMap::new(), &DatasetConfig::default()).unwrap_err();
    assert_eq!(r.reason, DropReason::MissingMessage);
    assert!(r.detail.contains("tick 0"), "{}", r.detail);
}

#[test]
fn a_keep_filter_builds_only_the_episodes_that_hold_and_counts_the_others() {
    use super::{KeepHolds, build_keeping};
    let eps = episodes();
    let (_dir, path) = recorded(eps, Faults::default());
    let cfg = DatasetConfig::default();
    let v = &cfg.env.vehicle;
    // Each episode's longest hold, from the rollouts' own states (ticks 0..K, as built).
    let any = KeepHolds { min_s: 0.0, far_m: 0.0, still_mps: 0.25 };
    let holds: Vec<f64> = eps
        .iter()
        .map(|e| {
            let ego: Vec<_> = e.rec.ticks.iter().map(|t| t.ev).collect();
            let target = Env::with_scenario(cfg.env.clone(), &e.rec.scenario).unwrap().ev_target();
            any.longest_hold_s(&ego, v, &target, cfg.env.dt_s)
        })
        .collect();
    let longest = holds.iter().copied().fold(0.0, f64::max);
    assert!(longest > 0.0, "no episode of the test set holds: {holds:?}");
    let keep = KeepHolds { min_s: longest, ..any };
    let expect: Vec<usize> = (0..eps.len()).filter(|&i| holds[i] + 1e-9 >= longest).collect();
    assert!(!expect.is_empty() && expect.len() < eps.len(), "{holds:?}");

    let all = build(std::slice::from_ref(&path), &cfg, &BuildOptions::default()).unwrap();
    let none = build_keeping(std::slice::from_ref(&path), &[], &cfg, &BuildOptions::default()).unwrap();
    assert_eq!(none.meta.hash, all.meta.hash, "no filter: the same data set");
    let kept =
        build_keeping(std::slice::from_ref(&path), &[(path.clone(), keep)], &cfg, &BuildOptions::default()).unwrap();
    assert_eq!(kept.meta.episodes, expect.len());
    let ticks: usize = expect.iter().map(|&i| eps[i].rec.ticks.len()).sum();
    assert_eq!(kept.meta.transitions, ticks);
    let src = &kept.summary.sources[0];
    assert_eq!((src.episodes_used, src.episodes_kept_out), (expect.len(), eps.len() - expect.len()));
    assert_eq!(src.keep, Some(keep));
    assert!(kept.summary.dropped.is_empty(), "kept out is not dropped");
    assert_ne!(kept.meta.hash, all.meta.hash, "the filter is part of the hash");
    // A folder holding the file filters it too; a bad filter is named.
    let folder = path.parent().unwrap().to_path_buf();
    let by_folder =
        build_keeping(std::slice::from_ref(&folder), &[(folder.clone(), keep)], &cfg, &BuildOptions::default())
            .unwrap();
    assert_eq!(by_folder.meta.episodes, expect.len());
    let bad = KeepHolds { min_s: -1.0, ..keep };
    let e = build_keeping(std::slice::from_ref(&folder), &[(folder.clone(), bad)], &cfg, &BuildOptions::default())
        .unwrap_err();
    assert!(e.to_string().contains("keep.min_s"), "{e}");
}
