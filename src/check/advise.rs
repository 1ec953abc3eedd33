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

use super::accuracy::{Accuracy, Verdict};
pub use super::advice::{Advice, AdvisedPosition, TaskVerdict};
use super::candidates::{
    CandidateSource, candidate_information, candidate_positions, default_spacing,
};
use super::station::{StationModel, grazing_cap};
use crate::geom::Point;
use crate::landmarks::nominal_diameter;
use crate::plan::PlanError;
use crate::sequence::Project;
use crate::verify::Tolerance;
use crate::visibility::SceneCaster;
use nalgebra::Matrix3;
use rayon::prelude::*;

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

/// Advises up to `params.add` reflector positions for `project`.
pub fn advise(project: &Project, params: &AdviseParams) -> Result<Advice, AdviseError> {
    let (diameter, spacing) = diameter_and_spacing(project, params)?;
    let radius = diameter / 2.0;
    // One caster for the sequence; the stations in parallel, in task order.
    let caster = SceneCaster::for_sequence(project);
    let stations: Vec<StationModel> = (0..project.tasks.len())
        .into_par_iter()
        .map(|k| StationModel::with_caster(project, k, &caster))
        .collect();
    let positions: Vec<Point> = project
        .tasks
        .iter()
        .map(|t| Point::from(t.planned.translation.vector))
        .collect();
    let mut cands = candidate_positions(&project.plan, &positions, radius, spacing, params)?;
    let mut seen = seen_by(project, &stations, &cands, radius);
    let n_candidates = cands.len();

    let tol = &project.tolerance;
    let mut info: Vec<Matrix3<f64>> = stations
        .iter()
        .map(|s| s.reflector_info + s.wall_info)
        .collect();
    let mut current = tolerance_uses(&info, tol);
    let before = task_verdicts(project, &current);
    let mut chosen: Vec<AdvisedPosition> = Vec::new();
    let mut taken_ids: Vec<String> = project
        .plan
        .reflectors
        .iter()
        .map(|r| r.id.clone())
        .collect();
    while chosen.len() < params.add && current.iter().any(|&u| u > 1.0) {
        let Some((ci, _, trial)) = best_candidate(&seen, &current, &info, tol) else {
            break;
        };
        if !lex_less(
            &worst_first(&pick(&trial, &current)),
            &worst_first(&pick(&current, &current)),
        ) {
            break; // no candidate helps a station that is not OK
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
            worst_tolerance_use: worst_first(&trial)
                .first()
                .copied()
                .filter(|u| u.is_finite()),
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
    let after = task_verdicts(project, &current);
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

/// The reflector diameter (the drawing's nominal one) and the candidate
/// grid spacing, with the parameters checked.
fn diameter_and_spacing(
    project: &Project,
    params: &AdviseParams,
) -> Result<(f64, f64), AdviseError> {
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
    Ok((diameter, spacing))
}

/// Per candidate: the (task, information) of every station that sees it.
fn seen_by(
    project: &Project,
    stations: &[StationModel],
    cands: &[Point],
    radius: f64,
) -> Vec<Vec<(usize, Matrix3<f64>)>> {
    let min_cos = grazing_cap(project);
    // Candidates in parallel, in order.
    cands
        .par_iter()
        .map(|c| {
            stations
                .iter()
                .filter_map(|s| {
                    candidate_information(s, c, radius, &project.lidar, min_cos)
                        .map(|i| (s.task, i))
                })
                .collect()
        })
        .collect()
}

/// Each station's tolerance use with information `info`.
fn tolerance_uses(info: &[Matrix3<f64>], tol: &Tolerance) -> Vec<f64> {
    info.iter()
        .map(|i| Accuracy::from_information(i).tolerance_use(tol))
        .collect()
}

/// Each task's verdict at tolerance uses `u`.
fn task_verdicts(project: &Project, u: &[f64]) -> Vec<TaskVerdict> {
    u.iter()
        .zip(&project.tasks)
        .map(|(&u, t)| TaskVerdict {
            task: t.id.clone(),
            verdict: verdict_of(u),
            tolerance_use: u.is_finite().then_some(u),
        })
        .collect()
}

/// The candidate whose addition gives the lexicographically least tolerance
/// uses, worst first: (its index, its key, the stations' uses with it).
fn best_candidate(
    seen: &[Vec<(usize, Matrix3<f64>)>],
    current: &[f64],
    info: &[Matrix3<f64>],
    tol: &Tolerance,
) -> Option<(usize, Vec<f64>, Vec<f64>)> {
    let mut best: Option<(usize, Vec<f64>, Vec<f64>)> = None;
    for (ci, s) in seen.iter().enumerate() {
        if s.is_empty() {
            continue;
        }
        let mut trial = current.to_vec();
        for (k, add) in s {
            trial[*k] = Accuracy::from_information(&(info[*k] + add)).tolerance_use(tol);
        }
        // The stations not yet OK decide; the others break ties.
        let key = [worst_first(&pick(&trial, current)), worst_first(&trial)].concat();
        if best.as_ref().is_none_or(|b| lex_less(&key, &b.1)) {
            best = Some((ci, key, trial));
        }
    }
    best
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

/// The values of `u` at the stations `current` has not OK.
fn pick(u: &[f64], current: &[f64]) -> Vec<f64> {
    u.iter()
        .zip(current)
        .filter(|(_, c)| **c > 1.0)
        .map(|(v, _)| *v)
        .collect()
}

fn worst_first(u: &[f64]) -> Vec<f64> {
    let mut v = u.to_vec();
    v.sort_by(|a, b| b.total_cmp(a));
    v
}

/// Lexicographic a < b, with a relative tie margin so float noise does not rank.
fn lex_less(a: &[f64], b: &[f64]) -> bool {
    for (x, y) in a.iter().zip(b) {
        match (x.is_finite(), y.is_finite()) {
            (false, false) => continue,
            (true, false) => return true,
            (false, true) => return false,
            (true, true) if (x - y).abs() <= 1e-9 * y.abs().max(1e-12) => continue,
            (true, true) => return x < y,
        }
    }
    false
}

fn next_id(taken: &[String]) -> String {
    (1..)
        .map(|i| format!("ADV{i}"))
        .find(|id| !taken.iter().any(|t| t.eq_ignore_ascii_case(id)))
        .unwrap_or_else(|| "ADV".into())
}
