//! Block INSERTs: stations, block reflectors, and recursive expansion of
//! everything else (MINSERT arrays included).

use super::convert::{Converter, Frame, MAX_DEPTH, MAX_EXPANDED};
use super::shapes::ocs_of;
use super::xform::Xf;
use crate::geom::{Point, Vec2};
use crate::plan::{Role, Source, Station};
use dxf::entities::{EntityType, Insert};

impl<'a> Converter<'a> {
    pub(super) fn insert(
        &mut self,
        ins: &'a Insert,
        source: Source,
        role: Option<Role>,
        frame: &Frame,
    ) {
        let Some(block) = self.blocks.get(&ins.name.to_ascii_uppercase()).copied() else {
            self.skip(
                "INSERT",
                &source,
                &format!("refers to a missing block `{}`", ins.name),
            );
            return;
        };
        let cells = insert_cells(ins);
        match role {
            Some(Role::Station) | Some(Role::Reflector) if cells.len() > 1 => {
                self.skip(
                    "INSERT",
                    &source,
                    "is a MINSERT array; a station or reflector must be a single INSERT",
                );
            }
            Some(Role::Station) => self.station_insert(
                ins,
                &block.base_point,
                source,
                &cell_xf(frame, ins, block, 0.0, 0.0),
            ),
            Some(Role::Reflector) => {
                self.reflector_insert(ins, block, source, &cell_xf(frame, ins, block, 0.0, 0.0))
            }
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
                self.expand_insert(ins, block, &source, frame, cells);
            }
        }
    }

    /// A station drawn as a block, at the block's base point placed by `xf`.
    fn station_insert(&mut self, ins: &Insert, base: &dxf::Point, source: Source, xf: &Xf) {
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

    /// Everything else in the block, once per cell of the (M)INSERT, until
    /// the expansion limit.
    fn expand_insert(
        &mut self,
        ins: &Insert,
        block: &'a dxf::Block,
        source: &Source,
        frame: &Frame,
        cells: Vec<(usize, usize)>,
    ) {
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
                xf: cell_xf(frame, ins, block, col as f64, row as f64),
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
}

/// The transform of the copy at (`col`, `row`) of `ins` in `frame`: block
/// coordinates (from its base point) to drawing coordinates.
fn cell_xf(frame: &Frame, ins: &Insert, block: &dxf::Block, col: f64, row: f64) -> Xf {
    let base = &block.base_point;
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
