//! `sensor_msgs/msg/LaserScan`, in the exact ROS 2 field order.

use crate::builtin::Header;
use crate::impl_message;
use serde::{Deserialize, Serialize};

/// `sensor_msgs/msg/LaserScan`: one planar lidar sweep.
///
/// Beam `i` points at `angle_min + i * angle_increment` (radians, counter-clockwise,
/// in `header.frame_id`). ROS convention: ranges outside `[range_min, range_max]`
/// are not valid measurements (e.g. no hit within range).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    /// Stamp: the time of the first beam; frame: the sensor frame.
    pub header: Header,
    /// Angle of the first beam, radians.
    pub angle_min: f32,
    /// Angle of the last beam, radians.
    pub angle_max: f32,
    /// Angle between beams, radians.
    pub angle_increment: f32,
    /// Time between beams, seconds (0 for an instantaneous scan).
    pub time_increment: f32,
    /// Time between scans, seconds.
    pub scan_time: f32,
    /// Minimum valid range, metres.
    pub range_min: f32,
    /// Maximum valid range, metres.
    pub range_max: f32,
    /// Range per beam, metres.
    pub ranges: Vec<f32>,
    /// Intensity per beam (empty when the sensor gives none).
    pub intensities: Vec<f32>,
}

impl LaserScan {
    /// Angle of beam `i`, radians.
    pub fn beam_angle(&self, i: usize) -> f32 {
        self.angle_min + i as f32 * self.angle_increment
    }
}

pub(crate) const LASER_SCAN_MSG: &str = "\
std_msgs/Header header
float32 angle_min
float32 angle_max
float32 angle_increment
float32 time_increment
float32 scan_time
float32 range_min
float32 range_max
float32[] ranges
float32[] intensities
";

impl_message!(LaserScan, "sensor_msgs/msg/LaserScan", LASER_SCAN_MSG, [Header]);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{arb, round_trip};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn laser_scan_round_trips(v in arb::laser_scan()) {
            round_trip(&v)?;
        }
    }

    #[test]
    fn beam_angles() {
        let scan = LaserScan { angle_min: -1.0, angle_increment: 0.5, ..LaserScan::default() };
        assert_eq!(scan.beam_angle(4), 1.0);
    }
}
