//! [`Site`] → DXF drawing through [`PlanWriter`].

use super::{Note, Outline, Site};
use plansight::geom::Point;
use plansight::plan::{PlanError, PlanWriter, Units, WriteEntity};
use std::collections::BTreeMap;
use std::path::Path;

/// Block of a reflector column: a circle of its diameter at the origin.
pub const REFLECTOR_BLOCK: &str = "REFLECTOR";
/// Block of a station: an arrow along +x, so the INSERT rotation is the heading.
pub const STATION_BLOCK: &str = "STATION";
/// Layer of reflector INSERTs.
pub const REFLECTOR_LAYER: &str = "REFLECTORS";
/// Layer of station INSERTs.
pub const STATION_LAYER: &str = "STATIONS";

fn m(p: [f64; 2]) -> Point {
    Point::new(p[0] / 1000.0, p[1] / 1000.0)
}

fn ms(pts: &[[f64; 2]]) -> Vec<Point> {
    pts.iter().map(|&p| m(p)).collect()
}

/// An arrow of length `len` (mm) centred on the origin, pointing along +x.
fn arrow(len: f64) -> Vec<[f64; 2]> {
    [
        (-0.5, -0.05),
        (0.2, -0.05),
        (0.2, -0.18),
        (0.5, 0.0),
        (0.2, 0.18),
        (0.2, 0.05),
        (-0.5, 0.05),
    ]
    .iter()
    .map(|&(x, y)| [x * len, y * len])
    .collect()
}

/// Writes the site drawing (R2018, millimetres) to `path`; returns the handle
/// of every wall by its tag.
pub fn write_dxf<'a>(site: &'a Site, path: &Path) -> Result<BTreeMap<&'a str, String>, PlanError> {
    let mut w = PlanWriter::new(Units::Mm);
    w.set_text_height(site.glyph_mm / 4000.0);
    for (name, colour) in &site.layers {
        w.add_layer_coloured(name, *colour);
    }
    w.define_block(
        REFLECTOR_BLOCK,
        &[WriteEntity::Circle {
            center: Point::origin(),
            radius: site.reflector_diameter / 2000.0,
        }],
    );
    w.define_block(
        STATION_BLOCK,
        &[WriteEntity::Polyline {
            points: ms(&arrow(site.glyph_mm)),
            closed: true,
        }],
    );

    let outline = |w: &mut PlanWriter, o: &Outline| w.closed_outline(o.layer, &ms(&o.points));
    for f in &site.fixed {
        outline(&mut w, f);
    }
    let mut handles = BTreeMap::new();
    for wall in &site.walls {
        let h = outline(&mut w, wall);
        handles.insert(wall.tag, h);
    }
    for r in &site.reflectors {
        w.insert(
            REFLECTOR_LAYER,
            REFLECTOR_BLOCK,
            m(r.at),
            0.0,
            1.0,
            &[("ID", r.id)],
        );
    }
    for s in &site.stations {
        w.insert(
            STATION_LAYER,
            STATION_BLOCK,
            m(s.at),
            s.heading,
            1.0,
            &[("ID", s.id)],
        );
    }
    for n in &site.notes {
        match n {
            Note::Line(layer, a, b) => {
                w.line(layer, m(*a), m(*b));
            }
            Note::Outline(layer, pts) => {
                w.closed_outline(layer, &ms(pts));
            }
        }
    }
    w.save(path)?;
    Ok(handles)
}
