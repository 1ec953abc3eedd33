//! `report`: what a site engineer reads — the JSON report, the terminal table,
//! and the HTML page with one SVG picture per station.

mod as_built;
pub(crate) mod foxglove;
mod html;
mod locate;
mod log;
mod svg;

pub use as_built::{
    AS_BUILT_LAYER, AsBuiltReport, as_built_outline, write_as_built_dxf, write_as_built_json,
};
pub use foxglove::{McapCounts, McapError, RunMcap, TrackMcapCounts, write_mcap, write_track_mcap};
pub use html::{
    FULL_PAGE_MAX_STATIONS, INLINE_PICTURES_MAX_BYTES, SUMMARY_PICTURES, write_html,
    write_html_with,
};
pub use log::{LogError, RunHeader, RunLog, read_log};
pub use svg::station_svg;

use crate::pipeline::StationRecord;
use crate::verify::Verdict;
use serde::{Deserialize, Serialize};
use std::fmt::Write;

/// Verdict counts.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Stations run.
    pub stations: usize,
    /// PASS.
    pub pass: usize,
    /// FAIL.
    pub fail: usize,
    /// DEGRADED.
    pub degraded: usize,
    /// LOST.
    pub lost: usize,
}

impl Summary {
    /// Counts the verdicts of `records`.
    pub fn of(records: &[StationRecord]) -> Summary {
        let mut s = Summary {
            stations: records.len(),
            ..Default::default()
        };
        for r in records {
            match r.verdict {
                Verdict::Pass => s.pass += 1,
                Verdict::Fail => s.fail += 1,
                Verdict::Degraded => s.degraded += 1,
                Verdict::Lost => s.lost += 1,
            }
        }
        s
    }
}

/// `report.json`: the run and every station's numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// plansight version that wrote it.
    pub plansight: String,
    /// The task file.
    pub task_file: String,
    /// The drawing.
    pub plan: String,
    /// Random seed of the simulator.
    pub seed: u64,
    /// Where the scans came from.
    pub source: String,
    /// Placement tolerance: position (mm), heading (°).
    pub tolerance: [f64; 2],
    /// Verdict counts.
    pub summary: Summary,
    /// Per station, in sequence order.
    pub stations: Vec<StationRecord>,
    /// The walls as built, over the whole run (`[tolerance] wall_mm` > 0).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub as_built: Vec<crate::verify::AsBuiltWall>,
}

fn mm(v: f64) -> String {
    format!("{:.1}", v * 1000.0)
}

/// The terminal table: one row per station.
pub fn summary_table(report: &RunReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<8} {:<8} {:>4}  {:<9} {:>8} {:>8}  {:>24}  {:<10} notes",
        "task",
        "station",
        "cond",
        "verdict",
        "err mm",
        "err °",
        "correction (fwd, left, turn)",
        "reflectors"
    );
    for r in &report.stations {
        let (err, errd) = match r.error_to_plan {
            Some(e) => (mm(e[0].hypot(e[1])), format!("{:.3}", e[2].to_degrees())),
            None => ("-".into(), "-".into()),
        };
        let corr = match r.correction {
            Some(c) if r.verdict != Verdict::Pass => {
                format!(
                    "{} mm, {} mm, {:.3}°",
                    mm(c.dx),
                    mm(c.dy),
                    c.dtheta.to_degrees()
                )
            }
            _ => "-".into(),
        };
        let refl = format!(
            "{}/{}",
            r.reflectors_used.len(),
            r.reflectors_predicted.len()
        );
        let _ = writeln!(
            s,
            "{:<8} {:<8} {:>4}  {:<9} {:>8} {:>8}  {:>28}  {:<10} {}",
            r.task,
            r.station.as_deref().unwrap_or("-"),
            r.condition,
            r.verdict.name(),
            err,
            errd,
            corr,
            refl,
            r.reasons
                .iter()
                .cloned()
                .chain(r.notes.iter().map(|n| format!("note: {n}")))
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    let m = &report.summary;
    let _ = writeln!(
        s,
        "\n{} stations: {} PASS, {} FAIL, {} DEGRADED, {} LOST (tolerance {} mm, {}°)",
        m.stations, m.pass, m.fail, m.degraded, m.lost, report.tolerance[0], report.tolerance[1]
    );
    s
}
