//! `verify`: placement of the robot against the drawing (`[tolerance]`), and
//! the scan against the drawing at an estimate.

mod as_built;
mod placement;
mod scan_check;

pub use as_built::{AsBuiltMap, AsBuiltWall};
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
    /// How far a wall may stand off its drawn line, millimetres (1σ): the
    /// prior of each wall's offset, estimated with the pose. 0 takes the
    /// drawing as exact (walls matched where they are drawn).
    pub wall_mm: f64,
    /// How far a wall may be turned off its drawn line, degrees (1σ).
    pub wall_deg: f64,
    /// How far a fixed structure (survey control) may stand off the drawing,
    /// millimetres (1σ).
    pub fixed_mm: f64,
    /// A wall further off than this is a gross error: left out at once, millimetres.
    pub gross_wall_mm: f64,
    /// ... or turned by more than this, degrees.
    pub gross_wall_deg: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance {
            position_mm: 10.0,
            heading_deg: 0.5,
            reflector_mm: 50.0,
            wall_mm: 10.0,
            wall_deg: 0.1,
            fixed_mm: 2.0,
            gross_wall_mm: 50.0,
            gross_wall_deg: 2.0,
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
            (self.wall_deg, "wall_deg"),
            (self.fixed_mm, "fixed_mm"),
            (self.gross_wall_mm, "gross_wall_mm"),
            (self.gross_wall_deg, "gross_wall_deg"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "[tolerance] {k} must be a positive number, got {v}"
                ));
            }
        }
        if !(self.wall_mm.is_finite() && self.wall_mm >= 0.0) {
            return Err(format!(
                "[tolerance] wall_mm must be 0 (walls exactly as drawn) or a positive number, got {}",
                self.wall_mm
            ));
        }
        Ok(())
    }

    /// The drawing's references as uncertain (`wall_mm` > 0), in metres and
    /// radians; `None` when the walls are taken exactly as drawn.
    pub fn reference_sigmas(&self) -> Option<crate::localize::walls::joint::ReferenceSigmas> {
        (self.wall_mm > 0.0).then(|| crate::localize::walls::joint::ReferenceSigmas {
            wall_m: self.wall_mm / 1000.0,
            wall_rad: self.wall_deg.to_radians(),
            fixed_m: self.fixed_mm / 1000.0,
        })
    }
}
