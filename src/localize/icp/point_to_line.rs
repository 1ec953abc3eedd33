//! Model-aided Gb-ICP (`gb-model`): point-to-line Gauss–Newton of scan points
//! against the segments of the drawing's standing walls, from a prior pose.
//!
//! Residual of point pᵢ (robot frame) matched to a segment with unit normal n
//! through point a: rᵢ = n·(R pᵢ + t − a). The Jacobian in (tx, ty, θ) is
//! [nₓ, n_y, n·(R′ pᵢ)] with R′ = dR/dθ. Gauss–Newton converges in a handful
//! of iterations because the residual is linear in t and nearly so in θ
//! (Censi, ICRA 2008; the notes' §3a).

use super::grid::{SegmentGrid, within};
use crate::geom::{Point, Pose, Vec2, pose, wrap_angle};
use nalgebra::{Matrix3, Vector3};

/// Knobs of the point-to-line registration. Defaults suit σ = 10 mm lidars.
#[derive(Clone, Debug, PartialEq)]
pub struct PointToLineParams {
    /// Range noise of the lidar, metres.
    pub sigma_m: f64,
    /// Largest residual accepted at the first iteration (the prior's error budget), metres.
    pub initial_gate_m: f64,
    /// Smallest gate the adaptive schedule shrinks to, metres.
    pub min_gate_m: f64,
    /// Huber threshold in units of σ.
    pub huber_k: f64,
    /// Points whose beam meets the wall more grazing than this (|cos β| below it) are not used.
    pub min_cos_incidence: f64,
    /// Floor of cos²β in the ML weight 1/(σ² cos²β): caps the weight of grazing points
    /// (uncapped, corner points matched to the wrong wall bias the result: notes §3a).
    /// 0.01 caps it at 100× the head-on weight: low enough to stay within 1.2× of the
    /// Cramér–Rao bound on the demo floor (0.25 gave up to 1.95× in heading), safe
    /// because the tangent and facing checks keep corner points off the wrong wall.
    pub weight_cos2_floor: f64,
    /// Largest angle between the local scan line and the matched segment, radians.
    pub max_normal_angle_rad: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Convergence: translation step below this (metres) ...
    pub tol_translation_m: f64,
    /// ... and rotation step below this (radians).
    pub tol_rotation_rad: f64,
}

impl Default for PointToLineParams {
    fn default() -> Self {
        PointToLineParams {
            sigma_m: 0.01,
            initial_gate_m: 0.3,
            min_gate_m: 0.05,
            huber_k: 3.0,
            min_cos_incidence: 0.02,
            weight_cos2_floor: 0.01,
            max_normal_angle_rad: 30f64.to_radians(),
            max_iterations: 30,
            tol_translation_m: 1e-6,
            tol_rotation_rad: 1e-7,
        }
    }
}

/// A direction of the pose the matched walls do not constrain.
#[derive(Clone, Debug, PartialEq)]
pub struct Degeneracy {
    /// Unit direction in (x, y, θ·L) space, L = the mean point range.
    pub direction: Vector3<f64>,
    /// Standard deviation of the pose along that direction (metres-equivalent).
    pub sigma: f64,
}

/// Residual statistics of one matched structure (wall or fixed), for the as-built check
/// and integrity tests.
#[derive(Clone, Debug, PartialEq)]
pub struct OwnerResidual {
    /// Index of the structure in the caller's list.
    pub owner: usize,
    /// Points matched to it.
    pub points: usize,
    /// Mean signed residual along the segment normals, metres.
    pub mean: f64,
    /// RMS residual, metres.
    pub rms: f64,
}

/// The result of a point-to-line registration.
#[derive(Clone, Debug)]
pub struct Registration {
    /// Estimated `world_from_robot`.
    pub pose: Pose,
    /// Covariance of (x, y, θ): metres², radians².
    pub covariance: Matrix3<f64>,
    /// Information matrix Σ wᵢ Jᵢᵀ Jᵢ (before residual scaling).
    pub information: Matrix3<f64>,
    /// Gauss–Newton iterations run.
    pub iterations: usize,
    /// True when the step fell below the tolerances.
    pub converged: bool,
    /// RMS of the inlier residuals, metres.
    pub rms_residual: f64,
    /// Points used in the last iteration.
    pub inliers: usize,
    /// Inliers over the points offered.
    pub inlier_ratio: f64,
    /// Directions the walls leave unconstrained.
    pub degenerate: Vec<Degeneracy>,
    /// Per-structure residuals at the solution.
    pub per_owner: Vec<OwnerResidual>,
}

/// Why a registration produced nothing.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum IcpError {
    /// Too few scan points matched the model.
    #[error("only {matched} scan points match the model (need at least {needed})")]
    TooFewMatches {
        /// Points that matched.
        matched: usize,
        /// The minimum.
        needed: usize,
    },
    /// The prior pose is not finite.
    #[error("the prior pose is not finite")]
    BadPrior,
}

const MIN_MATCHES: usize = 6;
/// Largest rotation of one Gauss–Newton step, radians.
const MAX_ROTATION_STEP: f64 = 0.05;

/// One matched point.
struct Match {
    residual: f64,
    jacobian: Vector3<f64>,
    weight: f64,
    owner: usize,
}

/// Registers scan points (robot frame, scan order, NaN-free) to the grid's segments.
/// Scan order matters: neighbours give the local scan-line direction for the normal check.
pub fn register_points_to_lines(
    points: &[Point],
    grid: &SegmentGrid,
    prior: &Pose,
    params: &PointToLineParams,
) -> Result<Registration, IcpError> {
    let (mut x, mut y, mut th) = (
        prior.translation.x,
        prior.translation.y,
        prior.rotation.angle(),
    );
    if !(x.is_finite() && y.is_finite() && th.is_finite()) {
        return Err(IcpError::BadPrior);
    }
    // ±5σ: a straight run then has a scatter ratio of ~3σ²/(5σ)² ≈ 0.12, under the 0.25 cut;
    // wider windows straddle more corners (worse on the seed site's ring of plates).
    let tangents = scan_tangents(points, (5.0 * params.sigma_m).max(0.03), 0.1);
    let mean_range =
        (points.iter().map(|p| p.coords.norm()).sum::<f64>() / points.len().max(1) as f64).max(0.5);
    let mut gate = params.initial_gate_m;
    let mut matches: Vec<Match> = Vec::with_capacity(points.len());
    let mut facing: Vec<bool> = Vec::with_capacity(grid.segments().len());
    let mut abs: Vec<f64> = Vec::with_capacity(points.len());
    let mut iterations = 0;
    let mut converged = false;
    let h = loop {
        collect_matches(
            points,
            &tangents,
            grid,
            (x, y, th),
            gate,
            params,
            &mut facing,
            &mut matches,
        );
        if matches.len() < MIN_MATCHES {
            return Err(IcpError::TooFewMatches {
                matched: matches.len(),
                needed: MIN_MATCHES,
            });
        }
        let (h, g) = normal_equations(&matches);
        if converged || iterations == params.max_iterations {
            break h;
        }
        let mut step = -solve_truncated(&h, &g, mean_range);
        // A trust region: one step never moves further than the gate or turns more
        // than a few degrees, so a poor association cannot throw the pose away.
        let (dt, dr) = (Vec2::new(step.x, step.y).norm(), step.z.abs());
        let shrink = (gate / dt.max(1e-300))
            .min(MAX_ROTATION_STEP / dr.max(1e-300))
            .min(1.0);
        step *= shrink;
        iterations += 1;
        x += step.x;
        y += step.y;
        th = wrap_angle(th + step.z);
        // Adaptive gate: a robust scale of the residuals, never below min_gate.
        abs.clear();
        abs.extend(matches.iter().map(|m| m.residual.abs()));
        let mid = abs.len() / 2;
        let median = *abs.select_nth_unstable_by(mid, f64::total_cmp).1;
        gate = (6.0 * 1.4826 * median).clamp(params.min_gate_m, params.initial_gate_m);
        converged = Vec2::new(step.x, step.y).norm() < params.tol_translation_m
            && step.z.abs() < params.tol_rotation_rad;
    };

    // Residual scale: the reduced chi-square of the weighted residuals, never
    // below 1 so that model error can only widen the covariance.
    let n = matches.len() as f64;
    let chi2: f64 = matches
        .iter()
        .map(|m| m.weight * m.residual * m.residual)
        .sum();
    let scale = (chi2 / (n - 3.0).max(1.0)).max(1.0);
    let (cov, degenerate) = covariance_and_degeneracy(&h, mean_range, scale);
    let rms = (matches.iter().map(|m| m.residual * m.residual).sum::<f64>() / n).sqrt();
    Ok(Registration {
        pose: pose(x, y, th),
        covariance: cov,
        information: h,
        iterations,
        converged,
        rms_residual: rms,
        inliers: matches.len(),
        inlier_ratio: n / points.len().max(1) as f64,
        degenerate,
        per_owner: owner_stats(&matches),
    })
}

/// H = Σ w JᵀJ and g = Σ w r J.
fn normal_equations(matches: &[Match]) -> (Matrix3<f64>, Vector3<f64>) {
    let mut h = Matrix3::zeros();
    let mut g = Vector3::zeros();
    for m in matches {
        h += m.weight * m.jacobian * m.jacobian.transpose();
        g += m.weight * m.residual * m.jacobian;
    }
    (h, g)
}

/// Unit tangent of the scan line at each point, from a principal-axis fit over
/// the neighbours within `half_span` (so that range noise, not beam spacing,
/// sets the baseline). `None` where the neighbourhood is not a line (a corner,
/// clutter, a break in the scan): the normal check is then skipped.
fn scan_tangents(points: &[Point], half_span: f64, max_gap: f64) -> Vec<Option<Vec2>> {
    let n = points.len();
    // Whether the scan line is unbroken between points j and j + 1: once per pair,
    // not once per window that crosses it.
    let unbroken: Vec<bool> = points
        .windows(2)
        .map(|w| (w[0] - w[1]).norm() < max_gap)
        .collect();
    let span2 = half_span * half_span;
    (0..n)
        .map(|i| {
            let c = points[i];
            let near = |q: &Point| within(&(q - c), half_span, span2);
            let mut lo = i;
            while lo > 0 && unbroken[lo - 1] && near(&points[lo - 1]) {
                lo -= 1;
            }
            let mut hi = i;
            while hi + 1 < n && unbroken[hi] && near(&points[hi + 1]) {
                hi += 1;
            }
            principal_axis(&points[lo..=hi])
        })
        .collect()
}

/// The unit principal axis of a window of at least 5 points that is a line.
fn principal_axis(w: &[Point]) -> Option<Vec2> {
    if w.len() < 5 {
        return None;
    }
    let k = w.len() as f64;
    let m = w.iter().fold(Vec2::zeros(), |a, p| a + p.coords) / k;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in w {
        let d = p.coords - m;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    // Eigen-decomposition of the 2×2 scatter matrix.
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt();
    let (l1, l2) = ((tr + disc) / 2.0, (tr - disc) / 2.0);
    if l1.is_nan() || l1 <= 0.0 || l2 > 0.25 * l1 {
        return None;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some(Vec2::new(angle.cos(), angle.sin()))
}

/// Matches every point to its nearest acceptable face and appends the residual,
/// Jacobian and weight to `out`. `facing` is scratch space (one flag per segment).
#[allow(clippy::too_many_arguments)]
fn collect_matches(
    points: &[Point],
    tangents: &[Option<Vec2>],
    grid: &SegmentGrid,
    (x, y, th): (f64, f64, f64),
    gate: f64,
    params: &PointToLineParams,
    facing: &mut Vec<bool>,
    out: &mut Vec<Match>,
) {
    out.clear();
    let (s, c) = th.sin_cos();
    let sensor = Point::new(x, y);
    let sigma2 = params.sigma_m * params.sigma_m;
    let cos_max_normal = params.max_normal_angle_rad.cos();
    let sin_max_normal = (1.0 - cos_max_normal * cos_max_normal).sqrt();
    // Which faces are seen from the sensor side depends on the pose only: once per
    // iteration, not once per point and candidate.
    facing.clear();
    facing.extend(grid.segments().iter().map(|seg| {
        let side = sensor - seg.segment.a;
        match seg.outward {
            Some(o) => o.dot(&side) > 1e-9,
            None => seg.normal.dot(&side).abs() > 1e-9,
        }
    }));
    for (i, p) in points.iter().enumerate() {
        let rp = Vec2::new(c * p.x - s * p.y, s * p.x + c * p.y);
        let w = Point::new(x + rp.x, y + rp.y);
        let beam = rp / rp.norm().max(1e-12);
        let tangent = tangents[i].map(|t| Vec2::new(c * t.x - s * t.y, s * t.x + c * t.y));
        let accept = |k: usize, seg: &super::grid::ModelSegment| {
            // The face must be seen from the sensor side, not grazing, and run
            // along the local scan line.
            facing[k]
                && seg.normal.dot(&beam).abs() >= params.min_cos_incidence
                && tangent.is_none_or(|t| seg.normal.dot(&t).abs() <= sin_max_normal)
        };
        let Some((k, _)) = grid.nearest_accepted(&w, accept) else {
            continue;
        };
        let seg = &grid.segments()[k];
        let n = seg.normal;
        let r = n.dot(&(w - seg.segment.a));
        if r.abs() > gate {
            continue;
        }
        let cos2 = n.dot(&beam).powi(2).max(params.weight_cos2_floor);
        let ml = 1.0 / (sigma2 * cos2);
        // Huber on the residual in units of its own σ.
        let z = r.abs() / (params.sigma_m * cos2.sqrt());
        let huber = if z <= params.huber_k {
            1.0
        } else {
            params.huber_k / z
        };
        let drp = Vec2::new(-rp.y, rp.x); // R′p = d(Rp)/dθ
        out.push(Match {
            residual: r,
            jacobian: Vector3::new(n.x, n.y, n.dot(&drp)),
            weight: ml * huber,
            owner: seg.owner,
        });
    }
}

/// Solves H δ = g in the well-constrained subspace only: eigen-directions whose
/// information is negligible keep the prior (δ = 0 there).
fn solve_truncated(h: &Matrix3<f64>, g: &Vector3<f64>, length: f64) -> Vector3<f64> {
    let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / length));
    let hs = d * h * d;
    let eig = hs.symmetric_eigen();
    let max = eig.eigenvalues.max().max(f64::MIN_POSITIVE);
    let gs = d * g;
    let mut sol = Vector3::zeros();
    for i in 0..3 {
        let l = eig.eigenvalues[i];
        if l > max * 1e-9 {
            let v = eig.eigenvectors.column(i);
            sol += v * (v.dot(&gs) / l);
        }
    }
    d * sol
}

/// Covariance (pseudo-inverse in the constrained subspace, a large variance
/// along unconstrained directions) and the list of weak directions.
pub(super) fn covariance_and_degeneracy(
    h: &Matrix3<f64>,
    length: f64,
    scale: f64,
) -> (Matrix3<f64>, Vec<Degeneracy>) {
    // A direction whose σ exceeds this is not constrained by the walls.
    const WEAK_SIGMA_M: f64 = 0.05;
    const UNCONSTRAINED_SIGMA_M: f64 = 1.0e3;
    let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / length));
    let eig = (d * h * d).symmetric_eigen();
    let max = eig.eigenvalues.max().max(f64::MIN_POSITIVE);
    let mut cov_s = Matrix3::zeros();
    let mut weak = Vec::new();
    for i in 0..3 {
        let l = eig.eigenvalues[i];
        let v: Vector3<f64> = eig.eigenvectors.column(i).into();
        let var = if l > max * 1e-9 {
            scale / l
        } else {
            UNCONSTRAINED_SIGMA_M.powi(2)
        };
        if var.sqrt() > WEAK_SIGMA_M {
            weak.push(Degeneracy {
                direction: v,
                sigma: var.sqrt(),
            });
        }
        cov_s += v * v.transpose() * var;
    }
    (d * cov_s * d, weak)
}

fn owner_stats(matches: &[Match]) -> Vec<OwnerResidual> {
    let mut by: std::collections::BTreeMap<usize, (usize, f64, f64)> =
        std::collections::BTreeMap::new();
    for m in matches {
        let e = by.entry(m.owner).or_default();
        e.0 += 1;
        e.1 += m.residual;
        e.2 += m.residual * m.residual;
    }
    by.into_iter()
        .map(|(owner, (k, s, s2))| OwnerResidual {
            owner,
            points: k,
            mean: s / k as f64,
            rms: (s2 / k as f64).sqrt(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::Segment;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// Ranges of `n` beams from `truth` against segments (analytic ray casting).
    fn scan(truth: &Pose, segs: &[Segment], n: usize, sigma: f64, seed: u64) -> Vec<Point> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma.max(1e-300)).unwrap();
        let o = Point::new(truth.translation.x, truth.translation.y);
        (0..n)
            .filter_map(|i| {
                let a = -std::f64::consts::PI + i as f64 * std::f64::consts::TAU / n as f64;
                let d = truth.rotation * Vec2::new(a.cos(), a.sin());
                let r = segs
                    .iter()
                    .filter_map(|s| {
                        let e = s.b - s.a;
                        let den = d.x * (-e.y) - d.y * (-e.x);
                        if den.abs() < 1e-12 {
                            return None;
                        }
                        let w = s.a - o;
                        let t = (w.x * (-e.y) - w.y * (-e.x)) / den;
                        let u = (d.x * w.y - d.y * w.x) / den;
                        (t > 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
                    })
                    .fold(f64::INFINITY, f64::min);
                r.is_finite().then(|| {
                    let r = r + if sigma > 0.0 {
                        noise.sample(&mut rng)
                    } else {
                        0.0
                    };
                    Point::new(r * a.cos(), r * a.sin())
                })
            })
            .collect()
    }

    fn room() -> Vec<Segment> {
        let c = [(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)];
        (0..4)
            .map(|i| {
                let (a, b) = (c[i], c[(i + 1) % 4]);
                Segment::new(Point::new(a.0, a.1), Point::new(b.0, b.1))
            })
            .collect()
    }

    #[test]
    fn noise_free_room_is_recovered_exactly_in_few_iterations() {
        let segs = room();
        let grid = SegmentGrid::new(segs.iter().enumerate().map(|(i, s)| (*s, i)), 0.3, 0.05);
        let truth = pose(2.3, 1.7, 0.4);
        let pts = scan(&truth, &segs, 1440, 0.0, 1);
        let prior = pose(2.45, 1.6, 0.4 + 3f64.to_radians());
        let r =
            register_points_to_lines(&pts, &grid, &prior, &PointToLineParams::default()).unwrap();
        assert!(r.converged);
        assert!(r.iterations <= 10, "{} iterations", r.iterations);
        assert!((r.pose.translation.vector - truth.translation.vector).norm() < 1e-6);
        assert!((r.pose.rotation.angle() - 0.4).abs() < 1e-7);
        assert!(r.degenerate.is_empty());
        assert!(r.inlier_ratio > 0.95, "{}", r.inlier_ratio);
    }

    #[test]
    fn one_straight_wall_is_flagged_degenerate_along_it_and_keeps_the_prior_there() {
        let wall = vec![Segment::new(Point::new(-20.0, 2.0), Point::new(20.0, 2.0))];
        let grid = SegmentGrid::new([(wall[0], 0)], 0.3, 0.05);
        let truth = pose(0.0, 0.0, 0.0);
        let pts = scan(&truth, &wall, 1440, 0.0, 2);
        let prior = pose(0.2, 0.05, 0.0);
        let r =
            register_points_to_lines(&pts, &grid, &prior, &PointToLineParams::default()).unwrap();
        assert_eq!(r.degenerate.len(), 1, "{:?}", r.degenerate);
        let d = r.degenerate[0].direction;
        assert!(d.x.abs() > 0.99, "weak direction should be along x: {d:?}");
        // y and θ come from the wall; x stays at the prior.
        assert!(r.pose.translation.y.abs() < 1e-6);
        assert!((r.pose.translation.x - 0.2).abs() < 1e-6);
    }

    #[test]
    fn noisy_room_error_is_consistent_with_covariance() {
        let segs = room();
        let grid = SegmentGrid::new(segs.iter().enumerate().map(|(i, s)| (*s, i)), 0.3, 0.05);
        let truth = pose(2.0, 2.2, -1.0);
        let mut sq = [0.0f64; 3];
        let mut var = [0.0f64; 3];
        let runs = 60;
        for seed in 0..runs {
            let pts = scan(&truth, &segs, 1440, 0.01, 100 + seed);
            let r = register_points_to_lines(
                &pts,
                &grid,
                &pose(2.03, 2.18, -0.99),
                &PointToLineParams::default(),
            )
            .unwrap();
            let e = [
                r.pose.translation.x - 2.0,
                r.pose.translation.y - 2.2,
                wrap_angle(r.pose.rotation.angle() + 1.0),
            ];
            for k in 0..3 {
                sq[k] += e[k] * e[k];
                var[k] += r.covariance[(k, k)];
            }
        }
        for k in 0..3 {
            let rmse = (sq[k] / runs as f64).sqrt();
            let sigma = (var[k] / runs as f64).sqrt();
            // The reported σ must neither hide the error nor be wildly pessimistic.
            assert!(
                rmse < 1.5 * sigma && rmse > 0.5 * sigma,
                "axis {k}: rmse {rmse} σ {sigma}"
            );
        }
    }

    #[test]
    fn too_few_points_and_bad_prior_are_errors() {
        let grid = SegmentGrid::new(room().iter().enumerate().map(|(i, s)| (*s, i)), 0.3, 0.05);
        let pts = vec![Point::new(1.0, 0.0); 3];
        assert!(matches!(
            register_points_to_lines(
                &pts,
                &grid,
                &pose(3.0, 2.0, 0.0),
                &PointToLineParams::default()
            ),
            Err(IcpError::TooFewMatches { .. })
        ));
        assert_eq!(
            register_points_to_lines(
                &pts,
                &grid,
                &pose(f64::NAN, 2.0, 0.0),
                &PointToLineParams::default()
            )
            .unwrap_err(),
            IcpError::BadPrior
        );
    }
}
