//! `verify`: placement of the robot against the drawing (`[tolerance]`), and
//! the scan against the drawing at an estimate.

mod placement;
mod scan_check;

pub use placement::{Correction, Placement, Verdict, verify_placement};
pub use scan_check::{ScanCheck, check_scan, check_scan_with};

use serde::{Deserialize, Serialize};

/// Placement tolerance: how far the robot may stand from its planned pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Tolerance {
    /// Allowed position error, millimetres.
    pub position_mm: f64,
    /// Allowed heading error, degrees.
    pub heading_deg: f64,
    /// How far a reflector may be mounted from its drawn spot, millimetres
    /// (1σ): the weight of the drawn positions in `map-reflectors`.
    pub reflector_mm: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance {
            position_mm: 10.0,
            heading_deg: 0.5,
            reflector_mm: 50.0,
        }
    }
}

impl Tolerance {
    /// Checks the values; the message names the offending key.
    pub fn validate(&self) -> Result<(), String> {
        for (v, k) in [
            (self.position_mm, "position_mm"),
            (self.heading_deg, "heading_deg"),
            (self.reflector_mm, "reflector_mm"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "[tolerance] {k} must be a positive number, got {v}"
                ));
            }
        }
        Ok(())
    }
}
