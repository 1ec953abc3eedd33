//! Curve entities → point chains in metres, through a [`Xf`].

use super::xform::{Xf, arc_points, bulge_points};
use crate::geom::Point;
use dxf::entities::{Arc, LwPolyline, Polyline};

/// A chain of world points (metres) and whether it closes on itself.
pub(super) struct Chain {
    pub points: Vec<Point>,
    pub closed: bool,
}

/// Why a POLYLINE is not a plan outline.
pub(super) enum PolylineKind {
    Flat,
    Skipped(&'static str),
}

pub(super) fn ocs_of(v: &dxf::Vector) -> Xf {
    Xf::ocs([v.x, v.y, v.z])
}

/// Vertices with bulges (local coordinates) → world chain; arcs tessellated.
fn bulged_chain(verts: &[(Point, f64)], closed: bool, xf: &Xf) -> Chain {
    let mut local = Vec::new();
    for (i, (p, bulge)) in verts.iter().enumerate() {
        let next = if i + 1 < verts.len() {
            Some(verts[i + 1].0)
        } else if closed && verts.len() > 1 {
            Some(verts[0].0)
        } else {
            None
        };
        match next {
            Some(q) => local.extend(bulge_points(*p, q, *bulge, xf)),
            None => local.push(*p),
        }
    }
    Chain {
        points: local.iter().map(|p| xf.apply(p.x, p.y)).collect(),
        closed,
    }
}

/// LWPOLYLINE: vertices are in its object coordinate system.
pub(super) fn lwpolyline(lw: &LwPolyline, xf: &Xf) -> Chain {
    let xf = xf.then_after(&ocs_of(&lw.extrusion_direction));
    let verts: Vec<(Point, f64)> = lw
        .vertices
        .iter()
        .map(|v| (Point::new(v.x, v.y), v.bulge))
        .collect();
    bulged_chain(&verts, lw.is_closed(), &xf)
}

/// What kind of POLYLINE this is; only 2D ones are outlines.
pub(super) fn polyline_kind(pl: &Polyline) -> PolylineKind {
    if pl.is_polyface_mesh() {
        PolylineKind::Skipped("a polyface mesh")
    } else if pl.is_3d_polygon_mesh() {
        PolylineKind::Skipped("a 3D polygon mesh")
    } else if pl.is_3d_polyline() {
        PolylineKind::Skipped("a 3D polyline")
    } else {
        PolylineKind::Flat
    }
}

/// 2D POLYLINE: vertices in its OCS; spline frame control points are not on the curve.
pub(super) fn polyline(pl: &Polyline, xf: &Xf) -> Chain {
    let xf = xf.then_after(&ocs_of(&pl.normal));
    let verts: Vec<(Point, f64)> = pl
        .vertices()
        .filter(|v| !v.is_spline_frame_control_point())
        .map(|v| (Point::new(v.location.x, v.location.y), v.bulge))
        .collect();
    bulged_chain(&verts, pl.is_closed(), &xf)
}

/// ARC: counter-clockwise from start to end angle (degrees) in its OCS.
/// Equal angles are read as a full turn.
pub(super) fn arc(a: &Arc, xf: &Xf) -> Chain {
    let xf = xf.then_after(&ocs_of(&a.normal));
    let mut sweep = (a.end_angle - a.start_angle).rem_euclid(360.0);
    if sweep == 0.0 {
        sweep = 360.0;
    }
    let c = Point::new(a.center.x, a.center.y);
    let local = arc_points(
        c,
        a.radius,
        a.start_angle.to_radians(),
        sweep.to_radians(),
        &xf,
    );
    Chain {
        points: local.iter().map(|p| xf.apply(p.x, p.y)).collect(),
        closed: false,
    }
}

/// A full circle as a closed chain (for circles under non-uniform block scale).
pub(super) fn circle_chain(center: Point, radius: f64, xf: &Xf) -> Chain {
    let mut local = arc_points(center, radius, 0.0, std::f64::consts::TAU, xf);
    local.pop();
    Chain {
        points: local.iter().map(|p| xf.apply(p.x, p.y)).collect(),
        closed: true,
    }
}

/// True when the chain is usable: finite and with at least two distinct points.
pub(super) fn chain_usable(points: &[Point]) -> Result<(), &'static str> {
    if points.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err("has non-finite coordinates");
    }
    let first = points.first().ok_or("has no vertices")?;
    if points.iter().all(|p| p == first) {
        return Err("has fewer than 2 distinct points");
    }
    Ok(())
}
