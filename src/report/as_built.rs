//! The as-built walls handed over: `as-built.json` (each wall's offset from
//! the drawing with its σ) and `as-built.dxf` (a copy of the drawing with
//! each measured wall added at its measured pose on layer `AS-BUILT`).

use crate::geom::{Point, Pose, Vec2, pose};
use crate::plan::WallFrame;
use crate::plan::{Geometry, PlanError, PlanWriter};
use crate::sequence::Project;
use crate::verify::AsBuiltWall;
use serde::Serialize;
use std::path::Path;

/// The layer the measured walls are drawn on in `as-built.dxf`.
pub const AS_BUILT_LAYER: &str = "AS-BUILT";

/// AutoCAD colour index of a wall within its tolerance (green) ...
const WITHIN_ACI: i16 = 3;
/// ... and of one beyond it or left out as off-plan (red).
const BEYOND_ACI: i16 = 1;

/// `as-built.json`.
#[derive(Clone, Debug, Serialize)]
pub struct AsBuiltReport<'a> {
    /// The task file.
    pub task_file: String,
    /// The wall tolerance the walls were judged by: `wall_mm`, `wall_deg`.
    pub tolerance: [f64; 2],
    /// Every wall (and fixed structure) measured, by id.
    pub walls: &'a [AsBuiltWall],
}

/// The outline of `g` moved by the offset of `w`: rigidly (normal and along
/// shift, rotation about its centre), each long face moved out by half the
/// thickness change.
pub fn as_built_outline(g: &Geometry, w: &AsBuiltWall) -> Vec<Point> {
    outline_at(g, &w.estimate.mean)
}

/// The outline of `g` moved by the offset `m` (normal shift, along shift,
/// rotation, thickness change; see [`as_built_outline`]).
pub fn outline_at(g: &Geometry, m: &[f64; 4]) -> Vec<Point> {
    let f = WallFrame::of(g);
    let shift = f.normal * m[0] + f.axis * m[1];
    let t: Pose = pose(shift.x, shift.y, 0.0)
        * Pose::translation(f.centre.x, f.centre.y)
        * pose(0.0, 0.0, m[2])
        * Pose::translation(-f.centre.x, -f.centre.y);
    let points: Vec<Point> = match g {
        Geometry::Polyline { points, .. } => points.clone(),
        Geometry::Circle { center, radius } => (0..=32)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 32.0;
                Point::new(center.x + radius * a.cos(), center.y + radius * a.sin())
            })
            .collect(),
    };
    points
        .iter()
        .map(|p| {
            let side = (p - f.centre).dot(&f.normal).signum();
            let thick: Vec2 = if f.solid {
                f.normal * (0.5 * m[3] * side)
            } else {
                Vec2::zeros()
            };
            t * (p + thick)
        })
        .collect()
}

/// Writes `as-built.json` for `walls` to `out`.
pub fn write_as_built_json(
    project: &Project,
    walls: &[AsBuiltWall],
    out: &Path,
) -> std::io::Result<()> {
    let report = AsBuiltReport {
        task_file: project.task_file.display().to_string(),
        tolerance: [project.tolerance.wall_mm, project.tolerance.wall_deg],
        walls,
    };
    let text = serde_json::to_string_pretty(&report).map_err(std::io::Error::other)?;
    std::fs::write(out, text + "\n")
}

/// Writes a copy of `project`'s drawing with each of `walls` added on
/// [`AS_BUILT_LAYER`] at its measured pose (green within tolerance, red
/// beyond), labelled with its offset, to `out` (never over the original).
/// The original entities are unchanged.
pub fn write_as_built_dxf(
    project: &Project,
    walls: &[AsBuiltWall],
    out: &Path,
) -> Result<(), PlanError> {
    let mut w = PlanWriter::copy_of(&project.plan.path, project.plan.units, out)?;
    w.add_layer_coloured(AS_BUILT_LAYER, WITHIN_ACI as u8);
    for wall in walls {
        let Some(g) = geometry_of(project, &wall.id) else {
            continue;
        };
        let outline = as_built_outline(g, wall);
        let closed = matches!(
            g,
            Geometry::Polyline { closed: true, .. } | Geometry::Circle { .. }
        );
        let aci = if wall.within_tolerance {
            WITHIN_ACI
        } else {
            BEYOND_ACI
        };
        w.polyline_coloured(AS_BUILT_LAYER, &outline, closed, aci);
        let f = WallFrame::of(g);
        let label = format!(
            "{} {:+.1} mm {:+.2}°{}",
            wall.id,
            wall.offset_mm,
            wall.rotation_deg,
            if wall.within_tolerance { "" } else { " BEYOND" }
        );
        let at = f.centre + f.normal * (wall.estimate.mean[0] + 0.15);
        w.text_coloured(AS_BUILT_LAYER, at, &label, 0.1, aci);
    }
    w.save(out)
}

/// How much the site picture of the walls as built exaggerates their offsets.
pub const EXAGGERATION: f64 = 20.0;

/// An SVG of the site: the drawing's walls in grey, each measured wall at
/// its offset × [`EXAGGERATION`] (green within tolerance, red beyond), so
/// that millimetres show on a site tens of metres across.
pub fn as_built_svg(project: &Project, walls: &[AsBuiltWall], width_px: f64) -> String {
    let mut b = crate::geom::Aabb::empty();
    for w in &project.plan.walls {
        let g = w.geometry.aabb();
        b.extend(&g.min);
        b.extend(&g.max);
    }
    for f in &project.plan.fixed {
        let g = f.geometry.aabb();
        b.extend(&g.min);
        b.extend(&g.max);
    }
    let (w_m, h_m) = ((b.max.x - b.min.x).max(1e-3), (b.max.y - b.min.y).max(1e-3));
    let pad = 0.05 * w_m.max(h_m);
    let scale = width_px / (w_m + 2.0 * pad);
    let height_px = (h_m + 2.0 * pad) * scale;
    let px = |p: &Point| {
        format!(
            "{:.1},{:.1}",
            (p.x - b.min.x + pad) * scale,
            (b.max.y - p.y + pad) * scale
        )
    };
    let poly = |pts: &[Point], closed: bool, style: &str, title: &str| {
        let tag = if closed { "polygon" } else { "polyline" };
        let points: Vec<String> = pts.iter().map(px).collect();
        let title = title
            .replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;");
        format!(
            "<{tag} points=\"{}\" style=\"{style}\"><title>{title}</title></{tag}>\n",
            points.join(" ")
        )
    };
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width_px:.0}\" height=\"{height_px:.0}\" viewBox=\"0 0 {width_px:.0} {height_px:.0}\">\n"
    );
    let drawn = (project.plan.walls.iter().map(|w| (&w.id, &w.geometry)))
        .chain(project.plan.fixed.iter().map(|f| (&f.id, &f.geometry)));
    for (id, g) in drawn {
        let closed = matches!(
            g,
            Geometry::Polyline { closed: true, .. } | Geometry::Circle { .. }
        );
        let pts = match g {
            Geometry::Polyline { points, .. } => points.clone(),
            Geometry::Circle { .. } => outline_at(g, &[0.0; 4]),
        };
        s += &poly(&pts, closed, "fill:#eee;stroke:#999;stroke-width:1", id);
    }
    for w in walls {
        let Some(g) = geometry_of(project, &w.id) else {
            continue;
        };
        let mut big = w.clone();
        for v in big.estimate.mean.iter_mut() {
            *v *= EXAGGERATION;
        }
        let closed = matches!(
            g,
            Geometry::Polyline { closed: true, .. } | Geometry::Circle { .. }
        );
        let colour = if w.within_tolerance {
            "#1a8f3a"
        } else {
            "#d62728"
        };
        let title = format!(
            "{} {:+.1} mm {:+.3}°{}",
            w.id,
            w.offset_mm,
            w.rotation_deg,
            if w.within_tolerance {
                ""
            } else {
                " beyond tolerance"
            }
        );
        let style = format!("fill:none;stroke:{colour};stroke-width:2");
        s += &poly(&as_built_outline(g, &big), closed, &style, &title);
    }
    s + "</svg>\n"
}

/// The drawn outline of wall or fixed structure `id`.
pub(super) fn geometry_of<'p>(project: &'p Project, id: &str) -> Option<&'p Geometry> {
    (project.plan.walls.iter().map(|w| (&w.id, &w.geometry)))
        .chain(project.plan.fixed.iter().map(|f| (&f.id, &f.geometry)))
        .find(|(wid, _)| wid.as_str() == id)
        .map(|(_, g)| g)
}
