//! Placement verification: does the robot stand where the drawing says?

use super::Tolerance;
use crate::geom::{Pose, wrap_angle};
use crate::localize::fusion::PoseEstimate;
use serde::{Deserialize, Serialize};

/// The verdict at one station.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Verdict {
    /// Within tolerance, and the estimate is certain enough to say so.
    Pass,
    /// Outside tolerance, with confidence: apply the correction.
    Fail,
    /// A pose, but one source was excluded, a direction is weak, or the
    /// uncertainty is too large to verify the tolerance: see the reasons.
    Degraded,
    /// No trustworthy pose. Never a pass.
    Lost,
}

impl Verdict {
    /// The upper-case name used in tables and logs.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Pass => "PASS",
            Verdict::Fail => "FAIL",
            Verdict::Degraded => "DEGRADED",
            Verdict::Lost => "LOST",
        }
    }
}

/// The move that brings the robot from where it is onto its planned pose,
/// in the robot's own frame (x forward, y left), so a drive controller can apply it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Correction {
    /// Forward, metres.
    pub dx: f64,
    /// Left, metres.
    pub dy: f64,
    /// Turn, radians (counter-clockwise positive).
    pub dtheta: f64,
    /// Length of the move, metres.
    pub distance: f64,
}

/// The placement check at one station.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Placement {
    /// The verdict.
    pub verdict: Verdict,
    /// Estimate minus plan in the drawing frame: (dx, dy) metres, dθ radians.
    pub error_to_plan: Option<[f64; 3]>,
    /// Position error, metres.
    pub position_error: Option<f64>,
    /// The correction to apply (robot frame).
    pub correction: Option<Correction>,
    /// 1σ of the estimate: largest position axis (metres) and heading (radians).
    pub sigma: Option<[f64; 2]>,
    /// Why the verdict is what it is, one sentence each.
    pub reasons: Vec<String>,
}

/// An error to the plan beyond this is no placement error (metres, radians).
const FAR_OFF_M: f64 = 1.0;
const FAR_OFF_RAD: f64 = 0.5;

/// Verifies an estimate against the planned pose. `concerns` are the
/// localization's own warnings (a source excluded, a weak direction): any of
/// them turns a would-be PASS or FAIL into DEGRADED. No estimate means LOST.
pub fn verify_placement(
    planned: &Pose,
    estimate: Option<&PoseEstimate>,
    concerns: &[String],
    tol: &Tolerance,
) -> Placement {
    let Some(est) = estimate else {
        let mut reasons = concerns.to_vec();
        if reasons.is_empty() {
            reasons.push("no localization source gave a pose".into());
        }
        return Placement {
            verdict: Verdict::Lost,
            error_to_plan: None,
            position_error: None,
            correction: None,
            sigma: None,
            reasons,
        };
    };
    let e = [
        est.pose.translation.x - planned.translation.x,
        est.pose.translation.y - planned.translation.y,
        wrap_angle(est.pose.rotation.angle() - planned.rotation.angle()),
    ];
    let dist = e[0].hypot(e[1]);
    // robot_from_planned: where the plan lies as seen from the robot.
    let to_plan = est.pose.inverse() * planned;
    let correction = Correction {
        dx: to_plan.translation.x,
        dy: to_plan.translation.y,
        dtheta: wrap_angle(to_plan.rotation.angle()),
        distance: to_plan.translation.vector.norm(),
    };
    let pos_cov = est.covariance.fixed_view::<2, 2>(0, 0).into_owned();
    let sigma_pos = pos_cov.symmetric_eigen().eigenvalues.max().max(0.0).sqrt();
    let sigma_th = est.covariance[(2, 2)].max(0.0).sqrt();
    let (tol_pos, tol_th) = (tol.position_mm / 1000.0, tol.heading_deg.to_radians());

    let mut reasons = concerns.to_vec();
    let within = dist <= tol_pos && e[2].abs() <= tol_th;
    let certain = 3.0 * sigma_pos <= tol_pos && 3.0 * sigma_th <= tol_th;
    // Outside the tolerance even 3σ toward the plan: a FAIL needs no more certainty.
    let surely_outside = dist - 3.0 * sigma_pos > tol_pos || e[2].abs() - 3.0 * sigma_th > tol_th;
    let finite = e.iter().all(|v| v.is_finite()) && sigma_pos.is_finite() && sigma_th.is_finite();
    let verdict = if !finite {
        reasons.push("the estimate is not finite".into());
        Verdict::Lost
    } else if !concerns.is_empty() {
        Verdict::Degraded
    } else if !within && !certain && !surely_outside {
        reasons.push(format!(
            "{:.1} mm and {:.3}° from the plan by the estimate, but its uncertainty (3σ = {:.1} mm, {:.3}°) is too large to be sure it is outside the tolerance ({} mm, {}°): the correction is given",
            dist * 1000.0,
            e[2].to_degrees(),
            3000.0 * sigma_pos,
            3.0 * sigma_th.to_degrees(),
            tol.position_mm,
            tol.heading_deg,
        ));
        Verdict::Degraded
    } else if !within {
        reasons.push(format!(
            "{:.1} mm and {:.3}° from the plan (tolerance {} mm, {}°){}",
            dist * 1000.0,
            e[2].to_degrees(),
            tol.position_mm,
            tol.heading_deg,
            // No drive places a robot metres or tens of degrees off: the
            // correction is right for this scan, but the scan may be the problem.
            if dist > FAR_OFF_M || e[2].abs() > FAR_OFF_RAD {
                ": far more than a placement error; is the robot at the right station, and is this the task's own scan?"
            } else {
                ""
            }
        ));
        Verdict::Fail
    } else if !certain {
        reasons.push(format!(
            "within tolerance, but the uncertainty (3σ = {:.1} mm, {:.3}°) is too large to verify it",
            3000.0 * sigma_pos,
            3.0 * sigma_th.to_degrees()
        ));
        Verdict::Degraded
    } else {
        Verdict::Pass
    };
    Placement {
        verdict,
        error_to_plan: finite.then_some(e),
        position_error: finite.then_some(dist),
        correction: finite.then_some(correction),
        sigma: finite.then_some([sigma_pos, sigma_th]),
        reasons,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::pose;
    use approx::assert_relative_eq;
    use nalgebra::{Matrix3, Vector3};

    fn est(x: f64, y: f64, th: f64, s: f64) -> PoseEstimate {
        PoseEstimate {
            pose: pose(x, y, th),
            covariance: Matrix3::from_diagonal(&Vector3::new(s * s, s * s, 1e-8)),
        }
    }

    #[test]
    fn within_tolerance_and_certain_passes() {
        let p = verify_placement(
            &pose(1.0, 1.0, 0.0),
            Some(&est(1.003, 1.004, 0.001, 0.001)),
            &[],
            &Tolerance::default(),
        );
        assert_eq!(p.verdict, Verdict::Pass);
        assert_relative_eq!(p.position_error.unwrap(), 0.005, epsilon = 1e-12);
    }

    #[test]
    fn outside_tolerance_fails_with_a_correction_in_the_robot_frame() {
        // The robot faces +y and stands 20 mm short of the plan along its heading.
        let planned = pose(2.0, 3.0, std::f64::consts::FRAC_PI_2);
        let p = verify_placement(
            &planned,
            Some(&est(2.0, 2.98, std::f64::consts::FRAC_PI_2, 0.001)),
            &[],
            &Tolerance::default(),
        );
        assert_eq!(p.verdict, Verdict::Fail);
        let c = p.correction.unwrap();
        assert_relative_eq!(c.dx, 0.02, epsilon = 1e-12);
        assert_relative_eq!(c.dy, 0.0, epsilon = 1e-12);
        assert_relative_eq!(c.distance, 0.02, epsilon = 1e-12);
    }

    #[test]
    fn uncertain_estimates_outside_tolerance_are_degraded_unless_surely_outside() {
        // 12 mm off with σ = 5 mm: could be within the 10 mm.
        let p = verify_placement(
            &pose(1.0, 1.0, 0.0),
            Some(&est(1.012, 1.0, 0.0, 0.005)),
            &[],
            &Tolerance::default(),
        );
        assert_eq!(p.verdict, Verdict::Degraded, "{:?}", p.reasons);
        assert!(p.correction.is_some());
        // 40 mm off with σ = 5 mm: outside even at 3σ.
        let p = verify_placement(
            &pose(1.0, 1.0, 0.0),
            Some(&est(1.04, 1.0, 0.0, 0.005)),
            &[],
            &Tolerance::default(),
        );
        assert_eq!(p.verdict, Verdict::Fail);
    }

    #[test]
    fn uncertain_estimates_never_pass() {
        let p = verify_placement(
            &pose(1.0, 1.0, 0.0),
            Some(&est(1.0, 1.0, 0.0, 0.01)),
            &[],
            &Tolerance::default(),
        );
        assert_eq!(p.verdict, Verdict::Degraded);
        assert!(p.reasons[0].contains("uncertainty"));
    }

    #[test]
    fn concerns_degrade_and_no_estimate_is_lost() {
        let c = vec!["reflector R2 excluded: inconsistent with the walls".to_string()];
        let p = verify_placement(
            &pose(1.0, 1.0, 0.0),
            Some(&est(1.0, 1.0, 0.0, 0.001)),
            &c,
            &Tolerance::default(),
        );
        assert_eq!(p.verdict, Verdict::Degraded);
        let p = verify_placement(&pose(1.0, 1.0, 0.0), None, &[], &Tolerance::default());
        assert_eq!(p.verdict, Verdict::Lost);
        assert!(!p.reasons.is_empty());
        let p = verify_placement(
            &pose(1.0, 1.0, 0.0),
            Some(&est(f64::NAN, 1.0, 0.0, 0.001)),
            &[],
            &Tolerance::default(),
        );
        assert_eq!(p.verdict, Verdict::Lost);
    }
}
