//! The reflector fix: association (gated by the prior, else global), the
//! Arti-Ref-M pose fit, and ghost rejection by a chi-square consistency check.
//!
//! # Units
//! Metres and radians; poses are `world_from_robot` in the drawing frame.
//!
//! A ghost (a hi-vis vest, a shiny pipe) is a bright cluster that is not at a
//! map reflector. If no reflector lies in its gate it never enters the fit; if
//! one does, the fit makes its residual inconsistent (chi-square above the
//! gate), it is removed and the fit redone — ghosts are dropped, not averaged.

use super::trilaterate::{Observation, PoseFit, multilaterate, refine_pose};
use crate::geom::{Pose, wrap_angle};
use crate::landmarks::{
    Detection, GlobalParams, Match, associate_gated, global_hypotheses, rigid_from_pairs,
};
use crate::plan::Reflector;
use nalgebra::{Matrix2, Matrix3};

/// Parameters of the reflector fix.
#[derive(Clone, Debug, PartialEq)]
pub struct LocalizeParams {
    /// World-frame association gate around each map reflector, metres.
    pub gate_m: f64,
    /// Chi-square (2 dof) above which a detection is inconsistent; 13.8 is the
    /// 99.9 % quantile.
    pub chi2_gate: f64,
    /// Uncertainty of the drawn reflector positions, added to each detection's
    /// covariance, metres; a reflector with its own [`Reflector::sigma_m`]
    /// (surveyed or mapped) adds that instead.
    pub map_sigma_m: f64,
    /// Gauss–Newton iteration cap.
    pub max_iterations: usize,
    /// Global association tuning.
    pub global: GlobalParams,
    /// Covariance added to each detection's centre (by detection index;
    /// missing: none) in the pose fit and its consistency check, for what the
    /// centre fit leaves out (a partly hidden column).
    /// The association gates keep the centre fit's own covariance.
    pub centre_extra: Vec<Matrix2<f64>>,
}

impl Default for LocalizeParams {
    fn default() -> Self {
        LocalizeParams {
            gate_m: 0.3,
            chi2_gate: 13.8,
            map_sigma_m: 0.001,
            max_iterations: 20,
            global: GlobalParams::default(),
            centre_extra: Vec::new(),
        }
    }
}

/// Why a fix is usable but weak.
#[derive(Clone, Debug, PartialEq)]
pub enum WeakReason {
    /// Only two reflectors: the pose is determined but barely checked.
    TwoReflectors,
    /// Global association found other poses that explain as many detections
    /// (a symmetric reflector layout); the one nearest the prior was taken.
    Ambiguous {
        /// Number of equally good alternative poses.
        alternatives: usize,
    },
}

/// Outcome of a reflector fix.
#[derive(Clone, Debug, PartialEq)]
pub enum FixStatus {
    /// Three or more consistent reflectors, one pose.
    Ok,
    /// A pose, with a reason to distrust it.
    Weak(WeakReason),
    /// Fewer than two consistent reflectors: no pose.
    NotEnough,
}

/// The residual of one used reflector.
#[derive(Clone, Debug, PartialEq)]
pub struct ReflectorResidual {
    /// Map reflector id.
    pub id: String,
    /// Index into the detections.
    pub detection: usize,
    /// Distance between the measured and predicted centre, metres.
    pub residual_m: f64,
    /// Mahalanobis residual (chi-square, 2 dof).
    pub chi2: f64,
}

/// Why a detection was not used.
#[derive(Clone, Debug, PartialEq)]
pub enum RejectReason {
    /// No free map reflector within the gate.
    NoReflectorInGate,
    /// Paired, but inconsistent with the others (a ghost or a moved reflector).
    Inconsistent {
        /// Its chi-square when it was removed.
        chi2: f64,
    },
}

/// A detection left out of the fix.
#[derive(Clone, Debug, PartialEq)]
pub struct RejectedDetection {
    /// Index into the detections.
    pub detection: usize,
    /// The map reflector it was paired with (`Inconsistent`), else the nearest
    /// one under the final pose.
    pub nearest_id: Option<String>,
    /// Why.
    pub reason: RejectReason,
}

/// A pose from reflectors (Arti-Ref-M).
#[derive(Clone, Debug, PartialEq)]
pub struct ReflectorFix {
    /// `world_from_robot`; `None` when [`FixStatus::NotEnough`].
    pub pose: Option<Pose>,
    /// Covariance of (x, y, θ), the inverse Gauss–Newton information.
    pub covariance: Option<Matrix3<f64>>,
    /// Ok, weak or not enough.
    pub status: FixStatus,
    /// Per used reflector.
    pub residuals: Vec<ReflectorResidual>,
    /// Ids of the used map reflectors.
    pub used: Vec<String>,
    /// Detections left out, with the reason.
    pub rejected: Vec<RejectedDetection>,
    /// True when the association came from the global search.
    pub global: bool,
}

/// A fit with its inliers and the pairs removed as inconsistent.
struct Solution {
    fit: PoseFit,
    inliers: Vec<Match>,
    outliers: Vec<(Match, f64)>,
}

/// Localizes on the reflectors: gated association around `prior` first; the
/// global search when there is no prior or the gated pairs explain fewer than
/// three (or fewer than half) of ≥ 3 detections. Never panics.
pub fn locate_with_reflectors(
    detections: &[Detection],
    map: &[Reflector],
    prior: Option<&Pose>,
    params: &LocalizeParams,
) -> ReflectorFix {
    let nd = detections.len();
    let gated = prior.and_then(|p| {
        solve(
            detections,
            map,
            associate_gated(detections, map, p, params.gate_m),
            params,
        )
    });
    let gated_n = gated.as_ref().map_or(0, |s| s.inliers.len());
    let need_global = nd >= 3 && (prior.is_none() || gated_n < 3 || 2 * gated_n < nd);
    if !need_global {
        if gated.is_none()
            && let Some(p) = prior
            && let Some(s) = pair_solution(detections, map, p, params)
        {
            return finish(detections, map, Some(s), None, true);
        }
        return finish(detections, map, gated, None, false);
    }
    let mut cands = global_candidates(detections, map, params);
    if let Some(g) = gated
        && !cands.iter().any(|c| close(&c.fit.pose, &g.fit.pose))
    {
        cands.push(g);
    }
    // Most inliers, then least total chi-square.
    let key = |s: &Solution| (s.inliers.len(), -s.fit.chi2.iter().sum::<f64>());
    let Some(top) = cands.iter().map(|s| s.inliers.len()).max() else {
        let pairs = prior.and_then(|p| pair_solution(detections, map, p, params));
        return finish(detections, map, pairs, None, true);
    };
    cands.retain(|s| s.inliers.len() == top);
    let pick = match prior {
        Some(p) => nearest_index(&cands, p),
        None => (0..cands.len())
            .max_by(|&a, &b| {
                key(&cands[a])
                    .partial_cmp(&key(&cands[b]))
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .unwrap_or(0),
    };
    let alternatives = cands.len() - 1;
    let best = cands.swap_remove(pick);
    let ambiguity = (alternatives > 0 && top >= 3).then_some(alternatives);
    finish(detections, map, Some(best), ambiguity, true)
}

/// Candidate solutions from the global hypotheses: each hypothesis pose is
/// used to gate all detections, then fitted; duplicates of one pose are merged.
fn global_candidates(
    detections: &[Detection],
    map: &[Reflector],
    params: &LocalizeParams,
) -> Vec<Solution> {
    let hyps = global_hypotheses(detections, map, &params.global);
    // Rank hypotheses by how many detections their pose explains; fit only the
    // best few (a fit is much dearer than a gate).
    let mut scored: Vec<(usize, f64, Vec<Match>)> = hyps
        .iter()
        .map(|h| {
            let m = associate_gated(detections, map, &h.world_from_robot, params.gate_m);
            (m.len(), m.iter().map(|x| x.distance).sum::<f64>(), m)
        })
        .filter(|(n, _, _)| *n >= 3)
        .collect();
    scored.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.total_cmp(&b.1)));
    let mut out: Vec<Solution> = Vec::new();
    for (_, _, m) in scored.into_iter().take(16) {
        if let Some(s) = solve(detections, map, m, params)
            && !out.iter().any(|o| close(&o.fit.pose, &s.fit.pose))
        {
            out.push(s);
        }
    }
    out
}

/// How far from the prior a pose found by [`pair_solution`] may lie: a stop
/// off its mark, not a robot elsewhere (two reflectors cannot tell that).
const PAIR_PRIOR_M: f64 = 1.0;
const PAIR_PRIOR_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// Detections that the gate around the prior could not pair consistently (a
/// heading error moves far reflectors beyond the gate: 1.5° at 11 m is
/// 0.29 m): pose hypotheses from one pair of detections whose distance
/// matches a drawn pair's, in both orders, each then gating all detections
/// and fitted. The most inliers win, if they are at least half of the
/// detections; the prior only breaks ties (and keeps out poses more than
/// [`PAIR_PRIOR_M`] or [`PAIR_PRIOR_RAD`] from it).
fn pair_solution(
    detections: &[Detection],
    map: &[Reflector],
    prior: &Pose,
    params: &LocalizeParams,
) -> Option<Solution> {
    let g = &params.global;
    let plausible = |h: &Pose| {
        (h.translation.vector - prior.translation.vector).norm() <= PAIR_PRIOR_M
            && wrap_angle(h.rotation.angle() - prior.rotation.angle()).abs() <= PAIR_PRIOR_RAD
    };
    let mut cands: Vec<Solution> = Vec::new();
    for (i, di) in detections.iter().enumerate() {
        for dj in &detections[i + 1..] {
            let seen = (di.center - dj.center).norm();
            let sigma =
                (di.covariance.trace() + dj.covariance.trace() + 2.0 * g.map_sigma_m.powi(2))
                    .sqrt();
            let tolerance = g.tolerance_floor_m + g.sigma_factor * sigma;
            for (a, ra) in map.iter().enumerate() {
                for (b, rb) in map.iter().enumerate() {
                    if a == b || ((ra.center - rb.center).norm() - seen).abs() > tolerance {
                        continue;
                    }
                    let Some(h) =
                        rigid_from_pairs(&[(di.center, ra.center), (dj.center, rb.center)])
                    else {
                        continue;
                    };
                    if !plausible(&h) {
                        continue;
                    }
                    let m = associate_gated(detections, map, &h, params.gate_m);
                    if let Some(s) = solve(detections, map, m, params)
                        && !cands.iter().any(|c| close(&c.fit.pose, &s.fit.pose))
                    {
                        cands.push(s);
                    }
                }
            }
        }
    }
    // A pair that explains fewer than half of the bright detections is as
    // likely a coincidence among shiny things (an office bag's 17 detections
    // hold pairs at almost any distance) as the robot's reflectors.
    let top = cands.iter().map(|s| s.inliers.len()).max()?;
    if 2 * top < detections.len() {
        return None;
    }
    cands.retain(|s| s.inliers.len() == top);
    let pick = nearest_index(&cands, prior);
    Some(cands.swap_remove(pick))
}

/// Fits the pose to `pairs`, dropping the worst pair while it is inconsistent
/// and at least three remain. `None` with fewer than two pairs, or two that
/// disagree.
fn solve(
    detections: &[Detection],
    map: &[Reflector],
    mut pairs: Vec<Match>,
    params: &LocalizeParams,
) -> Option<Solution> {
    // The map position's uncertainty enters each centre residual through
    // ∂h/∂c = Rᵀ: Rᵀ(σ²I)R = σ²I for an isotropic σ (a surveyed or mapped
    // reflector's own, else the drawing's default).
    let map_var = |r: &Reflector| r.sigma_m.unwrap_or(params.map_sigma_m).powi(2);
    let mut outliers = Vec::new();
    let mut obs: Vec<Observation> = Vec::with_capacity(pairs.len());
    loop {
        if pairs.len() < 2 {
            return None;
        }
        obs.clear();
        obs.extend(pairs.iter().map(|m| Observation {
            world: map[m.reflector].center,
            robot: detections[m.detection].center,
            covariance: detections[m.detection].covariance
                + Matrix2::identity() * map_var(&map[m.reflector])
                + (params.centre_extra.get(m.detection)).map_or_else(Matrix2::zeros, |c| *c),
        }));
        let init = multilaterate(&obs).or_else(|| {
            let two: Vec<_> = obs.iter().map(|o| (o.robot, o.world)).collect();
            rigid_from_pairs(&two)
        })?;
        let fit = refine_pose(&obs, &init, params.max_iterations)?;
        let (worst, chi2) = fit
            .chi2
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        if chi2 <= params.chi2_gate {
            return Some(Solution {
                fit,
                inliers: pairs,
                outliers,
            });
        }
        if pairs.len() < 3 {
            return None;
        }
        outliers.push((pairs.remove(worst), chi2));
    }
}

/// Builds the public fix from the chosen solution.
fn finish(
    detections: &[Detection],
    map: &[Reflector],
    sol: Option<Solution>,
    ambiguity: Option<usize>,
    global: bool,
) -> ReflectorFix {
    let Some(sol) = sol else {
        return ReflectorFix {
            pose: None,
            covariance: None,
            status: FixStatus::NotEnough,
            residuals: Vec::new(),
            used: Vec::new(),
            rejected: (0..detections.len())
                .map(|d| RejectedDetection {
                    detection: d,
                    nearest_id: None,
                    reason: RejectReason::NoReflectorInGate,
                })
                .collect(),
            global,
        };
    };
    let pose = sol.fit.pose;
    let residuals: Vec<ReflectorResidual> = sol
        .inliers
        .iter()
        .enumerate()
        .map(|(k, m)| ReflectorResidual {
            id: map[m.reflector].id.clone(),
            detection: m.detection,
            residual_m: sol.fit.residual_m[k],
            chi2: sol.fit.chi2[k],
        })
        .collect();
    let mut rejected: Vec<RejectedDetection> = sol
        .outliers
        .iter()
        .map(|(m, chi2)| RejectedDetection {
            detection: m.detection,
            nearest_id: Some(map[m.reflector].id.clone()),
            reason: RejectReason::Inconsistent { chi2: *chi2 },
        })
        .collect();
    for (d, det) in detections.iter().enumerate() {
        let known = sol.inliers.iter().any(|m| m.detection == d)
            || rejected.iter().any(|r| r.detection == d);
        if !known {
            let w = pose * det.center;
            let nearest = map
                .iter()
                .min_by(|a, b| (a.center - w).norm().total_cmp(&(b.center - w).norm()));
            rejected.push(RejectedDetection {
                detection: d,
                nearest_id: nearest.map(|r| r.id.clone()),
                reason: RejectReason::NoReflectorInGate,
            });
        }
    }
    rejected.sort_by_key(|r| r.detection);
    let status = match (sol.inliers.len(), ambiguity) {
        (n, _) if n < 3 => FixStatus::Weak(WeakReason::TwoReflectors),
        (_, Some(alternatives)) => FixStatus::Weak(WeakReason::Ambiguous { alternatives }),
        _ => FixStatus::Ok,
    };
    // Scale by the reduced chi-square when the residuals exceed their model
    // (a poor centre fit from few beams): the covariance must not claim more
    // than the reflectors agree on.
    let dof = 2 * sol.inliers.len() as i64 - 3;
    let scale = if dof > 0 {
        (sol.fit.chi2.iter().sum::<f64>() / dof as f64).max(1.0)
    } else {
        1.0
    };
    ReflectorFix {
        pose: Some(pose),
        covariance: Some(sol.fit.covariance * scale),

        status,
        used: residuals.iter().map(|r| r.id.clone()).collect(),
        residuals,
        rejected,
        global,
    }
}

/// Index of the solution nearest the prior (metres + 1 m per radian).
fn nearest_index(cands: &[Solution], prior: &Pose) -> usize {
    let cost = |s: &Solution| {
        (s.fit.pose.translation.vector - prior.translation.vector).norm()
            + wrap_angle(s.fit.pose.rotation.angle() - prior.rotation.angle()).abs()
    };
    (0..cands.len())
        .min_by(|&a, &b| cost(&cands[a]).total_cmp(&cost(&cands[b])))
        .unwrap_or(0)
}

/// Two fitted poses are one hypothesis within 5 cm and 1°.
fn close(a: &Pose, b: &Pose) -> bool {
    (a.translation.vector - b.translation.vector).norm() < 0.05
        && wrap_angle(a.rotation.angle() - b.rotation.angle()).abs() < 1f64.to_radians()
}
