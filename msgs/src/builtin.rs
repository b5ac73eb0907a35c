//! `builtin_interfaces/msg/Time` and `std_msgs/msg/Header`, in their ROS 2 layouts.

use crate::impl_message;
use serde::{Deserialize, Serialize};

const NANOS_PER_SEC: i64 = 1_000_000_000;

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds (`nanosec < 1e9`).
///
/// The simulator stamps every message with the sim time of its tick; sim time starts
/// at 0 and advances `dt` per tick, monotonically over a whole run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds past `sec`, in `[0, 1e9)`.
    pub nanosec: u32,
}

impl Time {
    /// Time zero.
    pub const ZERO: Time = Time { sec: 0, nanosec: 0 };

    /// A time from seconds and nanoseconds (not normalised).
    pub const fn new(sec: i32, nanosec: u32) -> Self {
        Self { sec, nanosec }
    }

    /// A time from nanoseconds since zero (negative allowed: `-1 ns` is `{-1, 999999999}`).
    /// Saturates at the range of `sec` (about ±68 years).
    pub fn from_nanos(nanos: i64) -> Self {
        let sec = nanos.div_euclid(NANOS_PER_SEC);
        let nanosec = nanos.rem_euclid(NANOS_PER_SEC) as u32;
        match i32::try_from(sec) {
            Ok(sec) => Self { sec, nanosec },
            Err(_) if sec < 0 => Self { sec: i32::MIN, nanosec: 0 },
            Err(_) => Self { sec: i32::MAX, nanosec: 999_999_999 },
        }
    }

    /// Nanoseconds since zero.
    pub fn as_nanos(self) -> i64 {
        i64::from(self.sec) * NANOS_PER_SEC + i64::from(self.nanosec)
    }

    /// A time from seconds, rounded to the nearest nanosecond (NaN gives zero).
    pub fn from_secs_f64(secs: f64) -> Self {
        if secs.is_nan() {
            return Self::ZERO;
        }
        // `as` saturates for out-of-range floats; from_nanos saturates the rest.
        Self::from_nanos((secs * 1e9).round() as i64)
    }

    /// Seconds since zero.
    pub fn as_secs_f64(self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }

    /// The sim time of tick `tick` with period `dt_nanos` (exact integer arithmetic).
    pub fn of_tick(tick: u64, dt_nanos: u64) -> Self {
        let nanos = i64::try_from(u128::from(tick) * u128::from(dt_nanos)).unwrap_or(i64::MAX);
        Self::from_nanos(nanos)
    }
}

/// `std_msgs/msg/Header`: time stamp and coordinate frame.
#[derive(Clone, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Header {
    /// Sim time of the tick the message belongs to.
    pub stamp: Time,
    /// Coordinate frame of the data (`"map"` for world-frame poses, `"ego"` for the
    /// EV's lidar, ...).
    pub frame_id: String,
}

impl Header {
    /// A header with the given stamp and frame.
    pub fn new(stamp: Time, frame_id: impl Into<String>) -> Self {
        Self { stamp, frame_id: frame_id.into() }
    }
}

pub(crate) const TIME_MSG: &str = "int32 sec\nuint32 nanosec\n";
pub(crate) const HEADER_MSG: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";

impl_message!(Time, "builtin_interfaces/msg/Time", TIME_MSG, []);
impl_message!(Header, "std_msgs/msg/Header", HEADER_MSG, [Time]);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{arb, round_trip};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn time_round_trips(v in arb::time()) {
            round_trip(&v)?;
        }

        #[test]
        fn header_round_trips(v in arb::header()) {
            round_trip(&v)?;
        }

        #[test]
        fn nanos_round_trip(n in -(i64::from(i32::MAX) * 1_000_000_000)..(i64::from(i32::MAX) * 1_000_000_000)) {
            let t = Time::from_nanos(n);
            prop_assert!(t.nanosec < 1_000_000_000);
            prop_assert_eq!(t.as_nanos(), n);
        }
    }

    #[test]
    fn time_conversions() {
        assert_eq!(Time::from_nanos(-1), Time::new(-1, 999_999_999));
        assert_eq!(Time::from_secs_f64(1.7), Time::new(1, 700_000_000));
        assert_eq!(Time::from_secs_f64(-1.7), Time::new(-2, 300_000_000));
        assert_eq!(Time::of_tick(123, 100_000_000), Time::new(12, 300_000_000));
        assert_eq!(Time::from_secs_f64(f64::NAN), Time::ZERO);
        assert_eq!(Time::from_secs_f64(1e30), Time::new(i32::MAX, 999_999_999));
        assert_eq!(Time::from_secs_f64(-1e30), Time::new(i32::MIN, 0));
        assert!((Time::new(2, 500_000_000).as_secs_f64() - 2.5).abs() < 1e-12);
        assert!(Time::new(1, 5) < Time::new(2, 0));
    }

    #[test]
    fn header_bytes() {
        let h = Header::new(Time::new(1, 2), "map");
        let bytes = crate::encode(&h).unwrap();
        assert_eq!(bytes, [0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 4, 0, 0, 0, b'm', b'a', b'p', 0]);
    }
}
