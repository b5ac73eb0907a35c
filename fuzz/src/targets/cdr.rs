//! CDR decoding of every message type of `seg_msgs` (`seg_msgs::ALL_DEFINITIONS`, 16
//! types): one target per type, seeded from `msgs/fixtures/<name>.hex` (the bytes that
//! rosbags wrote).
//!
//! Oracle: a payload that decodes re-encodes (`encode` cannot fail on a decoded value),
//! the re-encoded bytes decode and encode to the same bytes again, and they are no
//! longer than the input and at most 3 bytes shorter (the decoder accepts padding to a
//! multiple of 4 after the message, nothing more). The typed accessors (`agent()`,
//! `outcome()`, ...), the recorder's stamp extraction (`seg_bag::types`) and the
//! conversions to world types (`seg_convert`) run on every decoded value.

use super::{Env, Target};
use crate::engine::{InputKind, Outcome};
use seg_msgs::{
    Clock, ControlCommand, EpisodeEvent, EpisodeMetrics, ExpertAction, Header, LaserScan, Message, PathPoint, Point,
    Pose, Pose2D, Quaternion, Scenario, StepStatus, Time, VehicleState,
};

/// The fixtures of each type (file stems in `msgs/fixtures`).
const FIXTURES: &[(&str, &[&str])] = &[
    ("builtin_interfaces/msg/Time", &["time"]),
    ("std_msgs/msg/Header", &["header"]),
    ("rosgraph_msgs/msg/Clock", &["clock"]),
    ("geometry_msgs/msg/Pose2D", &["pose2d"]),
    ("geometry_msgs/msg/Point", &["point"]),
    ("geometry_msgs/msg/Quaternion", &["quaternion"]),
    ("geometry_msgs/msg/Pose", &["pose"]),
    ("sensor_msgs/msg/LaserScan", &["laser_scan", "laser_scan_empty"]),
    ("seg_msgs/msg/VehicleState", &["vehicle_state"]),
    ("seg_msgs/msg/ControlCommand", &["control_command"]),
    ("seg_msgs/msg/PathPoint", &["path_point"]),
    ("seg_msgs/msg/ExpertAction", &["expert_action", "expert_action_waiting"]),
    ("seg_msgs/msg/Scenario", &["scenario"]),
    ("seg_msgs/msg/EpisodeMetrics", &["episode_metrics"]),
    ("seg_msgs/msg/EpisodeEvent", &["episode_event_start", "episode_event_end"]),
    ("seg_msgs/msg/StepStatus", &["step_status"]),
];

/// Parses a fixture's hex text (whitespace ignored).
pub fn parse_hex(text: &str) -> Result<Vec<u8>, String> {
    let digits: Vec<u8> = text.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
    if !digits.len().is_multiple_of(2) {
        return Err("odd number of hex digits".into());
    }
    digits
        .chunks(2)
        .map(|p| {
            std::str::from_utf8(p)
                .ok()
                .and_then(|s| u8::from_str_radix(s, 16).ok())
                .ok_or_else(|| format!("bad hex digits {:?}", String::from_utf8_lossy(p)))
        })
        .collect()
}

/// The fixture bytes of type `T`, and the encoding of its default-like value.
fn seeds<T: Probe>(env: &Env) -> Result<Vec<Vec<u8>>, String> {
    let names = FIXTURES.iter().find(|(t, _)| *t == T::TYPE_NAME).map(|(_, n)| *n).unwrap_or_default();
    let mut out = Vec::new();
    for name in names {
        out.push(parse_hex(&env.read_text(&format!("msgs/fixtures/{name}.hex"))?)?);
    }
    if out.is_empty() {
        return Err(format!("no fixture for {}", T::TYPE_NAME));
    }
    Ok(out)
}

fn dict(_: &Env) -> Vec<Vec<u8>> {
    vec![
        seg_msgs::cdr::ENCAPSULATION_HEADER.to_vec(),
        vec![0x00, 0x01, 0x00, 0x03],
        vec![0x00, 0x00, 0x00, 0x00],
        b"map\0".to_vec(),
        b"ego_lidar\0".to_vec(),
        vec![0x01, 0x00, 0x00, 0x00, 0x00],
        f64::NAN.to_le_bytes().to_vec(),
        f64::INFINITY.to_le_bytes().to_vec(),
        f32::NAN.to_le_bytes().to_vec(),
        vec![0xff; 4],
        vec![0xc3, 0x28],
    ]
}

/// A message type with its accessors and conversions, for the oracle.
trait Probe: Message {
    /// Runs every accessor of the value; records what they say.
    fn probe(&self, out: &mut Outcome);
}

fn res<T, E: std::fmt::Display>(out: &mut Outcome, what: &str, r: Result<T, E>) {
    if out.ok(what, r).is_some() {
        out.add(&format!("{what} ok"));
    }
}

fn stamp(out: &mut Outcome, t: Time) {
    let _ = std::hint::black_box((t.as_nanos(), t.as_secs_f64(), seg_bag::types::time_to_ns(t)));
    let back = seg_bag::types::ns_to_time(seg_bag::types::time_to_ns(t));
    out.add(if back == t { "stamp round trip" } else { "stamp clamped" });
}

impl Probe for Time {
    fn probe(&self, out: &mut Outcome) {
        stamp(out, *self);
        let _ = std::hint::black_box(Time::from_secs_f64(self.as_secs_f64()));
    }
}
impl Probe for Header {
    fn probe(&self, out: &mut Outcome) {
        stamp(out, self.stamp);
    }
}
impl Probe for Clock {
    fn probe(&self, out: &mut Outcome) {
        stamp(out, self.clock);
    }
}
impl Probe for Pose2D {
    fn probe(&self, _: &mut Outcome) {
        let _ = std::hint::black_box(seg_convert::pose_from_msg(self));
    }
}
impl Probe for Point {
    fn probe(&self, _: &mut Outcome) {}
}
impl Probe for Quaternion {
    fn probe(&self, _: &mut Outcome) {
        let _ = std::hint::black_box(self.yaw());
    }
}
impl Probe for Pose {
    fn probe(&self, _: &mut Outcome) {
        let _ = std::hint::black_box(self.orientation.yaw());
    }
}
impl Probe for LaserScan {
    fn probe(&self, out: &mut Outcome) {
        stamp(out, self.header.stamp);
        for i in 0..self.ranges.len() {
            let _ = std::hint::black_box(self.beam_angle(i));
        }
        out.count("ranges", self.ranges.len());
    }
}
impl Probe for VehicleState {
    fn probe(&self, out: &mut Outcome) {
        stamp(out, self.header.stamp);
        res(out, "agent", self.agent());
        res(out, "gear", self.gear());
        let _ = std::hint::black_box(seg_convert::vehicle_state_from_msg(self));
    }
}
impl Probe for ControlCommand {
    fn probe(&self, out: &mut Outcome) {
        stamp(out, self.header.stamp);
        res(out, "agent", self.agent());
        res(out, "source", self.source());
        out.add(if self.grid_index().is_some() { "grid index" } else { "no grid index" });
        let mut c = self.clone();
        c.set_action(self.action());
        let _ = std::hint::black_box(seg_convert::action_from_cmd(&c));
    }
}
impl Probe for PathPoint {
    fn probe(&self, out: &mut Outcome) {
        res(out, "gear", self.gear());
    }
}
impl Probe for ExpertAction {
    fn probe(&self, out: &mut Outcome) {
        stamp(out, self.header.stamp);
        res(out, "agent", self.agent());
        res(out, "status", self.status());
        for p in &self.path {
            p.probe(out);
        }
        out.count("path", self.path.len());
    }
}
impl Probe for Scenario {
    fn probe(&self, out: &mut Outcome) {
        res(out, "task type", self.task_type());
        res(out, "scenario", seg_convert::scenario_from_msg(self));
    }
}
impl Probe for EpisodeMetrics {
    fn probe(&self, out: &mut Outcome) {
        res(out, "collision agent", self.collision_agent());
        res(out, "collision kind", self.collision_kind());
    }
}
impl Probe for EpisodeEvent {
    fn probe(&self, out: &mut Outcome) {
        stamp(out, self.header.stamp);
        res(out, "kind", self.kind());
        res(out, "outcome", self.outcome());
        self.scenario.probe(out);
        self.metrics.probe(out);
    }
}
impl Probe for StepStatus {
    fn probe(&self, out: &mut Outcome) {
        stamp(out, self.header.stamp);
        res(out, "collision agent", self.collision_agent());
        res(out, "collision kind", self.collision_kind());
        res(out, "outcome", self.outcome());
        let _ = std::hint::black_box(self.reward_sum());
    }
}

/// Decodes `data` as `T`; checks the round trip of what decodes.
fn run<T: Probe>(data: &[u8], out: &mut Outcome) -> Result<(), String> {
    let Some(value) = out.ok("decode", seg_msgs::decode::<T>(data)) else { return Ok(()) };
    out.add("decoded");
    value.probe(out);
    if let Some(info) = seg_bag::types::type_info(T::TYPE_NAME) {
        res(out, "inspect", info.inspect(data));
    }
    let bytes = seg_msgs::encode(&value).map_err(|e| format!("a decoded {} does not encode: {e}", T::TYPE_NAME))?;
    if bytes.len() > data.len() || data.len() - bytes.len() > 3 {
        return Err(format!(
            "{} bytes decode as a {} that encodes to {} bytes (the decoder accepts at most 3 bytes of padding)",
            data.len(),
            T::TYPE_NAME,
            bytes.len()
        ));
    }
    let back = seg_msgs::decode::<T>(&bytes).map_err(|e| format!("encode(decode(x)) does not decode: {e}"))?;
    let again = seg_msgs::encode(&back).map_err(|e| format!("decode(encode(decode(x))) does not encode: {e}"))?;
    if again != bytes {
        return Err(format!("encode(decode(encode(v))) differs from encode(v) for a {}", T::TYPE_NAME));
    }
    Ok(())
}

macro_rules! cdr_target {
    ($name:literal, $ty:ty) => {
        Target {
            name: $name,
            about: concat!(
                "seg_msgs::decode::<",
                stringify!($ty),
                "> + accessors; oracle: encode/decode round trip; seeds: msgs/fixtures"
            ),
            kind: InputKind::Binary,
            hidden: false,
            max_len: 4096,
            seeds: seeds::<$ty>,
            dict,
            run: run::<$ty>,
            mutate: None,
        }
    };
}

/// One target per message type.
pub static TARGETS: [Target; 16] = [
    cdr_target!("cdr-time", Time),
    cdr_target!("cdr-header", Header),
    cdr_target!("cdr-clock", Clock),
    cdr_target!("cdr-pose2d", Pose2D),
    cdr_target!("cdr-point", Point),
    cdr_target!("cdr-quaternion", Quaternion),
    cdr_target!("cdr-pose", Pose),
    cdr_target!("cdr-laser-scan", LaserScan),
    cdr_target!("cdr-vehicle-state", VehicleState),
    cdr_target!("cdr-control-command", ControlCommand),
    cdr_target!("cdr-path-point", PathPoint),
    cdr_target!("cdr-expert-action", ExpertAction),
    cdr_target!("cdr-scenario", Scenario),
    cdr_target!("cdr-episode-metrics", EpisodeMetrics),
    cdr_target!("cdr-episode-event", EpisodeEvent),
    cdr_target!("cdr-step-status", StepStatus),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_message_type_has_a_target_with_seeds() {
        assert_eq!(TARGETS.len(), seg_msgs::ALL_DEFINITIONS.len());
        for d in seg_msgs::ALL_DEFINITIONS {
            assert!(FIXTURES.iter().any(|(t, _)| *t == d.name), "{} has no fixture", d.name);
        }
        let env = Env::default();
        for t in &TARGETS {
            let seeds = (t.seeds)(&env).unwrap_or_else(|e| panic!("{}: {e}", t.name));
            for s in seeds {
                let mut o = Outcome::default();
                (t.run)(&s, &mut o).unwrap_or_else(|e| panic!("{}: {e}", t.name));
            }
        }
    }
}
