//! Least-squares centre of a circle of KNOWN radius (paper §3.1.1, eq. 6), by
//! Gauss–Newton on the point-to-circle distance.
//!
//! # Units
//! Points in metres in the sensor frame (the lidar sits at the origin, so each
//! point's beam direction is its own direction); radius and sigma in metres.
//!
//! Eq. (6) minimises Σ[(xᵢ−x_r)² + (yᵢ−y_r)² − D²/4]², an algebraic distance
//! that over-weights far points. We minimise the geometric distance
//! eᵢ = |pᵢ − c| − r instead, weighted by the beam incidence: the noise is along
//! the beam, so a range error ε moves the point off the circle by ε·cos ψ
//! (ψ = incidence angle) and the ML weight is 1/(σ² cos²ψ). The weight is capped
//! at `min_cos` because grazing beams are strongly non-linear (a 1σ range error
//! at 85° incidence lands several σ off the circle).

use crate::geom::{Point, Vec2};
use nalgebra::Matrix2;

/// Smallest sigma used for weights, metres: a noise-free model (σ = 0) would
/// otherwise give infinite weights.
const SIGMA_FLOOR_M: f64 = 1e-4;
/// Gauss–Newton iteration cap.
const MAX_ITERATIONS: usize = 30;

/// Result of a known-radius circle fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CircleFit {
    /// Fitted centre, same frame as the points (metres).
    pub center: Point,
    /// RMS of the unweighted geometric residuals |pᵢ − c| − r (metres).
    pub rms_residual: f64,
    /// Covariance of the centre (m²): the inverse Gauss–Newton information
    /// Σ gᵢgᵢᵀ/(σ² cos²ψᵢ).
    pub covariance: Matrix2<f64>,
    /// Gauss–Newton iterations used.
    pub iterations: usize,
}

/// Fits the centre of a circle of radius `radius` to points seen from the origin.
///
/// Starts at the mean point pushed back by `radius` along the mean bearing (the
/// centre is behind the visible arc). Returns `None` for fewer than two points,
/// a non-positive radius, or when the normal equations are singular or the
/// iteration does not settle.
pub fn fit_circle_known_radius(
    points: &[Point],
    radius: f64,
    sigma: f64,
    min_cos: f64,
) -> Option<CircleFit> {
    if points.len() < 2 || !(radius > 0.0) {
        return None;
    }
    let sigma2 = sigma.max(SIGMA_FLOOR_M).powi(2);
    let min_cos = min_cos.clamp(1e-3, 1.0);
    let mean = points.iter().fold(Vec2::zeros(), |a, p| a + p.coords) / points.len() as f64;
    let dist = mean.norm();
    if dist <= 0.0 {
        return None;
    }
    let mut c = mean + mean * (radius / dist);
    let mut info = Matrix2::zeros();
    let mut iterations = 0;
    let mut last_step = f64::INFINITY;
    for it in 1..=MAX_ITERATIONS {
        iterations = it;
        info = Matrix2::zeros();
        let mut grad = Vec2::zeros();
        for p in points {
            let d = p.coords - c;
            let n = d.norm();
            if n <= 0.0 {
                continue;
            }
            let g = -d / n; // ∂eᵢ/∂c
            let w = 1.0 / (sigma2 * incidence_cos(&p.coords, &c, radius).max(min_cos).powi(2));
            info += g * g.transpose() * w;
            grad += g * (w * (n - radius));
        }
        let step = -info.try_inverse()? * grad;
        c += step;
        if !c.iter().all(|v| v.is_finite()) {
            return None;
        }
        last_step = step.norm();
        if last_step < 1e-13 * (1.0 + c.norm()) {
            break;
        }
    }
    // GN converges quadratically from this start; a step still moving after
    // the last iteration means the points do not describe one circle.
    if last_step > 1e-7 {
        return None;
    }
    let ss: f64 = points
        .iter()
        .map(|p| ((p.coords - c).norm() - radius).powi(2))
        .sum();
    Some(CircleFit {
        center: Point::from(c),
        rms_residual: (ss / points.len() as f64).sqrt(),
        covariance: info.try_inverse()?,
        iterations,
    })
}

/// cos of the incidence angle of the beam through `p` (from the origin) on the
/// circle (centre `c`, radius `r`), from the beam's lateral offset to the
/// centre; 0 when the beam misses the circle.
pub(crate) fn incidence_cos(p: &Vec2, c: &Vec2, r: f64) -> f64 {
    let n = p.norm();
    if n <= 0.0 {
        return 0.0;
    }
    let v = p / n;
    let lateral = v.x * c.y - v.y * c.x;
    let s = lateral / r;
    if s.abs() >= 1.0 {
        0.0
    } else {
        (1.0 - s * s).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Points where beams from the origin first hit the circle.
    fn arc(c: Vec2, r: f64, n: usize) -> Vec<Point> {
        let d = c.norm();
        let half = (r / d).asin() * 0.95;
        let a0 = c.y.atan2(c.x);
        (0..n)
            .map(|i| {
                let a = a0 - half + 2.0 * half * i as f64 / (n - 1) as f64;
                let v = Vec2::new(a.cos(), a.sin());
                let along = v.dot(&c);
                let lat = v.x * c.y - v.y * c.x;
                Point::from(v * (along - (r * r - lat * lat).sqrt()))
            })
            .collect()
    }

    #[test]
    fn exact_arc_gives_exact_centre() {
        let c = Vec2::new(1.3, -0.7);
        let fit = fit_circle_known_radius(&arc(c, 0.03, 12), 0.03, 0.01, 0.3).unwrap();
        assert_relative_eq!(fit.center.coords, c, epsilon = 1e-12);
        assert!(fit.rms_residual < 1e-12);
        // Radial variance ≈ σ²/n, far smaller than a free circle would give.
        let u = c.normalize();
        let radial = (u.transpose() * fit.covariance * u)[0];
        assert!(radial > 0.01f64.powi(2) / 12.0 * 0.9 && radial < 0.01f64.powi(2) / 12.0 * 1.6);
    }

    #[test]
    fn too_few_points_or_bad_radius_is_none() {
        let pts = arc(Vec2::new(2.0, 0.0), 0.03, 5);
        assert!(fit_circle_known_radius(&pts[..1], 0.03, 0.01, 0.3).is_none());
        assert!(fit_circle_known_radius(&pts, 0.0, 0.01, 0.3).is_none());
        assert!(fit_circle_known_radius(&pts, f64::NAN, 0.01, 0.3).is_none());
    }

    #[test]
    fn incidence_is_one_head_on_and_zero_when_missing() {
        let c = Vec2::new(2.0, 0.0);
        assert_relative_eq!(incidence_cos(&Vec2::new(1.97, 0.0), &c, 0.03), 1.0);
        assert_eq!(incidence_cos(&Vec2::new(1.0, 0.5), &c, 0.03), 0.0);
    }
}
