//! The paper's scan-to-scan family (§3.2.1): All-ICP, All-Kdt-ICP and
//! Gb-Kdt-ICP match this station's points to the previous station's, placed
//! at the previous estimate — and how each reports its result.

use super::icp::{
    NeighbourSearch, PointIcpError, PointRegistration, PointToPointParams,
    register_points_to_points,
};
use super::status::MethodStatus;
use crate::geom::{Point, Pose};

/// Registers `source` (robot frame) to `previous` (the previous station's
/// points, its robot frame) placed at `previous_pose`, from `start`, with
/// the paper's point-to-point ICP tuned to the range noise `sigma_m`.
pub fn match_previous(
    source: &[Point],
    previous: &[Point],
    previous_pose: &Pose,
    start: &Pose,
    search: NeighbourSearch,
    sigma_m: f64,
) -> Result<PointRegistration, PointIcpError> {
    let target: Vec<Point> = previous.iter().map(|p| previous_pose * p).collect();
    register_points_to_points(
        source,
        &target,
        start,
        &PointToPointParams {
            search,
            ..PointToPointParams::for_range_noise(sigma_m)
        },
    )
}

impl PointRegistration {
    /// The match as the paper's methods report it: weak when it did not
    /// converge or leaves a direction unconstrained.
    pub fn status(&self) -> MethodStatus {
        if !self.converged {
            MethodStatus::Weak("did not converge".into())
        } else if self.degenerate > 0 {
            MethodStatus::Weak(format!(
                "{} direction(s) not constrained by the matched points",
                self.degenerate
            ))
        } else {
            MethodStatus::OK
        }
    }
}

/// A result farther than `tolerance_m` from the fused estimate `fused`: it
/// converged and is constrained, yet matched the wrong structure (the other
/// face of a wall, a look-alike room). Reported as it is, it would be a
/// confident wrong pose, so an `ok` becomes weak.
pub fn flag_mismatch(
    status: MethodStatus,
    pose: &Pose,
    fused: &Pose,
    tolerance_m: f64,
) -> MethodStatus {
    let MethodStatus::Ok(note) = status else {
        return status;
    };
    let d =
        (fused.translation.x - pose.translation.x).hypot(fused.translation.y - pose.translation.y);
    if d <= tolerance_m {
        return MethodStatus::Ok(note);
    }
    let note = note.map_or(String::new(), |n| format!("{n}; "));
    MethodStatus::Weak(format!(
        "{note}{:.0} mm from the fused estimate, beyond the {:.0} mm placement tolerance",
        d * 1e3,
        tolerance_m * 1e3
    ))
}
