//! The advised reflectors written into a copy of the site drawing, on the
//! layer of its reflectors and drawn as they are (the same block INSERT with
//! an `ID` attribute, or a CIRCLE).

use super::advise::{Advice, AdviseError};
use crate::plan::{PlanError, PlanWriter};
use crate::sequence::Project;
use dxf::Drawing;
use dxf::entities::EntityType;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

/// How the drawing draws its reflectors.
enum Style {
    Insert {
        block: String,
        scale: f64,
        tag: Option<String>,
        /// Circle centre relative to the insertion point, metres.
        offset: crate::geom::Vec2,
    },
    Circle,
}

/// Writes a copy of `project`'s drawing with every advised position added as
/// a reflector, to `out` (never over the original).
pub fn write_advice_dxf(project: &Project, advice: &Advice, out: &Path) -> Result<(), AdviseError> {
    let src = &project.plan.path;
    let fail = |message: String| PlanError::Write {
        path: out.to_path_buf(),
        message,
    };
    if same_file(src, out) {
        return Err(fail(format!(
            "refusing to overwrite the original drawing {}: give another --write path",
            src.display()
        ))
        .into());
    }
    let drawing = match catch_unwind(AssertUnwindSafe(|| Drawing::load_file(src))) {
        Ok(Ok(d)) => d,
        Ok(Err(e)) => return Err(fail(format!("reading {}: {e}", src.display())).into()),
        Err(_) => {
            return Err(fail(format!("the DXF reader crashed on {}", src.display())).into());
        }
    };
    let first = &project.plan.reflectors[0];
    let layer = first.source.layer.clone();
    let style = style_of(&drawing, &first.source.handle, project.plan.scale_to_m);
    let mut w = PlanWriter::from_drawing(drawing, project.plan.units);
    for (p, r) in advice.positions.iter().zip(advice.reflectors(&layer)) {
        match &style {
            Style::Insert {
                block,
                scale,
                tag,
                offset,
            } => {
                let attrs: Vec<(&str, &str)> = tag
                    .as_deref()
                    .map(|t| vec![(t, p.id.as_str())])
                    .unwrap_or_default();
                w.insert(&layer, block, r.center - offset, 0.0, *scale, &attrs);
            }
            Style::Circle => {
                w.circle(&layer, r.center, r.diameter / 2.0);
            }
        }
    }
    w.save(out)?;
    Ok(())
}

/// The style of the reflector entity with this handle (`<insert>/<circle>` for
/// block reflectors).
fn style_of(drawing: &Drawing, handle: &str, scale_to_m: f64) -> Style {
    let top = handle.split('/').next().unwrap_or(handle);
    let Ok(h) = u64::from_str_radix(top, 16) else {
        return Style::Circle;
    };
    let found = drawing.entities().find(|e| e.common.handle.0 == h);
    match found.map(|e| &e.specific) {
        Some(EntityType::Insert(ins))
            if (ins.x_scale_factor - ins.y_scale_factor).abs() < 1e-12 =>
        {
            let tag = ins
                .attributes()
                .map(|a| a.attribute_tag.trim().to_string())
                .find(|t| t.eq_ignore_ascii_case("ID") || t.eq_ignore_ascii_case("NAME"));
            // The reader takes the block's largest circle as the reflector.
            let Some(block) = drawing.blocks().find(|b| b.name == ins.name) else {
                return Style::Circle;
            };
            let centre = block
                .entities
                .iter()
                .filter_map(|e| match &e.specific {
                    EntityType::Circle(c) if c.radius.is_finite() && c.radius > 0.0 => Some(c),
                    _ => None,
                })
                .max_by(|a, b| a.radius.total_cmp(&b.radius))
                .map(|c| {
                    (
                        c.center.x - block.base_point.x,
                        c.center.y - block.base_point.y,
                    )
                });
            let Some((cx, cy)) = centre else {
                return Style::Circle;
            };
            let k = ins.x_scale_factor * scale_to_m;
            Style::Insert {
                block: ins.name.clone(),
                scale: ins.x_scale_factor,
                tag,
                offset: crate::geom::Vec2::new(cx * k, cy * k),
            }
        }
        _ => Style::Circle,
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}
