//! What `track` hands over: the trajectory (TUM), its summary, the truth
//! read back for a comparison, and a plot of the error along the drive.

use super::TrackPoint;
use crate::geom::{Pose, pose, wrap_angle};
use crate::pipeline::ScanStatus;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// The tracked poses as a TUM trajectory (`time x y z qx qy qz qw`, metres,
/// drawing frame): one line per scan with a pose (LOST scans have none).
pub fn tum_text(points: &[TrackPoint]) -> String {
    let mut s = String::from("# time x y z qx qy qz qw\n");
    for p in points {
        if let Some(q) = &p.pose {
            let (sn, c) = (q.theta / 2.0).sin_cos();
            let _ = writeln!(
                s,
                "{:.6} {:.6} {:.6} 0 0 0 {sn:.9} {c:.9}",
                p.time, q.x, q.y
            );
        }
    }
    s
}

/// Reads a TUM trajectory (planar: x, y and the yaw of the quaternion);
/// `Err` names the line and what is wrong.
pub fn read_tum(path: &Path) -> Result<Vec<(f64, Pose)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Result<Vec<f64>, _> = line.split_whitespace().map(str::parse::<f64>).collect();
        match v {
            Ok(v) if v.len() == 8 && v.iter().all(|x| x.is_finite()) => {
                let (qx, qy, qz, qw) = (v[4], v[5], v[6], v[7]);
                let yaw = (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz));
                out.push((v[0], pose(v[1], v[2], wrap_angle(yaw))));
            }
            _ => {
                return Err(format!(
                    "{} line {}: expected `time x y z qx qy qz qw` (8 numbers)",
                    path.display(),
                    i + 1
                ));
            }
        }
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

/// The error of a tracked point against the truth at its time (the truth
/// pose with the nearest stamp within 1 ms): position (m), heading (rad).
pub fn error_to_truth(p: &TrackPoint, truth: &[(f64, Pose)]) -> Option<(f64, f64)> {
    let q = p.pose.as_ref()?;
    let i = truth.partition_point(|(t, _)| *t < p.time);
    let near = [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| truth.get(j))
        .min_by(|a, b| (a.0 - p.time).abs().total_cmp(&(b.0 - p.time).abs()))?;
    if (near.0 - p.time).abs() > 1e-3 {
        return None;
    }
    let t = &near.1;
    Some((
        (q.x - t.translation.x).hypot(q.y - t.translation.y),
        wrap_angle(q.theta - t.rotation.angle()),
    ))
}

/// What a tracked recording came to.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackSummary {
    /// Scans tracked.
    pub scans: usize,
    /// Scans OK.
    pub ok: usize,
    /// Scans WEAK.
    pub weak: usize,
    /// Scans DEGRADED.
    pub degraded: usize,
    /// Scans LOST.
    pub lost: usize,
    /// Share of scans OK, percent.
    pub ok_percent: f64,
    /// Median time per scan, ms.
    pub median_ms: f64,
    /// 99th percentile time per scan, ms.
    pub p99_ms: f64,
    /// Against a truth, when one was given.
    pub error: Option<ErrorSummary>,
}

/// The position and heading error against the truth over every scan with a pose.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorSummary {
    /// Scans compared.
    pub scans: usize,
    /// Position error median, mm.
    pub median_mm: f64,
    /// Position error 95th percentile, mm.
    pub p95_mm: f64,
    /// Largest position error, mm.
    pub max_mm: f64,
    /// Heading error median, degrees.
    pub heading_median_deg: f64,
}

/// `eval::percentile` at `q` (0–1), NaN when there is nothing.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    crate::eval::percentile(sorted, 100.0 * q)
}

impl TrackSummary {
    /// The summary of `points`, with errors against `truth` when given.
    pub fn of(points: &[TrackPoint], truth: Option<&[(f64, Pose)]>) -> TrackSummary {
        let count = |s: ScanStatus| points.iter().filter(|p| p.status == s).count();
        let mut ms: Vec<f64> = points.iter().map(|p| p.time_ms).collect();
        ms.sort_by(f64::total_cmp);
        let error = truth.map(|t| {
            let (mut pos, mut head): (Vec<f64>, Vec<f64>) = (points.iter())
                .filter_map(|p| error_to_truth(p, t))
                .map(|(e, h)| (e * 1000.0, h.abs().to_degrees()))
                .unzip();
            pos.sort_by(f64::total_cmp);
            head.sort_by(f64::total_cmp);
            ErrorSummary {
                scans: pos.len(),
                median_mm: quantile(&pos, 0.5),
                p95_mm: quantile(&pos, 0.95),
                max_mm: pos.last().copied().unwrap_or(f64::NAN),
                heading_median_deg: quantile(&head, 0.5),
            }
        });
        let ok = count(ScanStatus::Ok);
        TrackSummary {
            scans: points.len(),
            ok,
            weak: count(ScanStatus::Weak),
            degraded: count(ScanStatus::Degraded),
            lost: count(ScanStatus::Lost),
            ok_percent: 100.0 * ok as f64 / points.len().max(1) as f64,
            median_ms: quantile(&ms, 0.5),
            p99_ms: quantile(&ms, 0.99),
            error,
        }
    }

    /// A few lines for the terminal.
    pub fn render_text(&self) -> String {
        let mut s = format!(
            "{} scans: {} OK ({:.1} %), {} WEAK, {} DEGRADED, {} LOST\ntime per scan: median {:.2} ms, p99 {:.2} ms\n",
            self.scans,
            self.ok,
            self.ok_percent,
            self.weak,
            self.degraded,
            self.lost,
            self.median_ms,
            self.p99_ms
        );
        if let Some(e) = &self.error {
            let _ = writeln!(
                s,
                "error against the truth ({} scans): position median {:.2} mm, p95 {:.2} mm, max {:.2} mm; heading median {:.4}°",
                e.scans, e.median_mm, e.p95_mm, e.max_mm, e.heading_median_deg
            );
        }
        s
    }
}

/// An SVG plot along the drive: the position 1σ the tracker reports and,
/// with a truth, the position error (mm, log scale), over a band of the
/// scans' status.
pub fn track_svg(points: &[TrackPoint], truth: Option<&[(f64, Pose)]>) -> String {
    use svg::Document;
    use svg::node::element::{Line, Polyline, Rectangle, Text};
    let (w, h, left, top, band) = (900.0, 370.0, 60.0, 30.0, 12.0);
    let plot_h = h - top - 80.0 - band;
    let (t0, t1) = match (points.first(), points.last()) {
        (Some(a), Some(b)) if b.time > a.time => (a.time, b.time),
        _ => (0.0, 1.0),
    };
    let x = |t: f64| left + (t - t0) / (t1 - t0) * (w - left - 20.0);
    // log10 mm from 0.01 mm to 1 m.
    let (lo, hi) = (-2.0, 3.0);
    let y = |mm: f64| top + (hi - mm.max(1e-3).log10().clamp(lo, hi)) / (hi - lo) * plot_h;
    let mut doc = Document::new()
        .set("viewBox", (0, 0, w, h))
        .set("width", w)
        .set("height", h)
        .set("font-family", "sans-serif")
        .set("font-size", 11);
    for d in [-2, -1, 0, 1, 2, 3] {
        let yy = y(10f64.powi(d));
        doc = doc
            .add(
                Line::new()
                    .set("x1", left)
                    .set("x2", w - 20.0)
                    .set("y1", yy)
                    .set("y2", yy)
                    .set("stroke", "#ddd"),
            )
            .add(
                Text::new(format!("{}", 10f64.powi(d)))
                    .set("x", left - 6.0)
                    .set("y", yy + 4.0)
                    .set("text-anchor", "end"),
            );
    }
    let sigma = column_max(
        (points.iter()).filter_map(|p| {
            p.covariance
                .map(|c| (x(p.time), (c[0][0] + c[1][1]).sqrt() * 1000.0))
        }),
        &y,
    );
    let poly = |pts: &[(f64, f64)], colour: &str, width: f64| {
        let s: Vec<String> = pts.iter().map(|(a, b)| format!("{a:.1},{b:.1}")).collect();
        Polyline::new()
            .set("points", s.join(" "))
            .set("fill", "none")
            .set("stroke", colour)
            .set("stroke-width", width)
    };
    let mut legend = Vec::new();
    if let Some(t) = truth {
        let err = column_max(
            (points.iter())
                .filter_map(|p| error_to_truth(p, t).map(|(e, _)| (x(p.time), e * 1000.0))),
            &y,
        );
        doc = doc.add(poly(&err, "#d62728", 0.8));
        legend.push(("#d62728", "position error against the truth"));
    }
    // The reported σ on top: the error should stay around and below it.
    doc = doc.add(poly(&sigma, "#1f77b4", 2.0));
    legend.push(("#1f77b4", "reported position 1σ (√(σx² + σy²))"));
    let band_y = top + plot_h + 6.0;
    // One rectangle per run of scans with the same status.
    let mut i = 0;
    while i < points.len() {
        let status = points[i].status;
        let j = (i..points.len())
            .find(|&j| points[j].status != status)
            .unwrap_or(points.len());
        let colour = match status {
            ScanStatus::Ok => "#2ca02c",
            ScanStatus::Weak => "#ffbf00",
            ScanStatus::Degraded => "#ff7f0e",
            ScanStatus::Lost => "#d62728",
        };
        let (a, b) = (x(points[i].time), x(points[j - 1].time));
        doc = doc.add(
            Rectangle::new()
                .set("x", a)
                .set("y", band_y)
                .set("width", (b - a).max(1.5))
                .set("height", band)
                .set("fill", colour),
        );
        i = j;
    }
    for (i, (c, label)) in legend.iter().enumerate() {
        let lx = left + 10.0 + i as f64 * 260.0;
        doc = doc
            .add(
                Line::new()
                    .set("x1", lx)
                    .set("x2", lx + 20.0)
                    .set("y1", h - 12.0)
                    .set("y2", h - 12.0)
                    .set("stroke", *c)
                    .set("stroke-width", 2),
            )
            .add(Text::new(*label).set("x", lx + 26.0).set("y", h - 8.0));
    }
    let step = nice_step((t1 - t0) / 8.0);
    let mut tick = 0.0;
    while t0 + tick <= t1 {
        let xx = x(t0 + tick);
        doc = doc
            .add(
                Line::new()
                    .set("x1", xx)
                    .set("x2", xx)
                    .set("y1", top)
                    .set("y2", top + plot_h)
                    .set("stroke", "#eee"),
            )
            .add(
                Text::new(format!("{tick:.0}"))
                    .set("x", xx)
                    .set("y", band_y + band + 14.0)
                    .set("text-anchor", "middle"),
            );
        tick += step;
    }
    doc = doc
        .add(
            Text::new("position, mm (log scale)")
                .set("x", 8)
                .set("y", 14),
        )
        .add(
            Text::new(format!(
                "time, s from {t0:.1}; band: OK green, WEAK yellow, DEGRADED orange, LOST red"
            ))
            .set("x", left)
            .set("y", band_y + band + 30.0),
        );
    doc.to_string()
}

/// 1, 2 or 5 × a power of ten, at least `raw`.
fn nice_step(raw: f64) -> f64 {
    if !(raw > 0.0 && raw.is_finite()) {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * p)
}

/// The largest value per pixel column, plotted at `y` of it: a long drive
/// keeps its spikes in a few hundred points.
fn column_max(pts: impl Iterator<Item = (f64, f64)>, y: &impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (px, v) in pts {
        let col = px.round();
        match out.last_mut() {
            Some((c, m)) if *c == col => *m = m.max(v),
            _ => out.push((col, v)),
        }
    }
    out.into_iter().map(|(c, v)| (c, y(v))).collect()
}
