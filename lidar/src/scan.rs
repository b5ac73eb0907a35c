//! One lidar sweep in the `sensor_msgs/msg/LaserScan` layout.

use seg_msgs::{Header, LaserScan};
use serde::{Deserialize, Serialize};

/// One sweep of `L` beams.
///
/// `ranges_m[i]` is the distance from the EV box centre to the nearest obstacle along
/// beam `i`, at angle `angle_min_rad + i * angle_increment_rad` in the EV frame (0 = EV
/// heading, counter-clockwise). A beam that hits nothing within `range_max_m` reports
/// exactly `range_max_m`; a hit nearer than `range_min_m` reports `range_min_m`. So every
/// value lies in `[range_min_m, range_max_m]` and is finite, which the learning state
/// needs (unlike ROS drivers, which report misses as `inf` or out-of-range values).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    pub ranges_m: Vec<f32>,
    pub angle_min_rad: f32,
    pub angle_increment_rad: f32,
    pub range_min_m: f32,
    pub range_max_m: f32,
}

/// The `sensor_msgs/msg/LaserScan` fields a scan fills (the header is the caller's).
#[derive(Clone, Debug, PartialEq)]
pub struct LaserScanFields<'a> {
    pub angle_min: f32,
    /// `angle_min + (L - 1) * angle_increment`: the angle of the last beam.
    pub angle_max: f32,
    pub angle_increment: f32,
    /// 0: the simulated sweep is instantaneous.
    pub time_increment: f32,
    /// Time between sweeps (the caller's control period).
    pub scan_time: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: &'a [f32],
    /// Empty: the simulated lidar has no intensities.
    pub intensities: &'a [f32],
}

impl Scan {
    /// Number of beams `L`.
    pub fn beams(&self) -> usize {
        self.ranges_m.len()
    }

    /// Angle of the last beam, `angle_min + (L - 1) * angle_increment` (ROS `angle_max`).
    pub fn angle_max_rad(&self) -> f32 {
        let n = self.ranges_m.len().saturating_sub(1) as f32;
        self.angle_min_rad + n * self.angle_increment_rad
    }

    /// Angle of beam `i` in the EV frame.
    pub fn beam_angle_rad(&self, i: usize) -> f32 {
        self.angle_min_rad + i as f32 * self.angle_increment_rad
    }

    /// Whether beam `i` hit something within range (its range is below `range_max_m`).
    pub fn is_hit(&self, i: usize) -> bool {
        self.ranges_m[i] < self.range_max_m
    }

    /// The `LaserScan` fields of this sweep, for a sweep every `scan_time_s` seconds.
    pub fn laser_scan_fields(&self, scan_time_s: f32) -> LaserScanFields<'_> {
        LaserScanFields {
            angle_min: self.angle_min_rad,
            angle_max: self.angle_max_rad(),
            angle_increment: self.angle_increment_rad,
            time_increment: 0.0,
            scan_time: scan_time_s,
            range_min: self.range_min_m,
            range_max: self.range_max_m,
            ranges: &self.ranges_m,
            intensities: &[],
        }
    }

    /// The `LaserScan` message of this sweep under `header`, for a sweep every
    /// `scan_time_s` seconds (what the lidar node publishes).
    pub fn to_msg(&self, header: Header, scan_time_s: f32) -> LaserScan {
        let f = self.laser_scan_fields(scan_time_s);
        LaserScan {
            header,
            angle_min: f.angle_min,
            angle_max: f.angle_max,
            angle_increment: f.angle_increment,
            time_increment: f.time_increment,
            scan_time: f.scan_time,
            range_min: f.range_min,
            range_max: f.range_max,
            ranges: f.ranges.to_vec(),
            intensities: f.intensities.to_vec(),
        }
    }

    /// The sweep a `LaserScan` message carries (the inverse of [`Scan::to_msg`]).
    pub fn from_msg(m: &LaserScan) -> Self {
        Self {
            ranges_m: m.ranges.clone(),
            angle_min_rad: m.angle_min,
            angle_increment_rad: m.angle_increment,
            range_min_m: m.range_min,
            range_max_m: m.range_max,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laser_scan_layout() {
        let s = Scan {
            ranges_m: vec![1.0; 360],
            angle_min_rad: 0.0,
            angle_increment_rad: std::f32::consts::TAU / 360.0,
            range_min_m: 0.0,
            range_max_m: 80.0,
        };
        let f = s.laser_scan_fields(0.1);
        assert!((f.angle_max - 359.0 * std::f32::consts::TAU / 360.0).abs() < 1e-6);
        assert_eq!(f.ranges.len(), 360);
        assert!(f.intensities.is_empty());
        assert_eq!((f.range_min, f.range_max, f.scan_time), (0.0, 80.0, 0.1));
        assert!(s.is_hit(0));
        assert_eq!(s.beams(), 360);
        let m = s.to_msg(Header::new(seg_msgs::Time::default(), "ego"), 0.1);
        assert_eq!((m.angle_max, m.scan_time, m.header.frame_id.as_str()), (f.angle_max, 0.1, "ego"));
        assert_eq!(Scan::from_msg(&m), s, "to_msg and from_msg are inverses");
    }
}
