//! plansight's fusion of the reflector fix and the wall match, with its
//! integrity check: information fusion gated by chi-square. When the sources
//! disagree, the culprit is looked for — each reflector left out in turn,
//! then the walls re-matched from the reflector fix, then a wall off-plan at
//! the fix — and if one exclusion makes them agree it is excluded (the result
//! carries a concern: DEGRADED); otherwise there is no pose (LOST).

use super::arti_ref::{ReflectorStage, fix_estimate};
use super::fusion::{Fusion, PoseEstimate, fuse_information, pose_difference};
use super::icp::WallModel;
use super::status::Excluded;
use super::walls::{WallFitParams, fit_walls_robust, points_away_from, wall_deviations};
use super::{FixStatus, WeakReason, locate_with_reflectors};
use crate::geom::{Point, wrap_angle};
use crate::lidar::LidarModel;
use crate::plan::Reflector;
use crate::sequence::Scene;

/// The reflector–wall consistency gate: chi-square, 3 dof, 99.99 %. Reflector
/// fixes from few beams have heavier tails than Gaussian (1–2 % of fault-free
/// simulated fixes exceed the 99.9 % quantile on the demo floor), so the
/// stricter quantile keeps false exclusions rare; real faults (a reflector
/// moved by centimetres) give d² in the hundreds.
const INTEGRITY_GATE: f64 = 21.108;

/// Off-plan walls left out at most when a reflector fix singles them out.
const MAX_OFF_PLAN_AT_FIX: usize = 3;

/// The fused estimate and what the integrity check left out.
#[derive(Clone, Debug, Default)]
pub struct Integrity {
    /// The fused estimate, if the sources agree (after at most one exclusion).
    pub estimate: Option<PoseEstimate>,
    /// Why the estimate is weaker than it should be, or why there is none.
    pub concerns: Vec<String>,
    /// The reflector fix is in the estimate.
    pub use_reflectors: bool,
    /// The wall match is in the estimate.
    pub use_walls: bool,
    /// Reflectors left out by the check.
    pub reflectors_excluded: Vec<Excluded>,
    /// Walls left out by the check.
    pub walls_excluded: Vec<Excluded>,
}

/// What the integrity check may re-run when the sources disagree.
#[derive(Clone, Copy)]
pub struct Evidence<'a> {
    /// The scan's reflector stage.
    pub reflectors: &'a ReflectorStage,
    /// The localization scene.
    pub scene: &'a Scene,
    /// The drawing's model of the scene around the station.
    pub model: &'a WallModel,
    /// The scan's wall points (robot frame).
    pub wall_points: &'a [Point],
    /// The sensor.
    pub lidar: &'a LidarModel,
    /// The wall fit's settings.
    pub params: &'a WallFitParams,
}

/// Fuses the reflector estimate `refl` and the wall estimate `walls` (with
/// the number of directions the walls leave unconstrained) in information
/// form, with the fault search of the module text.
pub fn fuse_with_integrity(
    refl: Option<&PoseEstimate>,
    walls: Option<(&PoseEstimate, usize)>,
    ev: &Evidence,
) -> Integrity {
    let mut out = Integrity::default();
    match (refl, walls) {
        (None, None) => {
            out.concerns
                .push("neither the reflectors nor the walls gave a usable pose".into());
        }
        (Some(r), None) => {
            out.use_reflectors = true;
            if two_reflectors(ev.reflectors) {
                out.concerns.push(
                    "only two reflectors and no wall match: the fix cannot be cross-checked".into(),
                );
            }
            out.estimate = Some(r.clone());
        }
        (None, Some((w, unconstrained))) => {
            out.use_walls = true;
            if unconstrained > 0 {
                out.concerns.push(
                    "the walls in view leave a direction unconstrained and no reflector fixes it"
                        .into(),
                );
            }
            out.estimate = Some(w.clone());
        }
        (Some(r), Some((w, _))) => match fuse_information(r, w, INTEGRITY_GATE) {
            Fusion::Consistent { estimate, .. } => {
                out.use_reflectors = true;
                out.use_walls = true;
                out.estimate = Some(estimate);
            }
            Fusion::Inconsistent { d2 } => {
                out = leave_one_reflector_out(w, ev)
                    .or_else(|| rematch_walls_from_fix(ev))
                    .or_else(|| off_plan_at_fix(ev))
                    .unwrap_or_else(|| disagreement(d2, w, ev));
            }
        },
    }
    out
}

fn two_reflectors(stage: &ReflectorStage) -> bool {
    matches!(stage.fix.status, FixStatus::Weak(WeakReason::TwoReflectors))
}

/// 1. Leave each used reflector out in turn: does the rest agree with the walls?
fn leave_one_reflector_out(walls: &PoseEstimate, ev: &Evidence) -> Option<Integrity> {
    let fix = &ev.reflectors.fix;
    let map_without = |id: &str| -> Vec<Reflector> {
        (ev.scene.reflectors.iter())
            .filter(|r| r.id != id)
            .cloned()
            .collect()
    };
    for id in &fix.used {
        let f = locate_with_reflectors(
            &ev.reflectors.detections,
            &map_without(id),
            Some(&walls.pose),
            &ev.reflectors.params(),
        );
        if let Some(r) = fix_estimate(&f)
            && f.used.len() >= 2
            && let Fusion::Consistent { estimate, .. } = fuse_information(&r, walls, INTEGRITY_GATE)
        {
            return Some(Integrity {
                estimate: Some(estimate),
                concerns: vec![format!(
                    "reflector {id} excluded: inconsistent with the walls"
                )],
                use_reflectors: true,
                use_walls: true,
                reflectors_excluded: vec![Excluded {
                    id: id.clone(),
                    reason: "inconsistent with the walls and the other reflectors: moved or surveyed wrong?"
                        .into(),
                }],
                walls_excluded: Vec::new(),
            });
        }
    }
    None
}

/// 2. The reflector fix as a prior for the walls: does a wall pull the match?
fn rematch_walls_from_fix(ev: &Evidence) -> Option<Integrity> {
    let fix = &ev.reflectors.fix;
    let rp = fix.pose?;
    let (res, excluded) =
        fit_walls_robust(ev.scene, None, ev.wall_points, &rp, ev.lidar, ev.params);
    let (reg, _) = res.ok()?;
    if excluded.is_empty() {
        return None;
    }
    let w2 = PoseEstimate {
        pose: reg.pose,
        covariance: reg.covariance,
    };
    let r = fix_estimate(fix)?;
    let Fusion::Consistent { estimate, .. } = fuse_information(&r, &w2, INTEGRITY_GATE) else {
        return None;
    };
    Some(Integrity {
        estimate: Some(estimate),
        concerns: (excluded.iter())
            .map(|e| format!("wall {} excluded: {}", e.id, e.reason))
            .collect(),
        use_reflectors: true,
        use_walls: true,
        reflectors_excluded: Vec::new(),
        walls_excluded: excluded,
    })
}

/// 3. A wall off-plan that is the only one the matcher sees cannot be singled
///    out by comparing walls (step 2 needs two); at a reflector fix its own
///    points show how far off it stands. Three or more consistent reflectors
///    vouch for the fix; two have one redundancy only (their distance), so a
///    reflector moved around the other could look like the wall: the result
///    then says so (DEGRADED either way, never a PASS).
fn off_plan_at_fix(ev: &Evidence) -> Option<Integrity> {
    let fix = &ev.reflectors.fix;
    if !matches!(
        fix.status,
        FixStatus::Ok | FixStatus::Weak(WeakReason::TwoReflectors)
    ) {
        return None;
    }
    let (rp, r) = (fix.pose?, fix_estimate(fix)?);
    let mut off = wall_deviations(ev.model, ev.wall_points, &rp, ev.params.wall_outlier_m);
    off.retain(|d| d.flagged);
    off.sort_by(|a, b| b.offset_m.abs().total_cmp(&a.offset_m.abs()));
    off.truncate(MAX_OFF_PLAN_AT_FIX);
    if off.is_empty() {
        return None;
    }
    let mut rest = ev.scene.clone();
    rest.walls.retain(|w| !off.iter().any(|d| d.wall == w.id));
    // The off-plan walls' own points go with them: offered to the walls
    // left, they would match those walls' ends and pull the pose.
    let off_ids: Vec<&str> = off.iter().map(|d| d.wall.as_str()).collect();
    let points_left = points_away_from(ev.model, ev.wall_points, &rp, &off_ids);
    let walls_left = fit_walls_robust(&rest, None, &points_left, &rp, ev.lidar, ev.params)
        .0
        .ok()
        .map(|(reg, _)| PoseEstimate {
            pose: reg.pose,
            covariance: reg.covariance,
        });
    let estimate = match &walls_left {
        Some(w2) => match fuse_information(&r, w2, INTEGRITY_GATE) {
            Fusion::Consistent { estimate, .. } => estimate,
            Fusion::Inconsistent { .. } => return None,
        },
        None => r, // no other wall: the reflectors alone
    };
    let caveat = if two_reflectors(ev.reflectors) {
        " (the fix rests on two reflectors: a moved reflector would look the same)"
    } else {
        ""
    };
    let mut out = Integrity {
        estimate: Some(estimate),
        use_reflectors: true,
        use_walls: walls_left.is_some(),
        ..Integrity::default()
    };
    for d in &off {
        let reason = format!(
            "at the reflector fix its {} scan points sit {:.1} mm off the drawing on average: built off-plan?{caveat}",
            d.points,
            d.offset_m * 1000.0,
        );
        out.concerns
            .push(format!("wall {} excluded: {reason}", d.wall));
        out.walls_excluded.push(Excluded {
            id: d.wall.clone(),
            reason,
        });
    }
    Some(out)
}

/// No single reflector or wall explains the disagreement: no pose.
fn disagreement(d2: f64, walls: &PoseEstimate, ev: &Evidence) -> Integrity {
    let diff = ev
        .reflectors
        .fix
        .pose
        .map(|p| pose_difference(&p, &walls.pose));
    let concern = match diff {
        Some(d) => format!(
            "reflectors and walls disagree by {:.1} mm and {:.2}° (d² = {d2:.0}) and no single reflector or wall explains it",
            d.x.hypot(d.y) * 1000.0,
            wrap_angle(d.z).to_degrees()
        ),
        None => format!("reflectors and walls disagree (d² = {d2:.0})"),
    };
    Integrity {
        concerns: vec![concern],
        ..Integrity::default()
    }
}
