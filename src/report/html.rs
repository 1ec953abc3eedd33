//! `report.html`: one page with the verdict table and every station's
//! picture; a summary on a long sequence ([`FULL_PAGE_MAX_STATIONS`]).

use super::{RunReport, station_svg};
use crate::lidar::Scan;
use crate::pipeline::StationRecord;
use crate::sequence::Project;
use crate::verify::Verdict;
use std::fmt::Write;
use std::path::{Path, PathBuf};

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Station pictures larger than this in total are linked from the page
/// rather than put in it, bytes.
pub const INLINE_PICTURES_MAX_BYTES: usize = 16 << 20;

/// Above this many stations the page is a summary (a long sequence's page
/// of every station would be hundreds of MB, and drawing a picture per
/// station took longer than the run's stepping): the verdict table lists
/// only the stations that did not pass, the first [`SUMMARY_PICTURES`] of
/// them get their panel and picture, and the predicted-accuracy strip is
/// left to `plansight check`. report.json and run.mcap keep every station.
pub const FULL_PAGE_MAX_STATIONS: usize = 500;

/// Panels (picture and methods) on a summary page.
pub const SUMMARY_PICTURES: usize = 50;

/// Writes `report.html` and one `stationNN-<id>.svg` per station into `dir`;
/// returns the paths written. `scans[k]` is station k's scan, when known.
/// The pictures are in the page up to [`INLINE_PICTURES_MAX_BYTES`] in
/// total, linked beyond.
pub fn write_html(
    dir: &Path,
    project: &Project,
    report: &RunReport,
    scans: &[Option<Scan>],
) -> std::io::Result<Vec<PathBuf>> {
    write_html_with(
        dir,
        project,
        report,
        &|k| scans.get(k).cloned().flatten(),
        INLINE_PICTURES_MAX_BYTES,
    )
}

/// [`write_html`] with each station's scan fetched when its picture is drawn
/// (`scan_of(k)`, e.g. read again from the scan source, so a long run need
/// not keep them all), and the pictures in the page up to `inline_max_bytes`
/// in total (0: always linked).
pub fn write_html_with(
    dir: &Path,
    project: &Project,
    report: &RunReport,
    scan_of: &dyn Fn(usize) -> Option<Scan>,
    inline_max_bytes: usize,
) -> std::io::Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let mut h = String::new();
    write_head(&mut h, report);
    let summary = report.stations.len() > FULL_PAGE_MAX_STATIONS;
    let panels: Vec<&StationRecord> = if summary {
        let shown = (report.stations.iter()).filter(|r| r.verdict != Verdict::Pass);
        shown.take(SUMMARY_PICTURES).collect()
    } else {
        report.stations.iter().collect()
    };
    if summary {
        let not_passed = (report.stations.iter())
            .filter(|r| r.verdict != Verdict::Pass)
            .count();
        let _ = writeln!(
            h,
            "<p class=\"note\">A summary of {} stations (more than {FULL_PAGE_MAX_STATIONS}): the table lists the {not_passed} that did not pass, \
             and the first {} of them have their picture below. report.json and run.mcap hold every station; \
             <code>plansight check</code> predicts the accuracy at each task.</p>",
            report.stations.len(),
            panels.len()
        );
        write_verdict_table(
            &mut h,
            report
                .stations
                .iter()
                .filter(|r| r.verdict != Verdict::Pass),
        );
    } else {
        write_check_strip(&mut h, project);
        write_verdict_table(&mut h, report.stations.iter());
    }
    write_as_built(&mut h, project, report);
    // The pictures go in the page while they are small in total: a single
    // file to mail. A big site's pictures (hundreds of stations over
    // thousands of walls: 300 kB each) are linked instead and load as they
    // scroll into view; a 300 MB page would not open.
    let (mut pictures, inline_bytes) = write_pictures(
        dir,
        project,
        &panels,
        scan_of,
        inline_max_bytes,
        &mut written,
    )?;
    let inline = inline_bytes <= inline_max_bytes;
    if !inline {
        let _ = writeln!(
            h,
            "<p class=\"note\">The {} station pictures ({:.0} MB) are linked files beside this page, not part of it.</p>",
            pictures.len(),
            inline_bytes as f64 / 1e6
        );
    }
    for (r, (name, svg)) in panels.iter().zip(&mut pictures) {
        let picture = match svg.take() {
            Some(svg) if inline => svg,
            _ => format!(
                "<a href=\"{0}\"><img src=\"{0}\" loading=\"lazy\" width=\"900\" alt=\"station picture {0}\"></a>",
                esc(name)
            ),
        };
        write_panel(&mut h, r, &picture);
    }
    h.push_str("</body></html>\n");
    let path = dir.join("report.html");
    std::fs::write(&path, h)?;
    written.push(path);
    Ok(written)
}

/// The page's head (title, style) and the run's summary paragraph.
fn write_head(h: &mut String, report: &RunReport) {
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>plansight — {}</title>\n<style>\
         body{{font-family:sans-serif;margin:2em;color:#222}} table{{border-collapse:collapse}} \
         td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}} td.l,th.l{{text-align:left}} \
         .note{{color:#666}} \
         .PASS{{color:#2ca02c}} .FAIL,.LOST{{color:#d62728;font-weight:bold}} .DEGRADED{{color:#ff7f0e;font-weight:bold}} \
         section.panel{{margin:2em 0;border-top:2px solid #eee}}</style></head><body>\n",
        esc(&report.task_file)
    );
    let s = &report.summary;
    let _ = write!(
        h,
        "<h1>plansight placement report</h1>\n<p>Task file <code>{}</code>, drawing <code>{}</code>, scans: {}, seed {}. \
         Tolerance {} mm, {}°.</p>\n<p><b>{} stations: {} PASS, {} FAIL, {} DEGRADED, {} LOST.</b></p>\n",
        esc(&report.task_file),
        esc(&report.plan),
        esc(&report.source),
        report.seed,
        report.tolerance[0],
        report.tolerance[1],
        s.stations,
        s.pass,
        s.fail,
        s.degraded,
        s.lost
    );
}

/// The pre-construction check (predicted accuracy) as a strip along the sequence.
fn write_check_strip(h: &mut String, project: &Project) {
    let check = crate::check::check_project(project);
    h.push_str("<h2>Predicted accuracy along the sequence</h2>\n<div id=\"check-strip\" style=\"display:flex;gap:2px\">");
    for t in &check.tasks {
        let colour = match t.verdict {
            crate::check::Verdict::Ok => "#2ca02c",
            crate::check::Verdict::Marginal => "#ff7f0e",
            crate::check::Verdict::Unlocalizable => "#d62728",
        };
        let sig = |v: Option<f64>| v.map_or("free".to_string(), |v| format!("{v:.2}"));
        let _ = write!(
            h,
            "<div class=\"check\" title=\"{}: {} — σx {} mm, σy {} mm, σθ {}°\" style=\"flex:1;background:{colour};color:white;padding:4px;text-align:center;font-size:12px\">{}<br>{}</div>",
            esc(&t.task),
            t.verdict.name(),
            sig(t.sigma_x_mm),
            sig(t.sigma_y_mm),
            sig(t.sigma_theta_deg),
            esc(&t.task),
            t.verdict.name()
        );
    }
    h.push_str("</div>\n");
}

/// The verdict table: one row per station of `stations`, its task linked to
/// its panel.
fn write_verdict_table<'r>(h: &mut String, stations: impl Iterator<Item = &'r StationRecord>) {
    h.push_str(
        "<table id=\"verdicts\"><tr><th class=\"l\">task</th><th class=\"l\">station</th><th>condition</th>\
         <th class=\"l\">verdict</th><th>error [mm]</th><th>error [°]</th><th>correction fwd, left [mm], turn [°]</th>\
         <th class=\"l\">reflectors used</th><th class=\"l\">walls used</th><th class=\"l\">reasons</th></tr>\n",
    );
    for r in stations {
        let (e, ed) = r
            .error_to_plan
            .map(|e| {
                (
                    format!("{:.1}", e[0].hypot(e[1]) * 1000.0),
                    format!("{:.3}", e[2].to_degrees()),
                )
            })
            .unwrap_or(("-".into(), "-".into()));
        let c = r
            .correction
            .map(|c| {
                format!(
                    "{:.1}, {:.1}, {:.3}",
                    c.dx * 1000.0,
                    c.dy * 1000.0,
                    c.dtheta.to_degrees()
                )
            })
            .unwrap_or("-".into());
        let _ = writeln!(
            h,
            "<tr><td class=\"l\"><a href=\"#task-{}\">{}</a></td><td class=\"l\">{}</td><td>{}</td><td class=\"l {}\">{}</td>\
             <td>{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td></tr>",
            esc(&r.task),
            esc(&r.task),
            esc(r.station.as_deref().unwrap_or("-")),
            r.condition,
            r.verdict.name(),
            r.verdict.name(),
            e,
            ed,
            c,
            esc(&r.reflectors_used.join(", ")),
            esc(&r.walls_used.len().to_string()),
            reasons_and_notes(r)
        );
    }
    h.push_str("</table>\n");
}

/// The walls as built: a site picture with the offsets exaggerated and a
/// table, when walls were measured.
fn write_as_built(h: &mut String, project: &Project, report: &RunReport) {
    let walls = &report.as_built;
    if walls.is_empty() {
        return;
    }
    let beyond = walls.iter().filter(|w| !w.within_tolerance).count();
    let _ = writeln!(
        h,
        "<h2 id=\"as-built\">Walls as built</h2>\n<p>{} walls and fixed structures measured, {beyond} beyond the tolerance ({} mm, {}°). \
         Offsets drawn <b>{:.0}× exaggerated</b>: green within tolerance, red beyond; the drawing in grey. \
         Also in as-built.json and as-built.dxf (layer AS-BUILT).</p>",
        walls.len(),
        project.tolerance.wall_mm,
        project.tolerance.wall_deg,
        super::as_built::EXAGGERATION
    );
    h.push_str(&super::as_built::as_built_svg(project, walls, 900.0));
    h.push_str(
        "<table id=\"as-built-walls\"><tr><th class=\"l\">wall</th><th class=\"l\">layer</th><th>offset [mm]</th><th>rotation [°]</th>\
         <th>along [mm]</th><th>thickness [mm]</th><th class=\"l\">stations</th><th class=\"l\">verdict</th></tr>\n",
    );
    let opt = |v: Option<f64>, s: Option<f64>, digits: usize| match (v, s) {
        (Some(v), Some(s)) => format!("{v:+.digits$} ± {s:.digits$}"),
        _ => "–".to_string(),
    };
    for w in walls {
        let verdict = match (w.within_tolerance, w.left_out) {
            (_, true) => "<span class=\"FAIL\">off-plan, left out</span>",
            (true, _) => "within",
            (false, _) => "<span class=\"FAIL\">beyond tolerance</span>",
        };
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{:+.1} ± {:.1}</td><td>{:+.3} ± {:.3}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td><td class=\"l\">{verdict}</td></tr>",
            esc(&w.id),
            esc(&w.layer),
            w.offset_mm,
            w.offset_sigma_mm,
            w.rotation_deg,
            w.rotation_sigma_deg,
            opt(w.along_mm, w.along_sigma_mm, 1),
            opt(w.thickness_mm, w.thickness_sigma_mm, 1),
            esc(&w.stations.join(" ")),
        );
    }
    h.push_str("</table>\n");
}

/// A station picture's file name, and its SVG while it is kept for the page.
type Picture = (String, Option<String>);

/// Writes the SVG file of each station of `stations` into `dir` (appending
/// its path to `written`); returns each picture's file name with its SVG
/// while it is kept for the page, and the pictures' total size in bytes.
fn write_pictures(
    dir: &Path,
    project: &Project,
    stations: &[&StationRecord],
    scan_of: &dyn Fn(usize) -> Option<Scan>,
    inline_max_bytes: usize,
    written: &mut Vec<PathBuf>,
) -> std::io::Result<(Vec<Picture>, usize)> {
    let mut pictures: Vec<Picture> = Vec::with_capacity(stations.len());
    let mut inline_bytes = 0usize;
    for r in stations {
        let svg = station_svg(project, r, scan_of(r.index).as_ref());
        let name = format!("station{:02}-{}.svg", r.index + 1, sanitize(&r.task));
        let path = dir.join(&name);
        std::fs::write(&path, &svg)?;
        written.push(path);
        let was_inline = inline_bytes <= inline_max_bytes;
        inline_bytes = inline_bytes.saturating_add(svg.len());
        let inline = inline_bytes <= inline_max_bytes;
        if was_inline && !inline {
            // Over budget: every picture is linked, none is kept.
            pictures.iter_mut().for_each(|p| p.1 = None);
        }
        pictures.push((name, inline.then_some(svg)));
    }
    Ok((pictures, inline_bytes))
}

/// One station's panel: its heading, `picture` (inline SVG or a link), the
/// methods' table and the as-built deviations.
fn write_panel(h: &mut String, r: &StationRecord, picture: &str) {
    let _ = write!(
        h,
        "<section class=\"panel\" id=\"task-{}\"><h2>Task {} — <span class=\"{}\">{}</span></h2>\n{}\n",
        esc(&r.task),
        esc(&r.task),
        r.verdict.name(),
        r.verdict.name(),
        picture
    );
    h.push_str("<table><tr><th class=\"l\">method</th><th class=\"l\">status</th><th>x [m]</th><th>y [m]</th><th>θ [°]</th><th>time [ms]</th><th>error to truth [mm]</th></tr>\n");
    for m in &r.methods {
        let (x, y, t) = m
            .pose
            .map(|p| {
                (
                    format!("{:.4}", p.x),
                    format!("{:.4}", p.y),
                    format!("{:.3}", p.theta.to_degrees()),
                )
            })
            .unwrap_or(("-".into(), "-".into(), "-".into()));
        let et = m
            .error_to_truth
            .map(|e| format!("{:.2}", e[0] * 1000.0))
            .unwrap_or("-".into());
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{x}</td><td>{y}</td><td>{t}</td><td>{:.2}</td><td>{et}</td></tr>",
            esc(&m.method),
            esc(&m.status.to_string()),
            m.time_ms
        );
    }
    h.push_str("</table>\n");
    if !r.as_built.is_empty() {
        h.push_str("<p>As-built: ");
        h.push_str(&as_built_text(r));
        h.push_str("</p>\n");
    }
    h.push_str("</section>\n");
}

/// The station's as-built deviations, one per wall, `; `-separated.
fn as_built_text(r: &StationRecord) -> String {
    let parts: Vec<String> = r
        .as_built
        .iter()
        .map(|d| {
            format!(
                "wall {} {:+.1} mm, {:+.3}°{}",
                esc(&d.wall),
                d.offset_m * 1000.0,
                d.angle_rad.to_degrees(),
                if d.flagged {
                    " <b>OUT OF TOLERANCE</b>"
                } else {
                    ""
                }
            )
        })
        .collect();
    parts.join("; ")
}

fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The reasons for the verdict, then the notes (scan check, unexpected
/// objects) in grey: escaped HTML for one table cell.
fn reasons_and_notes(r: &StationRecord) -> String {
    let mut cell = esc(&r.reasons.join("; "));
    for n in &r.notes {
        if !cell.is_empty() {
            cell.push_str("<br>");
        }
        cell.push_str(&format!("<span class=\"note\">note: {}</span>", esc(n)));
    }
    cell
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{Runner, ScanSource};
    use crate::report::Summary;

    /// A report of `n` stations on the seed site's drawing (its tasks
    /// repeated), every third passing, from one real record.
    fn long_run(n: usize) -> (Project, RunReport) {
        let mut project =
            Project::load(concat!(env!("CARGO_MANIFEST_DIR"), "/tasks/seed-site.toml")).unwrap();
        let one = Runner::new(&project, ScanSource::simulated(0.005, 0.002), 1)
            .step(0)
            .unwrap();
        let tasks = project.tasks.clone();
        project.tasks = (0..n)
            .map(|k| {
                let mut t = tasks[k % tasks.len()].clone();
                t.id = format!("T{k}");
                t.build.clear();
                t
            })
            .collect();
        let stations: Vec<StationRecord> = (0..n)
            .map(|k| {
                let mut r = one.clone();
                (r.index, r.task) = (k, format!("T{k}"));
                r.verdict = match k % 3 {
                    0 => Verdict::Pass,
                    1 => Verdict::Degraded,
                    _ => Verdict::Lost,
                };
                r
            })
            .collect();
        let report = RunReport {
            plansight: "test".into(),
            task_file: "t.toml".into(),
            plan: "p.dxf".into(),
            seed: 1,
            source: "simulated".into(),
            tolerance: [10.0, 0.5],
            summary: Summary::of(&stations),
            stations,
            as_built: Vec::new(),
        };
        (project, report)
    }

    #[test]
    fn a_long_run_gets_a_summary_page_and_a_short_one_every_station() {
        for n in [FULL_PAGE_MAX_STATIONS, FULL_PAGE_MAX_STATIONS + 1] {
            let (project, report) = long_run(n);
            let dir = tempfile::tempdir().unwrap();
            let written = write_html_with(dir.path(), &project, &report, &|_| None, 0).unwrap();
            let page = std::fs::read_to_string(dir.path().join("report.html")).unwrap();
            let rows = page.matches("<tr><td class=\"l\"><a href=\"#task-").count();
            let panels = page.matches("<section class=\"panel\"").count();
            let not_passed = (report.stations.iter())
                .filter(|r| r.verdict != Verdict::Pass)
                .count();
            if n > FULL_PAGE_MAX_STATIONS {
                assert_eq!(
                    rows, not_passed,
                    "the table lists the stations that did not pass"
                );
                assert_eq!(panels, SUMMARY_PICTURES);
                assert!(page.contains("A summary of"));
                assert!(!page.contains("check-strip"));
                // Only the stations that did not pass are pictured.
                assert!(!page.contains("id=\"task-T0\""));
                assert!(page.contains("id=\"task-T1\""));
            } else {
                assert_eq!(rows, n);
                assert_eq!(panels, n);
                assert!(page.contains("check-strip"));
            }
            // The pictures and the page.
            assert_eq!(written.len(), panels + 1);
        }
    }
}
