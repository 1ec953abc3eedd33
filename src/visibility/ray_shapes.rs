//! Exact ray intersections against the two leaf shapes of the caster: a line
//! segment and a circle. Works in parry's glam vectors (`DVec2`), metres.
//!
//! Hits closer than [`MIN_TOI`] are ignored: a ray whose origin touches a
//! surface would otherwise report a time of impact of 0 against it (the parry
//! trap noted in rust-stack.md).

use parry2d_f64::math::Vector;

/// Shortest accepted time of impact, metres (rays are cast with unit direction).
/// Far below any lidar's minimum range, far above f64 rounding at site scale.
pub(crate) const MIN_TOI: f64 = 1e-7;

/// A ray hit on one leaf: distance along the unit ray, the unit surface normal
/// facing the ray origin, and the position along the leaf in [0, 1].
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LeafHit {
    pub toi: f64,
    pub normal: Vector,
    pub param: f64,
}

fn cross(a: Vector, b: Vector) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Ray `origin + t·dir` (unit `dir`) against segment `a`–`b`, for
/// `MIN_TOI < t <= max_toi`. A ray parallel to the segment (including one
/// running along it) misses: an edge-on face returns nothing.
pub(crate) fn ray_segment(
    origin: Vector,
    dir: Vector,
    a: Vector,
    b: Vector,
    max_toi: f64,
) -> Option<LeafHit> {
    let e = b - a;
    let denom = cross(dir, e);
    // Parallel within rounding of the segment's own length.
    if denom.abs() <= 1e-14 * e.length().max(1e-300) {
        return None;
    }
    let ao = a - origin;
    // origin + t·dir = a + s·e  ⇒  t = (ao × e) / (dir × e),  s = (ao × dir) / (dir × e)
    let t = cross(ao, e) / denom;
    let s = cross(ao, dir) / denom;
    let slack = 1e-12;
    if !(t > MIN_TOI && t <= max_toi && (-slack..=1.0 + slack).contains(&s)) {
        return None;
    }
    let mut n = Vector::new(-e.y, e.x).normalize();
    if n.dot(dir) > 0.0 {
        n = -n;
    }
    Some(LeafHit {
        toi: t,
        normal: n,
        param: s.clamp(0.0, 1.0),
    })
}

/// Ray (unit `dir`) against the circle of `center` and `radius`: the first
/// crossing with `MIN_TOI < t <= max_toi`. From inside, that is the exit point.
/// `param` is the polar angle of the hit point / 2π, in [0, 1).
pub(crate) fn ray_circle(
    origin: Vector,
    dir: Vector,
    center: Vector,
    radius: f64,
    max_toi: f64,
) -> Option<LeafHit> {
    let f = origin - center;
    let b = f.dot(dir);
    let c = f.length_squared() - radius * radius;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let t = [-b - sq, -b + sq]
        .into_iter()
        .find(|&t| t > MIN_TOI && t <= max_toi)?;
    let p = origin + dir * t - center;
    let mut n = p.normalize_or_zero();
    if n.dot(dir) > 0.0 {
        n = -n;
    }
    let param = p.y.atan2(p.x).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU;
    Some(LeafHit {
        toi: t,
        normal: n,
        param: if param >= 1.0 { 0.0 } else { param },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn v(x: f64, y: f64) -> Vector {
        Vector::new(x, y)
    }

    #[test]
    fn segment_hit_head_on_gives_distance_param_and_facing_normal() {
        let h = ray_segment(v(0.0, 0.0), v(1.0, 0.0), v(2.0, -1.0), v(2.0, 3.0), 10.0).unwrap();
        assert_relative_eq!(h.toi, 2.0);
        assert_relative_eq!(h.param, 0.25);
        assert_relative_eq!(h.normal.x, -1.0);
    }

    #[test]
    fn segment_miss_cases() {
        let (a, b) = (v(2.0, -1.0), v(2.0, 1.0));
        // Behind the origin, beyond max range, past the end point, parallel, collinear.
        assert!(ray_segment(v(0.0, 0.0), v(-1.0, 0.0), a, b, 10.0).is_none());
        assert!(ray_segment(v(0.0, 0.0), v(1.0, 0.0), a, b, 1.5).is_none());
        assert!(ray_segment(v(0.0, 2.0), v(1.0, 0.0), a, b, 10.0).is_none());
        assert!(ray_segment(v(0.0, 0.0), v(0.0, 1.0), a, b, 10.0).is_none());
        assert!(ray_segment(v(2.0, -5.0), v(0.0, 1.0), a, b, 10.0).is_none());
    }

    #[test]
    fn origin_on_segment_is_not_a_zero_range_hit() {
        assert!(ray_segment(v(2.0, 0.0), v(1.0, 0.0), v(2.0, -1.0), v(2.0, 1.0), 10.0).is_none());
        assert!(ray_segment(v(2.0, 0.0), v(-1.0, 0.0), v(2.0, -1.0), v(2.0, 1.0), 10.0).is_none());
    }

    #[test]
    fn circle_front_and_inside_hits() {
        let h = ray_circle(v(0.0, 0.0), v(1.0, 0.0), v(5.0, 0.0), 1.0, 10.0).unwrap();
        assert_relative_eq!(h.toi, 4.0);
        assert_relative_eq!(h.normal.x, -1.0);
        assert_relative_eq!(h.param, 0.5);
        let inside = ray_circle(v(5.0, 0.0), v(0.0, 1.0), v(5.0, 0.0), 1.0, 10.0).unwrap();
        assert_relative_eq!(inside.toi, 1.0);
        assert_relative_eq!(inside.param, 0.25);
        assert!(ray_circle(v(0.0, 0.0), v(0.0, 1.0), v(5.0, 0.0), 1.0, 10.0).is_none());
        // Starting on the surface and leaving: no hit at 0.
        assert!(ray_circle(v(4.0, 0.0), v(-1.0, 0.0), v(5.0, 0.0), 1.0, 10.0).is_none());
    }
}
