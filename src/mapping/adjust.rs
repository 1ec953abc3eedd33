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
//! Levenberg–Marquardt, the poses eliminated per station (Schur complement);
//! the reflectors' covariance is the inverse of the reduced information at
//! the minimum.

use crate::geom::{Point, Pose, Vec2, wrap_angle};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Matrix3, Matrix3x2, Vector2, Vector3};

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
#[derive(Clone, Debug, Default, PartialEq)]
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
    /// The sightings' share: their summed χ² and their redundancy (the sum
    /// over their components of 1 − leverage; all groups' add up to `dof`).
    pub sightings: GroupFit,
    /// The station priors' (the walls') share.
    pub station_priors: GroupFit,
    /// The reflector priors' (drawn or surveyed) share.
    pub reflector_priors: GroupFit,
    /// Iterations used.
    pub iterations: usize,
}

/// One group of observations at the adjustment's minimum: what its
/// residuals add to the cost, and how much of the redundancy is theirs.
/// `chi2 / redundancy` estimates the group's variance factor (1 when its
/// covariances are right), free of the other groups' weights.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GroupFit {
    /// Summed squared Mahalanobis residuals.
    pub chi2: f64,
    /// Summed redundancy numbers (components minus their leverage).
    pub redundancy: f64,
}

impl GroupFit {
    /// χ² over redundancy; `None` when the group has none.
    pub fn variance_factor(&self) -> Option<f64> {
        (self.redundancy > 0.0).then(|| self.chi2 / self.redundancy)
    }
}

/// The normal equations at one state, by block: a pose couples only to the
/// reflectors it saw, and a reflector to nothing but its prior, so poses are
/// eliminated station by station (the Schur complement) and only the
/// reflectors' 2R × 2R system is dense. A 10,000-station sequence then costs
/// 10,000 3×3 inverses, not a 30,000-unknown factorization.
struct Linear {
    /// Per station: pose information (3×3) and gradient.
    hpp: Vec<Matrix3<f64>>,
    gp: Vec<Vector3<f64>>,
    /// Per station: (reflector, pose–reflector information 3×2) per sighting.
    hpr: Vec<Vec<(usize, Matrix3x2<f64>)>>,
    /// Per reflector: its information (2×2) and gradient.
    hrr: Vec<Matrix2<f64>>,
    gr: Vec<Vector2<f64>>,
    cost: f64,
}

impl Linear {
    /// The reduced reflector system (H_rr − H_rp H_pp⁻¹ H_pr) with `lambda`
    /// Levenberg–Marquardt damping on every diagonal, its right-hand side,
    /// and the damped inverse pose blocks.
    fn reduce(&self, lambda: f64) -> Option<Reduced> {
        let nr = self.hrr.len();
        let mut s = DMatrix::zeros(2 * nr, 2 * nr);
        let mut b = DVector::zeros(2 * nr);
        for (j, (h, g)) in self.hrr.iter().zip(&self.gr).enumerate() {
            s.view_mut((2 * j, 2 * j), (2, 2))
                .add_assign(&damp2(h, lambda));
            b.rows_mut(2 * j, 2).add_assign(g);
        }
        let mut inv = Vec::with_capacity(self.hpp.len());
        for (st, (h, g)) in self.hpr.iter().zip(self.hpp.iter().zip(&self.gp)) {
            let hi = damp3(h, lambda).try_inverse()?;
            for &(a, ha) in st {
                let t = ha.transpose() * hi;
                b.rows_mut(2 * a, 2).add_assign(&(-(t * g)));
                for &(c, hc) in st {
                    s.view_mut((2 * a, 2 * c), (2, 2)).add_assign(&(-(t * hc)));
                }
            }
            inv.push(hi);
        }
        Some((s, b, inv))
    }
}

/// The reduced reflector system, its right-hand side, and the damped
/// inverse pose blocks (for the back-substitution).
type Reduced = (DMatrix<f64>, DVector<f64>, Vec<Matrix3<f64>>);

fn damp2(h: &Matrix2<f64>, lambda: f64) -> Matrix2<f64> {
    let mut d = *h;
    (0..2).for_each(|i| d[(i, i)] += lambda * h[(i, i)].max(1e-12));
    d
}

fn damp3(h: &Matrix3<f64>, lambda: f64) -> Matrix3<f64> {
    let mut d = *h;
    (0..3).for_each(|i| d[(i, i)] += lambda * h[(i, i)].max(1e-12));
    d
}

/// Adjusts; `None` when the information is singular (a station with neither
/// a wall prior nor two sightings, whose pose nothing fixes) or an input is
/// not finite.
pub fn adjust(
    stations: &[StationInput],
    reflectors: &[ReflectorPrior],
    max_iterations: usize,
) -> Option<Adjustment> {
    let mut poses: Vec<Vector3<f64>> = (stations.iter())
        .map(|s| {
            let p = &s.init;
            Vector3::new(p.translation.x, p.translation.y, p.rotation.angle())
        })
        .collect();
    let mut centers: Vec<Vec2> = reflectors.iter().map(|r| r.center.coords).collect();
    let finite = poses.iter().all(|p| p.iter().all(|v| v.is_finite()))
        && centers.iter().all(|c| c.iter().all(|v| v.is_finite()));
    let bad_index =
        (stations.iter().flat_map(|s| &s.sightings)).any(|o| o.reflector >= reflectors.len());
    // Numerically a free pose may still invert (rounding); refuse it outright.
    let free_pose = (stations.iter()).any(|s| s.prior.is_none() && s.sightings.len() < 2);
    if !finite || bad_index || free_pose {
        return None;
    }
    let mut lin = linearize(stations, reflectors, &poses, &centers)?;
    let mut lambda = 1e-6;
    let mut iterations = 0;
    for _ in 0..max_iterations.max(1) {
        iterations += 1;
        let (s, b, inv) = lin.reduce(lambda)?;
        let dr = s.cholesky()?.solve(&b);
        let dr_of = |j: usize| Vector2::new(dr[2 * j], dr[2 * j + 1]);
        let dp: Vec<Vector3<f64>> = (0..stations.len())
            .map(|k| {
                let back = lin.hpr[k]
                    .iter()
                    .fold(lin.gp[k], |acc, (a, h)| acc - h * dr_of(*a));
                inv[k] * back
            })
            .collect();
        let trial_p: Vec<Vector3<f64>> = poses.iter().zip(&dp).map(|(p, d)| p + d).collect();
        let trial_c: Vec<Vec2> = (0..centers.len()).map(|j| centers[j] + dr_of(j)).collect();
        let step = dr
            .amax()
            .max(dp.iter().map(|d| d.amax()).fold(0.0, f64::max));
        match linearize(stations, reflectors, &trial_p, &trial_c) {
            Some(t) if t.cost <= lin.cost => {
                let gain = lin.cost - t.cost;
                (poses, centers, lin) = (trial_p, trial_c, t);
                lambda = (lambda / 10.0).max(1e-12);
                // Converged: the step moves nothing by more than 0.1 µm.
                if step < 1e-7 || gain < 1e-10 * (1.0 + lin.cost) {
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
    // The reflectors' marginal covariance is the inverse of the undamped
    // reduced system.
    let (s, _, inv) = lin.reduce(0.0)?;
    let cov = s.cholesky()?.inverse();
    let covariances = (0..reflectors.len())
        .map(|j| {
            let k = 2 * j;
            Matrix2::new(
                cov[(k, k)],
                cov[(k, k + 1)],
                cov[(k + 1, k)],
                cov[(k + 1, k + 1)],
            )
        })
        .collect();
    let (sightings, station_priors, reflector_priors) =
        group_fits(stations, reflectors, &poses, &centers, &lin, &cov, &inv)?;
    let chi2 = stations
        .iter()
        .zip(&poses)
        .map(|(st, p)| {
            st.sightings
                .iter()
                .map(|o| {
                    let (e, _, _) = residual(p, &centers[o.reflector], o);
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
    let unknowns = 3 * stations.len() + 2 * reflectors.len();
    Some(Adjustment {
        poses: poses
            .iter()
            .map(|p| Pose::new(Vec2::new(p[0], p[1]), wrap_angle(p[2])))
            .collect(),
        centers: centers.into_iter().map(Point::from).collect(),
        covariances,
        chi2,
        cost: lin.cost,
        dof: measurements as i64 - unknowns as i64,
        sightings,
        station_priors,
        reflector_priors,
        iterations,
    })
}

/// The χ² and redundancy of the sightings, the station priors and the
/// reflector priors at the minimum. An observation's leverage is
/// tr(W J Σ Jᵀ), Σ the joint covariance of the unknowns it touches; the poses'
/// blocks follow from the reduced reflector covariance `cov` by
/// back-substitution: Σ_pr = −H_pp⁻¹ H_pr Σ_rr and
/// Σ_pp = H_pp⁻¹ + H_pp⁻¹ H_pr Σ_rr H_rp H_pp⁻¹.
fn group_fits(
    stations: &[StationInput],
    reflectors: &[ReflectorPrior],
    poses: &[Vector3<f64>],
    centers: &[Vec2],
    lin: &Linear,
    cov: &DMatrix<f64>,
    inv: &[Matrix3<f64>],
) -> Option<(GroupFit, GroupFit, GroupFit)> {
    let rr =
        |a: usize, b: usize| -> Matrix2<f64> { cov.fixed_view::<2, 2>(2 * a, 2 * b).into_owned() };
    let (mut sight, mut spri, mut rpri) = (
        GroupFit::default(),
        GroupFit::default(),
        GroupFit::default(),
    );
    for (s, st) in stations.iter().enumerate() {
        let a = &inv[s];
        let couplings = &lin.hpr[s];
        // H_pr Σ_rr per reflector this station saw: 3×2 each.
        let m: Vec<Matrix3x2<f64>> = (couplings.iter())
            .map(|&(j, _)| {
                (couplings.iter()).fold(Matrix3x2::zeros(), |acc, (k, h)| acc + h * rr(*k, j))
            })
            .collect();
        let spread = (couplings.iter().zip(&m)).fold(Matrix3::zeros(), |acc, ((_, h), mj)| {
            acc + mj * h.transpose()
        });
        let pp = a + a * spread * a;
        // One coupling per sighting, in order (see `linearize`).
        for (o, mo) in st.sightings.iter().zip(&m) {
            let w = o.covariance.try_inverse()?;
            let (e, jp, jc) = residual(&poses[s], &centers[o.reflector], o);
            let pr = -(a * mo);
            let cross = jp * pr * jc.transpose();
            let jsj = jp * pp * jp.transpose()
                + cross
                + cross.transpose()
                + jc * rr(o.reflector, o.reflector) * jc.transpose();
            sight.chi2 += (e.transpose() * w * e)[0];
            sight.redundancy += 2.0 - (w * jsj).trace();
        }
        if let Some((p, c)) = &st.prior {
            let w = c.try_inverse()?;
            let e = prior_residual(p, &poses[s]);
            spri.chi2 += (e.transpose() * w * e)[0];
            spri.redundancy += 3.0 - (w * pp).trace();
        }
    }
    for (j, r) in reflectors.iter().enumerate() {
        let w = 1.0 / (r.sigma_m * r.sigma_m);
        rpri.chi2 += w * (r.center.coords - centers[j]).norm_squared();
        rpri.redundancy += 2.0 - w * rr(j, j).trace();
    }
    Some((sight, spri, rpri))
}

/// A station prior's residual, prior − state (x, y, θ; the angle wrapped).
fn prior_residual(prior: &Pose, x: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        prior.translation.x - x[0],
        prior.translation.y - x[1],
        wrap_angle(prior.rotation.angle() - x[2]),
    )
}

/// e = z − Rᵀ(c − t) for pose (x, y, θ), with ∂h/∂(t, θ) and ∂h/∂c (h the
/// prediction).
fn residual(p: &Vector3<f64>, c: &Vec2, o: &Sighting) -> (Vec2, Matrix2x3<f64>, Matrix2<f64>) {
    let t = Vec2::new(p[0], p[1]);
    let (sn, cs) = p[2].sin_cos();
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

/// Gauss–Newton blocks (H = JᵀWJ, g = JᵀWe) and the cost eᵀWe at a state.
fn linearize(
    stations: &[StationInput],
    reflectors: &[ReflectorPrior],
    poses: &[Vector3<f64>],
    centers: &[Vec2],
) -> Option<Linear> {
    let mut lin = Linear {
        hpp: vec![Matrix3::zeros(); stations.len()],
        gp: vec![Vector3::zeros(); stations.len()],
        hpr: Vec::with_capacity(stations.len()),
        hrr: vec![Matrix2::zeros(); reflectors.len()],
        gr: vec![Vector2::zeros(); reflectors.len()],
        cost: 0.0,
    };
    for (s, st) in stations.iter().enumerate() {
        let mut couplings = Vec::with_capacity(st.sightings.len());
        for o in &st.sightings {
            let w = o.covariance.try_inverse()?;
            let j = o.reflector;
            let (e, jp, jc) = residual(&poses[s], &centers[j], o);
            let (wjp, wjc) = (w * jp, w * jc);
            lin.hpp[s] += jp.transpose() * wjp;
            lin.hrr[j] += jc.transpose() * wjc;
            couplings.push((j, jp.transpose() * wjc));
            let we = w * e;
            lin.gp[s] += jp.transpose() * we;
            lin.gr[j] += jc.transpose() * we;
            lin.cost += e.dot(&we);
        }
        lin.hpr.push(couplings);
        if let Some((p, c)) = &st.prior {
            let w = c.try_inverse()?;
            // Residual prior − state; its Jacobian is −I, so H += W, g += W e.
            let e = prior_residual(p, &poses[s]);
            lin.hpp[s] += w;
            let we = w * e;
            lin.gp[s] += we;
            lin.cost += e.dot(&we);
        }
    }
    for (j, r) in reflectors.iter().enumerate() {
        let w = 1.0 / (r.sigma_m * r.sigma_m);
        if !w.is_finite() {
            return None;
        }
        let e = r.center.coords - centers[j];
        lin.hrr[j] += Matrix2::identity() * w;
        lin.gr[j] += e * w;
        lin.cost += w * e.norm_squared();
    }
    lin.cost.is_finite().then_some(lin)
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
        // The groups' redundancy numbers add up to the dof (the hat matrix's
        // trace is the number of unknowns); exact sightings leave χ² ≈ 0 but
        // for the weak prior's pull.
        let groups = [a.sightings, a.station_priors, a.reflector_priors];
        let total: f64 = groups.iter().map(|g| g.redundancy).sum();
        assert!((total - a.dof as f64).abs() < 1e-6, "{groups:?}");
        assert!(a.sightings.redundancy > 0.0 && a.reflector_priors.redundancy > 0.0);
        assert_eq!(a.station_priors, GroupFit::default());

        // A station with one sighting and no wall prior: its pose is free.
        let mut lone = stations[0].clone();
        lone.sightings.truncate(1);
        assert!(adjust(&[lone.clone()], &priors, 30).is_none());
        lone.prior = Some((poses[0], Matrix3::identity() * 1e-6));
        assert!(adjust(&[lone], &priors, 30).is_some());
    }

    /// The sightings' χ² over their redundancy recovers the ratio of their
    /// true scatter to the covariance they claim, whatever the priors weigh:
    /// 30 stations with wall priors of the right σ, 6 reflectors under weak
    /// drawn priors 30 mm off, sightings claiming 1 mm and scattering 1 mm
    /// or 0.5 mm (factor 1 or 0.25).
    #[test]
    fn the_sightings_variance_factor_is_their_true_scatter_over_their_claim() {
        use rand::{Rng, SeedableRng};
        use rand_distr::{Distribution, Normal};
        for (true_sigma, want) in [(0.001, 1.0), (0.0005, 0.25)] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(24);
            let truth: Vec<Point> = (0..6)
                .map(|k| Point::new(10.0 * (k % 3) as f64, 8.0 * (k / 3) as f64))
                .collect();
            let noise = Normal::new(0.0, true_sigma).unwrap();
            let (pose_sigma, heading_sigma) = (0.002, 0.001);
            let stations: Vec<StationInput> = (0..30)
                .map(|_| {
                    let p = pose(
                        rng.random_range(1.0..19.0),
                        rng.random_range(1.0..7.0),
                        rng.random_range(-3.0..3.0),
                    );
                    let n = |rng: &mut rand_chacha::ChaCha8Rng, s: f64| {
                        Normal::new(0.0, s).unwrap().sample(rng)
                    };
                    let prior = pose(
                        p.translation.x + n(&mut rng, pose_sigma),
                        p.translation.y + n(&mut rng, pose_sigma),
                        p.rotation.angle() + n(&mut rng, heading_sigma),
                    );
                    let cov = Matrix3::from_diagonal(&Vector3::new(
                        pose_sigma.powi(2),
                        pose_sigma.powi(2),
                        heading_sigma.powi(2),
                    ));
                    StationInput {
                        init: prior,
                        prior: Some((prior, cov)),
                        sightings: (truth.iter().enumerate())
                            .map(|(j, c)| Sighting {
                                reflector: j,
                                center: p.inverse_transform_point(c)
                                    + Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng)),
                                covariance: Matrix2::identity() * 1e-6,
                            })
                            .collect(),
                    }
                })
                .collect();
            let priors: Vec<ReflectorPrior> = (truth.iter())
                .map(|c| ReflectorPrior {
                    center: c + Vec2::new(0.03, 0.0),
                    sigma_m: 0.05,
                })
                .collect();
            let a = adjust(&stations, &priors, 30).unwrap();
            let f = a.sightings.variance_factor().unwrap();
            assert!((f - want).abs() < 0.15 * want, "{true_sigma}: {f}");
            let w = a.station_priors.variance_factor().unwrap();
            assert!((0.6..1.4).contains(&w), "{w}");
            // The drawn priors are 30 mm off under σ 50 mm: 0.18 per
            // component, far below 1, and the whole χ²/dof with them.
            let r = a.reflector_priors.variance_factor().unwrap();
            assert!((0.1..0.3).contains(&r), "{r}");
        }
    }
}
