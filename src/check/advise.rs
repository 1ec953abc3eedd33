//! `plansight advise`: where to add up to N reflectors so that every station
//! becomes OK.
//!
//! Each candidate is seen (or not) from each planned station through the real
//! scene of that task — walls built later can hide it — by casting only the
//! beams toward it. Its information is added to the station's; the greedy
//! choice minimises, lexicographically, the stations' tolerance use sorted
//! worst first (so the worst station first, then the next worst …).
//!
//! # Units
//! Metres and radians; positions in the drawing frame.

use super::accuracy::{Accuracy, Verdict, one_reflector_information};
use super::candidates::{CandidateSource, candidate_positions, default_spacing};
use super::station::{StationModel, grazing_cap};
use crate::geom::{Point, Vec2, wrap_angle};
use crate::landmarks::nominal_diameter;
use crate::lidar::LidarModel;
use crate::plan::{PlanError, Reflector, Source};
use crate::sequence::Project;
use nalgebra::Matrix3;
use serde::Serialize;
use std::f64::consts::TAU;
use std::fmt::Write;

/// Tuning of `advise`.
#[derive(Clone, Debug, PartialEq)]
pub struct AdviseParams {
    /// Reflectors to add, at most (fewer when every station is OK sooner).
    pub add: usize,
    /// Grid, along fixed structures, or both.
    pub candidates: CandidateSource,
    /// Grid spacing, metres; `None` = 1/40 of the larger site side, 0.05–1 m.
    pub spacing_m: Option<f64>,
    /// Distance a reflector's surface keeps from any wall of the drawing, metres.
    pub wall_clearance_m: f64,
    /// Gap between a reflector's surface and the fixed structure it is
    /// mounted beside, metres.
    pub fixed_gap_m: f64,
    /// Distance a reflector's surface keeps from a planned station, metres (the robot stands there).
    pub station_clearance_m: f64,
}

impl Default for AdviseParams {
    fn default() -> Self {
        AdviseParams {
            add: 1,
            candidates: CandidateSource::Grid,
            spacing_m: None,
            wall_clearance_m: 0.3,
            fixed_gap_m: 0.02,
            station_clearance_m: 0.5,
        }
    }
}

/// Why `advise` could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AdviseError {
    /// A parameter is out of range.
    #[error("advise: {0}")]
    BadParameter(String),
    /// The spacing makes too many candidates.
    #[error(
        "advise: {count} candidate positions at a spacing of {spacing} m; use a larger --spacing"
    )]
    TooManyCandidates {
        /// Candidates the spacing would make.
        count: usize,
        /// The spacing, metres.
        spacing: f64,
    },
    /// The drawing could not be read or written.
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// A station's verdict before or after the advice.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskVerdict {
    /// Task id.
    pub task: String,
    /// Its verdict.
    pub verdict: Verdict,
    /// 3σ over the tolerance; `null` when a direction is free.
    pub tolerance_use: Option<f64>,
}

/// One advised reflector position.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AdvisedPosition {
    /// Id for the drawing: `ADV1`, `ADV2`, … (skipping ids already used).
    pub id: String,
    /// Centre x, metres, drawing frame.
    pub x: f64,
    /// Centre y, metres, drawing frame.
    pub y: f64,
    /// Stations it turns from not OK to OK (given the positions before it).
    pub rescues: Vec<String>,
    /// Stations it is predicted visible from.
    pub seen_from: Vec<String>,
    /// Worst station's tolerance use once it is added; `null` while a station stays free.
    pub worst_tolerance_use: Option<f64>,
}

/// The advice: ranked positions, best first.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Advice {
    /// Diameter of the advised reflectors (the drawing's), metres.
    pub diameter_m: f64,
    /// Grid spacing used, metres.
    pub spacing_m: f64,
    /// Candidate positions considered.
    pub candidates: usize,
    /// Verdicts without new reflectors.
    pub before: Vec<TaskVerdict>,
    /// The positions, in the order chosen (best first).
    pub positions: Vec<AdvisedPosition>,
    /// Verdicts with every advised reflector.
    pub after: Vec<TaskVerdict>,
    /// True when every station is OK afterwards.
    pub all_ok: bool,
}

/// Advises up to `params.add` reflector positions for `project`.
pub fn advise(project: &Project, params: &AdviseParams) -> Result<Advice, AdviseError> {
    let diameter = nominal_diameter(&project.plan.reflectors)
        .ok_or_else(|| AdviseError::BadParameter("the drawing has no reflector".into()))?;
    let spacing = params
        .spacing_m
        .unwrap_or_else(|| default_spacing(&project.plan));
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(AdviseError::BadParameter(format!(
            "--spacing must be a positive number of metres, got {spacing}"
        )));
    }
    for (v, k) in [
        (params.wall_clearance_m, "wall clearance"),
        (params.fixed_gap_m, "fixed-structure gap"),
        (params.station_clearance_m, "station clearance"),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(AdviseError::BadParameter(format!(
                "{k} must be >= 0 metres, got {v}"
            )));
        }
    }
    let radius = diameter / 2.0;
    let stations: Vec<StationModel> = (0..project.tasks.len())
        .map(|k| StationModel::new(project, k))
        .collect();
    let positions: Vec<Point> = project
        .tasks
        .iter()
        .map(|t| Point::from(t.planned.translation.vector))
        .collect();
    let mut cands = candidate_positions(&project.plan, &positions, radius, spacing, params)?;
    let min_cos = grazing_cap(project);
    // Per candidate: the (task, information) of every station that sees it.
    let mut seen: Vec<Vec<(usize, Matrix3<f64>)>> = cands
        .iter()
        .map(|c| {
            stations
                .iter()
                .filter_map(|s| {
                    candidate_information(s, c, radius, &project.lidar, min_cos)
                        .map(|i| (s.task, i))
                })
                .collect()
        })
        .collect();
    let n_candidates = cands.len();

    let tol = &project.tolerance;
    let mut info: Vec<Matrix3<f64>> = stations
        .iter()
        .map(|s| s.reflector_info + s.wall_info)
        .collect();
    let uses = |info: &[Matrix3<f64>]| -> Vec<f64> {
        info.iter()
            .map(|i| Accuracy::from_information(i).tolerance_use(tol))
            .collect()
    };
    let verdicts = |u: &[f64]| -> Vec<TaskVerdict> {
        u.iter()
            .zip(&project.tasks)
            .map(|(&u, t)| TaskVerdict {
                task: t.id.clone(),
                verdict: verdict_of(u),
                tolerance_use: u.is_finite().then_some(u),
            })
            .collect()
    };
    let mut current = uses(&info);
    let before = verdicts(&current);
    let mut chosen: Vec<AdvisedPosition> = Vec::new();
    let mut taken_ids: Vec<String> = project
        .plan
        .reflectors
        .iter()
        .map(|r| r.id.clone())
        .collect();
    while chosen.len() < params.add && current.iter().any(|&u| u > 1.0) {
        let mut best: Option<(usize, Vec<f64>, Vec<f64>)> = None;
        for (ci, s) in seen.iter().enumerate() {
            if s.is_empty() {
                continue;
            }
            let mut trial = current.clone();
            for (k, add) in s {
                trial[*k] = Accuracy::from_information(&(info[*k] + add)).tolerance_use(tol);
            }
            let key = worst_first(&trial);
            if best.as_ref().is_none_or(|b| lex_less(&key, &b.1)) {
                best = Some((ci, key, trial));
            }
        }
        let Some((ci, key, trial)) = best else { break };
        if !lex_less(&key, &worst_first(&current)) {
            break; // no candidate improves anything
        }
        let c = cands[ci];
        for (k, add) in &seen[ci] {
            info[*k] += add;
        }
        let id = next_id(&taken_ids);
        taken_ids.push(id.clone());
        chosen.push(AdvisedPosition {
            id,
            x: c.x,
            y: c.y,
            rescues: (0..trial.len())
                .filter(|&k| current[k] > 1.0 && trial[k] <= 1.0)
                .map(|k| project.tasks[k].id.clone())
                .collect(),
            seen_from: seen[ci]
                .iter()
                .map(|(k, _)| project.tasks[*k].id.clone())
                .collect(),
            worst_tolerance_use: key.first().copied().filter(|u| u.is_finite()),
        });
        current = trial;
        // Two reflectors cannot share a spot.
        let min_gap = diameter + params.wall_clearance_m;
        for (i, p) in cands.iter().enumerate() {
            if (p - c).norm() < min_gap {
                seen[i].clear();
            }
        }
    }
    cands.clear();
    let after = verdicts(&current);
    Ok(Advice {
        diameter_m: diameter,
        spacing_m: spacing,
        candidates: n_candidates,
        all_ok: after.iter().all(|v| v.verdict == Verdict::Ok),
        before,
        positions: chosen,
        after,
    })
}

fn verdict_of(u: f64) -> Verdict {
    if u <= 1.0 {
        Verdict::Ok
    } else if u <= 3.0 {
        Verdict::Marginal
    } else {
        Verdict::Unlocalizable
    }
}

fn worst_first(u: &[f64]) -> Vec<f64> {
    let mut v = u.to_vec();
    v.sort_by(|a, b| b.total_cmp(a));
    v
}

/// Lexicographic a < b, with a relative tie margin so float noise does not rank.
fn lex_less(a: &[f64], b: &[f64]) -> bool {
    for (x, y) in a.iter().zip(b) {
        if x.is_infinite() && y.is_infinite() {
            continue;
        }
        if (x - y).abs() <= 1e-9 * y.abs().max(1e-12) {
            continue;
        }
        return x < y;
    }
    false
}

fn next_id(taken: &[String]) -> String {
    (1..)
        .map(|i| format!("ADV{i}"))
        .find(|id| !taken.iter().any(|t| t.eq_ignore_ascii_case(id)))
        .unwrap_or_else(|| "ADV".into())
}

/// The pose information a reflector of `radius` at `c` adds at station `s`,
/// or `None` when fewer than `min_reflector_hits` beams reach it. Only the
/// beams toward it are cast, each up to the candidate's surface.
pub(crate) fn candidate_information(
    s: &StationModel,
    c: &Point,
    radius: f64,
    lidar: &LidarModel,
    min_cos: f64,
) -> Option<Matrix3<f64>> {
    let m = s.planned.inverse_transform_point(c);
    let d = m.coords.norm();
    if d <= radius || d - radius > lidar.max_range_m || d - radius < lidar.min_range_m {
        return None;
    }
    let bearing = m.y.atan2(m.x);
    let half = (radius / d).asin();
    let origin = Point::from(s.planned.translation.vector);
    let heading = s.planned.rotation.angle();
    let mut points = Vec::new();
    for i in beams_toward(lidar, bearing, half) {
        let a = lidar.beam_angle(i);
        let v = Vec2::new(a.cos(), a.sin());
        let along = v.dot(&m.coords);
        let lat = v.x * m.y - v.y * m.x;
        if lat.abs() >= radius || along <= 0.0 {
            continue;
        }
        let r = along - (radius * radius - lat * lat).sqrt();
        if r < lidar.min_range_m || r > lidar.max_range_m {
            continue;
        }
        let w = Vec2::new((heading + a).cos(), (heading + a).sin());
        if s.caster.cast_ray(&origin, &w, r).is_some() {
            continue; // something stands in front of it
        }
        points.push(Point::from(v * r));
    }
    (points.len() >= lidar.min_reflector_hits)
        .then(|| one_reflector_information(&points, c, radius, &s.planned, lidar, min_cos))
}

/// Indices of the beams within `half` of `bearing` (robot frame).
fn beams_toward(lidar: &LidarModel, bearing: f64, half: f64) -> Vec<usize> {
    let n = lidar.beam_count();
    let res = lidar.resolution_rad();
    if n == 0 || !(res > 0.0) {
        return Vec::new();
    }
    let full = (lidar.fov_deg - 360.0).abs() < 1e-9;
    let rel = (bearing - lidar.first_beam_deg.to_radians()).rem_euclid(TAU);
    let centre = (rel / res).round() as i64;
    let k = (half / res).ceil() as i64 + 1;
    (centre - k..=centre + k)
        .filter_map(|j| {
            if full {
                Some(j.rem_euclid(n as i64) as usize)
            } else {
                (0..n as i64).contains(&j).then_some(j as usize)
            }
        })
        .filter(|&i| wrap_angle(lidar.beam_angle(i) - bearing).abs() <= half)
        .collect()
}

impl Advice {
    /// The advised reflectors as drawing items on `layer` (to re-check a
    /// project with them in memory).
    pub fn reflectors(&self, layer: &str) -> Vec<Reflector> {
        self.positions
            .iter()
            .map(|p| Reflector {
                id: p.id.clone(),
                source: Source {
                    layer: layer.to_string(),
                    handle: format!("advised:{}", p.id),
                },
                center: Point::new(p.x, p.y),
                diameter: self.diameter_m,
            })
            .collect()
    }

    /// The text printed by `plansight advise`.
    pub fn render_text(&self) -> String {
        let mut s = String::new();
        let bad: Vec<&str> = self
            .before
            .iter()
            .filter(|v| v.verdict != Verdict::Ok)
            .map(|v| v.task.as_str())
            .collect();
        if bad.is_empty() {
            s.push_str("Every station is already OK: no reflector to add.\n");
            return s;
        }
        let _ = writeln!(
            s,
            "Not OK without new reflectors: {} ({} candidate positions, spacing {} m, Ø {} mm)\n",
            bad.join(", "),
            self.candidates,
            self.spacing_m,
            self.diameter_m * 1e3
        );
        if self.positions.is_empty() {
            s.push_str("No candidate position improves any station.\n");
        }
        for (i, p) in self.positions.iter().enumerate() {
            let _ = writeln!(
                s,
                "{}. {} at x = {:.3} m, y = {:.3} m — rescues: {}; seen from: {}",
                i + 1,
                p.id,
                p.x,
                p.y,
                if p.rescues.is_empty() {
                    "none (improves the worst)".to_string()
                } else {
                    p.rescues.join(", ")
                },
                p.seen_from.join(", ")
            );
        }
        let still: Vec<String> = self
            .after
            .iter()
            .filter(|v| v.verdict != Verdict::Ok)
            .map(|v| format!("{} {}", v.task, v.verdict.name()))
            .collect();
        if still.is_empty() {
            s.push_str("\nWith these, every station is OK.\n");
        } else {
            let _ = writeln!(s, "\nStill not OK: {}", still.join(", "));
        }
        s
    }
}
