//! `plansight check`: every station's predicted accuracy and verdict, and the
//! task at which each reflector is first lost.

use super::accuracy::{Accuracy, Verdict, Weakest};
use super::station::StationModel;
use crate::mapping::{MapParams, MapStatus, PredictedStation, predict_map};
use crate::sequence::Project;
use crate::verify::Tolerance;
use crate::visibility::{ReflectorState, ReflectorVisibility, SceneCaster, WorkingCondition};
use rayon::prelude::*;
use serde::Serialize;
use std::fmt::Write;

/// One station's prediction.
#[derive(Clone, Debug, Serialize)]
pub struct StationCheck {
    /// Task id.
    pub task: String,
    /// The drawing's station id, when the task names one.
    pub station: Option<String>,
    /// Working condition (paper §4): 0–3.
    pub condition: WorkingCondition,
    /// Ids of the reflectors predicted visible.
    pub reflectors_visible: Vec<String>,
    /// Standing walls with enough returns to count.
    pub walls_visible: usize,
    /// Fused σx, millimetres (`null` when unconstrained).
    pub sigma_x_mm: Option<f64>,
    /// Fused σy, millimetres.
    pub sigma_y_mm: Option<f64>,
    /// Fused σθ, degrees.
    pub sigma_theta_deg: Option<f64>,
    /// Fused weakest direction.
    pub weakest: Weakest,
    /// Reflector dilution of precision: √trace(position covariance of the
    /// reflector fix alone) / σ_range. `null` when the reflectors cannot fix a pose.
    pub reflector_dop: Option<f64>,
    /// 3σ over the tolerance (fused): ≤ 1 is OK, ≤ 3 MARGINAL.
    pub tolerance_use: Option<f64>,
    /// OK, MARGINAL or UNLOCALIZABLE (from the fusion).
    pub verdict: Verdict,
    /// The reflector fix alone.
    pub reflectors: Accuracy,
    /// The wall registration alone (walls and fixed structures).
    pub walls: Accuracy,
}

/// Where a reflector is first lost from view.
#[derive(Clone, Debug, Serialize)]
pub struct ReflectorLoss {
    /// Reflector id.
    pub id: String,
    /// First task at whose planned station it is not visible; `null` if it is
    /// visible at every station.
    pub first_task: Option<String>,
    /// What hides it there: `occluded by wall <id>`, `out_of_range`, ….
    pub reason: Option<String>,
    /// True when some later station sees it again.
    pub seen_again: bool,
}

/// How well `map-reflectors` will fix one reflector from the planned stations.
#[derive(Clone, Debug, Serialize)]
pub struct MappingCheck {
    /// Reflector id.
    pub id: String,
    /// Stations predicted to see it.
    pub stations: usize,
    /// Predicted σ along its weakest direction, millimetres (for a surveyed
    /// reflector: its survey σ); `null` when no station sees it.
    pub sigma_mm: Option<f64>,
    /// The status the mapping is predicted to give it.
    pub status: MapStatus,
}

/// The check of a whole sequence.
#[derive(Clone, Debug, Serialize)]
pub struct CheckReport {
    /// The tolerance the verdicts use.
    pub tolerance: Tolerance,
    /// One entry per task, in order.
    pub tasks: Vec<StationCheck>,
    /// One entry per reflector of the drawing.
    pub reflectors_lost: Vec<ReflectorLoss>,
    /// Per reflector: how well `map-reflectors` will fix it (issue 24).
    pub mapping: Vec<MappingCheck>,
}

/// Predicts every station of `project` (see the module docs of `check`).
/// One station's scene and prediction at a time: a sequence of thousands of
/// tasks over thousands of walls would not fit all at once.
pub fn check_project(project: &Project) -> CheckReport {
    let n = project.tasks.len();
    let mut tasks = Vec::with_capacity(n);
    let mut seen = Vec::with_capacity(n);
    let mut predicted = Vec::with_capacity(n);
    // One caster for the sequence; the stations in parallel, in task order,
    // each kept only as what the report needs (a station's scene is not).
    let caster = SceneCaster::for_sequence(project);
    let stations: Vec<_> = (0..n)
        .into_par_iter()
        .map(|k| {
            let s = StationModel::with_caster(project, k, &caster);
            let check = station_check(project, &s);
            // The mapping works in the lidar's frame, where the detections are.
            let predicted = PredictedStation {
                planned: s.lidar_pose,
                wall_information: s.wall_info_at_lidar,
                centres: s.reflector_centres,
            };
            (check, predicted, (s.task, s.prediction.reflectors))
        })
        .collect();
    for (check, station, reflectors) in stations {
        tasks.push(check);
        predicted.push(station);
        seen.push(reflectors);
    }
    let map = predict_map(project, &predicted, &MapParams::for_project(project));
    CheckReport {
        tolerance: project.tolerance.clone(),
        tasks,
        reflectors_lost: reflector_losses(project, &seen),
        mapping: (map.reflectors.into_iter())
            .map(|r| MappingCheck {
                id: r.id,
                stations: r.stations,
                sigma_mm: r.sigma_m.map(|s| s * 1000.0),
                status: r.status,
            })
            .collect(),
    }
}

/// The check of one predicted station.
fn station_check(project: &Project, s: &StationModel) -> StationCheck {
    let sigma = project.lidar.range_sigma_m;
    let task = &project.tasks[s.task];
    let fused = s.fused();
    let reflectors = s.reflectors();
    let reflector_dop = match (&reflectors.covariance, sigma > 0.0) {
        (Some(c), true) => Some((c[(0, 0)] + c[(1, 1)]).sqrt() / sigma),
        _ => None,
    };
    let u = fused.tolerance_use(&project.tolerance);
    StationCheck {
        task: task.id.clone(),
        station: task.station.clone(),
        condition: s.prediction.condition,
        reflectors_visible: s
            .prediction
            .reflectors
            .iter()
            .filter(|r| r.state == ReflectorState::Visible)
            .map(|r| r.id.clone())
            .collect(),
        walls_visible: s.prediction.walls_visible,
        sigma_x_mm: fused.sigma_x_mm,
        sigma_y_mm: fused.sigma_y_mm,
        sigma_theta_deg: fused.sigma_theta_deg,
        weakest: fused.weakest,
        reflector_dop,
        tolerance_use: u.is_finite().then_some(u),
        verdict: fused.verdict(&project.tolerance),
        walls: s.walls(),
        reflectors,
    }
}

/// Where each reflector is first lost along the sequence, from each station's
/// (task index, predicted reflector visibility).
fn reflector_losses(
    project: &Project,
    stations: &[(usize, Vec<ReflectorVisibility>)],
) -> Vec<ReflectorLoss> {
    project
        .plan
        .reflectors
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let visible = |s: &(usize, Vec<ReflectorVisibility>)| {
                s.1.get(i)
                    .is_some_and(|v| v.state == ReflectorState::Visible)
            };
            let lost = stations.iter().position(|s| !visible(s));
            let reason = lost.and_then(|k| {
                let v = stations[k].1.get(i)?;
                Some(match &v.state {
                    ReflectorState::Occluded { by: Some(b) } => {
                        format!("occluded by {} {}", b.kind.name(), b.id)
                    }
                    ReflectorState::Occluded { by: None } => "too few beams".to_string(),
                    other => other.name().to_string(),
                })
            });
            ReflectorLoss {
                id: r.id.clone(),
                first_task: lost.map(|k| project.tasks[stations[k].0].id.clone()),
                reason,
                seen_again: lost.is_some_and(|k| stations[k + 1..].iter().any(visible)),
            }
        })
        .collect()
}

impl CheckReport {
    /// True when some station is UNLOCALIZABLE.
    pub fn any_unlocalizable(&self) -> bool {
        self.tasks
            .iter()
            .any(|t| t.verdict == Verdict::Unlocalizable)
    }

    /// The table printed by `plansight check`.
    pub fn render_table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<10} {:<20} {:>4} {:>8} {:>8} {:>8} {:>16} {:>6}  verdict",
            "task", "condition", "refl", "σx mm", "σy mm", "σθ °", "weakest", "DOP"
        );
        let num = |v: Option<f64>, p: usize| v.map_or("free".to_string(), |v| format!("{v:.p$}"));
        for t in &self.tasks {
            let weakest = match (t.weakest.direction_deg, t.weakest.sigma_mm) {
                (Some(d), Some(m)) => format!("{d:.0}° {m:.1} mm"),
                (Some(d), None) => format!("{d:.0}° free"),
                (None, _) => "heading".to_string(),
            };
            let _ = writeln!(
                s,
                "{:<10} {:<20} {:>4} {:>8} {:>8} {:>8} {:>16} {:>6}  {}",
                t.task,
                t.condition.label(),
                t.reflectors_visible.len(),
                num(t.sigma_x_mm, 2),
                num(t.sigma_y_mm, 2),
                num(t.sigma_theta_deg, 4),
                weakest,
                t.reflector_dop
                    .map_or("-".to_string(), |d| format!("{d:.2}")),
                t.verdict.name()
            );
        }
        let _ = writeln!(
            s,
            "\nOK: 3σ within ±{} mm / ±{}°; MARGINAL: only 1σ is; UNLOCALIZABLE: a direction is free or 1σ exceeds it.",
            self.tolerance.position_mm, self.tolerance.heading_deg
        );
        s.push_str("\nreflector  first lost at  why\n");
        for r in &self.reflectors_lost {
            match &r.first_task {
                Some(t) => {
                    let again = if r.seen_again {
                        " (seen again later)"
                    } else {
                        ""
                    };
                    let _ = writeln!(
                        s,
                        "{:<10} {:<14} {}{again}",
                        r.id,
                        t,
                        r.reason.as_deref().unwrap_or("")
                    );
                }
                None => {
                    let _ = writeln!(s, "{:<10} {:<14} visible at every station", r.id, "-");
                }
            }
        }
        s.push_str("\nmap-reflectors, predicted: reflector  stations  σ mm  status\n");
        for m in &self.mapping {
            let _ = writeln!(
                s,
                "{:<10} {:>8} {:>7} {}",
                m.id,
                m.stations,
                m.sigma_mm.map_or("-".to_string(), |v| format!("{v:.2}")),
                m.status.word()
            );
        }
        let bad: Vec<&str> = self
            .tasks
            .iter()
            .filter(|t| t.verdict == Verdict::Unlocalizable)
            .map(|t| t.task.as_str())
            .collect();
        if !bad.is_empty() {
            let _ = writeln!(
                s,
                "\nUNLOCALIZABLE at {}: run `plansight advise` for reflector positions.",
                bad.join(", ")
            );
        }
        s
    }
}
