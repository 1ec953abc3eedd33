//! The mapped reflectors written into a copy of the site drawing, on their
//! own layer, each a block INSERT (a circle of the reflector's diameter)
//! carrying its id.

use super::ReflectorMap;
use crate::plan::{PlanError, PlanWriter, WriteEntity};
use crate::sequence::Project;
use std::path::Path;

/// The layer the mapped (and surveyed) reflectors are drawn on. It matches
/// the default `*REFLECT*` pattern: the copy is to look at; a run reads
/// `reflectors.csv` instead.
pub const MAPPED_LAYER: &str = "REFLECTORS-MAPPED";

/// The block each mapped reflector is an INSERT of.
const MAPPED_BLOCK: &str = "PLANSIGHT-REFLECTOR-MAPPED";

/// Writes a copy of `project`'s drawing with every reflector `map` writes
/// (mapped or surveyed) added on [`MAPPED_LAYER`], to `out` (never over the
/// original).
pub fn write_mapped_dxf(
    project: &Project,
    map: &ReflectorMap,
    out: &Path,
) -> Result<(), PlanError> {
    let mut w = PlanWriter::copy_of(&project.plan.path, project.plan.units, out)?;
    let diameter = crate::landmarks::nominal_diameter(&project.plan.reflectors).unwrap_or(0.06);
    // Magenta: apart from the drawn reflectors, whatever colour they have.
    w.add_layer_coloured(MAPPED_LAYER, 6);
    w.define_block(
        MAPPED_BLOCK,
        &[WriteEntity::Circle {
            center: crate::geom::Point::origin(),
            radius: diameter / 2.0,
        }],
    );
    for r in &map.reflectors {
        if let Some(p) = r.written_position() {
            w.insert(
                MAPPED_LAYER,
                MAPPED_BLOCK,
                p,
                0.0,
                1.0,
                &[("ID", r.id.as_str())],
            );
        }
    }
    w.save(out)
}
