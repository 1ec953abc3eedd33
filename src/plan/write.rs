//! Site items in metres → a DXF drawing (R2018, `$INSUNITS` set).
//!
//! # Units
//! Every coordinate passed to [`PlanWriter`] is in **metres** (the crate's
//! internal unit); the writer converts to the drawing's units and rounds to
//! 10⁻⁶ drawing units, so that a wall at 0.886 m lands at exactly `886.0` in a
//! millimetre drawing. Angles are radians, written as DXF degrees.
//!
//! # Handles
//! Every `add`-style method returns the new entity's handle as the reader
//! reports it (`format!("{:X}", handle.0)`, upper-case hex), so task files can
//! name single walls. Handles are assigned in call order and are deterministic.

use super::{PlanError, Units};
use crate::geom::Point;
use dxf::entities::{
    Attribute, Circle, Entity, EntityType, Insert, Line, LwPolyline, ModelPoint, Text,
};
use dxf::enums::{AcadVersion, Units as DxfUnits};
use dxf::tables::Layer;
use dxf::{Block, Color, Drawing, LwPolylineVertex};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

/// A header with fixed time stamps and GUIDs. `Drawing::new()` stamps the
/// current time and random GUIDs, which would make every generated file
/// differ; loading these values (the crate has no public constructor for
/// them without adding chrono/uuid) makes output byte-for-byte reproducible.
/// 2459096.0 is 2020-09-03, the publication date of the seed-site paper.
const FIXED_HEADER: &str = "  0\nSECTION\n  2\nHEADER\n  9\n$ACADVER\n  1\nAC1032\n  9\n$TDCREATE\n 40\n2459096.0\n  9\n$TDUCREATE\n 40\n2459096.0\n  9\n$TDUPDATE\n 40\n2459096.0\n  9\n$TDUUPDATE\n 40\n2459096.0\n  9\n$FINGERPRINTGUID\n  2\n{5EED5173-0000-4000-8000-000000000001}\n  9\n$VERSIONGUID\n  2\n{5EED5173-0000-4000-8000-000000000002}\n  0\nENDSEC\n  0\nEOF\n";

/// One geometric item, in metres. Used for block contents
/// ([`PlanWriter::define_block`]) and by [`PlanWriter::add`].
#[derive(Clone, Debug, PartialEq)]
pub enum WriteEntity {
    /// A LINE from `a` to `b`.
    Line {
        /// Start point.
        a: Point,
        /// End point.
        b: Point,
    },
    /// An LWPOLYLINE through `points`; `closed` joins the last to the first.
    Polyline {
        /// Vertices.
        points: Vec<Point>,
        /// True for a closed outline (a wall).
        closed: bool,
    },
    /// A CIRCLE.
    Circle {
        /// Centre.
        center: Point,
        /// Radius.
        radius: f64,
    },
    /// A POINT.
    Point(Point),
}

/// dxf 0.6.2 reads an INSERT's (or POLYLINE's) SEQEND without its handle and
/// writes it back as handle 0, which other readers (ezdxf) reject: each gets
/// a fresh handle.
fn give_seqends_handles(drawing: &mut Drawing) {
    let mut next = drawing.header.next_available_handle;
    for e in drawing.entities_mut() {
        let seqend = match &mut e.specific {
            EntityType::Insert(ins) if ins.attributes().next().is_some() => {
                &mut ins.__seqend_handle
            }
            EntityType::Polyline(p) => &mut p.__seqend_handle,
            _ => continue,
        };
        if seqend.0 == 0 {
            *seqend = next;
            next = next.next_handle_value();
        }
    }
    drawing.header.next_available_handle = next;
}

/// Builds a DXF drawing entity by entity, in metres, and saves it as R2018.
///
/// ```
/// use plansight::geom::Point;
/// use plansight::plan::{PlanWriter, Units};
/// let mut w = PlanWriter::new(Units::Mm);
/// let h = w.closed_outline("WALL-A", &[Point::new(0.0, 0.0), Point::new(1.0, 0.0), Point::new(1.0, 0.1)]);
/// assert!(!h.is_empty());
/// assert_eq!(w.drawing().entities().count(), 1);
/// ```
pub struct PlanWriter {
    drawing: Drawing,
    units: Units,
    /// Drawing units per metre.
    per_m: f64,
    /// Height of ATTRIB text, metres.
    text_height_m: f64,
}

impl PlanWriter {
    /// An empty R2018 drawing in `units` (`$INSUNITS` set accordingly), with
    /// fixed time stamps and GUIDs so that equal input gives equal files.
    pub fn new(units: Units) -> PlanWriter {
        let mut drawing = Drawing::new();
        if let Ok(Ok(t)) = catch_unwind(|| Drawing::load(&mut FIXED_HEADER.as_bytes())) {
            drawing.header.creation_date = t.header.creation_date;
            drawing.header.creation_date_universal = t.header.creation_date_universal;
            drawing.header.update_date = t.header.update_date;
            drawing.header.update_date_universal = t.header.update_date_universal;
            drawing.header.fingerprint_guid = t.header.fingerprint_guid;
            drawing.header.version_guid = t.header.version_guid;
        }
        PlanWriter::from_drawing(drawing, units)
    }

    /// Continues an existing drawing whose coordinates are in `units` (e.g. to
    /// add advised reflector positions to a copy of a site drawing). Its
    /// entities, layers, blocks and header are kept, except that a version
    /// older than R2000 is raised to R2018 (older versions cannot hold the
    /// LWPOLYLINEs this writer adds) and `$INSUNITS` is set to `units`.
    pub fn from_drawing(mut drawing: Drawing, units: Units) -> PlanWriter {
        if drawing.header.version < AcadVersion::R2000 {
            drawing.header.version = AcadVersion::R2018;
        }
        give_seqends_handles(&mut drawing);
        drawing.header.default_drawing_units = dxf_units(units);
        PlanWriter {
            drawing,
            units,
            per_m: 1.0 / units.scale_to_m(),
            text_height_m: 0.1,
        }
    }

    /// Continues a copy of the drawing at `src` (its coordinates in `units`)
    /// that will be saved to `out`; refuses when `out` is `src` itself, so
    /// the original is never overwritten. The dxf crate's reader panics on
    /// some headers: that is caught and reported.
    pub fn copy_of(src: &Path, units: Units, out: &Path) -> Result<PlanWriter, PlanError> {
        let fail = |message: String| PlanError::Write {
            path: out.to_path_buf(),
            message,
        };
        if let (Ok(a), Ok(b)) = (src.canonicalize(), out.canonicalize())
            && a == b
        {
            return Err(fail(format!(
                "refusing to overwrite the original drawing {}",
                src.display()
            )));
        }
        match catch_unwind(AssertUnwindSafe(|| Drawing::load_file(src))) {
            Ok(Ok(d)) => Ok(PlanWriter::from_drawing(d, units)),
            Ok(Err(e)) => Err(fail(format!("reading {}: {e}", src.display()))),
            Err(_) => Err(fail(format!("the DXF reader crashed on {}", src.display()))),
        }
    }

    /// The drawing units coordinates are written in.
    pub fn units(&self) -> Units {
        self.units
    }

    /// The drawing built so far.
    pub fn drawing(&self) -> &Drawing {
        &self.drawing
    }

    /// The drawing, for anything this writer does not cover.
    pub fn into_drawing(self) -> Drawing {
        self.drawing
    }

    /// Sets the height of attribute text written by later [`insert`](Self::insert)s, metres (default 0.1).
    pub fn set_text_height(&mut self, metres: f64) -> &mut Self {
        self.text_height_m = metres;
        self
    }

    /// Declares a layer (default colour, white/black). Entities create their
    /// layer on demand, so this only matters for empty layers; declaring a
    /// layer twice does nothing.
    pub fn add_layer(&mut self, name: &str) -> &mut Self {
        self.add_layer_coloured(name, 7)
    }

    /// Declares a layer with an AutoCAD colour index (1 red, 2 yellow, 3 green,
    /// 4 cyan, 5 blue, 6 magenta, 7 white, 8 grey). Re-declaring sets the colour.
    pub fn add_layer_coloured(&mut self, name: &str, aci: u8) -> &mut Self {
        if let Some(l) = self.drawing.layers_mut().find(|l| l.name == name) {
            l.color = Color::from_index(aci);
        } else {
            let _ = self.drawing.add_layer(Layer {
                name: name.to_string(),
                color: Color::from_index(aci),
                ..Default::default()
            });
        }
        self
    }

    /// Adds any [`WriteEntity`] on `layer`; returns its handle.
    pub fn add(&mut self, layer: &str, item: &WriteEntity) -> String {
        let specific = self.entity_type(item);
        self.push(layer, specific)
    }

    /// A closed LWPOLYLINE (a wall or column outline); returns its handle.
    pub fn closed_outline(&mut self, layer: &str, points: &[Point]) -> String {
        self.polyline(layer, points, true)
    }

    /// An LWPOLYLINE, open or closed; returns its handle.
    pub fn polyline(&mut self, layer: &str, points: &[Point], closed: bool) -> String {
        let points = points.to_vec();
        self.add(layer, &WriteEntity::Polyline { points, closed })
    }

    /// An LWPOLYLINE in AutoCAD colour `aci` (not its layer's); returns its handle.
    pub fn polyline_coloured(
        &mut self,
        layer: &str,
        points: &[Point],
        closed: bool,
        aci: i16,
    ) -> String {
        let points = points.to_vec();
        let specific = self.entity_type(&WriteEntity::Polyline { points, closed });
        self.push_coloured(layer, specific, aci)
    }

    /// A single-line TEXT `value` at `at`, `height_m` high, in colour `aci`;
    /// returns its handle.
    pub fn text_coloured(
        &mut self,
        layer: &str,
        at: Point,
        value: &str,
        height_m: f64,
        aci: i16,
    ) -> String {
        let text = Text {
            location: self.to_dxf(at),
            text_height: self.len(height_m),
            value: value.to_string(),
            ..Default::default()
        };
        self.push_coloured(layer, EntityType::Text(text), aci)
    }

    /// A LINE; returns its handle.
    pub fn line(&mut self, layer: &str, a: Point, b: Point) -> String {
        self.add(layer, &WriteEntity::Line { a, b })
    }

    /// A CIRCLE (radius in metres); returns its handle.
    pub fn circle(&mut self, layer: &str, center: Point, radius: f64) -> String {
        self.add(layer, &WriteEntity::Circle { center, radius })
    }

    /// A POINT; returns its handle.
    pub fn point(&mut self, layer: &str, p: Point) -> String {
        self.add(layer, &WriteEntity::Point(p))
    }

    /// Defines block `name` with its origin at (0, 0) and `items` (metres,
    /// relative to the origin) on layer `0`, so inserts take their INSERT's
    /// layer. Defining a name again replaces the earlier contents.
    pub fn define_block(&mut self, name: &str, items: &[WriteEntity]) {
        let entities: Vec<Entity> = items
            .iter()
            .map(|it| {
                let mut e = Entity::new(self.entity_type(it));
                e.common.layer = "0".to_string();
                e
            })
            .collect();
        if let Some(b) = self.drawing.blocks_mut().find(|b| b.name == name) {
            b.entities = entities;
            return;
        }
        let _ = self.drawing.add_block(Block {
            name: name.to_string(),
            layer: "0".to_string(),
            entities,
            ..Default::default()
        });
    }

    /// An INSERT of `block` at `position`, turned by `rotation_rad`
    /// (counter-clockwise) and scaled uniformly by `scale`, carrying one ATTRIB
    /// per `(tag, value)` (e.g. `("ID", "R1")`). Returns the INSERT's handle.
    /// The block must be defined before [`save`](Self::save), which checks it.
    pub fn insert(
        &mut self,
        layer: &str,
        block: &str,
        position: Point,
        rotation_rad: f64,
        scale: f64,
        attributes: &[(&str, &str)],
    ) -> String {
        let location = self.to_dxf(position);
        let mut ins = Insert {
            name: block.to_string(),
            location: location.clone(),
            x_scale_factor: scale,
            y_scale_factor: scale,
            z_scale_factor: scale,
            rotation: round6(rotation_rad.to_degrees()),
            ..Default::default()
        };
        for (tag, value) in attributes {
            let att = Attribute {
                location: location.clone(),
                text_height: self.len(self.text_height_m),
                attribute_tag: tag.to_string(),
                value: value.to_string(),
                ..Default::default()
            };
            ins.add_attribute(&mut self.drawing, att);
        }
        self.push(layer, EntityType::Insert(ins))
    }

    /// Writes the drawing as ASCII DXF (CRLF line ends). Checks first that every INSERT names a
    /// defined block, and renders to memory before touching `path`, so a
    /// failure never leaves a truncated file. The dxf crate's writer can
    /// panic (e.g. under `TZ=Europe/Stockholm`); that is caught and reported.
    /// Attributes are written single-line (see `write_patch.rs`) so that they
    /// survive a reload with the dxf crate.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), PlanError> {
        let path = path.as_ref();
        let fail = |message: String| PlanError::Write {
            path: path.to_path_buf(),
            message,
        };
        for e in self.drawing.entities() {
            if let EntityType::Insert(ins) = &e.specific
                && !self.drawing.blocks().any(|b| b.name == ins.name)
            {
                return Err(fail(format!(
                    "INSERT {:X} on layer `{}` names block `{}`, which is not defined",
                    e.common.handle.0, e.common.layer, ins.name
                )));
            }
        }
        let mut bytes = Vec::new();
        match catch_unwind(AssertUnwindSafe(|| self.drawing.save(&mut bytes))) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(fail(e.to_string())),
            Err(p) => {
                let msg = p
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".into());
                return Err(fail(format!(
                    "the DXF writer crashed ({msg}); if TZ is Europe/Stockholm, set TZ=UTC"
                )));
            }
        }
        let bytes = patch::single_line_attributes(&bytes);
        std::fs::write(path, bytes).map_err(|e| fail(e.to_string()))
    }

    fn push_coloured(&mut self, layer: &str, specific: EntityType, aci: i16) -> String {
        let mut e = Entity::new(specific);
        e.common.layer = layer.to_string();
        e.common.color = Color::from_index(aci.clamp(1, 255) as u8);
        format!("{:X}", self.drawing.add_entity(e).common.handle.0)
    }

    fn push(&mut self, layer: &str, specific: EntityType) -> String {
        let mut e = Entity::new(specific);
        e.common.layer = layer.to_string();
        format!("{:X}", self.drawing.add_entity(e).common.handle.0)
    }

    fn entity_type(&self, item: &WriteEntity) -> EntityType {
        match item {
            WriteEntity::Line { a, b } => {
                EntityType::Line(Line::new(self.to_dxf(*a), self.to_dxf(*b)))
            }
            WriteEntity::Polyline { points, closed } => {
                let vertices = points
                    .iter()
                    .map(|p| LwPolylineVertex {
                        x: self.len(p.x),
                        y: self.len(p.y),
                        ..Default::default()
                    })
                    .collect();
                let mut pl = LwPolyline {
                    vertices,
                    ..Default::default()
                };
                pl.set_is_closed(*closed);
                EntityType::LwPolyline(pl)
            }
            WriteEntity::Circle { center, radius } => {
                EntityType::Circle(Circle::new(self.to_dxf(*center), self.len(*radius)))
            }
            WriteEntity::Point(p) => EntityType::ModelPoint(ModelPoint::new(self.to_dxf(*p))),
        }
    }

    /// Metres → drawing units, rounded to 10⁻⁶ units.
    fn len(&self, m: f64) -> f64 {
        round6(m * self.per_m)
    }

    fn to_dxf(&self, p: Point) -> dxf::Point {
        dxf::Point::new(self.len(p.x), self.len(p.y), 0.0)
    }
}

fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn dxf_units(u: Units) -> DxfUnits {
    match u {
        Units::Unitless => DxfUnits::Unitless,
        Units::Mm => DxfUnits::Millimeters,
        Units::Cm => DxfUnits::Centimeters,
        Units::Dm => DxfUnits::Decimeters,
        Units::M => DxfUnits::Meters,
        Units::In => DxfUnits::Inches,
        Units::Ft => DxfUnits::Feet,
        Units::UsFt => DxfUnits::USSurveyFeet,
    }
}

#[path = "write_patch.rs"]
mod patch;

#[cfg(test)]
#[path = "write_tests.rs"]
mod tests;
