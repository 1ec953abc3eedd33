//! Localizing at one station: the per-scan estimator ([`estimate_scan`]:
//! `arti-ref-m`, `gb-model`, `fused`), then the paper's scan-to-scan family
//! and MALOBAL on the same scan, each recorded as a [`MethodResult`].
//!
//! Every method works with the lidar's pose (`[lidar] mount`): the scan's
//! points, the labels of the Gb points and the previous station's points are
//! all about the lidar, so the scan-to-scan methods relate two lidar poses.
//! The records are the robot's: [`localize_station`] converts each method's
//! pose and covariance once, after all have run.

use super::estimate::{ScanEstimate, estimate_scan_with};
use super::record::{MethodResult, rows};
use crate::geom::{Pose, PoseXYT};
use crate::lidar::{LidarModel, Mount, Scan};
use crate::localize::MethodStatus;
use crate::localize::fusion::{Malobal, pose_difference};
use crate::localize::icp::{LabelTolerance, ModelCells};
use crate::localize::scan_to_scan::{
    GbPoints, PaperMatch, PreviousStation, fix_label_tolerance, flag_mismatch, malobal_at,
    match_family,
};
use crate::localize::walls::WallFitParams;
use crate::localize::walls::joint::ReferenceSigmas;
use crate::localize::walls::map::WallMap;
use crate::sequence::Scene;
use crate::visibility::SceneCaster;
use nalgebra::Matrix3;
use std::sync::Arc;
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
    /// The drawing's references as uncertain (`[tolerance] wall_mm` > 0):
    /// the walls in view are estimated with the pose. `None`: exact.
    pub references: Option<ReferenceSigmas>,
    /// What earlier stations measured of the walls (their priors here).
    pub beliefs: Arc<WallMap>,
    /// A wall turned by more than this is a gross error, radians.
    pub gross_wall_rad: f64,
    /// The faces' lookup-grid cells of every structure the sequence builds,
    /// computed once (`Runner` does): each station's model is assembled from
    /// them. `None`: each station computes its own (the same model).
    pub model_cells: Option<Arc<ModelCells>>,
}

/// A wall whose offset, measured against the control, lies beyond this many
/// σ of what the data could move a wall built within its tolerance is taken
/// as built off-plan and left out of the pose (its offset is still measured):
/// 2.5σ leaves out about 1 % of walls built within tolerance.
pub const OFF_PLAN_SIGMAS: f64 = 2.5;

impl StationParams {
    /// Defaults tied to the lidar noise and the placement tolerance.
    pub fn new(lidar: &LidarModel, tolerance: &crate::verify::Tolerance) -> Self {
        let tol = tolerance.position_mm / 1000.0;
        let references = tolerance.reference_sigmas();
        let (wall_outlier_m, as_built_tolerance_m) = match &references {
            // Walls are estimated: only gross errors are left out by the
            // robust fit, and a wall is flagged when it is off beyond its σ.
            Some(r) => (tolerance.gross_wall_mm / 1000.0, OFF_PLAN_SIGMAS * r.wall_m),
            None => (
                (0.5 * tol).max(3.0 * lidar.range_sigma_m / 3.0).max(0.003),
                tol,
            ),
        };
        StationParams {
            extra: ExtraMethods::default(),
            use_fixed: true,
            wall_outlier_m,
            as_built_tolerance_m,
            placement_tolerance_m: tol,
            references,
            beliefs: Arc::new(WallMap::new()),
            gross_wall_rad: tolerance.gross_wall_deg.to_radians(),
            model_cells: None,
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

fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let v = f();
    (v, t.elapsed().as_secs_f64() * 1000.0)
}

/// A method's record with its status and time, and nothing else yet.
fn method(name: &str, status: &MethodStatus, time_ms: f64) -> MethodResult {
    MethodResult::new(name, status.clone(), time_ms)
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
    let caster = SceneCaster::new(drawing);
    localize_station_with(
        drawing, &caster, off_plan, prior, lidar, scan, previous, malobal, params,
    )
}

/// [`localize_station`] with the drawing's ray caster given (`caster` must be
/// `drawing`'s: the stations of one build state share it).
#[allow(clippy::too_many_arguments)]
pub(super) fn localize_station_with(
    drawing: &Scene,
    caster: &SceneCaster,
    off_plan: &[String],
    prior: &Pose,
    lidar: &LidarModel,
    scan: &Scan,
    previous: Option<&PreviousStation>,
    malobal: &mut Malobal,
    params: &StationParams,
) -> StationFix {
    let est = estimate_scan_with(drawing, caster, off_plan, scan, prior, lidar, params);
    let mount = &lidar.mount;
    // A mismatch is judged between robot poses, as the tolerance is.
    let fused_pose = est
        .fused
        .estimate
        .as_ref()
        .map(|e| mount.robot_pose(&e.pose));
    let flag = |status: MethodStatus, pose: Option<&Pose>| match (pose, &fused_pose) {
        (Some(p), Some(f)) => flag_mismatch(
            status,
            &mount.robot_pose(p),
            f,
            params.placement_tolerance_m,
        ),
        _ => status,
    };
    // The Gb points, labelled at the best pose there is: the reflector fix
    // (as the paper's Algorithm 1 starts from it), else the prior.
    let (label_pose, label_tolerance) = match &est.reflector_estimate {
        Some(e) => (&e.pose, fix_label_tolerance(e, lidar)),
        None => (&est.start, LabelTolerance::PLAN),
    };
    let points = GbPoints::label(
        &est.model,
        scan,
        label_pose,
        &label_tolerance,
        lidar.intensity_threshold,
        previous,
    );
    let family = match_family(
        &points,
        previous,
        &est.start,
        lidar.range_sigma_m,
        params.extra.all_points,
    );
    let mut methods = vec![arti_ref_m(&est)];
    methods.extend(family.iter().map(|m| scan_to_scan(m, &flag)));
    let gb_kdt = family.iter().find(|m| m.method == "gb-kdt-icp");
    let ((mal, status), t_mal) = timed(|| {
        let r = gb_kdt.and_then(|m| m.result.as_ref().ok());
        malobal_at(malobal, &est.reflectors, scan, r, previous.is_some())
    });
    // Its time is the whole chain: extraction + trilateration, Gb-Kdt-ICP, weights.
    let t = est.times.reflectors_ms + gb_kdt.map_or(0.0, |m| m.time_ms) + t_mal;
    let mut m = method("malobal", &flag(status, mal.as_ref().map(|(p, _)| p)), t);
    if let Some((p, w)) = mal {
        m.pose = Some(PoseXYT::from(&p));
        m.residual_m = Some(w.w_reflectors); // documented: the reflector weight W_fl
    }
    methods.push(m);
    methods.push(gb_model(&est));
    methods.push(fused(&est));
    // The boundary: every record is the robot's reference point.
    for m in &mut methods {
        to_robot(m, mount);
    }

    // The next station starts from this estimate (the lidar's): the fused
    // pose, else the reflector fix or the prior (the prior when the scan
    // check refused it).
    let pose = match (&est.fused.estimate, &est.misfit) {
        (_, Some(_)) => lidar.lidar_pose(prior),
        (Some(e), None) => e.pose,
        (None, None) => est.start,
    };
    StationFix {
        methods,
        previous: points.into_previous(pose, &est.model),
        scan: est,
    }
}

/// A record's lidar pose and covariance, as the robot's.
fn to_robot(m: &mut MethodResult, mount: &Mount) {
    if mount.is_zero() {
        return;
    }
    if let Some(p) = m.pose {
        let lidar_pose = Pose::from(p);
        m.pose = Some(PoseXYT::from(&mount.robot_pose(&lidar_pose)));
        if let Some(c) = &m.covariance {
            let c = Matrix3::from_fn(|i, j| c[i][j]);
            m.covariance = Some(rows(&mount.robot_covariance(&lidar_pose, &c)));
        }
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
fn scan_to_scan(
    m: &PaperMatch,
    flag: &dyn Fn(MethodStatus, Option<&Pose>) -> MethodStatus,
) -> MethodResult {
    match &m.result {
        Ok(r) => {
            let mut out = method(m.method, &flag(r.status(), Some(&r.pose)), m.time_ms);
            out.pose = Some(PoseXYT::from(&r.pose));
            out.covariance = Some(rows(&r.covariance));
            out.iterations = Some(r.iterations);
            out.passes = Some(r.searches);
            out.residual_m = Some(r.mean_pair_distance);
            out.used = Some(r.pairs);
            out
        }
        Err(e) => method(m.method, &MethodStatus::Failed(e.clone()), m.time_ms),
    }
}

/// Position and heading error of a pose against the truth.
pub fn error_to(truth: &Pose, p: &PoseXYT) -> [f64; 2] {
    let e = pose_difference(&Pose::from(*p), truth);
    [e.x.hypot(e.y), e.z.abs()]
}
