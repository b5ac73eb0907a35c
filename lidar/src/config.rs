//! Lidar configuration.

use crate::LidarError;
use serde::{Deserialize, Serialize};

/// Largest beam count [`LidarConfig::validate`] accepts (a sanity bound, 0.01 degree).
pub const MAX_BEAMS: usize = 36_000;

/// Geometry of the simulated 2D lidar.
///
/// Beam `i` (0-based) points at angle `i * 2 pi / beams` in the EV frame: 0 is the EV
/// heading, angles grow counter-clockwise. The origin of every beam is the EV box centre.
///
/// Range: 80 m by default, not DESIGN.md's 50 m. The default lot's OV start region lies
/// in the 18 m east aisle extension (`seg_world::LotConfig::aisle_extension_east_m`)
/// past the 48 m rows, so the EV and the OV can start up to ~70 m apart
/// (EV centre at x = -7 m, OV centre at x = 63 m); the EV must see the OV from the
/// start to tell whether it moves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Number of beams `L` over the full circle.
    pub beams: usize,
    /// Largest range; a beam that hits nothing within it reports exactly this value.
    pub range_max_m: f64,
    /// Smallest reported range; nearer hits are reported as this value.
    pub range_min_m: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self { beams: 360, range_max_m: 80.0, range_min_m: 0.0 }
    }
}

impl LidarConfig {
    /// Checks `1 <= beams <= MAX_BEAMS` and `0 <= range_min_m < range_max_m`, all finite.
    pub fn validate(&self) -> Result<(), LidarError> {
        if self.beams == 0 || self.beams > MAX_BEAMS {
            return Err(LidarError::Config(format!("lidar.beams must be in 1..={MAX_BEAMS}, got {}", self.beams)));
        }
        if !(self.range_max_m.is_finite() && self.range_max_m > 0.0) {
            return Err(LidarError::Config(format!(
                "lidar.range_max_m must be finite and > 0, got {}",
                self.range_max_m
            )));
        }
        if !(self.range_min_m.is_finite() && self.range_min_m >= 0.0 && self.range_min_m < self.range_max_m) {
            return Err(LidarError::Config(format!(
                "lidar.range_min_m must be in [0, range_max_m = {}), got {}",
                self.range_max_m, self.range_min_m
            )));
        }
        Ok(())
    }

    /// Angle between neighbouring beams, `2 pi / beams`.
    pub fn angle_increment_rad(&self) -> f64 {
        std::f64::consts::TAU / self.beams as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid() {
        let c = LidarConfig::default();
        c.validate().unwrap();
        assert_eq!(c.beams, 360);
        assert_eq!(c.range_max_m, 80.0);
        assert_eq!(c.range_min_m, 0.0);
    }

    #[test]
    fn bad_values_are_rejected() {
        let bad = [
            LidarConfig { beams: 0, ..LidarConfig::default() },
            LidarConfig { beams: MAX_BEAMS + 1, ..LidarConfig::default() },
            LidarConfig { range_max_m: 0.0, ..LidarConfig::default() },
            LidarConfig { range_max_m: f64::INFINITY, ..LidarConfig::default() },
            LidarConfig { range_min_m: -0.1, ..LidarConfig::default() },
            LidarConfig { range_min_m: 80.0, ..LidarConfig::default() },
            LidarConfig { range_min_m: f64::NAN, ..LidarConfig::default() },
        ];
        for c in bad {
            let e = c.validate().unwrap_err();
            assert!(matches!(e, LidarError::Config(_)), "{c:?}: {e}");
        }
    }

    #[test]
    fn serde_defaults_and_unknown_fields() {
        let c: LidarConfig = serde_json::from_str(r#"{"beams": 720}"#).unwrap();
        assert_eq!(c, LidarConfig { beams: 720, ..LidarConfig::default() });
        let e = serde_json::from_str::<LidarConfig>(r#"{"beam": 720}"#).unwrap_err();
        assert!(e.to_string().contains("unknown field"), "{e}");
        let back: LidarConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }
}
