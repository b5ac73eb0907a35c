//! Our CDR bytes against an independent implementation: the Python package `rosbags`
//! (cross-checked by `mcap_ros2`, Foxglove's), driven by `fixtures/make_fixtures.py`.
//!
//! - `committed_fixtures_match`: runs everywhere, without Python. The committed
//!   `fixtures/inputs.json` (our schema texts and the fixture values) must equal what
//!   this code produces, our `encode` of each value must equal the committed
//!   `fixtures/<name>.hex` bytes that rosbags produced, and `decode` of those bytes
//!   must give the value back.
//! - `live_rosbags_matches`: with `.venv/bin/python` (or `$SEG_PYTHON`), which must
//!   import `rosbags` and `mcap_ros2` (scripts/setup.sh installs them; the test fails
//!   with that remedy otherwise), writes the inputs to a temp dir, runs the script
//!   (which also requires both libraries to parse every schema text) and compares the
//!   fresh bytes with ours.
//!
//! Regenerate the committed files after changing a schema or a fixture value:
//! `SEG_MSGS_UPDATE_FIXTURES=1 cargo test -p seg-msgs --test fixtures`.

// The helpers below run only inside tests; a failure should panic with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use seg_msgs::{
    Clock, ControlCommand, EpisodeEvent, EpisodeMetrics, ExpertAction, Header, LaserScan, Message, PathPoint, Point,
    Pose, Pose2D, Quaternion, Scenario, StepStatus, Time, VehicleState, all_schemas, decode, encode,
};
use serde_json::{Value, json};
use std::fmt::Debug;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Decodes bytes and compares them with the fixture's value.
type DecodeCheck = Box<dyn Fn(&[u8]) -> Result<(), String>>;

/// One fixture: a value, its JSON form (input to the script) and our bytes.
struct Fixture {
    name: &'static str,
    type_name: &'static str,
    value: Value,
    bytes: Vec<u8>,
    /// Decodes bytes and compares with the value.
    check_decode: DecodeCheck,
}

fn fixture<T: Message + PartialEq + Debug + 'static>(name: &'static str, v: T) -> Fixture {
    let bytes = encode(&v).unwrap();
    let value = serde_json::to_value(&v).unwrap();
    Fixture {
        name,
        type_name: T::TYPE_NAME,
        value,
        bytes,
        check_decode: Box::new(move |b| {
            let back: T = decode(b).map_err(|e| e.to_string())?;
            if back == v { Ok(()) } else { Err(format!("decoded {back:?}, expected {v:?}")) }
        }),
    }
}

fn stamp() -> Time {
    Time::new(12, 300_000_000)
}

fn scenario() -> Scenario {
    Scenario {
        seed: 0xDEAD_BEEF_CAFE_F00D,
        task_type: Scenario::TASK_TYPE_III,
        ev_slot: 15,
        ov_slot: 17,
        ev_start: Pose2D::new(-38.25, 0.75, 0.0),
        ov_start: Pose2D::new(41.5, -0.5, std::f64::consts::PI),
        has_ov: true,
        parked_slots: vec![1, 2, 3, 14, 16, 18, 32],
        parked_poses: vec![
            Pose2D::new(-22.5, 6.25, 1.55),
            Pose2D::new(-19.5, 6.3, 1.59),
            Pose2D::new(18.0, -6.2, -1.53),
        ],
        time_limit_s: 60.0,
    }
}

fn metrics() -> EpisodeMetrics {
    EpisodeMetrics {
        duration_s: 23.4,
        position_error_m: 0.3125,
        yaw_error_deg: 4.5,
        lateral_error_m: 0.125,
        longitudinal_error_m: -0.28,
        strict_success: true,
        ..EpisodeMetrics::default()
    }
}

/// The fixture values: every type, with odd-length strings (padding after them),
/// negative numbers, empty and non-empty sequences, a big u64.
fn fixtures() -> Vec<Fixture> {
    vec![
        fixture("time", Time::new(1_700_000_123, 456_789_012)),
        fixture("header", Header::new(stamp(), "map")),
        fixture("clock", Clock { clock: stamp() }),
        fixture("pose2d", Pose2D::new(12.5, -3.25, 1.234_567_890_123)),
        fixture("point", Point { x: 1.0, y: -2.5, z: 1e-9 }),
        fixture("quaternion", Quaternion::from_yaw(0.5)),
        fixture("pose", Pose::from(Pose2D::new(3.0, 4.0, -2.0))),
        fixture(
            "laser_scan",
            LaserScan {
                header: Header::new(stamp(), "ego_lidar"),
                angle_min: -std::f32::consts::PI,
                angle_max: 2.356_194_5,
                angle_increment: std::f32::consts::FRAC_PI_4,
                time_increment: 0.0,
                scan_time: 0.1,
                range_min: 0.05,
                range_max: 50.0,
                ranges: vec![1.5, 2.25, 3.125, 50.5, 49.75, 0.875, 12.0, 7.3],
                intensities: vec![1.0, 0.5, 0.0],
            },
        ),
        fixture("laser_scan_empty", LaserScan::default()),
        fixture(
            "vehicle_state",
            VehicleState {
                header: Header::new(stamp(), "map"),
                episode: 7,
                tick: 123,
                agent: VehicleState::AGENT_EGO,
                pose: Pose2D::new(-30.125, 0.5, 0.1),
                speed_mps: -0.75,
                accel_mps2: -2.0,
                steer_rad: 0.325,
                gear: VehicleState::GEAR_REVERSE,
            },
        ),
        fixture(
            "control_command",
            ControlCommand {
                header: Header::new(stamp(), "ov"),
                episode: 7,
                tick: 123,
                agent: ControlCommand::AGENT_OV,
                accel: 0.4,
                steer: -1.0,
                gear: -1.0,
                grid_index: 154,
                source: ControlCommand::SOURCE_POLICY,
            },
        ),
        fixture("path_point", PathPoint { pose: Pose2D::new(1.0, 2.0, 0.5), gear: -1, curvature_1pm: -0.25 }),
        fixture(
            "expert_action",
            ExpertAction {
                header: Header::new(stamp(), "map"),
                episode: 7,
                tick: 123,
                agent: ExpertAction::AGENT_EGO,
                proposal: [0.37, -0.81, 1.0],
                expert_action: [0.4, -0.8, 1.0],
                expert_index: 155,
                executed: [-1.0, 0.2, -1.0],
                executed_index: 12,
                noise: true,
                status: ExpertAction::STATUS_TRACKING,
                path: vec![
                    PathPoint { pose: Pose2D::new(-30.0, 0.5, 0.0), gear: 1, curvature_1pm: 0.0 },
                    PathPoint { pose: Pose2D::new(-29.9, 0.5, 0.01), gear: 1, curvature_1pm: 0.2 },
                    PathPoint { pose: Pose2D::new(-29.8, 0.51, 0.03), gear: -1, curvature_1pm: -0.347_826 },
                ],
                replans: 2,
            },
        ),
        fixture("expert_action_waiting", ExpertAction { agent: ExpertAction::AGENT_OV, ..ExpertAction::default() }),
        fixture("scenario", scenario()),
        fixture("episode_metrics", metrics()),
        fixture(
            "episode_event_start",
            EpisodeEvent {
                header: Header::new(Time::new(0, 0), "map"),
                episode: 7,
                kind: EpisodeEvent::KIND_START,
                scenario: scenario(),
                outcome: EpisodeEvent::OUTCOME_NONE,
                metrics: EpisodeMetrics::default(),
                ticks: 0,
            },
        ),
        fixture(
            "episode_event_end",
            EpisodeEvent {
                header: Header::new(Time::new(23, 400_000_000), "map"),
                episode: 7,
                kind: EpisodeEvent::KIND_END,
                scenario: scenario(),
                outcome: EpisodeEvent::OUTCOME_SUCCESS,
                metrics: metrics(),
                ticks: 234,
            },
        ),
        fixture(
            "step_status",
            StepStatus {
                header: Header::new(stamp(), "map"),
                episode: 7,
                tick: 124,
                collision: true,
                collision_agent: StepStatus::AGENT_OV,
                collision_kind: StepStatus::COLLISION_PARKED_CAR,
                ev_parked: false,
                ov_parked: true,
                near_target: true,
                done: true,
                outcome: StepStatus::OUTCOME_COLLISION,
                distance_to_target: 2.75,
                r_goal: 0.0,
                r_progress: 0.6065,
                r_collision: -10.0,
                r_unsafe: -0.5,
                reward: -9.8935,
            },
        ),
    ]
}

/// The script's input: our schema texts and the fixture values.
fn inputs_json(fixtures: &[Fixture]) -> Value {
    let schemas: serde_json::Map<String, Value> =
        all_schemas().into_iter().map(|(name, text)| (name.to_owned(), Value::String(text))).collect();
    let values: Vec<Value> =
        fixtures.iter().map(|f| json!({ "name": f.name, "type": f.type_name, "value": f.value })).collect();
    json!({ "schemas": schemas, "fixtures": values })
}

fn fixtures_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

fn parse_hex(text: &str) -> Vec<u8> {
    let digits: Vec<u8> = text.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
    assert!(digits.len().is_multiple_of(2), "odd number of hex digits");
    digits.chunks(2).map(|p| u8::from_str_radix(std::str::from_utf8(p).unwrap(), 16).expect("hex digit")).collect()
}

fn to_hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() * 3);
    for (i, b) in bytes.iter().enumerate() {
        if i > 0 && i % 16 == 0 {
            s.push('\n');
        } else if i > 0 {
            s.push(' ');
        }
        write!(s, "{b:02x}").unwrap();
    }
    s
}

/// Compares our bytes with independent ones, with a readable message.
fn assert_same_bytes(f: &Fixture, theirs: &[u8], source: &str) {
    assert!(
        f.bytes == theirs,
        "{} ({}): our bytes differ from {source}\nours:\n{}\ntheirs:\n{}",
        f.name,
        f.type_name,
        to_hex(&f.bytes),
        to_hex(theirs)
    );
}

/// Where two JSON values first differ: `path: committed vs expected`.
fn first_difference(a: &Value, b: &Value, path: &str) -> Option<String> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            keys.into_iter().find_map(|k| match (x.get(k), y.get(k)) {
                (Some(p), Some(q)) => first_difference(p, q, &format!("{path}.{k}")),
                (p, q) => Some(format!("{path}.{k}: {p:?} vs {q:?}")),
            })
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            x.iter().zip(y).enumerate().find_map(|(i, (p, q))| first_difference(p, q, &format!("{path}[{i}]")))
        }
        _ => (a != b).then(|| format!("{path}: {a} vs {b}")),
    }
}

/// The project venv's Python (or `$SEG_PYTHON`) if it can import the checkers.
fn python() -> Option<PathBuf> {
    let py = std::env::var_os("SEG_PYTHON")
        .map_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python"), PathBuf::from);
    let ok =
        Command::new(&py).args(["-c", "import rosbags, mcap_ros2, numpy"]).output().is_ok_and(|o| o.status.success());
    ok.then_some(py)
}

fn run_script(py: &Path, inputs: &Path, out_dir: &Path) {
    let out = Command::new(py)
        .arg(fixtures_dir().join("make_fixtures.py"))
        .arg(inputs)
        .arg(out_dir)
        .output()
        .expect("run make_fixtures.py");
    assert!(
        out.status.success(),
        "make_fixtures.py failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn committed_fixtures_match() {
    let fixtures = fixtures();
    let inputs = inputs_json(&fixtures);
    let dir = fixtures_dir();
    if std::env::var_os("SEG_MSGS_UPDATE_FIXTURES").is_some() {
        let py = python().expect("SEG_MSGS_UPDATE_FIXTURES needs .venv/bin/python with rosbags (scripts/setup.sh)");
        std::fs::write(dir.join("inputs.json"), serde_json::to_string_pretty(&inputs).unwrap() + "\n").unwrap();
        run_script(&py, &dir.join("inputs.json"), &dir);
    }
    let committed: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("inputs.json")).expect("fixtures/inputs.json")).unwrap();
    if let Some(diff) = first_difference(&committed, &inputs, "inputs") {
        panic!(
            "fixtures/inputs.json is stale (a schema or fixture value changed) at {diff}: regenerate with \
             SEG_MSGS_UPDATE_FIXTURES=1 cargo test -p seg-msgs --test fixtures"
        );
    }
    for f in &fixtures {
        let path = dir.join(format!("{}.hex", f.name));
        let theirs = parse_hex(&std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())));
        assert_same_bytes(f, &theirs, "the committed rosbags bytes");
        (f.check_decode)(&theirs).unwrap_or_else(|e| panic!("{}: {e}", f.name));
    }
}

#[test]
fn live_rosbags_matches() {
    let py = python().unwrap_or_else(|| {
        panic!("no .venv/bin/python (or $SEG_PYTHON) that imports rosbags, mcap_ros2 and numpy: run scripts/setup.sh")
    });
    let fixtures = fixtures();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("seg-msgs-fixtures-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let inputs = dir.join("inputs.json");
    std::fs::write(&inputs, serde_json::to_string(&inputs_json(&fixtures)).unwrap()).unwrap();
    run_script(&py, &inputs, &dir);
    for f in &fixtures {
        let theirs = parse_hex(&std::fs::read_to_string(dir.join(format!("{}.hex", f.name))).unwrap());
        assert_same_bytes(f, &theirs, "rosbags (live)");
        (f.check_decode)(&theirs).unwrap_or_else(|e| panic!("{}: {e}", f.name));
    }
    std::fs::remove_dir_all(&dir).ok();
}
