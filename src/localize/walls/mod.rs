//! The wall stage of a scan: plansight's model-aided Gb-ICP (`gb-model`),
//! point-to-line against the drawing's standing walls, robust to walls built
//! off-plan; and how far each wall's scanned faces sit from the drawing.

mod as_built;
pub mod joint;
pub mod map;

pub use as_built::{WallDeviation, wall_deviations};

use super::fusion::PoseEstimate;
use super::icp::{
    IcpError, ModelOwner, OwnerResidual, PointToLineParams, Registration, WallModel,
    register_points_to_lines,
};
use super::status::{Excluded, MethodStatus};
use crate::geom::{Aabb, Point, Pose};
use crate::lidar::LidarModel;
use crate::sequence::Scene;
use std::borrow::Cow;

/// The gate of gb-model's lookup grid, metres: as far as a scan point may
/// start from its face.
pub const GB_MODEL_GATE_M: f64 = 0.3;

/// How far off its station a robot may stand and still be matched, metres:
/// the station's model covers the lidar's range around the station plus this.
const OFF_STATION_M: f64 = 2.0;

/// The box a lidar at `station` can see into (its range, plus the margin
/// the robot may stand off the station).
pub fn lidar_reach(station: &Pose, lidar: &LidarModel) -> Aabb {
    let c = Point::from(station.translation.vector);
    let r = lidar.max_range_m + OFF_STATION_M;
    let mut b = Aabb::empty();
    b.extend(&Point::new(c.x - r, c.y - r));
    b.extend(&Point::new(c.x + r, c.y + r));
    b
}

/// Settings of the robust wall fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallFitParams {
    /// Match fixed structures too (they are in the drawing).
    pub use_fixed: bool,
    /// A wall whose matched points sit further than this off the drawing, on
    /// average, is treated as built off-plan and left out, metres.
    pub wall_outlier_m: f64,
}

/// Why the walls gave no registration.
#[derive(Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WallFitError {
    /// Nothing of the drawing stands to match.
    #[error("no standing wall or fixed structure to match")]
    NoWalls,
    /// The registration itself failed.
    #[error(transparent)]
    Registration(IcpError),
}

/// A gb-model registration judged: the pose it may give the fusion, and the
/// status gb-model reports.
#[derive(Clone, Debug)]
pub struct WallEstimate {
    /// The pose, when the registration converged with small residuals.
    pub estimate: Option<PoseEstimate>,
    /// Directions the walls leave unconstrained.
    pub unconstrained: usize,
    /// `ok`, `weak` (a direction unconstrained) or `failed`.
    pub status: MethodStatus,
}

impl WallEstimate {
    /// Judges a registration: it gives a pose when it converged with an RMS
    /// residual under 4σ of the range noise + 5 mm.
    pub fn judge(fit: Result<&Registration, &WallFitError>, lidar: &LidarModel) -> WallEstimate {
        let reg = match fit {
            Ok(r) => r,
            Err(e) => {
                return WallEstimate {
                    estimate: None,
                    unconstrained: 0,
                    status: MethodStatus::Failed(e.to_string()),
                };
            }
        };
        let good = reg.converged && reg.rms_residual < 4.0 * lidar.range_sigma_m.max(1e-3) + 0.005;
        let unconstrained = reg.degenerate.len();
        if !good {
            let why = if reg.converged {
                "residuals too large"
            } else {
                "did not converge"
            };
            return WallEstimate {
                estimate: None,
                unconstrained,
                status: MethodStatus::Failed(format!(
                    "{why} (RMS residual {:.1} mm)",
                    reg.rms_residual * 1000.0
                )),
            };
        }
        WallEstimate {
            estimate: Some(PoseEstimate {
                pose: reg.pose,
                covariance: reg.covariance,
            }),
            unconstrained,
            status: if unconstrained > 0 {
                MethodStatus::Weak(format!(
                    "{unconstrained} direction(s) not constrained by the walls"
                ))
            } else {
                MethodStatus::OK
            },
        }
    }
}

impl WallEstimate {
    /// The pose and covariance of the joint fit with the walls' offsets in
    /// place of gb-model's (which takes the drawing as exact); the status
    /// stays gb-model's judgement of the registration.
    pub fn rest_on(&mut self, joint: &joint::JointFit) {
        let Some(e) = &mut self.estimate else { return };
        e.pose = joint.pose;
        e.covariance = joint.covariance;
        self.unconstrained = joint.degenerate.len();
        self.status = if self.unconstrained > 0 {
            MethodStatus::Weak(format!(
                "{} direction(s) not constrained by the walls",
                self.unconstrained
            ))
        } else {
            MethodStatus::OK
        };
    }
}

/// The ids of the walls (not fixed structures) a registration matched.
pub fn walls_matched(reg: &Registration, model: &WallModel) -> Vec<String> {
    reg.per_owner
        .iter()
        .filter(|o| matches!(model.owner(o.owner), ModelOwner::Wall(..)))
        .map(|o| model.owner(o.owner).id().to_string())
        .collect()
}

/// The points that, seen from `pose`, are not near any face of the walls `ids`
/// (within 0.1 m: a wall 30 mm off plus the noise), in scan order.
pub fn points_away_from(
    model: &WallModel,
    points: &[Point],
    pose: &Pose,
    ids: &[&str],
) -> Vec<Point> {
    const NEAR_M: f64 = 0.1;
    let grid = model.grid();
    points
        .iter()
        .copied()
        .filter(|p| {
            !grid.nearest(&(pose * p)).is_some_and(|(k, d)| {
                d <= NEAR_M && ids.contains(&model.owner(grid.segments()[k].owner).id())
            })
        })
        .collect()
}

/// A wall registration and the model it ran on (borrowed when it is the
/// caller's model of the whole scene).
pub type ModelFit<'m> = (Registration, Cow<'m, WallModel>);

/// A wall suspected of standing off the drawing: id, its points, their mean
/// residual (metres).
type Suspect = (String, usize, f64);

/// Walls left out at most by one robust fit.
const MAX_EXCLUDED: usize = 3;
/// Walls tried by leaving them out, besides the suspects (each costs a model
/// build and a registration, only at stations where some wall is off).
const MAX_CANDIDATES: usize = 8;
/// Points a wall needs to be suspected, or tried as a candidate.
const MIN_SUSPECT_POINTS: usize = 10;

/// Registers to the walls, leaving out walls whose points sit consistently off
/// the drawing (built off-plan), up to three of them.
///
/// Which wall is off is decided by leaving each suspect out in turn (a suspect:
/// a wall with at least 10 points whose mean residual exceeds
/// `wall_outlier_m`): the registration pulled by an off-plan wall spreads the
/// misfit over the correct walls too, so the wall with the largest mean is
/// not necessarily the culprit. The exclusion after which every remaining
/// wall fits is taken; when several single exclusions each make the rest fit
/// (e.g. two walls that alone fix the same direction), the walls cannot be
/// told apart and all of those suspects are left out, so the direction must
/// come from the reflectors or the result is weak.
///
/// `base`, when given, is the model of all of `scene` (built by the caller
/// with `params.use_fixed` and [`GB_MODEL_GATE_M`]); it saves the first build.
pub fn fit_walls_robust<'m>(
    scene: &Scene,
    base: Option<&'m WallModel>,
    points: &[Point],
    prior: &Pose,
    lidar: &LidarModel,
    params: &WallFitParams,
) -> (Result<ModelFit<'m>, WallFitError>, Vec<Excluded>) {
    let fit = RobustFit {
        scene,
        base,
        points,
        prior,
        params,
        p2l: PointToLineParams {
            sigma_m: lidar.range_sigma_m.max(1e-4),
            initial_gate_m: GB_MODEL_GATE_M,
            ..Default::default()
        },
    };
    let mut excluded: Vec<Excluded> = Vec::new();
    let mut ids: Vec<String> = Vec::new();
    let mut current = match fit.register(&ids) {
        Ok(r) => r,
        Err(e) => return (Err(e), excluded),
    };
    loop {
        let found = fit.suspects(&current);
        if found.is_empty() || excluded.len() >= MAX_EXCLUDED || current.0.per_owner.len() <= 1 {
            return (Ok(current), excluded);
        }
        // Leave each candidate out; keep the exclusions after which nothing is
        // suspect, else the one that leaves the smallest misfit.
        let mut clean: Vec<(Suspect, ModelFit)> = Vec::new();
        let mut fallback: Option<(Suspect, ModelFit, f64)> = None;
        for s in fit.candidates(found, &current) {
            let mut trial = ids.clone();
            trial.push(s.0.clone());
            let Ok(r) = fit.register(&trial) else {
                continue;
            };
            match fit.suspects(&r).first() {
                None => clean.push((s, r)),
                Some(worst) => {
                    let worst = worst.2.abs();
                    if fallback.as_ref().is_none_or(|f| worst < f.2) {
                        fallback = Some((s, r, worst));
                    }
                }
            }
        }
        let one = match clean.len() {
            // No single exclusion explains it: drop the one that helps most and look again.
            0 => fallback.map(|(s, r, _)| (s, r)),
            1 => clean.pop(),
            _ => {
                for (s, _) in &clean {
                    excluded.push(off_plan(s, true));
                    ids.push(s.0.clone());
                }
                return (fit.register(&ids), excluded);
            }
        };
        let Some((s, r)) = one else {
            return (Ok(current), excluded);
        };
        excluded.push(off_plan(&s, false));
        ids.push(s.0);
        current = r;
    }
}

/// What one robust fit registers with.
struct RobustFit<'a, 'm> {
    scene: &'a Scene,
    base: Option<&'m WallModel>,
    points: &'a [Point],
    prior: &'a Pose,
    params: &'a WallFitParams,
    p2l: PointToLineParams,
}

impl<'m> RobustFit<'_, 'm> {
    /// Registers to the scene's walls less `excluded`.
    fn register(&self, excluded: &[String]) -> Result<ModelFit<'m>, WallFitError> {
        let model = match self.base {
            Some(m) if excluded.is_empty() => Cow::Borrowed(m),
            _ => Cow::Owned(WallModel::new(
                self.scene,
                self.params.use_fixed,
                excluded,
                GB_MODEL_GATE_M,
            )),
        };
        if model.is_empty() {
            return Err(WallFitError::NoWalls);
        }
        register_points_to_lines(self.points, model.grid(), self.prior, &self.p2l)
            .map(|r| (r, model))
            .map_err(WallFitError::Registration)
    }

    /// Walls with enough points sitting off the drawing, worst first.
    fn suspects(&self, (reg, model): &ModelFit) -> Vec<Suspect> {
        let mut v: Vec<Suspect> = reg
            .per_owner
            .iter()
            .filter(|o| {
                o.points >= MIN_SUSPECT_POINTS
                    && o.mean.abs() > self.params.wall_outlier_m
                    && matches!(model.owner(o.owner), ModelOwner::Wall(..))
            })
            .map(|o| (model.owner(o.owner).id().to_string(), o.points, o.mean))
            .collect();
        v.sort_by(|a, b| b.2.abs().total_cmp(&a.2.abs()));
        v
    }

    /// The walls to try leaving out: the suspects and the walls with the most
    /// points (an off-plan wall that pulled the pose onto itself can fit well
    /// while the correct walls look off).
    fn candidates(&self, mut candidates: Vec<Suspect>, (reg, model): &ModelFit) -> Vec<Suspect> {
        let mut by_points: Vec<&OwnerResidual> = reg
            .per_owner
            .iter()
            .filter(|o| {
                o.points >= MIN_SUSPECT_POINTS
                    && matches!(model.owner(o.owner), ModelOwner::Wall(..))
            })
            .collect();
        by_points.sort_by_key(|o| std::cmp::Reverse(o.points));
        for o in by_points.into_iter().take(MAX_CANDIDATES) {
            let id = model.owner(o.owner).id();
            if !candidates.iter().any(|c| c.0 == id) {
                candidates.push((id.to_string(), o.points, o.mean));
            }
        }
        candidates
    }
}

/// A wall left out as built off-plan; `ambiguous` when leaving out any one of
/// several walls made the rest fit.
fn off_plan((id, points, mean): &Suspect, ambiguous: bool) -> Excluded {
    Excluded {
        id: id.clone(),
        reason: format!(
            "its {points} scan points sit {:.1} mm off the drawing on average: built off-plan?{}",
            mean * 1000.0,
            if ambiguous {
                " (leaving out any one of several walls makes the rest fit: they cannot be told apart)"
            } else {
                ""
            }
        ),
    }
}
