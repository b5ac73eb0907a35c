//! The planner's output and the tracker's input: a densely sampled path of rear-axle
//! poses, split into gear segments at cusps.

use seg_world::{Gear, Pose2};
use serde::{Deserialize, Serialize};

/// One sample of a path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathPoint {
    /// Rear-axle pose.
    pub pose: Pose2,
    /// Driving direction on the segment this point belongs to.
    pub gear: Gear,
    /// Signed curvature of the rear-axle path, 1/m (positive = turning left).
    pub curvature_1pm: f64,
    /// Cumulative arc length from the path start, metres (always increasing).
    pub s_m: f64,
}

/// A path from start to goal; consecutive points are at most about 0.1 m apart, and a
/// change of `gear` between two points is a cusp (the car stops there).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub points: Vec<PathPoint>,
}

impl Path {
    /// Total arc length.
    pub fn length_m(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.s_m)
    }

    /// The gear segments, in order (each a maximal run of equal gear).
    pub fn segments(&self) -> Vec<&[PathPoint]> {
        let mut out = Vec::new();
        let mut start = 0;
        for i in 1..=self.points.len() {
            if i == self.points.len() || self.points[i].gear != self.points[start].gear {
                if i > start {
                    out.push(&self.points[start..i]);
                }
                start = i;
            }
        }
        out
    }

    /// Number of gear changes.
    pub fn cusp_count(&self) -> usize {
        self.segments().len().saturating_sub(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_split_at_gear_changes() {
        let pt = |s: f64, gear| PathPoint { pose: Pose2::new(s, 0.0, 0.0), gear, curvature_1pm: 0.0, s_m: s };
        let p = Path {
            points: vec![
                pt(0.0, Gear::Forward),
                pt(0.1, Gear::Forward),
                pt(0.2, Gear::Reverse),
                pt(0.3, Gear::Forward),
            ],
        };
        let segs = p.segments();
        assert_eq!(segs.iter().map(|s| s.len()).collect::<Vec<_>>(), vec![2, 1, 1]);
        assert_eq!(p.cusp_count(), 2);
        assert!((p.length_m() - 0.3).abs() < 1e-12);
    }
}
