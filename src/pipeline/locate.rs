//! One scan, one task, one method: what `plansight locate` answers. The same
//! station localization as a run (every method on the same scan), reported
//! for the method asked for, with its placement verdict against the plan.

use super::estimate::ScanStatus as LocateStatus;
use super::record::{Excluded, MethodResult};
use super::station::{PreviousStation, StationParams, localize_station};
use crate::geom::{Pose, PoseXYT};
use crate::lidar::Scan;
use crate::localize::fusion::{Malobal, PoseEstimate};
use crate::sequence::Project;
use crate::verify::{Correction, Verdict, verify_placement};
use nalgebra::Matrix3;
use serde::Serialize;
use std::fmt::Write as _;
use std::str::FromStr;

/// A localization method, by the name reports and the CLI use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Reflector extraction, association and trilateration (paper §3.1).
    ArtiRefM,
    /// Point-to-point ICP of all points, scan-to-scan, brute-force neighbours.
    AllIcp,
    /// The same with a kd-tree.
    AllKdtIcp,
    /// The same on the generated-building points only (paper §3.2.1).
    GbKdtIcp,
    /// The paper's adaptive weighting of Arti-Ref-M and Gb-Kdt-ICP (§3.2.2).
    Malobal,
    /// Point-to-line registration against the drawing's standing walls.
    GbModel,
    /// Information fusion of reflectors and `gb-model` with the integrity check.
    Fused,
}

impl Method {
    /// Every method, in report order.
    pub const ALL: [Method; 7] = [
        Method::ArtiRefM,
        Method::AllIcp,
        Method::AllKdtIcp,
        Method::GbKdtIcp,
        Method::Malobal,
        Method::GbModel,
        Method::Fused,
    ];

    /// The name in reports (`arti-ref-m`, `gb-model`, ...).
    pub const fn name(self) -> &'static str {
        match self {
            Method::ArtiRefM => "arti-ref-m",
            Method::AllIcp => "all-icp",
            Method::AllKdtIcp => "all-kdt-icp",
            Method::GbKdtIcp => "gb-kdt-icp",
            Method::Malobal => "malobal",
            Method::GbModel => "gb-model",
            Method::Fused => "fused",
        }
    }

    /// Needs the previous station's scan (the paper's scan-to-scan family).
    pub fn scan_to_scan(self) -> bool {
        matches!(
            self,
            Method::AllIcp | Method::AllKdtIcp | Method::GbKdtIcp | Method::Malobal
        )
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let k = s.trim().to_ascii_lowercase();
        if k == "reflectors" {
            return Ok(Method::ArtiRefM);
        }
        Method::ALL
            .into_iter()
            .find(|m| m.name() == k)
            .ok_or_else(|| {
                let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                format!(
                    "unknown method `{s}` (methods: reflectors, {})",
                    names.join(", ")
                )
            })
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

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
    /// Prior pose for association and matching; `None`: the planned pose.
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

    let name = req.method.name();
    let m = fix
        .methods
        .iter()
        .find(|m| m.method == name)
        .cloned()
        .unwrap_or_else(|| MethodResult {
            method: name.into(),
            status: "failed: not run".into(),
            pose: None,
            covariance: None,
            iterations: None,
            passes: None,
            residual_m: None,
            used: None,
            time_ms: 0.0,
            error_to_truth: None,
        });
    let (kind, reason) = match m.status.split_once(':') {
        Some((k, r)) => (k.trim().to_string(), r.trim().to_string()),
        None => (m.status.trim().to_string(), String::new()),
    };
    let mut status = match kind.as_str() {
        "ok" => LocateStatus::Ok,
        "weak" => LocateStatus::Weak,
        "degraded" => LocateStatus::Degraded,
        _ => LocateStatus::Lost,
    };
    // `ok: W_fl = …` (MALOBAL) carries information, not a concern.
    let mut reason = if status == LocateStatus::Ok {
        String::new()
    } else {
        reason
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

    let pose = m.pose.map(Pose::from);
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
    let reflectors = match &pose {
        Some(p) => reflectors_used
            .iter()
            .filter_map(|(id, c)| {
                let r = scene.reflectors.iter().find(|r| &r.id == id)?;
                Some(ReflectorResidualOut {
                    id: id.clone(),
                    residual: ((p * c) - r.center).norm(),
                })
            })
            .collect(),
        None => Vec::new(),
    };

    // The placement verdict of this method's pose.
    let mut concerns = Vec::new();
    if matches!(status, LocateStatus::Weak | LocateStatus::Degraded) {
        concerns.push(reason.clone());
    }
    let covariance = m.covariance.map(|c| Matrix3::from_fn(|i, j| c[i][j]));
    if pose.is_some() && covariance.is_none() {
        concerns.push(format!(
            "{name} gives no covariance: the tolerance cannot be verified with it"
        ));
    }
    let est = pose.map(|p| PoseEstimate {
        pose: p,
        covariance: covariance.unwrap_or_else(Matrix3::zeros),
    });
    let placement = verify_placement(&task.planned, est.as_ref(), &concerns, &project.tolerance);

    Ok(Located {
        task: task.id.clone(),
        station: task.station.clone(),
        method: req.method,
        status,
        reason,
        pose: m.pose,
        covariance: m.covariance,
        reflectors,
        reflectors_excluded,
        walls_used,
        walls_excluded,
        iterations: m.iterations,
        residual_m: m.residual_m,
        time_ms: m.time_ms,
        placement: LocatedPlacement {
            verdict: placement.verdict,
            planned: PoseXYT::from(&task.planned),
            error_to_plan: placement.error_to_plan,
            correction: placement.correction,
            reasons: placement.reasons,
        },
        methods: fix.methods,
    })
}

impl Located {
    /// The text `plansight locate` prints.
    pub fn render_text(&self) -> String {
        let mut s = String::new();
        let station = self
            .station
            .as_deref()
            .map(|s| format!(" (station {s})"))
            .unwrap_or_default();
        let _ = writeln!(s, "task {}{station}: {}", self.task, self.method);
        let _ = write!(s, "status    {}", self.status.name());
        if !self.reason.is_empty() {
            let _ = write!(s, ": {}", self.reason);
        }
        s.push('\n');
        match &self.pose {
            Some(p) => {
                let _ = writeln!(
                    s,
                    "pose      x = {:.4} m, y = {:.4} m, θ = {:.4}°",
                    p.x,
                    p.y,
                    p.theta.to_degrees()
                );
            }
            None => s.push_str("pose      none\n"),
        }
        if let Some(c) = &self.covariance {
            let sd = |v: f64| v.max(0.0).sqrt();
            let _ = writeln!(
                s,
                "σ         x {:.2} mm, y {:.2} mm, θ {:.4}°",
                sd(c[0][0]) * 1000.0,
                sd(c[1][1]) * 1000.0,
                sd(c[2][2]).to_degrees()
            );
            s.push_str("covariance (x, y, θ; m², m·rad, rad²)\n");
            for row in c {
                let _ = writeln!(
                    s,
                    "          {:>12.4e} {:>12.4e} {:>12.4e}",
                    row[0], row[1], row[2]
                );
            }
        }
        if let Some(i) = self.iterations {
            let _ = writeln!(s, "iterations {i}");
        }
        if let Some(r) = self.residual_m {
            let _ = writeln!(s, "residual  {:.2} mm", r * 1000.0);
        }
        let _ = writeln!(s, "time      {:.3} ms", self.time_ms);
        if !self.reflectors.is_empty() {
            s.push_str("reflectors (residual at this pose)\n");
            for r in &self.reflectors {
                let _ = writeln!(s, "  {:<10} {:>7.2} mm", r.id, r.residual * 1000.0);
            }
        }
        for e in &self.reflectors_excluded {
            let _ = writeln!(s, "  left out {}: {}", e.id, e.reason);
        }
        if !self.walls_used.is_empty() {
            let _ = writeln!(s, "walls     {}", self.walls_used.join(", "));
        }
        for e in &self.walls_excluded {
            let _ = writeln!(s, "  left out {}: {}", e.id, e.reason);
        }
        let p = &self.placement;
        let _ = write!(s, "placement {}", p.verdict.name());
        if let Some(c) = &p.correction {
            let _ = write!(
                s,
                " — correction: forward {:+.1} mm, left {:+.1} mm, turn {:+.3}° ({:.1} mm)",
                c.dx * 1000.0,
                c.dy * 1000.0,
                c.dtheta.to_degrees(),
                c.distance * 1000.0
            );
        }
        s.push('\n');
        for r in &p.reasons {
            let _ = writeln!(s, "  {r}");
        }
        s
    }
}
