//! Arti-Ref-M (paper §3.1.2): the robot pose from reflector centres whose map
//! positions are known.
//!
//! # Units
//! Metres and radians; `world` in the drawing frame, `robot` in the robot frame;
//! poses are `world_from_robot`.
//!
//! 1. Position by linear least-squares multilateration. The paper's closed form
//!    (eqs. 9–10) only holds for reflector 1 at the origin and reflector 2 on
//!    the x axis; we use the general form: subtract the mean of the circle
//!    equations |p − cₖ|² = dₖ² from each, which leaves K linear equations
//!    (cₖ − c̄)ᵀp = ½(|cₖ|² − ⟨|c|²⟩ − dₖ² + ⟨d²⟩).
//! 2. Heading as the circular mean of the per-reflector heading residuals
//!    atan2(cₖ − p) − bearingₖ (eq. 11 averages arctan; a circular mean does not
//!    break at ±π).
//! 3. Joint Gauss–Newton on the 2D centre residuals zₖ − Rᵀ(cₖ − t) in the
//!    robot frame, weighted by each centre's covariance (equivalent to ranges
//!    plus bearings, with their correlation).

use crate::geom::{Point, Pose, Vec2, wrap_angle};
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector3};

/// A reflector seen at `robot` whose drawn centre is `world`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Drawn centre, world frame, metres.
    pub world: Point,
    /// Measured centre, robot frame, metres.
    pub robot: Point,
    /// Covariance of the measured centre (plus map uncertainty), m².
    pub covariance: Matrix2<f64>,
}

/// A refined pose.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseFit {
    /// `world_from_robot`.
    pub pose: Pose,
    /// Covariance of (x, y, θ): the inverse Gauss–Newton information (m², rad).
    pub covariance: Matrix3<f64>,
    /// Per observation: Mahalanobis residual eᵀC⁻¹e (chi-square, 2 dof).
    pub chi2: Vec<f64>,
    /// Per observation: Euclidean residual |e|, metres.
    pub residual_m: Vec<f64>,
}

/// Steps 1–2: position by multilateration, heading by circular mean. Needs
/// ≥ 3 reflectors not on one line.
pub fn multilaterate(obs: &[Observation]) -> Option<Pose> {
    if obs.len() < 3 {
        return None;
    }
    let k = obs.len() as f64;
    let cbar = obs.iter().fold(Vec2::zeros(), |s, o| s + o.world.coords) / k;
    let c2bar = obs
        .iter()
        .map(|o| o.world.coords.norm_squared())
        .sum::<f64>()
        / k;
    let d2bar = obs
        .iter()
        .map(|o| o.robot.coords.norm_squared())
        .sum::<f64>()
        / k;
    let (mut ata, mut atb) = (Matrix2::zeros(), Vec2::zeros());
    for o in obs {
        let a = o.world.coords - cbar;
        let b =
            0.5 * (o.world.coords.norm_squared() - c2bar - o.robot.coords.norm_squared() + d2bar);
        ata += a * a.transpose();
        atb += a * b;
    }
    // Collinear reflectors leave the position mirror-ambiguous.
    let scale = ata.trace();
    if scale.is_nan() || scale <= 0.0 || ata.determinant() < 1e-9 * scale * scale {
        return None;
    }
    let p = ata.try_inverse()? * atb;
    let (mut s, mut c) = (0.0, 0.0);
    for o in obs {
        let d = o.world.coords - p;
        let h = wrap_angle(d.y.atan2(d.x) - o.robot.y.atan2(o.robot.x));
        s += h.sin();
        c += h.cos();
    }
    if s.hypot(c) < 1e-12 {
        return None;
    }
    Some(Pose::new(p, s.atan2(c)))
}

/// Step 3: weighted Gauss–Newton from `init`. Needs ≥ 2 observations with
/// invertible covariances; `None` when the information is singular.
pub fn refine_pose(obs: &[Observation], init: &Pose, max_iterations: usize) -> Option<PoseFit> {
    if obs.len() < 2 {
        return None;
    }
    let weights: Vec<Matrix2<f64>> = obs
        .iter()
        .map(|o| o.covariance.try_inverse())
        .collect::<Option<_>>()?;
    let mut x = Vector3::new(
        init.translation.x,
        init.translation.y,
        init.rotation.angle(),
    );
    for _ in 0..max_iterations.max(1) {
        let (h, g) = normal_equations(obs, &weights, &x);
        let step = h.try_inverse()? * g;
        x += step;
        if step.norm() < 1e-12 {
            break;
        }
    }
    let pose = Pose::new(Vec2::new(x[0], x[1]), x[2]);
    // Covariance at the final estimate.
    let covariance = normal_equations(obs, &weights, &x).0.try_inverse()?;
    let (mut chi2, mut residual_m) = (Vec::with_capacity(obs.len()), Vec::with_capacity(obs.len()));
    for (o, w) in obs.iter().zip(&weights) {
        let e = o.robot.coords - pose.inverse_transform_point(&o.world).coords;
        chi2.push((e.transpose() * w * e)[0]);
        residual_m.push(e.norm());
    }
    Some(PoseFit {
        pose: Pose::new(pose.translation.vector, wrap_angle(x[2])),
        covariance,
        chi2,
        residual_m,
    })
}

/// Information JᵀWJ and gradient JᵀWe at state (x, y, θ), with
/// h = Rᵀ(c − t), e = z − h and J = ∂h/∂(t, θ) = [−Rᵀ | −S·h].
fn normal_equations(
    obs: &[Observation],
    weights: &[Matrix2<f64>],
    x: &Vector3<f64>,
) -> (Matrix3<f64>, Vector3<f64>) {
    let (s, c) = x[2].sin_cos();
    let rt = Matrix2::new(c, s, -s, c);
    let t = Vec2::new(x[0], x[1]);
    let (mut h, mut g) = (Matrix3::zeros(), Vector3::zeros());
    for (o, w) in obs.iter().zip(weights) {
        let pred = rt * (o.world.coords - t);
        let e = o.robot.coords - pred;
        let j = Matrix2x3::new(
            -rt[(0, 0)],
            -rt[(0, 1)],
            pred.y,
            -rt[(1, 0)],
            -rt[(1, 1)],
            -pred.x,
        );
        let jtw = j.transpose() * w;
        h += jtw * j;
        g += jtw * e;
    }
    (h, g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::pose;
    use approx::assert_relative_eq;

    fn observations(truth: &Pose, world: &[Point]) -> Vec<Observation> {
        world
            .iter()
            .map(|w| Observation {
                world: *w,
                robot: truth.inverse_transform_point(w),
                covariance: Matrix2::identity() * 1e-6,
            })
            .collect()
    }

    #[test]
    fn exact_observations_give_the_exact_pose() {
        let truth = pose(0.886, 0.985, 2.41);
        let map = [
            Point::new(0.0, 0.0),
            Point::new(2.24, 0.0),
            Point::new(2.24, 1.97),
            Point::new(0.0, 1.97),
        ];
        let obs = observations(&truth, &map);
        let init = multilaterate(&obs).unwrap();
        assert_relative_eq!(
            init.translation.vector,
            truth.translation.vector,
            epsilon = 1e-9
        );
        assert_relative_eq!(init.rotation.angle(), 2.41, epsilon = 1e-9);
        let fit = refine_pose(&obs, &pose(1.0, 1.1, 2.3), 20).unwrap();
        assert_relative_eq!(
            fit.pose.translation.vector,
            truth.translation.vector,
            epsilon = 1e-9
        );
        assert_relative_eq!(fit.pose.rotation.angle(), 2.41, epsilon = 1e-9);
        assert!(fit.chi2.iter().all(|c| *c < 1e-12));
        // Four 1 mm-isotropic centres around the robot: each axis about 1/√4 mm.
        assert!(fit.covariance[(0, 0)].sqrt() < 0.8e-3 && fit.covariance[(0, 0)].sqrt() > 0.4e-3);
    }

    #[test]
    fn collinear_reflectors_do_not_multilaterate() {
        let truth = pose(1.0, 1.0, 0.0);
        let map = [
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(2.0, 0.0),
        ];
        assert!(multilaterate(&observations(&truth, &map)).is_none());
        // Two points still fix the pose in the refinement.
        let two = observations(&truth, &map[..2]);
        let fit = refine_pose(&two, &pose(1.05, 0.95, 0.05), 20).unwrap();
        assert_relative_eq!(
            fit.pose.translation.vector,
            truth.translation.vector,
            epsilon = 1e-9
        );
    }
}
