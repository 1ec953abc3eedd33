//! Draws `docs/check-hidden-corner.svg`, the README's picture of `plansight
//! check` and `advise`: the hidden-corner site at task T3, its stations coloured
//! by verdict, the reflectors the corridor hides, and the advised reflector.
//!
//! ```text
//! cargo run --example check_picture
//! ```
//!
//! Plain SVG text (no extra crate): a few rectangles, circles and labels.

use plansight::check::{AdviseParams, Verdict, advise, check_project};
use plansight::geom::Point;
use plansight::plan::Geometry;
use plansight::sequence::Project;
use std::fmt::Write;
use std::path::Path;
use std::process::ExitCode;

/// Pixels per metre, and the margin around the drawing extents (px).
const SCALE: f64 = 60.0;
const MARGIN: f64 = 30.0;

fn main() -> ExitCode {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let project = match Project::load(root.join("tasks/hidden-corner.toml")) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("check_picture: {e}");
            return ExitCode::from(2);
        }
    };
    let svg = match picture(&project) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("check_picture: {e}");
            return ExitCode::from(2);
        }
    };
    let out = root.join("docs/check-hidden-corner.svg");
    if let Err(e) =
        std::fs::create_dir_all(root.join("docs")).and_then(|_| std::fs::write(&out, svg))
    {
        eprintln!("check_picture: {}: {e}", out.display());
        return ExitCode::from(2);
    }
    println!("wrote {}", out.display());
    ExitCode::SUCCESS
}

fn picture(p: &Project) -> Result<String, Box<dyn std::error::Error>> {
    let report = check_project(p);
    let advice = advise(p, &AdviseParams::default())?;
    let e = &p.plan.extents;
    let (w, h) = (
        e.size().x * SCALE + 2.0 * MARGIN,
        e.size().y * SCALE + 2.0 * MARGIN + 40.0,
    );
    let px = |q: &Point| {
        (
            MARGIN + (q.x - e.min.x) * SCALE,
            MARGIN + 40.0 + (e.max.y - q.y) * SCALE,
        )
    };
    let mut s = String::new();
    writeln!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="sans-serif" font-size="13">"##
    )?;
    writeln!(s, r##"<rect width="100%" height="100%" fill="#ffffff"/>"##)?;
    let bad = report
        .tasks
        .iter()
        .position(|t| t.verdict == Verdict::Unlocalizable);
    let k = bad.unwrap_or(0);
    writeln!(
        s,
        r##"<text x="{MARGIN}" y="22" font-size="15">hidden corner, task {}: {} — advised: {}</text>"##,
        report.tasks[k].task,
        report.tasks[k].verdict.name(),
        advice
            .positions
            .iter()
            .map(|a| format!("{} at ({:.2}, {:.2}) m", a.id, a.x, a.y))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    let standing = p.standing_at(k);
    let polygon = |s: &mut String, g: &Geometry, style: &str| -> std::fmt::Result {
        if let Geometry::Polyline { points, .. } = g {
            let pts: Vec<String> = points
                .iter()
                .map(|q| {
                    let (x, y) = px(q);
                    format!("{x:.1},{y:.1}")
                })
                .collect();
            writeln!(s, r##"<polygon points="{}" {style}/>"##, pts.join(" "))?;
        }
        Ok(())
    };
    for f in &p.plan.fixed {
        polygon(&mut s, &f.geometry, r##"fill="#9e9e9e""##)?;
    }
    for (i, wall) in p.plan.walls.iter().enumerate() {
        let style = if standing.contains(&i) {
            r##"fill="#424242""##
        } else {
            r##"fill="none" stroke="#9e9e9e" stroke-dasharray="4 3""##
        };
        polygon(&mut s, &wall.geometry, style)?;
    }
    // Sight lines from the failing station to the reflectors it cannot see.
    let st = Point::from(p.tasks[k].planned.translation.vector);
    let (sx, sy) = px(&st);
    for r in &p.plan.reflectors {
        let (x, y) = px(&r.center);
        if !report.tasks[k].reflectors_visible.contains(&r.id) {
            writeln!(
                s,
                r##"<line x1="{sx:.1}" y1="{sy:.1}" x2="{x:.1}" y2="{y:.1}" stroke="#e53935" stroke-dasharray="2 4"/>"##
            )?;
        }
    }
    for r in &p.plan.reflectors {
        let (x, y) = px(&r.center);
        writeln!(
            s,
            r##"<circle cx="{x:.1}" cy="{y:.1}" r="6" fill="#1e88e5"/>"##
        )?;
        writeln!(
            s,
            r##"<text x="{:.1}" y="{:.1}">{}</text>"##,
            x + 8.0,
            y - 6.0,
            r.id
        )?;
    }
    for a in &advice.positions {
        let (x, y) = px(&Point::new(a.x, a.y));
        writeln!(
            s,
            r##"<circle cx="{x:.1}" cy="{y:.1}" r="7" fill="#fb8c00" stroke="#000"/>"##
        )?;
        writeln!(
            s,
            r##"<text x="{:.1}" y="{:.1}">{} (advised)</text>"##,
            x - 40.0,
            y - 12.0,
            a.id
        )?;
    }
    for (t, task) in report.tasks.iter().zip(&p.tasks) {
        let (x, y) = px(&Point::from(task.planned.translation.vector));
        let colour = match t.verdict {
            Verdict::Ok => "#43a047",
            Verdict::Marginal => "#fdd835",
            Verdict::Unlocalizable => "#e53935",
        };
        writeln!(
            s,
            r##"<rect x="{:.1}" y="{:.1}" width="12" height="12" fill="{colour}"/>"##,
            x - 6.0,
            y - 6.0
        )?;
        writeln!(
            s,
            r##"<text x="{:.1}" y="{:.1}">{} {}</text>"##,
            x + 9.0,
            y + 16.0,
            t.task,
            t.verdict.name()
        )?;
    }
    writeln!(
        s,
        r##"<text x="{MARGIN}" y="{:.0}" font-size="11">dark: walls standing at {}; dashed: built later; grey: columns; blue: reflectors; red dots: sight lines the corridor blocks</text>"##,
        h - 8.0,
        report.tasks[k].task
    )?;
    s.push_str("</svg>\n");
    Ok(s)
}
