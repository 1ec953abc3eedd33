//! The joint adjustment of station poses and reflector positions (a 2D
//! bundle adjustment on the detected reflector centres).
//!
//! # Units
//! Metres and radians; poses are `world_from_robot`, detections are robot-frame
//! centres.
//!
//! Each detection of reflector j at station s is the centre residual
//! e = z − Rₛᵀ(cⱼ − tₛ) with the detection's covariance (equivalent to its
//! range and bearing with their correlation, as in `localize::trilaterate`).
//! Priors: each reflector's position (surveyed: its σ; drawn: the mounting
//! tolerance) and each station pose the walls fixed (their covariance). The
//! minimum of the summed squared Mahalanobis residuals is found by
//! Levenberg–Marquardt on the dense normal equations; the covariance is their
//! inverse at the minimum.

use crate::geom::{Point, Pose, Vec2, wrap_angle};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Matrix3, Vector3};

/// One detected reflector centre at a station.
#[derive(Clone, Debug, PartialEq)]
pub struct Sighting {
    /// Index of the reflector (into the adjustment's reflectors).
    pub reflector: usize,
    /// Detected centre, robot frame, metres.
    pub center: Point,
    /// Its covariance, m².
    pub covariance: Matrix2<f64>,
}

/// A station's unknown pose: where to start, what fixes it besides the
/// reflectors, and what it saw.
#[derive(Clone, Debug, PartialEq)]
pub struct StationInput {
    /// Starting pose (`world_from_robot`).
    pub init: Pose,
    /// A pose measured without the reflectors (the walls), with its
    /// covariance of (x, y, θ).
    pub prior: Option<(Pose, Matrix3<f64>)>,
    /// The reflectors seen.
    pub sightings: Vec<Sighting>,
}

/// A reflector's unknown position and its prior.
#[derive(Clone, Debug, PartialEq)]
pub struct ReflectorPrior {
    /// Prior position (drawn or surveyed), metres.
    pub center: Point,
    /// σ of the prior (isotropic), metres.
    pub sigma_m: f64,
}

/// The adjusted poses and positions.
#[derive(Clone, Debug, PartialEq)]
pub struct Adjustment {
    /// Station poses, in input order.
    pub poses: Vec<Pose>,
    /// Reflector positions, in input order.
    pub centers: Vec<Point>,
    /// Covariance of each reflector position, m².
    pub covariances: Vec<Matrix2<f64>>,
    /// Per station, per sighting: its Mahalanobis residual (χ², 2 dof).
    pub chi2: Vec<Vec<f64>>,
    /// Total cost: the summed χ² of sightings and priors.
    pub cost: f64,
    /// Measurements minus unknowns (sightings and priors count 2 or 3 each).
    pub dof: i64,
    /// Iterations used.
    pub iterations: usize,
}

/// The normal equations at one state.
struct Linear {
    h: DMatrix<f64>,
    g: DVector<f64>,
    cost: f64,
}

/// Adjusts; `None` when the information is singular (a reflector or pose
/// nothing fixes) or an input is not finite.
pub fn adjust(
    stations: &[StationInput],
    reflectors: &[ReflectorPrior],
    max_iterations: usize,
) -> Option<Adjustment> {
    let n = 3 * stations.len() + 2 * reflectors.len();
    let mut x = DVector::zeros(n);
    for (s, st) in stations.iter().enumerate() {
        let p = &st.init;
        x[3 * s] = p.translation.x;
        x[3 * s + 1] = p.translation.y;
        x[3 * s + 2] = p.rotation.angle();
    }
    let r0 = 3 * stations.len();
    for (j, r) in reflectors.iter().enumerate() {
        x[r0 + 2 * j] = r.center.x;
        x[r0 + 2 * j + 1] = r.center.y;
    }
    if !x.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut lin = linearize(stations, reflectors, &x)?;
    let mut lambda = 1e-6;
    let mut iterations = 0;
    for _ in 0..max_iterations.max(1) {
        iterations += 1;
        let mut damped = lin.h.clone();
        for i in 0..n {
            damped[(i, i)] += lambda * lin.h[(i, i)].max(1e-12);
        }
        let step = damped.cholesky()?.solve(&lin.g);
        let trial = &x + &step;
        match linearize(stations, reflectors, &trial) {
            Some(t) if t.cost <= lin.cost => {
                x = trial;
                let gain = lin.cost - t.cost;
                lin = t;
                lambda = (lambda / 10.0).max(1e-12);
                // Converged: the step moves nothing by more than a micrometre.
                if step.amax() < 1e-7 || gain < 1e-10 * (1.0 + lin.cost) {
                    break;
                }
            }
            _ => {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
            }
        }
    }
    let cov = lin.h.clone().cholesky()?.inverse();
    let poses = (0..stations.len())
        .map(|s| Pose::new(Vec2::new(x[3 * s], x[3 * s + 1]), wrap_angle(x[3 * s + 2])))
        .collect();
    let centers = (0..reflectors.len())
        .map(|j| Point::new(x[r0 + 2 * j], x[r0 + 2 * j + 1]))
        .collect();
    let covariances = (0..reflectors.len())
        .map(|j| {
            let k = r0 + 2 * j;
            Matrix2::new(
                cov[(k, k)],
                cov[(k, k + 1)],
                cov[(k + 1, k)],
                cov[(k + 1, k + 1)],
            )
        })
        .collect();
    let chi2 = stations
        .iter()
        .enumerate()
        .map(|(s, st)| {
            st.sightings
                .iter()
                .map(|o| {
                    let (e, _, _) = residual(&x, s, r0, o);
                    o.covariance
                        .try_inverse()
                        .map_or(f64::INFINITY, |w| (e.transpose() * w * e)[0])
                })
                .collect()
        })
        .collect();
    let measurements: usize = stations
        .iter()
        .map(|s| 2 * s.sightings.len() + if s.prior.is_some() { 3 } else { 0 })
        .sum::<usize>()
        + 2 * reflectors.len();
    Some(Adjustment {
        poses,
        centers,
        covariances,
        chi2,
        cost: lin.cost,
        dof: measurements as i64 - n as i64,
        iterations,
    })
}

/// e = z − Rᵀ(c − t), with ∂h/∂(t, θ) and ∂h/∂c (h the prediction).
fn residual(
    x: &DVector<f64>,
    s: usize,
    r0: usize,
    o: &Sighting,
) -> (Vec2, Matrix2x3<f64>, Matrix2<f64>) {
    let (t, th) = (Vec2::new(x[3 * s], x[3 * s + 1]), x[3 * s + 2]);
    let k = r0 + 2 * o.reflector;
    let c = Vec2::new(x[k], x[k + 1]);
    let (sn, cs) = th.sin_cos();
    let rt = Matrix2::new(cs, sn, -sn, cs);
    let pred = rt * (c - t);
    // As in trilaterate::normal_equations: [−Rᵀ | −S·h], S the 90° turn.
    let jp = Matrix2x3::new(
        -rt[(0, 0)],
        -rt[(0, 1)],
        pred.y,
        -rt[(1, 0)],
        -rt[(1, 1)],
        -pred.x,
    );
    (o.center.coords - pred, jp, rt)
}

/// Gauss–Newton information H = JᵀWJ, gradient g = JᵀWe and cost eᵀWe at `x`.
fn linearize(
    stations: &[StationInput],
    reflectors: &[ReflectorPrior],
    x: &DVector<f64>,
) -> Option<Linear> {
    let n = x.len();
    let r0 = 3 * stations.len();
    let mut h = DMatrix::zeros(n, n);
    let mut g = DVector::zeros(n);
    let mut cost = 0.0;
    for (s, st) in stations.iter().enumerate() {
        let ps = 3 * s;
        for o in &st.sightings {
            let w = o.covariance.try_inverse()?;
            let (e, jp, jc) = residual(x, s, r0, o);
            let k = r0 + 2 * o.reflector;
            let (wjp, wjc) = (w * jp, w * jc);
            h.view_mut((ps, ps), (3, 3))
                .add_assign(&(jp.transpose() * wjp));
            h.view_mut((k, k), (2, 2))
                .add_assign(&(jc.transpose() * wjc));
            let cross = jp.transpose() * wjc;
            h.view_mut((ps, k), (3, 2)).add_assign(&cross);
            h.view_mut((k, ps), (2, 3)).add_assign(&cross.transpose());
            let we = w * e;
            g.rows_mut(ps, 3).add_assign(&(jp.transpose() * we));
            g.rows_mut(k, 2).add_assign(&(jc.transpose() * we));
            cost += e.dot(&we);
        }
        if let Some((p, c)) = &st.prior {
            let w = c.try_inverse()?;
            // Residual prior − state; its Jacobian is −I, so H += W, g += W e.
            let e = Vector3::new(
                p.translation.x - x[ps],
                p.translation.y - x[ps + 1],
                wrap_angle(p.rotation.angle() - x[ps + 2]),
            );
            h.view_mut((ps, ps), (3, 3)).add_assign(&w);
            let we = w * e;
            g.rows_mut(ps, 3).add_assign(&we);
            cost += e.dot(&we);
        }
    }
    for (j, r) in reflectors.iter().enumerate() {
        let k = r0 + 2 * j;
        let w = 1.0 / (r.sigma_m * r.sigma_m);
        if !w.is_finite() {
            return None;
        }
        let e = r.center.coords - Vec2::new(x[k], x[k + 1]);
        h[(k, k)] += w;
        h[(k + 1, k + 1)] += w;
        g[k] += w * e.x;
        g[k + 1] += w * e.y;
        cost += w * e.norm_squared();
    }
    cost.is_finite().then_some(Linear { h, g, cost })
}

use std::ops::AddAssign;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::pose;

    /// Two stations seeing three reflectors exactly; one reflector's prior is
    /// 40 mm off under a weak σ, two are exact under a tight one: the
    /// adjustment moves the weak one to where the stations see it.
    #[test]
    fn a_weak_prior_moves_to_where_the_stations_see_it() {
        let truth = [
            Point::new(0.0, 0.0),
            Point::new(6.0, 0.5),
            Point::new(3.0, 5.0),
        ];
        let poses = [pose(2.0, 1.5, 0.3), pose(4.0, 2.0, -1.2)];
        let cov = Matrix2::identity() * 1e-6;
        let stations: Vec<StationInput> = poses
            .iter()
            .map(|p| StationInput {
                init: pose(
                    p.translation.x + 0.02,
                    p.translation.y - 0.01,
                    p.rotation.angle() + 0.01,
                ),
                prior: None,
                sightings: (0..3)
                    .map(|j| Sighting {
                        reflector: j,
                        center: p.inverse_transform_point(&truth[j]),
                        covariance: cov,
                    })
                    .collect(),
            })
            .collect();
        let mut priors: Vec<ReflectorPrior> = truth
            .iter()
            .map(|c| ReflectorPrior {
                center: *c,
                sigma_m: 1e-4,
            })
            .collect();
        priors[2] = ReflectorPrior {
            center: Point::new(3.04, 5.0),
            sigma_m: 0.05,
        };
        let a = adjust(&stations, &priors, 30).unwrap();
        // The prior still pulls by 40 mm × σ²_post/σ²_prior, some 0.02 mm.
        assert!(
            (a.centers[2] - truth[2]).norm() < 1e-4,
            "{:?}",
            a.centers[2]
        );
        for (p, t) in a.poses.iter().zip(&poses) {
            assert!((p.translation.vector - t.translation.vector).norm() < 1e-4);
        }
        // Seen from two stations at 1 mm: well under the 50 mm prior.
        let sigma = a.covariances[2].symmetric_eigenvalues().max().sqrt();
        assert!(sigma < 0.003, "{sigma}");
        assert_eq!(a.dof, 2 * 6 + 2 * 3 - (3 * 2 + 2 * 3));
    }
}
