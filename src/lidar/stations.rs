//! Scans to tasks: which scan of a bag was taken at each task's station.
//!
//! # Picking the scan for each task
//!
//! `plansight run TASKS.toml --bag PATH` needs one scan per task. There are two
//! ways to say which:
//!
//! 1. **A `stations.csv`** (`--stations stations.csv`) with one row per task:
//!    ```text
//!    task_id,time
//!    wall-A,37597.20
//!    wall-B,37601.85
//!    ```
//!    `time` is in seconds on the bag's clock (the scans' `header.stamp`; for a
//!    CARMEN log its `ipc_time`). Each task takes the last scan stamped at or
//!    before its time, so write down the time once the robot has stopped. A
//!    header row, blank lines and `#` comments are allowed. Every task of the
//!    task file needs exactly one row; an unknown task, a duplicate, a bad time,
//!    or a time before the first scan is an error naming `file:line`.
//! 2. **The order of stops** (no `--stations`): the robot stands still at each
//!    station, so the bag is cut into stationary periods. A scan is "still"
//!    when the median |Δrange|, over the beams that returned in both, between it
//!    and the scan about 0.5 s earlier is below 20 mm; a stop is a run of still
//!    scans (from the first one's reference scan) lasting at least 1 s. The
//!    middle scan of each stop is taken, and the stops are given to the tasks in
//!    the task file's order. If the number of stops differs from the number of
//!    tasks, it is an error saying how many stops were found: use a
//!    `stations.csv`.
//!
//!    Why a lag and 20 mm: range noise alone makes consecutive scans of a
//!    standing SICK TiM781S differ by a median 10 mm (the real bag in
//!    `../shared/realdata`), so a 5 mm test between neighbours never sees a
//!    stop; comparing with a scan 0.5 s back lets even slow motion (0.1 m/s →
//!    50 mm) add up, while noise does not.
//!
//! # Units
//! Seconds and metres.

use super::Scan;
use super::bag::BagError;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// How the scan for each task is chosen.
#[derive(Clone, Debug, PartialEq)]
pub enum StationTiming {
    /// A `task_id,time` CSV: the last scan at or before each time.
    Csv(PathBuf),
    /// Stationary periods, in order.
    Stops(StopParams),
}

/// What counts as standing still.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StopParams {
    /// A scan is "still" when the median |Δrange| between it and its reference
    /// scan, over beams that returned in both, is below this, metres.
    pub max_median_change_m: f64,
    /// The reference scan is the last one at least this much older, seconds.
    pub lag_s: f64,
    /// Shortest stop, seconds (first to last scan of the stop).
    pub min_duration_s: f64,
}

impl Default for StopParams {
    fn default() -> Self {
        StopParams {
            max_median_change_m: 0.020,
            lag_s: 0.5,
            min_duration_s: 1.0,
        }
    }
}

/// A stationary period: scans `first..=last` of the input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stop {
    /// Index of the first scan.
    pub first: usize,
    /// Index of the last scan.
    pub last: usize,
    /// Index of the middle scan, the one used.
    pub middle: usize,
    /// Stamp of the first scan, seconds.
    pub start_s: f64,
    /// Stamp of the last scan, seconds.
    pub end_s: f64,
}

/// One row of a `stations.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct StationTime {
    /// The task.
    pub task_id: String,
    /// Time on the bag's clock, seconds.
    pub time: f64,
    /// 1-based line number.
    pub line: usize,
}

/// Median |Δrange| between two scans over beams that returned in both; `None`
/// for different beam counts or no common returns.
pub fn median_range_change(a: &Scan, b: &Scan) -> Option<f64> {
    if a.ranges.len() != b.ranges.len() {
        return None;
    }
    let mut d: Vec<f64> = a
        .ranges
        .iter()
        .zip(&b.ranges)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (x - y).abs())
        .collect();
    if d.is_empty() {
        return None;
    }
    let mid = d.len() / 2;
    d.select_nth_unstable_by(mid, f64::total_cmp);
    Some(d[mid])
}

/// Finds the stationary periods of a stamp-sorted scan sequence (see the
/// module doc).
pub fn detect_stops(scans: &[(f64, Scan)], params: &StopParams) -> Vec<Stop> {
    // reference[k]: the last scan at least `lag_s` older than scan k.
    let reference = |k: usize| {
        let t = scans[k].0 - params.lag_s;
        scans[..k].partition_point(|(s, _)| *s <= t).checked_sub(1)
    };
    let still = |k: usize| {
        reference(k).is_some_and(|j| {
            median_range_change(&scans[j].1, &scans[k].1)
                .is_some_and(|m| m < params.max_median_change_m)
        })
    };
    // Runs of still scans, each from its first scan's reference; runs that
    // overlap (a brief disturbance, e.g. someone walking past) are merged.
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut k = 0;
    while k < scans.len() {
        if !still(k) {
            k += 1;
            continue;
        }
        let first = reference(k).unwrap_or(k);
        while k + 1 < scans.len() && still(k + 1) {
            k += 1;
        }
        match runs.last_mut() {
            Some(prev) if first <= prev.1 => prev.1 = k,
            _ => runs.push((first, k)),
        }
        k += 1;
    }
    runs.into_iter()
        .filter(|&(first, last)| scans[last].0 - scans[first].0 >= params.min_duration_s)
        .map(|(first, last)| Stop {
            first,
            last,
            middle: (first + last) / 2,
            start_s: scans[first].0,
            end_s: scans[last].0,
        })
        .collect()
}

/// Reads a `task_id,time` CSV (see the module doc).
pub fn read_stations_csv(path: &Path) -> Result<Vec<StationTime>, BagError> {
    let text = std::fs::read_to_string(path).map_err(|e| BagError::io(path, e))?;
    parse_stations_csv(&text, path)
}

/// Parses `stations.csv` text; `path` is only used in messages.
pub fn parse_stations_csv(text: &str, path: &Path) -> Result<Vec<StationTime>, BagError> {
    let err = |line: usize, reason: String| BagError::Stations {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let mut rows: Vec<StationTime> = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != 2 {
            return Err(err(
                line,
                format!("expected `task_id,time`, got {} field(s)", fields.len()),
            ));
        }
        let (id, t) = (fields[0], fields[1]);
        if rows.is_empty() && id.eq_ignore_ascii_case("task_id") && t.eq_ignore_ascii_case("time") {
            continue;
        }
        if id.is_empty() {
            return Err(err(line, "empty task id".into()));
        }
        let time = t
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                err(
                    line,
                    format!("time `{t}` is not a finite number of seconds"),
                )
            })?;
        if let Some(prev) = rows.iter().find(|r| r.task_id == id) {
            return Err(err(
                line,
                format!("task `{id}` already has a time on line {}", prev.line),
            ));
        }
        rows.push(StationTime {
            task_id: id.to_owned(),
            time,
            line,
        });
    }
    Ok(rows)
}

/// The index (into `scans`) of the scan for each task, in `task_ids` order.
/// `scans` must be sorted by stamp (the readers do this).
pub fn select_scan_indices(
    scans: &[(f64, Scan)],
    task_ids: &[String],
    by: &StationTiming,
) -> Result<Vec<usize>, BagError> {
    if scans.is_empty() {
        return Err(BagError::NoScans {
            what: "the bag".into(),
        });
    }
    match by {
        StationTiming::Csv(path) => {
            let rows = read_stations_csv(path)?;
            indices_from_times(scans, task_ids, &rows, path)
        }
        StationTiming::Stops(params) => {
            let stops = detect_stops(scans, params);
            if stops.len() != task_ids.len() {
                return Err(BagError::StopCount {
                    found: stops.len(),
                    tasks: task_ids.len(),
                    min_still_s: params.min_duration_s,
                });
            }
            Ok(stops.iter().map(|s| s.middle).collect())
        }
    }
}

/// Matches CSV rows to tasks and each time to the last scan at or before it.
pub fn indices_from_times(
    scans: &[(f64, Scan)],
    task_ids: &[String],
    rows: &[StationTime],
    path: &Path,
) -> Result<Vec<usize>, BagError> {
    let err = |line: usize, reason: String| BagError::Stations {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let by_id: HashMap<&str, &StationTime> = rows.iter().map(|r| (r.task_id.as_str(), r)).collect();
    if let Some(r) = rows.iter().find(|r| !task_ids.contains(&r.task_id)) {
        return Err(err(
            r.line,
            format!(
                "unknown task `{}` (tasks: {})",
                r.task_id,
                task_ids.join(", ")
            ),
        ));
    }
    task_ids
        .iter()
        .map(|id| {
            let r = by_id
                .get(id.as_str())
                .ok_or_else(|| BagError::StationMissing {
                    path: path.to_path_buf(),
                    task: id.clone(),
                })?;
            let after = scans.partition_point(|(t, _)| *t <= r.time);
            after.checked_sub(1).ok_or_else(|| {
                err(
                    r.line,
                    format!(
                        "no scan at or before time {} s for task `{id}` (the first scan is at {} s)",
                        r.time, scans[0].0
                    ),
                )
            })
        })
        .collect()
}

/// One scan per task, chosen by a `stations.csv` or by the order of stops
/// (see the module doc). `scans` must be sorted by stamp.
pub fn scans_for_tasks(
    scans: &[(f64, Scan)],
    task_ids: &[String],
    by: &StationTiming,
) -> Result<Vec<Scan>, BagError> {
    Ok(select_scan_indices(scans, task_ids, by)?
        .into_iter()
        .map(|i| scans[i].1.clone())
        .collect())
}
