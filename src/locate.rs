//! `locate`: one scan, one task, one method — what `plansight locate` answers. The same
//! station localization as a run (every method on the same scan), reported
//! for the method asked for, with its placement verdict against the plan.

use crate::geom::{Pose, PoseXYT};
use crate::lidar::Scan;
use crate::localize::MethodStatus;
use crate::localize::fusion::{Malobal, PoseEstimate};
use crate::localize::scan_to_scan::PreviousStation;
/// The status `locate` reports: the per-scan estimator's.
pub use crate::pipeline::ScanStatus as LocateStatus;
use crate::pipeline::{
    Excluded, Method, MethodResult, StationFix, StationParams, localize_station, rows,
};
use crate::sequence::Project;
use crate::verify::{Correction, Verdict, verify_placement};
use nalgebra::Matrix3;
use serde::Serialize;

/// A reflector used by the located pose and how well the pose explains it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReflectorResidualOut {
    /// Map reflector id.
    pub id: String,
    /// Distance between its detected centre, mapped by the pose, and its
    /// drawing position, metres.
    pub residual: f64,
}

/// The placement check of the located pose against the task's planned pose.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LocatedPlacement {
    /// PASS, FAIL, DEGRADED or LOST.
    pub verdict: Verdict,
    /// Planned pose of the task.
    pub planned: PoseXYT,
    /// Estimate − plan: dx, dy (m, drawing frame), dθ (rad).
    pub error_to_plan: Option<[f64; 3]>,
    /// The move that brings the robot onto the plan (robot frame).
    pub correction: Option<Correction>,
    /// Why the verdict is what it is.
    pub reasons: Vec<String>,
}

/// What `locate` reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Located {
    /// Task id.
    pub task: String,
    /// Drawing station id, when the task names one.
    pub station: Option<String>,
    /// The method reported.
    pub method: Method,
    /// Trust in the pose.
    pub status: LocateStatus,
    /// Why the status is not OK (empty when it is).
    pub reason: String,
    /// The pose, drawing frame (metres, radians).
    pub pose: Option<PoseXYT>,
    /// Covariance of (x, y, θ), row-major, when the method gives one.
    pub covariance: Option<[[f64; 3]; 3]>,
    /// Reflectors the pose is checked against, with their residuals.
    pub reflectors: Vec<ReflectorResidualOut>,
    /// Reflectors (or bright objects) left out, and why.
    pub reflectors_excluded: Vec<Excluded>,
    /// Walls matched (gb-model and fused).
    pub walls_used: Vec<String>,
    /// Walls left out, and why.
    pub walls_excluded: Vec<Excluded>,
    /// Iterations, for iterative methods.
    pub iterations: Option<usize>,
    /// RMS residual (walls, reflectors) or mean pair distance (scan-to-scan), metres.
    pub residual_m: Option<f64>,
    /// Time of this method, milliseconds.
    pub time_ms: f64,
    /// The placement verdict of this pose.
    pub placement: LocatedPlacement,
    /// Every method's result on this scan.
    pub methods: Vec<MethodResult>,
}

/// What to locate.
#[derive(Clone, Debug)]
pub struct LocateRequest<'a> {
    /// Index of the task (scene state and planned pose).
    pub task: usize,
    /// The scan taken at the task's station.
    pub scan: &'a Scan,
    /// The scan taken at the previous task's station, for the scan-to-scan methods.
    pub previous_scan: Option<&'a Scan>,
    /// Prior pose of the robot for association and matching; `None`: the
    /// planned pose.
    pub prior: Option<Pose>,
    /// The method reported.
    pub method: Method,
}

/// Why `locate` could not run.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum LocateError {
    /// The task index is out of range.
    #[error("task index {0} out of range")]
    NoTask(usize),
    /// A previous scan was given for the first task.
    #[error("task `{0}` is the first of the sequence: there is no previous station")]
    NoPreviousTask(String),
}

/// Localizes one scan at one task and reports `method`'s pose. With a
/// previous scan, the previous station is localized first (fused, from its
/// planned pose) so the scan-to-scan methods have a target.
pub fn locate(project: &Project, req: &LocateRequest) -> Result<Located, LocateError> {
    let k = req.task;
    let task = project.tasks.get(k).ok_or(LocateError::NoTask(k))?;
    let lidar = &project.lidar;
    let mut params = StationParams::new(lidar, &project.tolerance);
    params.extra.all_points = matches!(req.method, Method::AllIcp | Method::AllKdtIcp);
    let mut malobal = Malobal::default();

    let previous: Option<PreviousStation> = match req.previous_scan {
        None => None,
        Some(prev_scan) => {
            if k == 0 {
                return Err(LocateError::NoPreviousTask(task.id.clone()));
            }
            let fix = localize_station(
                &project.scene_at(k - 1),
                &[],
                &project.tasks[k - 1].planned,
                lidar,
                prev_scan,
                None,
                &mut malobal,
                &params,
            );
            Some(fix.previous)
        }
    };

    let scene = project.scene_at(k);
    let prior = req.prior.unwrap_or(task.planned);
    let fix = localize_station(
        &scene,
        &[],
        &prior,
        lidar,
        req.scan,
        previous.as_ref(),
        &mut malobal,
        &params,
    );

    let (status, reason, pose, covariance, m) = reported(&fix, req);
    let est = &fix.scan;
    let matches = est.reflectors.matches();
    let (reflectors_used, reflectors_excluded, walls_used, walls_excluded) = match req.method {
        Method::Fused => (
            (matches.into_iter())
                .filter(|(id, _)| est.reflectors_used.contains(id))
                .collect::<Vec<_>>(),
            est.reflectors_excluded.clone(),
            est.walls_used.clone(),
            est.walls_excluded.clone(),
        ),
        Method::GbModel => (
            matches,
            Vec::new(),
            est.walls_used.clone(),
            est.walls_excluded.clone(),
        ),
        _ => (
            matches,
            est.reflectors_excluded.clone(),
            Vec::new(),
            Vec::new(),
        ),
    };
    let pose_m = pose.map(Pose::from);
    // The detections are about the lidar: place them with its pose.
    let reflectors = match &pose_m {
        Some(p) => residuals(&reflectors_used, &scene.reflectors, &lidar.lidar_pose(p)),
        None => Vec::new(),
    };
    let placement = placement_of(project, k, req.method, status, &reason, pose_m, covariance);
    Ok(Located {
        task: task.id.clone(),
        station: task.station.clone(),
        method: req.method,
        status,
        reason,
        pose,
        covariance,
        reflectors,
        reflectors_excluded,
        walls_used,
        walls_excluded,
        iterations: m.iterations,
        residual_m: m.residual_m,
        time_ms: m.time_ms,
        placement,
        methods: fix.methods,
    })
}

/// How far each associated reflector's detected centre (lidar frame), placed
/// at the lidar's `pose`, lies from the drawing's.
fn residuals(
    used: &[(String, crate::geom::Point)],
    drawn: &[crate::plan::Reflector],
    pose: &Pose,
) -> Vec<ReflectorResidualOut> {
    (used.iter())
        .filter_map(|(id, c)| {
            let r = drawn.iter().find(|r| &r.id == id)?;
            Some(ReflectorResidualOut {
                id: id.clone(),
                residual: ((pose * c) - r.center).norm(),
            })
        })
        .collect()
}

/// The status, reason, pose and covariance `locate` reports for the method
/// asked for, and that method's record. `fused` reports the per-scan
/// estimator's verdict (as `run` does); the others their own.
#[allow(clippy::type_complexity)]
fn reported(
    fix: &StationFix,
    req: &LocateRequest,
) -> (
    LocateStatus,
    String,
    Option<PoseXYT>,
    Option<[[f64; 3]; 3]>,
    MethodResult,
) {
    let name = req.method.name();
    let m = (fix.methods.iter())
        .find(|m| m.method == name)
        .cloned()
        .unwrap_or_else(|| MethodResult::new(name, MethodStatus::Failed("not run".into()), 0.0));
    if req.method == Method::Fused {
        let est = &fix.scan;
        let pose = est.estimate.as_ref().map(|e| PoseXYT::from(&e.pose));
        let cov = est.estimate.as_ref().map(|e| rows(&e.covariance));
        return (est.status, est.concerns.join("; "), pose, cov, m);
    }
    // `ok: W_fl = …` (MALOBAL) carries information, not a concern.
    let (mut status, mut reason) = match &m.status {
        MethodStatus::Ok(_) => (LocateStatus::Ok, String::new()),
        MethodStatus::Weak(r) => (LocateStatus::Weak, r.clone()),
        MethodStatus::Degraded(r) => (LocateStatus::Degraded, r.clone()),
        MethodStatus::Failed(r) => (LocateStatus::Lost, r.clone()),
    };
    if m.pose.is_none() && status != LocateStatus::Lost {
        status = LocateStatus::Lost;
        reason = "the method gave no pose".into();
    }
    if status == LocateStatus::Lost && reason.is_empty() {
        reason = "the method gave no pose".into();
    }
    if req.method.scan_to_scan() && req.previous_scan.is_none() && req.method != Method::Malobal {
        reason = format!("{reason} (give the previous station's scan with --previous)");
    }
    (status, reason, m.pose, m.covariance, m.clone())
}

/// The placement verdict of the reported pose at task `k`.
fn placement_of(
    project: &Project,
    k: usize,
    method: Method,
    status: LocateStatus,
    reason: &str,
    pose: Option<Pose>,
    covariance: Option<[[f64; 3]; 3]>,
) -> LocatedPlacement {
    let planned = project.tasks[k].planned;
    let mut concerns = Vec::new();
    if matches!(status, LocateStatus::Weak | LocateStatus::Degraded) {
        concerns.push(reason.to_string());
    }
    let covariance = covariance.map(|c| Matrix3::from_fn(|i, j| c[i][j]));
    if pose.is_some() && covariance.is_none() {
        concerns.push(format!(
            "{} gives no covariance: the tolerance cannot be verified with it",
            method.name()
        ));
    }
    let est = pose.map(|p| PoseEstimate {
        pose: p,
        covariance: covariance.unwrap_or_else(Matrix3::zeros),
    });
    let placement = verify_placement(&planned, est.as_ref(), &concerns, &project.tolerance);
    LocatedPlacement {
        verdict: placement.verdict,
        planned: PoseXYT::from(&planned),
        error_to_plan: placement.error_to_plan,
        correction: placement.correction,
        reasons: placement.reasons,
    }
}
