//! Localizing at one station: the per-scan estimator ([`estimate_scan`]:
//! `arti-ref-m`, `gb-model`, `fused`), then the paper's scan-to-scan family
//! and MALOBAL on the same scan, each recorded as a [`MethodResult`].

use super::estimate::{ScanEstimate, estimate_scan};
use super::record::{MethodResult, rows};
use crate::geom::{Point, Pose, PoseXYT};
use crate::lidar::{LidarModel, Scan};
use crate::localize::MethodStatus;
use crate::localize::fusion::{Malobal, PoseEstimate, pose_difference};
use crate::localize::icp::{FaceKey, LabelTolerance, NeighbourSearch, WallModel};
use crate::localize::scan_to_scan::{flag_mismatch, match_previous};
use crate::localize::walls::WallFitParams;
use crate::sequence::Scene;
use std::time::Instant;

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

    /// The robust wall fit's share of these settings.
    pub fn walls(&self) -> WallFitParams {
        WallFitParams {
            use_fixed: self.use_fixed,
            wall_outlier_m: self.wall_outlier_m,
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

/// The outcome at a station.
#[derive(Debug)]
pub struct StationFix {
    /// Every method's result, fused last.
    pub methods: Vec<MethodResult>,
    /// What the per-scan estimator made of the scan.
    pub scan: ScanEstimate,
    /// This station's points, for the next station's scan-to-scan methods.
    pub previous: PreviousStation,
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

/// A method's record with its status and time, and nothing else yet.
fn method(name: &str, status: &MethodStatus, time_ms: f64) -> MethodResult {
    MethodResult {
        method: name.into(),
        status: status.to_string(),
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

/// Localizes at one station with every method: the scan against `drawing`
/// (the scene standing at the task) less the walls `off_plan`, from `prior`
/// (the planned pose, unless told otherwise).
#[allow(clippy::too_many_arguments)]
pub fn localize_station(
    drawing: &Scene,
    off_plan: &[String],
    prior: &Pose,
    lidar: &LidarModel,
    scan: &Scan,
    previous: Option<&PreviousStation>,
    malobal: &mut Malobal,
    params: &StationParams,
) -> StationFix {
    let est = estimate_scan(drawing, off_plan, scan, prior, lidar, params);
    let fused_pose = est.fused.estimate.as_ref().map(|e| e.pose);
    let flag = |status: MethodStatus, pose: Option<&Pose>| match (pose, &fused_pose) {
        (Some(p), Some(f)) => flag_mismatch(status, p, f, params.placement_tolerance_m),
        _ => status,
    };
    let paper = PaperMethods::run(&est, scan, lidar, previous, params);
    let mut methods = vec![arti_ref_m(&est)];
    for (name, r, t) in &paper.matches {
        methods.push(scan_to_scan_result(name, r, *t, &flag));
    }
    methods.push(paper.malobal(&est, scan, previous.is_some(), malobal, &flag));
    methods.push(gb_model(&est));
    methods.push(fused(&est));

    // The next station starts from this estimate: the fused pose, else the
    // reflector fix or the prior (the prior when the scan check refused it).
    let pose = match (&est.fused.estimate, &est.misfit) {
        (_, Some(_)) => *prior,
        (Some(e), None) => e.pose,
        (None, None) => est.start,
    };
    let previous = PreviousStation {
        pose,
        all_points: paper.all_points,
        building_points: paper.building_points,
        faces: est.model.faces_seen(&paper.facing, FACE_SEEN_POINTS),
        matched_building_points: paper.matched_building.len(),
    };
    StationFix {
        methods,
        scan: est,
        previous,
    }
}

/// Arti-Ref-M's record.
fn arti_ref_m(est: &ScanEstimate) -> MethodResult {
    let stage = &est.reflectors;
    let mut m = method("arti-ref-m", &stage.status(), est.times.reflectors_ms);
    m.pose = stage.fix.pose.as_ref().map(PoseXYT::from);
    m.covariance = stage.fix.covariance.as_ref().map(rows);
    m.used = Some(stage.fix.used.len());
    m.residual_m = stage.rms_residual();
    m
}

/// gb-model's record: its registration and its verdict on it.
fn gb_model(est: &ScanEstimate) -> MethodResult {
    let mut m = method(
        "gb-model",
        &est.wall_estimate.status,
        est.times.gb_model_ms(),
    );
    if let Ok(reg) = &est.walls {
        m.pose = Some(PoseXYT::from(&reg.pose));
        m.covariance = Some(rows(&reg.covariance));
        m.iterations = Some(reg.iterations);
        m.passes = Some(reg.associations);
        m.residual_m = Some(reg.rms_residual);
        m.used = Some(reg.inliers);
    }
    m
}

/// The fused estimate's record (before the scan check; its status says
/// when the check refused it).
fn fused(est: &ScanEstimate) -> MethodResult {
    let mut m = method("fused", &est.fused_status, est.times.fused_ms());
    if let Some(e) = &est.fused.estimate {
        m.pose = Some(PoseXYT::from(&e.pose));
        m.covariance = Some(rows(&e.covariance));
    }
    m
}

/// A scan-to-scan method's record.
fn scan_to_scan_result(
    name: &str,
    r: &Result<crate::localize::icp::PointRegistration, String>,
    time_ms: f64,
    flag: &dyn Fn(MethodStatus, Option<&Pose>) -> MethodStatus,
) -> MethodResult {
    match r {
        Ok(r) => {
            let mut m = method(name, &flag(r.status(), Some(&r.pose)), time_ms);
            m.pose = Some(PoseXYT::from(&r.pose));
            m.covariance = Some(rows(&r.covariance));
            m.iterations = Some(r.iterations);
            m.passes = Some(r.searches);
            m.residual_m = Some(r.mean_pair_distance);
            m.used = Some(r.pairs);
            m
        }
        Err(e) => method(name, &MethodStatus::Failed(e.clone()), time_ms),
    }
}

/// The paper's scan-to-scan family on one scan, and the points it keeps for
/// the next station.
struct PaperMethods {
    /// (name, result or why none, time in ms), in the paper's order.
    matches: Vec<(
        &'static str,
        Result<crate::localize::icp::PointRegistration, String>,
        f64,
    )>,
    all_points: Vec<Point>,
    building_points: Vec<Point>,
    facing: Vec<Option<usize>>,
    matched_building: Vec<Point>,
    /// Gb-Kdt-ICP's time, with picking its points out.
    gb_kdt_ms: f64,
}

impl PaperMethods {
    /// Labels the Gb points at the best pose there is (the reflector fix, as
    /// in the paper's Algorithm 1, which starts from it; else the prior) and
    /// matches them, and all the points, to the previous station.
    fn run(
        est: &ScanEstimate,
        scan: &Scan,
        lidar: &LidarModel,
        previous: Option<&PreviousStation>,
        params: &StationParams,
    ) -> PaperMethods {
        let model: &WallModel = &est.model;
        let all_points: Vec<Point> = scan.points().into_iter().map(|(_, p)| p).collect();
        let (label_pose, label_tolerance) = match &est.reflector_estimate {
            Some(e) => (&e.pose, fix_label_tolerance(e, lidar)),
            None => (&est.start, LabelTolerance::PLAN),
        };
        let faces = model.building_faces(
            scan,
            label_pose,
            lidar.intensity_threshold,
            &label_tolerance,
        );
        let building_points: Vec<Point> = (0..scan.len())
            .filter(|&i| faces[i].is_some())
            .filter_map(|i| scan.point(i))
            .collect();
        // The face each Gb point is on, of those turned toward the lidar.
        let (facing, t_facing) = timed(|| model.facing_faces(scan, label_pose, &faces));
        // Gb-Kdt-ICP's source: the Gb points on faces the previous station saw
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
        let mut runs: Vec<(&'static str, NeighbourSearch, bool)> =
            vec![("gb-kdt-icp", NeighbourSearch::KdTree, true)];
        if params.extra.all_points {
            runs.insert(0, ("all-kdt-icp", NeighbourSearch::KdTree, false));
            runs.insert(0, ("all-icp", NeighbourSearch::BruteForce, false));
        }
        let mut out = PaperMethods {
            matches: Vec::new(),
            all_points,
            building_points,
            facing,
            matched_building,
            gb_kdt_ms: 0.0,
        };
        for (name, search, gb) in runs {
            let Some(prev) = previous else {
                let none = Err("no previous station to match".to_string());
                out.matches.push((name, none, 0.0));
                continue;
            };
            let (src, tgt) = if gb {
                (&out.matched_building, &prev.building_points)
            } else {
                (&out.all_points, &prev.all_points)
            };
            let (r, t) = timed(|| {
                match_previous(
                    src,
                    tgt,
                    &prev.pose,
                    &est.start,
                    search,
                    lidar.range_sigma_m,
                )
            });
            // Its time includes picking its points out.
            let t = if gb { t + t_facing + t_overlap } else { t };
            if gb {
                out.gb_kdt_ms = t;
            }
            out.matches.push((name, r.map_err(|e| e.to_string()), t));
        }
        out
    }

    /// MALOBAL: Arti-Ref-M and Gb-Kdt-ICP with the paper's adaptive weights,
    /// but not a Gb-Kdt-ICP match that leaves a direction unconstrained: that
    /// direction is a guess (4.4 m off at demo S11, on 6 pairs).
    fn malobal(
        &self,
        est: &ScanEstimate,
        scan: &Scan,
        has_previous: bool,
        malobal: &mut Malobal,
        flag: &dyn Fn(MethodStatus, Option<&Pose>) -> MethodStatus,
    ) -> MethodResult {
        let gb_kdt = self
            .matches
            .iter()
            .find(|(name, _, _)| *name == "gb-kdt-icp")
            .and_then(|(_, r, _)| r.as_ref().ok())
            .filter(|r| r.degenerate == 0)
            .map(|r| (r.pose, r.mean_pair_distance));
        let v_sl = Malobal::reflector_spread(&est.reflectors.clusters(scan));
        let fix = &est.reflectors.fix;
        let (mal, t_mal) = timed(|| {
            malobal.fuse(
                fix.pose.as_ref().zip(v_sl),
                gb_kdt.as_ref().map(|(p, v)| (p, *v)),
            )
        });
        let mut status = match &mal {
            Some((_, w)) => w.status(),
            None => MethodStatus::Failed("neither reflectors nor a building match".into()),
        };
        if gb_kdt.is_none() && has_previous {
            status = status.with_suffix(" (gb-kdt-icp left out: no constrained match)");
        }
        let pose = mal.as_ref().map(|(p, _)| *p);
        // Its time is the whole chain: extraction + trilateration, Gb-Kdt-ICP, weights.
        let time = est.times.reflectors_ms + self.gb_kdt_ms + t_mal;
        let mut m = method("malobal", &flag(status, pose.as_ref()), time);
        if let Some((p, w)) = mal {
            m.pose = Some(PoseXYT::from(&p));
            m.residual_m = Some(w.w_reflectors); // documented: the reflector weight W_fl
        }
        m
    }
}

/// Position and heading error of a pose against the truth.
pub fn error_to(truth: &Pose, p: &PoseXYT) -> [f64; 2] {
    let e = pose_difference(&Pose::from(*p), truth);
    [e.x.hypot(e.y), e.z.abs()]
}
