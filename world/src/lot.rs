//! The parking lot: one east-west aisle with a row of perpendicular slots on each side.
//!
//! Layout (DESIGN.md §2, defaults in [`LotConfig::default`]): the aisle centre line is
//! `y = 0`; the north row S1..S16 runs west to east from `x = 0`, the south row S17..S32
//! east to west, so S17 faces S16. Each row has a wall behind it and short walls at its
//! ends; past the row ends the aisle runs on (`aisle_extension_west_m`,
//! `aisle_extension_east_m`) between side curbs
//! and ends in a wall. Slot poses point nose-in: a car parked forward into a north slot
//! has yaw `+pi/2`.

use crate::SimError;
use crate::geometry::{Obb, Pose2};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

/// Number of slots in the lot (two rows).
pub const SLOT_COUNT: u8 = 32;

/// Geometry of the lot. All lengths in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LotConfig {
    /// Width of the aisle between the slot fronts of the two rows.
    pub aisle_width_m: f64,
    /// Slot width (along the aisle).
    pub slot_width_m: f64,
    /// Slot depth (perpendicular to the aisle).
    pub slot_depth_m: f64,
    /// Slots per row (the lot has two rows).
    pub slots_per_row: u8,
    /// How far the aisle runs on past the west row ends before its end wall.
    pub aisle_extension_west_m: f64,
    /// How far the aisle runs on past the east row ends before its end wall.
    ///
    /// 18 m rather than DESIGN.md's "~10 m": the OV's start region (12 m long, 3 m from
    /// the end wall) must lie wholly east of the rows, or a waiting OV (type ii) blocks
    /// the EV's way into S15/S16. The west end keeps 10 m: the EV's region may reach in
    /// beside the first slots, which the EV never targets from there.
    pub aisle_extension_east_m: f64,
    /// Thickness of every wall and curb.
    pub wall_thickness_m: f64,
    /// Length (along the aisle) of the EV and OV start regions.
    pub start_region_length_m: f64,
    /// Width (across the aisle) of the start regions.
    pub start_region_width_m: f64,
    /// Distance from the end wall to the near end of a start region (of vehicle centres).
    pub start_region_wall_gap_m: f64,
}

impl Default for LotConfig {
    fn default() -> Self {
        Self {
            aisle_width_m: 7.0,
            slot_width_m: 3.0,
            slot_depth_m: 5.5,
            slots_per_row: 16,
            aisle_extension_west_m: 10.0,
            aisle_extension_east_m: 18.0,
            wall_thickness_m: 0.3,
            start_region_length_m: 12.0,
            start_region_width_m: 2.5,
            start_region_wall_gap_m: 3.0,
        }
    }
}

/// Which row a slot is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Row {
    /// North of the aisle, S1..S16 west to east.
    North,
    /// South of the aisle, S17..S32 east to west.
    South,
}

/// One parking slot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Slot {
    /// 1-based slot number, S1..S32.
    pub index: u8,
    /// Which row it is in.
    pub row: Row,
    /// Slot centre; yaw is the nose-in parking heading.
    pub center: Pose2,
    /// Extent along the aisle.
    pub width_m: f64,
    /// Extent across the aisle (along the parking heading).
    pub depth_m: f64,
}

impl Slot {
    /// The slot's rectangle (length along the parking heading).
    pub fn area(&self) -> Obb {
        Obb::new(self.center, 0.5 * self.depth_m, 0.5 * self.width_m)
    }
}

/// An axis-aligned rectangular region where vehicle centres are sampled.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// South-west corner `[x, y]`.
    pub min: [f64; 2],
    /// North-east corner `[x, y]`.
    pub max: [f64; 2],
    /// Heading of vehicles started in the region.
    pub yaw_rad: f64,
}

impl Region {
    /// The point at fractions `(u, v)` in `[0, 1]^2` of the region.
    pub fn lerp(&self, u: f64, v: f64) -> [f64; 2] {
        [self.min[0] + u * (self.max[0] - self.min[0]), self.min[1] + v * (self.max[1] - self.min[1])]
    }

    /// Whether the point lies inside or on the boundary.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.min[0] && p[0] <= self.max[0] && p[1] >= self.min[1] && p[1] <= self.max[1]
    }
}

/// The built lot: slots and walls.
#[derive(Clone, Debug, PartialEq)]
pub struct Lot {
    /// The configuration it was built from.
    pub config: LotConfig,
    slots: Vec<Slot>,
    walls: Vec<Obb>,
}

impl Lot {
    /// Builds the lot; fails on non-positive or inconsistent dimensions.
    pub fn new(config: LotConfig) -> Result<Self, SimError> {
        let c = &config;
        for (name, v) in [
            ("aisle_width_m", c.aisle_width_m),
            ("slot_width_m", c.slot_width_m),
            ("slot_depth_m", c.slot_depth_m),
            ("aisle_extension_west_m", c.aisle_extension_west_m),
            ("aisle_extension_east_m", c.aisle_extension_east_m),
            ("wall_thickness_m", c.wall_thickness_m),
            ("start_region_length_m", c.start_region_length_m),
            ("start_region_width_m", c.start_region_width_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Config(format!("lot.{name} must be > 0, got {v}")));
            }
        }
        if c.slots_per_row == 0 || 2 * u16::from(c.slots_per_row) > 255 {
            return Err(SimError::Config(format!("lot.slots_per_row must be in 1..=127, got {}", c.slots_per_row)));
        }
        if c.start_region_width_m >= c.aisle_width_m {
            return Err(SimError::Config("lot.start_region_width_m must be < aisle_width_m".into()));
        }
        if c.start_region_wall_gap_m + c.start_region_length_m
            > c.aisle_extension_west_m.min(c.aisle_extension_east_m) + c.row_length_m()
        {
            return Err(SimError::Config("lot start regions do not fit in the aisle".into()));
        }
        let slots = build_slots(c);
        let walls = build_walls(c);
        Ok(Self { config, slots, walls })
    }

    /// All slots, S1 first.
    pub fn slots(&self) -> &[Slot] {
        &self.slots
    }

    /// Slot `index` (1-based).
    pub fn slot(&self, index: u8) -> Result<&Slot, SimError> {
        let n = self.slots.len();
        if index == 0 || usize::from(index) > n {
            return Err(SimError::BadSlot { index, count: n });
        }
        Ok(&self.slots[usize::from(index) - 1])
    }

    /// Walls and curbs, as boxes.
    pub fn walls(&self) -> &[Obb] {
        &self.walls
    }

    /// Where EV centres start: the west end of the aisle, facing east.
    pub fn ev_start_region(&self) -> Region {
        let c = &self.config;
        let x0 = -c.aisle_extension_west_m + c.start_region_wall_gap_m;
        let hw = 0.5 * c.start_region_width_m;
        Region { min: [x0, -hw], max: [x0 + c.start_region_length_m, hw], yaw_rad: 0.0 }
    }

    /// Where OV centres start: a region of the same size at the east end of the aisle,
    /// the same gap from the east wall, facing west.
    pub fn ov_start_region(&self) -> Region {
        let c = &self.config;
        let x1 = c.row_length_m() + c.aisle_extension_east_m - c.start_region_wall_gap_m;
        let hw = 0.5 * c.start_region_width_m;
        Region { min: [x1 - c.start_region_length_m, -hw], max: [x1, hw], yaw_rad: std::f64::consts::PI }
    }

    /// World bounds `(min, max)` including walls.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        for w in &self.walls {
            let (a, b) = w.aabb();
            for k in 0..2 {
                min[k] = min[k].min(a[k]);
                max[k] = max[k].max(b[k]);
            }
        }
        (min, max)
    }
}

impl LotConfig {
    /// Length of one row of slots.
    pub fn row_length_m(&self) -> f64 {
        f64::from(self.slots_per_row) * self.slot_width_m
    }
}

fn build_slots(c: &LotConfig) -> Vec<Slot> {
    let n = c.slots_per_row;
    let yc = 0.5 * c.aisle_width_m + 0.5 * c.slot_depth_m;
    let mut slots = Vec::with_capacity(2 * usize::from(n));
    for j in 0..n {
        let x = (f64::from(j) + 0.5) * c.slot_width_m;
        slots.push(Slot {
            index: j + 1,
            row: Row::North,
            center: Pose2::new(x, yc, FRAC_PI_2),
            width_m: c.slot_width_m,
            depth_m: c.slot_depth_m,
        });
    }
    for j in 0..n {
        let x = c.row_length_m() - (f64::from(j) + 0.5) * c.slot_width_m;
        slots.push(Slot {
            index: n + j + 1,
            row: Row::South,
            center: Pose2::new(x, -yc, -FRAC_PI_2),
            width_m: c.slot_width_m,
            depth_m: c.slot_depth_m,
        });
    }
    slots
}

fn build_walls(c: &LotConfig) -> Vec<Obb> {
    let t = c.wall_thickness_m;
    let a = 0.5 * c.aisle_width_m;
    let back = a + c.slot_depth_m;
    let xl = c.row_length_m();
    let (ew, ee) = (c.aisle_extension_west_m, c.aisle_extension_east_m);
    let mut w = Vec::new();
    for s in [1.0, -1.0] {
        // Back wall behind the row (covers the row ends' corners).
        let (y0, y1) = order(s * back, s * (back + t));
        w.push(Obb::from_aabb([-t, y0], [xl + t, y1]));
        // Row-end walls, from the aisle edge to the back wall.
        let (y0, y1) = order(s * a, s * back);
        w.push(Obb::from_aabb([-t, y0], [0.0, y1]));
        w.push(Obb::from_aabb([xl, y0], [xl + t, y1]));
        // Side curbs of the aisle extensions.
        let (y0, y1) = order(s * a, s * (a + t));
        w.push(Obb::from_aabb([-ew - t, y0], [-t, y1]));
        w.push(Obb::from_aabb([xl + t, y0], [xl + ee + t, y1]));
    }
    // End walls of the aisle.
    w.push(Obb::from_aabb([-ew - t, -a - t], [-ew, a + t]));
    w.push(Obb::from_aabb([xl + ee, -a - t], [xl + ee + t, a + t]));
    w
}

fn order(a: f64, b: f64) -> (f64, f64) {
    (a.min(b), a.max(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_face_each_other() {
        let lot = Lot::new(LotConfig::default()).expect("default lot");
        assert_eq!(lot.slots().len(), usize::from(SLOT_COUNT));
        let s16 = lot.slot(16).expect("S16");
        let s17 = lot.slot(17).expect("S17");
        assert!((s16.center.x_m - s17.center.x_m).abs() < 1e-12);
        assert!((s16.center.y_m + s17.center.y_m).abs() < 1e-12);
        assert!(lot.slot(1).expect("S1").center.x_m < lot.slot(2).expect("S2").center.x_m);
        assert!(lot.slot(32).expect("S32").center.x_m < lot.slot(31).expect("S31").center.x_m);
        assert!(lot.slot(0).is_err() && lot.slot(33).is_err());
    }

    #[test]
    fn start_regions_are_clear_of_walls_and_rows() {
        let lot = Lot::new(LotConfig::default()).expect("default lot");
        let ev = lot.ev_start_region();
        let ov = lot.ov_start_region();
        let (min, _) = lot.bounds();
        assert!(ev.min[0] - 0.5 * 4.7 > min[0] + lot.config.wall_thickness_m, "EV region clear of the west wall");
        assert!(ev.max[0] < 0.5 * lot.config.row_length_m(), "EV region at the west end");
        assert!(ov.min[0] > lot.config.row_length_m(), "OV region must be east of the rows");
        assert!(((ev.max[0] - ev.min[0]) - 12.0).abs() < 1e-12);
        assert!(((ov.max[1] - ov.min[1]) - 2.5).abs() < 1e-12);
    }

    #[test]
    fn bad_config_is_rejected() {
        let c = LotConfig { slot_width_m: -1.0, ..LotConfig::default() };
        let err = Lot::new(c).expect_err("negative width");
        assert!(err.to_string().contains("slot_width_m"), "{err}");
    }
}
