//! Plane transforms from DXF object coordinates to metres, and arc tessellation.
//!
//! A [`Xf`] maps an entity's own 2D coordinates (OCS, block coordinates) all the
//! way to world metres: the unit scale is the last factor, so every length it
//! produces is already in metres.

use crate::geom::{Point, Vec2};

/// Largest chord error of a tessellated arc, in metres.
pub(super) const CHORD_TOL_M: f64 = 0.001;
/// Cap on segments per arc, so a huge radius cannot explode memory.
const MAX_ARC_SEGMENTS: usize = 4096;

/// 2D affine map `p ↦ M p + t` with `M = [[a, b], [c, d]]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Xf {
    a: f64,
    b: f64,
    c: f64,
    d: f64,
    t: Vec2,
}

impl Xf {
    /// Uniform scale about the origin (drawing units → metres).
    pub fn scale(s: f64) -> Xf {
        Xf::linear(s, 0.0, 0.0, s)
    }

    fn linear(a: f64, b: f64, c: f64, d: f64) -> Xf {
        Xf {
            a,
            b,
            c,
            d,
            t: Vec2::zeros(),
        }
    }

    /// Translation by (x, y).
    pub fn translate(x: f64, y: f64) -> Xf {
        Xf {
            t: Vec2::new(x, y),
            ..Xf::linear(1.0, 0.0, 0.0, 1.0)
        }
    }

    /// Counter-clockwise rotation by `rad`.
    pub fn rotate(rad: f64) -> Xf {
        let (s, c) = rad.sin_cos();
        Xf::linear(c, -s, s, c)
    }

    /// Axis scale (negative = mirror).
    pub fn scale_xy(sx: f64, sy: f64) -> Xf {
        Xf::linear(sx, 0.0, 0.0, sy)
    }

    /// Object coordinate system → world XY for extrusion direction `n`
    /// (the DXF "arbitrary axis algorithm"), projected onto the XY plane.
    /// `n = (0, 0, -1)` gives `x ↦ -x`, the mirrored case common in real files.
    pub fn ocs(n: [f64; 3]) -> Xf {
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if !(len.is_finite() && len > 0.0) {
            return Xf::scale(1.0);
        }
        let n = [n[0] / len, n[1] / len, n[2] / len];
        if (n[2] - 1.0).abs() < 1e-12 {
            return Xf::scale(1.0);
        }
        let cross = |u: [f64; 3], v: [f64; 3]| {
            [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ]
        };
        let unit = |v: [f64; 3]| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [v[0] / l, v[1] / l, v[2] / l]
        };
        let limit = 1.0 / 64.0;
        let ax = if n[0].abs() < limit && n[1].abs() < limit {
            unit(cross([0.0, 1.0, 0.0], n))
        } else {
            unit(cross([0.0, 0.0, 1.0], n))
        };
        let ay = unit(cross(n, ax));
        // Columns are the OCS axes seen from above.
        Xf::linear(ax[0], ay[0], ax[1], ay[1])
    }

    /// `self ∘ inner`: apply `inner` first.
    pub fn then_after(&self, inner: &Xf) -> Xf {
        Xf {
            a: self.a * inner.a + self.b * inner.c,
            b: self.a * inner.b + self.b * inner.d,
            c: self.c * inner.a + self.d * inner.c,
            d: self.c * inner.b + self.d * inner.d,
            t: self.apply_vec(inner.t) + self.t,
        }
    }

    /// Maps a point.
    pub fn apply(&self, x: f64, y: f64) -> Point {
        Point::from(self.apply_vec(Vec2::new(x, y)) + self.t)
    }

    /// Maps a direction (no translation).
    pub fn apply_vec(&self, v: Vec2) -> Vec2 {
        Vec2::new(self.a * v.x + self.b * v.y, self.c * v.x + self.d * v.y)
    }

    /// Largest stretch factor (largest singular value) of the linear part.
    pub fn max_stretch(&self) -> f64 {
        let (p, q) = self.stretches();
        p.max(q)
    }

    /// The common scale factor when the map is a similarity (rotation, uniform
    /// scale, maybe a mirror), else `None`.
    pub fn uniform_scale(&self) -> Option<f64> {
        let (p, q) = self.stretches();
        ((p - q).abs() <= 1e-9 * p.max(q).max(1e-300)).then_some(p)
    }

    fn stretches(&self) -> (f64, f64) {
        // Singular values of a 2×2 matrix in closed form.
        let e = (self.a + self.d) / 2.0;
        let f = (self.a - self.d) / 2.0;
        let g = (self.c + self.b) / 2.0;
        let h = (self.c - self.b) / 2.0;
        let q = (e * e + h * h).sqrt();
        let r = (f * f + g * g).sqrt();
        (q + r, (q - r).abs())
    }
}

/// Points of the arc about `center` with `radius`, from `start` sweeping `sweep`
/// radians (negative = clockwise), in local coordinates. The segment count keeps
/// the chord error ≤ [`CHORD_TOL_M`] after `xf`; both end points are included.
pub(super) fn arc_points(
    center: Point,
    radius: f64,
    start: f64,
    sweep: f64,
    xf: &Xf,
) -> Vec<Point> {
    let n = arc_segments(radius * xf.max_stretch(), sweep.abs());
    (0..=n)
        .map(|i| {
            let ang = start + sweep * i as f64 / n as f64;
            Point::new(center.x + radius * ang.cos(), center.y + radius * ang.sin())
        })
        .collect()
}

/// Segments needed for a sweep of `sweep` radians on a circle of `radius_m` metres:
/// the chord error of one segment of angle Δ is r·(1 − cos(Δ/2)).
fn arc_segments(radius_m: f64, sweep: f64) -> usize {
    if !(radius_m.is_finite() && sweep.is_finite()) || radius_m <= CHORD_TOL_M {
        return 1.max((sweep / (std::f64::consts::PI / 2.0)).ceil() as usize);
    }
    let step = 2.0 * (1.0 - CHORD_TOL_M / radius_m).acos();
    ((sweep / step).ceil() as usize).clamp(1, MAX_ARC_SEGMENTS)
}

/// Local points of a polyline segment from `p0` to `p1` with DXF bulge `bulge`
/// (tan of a quarter of the included angle, positive = counter-clockwise).
/// Excludes `p1`; a zero bulge gives just `p0`. End points are exact.
pub(super) fn bulge_points(p0: Point, p1: Point, bulge: f64, xf: &Xf) -> Vec<Point> {
    let chord = p1 - p0;
    let c = chord.norm();
    if bulge == 0.0 || !bulge.is_finite() || c == 0.0 {
        return vec![p0];
    }
    let theta = 4.0 * bulge.atan();
    let radius = c / (2.0 * (theta / 2.0).sin()).abs();
    // Centre sits on the chord's perpendicular bisector, at signed distance
    // r·cos(θ/2) towards the left for a counter-clockwise bulge.
    let mid = p0 + chord / 2.0;
    let left = Vec2::new(-chord.y, chord.x) / c;
    let offset = c / 2.0 * (1.0 - bulge * bulge) / (2.0 * bulge);
    let center = mid + left * offset;
    let start = (p0.y - center.y).atan2(p0.x - center.x);
    let mut pts = arc_points(center, radius, start, theta, xf);
    pts.pop();
    pts[0] = p0;
    pts
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn composition_applies_inner_first() {
        let xf = Xf::translate(10.0, 0.0).then_after(&Xf::rotate(std::f64::consts::FRAC_PI_2));
        let p = xf.apply(1.0, 0.0);
        assert_relative_eq!(p.x, 10.0, epsilon = 1e-12);
        assert_relative_eq!(p.y, 1.0, epsilon = 1e-12);
    }

    #[test]
    fn ocs_minus_z_mirrors_x() {
        let p = Xf::ocs([0.0, 0.0, -1.0]).apply(2.0, 3.0);
        assert_relative_eq!(p.x, -2.0, epsilon = 1e-12);
        assert_relative_eq!(p.y, 3.0, epsilon = 1e-12);
    }

    #[test]
    fn stretch_and_uniformity() {
        let m = Xf::rotate(0.3).then_after(&Xf::scale_xy(-2.0, 2.0));
        assert_relative_eq!(m.uniform_scale().unwrap(), 2.0, epsilon = 1e-12);
        let n = Xf::rotate(0.3).then_after(&Xf::scale_xy(3.0, 1.0));
        assert!(n.uniform_scale().is_none());
        assert_relative_eq!(n.max_stretch(), 3.0, epsilon = 1e-12);
    }

    #[test]
    fn semicircle_bulge_meets_chord_tolerance() {
        let xf = Xf::scale(1.0);
        let (p0, p1) = (Point::new(0.0, 0.0), Point::new(2.0, 0.0));
        let mut pts = bulge_points(p0, p1, 1.0, &xf);
        pts.push(p1);
        // bulge +1 from (0,0) to (2,0) is a CCW half circle below the chord.
        let c = Point::new(1.0, 0.0);
        for w in pts.windows(2) {
            let mid = Point::from((w[0].coords + w[1].coords) / 2.0);
            assert!(1.0 - (mid - c).norm() <= CHORD_TOL_M + 1e-12);
            assert!(w[0].y <= 1e-12);
        }
        assert_relative_eq!(pts[pts.len() / 2].y, -1.0, epsilon = 1e-3);
    }
}
