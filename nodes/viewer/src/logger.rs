//! Messages -> rerun archetypes.

use crate::entities as ent;
use crate::entities::plots;
use crate::rows::{Row, RowBuffer, RowTime};
use rerun::{Clear, Color, LineStrips2D, Points2D, RecordingStream, TextLog};
use seg_msgs::topics::suffix;
use seg_msgs::{
    Clock, ControlCommand, EpisodeEvent, ExpertAction, LaserScan, Message, Pose2D, StepStatus, Time, VehicleState,
};
use seg_world::{Env, EnvConfig, Lot, ObstacleKind, Pose2};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

/// Why one message could not be logged (the logger goes on with the next).
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The payload does not decode as the topic's type.
    #[error("malformed payload on `{topic}` ({bytes} bytes): {source}")]
    Malformed {
        /// The topic (namespace removed).
        topic: String,
        /// Payload size.
        bytes: usize,
        /// The decoder's error.
        source: seg_msgs::DecodeError,
    },
    /// An episode START whose scenario the lot cannot hold.
    #[error("episode {episode}: invalid scenario: {reason}")]
    Scenario {
        /// The episode.
        episode: u32,
        /// What is wrong.
        reason: String,
    },
}

/// What the logger shows besides the defaults.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ViewerOptions {
    /// Draw every lidar ray (360 lines per tick), not only the hits.
    pub rays: bool,
    /// The world's configuration (lot geometry, vehicle size, dt).
    pub env: EnvConfig,
}

/// Counters of a logging session.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LogStats {
    /// Messages logged, per topic.
    pub logged: BTreeMap<String, u64>,
    /// Messages dropped because they did not decode, per topic.
    pub malformed: BTreeMap<String, u64>,
    /// Messages on topics the viewer does not show (e.g. `world/map` replies), per topic.
    pub ignored: BTreeMap<String, u64>,
    /// Messages of the per-tick topics that never came (or, scans, never found their
    /// ego state), per topic, over the closed episodes ([`crate::tally`]).
    pub lost: BTreeMap<String, u64>,
}

impl LogStats {
    /// All logged messages.
    pub fn total_logged(&self) -> u64 {
        self.logged.values().sum()
    }

    /// One line for the shutdown log.
    pub fn summary(&self) -> String {
        let list = |m: &BTreeMap<String, u64>| m.iter().map(|(k, v)| format!("{k} {v}")).collect::<Vec<_>>().join(", ");
        let mut s = format!("logged {} messages ({})", self.total_logged(), list(&self.logged));
        if !self.malformed.is_empty() {
            let _ = write!(s, "; malformed dropped: {}", list(&self.malformed));
        }
        if !self.ignored.is_empty() {
            let _ = write!(s, "; not shown: {}", list(&self.ignored));
        }
        if self.lost.is_empty() {
            s.push_str("; 0 lost");
        } else {
            let _ = write!(s, "; LOST {} ({})", self.total_lost(), list(&self.lost));
        }
        s
    }

    /// All lost messages ([`LogStats::lost`]).
    pub fn total_lost(&self) -> u64 {
        self.lost.values().sum()
    }
}

// Colours for rerun's dark background.
const EV_COLOR: [u8; 4] = [214, 39, 40, 255];
const OV_COLOR: [u8; 4] = [31, 119, 180, 255];
const PARKED_COLOR: [u8; 4] = [150, 150, 165, 255];
const SLOT_COLOR: [u8; 4] = [200, 200, 200, 255];
const WALL_COLOR: [u8; 4] = [235, 235, 235, 255];
const HIT_COLOR: [u8; 4] = [255, 120, 0, 255];
const RAY_COLOR: [u8; 4] = [255, 140, 0, 50];
const PLAN_FORWARD: [u8; 4] = [240, 240, 240, 220];
const PLAN_REVERSE: [u8; 4] = [200, 110, 255, 230];
/// Keep at most this many recent ego states / scans waiting for their partner. Live, the
/// lidar's link and the sim's can be far apart when the viewer runs at a low priority
/// (`--nice`): a few hundred ticks; a scan is ~1.5 kB.
const PENDING: usize = 1024;
/// A new trail point once the EV has moved this far from the last one.
const TRAIL_STEP_M: f64 = 0.05;
/// The trail is re-logged (on [`ent::EV_TRAIL`]) only since the last this-many points;
/// each full piece goes once to its own child entity (`world/ev_trail/K`). So a move
/// costs the same at the end of a long episode as at its start.
const TRAIL_PIECE: usize = 32;
const TRAIL_RADIUS: f32 = 0.12;
const TRAIL_ORDER: f32 = 5.0;
/// World point -> viewer point (north up: rerun's 2D views draw y downwards).
fn view(p: [f64; 2]) -> [f32; 2] {
    [p[0] as f32, -p[1] as f32]
}

fn closed(corners: &[[f64; 2]; 4]) -> Vec<[f32; 2]> {
    let mut v: Vec<[f32; 2]> = corners.iter().map(|c| view(*c)).collect();
    v.push(v[0]);
    v
}

fn pose2(p: &Pose2D) -> Pose2 {
    Pose2::new(p.x, p.y, p.theta)
}

fn stamp_ns(t: Time) -> u64 {
    (i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec)).max(0) as u64
}

/// The speed colour ramp (`seg_common::color`, the same as `seg-sim render`).
pub use seg_common::color::speed_color;

/// The topics [`SceneLogger::handle`] draws (relative to the namespace). The clock and
/// the OV's command (its expert's action) add nothing to the picture: the live node does
/// not subscribe to them.
pub const SHOWN_TOPICS: &[&str] = &[
    seg_msgs::topics::suffix::EGO_STATE,
    seg_msgs::topics::suffix::OV_STATE,
    seg_msgs::topics::suffix::EGO_SCAN,
    seg_msgs::topics::suffix::EGO_EXPERT,
    seg_msgs::topics::suffix::OV_EXPERT,
    seg_msgs::topics::suffix::EGO_CMD,
    seg_msgs::topics::suffix::STATUS,
    seg_msgs::topics::suffix::EPISODE,
];

/// Turns seg-msgs messages into rerun entities on one recording stream.
///
/// Call [`SceneLogger::log_static`] once, then [`SceneLogger::handle`] for every message
/// in arrival (or log-time) order, then [`SceneLogger::flush`] (dropping the logger
/// also sends what it holds). All logging happens on the calling thread (rerun's time
/// cursor is per thread). Per-tick rows are buffered ([`crate::rows`]) until
/// [`crate::rows::MAX_ROWS`] pile up or the oldest is [`crate::rows::MAX_DELAY`] old:
/// call [`SceneLogger::send_buffered`] at the end of a burst of messages.
#[derive(Debug)]
pub struct SceneLogger {
    rec: RecordingStream,
    opts: ViewerOptions,
    lot: Lot,
    dt_ns: u64,
    stats: LogStats,
    /// Recent ego states (stamp ns, rear-axle pose, episode), for placing scans.
    ego_states: Vec<(u64, Pose2, u32)>,
    /// Per-episode message counts, for [`LogStats::lost`].
    tally: crate::tally::LossTally,
    /// Scans that came before their ego state.
    pending_scans: Vec<(u64, LaserScan)>,
    /// The trail since the last full piece: (centre, speed) points.
    trail: Vec<([f64; 2], f64)>,
    /// Full trail pieces of this episode sent to `world/ev_trail/K`.
    trail_pieces: usize,
    rows: RowBuffer,
    /// Beam directions (cos, sin) of the last scan geometry (`angle_min`, increment, beams).
    beams: ((f32, f32, usize), Vec<[f64; 2]>),
    /// The time of the message being logged.
    now: RowTime,
    /// The last plan logged per agent (`None` after START: the first one is always logged,
    /// even an empty path, e.g. a waiting OV's).
    plans: [Option<Vec<seg_msgs::PathPoint>>; 2],
    episode: Option<u32>,
    ev_slot: u8,
}

impl SceneLogger {
    /// A logger on `rec`; fails if the configuration's lot is invalid.
    pub fn new(rec: RecordingStream, opts: ViewerOptions) -> anyhow::Result<Self> {
        let lot = opts.env.validate().map_err(|e| anyhow::anyhow!("viewer's world configuration: {e}"))?;
        let dt_ns = (opts.env.dt_s * 1e9).round().max(1.0) as u64;
        Ok(Self {
            rec,
            opts,
            lot,
            dt_ns,
            stats: LogStats::default(),
            ego_states: Vec::new(),
            tally: crate::tally::LossTally::default(),
            pending_scans: Vec::new(),
            trail: Vec::new(),
            trail_pieces: 0,
            rows: RowBuffer::default(),
            beams: ((0.0, 0.0, 0), Vec::new()),
            now: (0, 0, 0),
            plans: [None, None],
            episode: None,
            ev_slot: 0,
        })
    }

    /// The recording stream.
    pub fn stream(&self) -> &RecordingStream {
        &self.rec
    }

    /// The counters so far.
    pub fn stats(&self) -> &LogStats {
        &self.stats
    }

    /// When the buffered per-tick rows are due by age (`None`: none buffered).
    pub fn rows_due_at(&self) -> Option<std::time::Instant> {
        self.rows.due_at()
    }

    /// Sends the buffered per-tick rows now (one chunk per entity).
    pub fn send_buffered(&mut self) {
        self.rows.send(&self.rec);
    }

    /// Sends every buffered row, then flushes the stream's sink; closes the loss count
    /// of every episode ([`LogStats::lost`]).
    pub fn flush(&mut self, timeout: Duration) -> Result<(), rerun::sink::SinkFlushError> {
        self.tally.close_all(&mut self.stats.lost);
        self.rows.send(&self.rec);
        self.rec.flush_with_timeout(timeout)
    }

    /// Logs the lot (slots with numbers, walls) as static data.
    pub fn log_static(&self) -> anyhow::Result<()> {
        let slots: Vec<_> = self.lot.slots().iter().map(|s| closed(&s.area().corners())).collect();
        self.rec.log_static(
            ent::SLOTS,
            &LineStrips2D::new(slots).with_colors([SLOT_COLOR]).with_radii([0.05_f32]).with_draw_order(1.0_f32),
        )?;
        let c = &self.lot.config;
        let offset = 0.5 * c.slot_depth_m + c.wall_thickness_m + 0.8;
        let (pos, labels): (Vec<_>, Vec<_>) = self
            .lot
            .slots()
            .iter()
            .map(|s| (view(s.center.transform_point([offset, 0.0])), format!("S{}", s.index)))
            .unzip();
        self.rec.log_static(
            ent::SLOT_NUMBERS,
            &Points2D::new(pos)
                .with_labels(labels)
                .with_radii([0.05_f32])
                .with_colors([SLOT_COLOR])
                .with_show_labels(true),
        )?;
        let walls: Vec<_> = self.lot.walls().iter().map(|w| closed(&w.corners())).collect();
        self.rec.log_static(
            ent::WALLS,
            &LineStrips2D::new(walls).with_colors([WALL_COLOR]).with_radii([0.08_f32]).with_draw_order(2.0_f32),
        )?;
        // The per-tick entities' style, once (their rows carry the geometry only).
        let vehicle = |color: [u8; 4], label: &str| {
            LineStrips2D::update_fields()
                .with_colors([color])
                .with_radii([0.07_f32])
                .with_labels([label.to_owned(), String::new()])
                .with_draw_order(10.0_f32)
        };
        self.rec.log_static(ent::EV, &vehicle(EV_COLOR, "EV"))?;
        self.rec.log_static(ent::OV, &vehicle(OV_COLOR, "OV"))?;
        self.rec.log_static(
            ent::EV_TRAIL,
            &LineStrips2D::update_fields().with_radii([TRAIL_RADIUS]).with_draw_order(TRAIL_ORDER),
        )?;
        self.rec.log_static(
            ent::LIDAR_HITS,
            &Points2D::update_fields().with_colors([HIT_COLOR]).with_radii([0.08_f32]).with_draw_order(8.0_f32),
        )?;
        if self.opts.rays {
            self.rec.log_static(
                ent::LIDAR_RAYS,
                &LineStrips2D::update_fields().with_colors([RAY_COLOR]).with_radii([0.02_f32]).with_draw_order(3.0_f32),
            )?;
        }
        Ok(())
    }

    fn set_time(&mut self, stamp: Time, episode: u32) {
        let ns = stamp_ns(stamp);
        let tick = (ns / self.dt_ns) as i64;
        self.rec.set_time("sim_time", Duration::from_nanos(ns));
        self.rec.set_time_sequence("tick", tick);
        self.rec.set_time_sequence("episode", i64::from(episode));
        self.now = (ns as i64, tick, i64::from(episode));
    }

    /// Logs one message of `topic` (the key with the namespace removed, with or without a
    /// leading `/`: `ego/state`, `/ego/state`). Unknown topics are counted and skipped;
    /// a payload that does not decode is an error (nothing logged), and the logger stays
    /// usable.
    pub fn handle(&mut self, topic: &str, payload: &[u8]) -> Result<(), LogError> {
        let topic = topic.trim_start_matches('/');
        let r = match topic {
            seg_msgs::topics::suffix::EGO_STATE => decode(topic, payload).map(|m| self.vehicle_state(&m, true)),
            seg_msgs::topics::suffix::OV_STATE => decode(topic, payload).map(|m| self.vehicle_state(&m, false)),
            seg_msgs::topics::suffix::EGO_SCAN => decode(topic, payload).map(|m| self.scan(m)),
            seg_msgs::topics::suffix::EGO_EXPERT => decode(topic, payload).map(|m| self.expert(&m, 0)),
            seg_msgs::topics::suffix::OV_EXPERT => decode(topic, payload).map(|m| self.expert(&m, 1)),
            seg_msgs::topics::suffix::EGO_CMD => decode(topic, payload).map(|m| self.ego_cmd(&m)),
            seg_msgs::topics::suffix::STATUS => decode(topic, payload).map(|m| self.status(&m)),
            seg_msgs::topics::suffix::EPISODE => match decode::<EpisodeEvent>(topic, payload) {
                Ok(m) => {
                    // What came before goes out first: START and END log straight to
                    // some of the buffered entities, at the same stamp as a tick's rows.
                    self.rows.send(&self.rec);
                    self.episode_event(&m)
                }
                Err(e) => Err(e),
            },
            seg_msgs::topics::suffix::CLOCK | seg_msgs::topics::suffix::OV_CMD => {
                // The clock carries no picture; the OV's command is its expert's action.
                if topic == seg_msgs::topics::suffix::CLOCK {
                    decode::<Clock>(topic, payload).map(|_| ())
                } else {
                    decode::<ControlCommand>(topic, payload).map(|_| ())
                }
            }
            _ => {
                *self.stats.ignored.entry(topic.to_owned()).or_insert(0) += 1;
                return Ok(());
            }
        };
        if self.rows.due() {
            self.rows.send(&self.rec);
        }
        match &r {
            Ok(()) => *self.stats.logged.entry(topic.to_owned()).or_insert(0) += 1,
            Err(LogError::Malformed { .. }) => *self.stats.malformed.entry(topic.to_owned()).or_insert(0) += 1,
            Err(LogError::Scenario { .. }) => {}
        }
        r
    }

    fn log<AS: ?Sized + rerun::AsComponents>(&self, path: &str, what: &AS) {
        if let Err(e) = self.rec.log(path, what) {
            tracing::warn!("rerun: logging {path}: {e}");
        }
    }

    fn scalar(&mut self, path: &'static str, v: f64) {
        self.rows.push(path, self.now, Row::Scalar(v));
    }

    /// A vehicle's outline and heading line (its style is static: [`Self::log_static`]).
    fn outline(&mut self, path: &'static str, rear_axle: &Pose2) {
        let fp = self.opts.env.vehicle.footprint(rear_axle);
        let front = fp.center.transform_point([fp.half_length_m, 0.0]);
        let centre = [fp.center.x_m, fp.center.y_m];
        let strips = vec![closed(&fp.corners()), vec![view(centre), view(front)]];
        self.rows.push(path, self.now, Row::Strips(strips, Vec::new()));
    }

    fn vehicle_state(&mut self, m: &VehicleState, ego: bool) {
        let topic = if ego { suffix::EGO_STATE } else { suffix::OV_STATE };
        self.tally.count(m.episode, topic, &mut self.stats.lost);
        self.set_time(m.header.stamp, m.episode);
        let pose = pose2(&m.pose);
        if ego {
            self.outline(ent::EV, &pose);
            self.scalar(plots::EV_SPEED, m.speed_mps);
            self.scalar(plots::EV_STEER, m.steer_rad);
            self.scalar(plots::EV_ACCEL, m.accel_mps2);
            self.scalar(plots::EV_GEAR, f64::from(m.gear));
            let c = pose.advanced(self.opts.env.vehicle.center_offset_m());
            let p = [c.x_m, c.y_m];
            let moved = self
                .trail
                .last()
                .is_none_or(|(q, _)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() >= TRAIL_STEP_M);
            if moved {
                self.trail.push((p, m.speed_mps));
                if self.trail.len() > TRAIL_PIECE {
                    // The full piece to its own entity, once; the head goes on from its
                    // last point.
                    let piece = format!("{}/{}", ent::EV_TRAIL, self.trail_pieces);
                    let (strips, colors) = self.trail_strips();
                    self.log(
                        &piece,
                        &LineStrips2D::new(strips)
                            .with_colors(colors)
                            .with_radii([TRAIL_RADIUS])
                            .with_draw_order(TRAIL_ORDER),
                    );
                    self.trail_pieces += 1;
                    self.trail.drain(..TRAIL_PIECE);
                }
                let (strips, colors) = self.trail_strips();
                self.rows.push(ent::EV_TRAIL, self.now, Row::Strips(strips, colors));
            }
            let stamp = stamp_ns(m.header.stamp);
            self.ego_states.push((stamp, pose, m.episode));
            if self.ego_states.len() > PENDING {
                self.ego_states.remove(0);
            }
            if let Some(i) = self.pending_scans.iter().position(|(s, _)| *s == stamp) {
                let (_, scan) = self.pending_scans.remove(i);
                self.log_scan(&scan, &pose, m.episode);
            }
        } else {
            self.outline(ent::OV, &pose);
            self.scalar(plots::OV_SPEED, m.speed_mps);
        }
    }

    /// The trail (since the last piece) as one two-point strip per step, coloured by the
    /// speed at its start.
    fn trail_strips(&self) -> (Vec<Vec<[f32; 2]>>, Vec<Color>) {
        let vmax = self.opts.env.vehicle.max_speed_mps;
        self.trail
            .windows(2)
            .map(|w| (vec![view(w[0].0), view(w[1].0)], Color::from(speed_color(w[0].1, vmax))))
            .unzip()
    }

    fn scan(&mut self, scan: LaserScan) {
        let stamp = stamp_ns(scan.header.stamp);
        if let Some((_, pose, episode)) = self.ego_states.iter().rev().find(|(s, _, _)| *s == stamp) {
            let (pose, episode) = (*pose, *episode);
            self.log_scan(&scan, &pose, episode);
        } else {
            self.pending_scans.push((stamp, scan));
            if self.pending_scans.len() > PENDING {
                self.pending_scans.remove(0);
            }
        }
    }

    fn log_scan(&mut self, scan: &LaserScan, rear_axle: &Pose2, episode: u32) {
        self.tally.count(episode, suffix::EGO_SCAN, &mut self.stats.lost);
        let ns = stamp_ns(scan.header.stamp);
        let t = (ns as i64, (ns / self.dt_ns) as i64, self.now.2);
        let o = rear_axle.advanced(self.opts.env.vehicle.center_offset_m());
        // The beams' directions in the sensor frame, computed once per scan geometry.
        let geometry = (scan.angle_min, scan.angle_increment, scan.ranges.len());
        if self.beams.0 != geometry {
            let dirs = (0..scan.ranges.len())
                .map(|i| {
                    let (s, c) = (f64::from(scan.angle_min) + i as f64 * f64::from(scan.angle_increment)).sin_cos();
                    [c, s]
                })
                .collect();
            self.beams = (geometry, dirs);
        }
        let (s, c) = o.yaw_rad.sin_cos();
        let mut hits = Vec::with_capacity(scan.ranges.len());
        let mut rays = Vec::new();
        for (r, d) in scan.ranges.iter().zip(&self.beams.1) {
            let hit = r.is_finite() && *r < scan.range_max;
            let r =
                if r.is_finite() { f64::from(*r).min(f64::from(scan.range_max)) } else { f64::from(scan.range_max) };
            let end = [o.x_m + r * (c * d[0] - s * d[1]), o.y_m + r * (s * d[0] + c * d[1])];
            if hit {
                hits.push(view(end));
            }
            if self.opts.rays {
                rays.push(vec![view([o.x_m, o.y_m]), view(end)]);
            }
        }
        self.rows.push(ent::LIDAR_HITS, t, Row::Points(hits));
        if self.opts.rays {
            self.rows.push(ent::LIDAR_RAYS, t, Row::Strips(rays, Vec::new()));
        }
    }

    fn expert(&mut self, m: &ExpertAction, agent: usize) {
        let topic = if agent == 0 { suffix::EGO_EXPERT } else { suffix::OV_EXPERT };
        self.tally.count(m.episode, topic, &mut self.stats.lost);
        if self.plans[agent].as_ref() == Some(&m.path) {
            return;
        }
        self.set_time(m.header.stamp, m.episode);
        self.plans[agent] = Some(m.path.clone());
        // One strip per gear piece (forward white, reverse violet).
        let mut strips: Vec<Vec<[f32; 2]>> = Vec::new();
        let mut colors = Vec::new();
        let mut last_gear = None;
        for p in &m.path {
            let pt = view([p.pose.x, p.pose.y]);
            if last_gear != Some(p.gear) {
                if let Some(prev) = strips.last().and_then(|s| s.last().copied()) {
                    strips.push(vec![prev]);
                } else {
                    strips.push(Vec::new());
                }
                colors.push(Color::from(if p.gear < 0 { PLAN_REVERSE } else { PLAN_FORWARD }));
                last_gear = Some(p.gear);
            }
            if let Some(s) = strips.last_mut() {
                s.push(pt);
            }
        }
        let path = if agent == 0 { ent::EV_PLAN } else { ent::OV_PLAN };
        self.log(path, &LineStrips2D::new(strips).with_colors(colors).with_radii([0.05_f32]).with_draw_order(4.0_f32));
    }

    fn ego_cmd(&mut self, m: &ControlCommand) {
        self.tally.count(m.episode, suffix::EGO_CMD, &mut self.stats.lost);
        self.set_time(m.header.stamp, m.episode);
        self.scalar(plots::CMD_ACCEL, m.accel);
        self.scalar(plots::CMD_STEER, m.steer);
        self.scalar(plots::CMD_GEAR, m.gear);
    }

    fn status(&mut self, m: &StepStatus) {
        self.tally.count(m.episode, suffix::STATUS, &mut self.stats.lost);
        self.set_time(m.header.stamp, m.episode);
        self.scalar(plots::DISTANCE, m.distance_to_target);
        self.scalar(plots::REWARD_GOAL, m.r_goal);
        self.scalar(plots::REWARD_PROGRESS, m.r_progress);
        self.scalar(plots::REWARD_COLLISION, m.r_collision);
        self.scalar(plots::REWARD_UNSAFE, m.r_unsafe);
        self.scalar(plots::REWARD_TOTAL, m.reward);
    }

    fn episode_event(&mut self, m: &EpisodeEvent) -> Result<(), LogError> {
        self.set_time(m.header.stamp, m.episode);
        if m.kind == EpisodeEvent::KIND_START {
            self.start(m)
        } else {
            self.end(m);
            Ok(())
        }
    }

    fn start(&mut self, m: &EpisodeEvent) -> Result<(), LogError> {
        let sc = &m.scenario;
        let bad = |reason: String| LogError::Scenario { episode: m.episode, reason };
        let scenario = seg_convert::scenario_from_msg(sc).map_err(|e| bad(e.to_string()))?;
        let env = Env::with_scenario(self.opts.env.clone(), &scenario).map_err(|e| bad(e.to_string()))?;
        self.episode = Some(m.episode);
        self.ev_slot = sc.ev_slot;
        self.trail.clear();
        self.trail_pieces = 0;
        self.plans = [None, None];
        // Live, the lidar's scans and the sim's events come over different links, so a
        // scan of this episode's first tick can come before this event, and scans of the
        // previous episode's last ticks after it: keep the scans stamped at or after the
        // start (an older one's state came before this event, on the sim's link, or
        // never comes), and every recent ego state (each knows its episode; the list is
        // bounded), so that late scans still find theirs.
        let start_ns = stamp_ns(m.header.stamp);
        self.tally.start(m.episode, sc.has_ov, &mut self.stats.lost);
        self.pending_scans.retain(|(s, _)| *s >= start_ns);
        let parked: Vec<_> = env
            .world()
            .obstacles()
            .iter()
            .filter(|o| matches!(o.kind, ObstacleKind::ParkedCar { .. }))
            .map(|o| closed(&o.obb.corners()))
            .collect();
        self.log(
            ent::PARKED,
            &LineStrips2D::new(parked).with_colors([PARKED_COLOR]).with_radii([0.06_f32]).with_draw_order(6.0_f32),
        );
        let target = |slot: u8, color: [u8; 4], label: &str| -> Result<LineStrips2D, LogError> {
            let s = self.lot.slot(slot).map_err(|e| bad(e.to_string()))?;
            Ok(LineStrips2D::new([closed(&s.area().corners())])
                .with_colors([color])
                .with_radii([0.12_f32])
                .with_labels([format!("{label} S{slot}")])
                .with_draw_order(7.0_f32))
        };
        self.log(ent::TARGET_EV, &target(sc.ev_slot, EV_COLOR, "EV target")?);
        let empty = LineStrips2D::new(Vec::<Vec<[f32; 2]>>::new());
        if sc.has_ov {
            self.log(ent::TARGET_OV, &target(sc.ov_slot, OV_COLOR, "OV target")?);
        } else {
            self.log(ent::TARGET_OV, &empty);
            self.log(ent::OV, &empty);
            self.log(ent::OV_PLAN, &empty);
        }
        // The head and last episode's pieces (`world/ev_trail/K`) at once.
        self.log(ent::EV_TRAIL, &Clear::recursive());
        self.log(ent::EV_PLAN, &empty);
        self.log(ent::OUTCOME, &Points2D::new(Vec::<[f32; 2]>::new()));
        let task = seg_msgs::TaskType::try_from(sc.task_type)
            .map_or_else(|_| format!("?{}", sc.task_type), |t| format!("{} ({t:?})", t.roman()));
        let ov = if sc.has_ov { format!("OV -> S{}", sc.ov_slot) } else { "no OV".to_owned() };
        self.log(
            ent::EPISODES_LOG,
            &TextLog::new(format!(
                "episode {} START: task type {task}, EV -> S{}, {ov}, seed {}, time limit {:.0} s",
                m.episode, sc.ev_slot, sc.seed, sc.time_limit_s
            ))
            .with_level(rerun::TextLogLevel::INFO),
        );
        Ok(())
    }

    fn end(&mut self, m: &EpisodeEvent) {
        self.tally.end(m.episode, m.ticks);
        let outcome = seg_msgs::Outcome::try_from(m.outcome).map_or_else(|_| "none".to_owned(), |o| format!("{o:?}"));
        let x = &m.metrics;
        let text = format!(
            "episode {} END: {outcome} after {} ticks ({:.1} s), position error {:.2} m, yaw error {:.1} deg{}",
            m.episode,
            m.ticks,
            x.duration_s,
            x.position_error_m,
            x.yaw_error_deg,
            if x.strict_success { ", strict success" } else { "" }
        );
        let level = if m.outcome == seg_msgs::Outcome::Success.to_wire() {
            rerun::TextLogLevel::INFO
        } else {
            rerun::TextLogLevel::WARN
        };
        self.log(ent::EPISODES_LOG, &TextLog::new(text).with_level(level));
        let slot = if self.episode == Some(m.episode) { self.ev_slot } else { 0 };
        if let Ok(s) = self.lot.slot(slot) {
            let color = if m.outcome == seg_msgs::Outcome::Success.to_wire() { [30, 160, 60, 255] } else { EV_COLOR };
            self.log(
                ent::OUTCOME,
                &Points2D::new([view([s.center.x_m, s.center.y_m])])
                    .with_labels([format!("{outcome} {:.2} m {:.1} deg", x.position_error_m, x.yaw_error_deg)])
                    .with_colors([color])
                    .with_radii([0.3_f32])
                    .with_show_labels(true)
                    .with_draw_order(12.0_f32),
            );
        }
    }
}

/// Decodes one payload of `topic`, or the malformed-message error.
fn decode<T: Message>(topic: &str, payload: &[u8]) -> Result<T, LogError> {
    seg_msgs::decode::<T>(payload).map_err(|source| LogError::Malformed {
        topic: topic.to_owned(),
        bytes: payload.len(),
        source,
    })
}

impl Drop for SceneLogger {
    fn drop(&mut self) {
        self.rows.send(&self.rec);
    }
}
