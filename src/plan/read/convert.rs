//! Modelspace entities → walls, reflectors, stations and fixed structures, with
//! block INSERTs expanded recursively.

use super::names::type_name;
use super::raw_scan::{AsciiScan, RawEntity, align};
use super::shapes::{self, Chain, PolylineKind, ocs_of};
use super::warn::Warnings;
use super::xform::Xf;
use crate::geom::{Aabb, Point};
use crate::plan::{Fixed, Geometry, LayerRoles, Reflector, Role, Source, Station, Wall};
use dxf::entities::{Entity, EntityType};
use std::collections::{HashMap, HashSet};

/// Deepest block nesting followed (real drawings use 1–3 levels).
pub(super) const MAX_DEPTH: usize = 16;
/// Most block entities expanded in total, against MINSERT/nesting blow-ups.
pub(super) const MAX_EXPANDED: usize = 2_000_000;

/// What the conversion produced.
pub(super) struct Output {
    pub walls: Vec<Wall>,
    pub reflectors: Vec<Reflector>,
    pub stations: Vec<Station>,
    pub fixed: Vec<Fixed>,
    pub extents: Aabb,
}

/// Where a (possibly nested) entity sits: block → metres transform, the layer
/// a `0`-layer entity inherits, and the handle path so far.
#[derive(Clone)]
pub(super) struct Frame {
    pub(super) xf: Xf,
    pub(super) layer: Option<String>,
    pub(super) prefix: String,
    pub(super) blocks: Vec<String>,
}

impl Frame {
    /// The modelspace frame: drawing units → metres.
    pub fn root(scale_to_m: f64) -> Frame {
        Frame {
            xf: Xf::scale(scale_to_m),
            layer: None,
            prefix: String::new(),
            blocks: Vec::new(),
        }
    }
}

/// Walks entities; holds the block table and the results.
pub(super) struct Converter<'a> {
    pub(super) blocks: HashMap<String, &'a dxf::Block>,
    /// Block name (upper case) → the id of each of its entities.
    pub(super) block_ids: HashMap<String, Vec<String>>,
    roles: &'a LayerRoles,
    pub(super) ids: HashSet<String>,
    pub(super) expanded: usize,
    pub out: Output,
    pub warnings: Warnings,
}

impl<'a> Converter<'a> {
    /// `raw` is the scan of an ASCII file, for the file's own handles.
    pub fn new(drawing: &'a dxf::Drawing, raw: Option<&AsciiScan>, roles: &'a LayerRoles) -> Self {
        let block_ids = drawing
            .blocks()
            .map(|b| {
                let key = b.name.to_ascii_uppercase();
                let raw_block = raw.map(|r| r.blocks.get(&key).map_or(&[][..], Vec::as_slice));
                let ents: Vec<&Entity> = b.entities.iter().collect();
                (key, entity_ids(&ents, raw_block))
            })
            .collect();
        Converter {
            blocks: drawing
                .blocks()
                .map(|b| (b.name.to_ascii_uppercase(), b))
                .collect(),
            block_ids,
            roles,
            ids: HashSet::new(),
            expanded: 0,
            out: Output {
                walls: Vec::new(),
                reflectors: Vec::new(),
                stations: Vec::new(),
                fixed: Vec::new(),
                extents: Aabb::empty(),
            },
            warnings: Warnings::default(),
        }
    }

    /// Converts one entity whose own id (handle) is `own`.
    pub fn visit(&mut self, e: &'a Entity, own: &str, frame: &Frame) {
        let layer = match &frame.layer {
            Some(parent) if e.common.layer == "0" => parent.clone(),
            _ => e.common.layer.clone(),
        };
        let source = Source {
            layer,
            handle: format!("{}{own}", frame.prefix),
        };
        let role = self.roles.role_of(&source.layer);
        let xf = &frame.xf;
        let kind = type_name(&e.specific);
        match &e.specific {
            EntityType::Line(l) => {
                let chain = Chain {
                    points: vec![xf.apply(l.p1.x, l.p1.y), xf.apply(l.p2.x, l.p2.y)],
                    closed: false,
                };
                self.outline(kind, source, role, Ok(chain));
            }
            EntityType::LwPolyline(lw) => {
                let width = lw.vertices.iter().fold(lw.constant_width.abs(), |w, v| {
                    w.max(v.starting_width.abs()).max(v.ending_width.abs())
                });
                self.width_ignored(kind, &source, role, width);
                self.outline(kind, source, role, Ok(shapes::lwpolyline(lw, xf)));
            }
            EntityType::Polyline(pl) => {
                let width = pl.vertices().fold(
                    pl.default_starting_width
                        .abs()
                        .max(pl.default_ending_width.abs()),
                    |w, v| w.max(v.starting_width.abs()).max(v.ending_width.abs()),
                );
                self.width_ignored(kind, &source, role, width);
                let chain = match shapes::polyline_kind(pl) {
                    PolylineKind::Flat => Ok(shapes::polyline(pl, xf)),
                    PolylineKind::Skipped(what) => Err(what),
                };
                self.outline(kind, source, role, chain);
            }
            EntityType::Arc(a) => self.outline(kind, source, role, Ok(shapes::arc(a, xf))),
            EntityType::Circle(c) => {
                let xf = xf.then_after(&ocs_of(&c.normal));
                self.circle(
                    source,
                    role,
                    Point::new(c.center.x, c.center.y),
                    c.radius,
                    &xf,
                );
            }
            EntityType::ModelPoint(p) => {
                let at = xf.apply(p.location.x, p.location.y);
                if !(at.x.is_finite() && at.y.is_finite()) {
                    self.skip(kind, &source, "has non-finite coordinates");
                    return;
                }
                self.out.extents.extend(&at);
                match role {
                    Some(Role::Station) => {
                        let id = self.unique_id(source.handle.clone());
                        self.out.stations.push(Station {
                            id,
                            source,
                            position: at,
                            heading: None,
                        });
                    }
                    Some(r) => self.misplaced(kind, &source, r),
                    None => {}
                }
            }
            EntityType::Insert(ins) => self.insert(ins, source, role, frame),
            _ => {
                if let Some(r) = role {
                    self.misplaced(kind, &source, r);
                }
            }
        }
    }

    /// A wall or fixed outline (or geometry for the extents only).
    fn outline(
        &mut self,
        kind: &str,
        source: Source,
        role: Option<Role>,
        chain: Result<Chain, &'static str>,
    ) {
        let chain = match chain {
            Ok(c) => c,
            Err(what) => {
                self.skip(kind, &source, &format!("is {what}, not a 2D outline"));
                return;
            }
        };
        if let Err(why) = shapes::chain_usable(&chain.points) {
            if role.is_some() {
                self.skip(kind, &source, why);
            }
            return;
        }
        chain.points.iter().for_each(|p| self.out.extents.extend(p));
        let geometry = Geometry::Polyline {
            points: chain.points,
            closed: chain.closed,
        };
        self.place(kind, source, role, geometry);
    }

    fn place(&mut self, kind: &str, source: Source, role: Option<Role>, geometry: Geometry) {
        match role {
            Some(Role::Wall) => {
                let id = self.unique_id(source.handle.clone());
                self.out.walls.push(Wall {
                    id,
                    source,
                    geometry,
                });
            }
            Some(Role::Fixed) => {
                let id = self.unique_id(source.handle.clone());
                self.out.fixed.push(Fixed {
                    id,
                    source,
                    geometry,
                });
            }
            Some(r) => self.misplaced(kind, &source, r),
            None => {}
        }
    }

    /// A CIRCLE (local centre and radius; `xf` includes its OCS).
    pub(super) fn circle(&mut self, source: Source, role: Option<Role>, c: Point, r: f64, xf: &Xf) {
        if !(r.is_finite() && r > 0.0) {
            if role.is_some() {
                self.skip("CIRCLE", &source, &format!("has radius {r}"));
            }
            return;
        }
        let center = xf.apply(c.x, c.y);
        let geometry = match xf.uniform_scale() {
            Some(s) => Geometry::Circle {
                center,
                radius: r * s,
            },
            None => {
                // A circle in a non-uniformly scaled block is an ellipse.
                let ch = shapes::circle_chain(c, r, xf);
                Geometry::Polyline {
                    points: ch.points,
                    closed: true,
                }
            }
        };
        let aabb = geometry.aabb();
        let corners = [aabb.min.x, aabb.min.y, aabb.max.x, aabb.max.y];
        if !corners.iter().all(|v| v.is_finite()) {
            self.skip("CIRCLE", &source, "has non-finite coordinates");
            return;
        }
        self.out.extents.merge(&aabb);
        match (role, geometry) {
            (Some(Role::Reflector), Geometry::Circle { center, radius }) => {
                let id = self.unique_id(source.handle.clone());
                self.out.reflectors.push(Reflector {
                    id,
                    source,
                    center,
                    diameter: 2.0 * radius,
                    sigma_m: None,
                });
            }
            (Some(Role::Reflector), _) => self.skip(
                "CIRCLE",
                &source,
                "is stretched into an ellipse by its block scale",
            ),
            (role, geometry) => self.place("CIRCLE", source, role, geometry),
        }
    }

    pub(super) fn unique_id(&mut self, id: String) -> String {
        if self.ids.insert(id.clone()) {
            return id;
        }
        let mut n = 2;
        loop {
            let cand = format!("{id}~{n}");
            if self.ids.insert(cand.clone()) {
                self.warnings.add(
                    "dup-id",
                    format!("Id `{id}` is used more than once; the later one is called `{cand}`."),
                );
                return cand;
            }
            n += 1;
        }
    }

    /// A wall or fixed polyline drawn with a width: only its centre line is
    /// read, so its faces are not where the width draws them.
    fn width_ignored(&mut self, kind: &str, source: &Source, role: Option<Role>, width: f64) {
        if !matches!(role, Some(Role::Wall | Role::Fixed)) || width.is_nan() || width <= 0.0 {
            return;
        }
        self.warnings.add(
            &format!("width {kind}"),
            format!(
                "Read {kind} {} on layer `{}` as its centre line: its width ({width} drawing units) is ignored, so the faces the width draws are not in the model; draw a wall's faces as lines or a closed outline.",
                source.handle, source.layer
            ),
        );
    }

    pub(super) fn skip(&mut self, kind: &str, source: &Source, why: &str) {
        self.warnings.add(
            &format!("skip {kind} {why}"),
            format!(
                "Skipped {kind} {} on layer `{}`: it {why}.",
                source.handle, source.layer
            ),
        );
    }

    fn misplaced(&mut self, kind: &str, source: &Source, role: Role) {
        let wants = match role {
            Role::Wall | Role::Fixed => "LINE, LWPOLYLINE, POLYLINE, ARC, CIRCLE or a block INSERT",
            Role::Reflector => "a CIRCLE or an INSERT of a block with a circle",
            Role::Station => "an INSERT or a POINT",
        };
        self.warnings.add(
            &format!("misplaced {kind} {role:?}"),
            format!(
                "Ignored {kind} {} on {role:?} layer `{}`: a {} must be {wants}.",
                source.handle,
                source.layer,
                format!("{role:?}").to_lowercase()
            ),
        );
    }
}

/// The id of each entity in a container: the file's handle when the raw scan
/// has it (the reader renumbers block entities), else the reader's handle for
/// binary files, else `E<n>` (1-based position), which is stable across loads.
pub(super) fn entity_ids(entities: &[&Entity], raw: Option<&[RawEntity]>) -> Vec<String> {
    let synth = |i: usize| format!("E{}", i + 1);
    match raw {
        Some(raw) => align(raw, entities.iter().map(|e| type_name(&e.specific)))
            .into_iter()
            .enumerate()
            .map(|(i, h)| h.unwrap_or_else(|| synth(i)))
            .collect(),
        None => entities
            .iter()
            .enumerate()
            .map(|(i, e)| match e.common.handle.is_empty() {
                true => synth(i),
                false => e.common.handle.as_string(),
            })
            .collect(),
    }
}
