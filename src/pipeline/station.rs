//! Localizing at one station: every method on the same scan, then the fused
//! estimate with its integrity check.
//!
//! `fused` (the default): reflector fix (Arti-Ref-M) → prior for `gb-model`
//! (point-to-line against the drawing's standing walls) → information fusion
//! gated by chi-square. When the sources disagree, the culprit is looked for:
//! each reflector left out in turn, then the worst wall; if one exclusion makes
//! them agree it is excluded and the result is DEGRADED; otherwise LOST.

use super::record::{Excluded, MethodResult, rows};
use crate::geom::{Point, Pose, PoseXYT, wrap_angle};
use crate::landmarks::{Detection, ExtractParams, extract_reflectors, nominal_diameter};
use crate::lidar::{LidarModel, Scan};
use crate::localize::fusion::{Fusion, Malobal, PoseEstimate, fuse_information, pose_difference};
use crate::localize::icp::{
    FaceKey, LabelTolerance, ModelOwner, NeighbourSearch, PointToLineParams, PointToPointParams,
    Registration, WallModel, register_points_to_lines, register_points_to_points,
};
use crate::localize::{
    FixStatus, LocalizeParams, ReflectorFix, WeakReason, locate_with_reflectors,
};
use crate::sequence::Scene;
use std::borrow::Cow;
use std::time::Instant;

/// The reflector–wall consistency gate: chi-square, 3 dof, 99.99 %. Reflector
/// fixes from few beams have heavier tails than Gaussian (1–2 % of fault-free
/// simulated fixes exceed the 99.9 % quantile on the demo floor), so the
/// stricter quantile keeps false exclusions rare; real faults (a reflector
/// moved by centimetres) give d² in the hundreds.
const INTEGRITY_GATE: f64 = 21.108;

/// Which of the paper's scan-to-scan methods to run besides the defaults
/// (`arti-ref-m`, `gb-kdt-icp`, `malobal`, `gb-model`, `fused` always run).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExtraMethods {
    /// `all-icp` (brute-force neighbours: slow) and `all-kdt-icp`.
    pub all_points: bool,
}

/// Settings of the station localization.
#[derive(Clone, Debug)]
pub struct StationParams {
    /// Extra methods.
    pub extra: ExtraMethods,
    /// Match fixed structures too in `gb-model` (they are in the drawing).
    pub use_fixed: bool,
    /// A wall whose matched points sit further than this off the drawing, on
    /// average, is treated as built off-plan and left out, metres.
    pub wall_outlier_m: f64,
    /// Largest |offset| of a wall still taken as built to plan, metres.
    pub as_built_tolerance_m: f64,
    /// The placement tolerance, metres: a scan-to-scan result farther than
    /// this from the fused estimate is marked weak (a mismatch).
    pub placement_tolerance_m: f64,
}

impl StationParams {
    /// Defaults tied to the lidar noise and the placement tolerance.
    pub fn new(lidar: &LidarModel, tolerance: &crate::verify::Tolerance) -> Self {
        let tol = tolerance.position_mm / 1000.0;
        StationParams {
            extra: ExtraMethods::default(),
            use_fixed: true,
            wall_outlier_m: (0.5 * tol).max(3.0 * lidar.range_sigma_m / 3.0).max(0.003),
            as_built_tolerance_m: tol,
            placement_tolerance_m: tol,
        }
    }
}

/// The previous station, for the paper's scan-to-scan methods.
#[derive(Clone, Debug)]
pub struct PreviousStation {
    /// Its final estimate.
    pub pose: Pose,
    /// All its returned points, robot frame.
    pub all_points: Vec<Point>,
    /// Its building points (labelled as built walls by the prediction), robot frame.
    pub building_points: Vec<Point>,
    /// The wall faces it saw: at least [`FACE_SEEN_POINTS`] of its building
    /// points on each, on the face turned toward it
    /// ([`WallModel::facing_faces`]). The next station's `gb-kdt-icp`
    /// matches its Gb points on these faces ([`WallModel::on_faces_among`]).
    pub faces: Vec<FaceKey>,
    /// Of its building points, how many lay on faces the station before it
    /// saw: what its `gb-kdt-icp` matched (0 at the first station).
    pub matched_building_points: usize,
}

/// Returns on a face for a station to have seen it: fewer are labelling
/// noise where two faces meet (a return at a corner put on the face round it).
pub const FACE_SEEN_POINTS: usize = 5;

/// The fused outcome at a station.
#[derive(Clone, Debug)]
pub struct StationFix {
    /// Every method's result, fused last.
    pub methods: Vec<MethodResult>,
    /// The fused estimate, if trustworthy.
    pub estimate: Option<PoseEstimate>,
    /// Why the estimate is weaker than it should be (turns a verdict DEGRADED).
    pub concerns: Vec<String>,
    /// Reflectors used by the estimate.
    pub reflectors_used: Vec<String>,
    /// Reflectors left out.
    pub reflectors_excluded: Vec<Excluded>,
    /// Walls used by the estimate.
    pub walls_used: Vec<String>,
    /// Walls left out at this station.
    pub walls_excluded: Vec<Excluded>,
    /// The reflector fix's associations: map reflector id and the detected
    /// centre (robot frame), so any method's pose can be checked against them.
    pub reflector_matches: Vec<(String, Point)>,
    /// This station's points, for the next station's scan-to-scan methods.
    pub previous: PreviousStation,
    /// The drawing's model of the scene it localized in (its walls, and its
    /// fixed structures when matched): for checks at the final pose, so that
    /// a station builds its lookup grid once.
    pub model: WallModel,
}

/// The gate of gb-model's lookup grid, metres: as far as a scan point may
/// start from its face.
const GB_MODEL_GATE_M: f64 = 0.3;

/// How far off its station a robot may stand and still be matched, metres:
/// the station's model covers the lidar's range around the station plus this.
const OFF_STATION_M: f64 = 2.0;

/// The box a lidar at `station` can see into (its range, plus the margin
/// the robot may stand off the station).
fn lidar_reach(station: &Pose, lidar: &LidarModel) -> crate::geom::Aabb {
    let c = Point::from(station.translation.vector);
    let r = lidar.max_range_m + OFF_STATION_M;
    let mut b = crate::geom::Aabb::empty();
    b.extend(&Point::new(c.x - r, c.y - r));
    b.extend(&Point::new(c.x + r, c.y + r));
    b
}

/// The label tolerance around a reflector fix: three standard deviations of
/// its position and heading, plus the range noise, and never under 2 cm / 0.1°
/// (a fix's covariance is optimistic when only a few reflectors fit).
fn fix_label_tolerance(fix: &PoseEstimate, lidar: &LidarModel) -> LabelTolerance {
    let c = &fix.covariance;
    let pos = (c[(0, 0)] + c[(1, 1)]).max(0.0).sqrt();
    let head = c[(2, 2)].max(0.0).sqrt();
    LabelTolerance {
        base_m: (3.0 * pos + 3.0 * lidar.range_sigma_m).max(0.02),
        per_metre: (3.0 * head).max(0.1f64.to_radians()),
    }
}

fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let v = f();
    (v, t.elapsed().as_secs_f64() * 1000.0)
}

fn method(name: &str, status: impl Into<String>, time_ms: f64) -> MethodResult {
    MethodResult {
        method: name.into(),
        status: status.into(),
        pose: None,
        covariance: None,
        iterations: None,
        passes: None,
        residual_m: None,
        used: None,
        time_ms,
        error_to_truth: None,
    }
}

fn reflector_estimate(fix: &ReflectorFix) -> Option<PoseEstimate> {
    Some(PoseEstimate {
        pose: fix.pose?,
        covariance: fix.covariance?,
    })
}

/// A wall registration and the model it ran on (borrowed when it is the
/// caller's model of the whole scene).
type ModelFit<'m> = (Registration, Cow<'m, WallModel>);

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
fn gb_model_robust<'m>(
    scene: &Scene,
    base: Option<&'m WallModel>,
    points: &[Point],
    prior: &Pose,
    lidar: &LidarModel,
    params: &StationParams,
) -> (Result<ModelFit<'m>, String>, Vec<Excluded>) {
    // (wall id, points, mean residual) and a registration with its model.
    type Suspect = (String, usize, f64);
    const MAX_EXCLUDED: usize = 3;
    // Walls tried by leaving them out, besides the suspects (each costs a model
    // build and a registration, only at stations where some wall is off).
    const MAX_CANDIDATES: usize = 8;
    let p2l = PointToLineParams {
        sigma_m: lidar.range_sigma_m.max(1e-4),
        initial_gate_m: GB_MODEL_GATE_M,
        ..Default::default()
    };
    let register = |excluded: &[String]| -> Result<ModelFit<'m>, String> {
        let model = match base {
            Some(m) if excluded.is_empty() => Cow::Borrowed(m),
            _ => Cow::Owned(WallModel::new(
                scene,
                params.use_fixed,
                excluded,
                GB_MODEL_GATE_M,
            )),
        };
        if model.is_empty() {
            return Err("no standing wall or fixed structure to match".into());
        }
        register_points_to_lines(points, model.grid(), prior, &p2l)
            .map(|r| (r, model))
            .map_err(|e| e.to_string())
    };
    // Walls with enough points sitting off the drawing, worst first.
    let suspects = |reg: &Registration, model: &WallModel| -> Vec<(String, usize, f64)> {
        let mut v: Vec<(String, usize, f64)> = reg
            .per_owner
            .iter()
            .filter(|o| {
                o.points >= 10
                    && o.mean.abs() > params.wall_outlier_m
                    && matches!(model.owner(o.owner), ModelOwner::Wall(..))
            })
            .map(|o| (model.owner(o.owner).id().to_string(), o.points, o.mean))
            .collect();
        v.sort_by(|a, b| b.2.abs().total_cmp(&a.2.abs()));
        v
    };
    let mut excluded: Vec<Excluded> = Vec::new();
    let mut ids: Vec<String> = Vec::new();
    let mut current = match register(&ids) {
        Ok(r) => r,
        Err(e) => return (Err(e), excluded),
    };
    loop {
        let found = suspects(&current.0, &current.1);
        if found.is_empty() || excluded.len() >= MAX_EXCLUDED || current.0.per_owner.len() <= 1 {
            return (Ok(current), excluded);
        }
        // Leave each candidate out; keep the exclusions after which nothing is
        // suspect. Candidates: the suspects and the walls with the most points
        // (an off-plan wall that pulled the pose onto itself can fit well while
        // the correct walls look off).
        let mut candidates = found.clone();
        let mut by_points: Vec<&crate::localize::icp::OwnerResidual> = current
            .0
            .per_owner
            .iter()
            .filter(|o| o.points >= 10 && matches!(current.1.owner(o.owner), ModelOwner::Wall(..)))
            .collect();
        by_points.sort_by_key(|o| std::cmp::Reverse(o.points));
        for o in by_points.into_iter().take(MAX_CANDIDATES) {
            let id = current.1.owner(o.owner).id();
            if !candidates.iter().any(|c| c.0 == id) {
                candidates.push((id.to_string(), o.points, o.mean));
            }
        }
        let mut clean: Vec<(Suspect, ModelFit)> = Vec::new();
        let mut fallback: Option<(Suspect, ModelFit, f64)> = None;
        for s in &candidates {
            let mut trial = ids.clone();
            trial.push(s.0.clone());
            let Ok(r) = register(&trial) else { continue };
            let rest = suspects(&r.0, &r.1);
            if rest.is_empty() {
                clean.push((s.clone(), r));
            } else {
                let worst = rest[0].2.abs();
                if fallback.as_ref().is_none_or(|f| worst < f.2) {
                    fallback = Some((s.clone(), r, worst));
                }
            }
        }
        let reason = |(_, points, mean): &(String, usize, f64), ambiguous: bool| {
            format!(
                "its {points} scan points sit {:.1} mm off the drawing on average: built off-plan?{}",
                mean * 1000.0,
                if ambiguous {
                    " (leaving out any one of several walls makes the rest fit: they cannot be told apart)"
                } else {
                    ""
                }
            )
        };
        match clean.len() {
            0 => {
                // No single exclusion explains it: drop the one that helps most and look again.
                let Some((s, r, _)) = fallback else {
                    return (Ok(current), excluded);
                };
                excluded.push(Excluded {
                    id: s.0.clone(),
                    reason: reason(&s, false),
                });
                ids.push(s.0);
                current = r;
            }
            1 => {
                let (s, r) = clean.pop().expect("one");
                excluded.push(Excluded {
                    id: s.0.clone(),
                    reason: reason(&s, false),
                });
                ids.push(s.0);
                current = r;
            }
            _ => {
                for (s, _) in &clean {
                    excluded.push(Excluded {
                        id: s.0.clone(),
                        reason: reason(s, true),
                    });
                    ids.push(s.0.clone());
                }
                current = match register(&ids) {
                    Ok(r) => r,
                    Err(e) => return (Err(e), excluded),
                };
                return (Ok(current), excluded);
            }
        }
    }
}

/// Localizes at one station with every method. `scene` is the localization
/// scene (drawing walls standing at this task, minus those flagged off-plan).
pub fn localize_station(
    scene: &Scene,
    planned: &Pose,
    lidar: &LidarModel,
    scan: &Scan,
    previous: Option<&PreviousStation>,
    malobal: &mut Malobal,
    params: &StationParams,
) -> StationFix {
    let mut methods = Vec::new();
    let mut concerns = Vec::new();
    let all_points: Vec<Point> = scan.points().into_iter().map(|(_, p)| p).collect();

    // Arti-Ref-M: reflector extraction, association, trilateration.
    let diameter = nominal_diameter(&scene.reflectors).unwrap_or(0.06);
    let ((detections, fix), t_ref) = timed(|| {
        let d: Vec<Detection> =
            extract_reflectors(scan, &ExtractParams::from_lidar(lidar, diameter));
        let f = locate_with_reflectors(
            &d,
            &scene.reflectors,
            Some(planned),
            &LocalizeParams::default(),
        );
        (d, f)
    });
    let mut m = method("arti-ref-m", "ok", t_ref);
    match &fix.status {
        FixStatus::Ok => {}
        FixStatus::Weak(WeakReason::TwoReflectors) => m.status = "weak: only two reflectors".into(),
        FixStatus::Weak(WeakReason::Ambiguous { alternatives }) => {
            m.status =
                format!("weak: {alternatives} other reflector poses fit as well (symmetric layout)")
        }
        // With two or more detected, the fit failed because they disagree with
        // the drawing's distances (a moved reflector, a ghost), not for want of them.
        FixStatus::NotEnough if detections.len() >= 2 => {
            m.status = format!(
                "failed: {} bright objects detected, but no two of them fit the drawing's reflectors (one moved, or a ghost?)",
                detections.len()
            )
        }
        FixStatus::NotEnough => {
            m.status = format!("failed: {} reflector(s) detected, need 2", detections.len())
        }
    }
    m.pose = fix.pose.as_ref().map(PoseXYT::from);
    m.covariance = fix.covariance.as_ref().map(rows);
    m.used = Some(fix.used.len());
    m.residual_m = (!fix.residuals.is_empty()).then(|| {
        (fix.residuals
            .iter()
            .map(|r| r.residual_m.powi(2))
            .sum::<f64>()
            / fix.residuals.len() as f64)
            .sqrt()
    });
    methods.push(m);
    // Detections the fix left out are named in the report; they do not degrade
    // a fix that the remaining reflectors make consistent.
    let mut reflectors_excluded: Vec<Excluded> = fix
        .rejected
        .iter()
        .map(|r| match (&r.reason, fix.pose) {
            (crate::localize::RejectReason::Inconsistent { chi2 }, _) => Excluded {
                id: r.nearest_id.clone().unwrap_or_else(|| "?".into()),
                reason: format!("its detection is inconsistent with the other reflectors (χ² = {chi2:.1}): moved or surveyed wrong?"),
            },
            (crate::localize::RejectReason::NoReflectorInGate, Some(p)) => {
                let w = p * detections[r.detection].center;
                Excluded {
                    id: format!("bright object at ({:.3}, {:.3})", w.x, w.y),
                    reason: "matches no reflector of the drawing: a ghost (shiny surface, hi-vis vest?), ignored".into(),
                }
            }
            (crate::localize::RejectReason::NoReflectorInGate, None) => Excluded {
                id: format!("bright object at bearing {:.1}°", detections[r.detection].bearing.to_degrees()),
                reason: "not used: too few reflectors for a fix".into(),
            },
        })
        .collect();
    let refl_est = if matches!(fix.status, FixStatus::Weak(WeakReason::Ambiguous { .. })) {
        None // a pose chosen only by its nearness to the plan cannot verify the plan
    } else {
        reflector_estimate(&fix)
    };

    // The drawing's model of this scene state, built once: it labels the Gb
    // points here and is gb-model's first target.
    // Around the station, and around the reflector fix where it puts the
    // robot elsewhere (a prior far off, `locate --prior`).
    let (model, t_model) = timed(|| {
        let mut reach = lidar_reach(planned, lidar);
        if let Some(e) = &refl_est {
            reach.merge(&lidar_reach(&e.pose, lidar));
        }
        WallModel::within(scene, params.use_fixed, &[], GB_MODEL_GATE_M, Some(&reach))
    });
    // Gb points, labelled at the best pose there is: the reflector fix (as in
    // the paper's Algorithm 1, which starts from it), else the plan.
    let (label_pose, label_tolerance) = match &refl_est {
        Some(e) => (&e.pose, fix_label_tolerance(e, lidar)),
        None => (planned, LabelTolerance::PLAN),
    };
    let faces = model.building_faces(
        scan,
        label_pose,
        lidar.intensity_threshold,
        &label_tolerance,
    );
    let building: Vec<Point> = (0..scan.len())
        .filter(|&i| faces[i].is_some())
        .filter_map(|i| scan.point(i))
        .collect();

    // The paper's scan-to-scan family, from the previous station.
    let prior = refl_est.as_ref().map_or(*planned, |e| e.pose);
    let p2p = |search: NeighbourSearch, src: &[Point], tgt_robot: &[Point], prev_pose: &Pose| {
        let tgt: Vec<Point> = tgt_robot.iter().map(|p| prev_pose * p).collect();
        register_points_to_points(
            src,
            &tgt,
            &prior,
            &PointToPointParams {
                search,
                ..PointToPointParams::for_range_noise(lidar.range_sigma_m)
            },
        )
    };
    // The face each Gb point is on, of those turned toward the lidar.
    let (facing, t_facing) = timed(|| model.facing_faces(scan, label_pose, &faces));
    // gb-kdt-icp's source: the Gb points on faces the previous station saw
    // too (a wall built since, one seen from its other side or hidden from
    // there has no partner in its scan).
    let (matched_building, t_overlap) = timed(|| match previous {
        Some(prev) => {
            let old = model.on_faces_among(&prev.faces, &facing);
            (0..scan.len())
                .filter(|&i| old[i])
                .filter_map(|i| scan.point(i))
                .collect()
        }
        None => Vec::new(),
    });
    let mut gb_kdt: Option<(Pose, f64)> = None;
    let mut t_gb_kdt = 0.0;
    let mut runs: Vec<(&str, NeighbourSearch, bool)> =
        vec![("gb-kdt-icp", NeighbourSearch::KdTree, true)];
    if params.extra.all_points {
        runs.insert(0, ("all-kdt-icp", NeighbourSearch::KdTree, false));
        runs.insert(0, ("all-icp", NeighbourSearch::BruteForce, false));
    }
    for (name, search, gb) in runs {
        let Some(prev) = previous else {
            methods.push(method(name, "failed: no previous station to match", 0.0));
            continue;
        };
        let (src, tgt) = if gb {
            (&matched_building, &prev.building_points)
        } else {
            (&all_points, &prev.all_points)
        };
        let (r, t) = timed(|| p2p(search, src, tgt, &prev.pose));
        // Its time includes picking its points out.
        let t = if gb { t + t_facing + t_overlap } else { t };
        if gb {
            t_gb_kdt = t;
        }
        let mut m = method(name, "ok", t);
        match r {
            Ok(r) => {
                m.pose = Some(PoseXYT::from(&r.pose));
                m.covariance = Some(rows(&r.covariance));
                m.iterations = Some(r.iterations);
                m.passes = Some(r.searches);
                m.residual_m = Some(r.mean_pair_distance);
                m.used = Some(r.pairs);
                if r.degenerate > 0 {
                    m.status = format!(
                        "weak: {} direction(s) not constrained by the matched points",
                        r.degenerate
                    );
                }
                if !r.converged {
                    m.status = "weak: did not converge".into();
                }
                // MALOBAL weights what Gb-Kdt-ICP gives as the paper has it,
                // but not a match that leaves a direction unconstrained: that
                // direction is a guess (4.4 m off at demo S11, on 6 pairs).
                if gb && r.degenerate == 0 {
                    gb_kdt = Some((r.pose, r.mean_pair_distance));
                }
            }
            Err(e) => m.status = format!("failed: {e}"),
        }
        methods.push(m);
    }

    // MALOBAL: Arti-Ref-M and Gb-Kdt-ICP with the paper's adaptive weights.
    let clusters: Vec<Vec<Point>> = detections
        .iter()
        .map(|d| {
            d.beams
                .clone()
                .filter_map(|i| scan.point(i % scan.len().max(1)))
                .collect()
        })
        .collect();
    let v_sl = Malobal::reflector_spread(&clusters);
    let (mal, t_mal) = timed(|| {
        malobal.fuse(
            fix.pose.as_ref().zip(v_sl),
            gb_kdt.as_ref().map(|(p, v)| (p, *v)),
        )
    });
    // Its time is the whole chain: extraction + trilateration, Gb-Kdt-ICP, weights.
    let mut m = method("malobal", "ok", t_ref + t_gb_kdt + t_mal);
    match mal {
        Some((p, w)) => {
            m.pose = Some(PoseXYT::from(&p));
            m.residual_m = Some(w.w_reflectors); // documented: the reflector weight W_fl
            m.status = format!(
                "ok: W_fl = {:.3}, W_fm = {:.3}",
                w.w_reflectors, w.w_buildings
            );
        }
        None => m.status = "failed: neither reflectors nor a building match".into(),
    }
    if gb_kdt.is_none() && previous.is_some() {
        m.status += " (gb-kdt-icp left out: no constrained match)";
    }
    methods.push(m);

    // gb-model: point-to-line against the drawing, from the reflector fix or the plan.
    let wall_points = crate::localize::icp::building_points(scan, lidar.intensity_threshold);
    let ((gb, walls_excluded), t_gb) =
        timed(|| gb_model_robust(scene, Some(&model), &wall_points, &prior, lidar, params));
    // gb-model's time includes its grid, built above for the labels too.
    let t_gb = t_gb + t_model;
    let mut m = method("gb-model", "ok", t_gb);
    let mut walls_used = Vec::new();
    let wall_est = match &gb {
        Ok((reg, model)) => {
            m.pose = Some(PoseXYT::from(&reg.pose));
            m.covariance = Some(rows(&reg.covariance));
            m.iterations = Some(reg.iterations);
            m.passes = Some(reg.associations);
            m.residual_m = Some(reg.rms_residual);
            m.used = Some(reg.inliers);
            walls_used = reg
                .per_owner
                .iter()
                .filter(|o| matches!(model.owner(o.owner), ModelOwner::Wall(..)))
                .map(|o| model.owner(o.owner).id().to_string())
                .collect();
            let good =
                reg.converged && reg.rms_residual < 4.0 * lidar.range_sigma_m.max(1e-3) + 0.005;
            if !reg.degenerate.is_empty() {
                m.status = format!(
                    "weak: {} direction(s) not constrained by the walls",
                    reg.degenerate.len()
                );
            }
            if !good {
                m.status = format!(
                    "failed: {} (RMS residual {:.1} mm)",
                    if reg.converged {
                        "residuals too large"
                    } else {
                        "did not converge"
                    },
                    reg.rms_residual * 1000.0
                );
                None
            } else {
                Some((
                    PoseEstimate {
                        pose: reg.pose,
                        covariance: reg.covariance,
                    },
                    reg.degenerate.len(),
                ))
            }
        }
        Err(e) => {
            m.status = format!("failed: {e}");
            None
        }
    };
    methods.push(m);
    for w in &walls_excluded {
        concerns.push(format!("wall {} left out: {}", w.id, w.reason));
    }

    // fused: information fusion with the integrity check.
    let (fused, t_fused) = timed(|| {
        fuse_with_integrity(
            refl_est.as_ref(),
            wall_est.as_ref(),
            &fix,
            &detections,
            scene,
            &model,
            &wall_points,
            lidar,
            params,
        )
    });
    let mut reflectors_used = if fused.use_reflectors {
        fix.used.clone()
    } else {
        Vec::new()
    };
    reflectors_used.retain(|id| !fused.reflectors_excluded.iter().any(|e| &e.id == id));
    reflectors_excluded.extend(fused.reflectors_excluded.iter().cloned());
    let mut all_walls_excluded = walls_excluded;
    all_walls_excluded.extend(fused.walls_excluded.iter().cloned());
    if !fused.use_walls {
        walls_used.clear();
    }
    concerns.extend(fused.concerns.iter().cloned());
    // Its time is the whole chain: extraction + trilateration, gb-model, fusion.
    let mut m = method("fused", "ok", t_ref + t_gb + t_fused);
    if let Some(e) = &fused.estimate {
        m.pose = Some(PoseXYT::from(&e.pose));
        m.covariance = Some(rows(&e.covariance));
        if !concerns.is_empty() {
            m.status = format!("degraded: {}", concerns.join("; "));
        }
    } else {
        m.status = format!("failed: {}", concerns.join("; "));
    }
    methods.push(m);
    if let Some(e) = &fused.estimate {
        flag_mismatches(&mut methods, &e.pose, params.placement_tolerance_m);
    }

    let estimate = fused.estimate;
    // Without a reflector fix the detections could not be named above; the
    // walls' pose names them now: a drawn reflector off its position, or a ghost.
    if let (None, Some(e)) = (fix.pose, &estimate) {
        name_detections_at(&mut reflectors_excluded, &fix, &detections, scene, &e.pose);
    }
    let prev_pose = estimate.as_ref().map_or(prior, |e| e.pose);
    let reflector_matches = fix
        .residuals
        .iter()
        .filter_map(|r| Some((r.id.clone(), detections.get(r.detection)?.center)))
        .collect();
    StationFix {
        reflector_matches,
        methods,
        estimate,
        concerns,
        reflectors_used,
        reflectors_excluded,
        walls_used,
        walls_excluded: all_walls_excluded,
        previous: PreviousStation {
            pose: prev_pose,
            all_points,
            building_points: building,
            faces: model.faces_seen(&facing, FACE_SEEN_POINTS),
            matched_building_points: matched_building.len(),
        },
        model,
    }
}

/// Marks weak the paper's scan-to-scan results (and MALOBAL, which builds
/// on Gb-Kdt-ICP) that lie farther than `tolerance_m` from the fused
/// estimate: converged and constrained, yet matched the wrong structure (the
/// other face of a wall, a look-alike room). Reported as they are, they
/// would be confident wrong poses.
fn flag_mismatches(methods: &mut [MethodResult], fused: &Pose, tolerance_m: f64) {
    for m in methods.iter_mut() {
        if !matches!(
            m.method.as_str(),
            "all-icp" | "all-kdt-icp" | "gb-kdt-icp" | "malobal"
        ) || !m.status.starts_with("ok")
        {
            continue;
        }
        let Some(p) = &m.pose else { continue };
        let d = (fused.translation.x - p.x).hypot(fused.translation.y - p.y);
        if d > tolerance_m {
            let rest = m.status.strip_prefix("ok").unwrap_or("");
            let rest = rest
                .strip_prefix(": ")
                .map_or(String::new(), |r| format!("{r}; "));
            m.status = format!(
                "weak: {rest}{:.0} mm from the fused estimate, beyond the {:.0} mm placement tolerance",
                d * 1e3,
                tolerance_m * 1e3
            );
        }
    }
}

/// Re-describes the detections a failed reflector fix left unnamed, from the
/// final pose: each is the nearest drawn reflector within the association
/// gate (moved when it sits further off than its centre noise allows), else a ghost.
fn name_detections_at(
    excluded: &mut Vec<Excluded>,
    fix: &ReflectorFix,
    detections: &[Detection],
    scene: &Scene,
    pose: &Pose,
) {
    let gate = LocalizeParams::default().gate_m;
    let unnamed: Vec<usize> = fix
        .rejected
        .iter()
        .filter(|r| matches!(r.reason, crate::localize::RejectReason::NoReflectorInGate))
        .map(|r| r.detection)
        .collect();
    excluded.retain(|e| !e.id.starts_with("bright object at bearing"));
    for d in unnamed {
        let det = &detections[d];
        let w = pose * det.center;
        let nearest = scene
            .reflectors
            .iter()
            .map(|r| (r, (r.center - w).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        // 3σ of the centre noise, and never under 20 mm (the pose's own error).
        let noise = 3.0 * det.covariance.trace().max(0.0).sqrt();
        excluded.push(match nearest {
            Some((r, dist)) if dist <= gate => Excluded {
                id: r.id.clone(),
                reason: if dist > noise.max(0.02) {
                    format!(
                        "detected {:.0} mm from its drawn position at the walls' pose: moved or surveyed wrong? (not used: too few reflectors for a fix)",
                        dist * 1000.0
                    )
                } else {
                    "not used: too few reflectors for a fix (the walls carry the pose)".into()
                },
            },
            _ => Excluded {
                id: format!("bright object at ({:.3}, {:.3})", w.x, w.y),
                reason: "matches no reflector of the drawing: a ghost (shiny surface, hi-vis vest?), ignored".into(),
            },
        });
    }
}

struct Fused {
    estimate: Option<PoseEstimate>,
    concerns: Vec<String>,
    use_reflectors: bool,
    use_walls: bool,
    reflectors_excluded: Vec<Excluded>,
    walls_excluded: Vec<Excluded>,
}

/// The information-weighted fusion with fault search.
#[allow(clippy::too_many_arguments)]
fn fuse_with_integrity(
    refl: Option<&PoseEstimate>,
    walls: Option<&(PoseEstimate, usize)>,
    fix: &ReflectorFix,
    detections: &[Detection],
    scene: &Scene,
    model: &WallModel,
    wall_points: &[Point],
    lidar: &LidarModel,
    params: &StationParams,
) -> Fused {
    let mut out = Fused {
        estimate: None,
        concerns: Vec::new(),
        use_reflectors: false,
        use_walls: false,
        reflectors_excluded: Vec::new(),
        walls_excluded: Vec::new(),
    };
    match (refl, walls) {
        (None, None) => {
            out.concerns
                .push("neither the reflectors nor the walls gave a usable pose".into());
        }
        (Some(r), None) => {
            out.use_reflectors = true;
            if matches!(fix.status, FixStatus::Weak(WeakReason::TwoReflectors)) {
                out.concerns.push(
                    "only two reflectors and no wall match: the fix cannot be cross-checked".into(),
                );
            }
            out.estimate = Some(r.clone());
        }
        (None, Some((w, weak))) => {
            out.use_walls = true;
            if *weak > 0 {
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
            Fusion::Inconsistent { d2 } => resolve_conflict(
                &mut out,
                d2,
                w,
                fix,
                detections,
                scene,
                model,
                wall_points,
                lidar,
                params,
            ),
        },
    }
    out
}

/// The sources disagree: find the one reflector or wall whose removal makes
/// them agree; otherwise give no pose.
#[allow(clippy::too_many_arguments)]
fn resolve_conflict(
    out: &mut Fused,
    d2: f64,
    walls: &PoseEstimate,
    fix: &ReflectorFix,
    detections: &[Detection],
    scene: &Scene,
    model: &WallModel,
    wall_points: &[Point],
    lidar: &LidarModel,
    params: &StationParams,
) {
    // 1. Leave each used reflector out in turn.
    let map_without = |id: &str| -> Vec<crate::plan::Reflector> {
        scene
            .reflectors
            .iter()
            .filter(|r| r.id != id)
            .cloned()
            .collect()
    };
    for id in &fix.used {
        let f = locate_with_reflectors(
            detections,
            &map_without(id),
            Some(&walls.pose),
            &LocalizeParams::default(),
        );
        if let Some(r) = reflector_estimate(&f)
            && f.used.len() >= 2
            && let Fusion::Consistent { estimate, .. } = fuse_information(&r, walls, INTEGRITY_GATE)
        {
            out.use_reflectors = true;
            out.use_walls = true;
            out.reflectors_excluded.push(Excluded {
                id: id.clone(),
                reason:
                    "inconsistent with the walls and the other reflectors: moved or surveyed wrong?"
                        .into(),
            });
            out.concerns.push(format!(
                "reflector {id} excluded: inconsistent with the walls"
            ));
            out.estimate = Some(estimate);
            return;
        }
    }
    // 2. The reflector fix as a prior for the walls: does a wall pull the match?
    if let Some(rp) = fix.pose {
        let (res, excluded) = gb_model_robust(scene, None, wall_points, &rp, lidar, params);
        if let Ok((reg, _)) = res
            && !excluded.is_empty()
        {
            let w2 = PoseEstimate {
                pose: reg.pose,
                covariance: reg.covariance,
            };
            if let Some(r) = reflector_estimate(fix)
                && let Fusion::Consistent { estimate, .. } =
                    fuse_information(&r, &w2, INTEGRITY_GATE)
            {
                out.use_reflectors = true;
                out.use_walls = true;
                for e in &excluded {
                    out.concerns
                        .push(format!("wall {} excluded: {}", e.id, e.reason));
                }
                out.walls_excluded = excluded;
                out.estimate = Some(estimate);
                return;
            }
        }
    }
    // 3. A wall off-plan that is the only one the matcher sees cannot be singled
    //    out by comparing walls (step 2 needs two); at a reflector fix its own
    //    points show how far off it stands. Three or more consistent reflectors
    //    vouch for the fix; two have one redundancy only (their distance), so a
    //    reflector moved around the other could look like the wall: the result
    //    then says so (DEGRADED either way, never a PASS).
    let two_reflectors = matches!(fix.status, FixStatus::Weak(WeakReason::TwoReflectors));
    if let (Some(rp), Some(r), FixStatus::Ok | FixStatus::Weak(WeakReason::TwoReflectors)) =
        (fix.pose, reflector_estimate(fix), &fix.status)
    {
        let mut off =
            super::as_built::wall_deviations(model, wall_points, &rp, params.wall_outlier_m);
        off.retain(|d| d.flagged);
        off.sort_by(|a, b| b.offset_m.abs().total_cmp(&a.offset_m.abs()));
        off.truncate(3);
        if !off.is_empty() {
            let mut rest = scene.clone();
            rest.walls.retain(|w| !off.iter().any(|d| d.wall == w.id));
            // The off-plan walls' own points go with them: offered to the walls
            // left, they would match those walls' ends and pull the pose.
            let off_ids: Vec<&str> = off.iter().map(|d| d.wall.as_str()).collect();
            let points_left = points_away_from(model, wall_points, &rp, &off_ids);
            let walls_left = match gb_model_robust(&rest, None, &points_left, &rp, lidar, params).0
            {
                Ok((reg, _)) => Some(PoseEstimate {
                    pose: reg.pose,
                    covariance: reg.covariance,
                }),
                Err(_) => None,
            };
            let estimate = match &walls_left {
                Some(w2) => match fuse_information(&r, w2, INTEGRITY_GATE) {
                    Fusion::Consistent { estimate, .. } => Some(estimate),
                    Fusion::Inconsistent { .. } => None,
                },
                None => Some(r.clone()), // no other wall: the reflectors alone
            };
            if let Some(estimate) = estimate {
                out.use_reflectors = true;
                out.use_walls = walls_left.is_some();
                for d in &off {
                    let reason = format!(
                        "at the reflector fix its {} scan points sit {:.1} mm off the drawing on average: built off-plan?{}",
                        d.points,
                        d.offset_m * 1000.0,
                        if two_reflectors {
                            " (the fix rests on two reflectors: a moved reflector would look the same)"
                        } else {
                            ""
                        }
                    );
                    out.concerns
                        .push(format!("wall {} excluded: {reason}", d.wall));
                    out.walls_excluded.push(Excluded {
                        id: d.wall.clone(),
                        reason,
                    });
                }
                out.estimate = Some(estimate);
                return;
            }
        }
    }
    let diff = fix.pose.map(|p| pose_difference(&p, &walls.pose));
    out.concerns.push(match diff {
        Some(d) => format!(
            "reflectors and walls disagree by {:.1} mm and {:.2}° (d² = {d2:.0}) and no single reflector or wall explains it",
            d.x.hypot(d.y) * 1000.0,
            wrap_angle(d.z).to_degrees()
        ),
        None => format!("reflectors and walls disagree (d² = {d2:.0})"),
    });
}

/// The points that, seen from `pose`, are not near any face of the walls `ids`
/// (within 0.1 m: a wall 30 mm off plus the noise), in scan order.
fn points_away_from(model: &WallModel, points: &[Point], pose: &Pose, ids: &[&str]) -> Vec<Point> {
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

/// Position and heading error of a pose against the truth.
pub fn error_to(truth: &Pose, p: &PoseXYT) -> [f64; 2] {
    let e = pose_difference(&Pose::from(*p), truth);
    [e.x.hypot(e.y), e.z.abs()]
}
