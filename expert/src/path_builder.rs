//! Hand-made reference paths out of straights and circular arcs, sampled like the
//! planner's output (about 0.1 m apart). For tests, benchmarks and demos of the tracker.

use crate::path::{Path, PathPoint};
use seg_world::{Gear, Pose2, wrap_angle};

/// Builds a [`Path`] piece by piece from a start pose.
///
/// `curvature_1pm` of the points is the steering curvature `tan(delta) / L` (positive =
/// wheels turned left), so a left-steered arc in reverse turns the car clockwise.
/// A gear change starts the new segment one sample after the cusp pose.
#[derive(Clone, Debug)]
pub struct PathBuilder {
    points: Vec<PathPoint>,
    pose: Pose2,
    s_m: f64,
    spacing_m: f64,
}

impl PathBuilder {
    /// A builder at `start` with 0.1 m spacing.
    pub fn new(start: Pose2) -> Self {
        Self { points: Vec::new(), pose: start, s_m: 0.0, spacing_m: 0.1 }
    }

    /// The same builder with another sample spacing.
    pub fn spacing(mut self, spacing_m: f64) -> Self {
        self.spacing_m = spacing_m.max(1e-3);
        self
    }

    /// The pose at the end of what was built so far.
    pub fn end_pose(&self) -> Pose2 {
        self.pose
    }

    /// Drives `length_m` straight in `gear`.
    pub fn straight(self, length_m: f64, gear: Gear) -> Self {
        self.piece(length_m, 0.0, gear)
    }

    /// Drives an arc of radius `|radius_m|` in `gear` with the wheels turned left
    /// (`radius_m > 0`) or right (`< 0`), over the heading change `angle_rad` (magnitude).
    pub fn arc(self, radius_m: f64, angle_rad: f64, gear: Gear) -> Self {
        let length = radius_m.abs() * angle_rad.abs();
        self.piece(length, 1.0 / radius_m, gear)
    }

    fn piece(mut self, length_m: f64, kappa: f64, gear: Gear) -> Self {
        let cusp = self.points.last().is_some_and(|p| p.gear != gear);
        if self.points.is_empty() {
            self.points.push(PathPoint { pose: self.pose, gear, curvature_1pm: kappa, s_m: 0.0 });
        } else if let Some(last) = self.points.last_mut()
            && !cusp
        {
            // The join point belongs to the piece that leaves it.
            last.curvature_1pm = kappa;
        }
        let n = (length_m / self.spacing_m).ceil().max(1.0) as usize;
        let ds = length_m / n as f64;
        let sign = gear.sign();
        let p0 = self.pose;
        for i in 1..=n {
            let sigma = sign * ds * i as f64;
            let pose = if kappa.abs() > 1e-12 {
                let yaw = p0.yaw_rad + kappa * sigma;
                Pose2::new(
                    p0.x_m + (yaw.sin() - p0.yaw_rad.sin()) / kappa,
                    p0.y_m - (yaw.cos() - p0.yaw_rad.cos()) / kappa,
                    wrap_angle(yaw),
                )
            } else {
                p0.advanced(sigma)
            };
            self.points.push(PathPoint { pose, gear, curvature_1pm: kappa, s_m: self.s_m + ds * i as f64 });
        }
        self.s_m += ds * n as f64;
        self.pose = self.points.last().map_or(p0, |p| p.pose);
        self
    }

    /// The finished path.
    pub fn build(self) -> Path {
        Path { points: self.points }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn quarter_circle_ends_where_geometry_says() {
        let p = PathBuilder::new(Pose2::default()).arc(5.0, PI / 2.0, Gear::Forward).build();
        let end = p.points.last().expect("points").pose;
        assert!((end.x_m - 5.0).abs() < 1e-9 && (end.y_m - 5.0).abs() < 1e-9, "{end:?}");
        assert!((end.yaw_rad - PI / 2.0).abs() < 1e-9);
        assert!(p.points.windows(2).all(|w| w[1].s_m > w[0].s_m && w[1].s_m - w[0].s_m <= 0.1 + 1e-9));
        // Left wheels in reverse: backwards and clockwise.
        let r = PathBuilder::new(Pose2::default()).arc(5.0, PI / 2.0, Gear::Reverse).build();
        let end = r.points.last().expect("points").pose;
        assert!((end.x_m + 5.0).abs() < 1e-9 && (end.y_m - 5.0).abs() < 1e-9, "{end:?}");
        assert!((end.yaw_rad + PI / 2.0).abs() < 1e-9);
    }

    #[test]
    fn cusp_splits_segments() {
        let p = PathBuilder::new(Pose2::default()).straight(3.0, Gear::Forward).straight(2.0, Gear::Reverse).build();
        assert_eq!(p.cusp_count(), 1);
        assert!((p.length_m() - 5.0).abs() < 1e-9);
        let end = p.points.last().expect("points").pose;
        assert!((end.x_m - 1.0).abs() < 1e-9);
    }
}
