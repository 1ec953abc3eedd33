//! Predicted pose accuracy from Fisher information (notes
//! "accuracy-and-speed-limits" §3): the information of the predicted reflector
//! and wall hits at a planned pose, and what its inverse says.
//!
//! # Units
//! Information in 1/m² (x, y) and 1/rad² (θ); reported σ in millimetres and
//! degrees; directions in degrees counter-clockwise from the drawing's +x.

use crate::verify::Tolerance;
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// Lever arm (metres) that puts heading information on the scale of position
/// information for the singularity test: one radian ≈ one metre.
const HEADING_SCALE_M: f64 = 1.0;
/// An eigenvalue of the scaled information below this fraction of the largest
/// one is a direction the measurements do not constrain.
const SINGULAR_RATIO: f64 = 1e-10;

/// Verdict of a station against the placement tolerance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Verdict {
    /// 3σ (largest position eigen-σ, and heading) fits inside the tolerance.
    Ok,
    /// 3σ does not fit, but 1σ does: usually fine, no margin.
    Marginal,
    /// A direction is unconstrained, or 1σ alone exceeds the tolerance.
    Unlocalizable,
}

impl Verdict {
    /// `OK`, `MARGINAL` or `UNLOCALIZABLE`.
    pub fn name(&self) -> &'static str {
        match self {
            Verdict::Ok => "OK",
            Verdict::Marginal => "MARGINAL",
            Verdict::Unlocalizable => "UNLOCALIZABLE",
        }
    }
}

/// The least-constrained direction of a predicted fix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Weakest {
    /// Position direction, degrees in [0, 180) from the drawing's +x; `None`
    /// when the weakness is pure heading (no position component).
    pub direction_deg: Option<f64>,
    /// σ along it, millimetres; `None` when unconstrained.
    pub sigma_mm: Option<f64>,
}

/// The predicted accuracy of one source (reflectors, walls) or of their fusion.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Accuracy {
    /// Fisher information of (x, y, θ).
    #[serde(skip)]
    pub information: Matrix3<f64>,
    /// Its inverse, the predicted covariance; `None` when singular.
    #[serde(skip)]
    pub covariance: Option<Matrix3<f64>>,
    /// σx, millimetres; `None` when x is unconstrained.
    pub sigma_x_mm: Option<f64>,
    /// σy, millimetres; `None` when y is unconstrained.
    pub sigma_y_mm: Option<f64>,
    /// σθ, degrees; `None` when the heading is unconstrained.
    pub sigma_theta_deg: Option<f64>,
    /// Largest eigen-σ of the position covariance, millimetres.
    pub sigma_pos_max_mm: Option<f64>,
    /// The weakest direction.
    pub weakest: Weakest,
}

impl Accuracy {
    /// What `information` predicts. A singular information never divides by
    /// zero: the unconstrained axes come out `None`, the others from the
    /// pseudo-inverse (their σ given the free direction).
    pub fn from_information(information: &Matrix3<f64>) -> Accuracy {
        let info = (information + information.transpose()) * 0.5;
        let s = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / HEADING_SCALE_M));
        let eig = (s * info * s).symmetric_eigen();
        let max = eig.eigenvalues.max();
        let finite = info.iter().all(|v| v.is_finite());
        let free: Vec<Vector3<f64>> = (0..3)
            .filter(|&i| !finite || max <= 0.0 || eig.eigenvalues[i] <= max * SINGULAR_RATIO)
            .map(|i| eig.eigenvectors.column(i).into_owned())
            .collect();
        // Pseudo-inverse in the scaled frame, back to (m, m, rad).
        let mut pinv = Matrix3::zeros();
        for i in 0..3 {
            let l = eig.eigenvalues[i];
            if finite && max > 0.0 && l > max * SINGULAR_RATIO {
                let v = eig.eigenvectors.column(i);
                pinv += v * v.transpose() / l;
            }
        }
        let cov_all = s * pinv * s;
        let axis_free = |i: usize| free.iter().any(|v| v[i].abs() > 1e-6);
        let sigma = |i: usize| (!axis_free(i)).then(|| cov_all[(i, i)].max(0.0).sqrt());
        let covariance = free.is_empty().then_some(cov_all);
        let (sigma_pos_max_mm, weakest) = match free.first() {
            Some(v) => {
                let d = (v[0].hypot(v[1]) > 1e-6).then(|| direction_deg(v[0], v[1]));
                (
                    None,
                    Weakest {
                        direction_deg: d,
                        sigma_mm: None,
                    },
                )
            }
            None => {
                let p = cov_all.fixed_view::<2, 2>(0, 0).into_owned();
                let e = ((p + p.transpose()) * 0.5).symmetric_eigen();
                let k = if e.eigenvalues[0] >= e.eigenvalues[1] {
                    0
                } else {
                    1
                };
                let v = e.eigenvectors.column(k);
                let s_mm = e.eigenvalues[k].max(0.0).sqrt() * 1e3;
                (
                    Some(s_mm),
                    Weakest {
                        direction_deg: Some(direction_deg(v[0], v[1])),
                        sigma_mm: Some(s_mm),
                    },
                )
            }
        };
        Accuracy {
            information: info,
            covariance,
            sigma_x_mm: sigma(0).map(|s| s * 1e3),
            sigma_y_mm: sigma(1).map(|s| s * 1e3),
            sigma_theta_deg: sigma(2).map(f64::to_degrees),
            sigma_pos_max_mm,
            weakest,
        }
    }

    /// True when every direction is constrained.
    pub fn is_determined(&self) -> bool {
        self.covariance.is_some()
    }

    /// How much of the tolerance 3σ uses: max(3σ_pos/tol_pos, 3σ_θ/tol_θ);
    /// ≤ 1 is [`Verdict::Ok`], infinite when a direction is free.
    pub fn tolerance_use(&self, tol: &Tolerance) -> f64 {
        match (self.sigma_pos_max_mm, self.sigma_theta_deg) {
            (Some(p), Some(t)) if self.is_determined() => {
                (3.0 * p / tol.position_mm).max(3.0 * t / tol.heading_deg)
            }
            _ => f64::INFINITY,
        }
    }

    /// OK when 3σ fits the tolerance, MARGINAL when only 1σ does,
    /// UNLOCALIZABLE when a direction is free or 1σ does not fit.
    pub fn verdict(&self, tol: &Tolerance) -> Verdict {
        let u = self.tolerance_use(tol);
        if u <= 1.0 {
            Verdict::Ok
        } else if u <= 3.0 {
            Verdict::Marginal
        } else {
            Verdict::Unlocalizable
        }
    }
}

/// Angle of the undirected line along (x, y), degrees in [0, 180).
fn direction_deg(x: f64, y: f64) -> f64 {
    let d = y.atan2(x).to_degrees().rem_euclid(180.0);
    if d >= 180.0 - 1e-9 { 0.0 } else { d }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::Matrix2;

    fn tol() -> Tolerance {
        Tolerance {
            position_mm: 10.0,
            heading_deg: 0.5,
            ..Tolerance::default()
        }
    }

    #[test]
    fn diagonal_information_gives_its_sigmas_and_verdicts() {
        // σ = 1 mm, 2 mm, 0.01°.
        let th = 0.01f64.to_radians();
        let i = Matrix3::from_diagonal(&Vector3::new(1e6, 0.25e6, 1.0 / (th * th)));
        let a = Accuracy::from_information(&i);
        assert_relative_eq!(a.sigma_x_mm.unwrap(), 1.0, epsilon = 1e-9);
        assert_relative_eq!(a.sigma_y_mm.unwrap(), 2.0, epsilon = 1e-9);
        assert_relative_eq!(a.sigma_theta_deg.unwrap(), 0.01, epsilon = 1e-9);
        assert_relative_eq!(a.weakest.direction_deg.unwrap(), 90.0, epsilon = 1e-6);
        assert_eq!(a.verdict(&tol()), Verdict::Ok);
        // σ_y = 5 mm: 3σ = 15 > 10, 1σ fits → MARGINAL; 20 mm → UNLOCALIZABLE.
        let m = Matrix3::from_diagonal(&Vector3::new(1e6, 1.0 / 25e-6, 1e8));
        assert_eq!(
            Accuracy::from_information(&m).verdict(&tol()),
            Verdict::Marginal
        );
        let u = Matrix3::from_diagonal(&Vector3::new(1e6, 1.0 / 400e-6, 1e8));
        assert_eq!(
            Accuracy::from_information(&u).verdict(&tol()),
            Verdict::Unlocalizable
        );
    }

    #[test]
    fn singular_information_is_unlocalizable_with_the_free_axis_named() {
        // A corridor along x: y and θ known, x free.
        let i = Matrix3::from_diagonal(&Vector3::new(0.0, 1e6, 1e8));
        let a = Accuracy::from_information(&i);
        assert!(!a.is_determined());
        assert_eq!(a.sigma_x_mm, None);
        assert_relative_eq!(a.sigma_y_mm.unwrap(), 1.0, epsilon = 1e-9);
        assert!(a.sigma_theta_deg.is_some());
        assert_relative_eq!(a.weakest.direction_deg.unwrap(), 0.0, epsilon = 1e-6);
        assert_eq!(a.weakest.sigma_mm, None);
        assert_eq!(a.verdict(&tol()), Verdict::Unlocalizable);
        // No information at all.
        let z = Accuracy::from_information(&Matrix3::zeros());
        assert_eq!(
            (z.sigma_x_mm, z.sigma_y_mm, z.sigma_theta_deg),
            (None, None, None)
        );
        assert_eq!(z.verdict(&tol()), Verdict::Unlocalizable);
    }

    #[test]
    fn a_rotated_weak_axis_is_found() {
        // Weak along 30°: information 1e4 there, 1e6 across.
        let a = 30f64.to_radians();
        let r = Matrix2::new(a.cos(), -a.sin(), a.sin(), a.cos());
        let p = r * Matrix2::from_diagonal(&nalgebra::Vector2::new(1e4, 1e6)) * r.transpose();
        let mut i = Matrix3::zeros();
        i.fixed_view_mut::<2, 2>(0, 0).copy_from(&p);
        i[(2, 2)] = 1e8;
        let acc = Accuracy::from_information(&i);
        assert_relative_eq!(acc.weakest.direction_deg.unwrap(), 30.0, epsilon = 1e-6);
        assert_relative_eq!(acc.weakest.sigma_mm.unwrap(), 10.0, epsilon = 1e-6);
    }
}
