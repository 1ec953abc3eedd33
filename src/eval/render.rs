//! The evaluation as a terminal table and as CSV (one row per station × method).

use super::{EvalReport, EvalRow};
use std::fmt::Write;

/// The CSV columns, the same names as [`EvalRow`]'s JSON fields.
const COLUMNS: [&str; 15] = [
    "task",
    "station",
    "condition",
    "method",
    "runs",
    "with_pose",
    "position_mean_mm",
    "position_median_mm",
    "position_p95_mm",
    "heading_mean_deg",
    "heading_median_deg",
    "heading_p95_deg",
    "median_time_ms",
    "median_iterations",
    "median_passes",
];

/// The CSV header line (without the newline).
pub fn csv_header() -> String {
    COLUMNS.join(",")
}

/// A CSV field, quoted when it holds a comma, quote or line break (RFC 4180).
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// A number with enough digits to read back what the JSON holds to within
/// display precision; empty when absent.
fn num(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.6}")).unwrap_or_default()
}

/// `eval.csv`: the header, then one line per station × method.
pub fn render_csv(report: &EvalReport) -> String {
    let mut s = csv_header() + "\n";
    for r in &report.rows {
        let cells = [
            field(&r.task),
            field(r.station.as_deref().unwrap_or("")),
            r.condition.to_string(),
            field(&r.method),
            r.runs.to_string(),
            r.with_pose.to_string(),
            num(r.position_mean_mm),
            num(r.position_median_mm),
            num(r.position_p95_mm),
            num(r.heading_mean_deg),
            num(r.heading_median_deg),
            num(r.heading_p95_deg),
            num(r.median_time_ms),
            num(r.median_iterations),
            num(r.median_passes),
        ];
        s += &cells.join(",");
        s.push('\n');
    }
    s
}

fn cell(v: Option<f64>, decimals: usize) -> String {
    v.map_or("-".into(), |x| format!("{x:.decimals$}"))
}

fn line(s: &mut String, r: &EvalRow, first: bool) {
    let (task, station, cond) = if first {
        (
            r.task.as_str(),
            r.station.as_deref().unwrap_or("-"),
            r.condition.to_string(),
        )
    } else {
        ("", "", String::new())
    };
    let _ = writeln!(
        s,
        "{:<6} {:<7} {:>4}  {:<11} {:>7}  {:>7} {:>7} {:>7}  {:>6} {:>6} {:>6}  {:>9} {:>5} {:>6}",
        task,
        station,
        cond,
        r.method,
        format!("{}/{}", r.with_pose, r.runs),
        cell(r.position_mean_mm, 2),
        cell(r.position_median_mm, 2),
        cell(r.position_p95_mm, 2),
        cell(r.heading_mean_deg, 3),
        cell(r.heading_median_deg, 3),
        cell(r.heading_p95_deg, 3),
        cell(r.median_time_ms, 3),
        cell(r.median_iterations, 0),
        cell(r.median_passes, 0),
    );
}

/// The terminal table: a block per station, a line per method.
pub fn render_table(report: &EvalReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<6} {:<7} {:>4}  {:<11} {:>7}  {:>23}  {:>20}  {:>22}",
        "", "", "", "", "", "position error, mm", "heading error, °", "median"
    );
    let _ = writeln!(
        s,
        "{:<6} {:<7} {:>4}  {:<11} {:>7}  {:>7} {:>7} {:>7}  {:>6} {:>6} {:>6}  {:>9} {:>5} {:>6}",
        "task",
        "station",
        "cond",
        "method",
        "poses",
        "mean",
        "median",
        "p95",
        "mean",
        "median",
        "p95",
        "time, ms",
        "iter",
        "passes"
    );
    for task in &report.tasks {
        let mut first = true;
        for r in report.rows.iter().filter(|r| &r.task == task) {
            line(&mut s, r, first);
            first = false;
        }
    }
    let _ = writeln!(
        s,
        "\n{} runs from seed {}, true poses up to {:.1} mm and {:.3}° off the plan; \
         errors against the simulator's truth.\n\
         all-icp, all-kdt-icp and gb-kdt-icp match the previous station's scan and do not run \
         at the first; malobal and fused times are their whole chain (sources + fusion).",
        report.runs, report.seed, report.max_offset_mm, report.max_heading_deg
    );
    let c = &report.clutter;
    if c.items_requested == 0 && !c.fence {
        let _ = writeln!(
            s,
            "Site clutter: none (the drawing's walls, reflectors and fixed structures only)."
        );
    } else {
        let kinds: Vec<String> = c.kinds.iter().map(|(k, n)| format!("{n} {k}")).collect();
        let _ = writeln!(
            s,
            "Site clutter (layout seed {}): {} of {} items placed ({}){}.",
            c.seed,
            c.items_placed,
            c.items_requested,
            if kinds.is_empty() {
                "none".into()
            } else {
                kinds.join(", ")
            },
            match c.fence_size_m {
                Some([w, d]) => format!(", a {w:.1} m × {d:.1} m hoarding (room) around the site"),
                None => String::new(),
            }
        );
    }
    if !report.stations.is_empty() {
        let _ = writeln!(
            s,
            "Building points per scan (returns the prediction labels as built walls; \
             gb-kdt-icp matches those on faces the previous station saw too, \
             all-kdt-icp every return), mean over the runs:"
        );
        for st in &report.stations {
            let _ = writeln!(
                s,
                "  {:<6} {:>7.0} of {:>5.0} returns  {:>5.1} %   {:>5.0} on faces seen before",
                st.task,
                st.building_points_mean,
                st.returns_mean,
                100.0 * st.building_fraction,
                st.matched_building_points_mean
            );
        }
    }
    s
}
