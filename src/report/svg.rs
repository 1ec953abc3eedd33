//! One SVG picture per station: the site plan coloured as in the paper's
//! Fig. 6 (built red, being built green, not yet built grey), reflectors seen
//! and hidden, the scan at the estimated pose, planned vs estimated pose.

use crate::geom::{Aabb, Point, Pose};
use crate::lidar::Scan;
use crate::pipeline::StationRecord;
use crate::plan::Geometry;
use crate::sequence::Project;
use crate::verify::Verdict;
use svg::Document;
use svg::node::element::{Circle, Group, Line, Path, Polygon, Rectangle, Text, Title};

/// Colours of the picture.
const BUILT: &str = "#d62728";
const BUILDING: &str = "#2ca02c";
const NOT_YET: &str = "#bbbbbb";
const FIXED: &str = "#555555";
const SCAN: &str = "#1f77b4";

/// Maps drawing metres to picture pixels (y up → y down).
struct View {
    min: Point,
    max_y: f64,
    scale: f64,
    pad: f64,
}

impl View {
    fn new(extents: &Aabb, width_px: f64) -> View {
        let size = extents.size();
        let span = size.x.max(size.y * 1.2).max(1e-3);
        let pad = 30.0;
        View {
            min: extents.min,
            max_y: extents.max.y,
            scale: (width_px - 2.0 * pad) / span,
            pad,
        }
    }
    fn x(&self, x: f64) -> f64 {
        self.pad + (x - self.min.x) * self.scale
    }
    fn y(&self, y: f64) -> f64 {
        self.pad + (self.max_y - y) * self.scale
    }
    fn points(&self, pts: &[Point]) -> String {
        pts.iter()
            .map(|p| format!("{:.2},{:.2}", self.x(p.x), self.y(p.y)))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

fn geometry(view: &View, g: &Geometry, colour: &str, title: &str) -> Group {
    let shape: Box<dyn svg::Node> = match g {
        Geometry::Polyline {
            points,
            closed: true,
        } => Box::new(
            Polygon::new()
                .set("points", view.points(points))
                .set("fill", colour)
                .set("fill-opacity", 0.85)
                .set("stroke", colour),
        ),
        Geometry::Polyline {
            points,
            closed: false,
        } => Box::new(
            svg::node::element::Polyline::new()
                .set("points", view.points(points))
                .set("fill", "none")
                .set("stroke", colour)
                .set("stroke-width", 2),
        ),
        Geometry::Circle { center, radius } => Box::new(
            Circle::new()
                .set("cx", view.x(center.x))
                .set("cy", view.y(center.y))
                .set("r", (radius * view.scale).max(1.0))
                .set("fill", colour),
        ),
    };
    Group::new().add(Title::new(title.to_string())).add(shape)
}

fn pose_arrow(view: &View, p: &Pose, colour: &str, size_m: f64, label: &str) -> Group {
    let o = Point::from(p.translation.vector);
    let h = p.rotation.angle();
    let tip = Point::new(o.x + size_m * h.cos(), o.y + size_m * h.sin());
    Group::new()
        .add(Title::new(label.to_string()))
        .add(
            Circle::new()
                .set("cx", view.x(o.x))
                .set("cy", view.y(o.y))
                .set("r", 4)
                .set("fill", "none")
                .set("stroke", colour)
                .set("stroke-width", 2),
        )
        .add(
            Line::new()
                .set("x1", view.x(o.x))
                .set("y1", view.y(o.y))
                .set("x2", view.x(tip.x))
                .set("y2", view.y(tip.y))
                .set("stroke", colour)
                .set("stroke-width", 2),
        )
}

/// The part of the drawing a station's picture shows: all of it, or on a site
/// larger than the lidar's reach, what lies within reach of the planned pose
/// (and of the estimate). A picture of a big floor is otherwise mostly walls
/// the robot cannot see, at 150 bytes each.
fn picture_area(project: &Project, record: &StationRecord) -> Aabb {
    let plan = &project.plan.extents;
    let reach = project.lidar.max_range_m.max(0.1);
    let mut around = Aabb::empty();
    let planned = Point::new(record.planned.x, record.planned.y);
    let mut add = |c: Point| {
        around.extend(&Point::new(c.x - reach, c.y - reach));
        around.extend(&Point::new(c.x + reach, c.y + reach));
    };
    add(planned);
    if let Some(e) = record.estimate {
        add(Point::new(e.x, e.y));
    }
    let size = plan.size();
    if size.x <= 2.0 * reach && size.y <= 2.0 * reach {
        return *plan;
    }
    let cut = plan.intersection(&around);
    if cut.is_empty() { *plan } else { cut }
}

/// The picture of station `record` of `project`, with its scan when known.
pub fn station_svg(project: &Project, record: &StationRecord, scan: Option<&Scan>) -> String {
    let width = 900.0;
    let area = picture_area(project, record);
    let view = View::new(&area, width);
    let height = view.y(area.min.y) + view.pad + 40.0;
    let mut doc = Document::new()
        .set("viewBox", (0, 0, width, height))
        .set("width", width)
        .set("height", height)
        .set("class", "station")
        .set("data-task", record.task.clone())
        .add(
            Rectangle::new()
                .set("width", "100%")
                .set("height", "100%")
                .set("fill", "white"),
        );
    doc = add_structures(doc, &view, project, record, &area);
    let size_m = 0.06 * area.size().x.max(area.size().y);
    for r in project
        .plan
        .reflectors
        .iter()
        .filter(|r| area.contains(&r.center, r.diameter))
    {
        doc = doc.add(reflector_mark(&view, r, record));
    }
    if let (Some(scan), Some(est)) = (scan, record.estimate) {
        // The scan is about the lidar, on the robot at its mount.
        let at = project.lidar.lidar_pose(&est.into());
        doc = doc.add(scan_path(&view, scan, &at));
    }
    doc = doc.add(pose_arrow(
        &view,
        &record.planned.into(),
        BUILDING,
        size_m,
        "planned pose",
    ));
    if let Some(e) = record.estimate {
        doc = doc.add(pose_arrow(&view, &e.into(), SCAN, size_m, "estimated pose"));
    }
    doc = doc.add(caption(project, record, &area, view.pad, height));
    doc.to_string()
}

/// `doc` with the fixed structures and the walls within `area`, each wall
/// coloured by its state at the station's task (excluded walls dashed).
fn add_structures(
    mut doc: Document,
    view: &View,
    project: &Project,
    record: &StationRecord,
    area: &Aabb,
) -> Document {
    let plan = &project.plan;
    let k = record.index;
    let mut standing = vec![false; plan.walls.len()];
    for i in project.standing_at(k) {
        standing[i] = true;
    }
    let building = &project.tasks[k].build;
    for f in plan
        .fixed
        .iter()
        .filter(|f| f.geometry.aabb().intersects(area))
    {
        doc = doc.add(geometry(
            view,
            &f.geometry,
            FIXED,
            &format!("fixed {}", f.id),
        ));
    }
    for (i, w) in plan.walls.iter().enumerate() {
        if !w.geometry.aabb().intersects(area) {
            continue;
        }
        let (colour, state) = if standing[i] {
            (BUILT, "built")
        } else if building.contains(&i) {
            (BUILDING, "built at this task")
        } else {
            (NOT_YET, "not yet built")
        };
        let excluded = record.walls_excluded.iter().any(|e| e.id == w.id);
        let mut g = geometry(
            view,
            &w.geometry,
            colour,
            &format!("wall {} ({}), {state}", w.id, w.source.layer),
        );
        if excluded {
            g = g.set("stroke-dasharray", "4 2").set("opacity", 0.5);
        }
        doc = doc.add(g);
    }
    doc
}

/// Reflector `r` as a labelled circle: filled when used, outlined in red
/// when neither used nor predicted visible.
fn reflector_mark(view: &View, r: &crate::plan::Reflector, record: &StationRecord) -> Group {
    let seen = record.reflectors_used.contains(&r.id);
    let predicted = record.reflectors_predicted.contains(&r.id);
    let state = if seen {
        "used"
    } else if predicted {
        "predicted visible, not used"
    } else {
        "hidden"
    };
    let rr = (r.diameter / 2.0 * view.scale).max(5.0);
    Group::new()
        .add(Title::new(format!("reflector {}: {state}", r.id)))
        .add(
            Circle::new()
                .set("cx", view.x(r.center.x))
                .set("cy", view.y(r.center.y))
                .set("r", rr)
                .set("fill", if seen { "black" } else { "white" })
                .set("stroke", if seen || predicted { "black" } else { BUILT })
                .set("stroke-width", 2),
        )
        .add(
            Text::new(r.id.clone())
                .set("x", view.x(r.center.x) + rr + 2.0)
                .set("y", view.y(r.center.y) - rr)
                .set("font-size", 12)
                .set("font-family", "sans-serif"),
        )
}

/// The scan's points placed at `pose`, one dot each, as a single path.
fn scan_path(view: &View, scan: &Scan, pose: &Pose) -> Path {
    let mut d = String::new();
    for (_, p) in scan.points() {
        let w = pose * p;
        d.push_str(&format!("M{:.1},{:.1}h0.1", view.x(w.x), view.y(w.y)));
    }
    Path::new()
        .set("d", d)
        .set("stroke", SCAN)
        .set("stroke-width", 2.5)
        .set("stroke-linecap", "round")
        .set("class", "scan")
}

/// The line under the picture: task, station, condition, verdict (in its
/// colour), the error to plan and whether the drawing is cut to the range.
fn caption(project: &Project, record: &StationRecord, area: &Aabb, pad: f64, height: f64) -> Text {
    let colour = match record.verdict {
        Verdict::Pass => BUILDING,
        Verdict::Fail | Verdict::Lost => BUILT,
        Verdict::Degraded => "#ff7f0e",
    };
    let err = record
        .error_to_plan
        .map(|e| {
            format!(
                "  {:.1} mm, {:.3}° from plan",
                e[0].hypot(e[1]) * 1000.0,
                e[2].to_degrees()
            )
        })
        .unwrap_or_default();
    Text::new(format!(
        "task {}  station {}  condition {}  {}{}{}",
        record.task,
        record.station.as_deref().unwrap_or("-"),
        record.condition,
        record.verdict.name(),
        err,
        if *area == project.plan.extents {
            String::new()
        } else {
            format!(
                "  (the drawing within the lidar's {} m range)",
                project.lidar.max_range_m
            )
        }
    ))
    .set("x", pad)
    .set("y", height - 15.0)
    .set("font-size", 16)
    .set("font-family", "sans-serif")
    .set("fill", colour)
}
