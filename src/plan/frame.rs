//! A drawn wall's own frame: where its as-built offset is measured from.

use super::Geometry;
use crate::geom::{Point, Vec2};

/// A wall's own frame: where its offset is measured from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallFrame {
    /// The centre of its bounding box (the rotation is about it).
    pub centre: Point,
    /// The direction of its longest edge (unit).
    pub axis: Vec2,
    /// The axis turned left: a positive normal shift moves the wall this way.
    pub normal: Vec2,
    /// A closed outline: it has a thickness.
    pub solid: bool,
    /// The length of its longest edge, metres.
    pub length: f64,
}

impl WallFrame {
    /// The frame of a drawn outline.
    pub fn of(g: &Geometry) -> WallFrame {
        let b = g.aabb();
        let centre = Point::new((b.min.x + b.max.x) / 2.0, (b.min.y + b.max.y) / 2.0);
        let longest = g
            .segments()
            .iter()
            .map(|s| s.b - s.a)
            .max_by(|a, b| a.norm().total_cmp(&b.norm()));
        let length = match g {
            Geometry::Circle { radius, .. } => 2.0 * radius,
            _ => longest.map_or(0.0, |d| d.norm()),
        };
        let axis = (longest.and_then(|d| d.try_normalize(1e-12))).unwrap_or(Vec2::new(1.0, 0.0));
        let solid = matches!(g, Geometry::Polyline { closed: true, points } if points.len() > 2);
        WallFrame {
            centre,
            axis,
            normal: Vec2::new(-axis.y, axis.x),
            solid,
            length,
        }
    }
}
