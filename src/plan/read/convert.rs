//! Modelspace entities → walls, reflectors, stations and fixed structures, with
//! block INSERTs expanded recursively.

use super::names::type_name;
use super::raw_scan::{AsciiScan, RawEntity, align};
use super::shapes::{self, Chain, PolylineKind, ocs_of};
use super::warn::Warnings;
use super::xform::Xf;
use crate::geom::{Aabb, Point, Vec2};
use crate::plan::{Fixed, Geometry, LayerRoles, Reflector, Role, Source, Station, Wall};
use dxf::entities::{Entity, EntityType, Insert};
use std::collections::{HashMap, HashSet};

/// Deepest block nesting followed (real drawings use 1–3 levels).
const MAX_DEPTH: usize = 16;
/// Most block entities expanded in total, against MINSERT/nesting blow-ups.
const MAX_EXPANDED: usize = 2_000_000;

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
    xf: Xf,
    layer: Option<String>,
    prefix: String,
    blocks: Vec<String>,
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
    blocks: HashMap<String, &'a dxf::Block>,
    /// Block name (upper case) → the id of each of its entities.
    block_ids: HashMap<String, Vec<String>>,
    roles: &'a LayerRoles,
    ids: HashSet<String>,
    expanded: usize,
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
                self.outline(kind, source, role, Ok(shapes::lwpolyline(lw, xf)));
            }
            EntityType::Polyline(pl) => {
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
    fn circle(&mut self, source: Source, role: Option<Role>, c: Point, r: f64, xf: &Xf) {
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

    fn insert(&mut self, ins: &'a Insert, source: Source, role: Option<Role>, frame: &Frame) {
        let Some(block) = self.blocks.get(&ins.name.to_ascii_uppercase()).copied() else {
            self.skip(
                "INSERT",
                &source,
                &format!("refers to a missing block `{}`", ins.name),
            );
            return;
        };
        let cells = insert_cells(ins);
        let base = &block.base_point;
        let cell_xf = |col: f64, row: f64| {
            frame
                .xf
                .then_after(&ocs_of(&ins.extrusion_direction))
                .then_after(&Xf::translate(ins.location.x, ins.location.y))
                .then_after(&Xf::rotate(ins.rotation.to_radians()))
                .then_after(&Xf::translate(
                    col * ins.column_spacing,
                    row * ins.row_spacing,
                ))
                .then_after(&Xf::scale_xy(ins.x_scale_factor, ins.y_scale_factor))
                .then_after(&Xf::translate(-base.x, -base.y))
        };
        match role {
            Some(Role::Station) | Some(Role::Reflector) if cells.len() > 1 => {
                self.skip(
                    "INSERT",
                    &source,
                    "is a MINSERT array; a station or reflector must be a single INSERT",
                );
            }
            Some(Role::Station) => {
                let xf = cell_xf(0.0, 0.0);
                let position = xf.apply(base.x, base.y);
                // Heading = direction of the block's +x axis in the drawing,
                // so mirroring and OCS flips turn it as they turn the symbol.
                let dir = xf.apply_vec(Vec2::new(1.0, 0.0));
                let heading = dir.y.atan2(dir.x);
                if !(position.x.is_finite() && position.y.is_finite() && heading.is_finite()) {
                    self.skip("INSERT", &source, "has non-finite position or rotation");
                    return;
                }
                self.out.extents.extend(&position);
                let id = self.unique_id(attribute_id(ins).unwrap_or_else(|| source.handle.clone()));
                self.out.stations.push(Station {
                    id,
                    source,
                    position,
                    heading: Some(crate::geom::wrap_angle(heading)),
                });
            }
            Some(Role::Reflector) => self.reflector_insert(ins, block, source, &cell_xf(0.0, 0.0)),
            _ => {
                if frame.blocks.len() >= MAX_DEPTH {
                    self.skip(
                        "INSERT",
                        &source,
                        &format!("nests blocks deeper than {MAX_DEPTH} levels"),
                    );
                    return;
                }
                if frame
                    .blocks
                    .iter()
                    .any(|b| b.eq_ignore_ascii_case(&block.name))
                {
                    self.skip(
                        "INSERT",
                        &source,
                        &format!("makes block `{}` contain itself", block.name),
                    );
                    return;
                }
                let multi = cells.len() > 1;
                for (row, col) in cells {
                    let cell = if multi {
                        format!("@{row},{col}")
                    } else {
                        String::new()
                    };
                    let mut blocks = frame.blocks.clone();
                    blocks.push(block.name.clone());
                    let inner = Frame {
                        xf: cell_xf(col as f64, row as f64),
                        layer: Some(source.layer.clone()),
                        prefix: format!("{}{cell}/", source.handle),
                        blocks,
                    };
                    let ids = self
                        .block_ids
                        .get(&block.name.to_ascii_uppercase())
                        .cloned()
                        .unwrap_or_default();
                    for (e, own) in block.entities.iter().zip(&ids) {
                        self.expanded += 1;
                        if self.expanded > MAX_EXPANDED {
                            self.warnings.add("limit", format!("Stopped expanding blocks after {MAX_EXPANDED} entities; the rest of the drawing's block content is missing."));
                            return;
                        }
                        self.visit(e, own, &inner);
                    }
                }
            }
        }
    }

    /// A reflector drawn as a block: the largest CIRCLE directly in the block.
    fn reflector_insert(&mut self, ins: &Insert, block: &dxf::Block, source: Source, xf: &Xf) {
        let largest = block
            .entities
            .iter()
            .filter_map(|e| match &e.specific {
                EntityType::Circle(c) if c.radius.is_finite() && c.radius > 0.0 => Some(c),
                _ => None,
            })
            .max_by(|a, b| a.radius.total_cmp(&b.radius));
        let Some(c) = largest else {
            self.skip(
                "INSERT",
                &source,
                &format!(
                    "is on a reflector layer but block `{}` has no CIRCLE",
                    block.name
                ),
            );
            return;
        };
        let id = attribute_id(ins);
        let before = self.out.reflectors.len();
        let cxf = xf.then_after(&ocs_of(&c.normal));
        self.circle(
            source,
            Some(Role::Reflector),
            Point::new(c.center.x, c.center.y),
            c.radius,
            &cxf,
        );
        if let (Some(id), Some(r)) = (id, self.out.reflectors.get(before)) {
            // Swap the handle id for the attribute id now that it is placed.
            let handle_id = r.id.clone();
            self.ids.remove(&handle_id);
            let id = self.unique_id(id);
            self.out.reflectors[before].id = id;
        }
    }

    fn unique_id(&mut self, id: String) -> String {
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

    fn skip(&mut self, kind: &str, source: &Source, why: &str) {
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

/// (row, column) of every copy: one for an INSERT, rows × columns for a MINSERT.
fn insert_cells(ins: &Insert) -> Vec<(usize, usize)> {
    let rows = ins.row_count.max(1) as usize;
    let cols = ins.column_count.max(1) as usize;
    (0..rows)
        .flat_map(|r| (0..cols).map(move |c| (r, c)))
        .collect()
}

/// The value of an `ID` (preferred) or `NAME` attribute, case-insensitive.
fn attribute_id(ins: &Insert) -> Option<String> {
    ["ID", "NAME"].iter().find_map(|tag| {
        ins.attributes()
            .find(|a| a.attribute_tag.trim().eq_ignore_ascii_case(tag))
            .map(|a| a.value.trim().to_string())
            .filter(|v| !v.is_empty())
    })
}
