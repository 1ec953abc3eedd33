//! Predicted pose accuracy from Fisher information (notes
//! "accuracy-and-speed-limits" §3): the information of the predicted reflector
//! and wall hits at a planned pose, and what its inverse says.
//!
//! # Units
//! Information in 1/m² (x, y) and 1/rad² (θ); reported σ in millimetres and
//! degrees; directions in degrees counter-clockwise from the drawing's +x.

use crate::geom::{Point, Pose};
use crate::lidar::LidarModel;
use crate::plan::Reflector;
use crate::verify::Tolerance;
use crate::visibility::{Hit, Target};
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector3};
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

/// The reflector-beam accumulator of one reflector: centre information in the
/// robot frame as the known-radius fit weights it, and the "sandwich" term that
/// makes capped (grazing) beams count for what they really carry.
#[derive(Clone, Copy, Debug, Default)]
struct CentreFit {
    a: Matrix2<f64>,
    b: Matrix2<f64>,
    hits: usize,
}

impl CentreFit {
    /// Adds the beam that returns from the circle (centre `m`, radius `rho`,
    /// robot frame) at robot-frame point `p`. The extractor's fit uses the range
    /// residual (weight 1/(σ² cos²ψ)) unless cos ψ < `min_cos`, where it uses
    /// the geometric distance / `min_cos` (landmarks::circle_fit).
    fn add(&mut self, p: &Point, m: &Point, rho: f64, sigma2: f64, min_cos: f64) {
        let r = p.coords.norm();
        if r <= 0.0 || rho <= 0.0 {
            return;
        }
        let n = (p - m) / rho;
        let v = p.coords / r;
        let cos = (-n.dot(&v)).abs().max(1e-9);
        let nn = n * n.transpose();
        if cos >= min_cos {
            let w = nn / (sigma2 * cos * cos);
            self.a += w;
            self.b += w;
        } else {
            // Residual e = geo / min_cos, var(e) = σ² cos² / min_cos².
            let mc2 = min_cos * min_cos;
            self.a += nn / (sigma2 * mc2);
            self.b += nn * (cos * cos) / (sigma2 * mc2 * mc2);
        }
        self.hits += 1;
    }

    /// Centre information: (A⁻¹ B A⁻¹)⁻¹ = A B⁻¹ A, or A when B is singular.
    fn information(&self) -> Matrix2<f64> {
        match self.b.try_inverse() {
            Some(bi) if self.hits >= 2 => self.a * bi * self.a,
            _ => self.a,
        }
    }
}

/// The pose information of a reflector centre `center_robot` (robot frame) with
/// centre information `ic` (robot frame): Jᵀ I_c J, J = [−Rᵀ | −S m] (notes §3b).
pub fn centre_to_pose_information(
    ic: &Matrix2<f64>,
    center_robot: &Point,
    world_from_robot: &Pose,
) -> Matrix3<f64> {
    let rt = world_from_robot.rotation.inverse().to_rotation_matrix();
    let rt = rt.matrix();
    let m = center_robot;
    let j = Matrix2x3::new(
        -rt[(0, 0)],
        -rt[(0, 1)],
        m.y,
        -rt[(1, 0)],
        -rt[(1, 1)],
        -m.x,
    );
    j.transpose() * ic * j
}

/// Pose information of the reflectors the scan `hits` (cast from
/// `world_from_robot`) returns from, counting only reflectors with at least
/// `lidar.min_reflector_hits` returns (the prediction's "visible"). Each beam's
/// own hit is used, so a partly hidden reflector counts its unhidden beams only.
/// `min_cos` is the extractor's grazing cap (`ExtractParams::min_cos_incidence`).
pub fn reflector_information(
    reflectors: &[Reflector],
    hits: &[Option<Hit>],
    world_from_robot: &Pose,
    lidar: &LidarModel,
    min_cos: f64,
) -> Matrix3<f64> {
    let sigma2 = lidar.range_sigma_m.powi(2).max(f64::MIN_POSITIVE);
    let mut fits = vec![CentreFit::default(); reflectors.len()];
    for h in hits.iter().flatten() {
        if let Target::Reflector(i) = h.target
            && h.range >= lidar.min_range_m
            && let (Some(fit), Some(r)) = (fits.get_mut(i), reflectors.get(i))
        {
            let p = world_from_robot.inverse_transform_point(&h.point);
            let m = world_from_robot.inverse_transform_point(&r.center);
            fit.add(&p, &m, r.diameter / 2.0, sigma2, min_cos);
        }
    }
    let mut fim = Matrix3::zeros();
    for (fit, r) in fits.iter().zip(reflectors) {
        if fit.hits >= lidar.min_reflector_hits {
            let m = world_from_robot.inverse_transform_point(&r.center);
            fim += centre_to_pose_information(&fit.information(), &m, world_from_robot);
        }
    }
    fim
}

/// Pose information of one reflector seen by the given beams only: `beams` are
/// (robot-frame hit point) of every beam that returns from it.
pub(crate) fn one_reflector_information(
    points: &[Point],
    center_world: &Point,
    radius: f64,
    world_from_robot: &Pose,
    lidar: &LidarModel,
    min_cos: f64,
) -> Matrix3<f64> {
    let sigma2 = lidar.range_sigma_m.powi(2).max(f64::MIN_POSITIVE);
    let m = world_from_robot.inverse_transform_point(center_world);
    let mut fit = CentreFit::default();
    for p in points {
        fit.add(p, &m, radius, sigma2, min_cos);
    }
    centre_to_pose_information(&fit.information(), &m, world_from_robot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::pose;
    use crate::localize::reflector_centre_information;
    use approx::assert_relative_eq;

    fn tol() -> Tolerance {
        Tolerance {
            position_mm: 10.0,
            heading_deg: 0.5,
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

    #[test]
    fn head_on_beams_match_the_crate_centre_information() {
        // Without grazing beams (cap 0) the fit's information is the crate's
        // known-radius centre information.
        let lidar = LidarModel::default();
        let world_from_robot = pose(0.3, -0.2, 0.4);
        let c = Point::new(2.5, 1.0);
        let m = world_from_robot.inverse_transform_point(&c);
        let (ic, hits) = reflector_centre_information(&m, 0.05, &lidar);
        // The same beams, cast analytically.
        let mut pts = Vec::new();
        for i in 0..lidar.beam_count() {
            let a = lidar.beam_angle(i);
            let v = crate::geom::Vec2::new(a.cos(), a.sin());
            let along = v.dot(&m.coords);
            let lat = v.x * m.y - v.y * m.x;
            if lat.abs() < 0.05 && along > 0.0 {
                pts.push(Point::from(
                    v * (along - (0.05f64.powi(2) - lat * lat).sqrt()),
                ));
            }
        }
        assert_eq!(pts.len(), hits);
        let got = one_reflector_information(&pts, &c, 0.05, &world_from_robot, &lidar, 0.0);
        let want = centre_to_pose_information(&ic, &m, &world_from_robot);
        assert_relative_eq!(got, want, max_relative = 1e-9);
        // The grazing cap only ever removes information.
        let capped = one_reflector_information(&pts, &c, 0.05, &world_from_robot, &lidar, 0.3);
        assert!((want - capped).symmetric_eigen().eigenvalues.min() > -1e-6 * want.norm());
    }
}
