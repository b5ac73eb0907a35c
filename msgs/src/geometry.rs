//! `geometry_msgs`: `Pose2D`, `Point`, `Quaternion`, `Pose`, in their ROS 2 layouts.
//!
//! World frame: metres, x east, y north, yaw counter-clockwise from east (radians).

use crate::impl_message;
use serde::{Deserialize, Serialize};

/// `geometry_msgs/msg/Pose2D`: a planar pose (metres, radians).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2D {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Heading, radians counter-clockwise from +x.
    pub theta: f64,
}

impl Pose2D {
    /// A pose from position and heading.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }
}

/// `geometry_msgs/msg/Point`: a position in 3D, metres.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// z, metres.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`: an orientation (`x, y, z, w`), identity by default.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
    /// w (scalar) component.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Quaternion {
    /// No rotation.
    pub const IDENTITY: Quaternion = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };

    /// A rotation of `yaw_rad` about +z.
    pub fn from_yaw(yaw_rad: f64) -> Self {
        let (s, c) = (0.5 * yaw_rad).sin_cos();
        Self { x: 0.0, y: 0.0, z: s, w: c }
    }

    /// The rotation about +z (yaw) of this quaternion, radians in `(-pi, pi]`.
    pub fn yaw(&self) -> f64 {
        (2.0 * (self.w * self.z + self.x * self.y)).atan2(1.0 - 2.0 * (self.y * self.y + self.z * self.z))
    }
}

/// `geometry_msgs/msg/Pose`: position and orientation in 3D.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, metres.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

impl From<Pose2D> for Pose {
    fn from(p: Pose2D) -> Self {
        Self { position: Point { x: p.x, y: p.y, z: 0.0 }, orientation: Quaternion::from_yaw(p.theta) }
    }
}

pub(crate) const POSE2D_MSG: &str = "float64 x\nfloat64 y\nfloat64 theta\n";
pub(crate) const POINT_MSG: &str = "float64 x\nfloat64 y\nfloat64 z\n";
pub(crate) const QUATERNION_MSG: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
pub(crate) const POSE_MSG: &str = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n";

impl_message!(Pose2D, "geometry_msgs/msg/Pose2D", POSE2D_MSG, []);
impl_message!(Point, "geometry_msgs/msg/Point", POINT_MSG, []);
impl_message!(Quaternion, "geometry_msgs/msg/Quaternion", QUATERNION_MSG, []);
impl_message!(Pose, "geometry_msgs/msg/Pose", POSE_MSG, [Point, Quaternion]);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{arb, round_trip};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn pose2d_round_trips(v in arb::pose2d()) {
            round_trip(&v)?;
        }

        #[test]
        fn point_round_trips(v in arb::point()) {
            round_trip(&v)?;
        }

        #[test]
        fn quaternion_round_trips(v in arb::quaternion()) {
            round_trip(&v)?;
        }

        #[test]
        fn pose_round_trips(v in arb::pose()) {
            round_trip(&v)?;
        }

        #[test]
        fn yaw_survives_the_quaternion(yaw in -3.1f64..3.1) {
            let q = Pose::from(Pose2D::new(1.0, 2.0, yaw)).orientation;
            prop_assert!((q.yaw() - yaw).abs() < 1e-12);
        }
    }

    #[test]
    fn quaternion_defaults_to_identity() {
        assert_eq!(Quaternion::default(), Quaternion::IDENTITY);
        assert_eq!(Pose::default().orientation.w, 1.0);
    }
}
