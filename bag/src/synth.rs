//! Synthetic runs: the messages a graph would publish for a few episodes, with the
//! right topics, types and sim-time stamps but made-up content. For tests, benchmarks
//! and examples of the bag tool without a simulator.

use seg_msgs::topics::suffix;
use seg_msgs::{
    Clock, ControlCommand, EncodeError, EpisodeEvent, EpisodeMetrics, ExpertAction, Header, LaserScan, Message,
    Outcome, PathPoint, Pose2D, Scenario, StepStatus, TaskType, Time, VehicleState,
};

/// One synthetic episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SynthEpisode {
    /// Its task type (an OV takes part for types ii and iii).
    pub task_type: TaskType,
    /// The EV's target slot.
    pub ev_slot: u8,
    /// How it ends.
    pub outcome: Outcome,
    /// Steps it takes: every per-tick topic gets `ticks` messages (ticks `0..ticks`),
    /// as in the lock-step protocol (seg-node README).
    pub ticks: u32,
}

/// A synthetic run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SynthSpec {
    /// The episodes, in order.
    pub episodes: Vec<SynthEpisode>,
    /// Control period, ns (*default* 0.1 s).
    pub dt_ns: u64,
    /// Lidar beams per scan (*default* 360).
    pub beams: usize,
    /// Points of the expert's path (*default* 40).
    pub path_points: usize,
}

impl Default for SynthSpec {
    fn default() -> Self {
        Self { episodes: Vec::new(), dt_ns: 100_000_000, beams: 360, path_points: 40 }
    }
}

impl SynthSpec {
    /// `per_type` episodes of each task type, alternating slots S15/S16 and outcomes,
    /// each `ticks` steps long.
    pub fn per_task_type(per_type: usize, ticks: u32) -> Self {
        let outcomes = [Outcome::Success, Outcome::Collision, Outcome::TargetFailure, Outcome::Timeout];
        let mut episodes = Vec::new();
        for task_type in TaskType::ALL {
            for i in 0..per_type {
                episodes.push(SynthEpisode {
                    task_type: *task_type,
                    ev_slot: if i % 2 == 0 { 15 } else { 16 },
                    outcome: outcomes[(episodes.len()) % outcomes.len()],
                    ticks,
                });
            }
        }
        Self { episodes, ..Self::default() }
    }
}

/// One message of a synthetic run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SynthMessage {
    /// Topic suffix under the namespace (`ego/state`).
    pub suffix: &'static str,
    /// Its type.
    pub type_name: &'static str,
    /// Its sim-time stamp, ns.
    pub stamp_ns: u64,
    /// Its CDR payload.
    pub payload: Vec<u8>,
}

impl SynthMessage {
    /// The MCAP topic of the message (`/ego/state`).
    pub fn topic(&self) -> String {
        format!("/{}", self.suffix)
    }
}

struct Out(Vec<SynthMessage>);

impl Out {
    fn push<T: Message>(&mut self, suffix: &'static str, stamp: Time, msg: &T) -> Result<(), EncodeError> {
        self.0.push(SynthMessage {
            suffix,
            type_name: T::TYPE_NAME,
            stamp_ns: crate::types::time_to_ns(stamp),
            payload: seg_msgs::encode(msg)?,
        });
        Ok(())
    }
}

/// Every message of the run, in the lock-step protocol's publication order (START;
/// per tick: clock, states, scan, expert and command per driver, status; END); sim
/// time runs on over episodes.
pub fn synthesize(spec: &SynthSpec) -> Result<Vec<SynthMessage>, EncodeError> {
    let mut out = Out(Vec::new());
    let mut global_tick = 0u64;
    for (number, ep) in spec.episodes.iter().enumerate() {
        let episode = number as u32;
        let has_ov = ep.task_type.has_ov();
        let scenario = Scenario {
            seed: 1000 + u64::from(episode),
            task_type: ep.task_type.to_wire(),
            ev_slot: ep.ev_slot,
            ov_slot: if has_ov { 17 } else { Scenario::SLOT_NONE },
            ev_start: Pose2D { x: -20.0, y: 0.5, theta: 0.0 },
            ov_start: Pose2D { x: 20.0, y: -0.5, theta: std::f64::consts::PI },
            has_ov,
            parked_slots: (1..=32).filter(|s| *s != ep.ev_slot && *s != 17).collect(),
            parked_poses: vec![Pose2D::default(); 30],
            time_limit_s: if ep.task_type == TaskType::EvYields { 60.0 } else { 45.0 },
        };
        let start_stamp = Time::of_tick(global_tick, spec.dt_ns);
        out.push(
            suffix::EPISODE,
            start_stamp,
            &EpisodeEvent {
                header: Header::new(start_stamp, "map"),
                episode,
                kind: EpisodeEvent::KIND_START,
                scenario: scenario.clone(),
                ..EpisodeEvent::default()
            },
        )?;
        for tick in 0..ep.ticks {
            let stamp = Time::of_tick(global_tick, spec.dt_ns);
            let header = Header::new(stamp, "map");
            let t = f64::from(tick) * 0.1;
            out.push(suffix::CLOCK, stamp, &Clock { clock: stamp })?;
            let agents: &[(u8, &'static str, &'static str, &'static str)] = if has_ov {
                &[
                    (VehicleState::AGENT_EGO, suffix::EGO_STATE, suffix::EGO_EXPERT, suffix::EGO_CMD),
                    (VehicleState::AGENT_OV, suffix::OV_STATE, suffix::OV_EXPERT, suffix::OV_CMD),
                ]
            } else {
                &[(VehicleState::AGENT_EGO, suffix::EGO_STATE, suffix::EGO_EXPERT, suffix::EGO_CMD)]
            };
            for &(agent, state_topic, _, _) in agents {
                let state = VehicleState {
                    header: header.clone(),
                    episode,
                    tick,
                    agent,
                    pose: Pose2D { x: -20.0 + t, y: 0.5, theta: 0.01 * t },
                    speed_mps: 1.0,
                    ..VehicleState::default()
                };
                out.push(state_topic, stamp, &state)?;
            }
            let scan = LaserScan {
                header: Header::new(stamp, "ego"),
                angle_min: -std::f32::consts::PI,
                angle_max: std::f32::consts::PI,
                angle_increment: std::f32::consts::TAU / spec.beams as f32,
                scan_time: 0.1,
                range_min: 0.1,
                range_max: 50.0,
                ranges: (0..spec.beams).map(|i| 5.0 + (i as f32 * 0.1 + t as f32).sin()).collect(),
                ..LaserScan::default()
            };
            out.push(suffix::EGO_SCAN, stamp, &scan)?;
            for &(agent, _, expert_topic, cmd_topic) in agents {
                let expert = ExpertAction {
                    header: header.clone(),
                    episode,
                    tick,
                    agent,
                    proposal: [0.3, -0.1, 1.0],
                    expert_action: [0.2, -0.1, 1.0],
                    expert_index: 150,
                    executed: [0.2, -0.1, 1.0],
                    executed_index: 150,
                    noise: tick % 5 == 0,
                    status: ExpertAction::STATUS_TRACKING,
                    path: (0..spec.path_points)
                        .map(|i| PathPoint { pose: Pose2D { x: i as f64, y: 0.0, theta: 0.0 }, ..PathPoint::default() })
                        .collect(),
                    replans: 0,
                };
                out.push(expert_topic, stamp, &expert)?;
                let cmd = ControlCommand {
                    header: header.clone(),
                    episode,
                    tick,
                    agent,
                    accel: 0.2,
                    steer: -0.1,
                    gear: 1.0,
                    grid_index: 150,
                    source: ControlCommand::SOURCE_EXPERT,
                };
                out.push(cmd_topic, stamp, &cmd)?;
            }
            let done = tick + 1 == ep.ticks;
            let status = StepStatus {
                header: header.clone(),
                episode,
                tick,
                done,
                outcome: if done { ep.outcome.to_wire() } else { StepStatus::OUTCOME_NONE },
                distance_to_target: 10.0 - t,
                r_progress: 0.1,
                reward: 0.1,
                ..StepStatus::default()
            };
            out.push(suffix::STATUS, stamp, &status)?;
            global_tick += 1;
        }
        // END carries the last tick's stamp (the terminal state is not a tick).
        let end_stamp = if ep.ticks == 0 { start_stamp } else { Time::of_tick(global_tick - 1, spec.dt_ns) };
        out.push(
            suffix::EPISODE,
            end_stamp,
            &EpisodeEvent {
                header: Header::new(end_stamp, "map"),
                episode,
                kind: EpisodeEvent::KIND_END,
                scenario,
                outcome: ep.outcome.to_wire(),
                metrics: EpisodeMetrics {
                    duration_s: f64::from(ep.ticks) * spec.dt_ns as f64 * 1e-9,
                    position_error_m: 0.3,
                    yaw_error_deg: 2.0,
                    ..EpisodeMetrics::default()
                },
                ticks: ep.ticks,
            },
        )?;
    }
    Ok(out.0)
}

/// Writes synthetic messages to `writer` (topic `/{suffix}`, log and publish time =
/// stamp), as the recorder would.
pub fn write_all<W: std::io::Write + std::io::Seek>(
    writer: &mut crate::BagWriter<W>,
    messages: &[SynthMessage],
) -> Result<(), crate::BagError> {
    for m in messages {
        let channel = writer.channel(&m.topic(), crate::ChannelKind::Typed(m.type_name))?;
        writer.write(channel, m.stamp_ns, m.stamp_ns, &m.payload)?;
    }
    Ok(())
}
