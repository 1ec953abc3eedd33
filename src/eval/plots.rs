//! SVG plots of an evaluation in the manner of the paper's Figs. 9–11:
//! position error per station for each method, heading error per station, and
//! time per station and method. Each method is one `<g class="series">`.

use super::{EvalReport, EvalRow};
use svg::Document;
use svg::node::element::{Circle, Group, Line, Polyline, Rectangle, Text, Title};

/// Which plot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlotKind {
    /// Median position error per station (Figs. 9 and 11), bar to the p95.
    Position,
    /// Median heading error per station, bar to the p95.
    Heading,
    /// Median time per station and method (Fig. 10).
    Time,
}

impl PlotKind {
    /// All plots, in file order.
    pub const ALL: [PlotKind; 3] = [PlotKind::Position, PlotKind::Heading, PlotKind::Time];

    /// The file name the CLI writes it to.
    pub fn file_name(self) -> &'static str {
        match self {
            PlotKind::Position => "eval-position.svg",
            PlotKind::Heading => "eval-heading.svg",
            PlotKind::Time => "eval-time.svg",
        }
    }

    fn title(self) -> &'static str {
        match self {
            PlotKind::Position => "Position error vs truth per station (median; bar to p95)",
            PlotKind::Heading => "Heading error vs truth per station (median; bar to p95)",
            PlotKind::Time => "Time per localization (median)",
        }
    }

    fn unit(self) -> &'static str {
        match self {
            PlotKind::Position => "mm",
            PlotKind::Heading => "°",
            PlotKind::Time => "ms",
        }
    }

    /// (median, p95) of a row, when the method gave a value.
    fn values(self, r: &EvalRow) -> Option<(f64, Option<f64>)> {
        match self {
            PlotKind::Position => r.position_median_mm.map(|m| (m, r.position_p95_mm)),
            PlotKind::Heading => r.heading_median_deg.map(|m| (m, r.heading_p95_deg)),
            PlotKind::Time => r.median_time_ms.map(|m| (m, None)),
        }
    }
}

/// Series colours (matplotlib's tab10, as the station pictures use).
fn colour(method: &str) -> &'static str {
    match method {
        "arti-ref-m" => "#1f77b4",
        "all-icp" => "#8c564b",
        "all-kdt-icp" => "#ff7f0e",
        "gb-kdt-icp" => "#2ca02c",
        "malobal" => "#9467bd",
        "gb-model" => "#d62728",
        "fused" => "#000000",
        _ => "#7f7f7f",
    }
}

const WIDTH: f64 = 900.0;
const HEIGHT: f64 = 460.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 140.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 60.0;

/// The value axis: logarithmic when the values span more than 1.5 decades
/// (sub-millimetre model matching next to centimetre scan-to-scan errors).
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
}

impl Axis {
    fn new(values: &[f64]) -> Axis {
        let pos: Vec<f64> = values.iter().copied().filter(|v| *v > 0.0).collect();
        let (min, max) = pos
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(*v), b.max(*v)));
        if pos.is_empty() {
            return Axis {
                lo: 0.0,
                hi: 1.0,
                log: false,
            };
        }
        if max / min > 10f64.powf(1.5) {
            Axis {
                lo: 10f64.powf(min.log10().floor()),
                hi: 10f64.powf(max.log10().ceil()),
                log: true,
            }
        } else {
            let step = nice_step(max / 5.0);
            Axis {
                lo: 0.0,
                hi: (max / step).ceil().max(1.0) * step,
                log: false,
            }
        }
    }

    /// Pixel y of value v.
    fn y(&self, v: f64) -> f64 {
        let f = if self.log {
            (v.max(self.lo).log10() - self.lo.log10()) / (self.hi.log10() - self.lo.log10())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        };
        HEIGHT - BOTTOM - f.clamp(0.0, 1.0) * (HEIGHT - TOP - BOTTOM)
    }

    fn ticks(&self) -> Vec<f64> {
        if self.log {
            let (a, b) = (
                self.lo.log10().round() as i32,
                self.hi.log10().round() as i32,
            );
            (a..=b).map(|e| 10f64.powi(e)).collect()
        } else {
            let step = nice_step((self.hi - self.lo) / 5.0);
            let n = ((self.hi - self.lo) / step).round() as usize;
            (0..=n).map(|i| self.lo + i as f64 * step).collect()
        }
    }
}

/// 1, 2 or 5 × 10^k, at least `raw`.
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * p)
}

fn label(v: f64) -> String {
    // Enough decimals for the tick's first significant digit (ticks are 1, 2, 5 × 10^k).
    let decimals = if v > 0.0 {
        (-v.log10() - 1e-9).ceil().max(0.0) as usize
    } else {
        0
    };
    format!("{v:.decimals$}")
}

fn text(s: impl Into<String>, x: f64, y: f64, size: f64) -> Text {
    Text::new(s.into())
        .set("x", x)
        .set("y", y)
        .set("font-size", size)
        .set("font-family", "sans-serif")
}

/// Where things go in a plot: the value axis and the station slots.
struct Layout {
    axis: Axis,
    plot_w: f64,
    slot: f64,
}

impl Layout {
    /// Pixel x of station `k`'s slot centre.
    fn x_of(&self, k: usize) -> f64 {
        LEFT + (k as f64 + 0.5) * self.slot
    }
}

/// The plot as an SVG document.
pub fn plot_svg(report: &EvalReport, kind: PlotKind) -> String {
    let stations = &report.tasks;
    let methods = &report.methods;
    let values: Vec<f64> = report
        .rows
        .iter()
        .filter_map(|r| kind.values(r))
        .flat_map(|(m, p)| [Some(m), p].into_iter().flatten())
        .collect();
    let axis = Axis::new(&values);
    let plot_w = WIDTH - LEFT - RIGHT;
    let slot = plot_w / stations.len().max(1) as f64;
    let layout = Layout { axis, plot_w, slot };

    let mut doc = Document::new()
        .set("viewBox", (0, 0, WIDTH, HEIGHT))
        .set("width", WIDTH)
        .set("height", HEIGHT)
        .set("class", "eval-plot")
        .set("data-kind", kind.file_name())
        .add(
            Rectangle::new()
                .set("width", "100%")
                .set("height", "100%")
                .set("fill", "white"),
        )
        .add(text(
            format!("{} — {} runs", kind.title(), report.runs),
            LEFT,
            24.0,
            16.0,
        ));
    doc = doc.add(grid(report, kind, &layout));

    // One series per method; offset a little within the slot so bars do not hide each other.
    let n = methods.len().max(1) as f64;
    for (i, m) in methods.iter().enumerate() {
        if let Some(g) = series(report, kind, &layout, i, m, n) {
            doc = doc.add(g);
        }
    }
    doc.to_string()
}

/// The grid and value axis, the station labels and the frame.
fn grid(report: &EvalReport, kind: PlotKind, layout: &Layout) -> Group {
    let axis = &layout.axis;
    let plot_w = layout.plot_w;
    let mut grid = Group::new().set("class", "axis");
    for t in axis.ticks() {
        let y = axis.y(t);
        grid = grid
            .add(
                Line::new()
                    .set("x1", LEFT)
                    .set("x2", LEFT + plot_w)
                    .set("y1", y)
                    .set("y2", y)
                    .set("stroke", "#dddddd"),
            )
            .add(text(label(t), LEFT - 6.0, y + 4.0, 11.0).set("text-anchor", "end"));
    }
    let axis_name = format!(
        "{}{}",
        kind.unit(),
        if axis.log { " (log scale)" } else { "" }
    );
    grid = grid.add(
        text(axis_name, 16.0, TOP + (HEIGHT - TOP - BOTTOM) / 2.0, 12.0).set(
            "transform",
            format!("rotate(-90 16 {})", TOP + (HEIGHT - TOP - BOTTOM) / 2.0),
        ),
    );
    for (k, s) in report.tasks.iter().enumerate() {
        let cond = report
            .rows
            .iter()
            .find(|r| &r.task == s)
            .map_or(0, |r| r.condition);
        grid = grid.add(
            text(
                format!("{s} (c{cond})"),
                layout.x_of(k),
                HEIGHT - BOTTOM + 18.0,
                12.0,
            )
            .set("text-anchor", "middle"),
        );
    }
    grid.add(
        text(
            "station (working condition)",
            LEFT + plot_w / 2.0,
            HEIGHT - 15.0,
            12.0,
        )
        .set("text-anchor", "middle"),
    )
    .add(
        Rectangle::new()
            .set("x", LEFT)
            .set("y", TOP)
            .set("width", plot_w)
            .set("height", HEIGHT - TOP - BOTTOM)
            .set("fill", "none")
            .set("stroke", "#444444"),
    )
}

/// Method `m`'s series (the `i`-th of `n`) with its legend entry; `None`
/// when it gave no value at any station.
fn series(
    report: &EvalReport,
    kind: PlotKind,
    layout: &Layout,
    i: usize,
    m: &str,
    n: f64,
) -> Option<Group> {
    let stations = &report.tasks;
    let c = colour(m);
    let dx = (i as f64 - (n - 1.0) / 2.0) * layout.slot * 0.8 / n;
    let mut g = Group::new()
        .set("class", "series")
        .set("data-method", m.to_string())
        .add(Title::new(m.to_string()));
    let pts: Vec<(usize, f64, Option<f64>)> = stations
        .iter()
        .enumerate()
        .filter_map(|(k, s)| {
            let r = report.row(s, m)?;
            kind.values(r).map(|(v, p)| (k, v, p))
        })
        .collect();
    if pts.is_empty() {
        return None;
    }
    if kind == PlotKind::Time {
        let w = layout.slot * 0.8 / n;
        for (k, v, _) in &pts {
            let y = layout.axis.y(*v);
            g = g.add(
                Rectangle::new()
                    .set("class", "point")
                    .set("x", layout.x_of(*k) + dx - w / 2.0)
                    .set("y", y)
                    .set("width", w * 0.9)
                    .set("height", (HEIGHT - BOTTOM - y).max(0.5))
                    .set("fill", c)
                    .add(Title::new(format!("{m} at {}: {v:.3} ms", stations[*k]))),
            );
        }
    } else {
        g = error_line(g, stations, kind, layout, &pts, m, dx);
    }
    // Legend entry.
    let ly = TOP + 8.0 + i as f64 * 20.0;
    let lx = WIDTH - RIGHT + 14.0;
    Some(
        g.add(
            Rectangle::new()
                .set("x", lx)
                .set("y", ly)
                .set("width", 12)
                .set("height", 12)
                .set("fill", c),
        )
        .add(text(m.to_string(), lx + 18.0, ly + 10.0, 12.0)),
    )
}

/// `g` with method `m`'s error line through `pts` (station, median, p95),
/// a bar to each p95 and a dot at each median, shifted by `dx`.
fn error_line(
    mut g: Group,
    stations: &[String],
    kind: PlotKind,
    layout: &Layout,
    pts: &[(usize, f64, Option<f64>)],
    m: &str,
    dx: f64,
) -> Group {
    let c = colour(m);
    let axis = &layout.axis;
    let line: Vec<String> = pts
        .iter()
        .map(|(k, v, _)| format!("{:.1},{:.1}", layout.x_of(*k) + dx, axis.y(*v)))
        .collect();
    g = g.add(
        Polyline::new()
            .set("points", line.join(" "))
            .set("fill", "none")
            .set("stroke", c)
            .set("stroke-width", 1.5),
    );
    for (k, v, p) in pts {
        let (x, y) = (layout.x_of(*k) + dx, axis.y(*v));
        if let Some(p) = p {
            g = g.add(
                Line::new()
                    .set("x1", x)
                    .set("x2", x)
                    .set("y1", y)
                    .set("y2", axis.y(*p))
                    .set("stroke", c)
                    .set("stroke-opacity", 0.5)
                    .set("stroke-width", 3),
            );
        }
        let tip = match p {
            Some(p) => format!(
                "{m} at {}: median {v:.3}, p95 {p:.3} {}",
                stations[*k],
                kind.unit()
            ),
            None => format!("{m} at {}: {v:.3} {}", stations[*k], kind.unit()),
        };
        g = g.add(
            Circle::new()
                .set("class", "point")
                .set("cx", x)
                .set("cy", y)
                .set("r", 3.5)
                .set("fill", c)
                .add(Title::new(tip)),
        );
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps_are_1_2_5() {
        assert_eq!(nice_step(0.7), 1.0);
        assert_eq!(nice_step(1.0), 1.0);
        assert_eq!(nice_step(1.3), 2.0);
        assert_eq!(nice_step(3.0), 5.0);
        assert_eq!(nice_step(6.0), 10.0);
        assert_eq!(nice_step(0.013), 0.02);
    }

    #[test]
    fn tick_labels_show_the_first_significant_digit() {
        assert_eq!(label(0.0001), "0.0001");
        assert_eq!(label(0.02), "0.02");
        assert_eq!(label(0.5), "0.5");
        assert_eq!(label(1.0), "1");
        assert_eq!(label(1000.0), "1000");
        assert_eq!(label(0.0), "0");
    }

    #[test]
    fn the_axis_goes_logarithmic_over_wide_ranges() {
        let a = Axis::new(&[0.4, 30.0]);
        assert!(a.log);
        assert_eq!((a.lo, a.hi), (0.1, 100.0));
        assert!(a.y(1.0) > a.y(10.0));
        let b = Axis::new(&[2.0, 9.0]);
        assert!(!b.log);
        assert_eq!((b.lo, b.hi), (0.0, 10.0));
        assert_eq!(b.ticks(), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
    }
}
