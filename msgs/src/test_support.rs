//! Test helpers: proptest strategies for every message type, the round-trip check,
//! the schema-constant check, and the decoder robustness properties.

use crate::{Message, decode, encode};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use std::fmt::Debug;

/// Encodes, decodes and re-encodes `v`: the value and the bytes must survive, also
/// with the end padding a DDS middleware may append.
pub fn round_trip<T: Message + PartialEq + Debug>(v: &T) -> Result<(), TestCaseError> {
    let bytes = encode(v).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
    let back: T = decode(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(&back, v);
    prop_assert_eq!(encode(&back).map_err(|e| TestCaseError::fail(e.to_string()))?, bytes.clone());
    let mut padded = bytes;
    while (padded.len() - 4) % 4 != 0 {
        padded.push(0);
    }
    let back: T = decode(&padded).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(&back, v);
    Ok(())
}

/// The constants declared in `T`'s `.msg` text are exactly `expected`, in order.
pub fn constants_match<T: Message>(expected: &[(&str, i64)]) {
    let found: Vec<(String, i64)> = T::DEFINITION
        .text
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| l.contains('='))
        .map(|l| {
            let (lhs, value) = l.split_once('=').unwrap();
            let name = lhs.split_whitespace().nth(1).unwrap().to_owned();
            (name, value.trim().parse::<i64>().unwrap())
        })
        .collect();
    let expected: Vec<(String, i64)> = expected.iter().map(|&(n, v)| (n.to_owned(), v)).collect();
    assert_eq!(found, expected, "constants of {}", T::TYPE_NAME);
}

/// Strategies for every message type (no NaN, so that `PartialEq` round-trips).
pub mod arb {
    use crate::*;
    use proptest::collection::vec;
    use proptest::num::{f32 as pf32, f64 as pf64};
    use proptest::prelude::*;

    /// Any `f64` but NaN.
    pub fn float() -> impl Strategy<Value = f64> {
        pf64::POSITIVE | pf64::NEGATIVE | pf64::NORMAL | pf64::SUBNORMAL | pf64::ZERO | pf64::INFINITE
    }

    /// Any `f32` but NaN.
    pub fn float32() -> impl Strategy<Value = f32> {
        pf32::POSITIVE | pf32::NEGATIVE | pf32::NORMAL | pf32::SUBNORMAL | pf32::ZERO | pf32::INFINITE
    }

    /// Three floats.
    pub fn float3() -> impl Strategy<Value = [f64; 3]> {
        [float(), float(), float()]
    }

    prop_compose! {
        pub fn time()(sec in any::<i32>(), nanosec in any::<u32>()) -> Time {
            Time { sec, nanosec }
        }
    }

    prop_compose! {
        pub fn header()(stamp in time(), frame_id in "\\PC{0,12}") -> Header {
            Header { stamp, frame_id }
        }
    }

    prop_compose! {
        pub fn clock()(clock in time()) -> Clock {
            Clock { clock }
        }
    }

    prop_compose! {
        pub fn pose2d()(x in float(), y in float(), theta in float()) -> Pose2D {
            Pose2D { x, y, theta }
        }
    }

    prop_compose! {
        pub fn point()(x in float(), y in float(), z in float()) -> Point {
            Point { x, y, z }
        }
    }

    prop_compose! {
        pub fn quaternion()(x in float(), y in float(), z in float(), w in float()) -> Quaternion {
            Quaternion { x, y, z, w }
        }
    }

    prop_compose! {
        pub fn pose()(position in point(), orientation in quaternion()) -> Pose {
            Pose { position, orientation }
        }
    }

    prop_compose! {
        pub fn laser_scan()(
            header in header(),
            a in [float32(), float32(), float32(), float32(), float32(), float32(), float32()],
            ranges in vec(float32(), 0..40),
            intensities in vec(float32(), 0..8),
        ) -> LaserScan {
            LaserScan {
                header,
                angle_min: a[0],
                angle_max: a[1],
                angle_increment: a[2],
                time_increment: a[3],
                scan_time: a[4],
                range_min: a[5],
                range_max: a[6],
                ranges,
                intensities,
            }
        }
    }

    prop_compose! {
        pub fn vehicle_state()(
            header in header(),
            episode in any::<u32>(),
            tick in any::<u32>(),
            agent in any::<u8>(),
            pose in pose2d(),
            speed_mps in float(),
            accel_mps2 in float(),
            steer_rad in float(),
            gear in any::<i8>(),
        ) -> VehicleState {
            VehicleState { header, episode, tick, agent, pose, speed_mps, accel_mps2, steer_rad, gear }
        }
    }

    prop_compose! {
        pub fn control_command()(
            header in header(),
            episode in any::<u32>(),
            tick in any::<u32>(),
            agent in any::<u8>(),
            a in float3(),
            grid_index in any::<u16>(),
            source in any::<u8>(),
        ) -> ControlCommand {
            ControlCommand { header, episode, tick, agent, accel: a[0], steer: a[1], gear: a[2], grid_index, source }
        }
    }

    prop_compose! {
        pub fn path_point()(pose in pose2d(), gear in any::<i8>(), curvature_1pm in float()) -> PathPoint {
            PathPoint { pose, gear, curvature_1pm }
        }
    }

    prop_compose! {
        pub fn expert_action()(
            head in (header(), any::<u32>(), any::<u32>(), any::<u8>()),
            proposal in float3(),
            expert_action in float3(),
            expert_index in any::<u16>(),
            executed in float3(),
            executed_index in any::<u16>(),
            noise in any::<bool>(),
            status in any::<u8>(),
            path in vec(path_point(), 0..6),
            replans in any::<u32>(),
        ) -> ExpertAction {
            let (header, episode, tick, agent) = head;
            ExpertAction {
                header, episode, tick, agent, proposal, expert_action, expert_index, executed, executed_index,
                noise, status, path, replans,
            }
        }
    }

    prop_compose! {
        pub fn scenario()(
            ids in (any::<u64>(), any::<u8>(), any::<u8>(), any::<u8>()),
            ev_start in pose2d(),
            ov_start in pose2d(),
            has_ov in any::<bool>(),
            parked_slots in vec(any::<u8>(), 0..10),
            parked_poses in vec(pose2d(), 0..6),
            time_limit_s in float(),
        ) -> Scenario {
            let (seed, task_type, ev_slot, ov_slot) = ids;
            Scenario { seed, task_type, ev_slot, ov_slot, ev_start, ov_start, has_ov, parked_slots, parked_poses, time_limit_s }
        }
    }

    prop_compose! {
        pub fn episode_metrics()(
            f in [float(), float(), float(), float(), float()],
            strict_success in any::<bool>(),
            c in (any::<u8>(), any::<u8>(), any::<u8>()),
        ) -> EpisodeMetrics {
            EpisodeMetrics {
                duration_s: f[0],
                position_error_m: f[1],
                yaw_error_deg: f[2],
                lateral_error_m: f[3],
                longitudinal_error_m: f[4],
                strict_success,
                collision_agent: c.0,
                collision_kind: c.1,
                collision_slot: c.2,
            }
        }
    }

    prop_compose! {
        pub fn episode_event()(
            header in header(),
            episode in any::<u32>(),
            kind in any::<u8>(),
            scenario in scenario(),
            outcome in any::<u8>(),
            metrics in episode_metrics(),
            ticks in any::<u32>(),
        ) -> EpisodeEvent {
            EpisodeEvent { header, episode, kind, scenario, outcome, metrics, ticks }
        }
    }

    prop_compose! {
        pub fn step_status()(
            head in (header(), any::<u32>(), any::<u32>()),
            flags in [any::<bool>(), any::<bool>(), any::<bool>(), any::<bool>(), any::<bool>()],
            codes in (any::<u8>(), any::<u8>(), any::<u8>()),
            f in [float(), float(), float(), float(), float(), float()],
        ) -> StepStatus {
            let (header, episode, tick) = head;
            StepStatus {
                header,
                episode,
                tick,
                collision: flags[0],
                collision_agent: codes.0,
                collision_kind: codes.1,
                ev_parked: flags[1],
                ov_parked: flags[2],
                near_target: flags[3],
                done: flags[4],
                outcome: codes.2,
                distance_to_target: f[0],
                r_goal: f[1],
                r_progress: f[2],
                r_collision: f[3],
                r_unsafe: f[4],
                reward: f[5],
            }
        }
    }
}

/// Decoding never panics, and rejects what it must, for every message type.
mod robustness {
    use super::arb;
    use crate::cdr::DecodeError;
    use crate::*;
    use proptest::collection::vec;
    use proptest::prelude::*;
    use proptest::sample::Index;
    use std::fmt::Debug;

    /// Runs `$check::<Type>(...)` for every message type, with its strategy.
    macro_rules! every_type {
        ($m:ident) => {
            $m!(time, Time);
            $m!(header, Header);
            $m!(clock, Clock);
            $m!(pose2d, Pose2D);
            $m!(point, Point);
            $m!(quaternion, Quaternion);
            $m!(pose, Pose);
            $m!(laser_scan, LaserScan);
            $m!(vehicle_state, VehicleState);
            $m!(control_command, ControlCommand);
            $m!(path_point, PathPoint);
            $m!(expert_action, ExpertAction);
            $m!(scenario, Scenario);
            $m!(episode_metrics, EpisodeMetrics);
            $m!(episode_event, EpisodeEvent);
            $m!(step_status, StepStatus);
        };
    }

    fn decode_all_types(bytes: &[u8]) {
        macro_rules! try_decode {
            ($_s:ident, $ty:ty) => {
                let _ = decode::<$ty>(bytes);
            };
        }
        every_type!(try_decode);
    }

    /// Every strict prefix of a valid payload is an error (never a panic, never a
    /// shorter value), and bytes beyond the end padding are an error too.
    fn check_truncations_and_extensions<T: Message + Debug + PartialEq>(v: &T) -> Result<(), TestCaseError> {
        let bytes = encode(v).map_err(|e| TestCaseError::fail(e.to_string()))?;
        for cut in 0..bytes.len() {
            let r = decode::<T>(&bytes[..cut]);
            prop_assert!(r.is_err(), "prefix of {} of {} bytes decoded: {:?}", cut, bytes.len(), r);
        }
        let pad = (4 - (bytes.len() - 4) % 4) % 4;
        for extra in 1..=8usize {
            let mut longer = bytes.clone();
            longer.extend(std::iter::repeat_n(0xAA, extra));
            let r = decode::<T>(&longer);
            if extra <= pad {
                prop_assert!(r.is_ok(), "{} padding bytes rejected: {:?}", extra, r);
            } else {
                prop_assert_eq!(
                    r.err(),
                    Some(DecodeError::TrailingBytes { offset: bytes.len(), count: extra }),
                    "{} extra bytes",
                    extra
                );
            }
        }
        Ok(())
    }

    /// Corrupted bytes decode to an error or to a value that encodes again.
    fn check_mutations<T: Message + Debug>(v: &T, flips: &[(Index, u8)]) -> Result<(), TestCaseError> {
        let mut bytes = encode(v).map_err(|e| TestCaseError::fail(e.to_string()))?;
        for (i, x) in flips {
            let i = i.index(bytes.len());
            bytes[i] ^= x;
        }
        if let Ok(back) = decode::<T>(&bytes) {
            prop_assert!(encode(&back).is_ok());
        }
        Ok(())
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in vec(any::<u8>(), 0..400)) {
            decode_all_types(&bytes);
            let mut framed = vec![0, 1, 0, 0];
            framed.extend_from_slice(&bytes);
            decode_all_types(&framed);
        }
    }

    macro_rules! property_tests {
        ($strategy:ident, $ty:ty) => {
            mod $strategy {
                use super::*;

                proptest! {
                    #![proptest_config(ProptestConfig::with_cases(48))]

                    #[test]
                    fn truncated_or_extended_payloads_are_errors(v in arb::$strategy()) {
                        check_truncations_and_extensions::<$ty>(&v)?;
                    }

                    #[test]
                    fn corrupted_payloads_never_panic(
                        v in arb::$strategy(),
                        flips in vec((any::<Index>(), 1u8..=255), 1..6),
                    ) {
                        check_mutations::<$ty>(&v, &flips)?;
                    }
                }
            }
        };
    }

    every_type!(property_tests);

    #[test]
    fn wrong_type_is_an_error_not_a_panic() {
        let scan = LaserScan { ranges: vec![1.0; 360], ..LaserScan::default() };
        let bytes = encode(&scan).unwrap();
        assert!(decode::<Time>(&bytes).is_err());
        assert!(decode::<EpisodeEvent>(&bytes).is_err());
        let bytes = encode(&Time::new(5, 6)).unwrap();
        assert!(decode::<LaserScan>(&bytes).is_err());
    }
}
