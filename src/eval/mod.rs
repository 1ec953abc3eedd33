//! `eval`: the paper's §5 experiment (Figs. 9–11), reproduced by Monte Carlo on
//! any task file.
//!
//! Project → N seeded simulated runs through the whole sequence (the
//! [`Runner`], every method including the all-points
//! ICP) → per station × method: position and heading error against the
//! simulator's truth (mean, median, 95th percentile), how many runs gave a
//! pose, median time → [`EvalReport`] → terminal table, CSV, JSON, SVG plots.
//!
//! With [`EvalParams::clutter`] the simulated site also holds a hoarding and
//! material stacks, containers, a machine ([`site_clutter`]): the scene of the
//! paper, where many returns are not building points. The report states the
//! clutter and, per station, the share of returns that are building points —
//! what the Gb methods match, and what makes gb-kdt-icp cheaper than all-kdt-icp.
//!
//! # Units
//! Errors are reported in millimetres and degrees, times in milliseconds (the
//! field names say so); the offsets of the true poses in [`EvalParams`] are
//! metres and radians like the rest of the library.

mod plots;
mod render;
mod stats;

pub use plots::{PlotKind, plot_svg};
pub use render::{csv_header, render_csv, render_table};
pub use stats::{Stats, percentile};

use crate::pipeline::{
    ClutterParams, ExtraMethods, PipelineError, Runner, ScanSource, SiteClutter, StationRecord,
    site_clutter,
};
use crate::sequence::Project;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The methods, in the order of the tables and plots: the paper's four, then
/// plansight's own.
pub const METHODS: [&str; 7] = {
    let mut names = [""; 7];
    let mut i = 0;
    while i < 7 {
        names[i] = crate::pipeline::Method::ALL[i].name();
        i += 1;
    }
    names
};

/// What to evaluate.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalParams {
    /// Seeded runs through the whole sequence.
    pub runs: usize,
    /// Run r uses simulator seed `seed + r`, so run 0 is `plansight run --seed S`.
    pub seed: u64,
    /// True poses lie up to this far off the plan, metres.
    pub max_offset_m: f64,
    /// ... and up to this heading error, radians.
    pub max_heading_rad: f64,
    /// Site clutter items (with a hoarding around the site); 0 = none. The
    /// layout is drawn once from `seed` and stands in every run.
    pub clutter: usize,
    /// A room (hoarding) this far outside the site's bounds, metres, with or
    /// without clutter: the hall the paper's 1.7 m × 1.1 m tabletop site stood
    /// in, whose walls fill most of a real scan. `None`: a hoarding at 3 m
    /// when there is clutter, else none.
    pub room_m: Option<f64>,
}

impl EvalParams {
    /// `runs` runs from `seed`, true poses drawn as `plansight run` draws them:
    /// within half the project's tolerance.
    pub fn new(project: &Project, runs: usize, seed: u64) -> EvalParams {
        EvalParams {
            runs,
            seed,
            max_offset_m: project.tolerance.position_mm / 2000.0,
            max_heading_rad: (project.tolerance.heading_deg / 2.0).to_radians(),
            clutter: 0,
            room_m: None,
        }
    }
}

/// One station × method over all runs. Error statistics are over the runs in
/// which the method gave a pose; `None` when it never did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// Task id.
    pub task: String,
    /// Drawing station id, when the task names one.
    pub station: Option<String>,
    /// Predicted working condition at the planned pose (0–3).
    pub condition: u8,
    /// Method name.
    pub method: String,
    /// Runs evaluated.
    pub runs: usize,
    /// Runs in which the method gave a pose.
    pub with_pose: usize,
    /// Mean position error, mm.
    pub position_mean_mm: Option<f64>,
    /// Median position error, mm.
    pub position_median_mm: Option<f64>,
    /// 95th-percentile position error, mm.
    pub position_p95_mm: Option<f64>,
    /// Mean |heading error|, degrees.
    pub heading_mean_deg: Option<f64>,
    /// Median |heading error|, degrees.
    pub heading_median_deg: Option<f64>,
    /// 95th-percentile |heading error|, degrees.
    pub heading_p95_deg: Option<f64>,
    /// Median wall-clock time of the method, ms, over the runs in which it ran
    /// (the scan-to-scan methods do not run at the first station).
    pub median_time_ms: Option<f64>,
    /// Median iterations of an iterative method (the ICPs), over the runs in
    /// which it gave a pose.
    #[serde(default)]
    pub median_iterations: Option<f64>,
    /// Median passes over the points (see `MethodResult::passes`).
    #[serde(default)]
    pub median_passes: Option<f64>,
}

/// The site clutter of an evaluation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalClutter {
    /// Items asked for (`--clutter N`); 0 = an uncluttered site.
    pub items_requested: usize,
    /// Items placed (fewer when the site's free space ran out).
    pub items_placed: usize,
    /// Items placed by kind (`pallet`, `material_stack`, `tub`, `container`, `machine`).
    pub kinds: BTreeMap<String, usize>,
    /// Whether a hoarding stands around the site.
    pub fence: bool,
    /// Its width and depth, metres.
    pub fence_size_m: Option<[f64; 2]>,
    /// The layout's seed.
    pub seed: u64,
}

impl From<&SiteClutter> for EvalClutter {
    fn from(c: &SiteClutter) -> Self {
        let mut kinds = BTreeMap::new();
        for i in &c.items {
            *kinds.entry(i.kind.name().to_string()).or_insert(0) += 1;
        }
        EvalClutter {
            items_requested: c.requested,
            items_placed: c.items.len(),
            kinds,
            fence: c.fence.is_some(),
            fence_size_m: c.fence.as_ref().map(|f| {
                let mut b = crate::geom::Aabb::empty();
                f.iter().for_each(|p| b.extend(p));
                [b.size().x, b.size().y]
            }),
            seed: c.seed,
        }
    }
}

/// One station's scans: how many returns were building points (labelled as
/// built walls by the prediction at the planned pose — what gb-kdt-icp
/// matches; all-kdt-icp matches every return).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalStation {
    /// Task id.
    pub task: String,
    /// Mean returns per scan.
    pub returns_mean: f64,
    /// Mean building points per scan.
    pub building_points_mean: f64,
    /// Building points over returns, all runs together (0 without returns).
    pub building_fraction: f64,
    /// Mean building points per scan on faces the previous station saw:
    /// what gb-kdt-icp matched (0 at the first station).
    #[serde(default)]
    pub matched_building_points_mean: f64,
}

/// The whole evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// plansight version.
    pub plansight: String,
    /// The task file.
    pub task_file: String,
    /// Runs.
    pub runs: usize,
    /// First seed.
    pub seed: u64,
    /// Largest offset of the true poses from the plan, mm.
    pub max_offset_mm: f64,
    /// Largest heading error of the true poses, degrees.
    pub max_heading_deg: f64,
    /// Task ids in sequence order.
    pub tasks: Vec<String>,
    /// Method names in table order.
    pub methods: Vec<String>,
    /// One row per station × method, stations in sequence order, methods in
    /// [`METHODS`] order.
    pub rows: Vec<EvalRow>,
    /// The site clutter of the simulated scans.
    #[serde(default)]
    pub clutter: EvalClutter,
    /// Per station in sequence order: returns and building points.
    #[serde(default)]
    pub stations: Vec<EvalStation>,
}

impl EvalReport {
    /// The row of `task` × `method`.
    pub fn row(&self, task: &str, method: &str) -> Option<&EvalRow> {
        self.rows
            .iter()
            .find(|r| r.task == task && r.method == method)
    }
}

/// Writes `eval.csv`, `eval.json` and the three plots into `dir` (which must
/// exist), and returns the paths written.
pub fn write_eval(dir: &Path, report: &EvalReport) -> std::io::Result<Vec<PathBuf>> {
    let mut files = vec![
        (dir.join("eval.csv"), render_csv(report)),
        (
            dir.join("eval.json"),
            serde_json::to_string_pretty(report)? + "\n",
        ),
    ];
    for kind in PlotKind::ALL {
        files.push((dir.join(kind.file_name()), plot_svg(report, kind)));
    }
    for (path, text) in &files {
        std::fs::write(path, text).map_err(|e| {
            std::io::Error::new(e.kind(), format!("writing {}: {e}", path.display()))
        })?;
    }
    Ok(files.into_iter().map(|(p, _)| p).collect())
}

/// Per station × method: (position m, heading rad) errors and times, ms.
#[derive(Default)]
struct Samples {
    errors: Vec<[f64; 2]>,
    times_ms: Vec<f64>,
    iterations: Vec<f64>,
    passes: Vec<f64>,
}

/// Runs the experiment. `progress` is called after every station of every run
/// with the number of stations done (of `runs × tasks`).
pub fn evaluate(
    project: &Project,
    params: &EvalParams,
    mut progress: impl FnMut(usize),
) -> Result<EvalReport, PipelineError> {
    let n_tasks = project.tasks.len();
    let mut samples: Vec<Vec<Samples>> = (0..n_tasks)
        .map(|_| METHODS.iter().map(|_| Samples::default()).collect())
        .collect();
    let mut conditions = vec![0u8; n_tasks];
    // Per task: returns and building points, summed over the runs.
    let mut points = vec![(0usize, 0usize, 0usize); n_tasks];
    let mut layout = ClutterParams::new(params.clutter, params.seed);
    if let Some(m) = params.room_m {
        layout.fence = true;
        layout.fence_margin_m = m;
    }
    let clutter = site_clutter(project, &layout);
    // Sequential on purpose: the times are part of the result, and runs in
    // parallel would compete for the cores they are timed on.
    for r in 0..params.runs {
        let source = ScanSource::simulated(params.max_offset_m, params.max_heading_rad)
            .with_faults(clutter.faults());
        let mut runner = Runner::new(project, source, params.seed.wrapping_add(r as u64))
            .with_extra(ExtraMethods { all_points: true });
        for (k, by_method) in samples.iter_mut().enumerate() {
            let record = runner.step(k)?;
            conditions[k] = record.condition;
            if let Some(prev) = runner.previous() {
                points[k].0 += prev.all_points.len();
                points[k].1 += prev.building_points.len();
                points[k].2 += prev.matched_building_points;
            }
            collect(&record, by_method);
            progress(r * n_tasks + k + 1);
        }
    }

    let mut rows = Vec::with_capacity(n_tasks * METHODS.len());
    for (k, by_method) in samples.iter().enumerate() {
        let task = &project.tasks[k];
        for (name, s) in METHODS.iter().zip(by_method) {
            let pos = Stats::of(s.errors.iter().map(|e| e[0] * 1000.0));
            let head = Stats::of(s.errors.iter().map(|e| e[1].to_degrees()));
            rows.push(EvalRow {
                task: task.id.clone(),
                station: task.station.clone(),
                condition: conditions[k],
                method: (*name).into(),
                runs: params.runs,
                with_pose: s.errors.len(),
                position_mean_mm: pos.map(|s| s.mean),
                position_median_mm: pos.map(|s| s.median),
                position_p95_mm: pos.map(|s| s.p95),
                heading_mean_deg: head.map(|s| s.mean),
                heading_median_deg: head.map(|s| s.median),
                heading_p95_deg: head.map(|s| s.p95),
                median_time_ms: Stats::of(s.times_ms.iter().copied()).map(|s| s.median),
                median_iterations: Stats::of(s.iterations.iter().copied()).map(|s| s.median),
                median_passes: Stats::of(s.passes.iter().copied()).map(|s| s.median),
            });
        }
    }
    Ok(EvalReport {
        plansight: env!("CARGO_PKG_VERSION").into(),
        task_file: project.task_file.display().to_string(),
        runs: params.runs,
        seed: params.seed,
        max_offset_mm: params.max_offset_m * 1000.0,
        max_heading_deg: params.max_heading_rad.to_degrees(),
        tasks: project.tasks.iter().map(|t| t.id.clone()).collect(),
        methods: METHODS.iter().map(|m| (*m).into()).collect(),
        rows,
        clutter: EvalClutter::from(&clutter),
        stations: project
            .tasks
            .iter()
            .zip(&points)
            .map(|(t, &(all, building, matched))| EvalStation {
                task: t.id.clone(),
                returns_mean: all as f64 / params.runs.max(1) as f64,
                building_points_mean: building as f64 / params.runs.max(1) as f64,
                matched_building_points_mean: matched as f64 / params.runs.max(1) as f64,
                building_fraction: if all > 0 {
                    building as f64 / all as f64
                } else {
                    0.0
                },
            })
            .collect(),
    })
}

/// Adds one station record's method results to the samples.
fn collect(record: &StationRecord, by_method: &mut [Samples]) {
    for m in &record.methods {
        let Some(i) = METHODS.iter().position(|n| *n == m.method) else {
            continue;
        };
        let s = &mut by_method[i];
        if let Some(e) = m.error_to_truth {
            s.errors.push(e);
        }
        // A method that did not run (no previous station) records exactly 0 ms
        // and no pose; it is not a time sample.
        if m.pose.is_some() || m.time_ms > 0.0 {
            s.times_ms.push(m.time_ms);
        }
        if let (Some(_), Some(it)) = (m.pose.as_ref(), m.iterations) {
            s.iterations.push(it as f64);
        }
        if let (Some(_), Some(p)) = (m.pose.as_ref(), m.passes) {
            s.passes.push(p as f64);
        }
    }
}
