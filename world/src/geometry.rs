//! Planar geometry: poses and oriented boxes in metres and radians.
//!
//! Conventions (DESIGN.md §2): x east, y north, yaw counter-clockwise from east.
//! Everything here is `f64`; parry2d (f32) only sees shapes at the collision boundary.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Wraps an angle into `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let mut r = a.rem_euclid(2.0 * PI);
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

/// A pose in the plane.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// East coordinate.
    pub x_m: f64,
    /// North coordinate.
    pub y_m: f64,
    /// Heading, counter-clockwise from east.
    pub yaw_rad: f64,
}

impl Pose2 {
    /// A pose from its parts.
    pub const fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Self { x_m, y_m, yaw_rad }
    }

    /// Maps a point given in this pose's frame to the world frame.
    pub fn transform_point(&self, local: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        [self.x_m + c * local[0] - s * local[1], self.y_m + s * local[0] + c * local[1]]
    }

    /// Maps a world point into this pose's frame.
    pub fn inverse_transform_point(&self, world: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        let dx = world[0] - self.x_m;
        let dy = world[1] - self.y_m;
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// `other` expressed in this pose's frame (yaw wrapped to `(-pi, pi]`).
    pub fn relative(&self, other: &Pose2) -> Pose2 {
        let p = self.inverse_transform_point([other.x_m, other.y_m]);
        Pose2::new(p[0], p[1], wrap_angle(other.yaw_rad - self.yaw_rad))
    }

    /// The pose reached by moving `forward_m` along the heading.
    pub fn advanced(&self, forward_m: f64) -> Pose2 {
        let (s, c) = self.yaw_rad.sin_cos();
        Pose2::new(self.x_m + c * forward_m, self.y_m + s * forward_m, self.yaw_rad)
    }

    /// Euclidean distance between the positions.
    pub fn distance(&self, other: &Pose2) -> f64 {
        (self.x_m - other.x_m).hypot(self.y_m - other.y_m)
    }

    /// Absolute yaw difference, wrapped, in `[0, pi]`.
    pub fn yaw_error(&self, other: &Pose2) -> f64 {
        wrap_angle(self.yaw_rad - other.yaw_rad).abs()
    }
}

/// An oriented box: a centre pose and half extents along its own x (length) and y (width).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Obb {
    /// Box centre and orientation (the box's x axis is its length).
    pub center: Pose2,
    /// Half the extent along the box's own x axis.
    pub half_length_m: f64,
    /// Half the extent along the box's own y axis.
    pub half_width_m: f64,
}

impl Obb {
    /// A box from its centre pose and half extents.
    pub const fn new(center: Pose2, half_length_m: f64, half_width_m: f64) -> Self {
        Self { center, half_length_m, half_width_m }
    }

    /// An axis-aligned box from its min and max corners.
    pub fn from_aabb(min: [f64; 2], max: [f64; 2]) -> Self {
        Self::new(
            Pose2::new(0.5 * (min[0] + max[0]), 0.5 * (min[1] + max[1]), 0.0),
            0.5 * (max[0] - min[0]),
            0.5 * (max[1] - min[1]),
        )
    }

    /// The same box grown by `margin_m` on every side.
    pub fn inflated(&self, margin_m: f64) -> Self {
        Self::new(self.center, self.half_length_m + margin_m, self.half_width_m + margin_m)
    }

    /// Corners counter-clockwise, starting front-left: FL, RL, RR, FR.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (l, w) = (self.half_length_m, self.half_width_m);
        [
            self.center.transform_point([l, w]),
            self.center.transform_point([-l, w]),
            self.center.transform_point([-l, -w]),
            self.center.transform_point([l, -w]),
        ]
    }

    /// Axis-aligned bounds `(min, max)`.
    pub fn aabb(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.center.yaw_rad.sin_cos();
        let ex = c.abs() * self.half_length_m + s.abs() * self.half_width_m;
        let ey = s.abs() * self.half_length_m + c.abs() * self.half_width_m;
        ([self.center.x_m - ex, self.center.y_m - ey], [self.center.x_m + ex, self.center.y_m + ey])
    }

    /// Whether the point lies inside or on the boundary.
    pub fn contains_point(&self, p: [f64; 2]) -> bool {
        let q = self.center.inverse_transform_point(p);
        q[0].abs() <= self.half_length_m && q[1].abs() <= self.half_width_m
    }

    /// The parry2d pose of this box (f32).
    pub fn parry_pose(&self) -> parry2d::math::Pose {
        parry2d::math::Pose::new(
            parry2d::math::Vec2::new(self.center.x_m as f32, self.center.y_m as f32),
            self.center.yaw_rad as f32,
        )
    }

    /// The parry2d shape of this box (f32).
    pub fn parry_cuboid(&self) -> parry2d::shape::Cuboid {
        parry2d::shape::Cuboid::new(parry2d::math::Vec2::new(self.half_length_m as f32, self.half_width_m as f32))
    }

    /// Exact overlap test of two oriented boxes (touching counts as contact): an AABB
    /// pre-check, then [`Obb::intersects_narrow`].
    pub fn intersects(&self, other: &Obb) -> bool {
        let (amin, amax) = self.aabb();
        let (bmin, bmax) = other.aabb();
        if amin[0] > bmax[0] || bmin[0] > amax[0] || amin[1] > bmax[1] || bmin[1] > amax[1] {
            return false;
        }
        self.intersects_narrow(other)
    }

    /// The exact test without the AABB pre-check (for callers that culled already).
    ///
    /// parry2d's separating-axis test for two cuboids, fed the *relative* pose of
    /// `other` in `self`'s frame computed in `f64`: only the small relative numbers are
    /// rounded to `f32`, so the test keeps ~1e-6 m resolution anywhere in the lot
    /// instead of losing bits to absolute coordinates.
    pub fn intersects_narrow(&self, other: &Obb) -> bool {
        let rel = self.center.relative(&other.center);
        let pos12 =
            parry2d::math::Pose::new(parry2d::math::Vec2::new(rel.x_m as f32, rel.y_m as f32), rel.yaw_rad as f32);
        parry2d::query::details::intersection_test_cuboid_cuboid(&pos12, &self.parry_cuboid(), &other.parry_cuboid())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-0.5 - 4.0 * PI) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn relative_round_trip() {
        let a = Pose2::new(3.0, -2.0, 0.7);
        let b = Pose2::new(-1.0, 5.0, -2.9);
        let r = a.relative(&b);
        let back = a.transform_point([r.x_m, r.y_m]);
        assert!((back[0] - b.x_m).abs() < 1e-12 && (back[1] - b.y_m).abs() < 1e-12);
        assert!((wrap_angle(a.yaw_rad + r.yaw_rad - b.yaw_rad)).abs() < 1e-12);
    }

    #[test]
    fn obb_intersection_rotated() {
        let a = Obb::new(Pose2::new(0.0, 0.0, 0.0), 1.0, 1.0);
        let h = 1.0 / 2f64.sqrt();
        // A diamond off a's top-right corner: the AABBs overlap for both offsets, the boxes
        // only for the nearer one (gap = d*sqrt(2) - h).
        let far = Obb::new(Pose2::new(1.6, 1.6, PI / 4.0), h, h);
        let near = Obb::new(Pose2::new(1.4, 1.4, PI / 4.0), h, h);
        assert!(!a.intersects(&far));
        assert!(a.intersects(&near));
        assert!(a.contains_point([1.0, 1.0]) && !a.contains_point([1.0, 1.01]));
    }

    /// Independent f64 separating-axis test: the signed gap along the best axis
    /// (positive: separated).
    fn sat_gap(a: &Obb, b: &Obb) -> f64 {
        let axes = |o: &Obb| {
            let (s, c) = o.center.yaw_rad.sin_cos();
            [[c, s], [-s, c]]
        };
        let mut best = f64::NEG_INFINITY;
        for ax in axes(a).into_iter().chain(axes(b)) {
            let proj = |o: &Obb| {
                let v: Vec<f64> = o.corners().iter().map(|p| p[0] * ax[0] + p[1] * ax[1]).collect();
                (v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(f64::NEG_INFINITY, f64::max))
            };
            let ((a0, a1), (b0, b1)) = (proj(a), proj(b));
            best = best.max((b0 - a1).max(a0 - b1));
        }
        best
    }

    proptest::proptest! {
        #[test]
        fn intersects_agrees_with_an_f64_sat(
            x in 30.0f64..70.0, y in -8.0f64..8.0, yaw_a in -4.0f64..4.0,
            dx in -6.0f64..6.0, dy in -6.0f64..6.0, yaw_b in -4.0f64..4.0,
            l in 0.1f64..3.0, w in 0.1f64..2.0,
        ) {
            let a = Obb::new(Pose2::new(x, y, yaw_a), 2.35, 0.95);
            let b = Obb::new(Pose2::new(x + dx, y + dy, yaw_b), l, w);
            let gap = sat_gap(&a, &b);
            // Away from touching, the f32 narrow phase must agree with f64 exactly.
            proptest::prop_assume!(gap.abs() > 1e-5);
            proptest::prop_assert_eq!(a.intersects(&b), gap < 0.0, "gap {}", gap);
            proptest::prop_assert_eq!(b.intersects(&a), gap < 0.0);
        }
    }
}
