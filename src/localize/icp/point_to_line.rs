//! Model-aided Gb-ICP (`gb-model`): point-to-line Gauss–Newton of scan points
//! against the segments of the drawing's standing walls, from a prior pose.
//!
//! Residual of point pᵢ (robot frame) matched to a segment with unit normal n
//! through point a: rᵢ = n·(R pᵢ + t − a). The Jacobian in (tx, ty, θ) is
//! [nₓ, n_y, n·(R′ pᵢ)] with R′ = dR/dθ. Gauss–Newton converges in a handful
//! of iterations because the residual is linear in t and nearly so in θ
//! (Censi, ICRA 2008; the notes' §3a).

use super::grid::{ENDS_KNOWN, JOINT_MARGIN_SIGMAS, SegmentGrid};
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
            max_iterations: 60,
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
    /// Covariance of (x, y, θ): metres², radians²; the noise's (scaled by
    /// the residuals) and the faces' model error's.
    pub covariance: Matrix3<f64>,
    /// Information matrix Σ wᵢ Jᵢᵀ Jᵢ (before residual scaling).
    pub information: Matrix3<f64>,
    /// Gauss–Newton steps run, in all passes (each step is O(1): it works on the
    /// pass's moment matrix, not on the points).
    pub iterations: usize,
    /// Association passes run: the per-point work. The coarse ones look up about
    /// 200 points, the rest every point once.
    pub associations: usize,
    /// Of those, the passes on every point (usually one or two).
    pub full_passes: usize,
    /// Nearest-segment lookups in the grid, over all passes: at most one per
    /// point a pass looks up.
    pub lookups: usize,
    /// Candidate segments those lookups measured the distance to (the segments
    /// listed in each point's grid cell): the lookups' cost, O(1) per lookup.
    pub candidates: usize,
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
/// Association passes at most (each one looks every point up in the grid);
/// fault-free stations settle in 2–4, starts 15° off need more (tests/properties.rs).
const MAX_PASSES: usize = 16;
/// Re-associate while a pass moves the scan by more than this many σ (at the
/// mean range): below it, no nearest-segment choice, gate or weight changes
/// enough to matter (only points within this much of a decision boundary can
/// change it, and those sit on the boundary's either side at nearly equal
/// residuals). Measured with the coarse passes ahead (seed g, k, demo final, 100
/// seeded runs each): the same RMSE vs truth as 0.1σ to 0.01 mm and 0.1 mdeg, one
/// full pass fewer. Without them, 0.5σ cost demo final 1.5 mdeg of heading RMSE.
const REASSOCIATE_SIGMA: f64 = 0.5;
/// Reweightings (gate and Huber weights from the residuals) per association, at
/// most. One: reweighting without re-associating costs about as much as it
/// saves (measured: 20 % more instructions with up to ten).
const MAX_REWEIGHTS: usize = 1;
/// Coarse passes look up about this many points, evenly spread over the scan (none
/// when the scan has fewer than twice as many). 150–400 gave the same RMSE vs
/// truth (seed g, k, demo final; 100 runs each); fewer points, fewer instructions.
/// At 150 (every 9th point of 1,440) the seed site's medians rose by 4–9 % at g, i
/// and k (`eval --runs 100`; the full pass settles on the association the coarse
/// passes end at); at 180 (every 8th) they are 200's within 0.01 mm.
const COARSE_POINTS: usize = 180;

/// One matched point. The residual at pose (x, y, θ) is linear in
/// v = (cos θ, sin θ, x, y, −1): r = u·v with u = (n·p, n·p⊥, nₓ, n_y, n·a),
/// p⊥ = (−p_y, p_x). So one pass over the matches gives the moment matrix
/// M = Σ w u uᵀ, and every Gauss–Newton step on this association is O(1).
struct Match {
    u: [f64; 5],
    /// The ML weight 1/(σ² cos²β), cos²β floored: also the inverse variance
    /// of the residual, Huber's unit (z² = r² · ml).
    ml: f64,
    /// Squared distance, along the face, from the point's foot on the face's line
    /// to the face (0 when the foot lies on it), at the association: a point past
    /// the end of a short face (a plate's end, next to a wall left out of the
    /// model) is near its line but not near the face, and must not count.
    beyond2: f64,
    /// ML × Huber at the current weighting; 0 outside the gate.
    weight: f64,
    /// Where the beam crosses the face's line, as a share of the point's
    /// range, at the association (1 on the coarse passes): the rotation's
    /// lever is taken there (see [`Moments`]).
    kappa: f64,
    /// The matched structure (u32, as `face`: the match stays 80 bytes).
    owner: u32,
    /// The matched segment (a face): its points share its model error.
    face: u32,
}

impl Match {
    #[inline]
    fn residual(&self, v: &[f64; 5]) -> f64 {
        self.u[0] * v[0] + self.u[1] * v[1] + self.u[2] * v[2] + self.u[3] * v[3] + self.u[4] * v[4]
    }
}

/// v = (cos θ, sin θ, x, y, −1): the pose as the residuals see it.
fn pose_vector(x: f64, y: f64, th: f64) -> [f64; 5] {
    let (s, c) = th.sin_cos();
    [c, s, x, y, -1.0]
}

/// The working memory of a registration, kept per thread between calls: fresh
/// buffers of this size come from the kernel page by page, and the page faults
/// cost a tenth of a localization.
#[derive(Default)]
struct Buffers {
    scan: Vec<ScanPoint>,
    prefix: Vec<[f64; 5]>,
    matches: Vec<Match>,
    facing: Vec<bool>,
    abs: Vec<f64>,
    /// Per face, which of its ends meet another structure
    /// ([`SegmentGrid::ends_meeting`]).
    ends: Vec<u8>,
}

thread_local! {
    static BUFFERS: std::cell::RefCell<Buffers> = std::cell::RefCell::new(Buffers::default());
}

impl Buffers {
    /// Points' worth of capacity kept between calls at most (a few MB).
    const MAX_KEPT: usize = 1 << 16;

    /// This thread's buffers (empty ones if they are in use).
    fn take() -> Buffers {
        BUFFERS
            .try_with(|b| b.try_borrow_mut().map(|mut b| std::mem::take(&mut *b)).ok())
            .ok()
            .flatten()
            .unwrap_or_default()
    }

    /// Keeps the buffers for the next call on this thread, unless they grew huge.
    fn give_back(self) {
        if self.scan.capacity() <= Self::MAX_KEPT && self.matches.capacity() <= Self::MAX_KEPT {
            let _ = BUFFERS.try_with(|b| {
                if let Ok(mut b) = b.try_borrow_mut() {
                    *b = self;
                }
            });
        }
    }
}

/// A scan point with what every pass needs, fixed in the robot frame.
struct ScanPoint {
    p: Vec2,
    /// 1/|p|: the unit beam direction is p/|p|, rotated with p.
    inv_range: f64,
    /// Direction of the local scan line (not normalised), or zero where the
    /// neighbourhood is not a line.
    tangent: Vec2,
    /// sin²(max normal angle) · |tangent|²: a face with normal n runs along the
    /// scan line when (n·tangent)² ≤ this (no square root per point; a zero
    /// tangent passes, so no branch per candidate).
    tangent_limit2: f64,
}

/// Registers scan points (robot frame, scan order, NaN-free) to the grid's segments.
/// Scan order matters: neighbours give the local scan-line direction for the normal check.
///
/// Iteratively reweighted Gauss–Newton in passes: each pass associates the
/// points with their nearest acceptable face at the current pose (gate, Huber
/// and ML weights from the residuals there), then runs Gauss–Newton to
/// convergence on that association from its moment matrix (no per-point work
/// per step). Passes repeat until one moves the scan by less than half a σ and
/// the robust gate has settled: the fixed point of re-associating at every step.
/// The first passes use ~200 points spread over the scan; the last ones every
/// point (typically one full pass), so the answer is the full scan's.
pub fn register_points_to_lines(
    points: &[Point],
    grid: &SegmentGrid,
    prior: &Pose,
    params: &PointToLineParams,
) -> Result<Registration, IcpError> {
    let start = (
        prior.translation.x,
        prior.translation.y,
        prior.rotation.angle(),
    );
    if !(start.0.is_finite() && start.1.is_finite() && start.2.is_finite()) {
        return Err(IcpError::BadPrior);
    }
    // ±5σ: a straight run then has a scatter ratio of ~3σ²/(5σ)² ≈ 0.12, under the 0.25 cut;
    // wider windows straddle more corners (worse on the seed site's ring of plates).
    let sin_max_normal = params.max_normal_angle_rad.sin();
    let mut buffers = Buffers::take();
    let Buffers {
        scan,
        prefix,
        matches,
        facing,
        abs,
        ends,
    } = &mut buffers;
    ends.clear();
    ends.resize(grid.segments().len(), 0);
    let range_sum = scan_points(
        points,
        (5.0 * params.sigma_m).max(0.03),
        0.1,
        sin_max_normal * sin_max_normal,
        prefix,
        scan,
    );
    let (scan, matches, facing, abs, ends) = (&*scan, matches, facing, abs, ends);
    let mean_range = (range_sum / points.len().max(1) as f64).max(0.5);
    let (mut associations, mut full_passes, mut lookups, mut converged) = (0, 0, (0, 0), false);
    let still = REASSOCIATE_SIGMA * params.sigma_m;
    let mut solver = Solver {
        pose: start,
        gate: params.initial_gate_m,
        iterations: 0,
        mean_range,
        still,
        params,
    };
    // Coarse to fine: passes on every `stride`-th point until one is still,
    // then passes on all of them. The coarse passes walk the pose from the prior to
    // within the noise of the optimum at a quarter of the cost; the full passes
    // (usually one) settle it on every point, so the result and its covariance are
    // those of the full scan.
    let mut stride = (scan.len() / COARSE_POINTS).max(1);
    let mut last_pass = false;
    let (m, inliers) = loop {
        collect_matches(
            scan,
            stride,
            grid,
            solver.pose,
            params,
            (facing, ends),
            matches,
            &mut lookups,
        );
        associations += 1;
        full_passes += usize::from(stride == 1);
        let assoc_start = solver.pose;
        let (m, inliers, settled, gate_settled) = solver.settle(matches, abs, stride > 1)?;
        let moved = motion(assoc_start, solver.pose, mean_range);
        let still_pass = settled && gate_settled && moved < still;
        let out_of_budget =
            solver.iterations >= params.max_iterations || associations >= MAX_PASSES;
        if stride > 1 {
            if inliers < MIN_MATCHES || still_pass || out_of_budget {
                // The answer always comes from a pass on every point.
                stride = 1;
                last_pass = out_of_budget;
            }
            continue;
        }
        if still_pass {
            converged = true;
            break (m, inliers);
        }
        if out_of_budget || last_pass {
            break (m, inliers);
        }
    };

    let result = finish(
        solver.pose,
        &m,
        matches,
        inliers,
        points.len(),
        mean_range,
        (solver.iterations, associations, full_passes, converged),
        lookups,
    );
    buffers.give_back();
    Ok(result)
}

/// How far a pose moved, metres: the translation plus the heading change
/// times the scan's mean range (what it moves a typical point by).
fn motion(a: (f64, f64, f64), b: (f64, f64, f64), mean_range: f64) -> f64 {
    Vec2::new(b.0 - a.0, b.1 - a.1).norm() + mean_range * wrap_angle(b.2 - a.2).abs()
}

/// One association settled: its moments, inliers, and whether the step and
/// the gate settled.
type Settled = (Moments, usize, bool, bool);

/// The state one association's reweighting works on.
struct Solver<'a> {
    pose: (f64, f64, f64),
    gate: f64,
    iterations: usize,
    mean_range: f64,
    /// A pose that moves less than this is still, metres.
    still: f64,
    params: &'a PointToLineParams,
}

impl Solver<'_> {
    /// Reweights (gate, Huber) and solves on this association until the
    /// weights settle: the moments, the inliers, and whether the step and the
    /// gate settled. On a `coarse` subset too few inliers end the pass (the
    /// next decides on every point); on every point they are an error.
    #[inline]
    fn settle(
        &mut self,
        matches: &mut [Match],
        abs: &mut Vec<f64>,
        coarse: bool,
    ) -> Result<Settled, IcpError> {
        let params = self.params;
        let mut reweights = 0;
        loop {
            let (x, y, th) = self.pose;
            let inliers = reweight(matches, &pose_vector(x, y, th), self.gate, params);
            if inliers < MIN_MATCHES {
                if coarse {
                    return Ok((moments(matches, false), inliers, false, false));
                }
                return Err(IcpError::TooFewMatches {
                    matched: inliers,
                    needed: MIN_MATCHES,
                });
            }
            let m = moments(matches, !coarse);
            let start = self.pose;
            let (mut x, mut y, mut th) = self.pose;
            let settled = gauss_newton(
                &m,
                (&mut x, &mut y, &mut th),
                self.gate,
                self.mean_range,
                params,
                &mut self.iterations,
            );
            self.pose = (x, y, th);
            // Adaptive gate: a robust scale of the residuals at the new pose,
            // never below min_gate.
            let new_gate = robust_gate(matches, &pose_vector(x, y, th), params, abs);
            let gate_settled = (new_gate - self.gate).abs() <= 0.1 * self.gate;
            self.gate = new_gate;
            reweights += 1;
            if (settled && gate_settled && motion(start, self.pose, self.mean_range) < self.still)
                || self.iterations >= params.max_iterations
                || reweights >= MAX_REWEIGHTS
            {
                return Ok((m, inliers, settled, gate_settled));
            }
        }
    }
}

/// The registration at the final pose: covariance, degeneracy and the
/// per-structure residuals of the last association.
#[allow(clippy::too_many_arguments)]
fn finish(
    (x, y, th): (f64, f64, f64),
    m: &Moments,
    matches: &[Match],
    inliers: usize,
    offered: usize,
    mean_range: f64,
    (iterations, associations, full_passes, converged): (usize, usize, usize, bool),
    lookups: (usize, usize),
) -> Registration {
    // Residual scale: the reduced chi-square of the weighted residuals, never
    // below 1 so that model error can only widen the covariance.
    let v = pose_vector(x, y, th);
    let (h, _) = normal_equations(m, x, y, th);
    let n = inliers as f64;
    let chi2 = quadratic(&m.m, &v).max(0.0);
    let scale = (chi2 / (n - 3.0).max(1.0)).max(1.0);
    let (cov, degenerate) = covariance_and_degeneracy(&h, mean_range, scale);
    let cov = cov + face_bias_covariance(matches, &h, (x, y, th), mean_range);
    let per_owner = owner_stats(matches, &v);
    let sum2: f64 = per_owner
        .iter()
        .map(|o| o.rms * o.rms * o.points as f64)
        .sum();
    let rms = (sum2 / n).sqrt();
    Registration {
        pose: pose(x, y, th),
        covariance: cov,
        information: h,
        iterations,
        associations,
        full_passes,
        lookups: lookups.0,
        candidates: lookups.1,
        converged,
        rms_residual: rms,
        inliers,
        inlier_ratio: n / offered.max(1) as f64,
        degenerate,
        per_owner,
    }
}

/// Points' worth of σ each matched face's model error is taken to be (see
/// [`face_bias_covariance`]). Measured on tests/random_sites.rs with three
/// seeds (1200 stations each): with 1.5, 0.25–0.58 % of the fused poses fell
/// outside the 99.7 % ellipse (NEES 2.66–2.74); with 1.75, 0.25–0.50 % (NEES
/// 2.57–2.64); with 2, 0.17–0.50 % (NEES 2.49–2.54), but the demo floor's
/// stated σ then exceeds its RMSE by more than tests/gb_model.rs allows
/// (pessimistic). The tail, not the mean, sets it: a few stations' faces are
/// off by more than the rest.
const FACE_END_POINTS: f64 = 1.75;

/// The covariance a per-face model error adds: the points of one face do not
/// err independently where the face ends (a corner's points matched to the
/// neighbouring face, a short face's ends, the beams that graze it), they
/// share an offset b_f along its normal. Its size does not shrink with the
/// face's length: about c points' worth of σ at the ends, so the face's mean
/// is off by b_f ≈ c σ_f / N_f (σ_f the face's mean residual σ, N_f its
/// points). Through the least squares, δ = H⁻¹ Σ_f g_f b_f with
/// g_f = Σ_{i∈f} wᵢ Jᵢ, so the pose gains H⁻¹ (Σ_f g_f g_fᵀ E[b_f²]) H⁻¹:
/// about c²/N_f of the face's noise share, negligible for a long wall (N_f
/// in the thousands), a sixth for a column's 20-point face. Without it,
/// sites rich in columns had 1.1 % of their gb-model poses outside the
/// 99.7 % ellipse, all sites 0.67 % (tests/random_sites.rs).
fn face_bias_covariance(
    matches: &[Match],
    h: &Matrix3<f64>,
    (_, _, th): (f64, f64, f64),
    length: f64,
) -> Matrix3<f64> {
    let c = FACE_END_POINTS;
    let (s, co) = th.sin_cos();
    // (face, Σ w J, Σ 1/ml (the residual variances), points).
    // The matches come in scan order, a face's in a few runs: summed run by
    // run, then the runs of one face merged (sorting the runs, not the points).
    let mut per: Vec<(usize, Vector3<f64>, f64, usize)> = Vec::new();
    for m in matches.iter().filter(|m| m.weight > 0.0) {
        let j = Vector3::new(m.u[2], m.u[3], -s * m.u[0] + co * m.u[1]);
        match per.last_mut() {
            Some(f) if f.0 == m.face as usize => {
                f.1 += j * m.weight;
                f.2 += 1.0 / m.ml;
                f.3 += 1;
            }
            _ => per.push((m.face as usize, j * m.weight, 1.0 / m.ml, 1)),
        }
    }
    per.sort_by_key(|f| f.0);
    per.dedup_by(|run, kept| {
        let same = run.0 == kept.0;
        if same {
            kept.1 += run.1;
            kept.2 += run.2;
            kept.3 += run.3;
        }
        same
    });
    let mut b = Matrix3::zeros();
    for (_, g, var_sum, n) in per {
        let n = n as f64;
        let var_b = c * c * (var_sum / n) / (n * n);
        b += g * g.transpose() * var_b;
    }
    let hp = pseudo_inverse(h, length);
    hp * b * hp
}

/// H⁻¹ in the constrained subspace (zero along directions H leaves free).
pub(crate) fn pseudo_inverse(h: &Matrix3<f64>, length: f64) -> Matrix3<f64> {
    let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / length));
    let hs = d * h * d;
    d * well_conditioned_inverse(&hs).unwrap_or_else(|| truncated_inverse(&hs)) * d
}

/// Σ v vᵀ / λ over the eigen-directions of `h` with λ above 1e-9 of the largest.
fn truncated_inverse(h: &Matrix3<f64>) -> Matrix3<f64> {
    let eig = h.symmetric_eigen();
    let max = eig.eigenvalues.max().max(f64::MIN_POSITIVE);
    let mut p = Matrix3::zeros();
    for i in 0..3 {
        let l = eig.eigenvalues[i];
        if l > max * 1e-9 {
            let v: Vector3<f64> = eig.eigenvectors.column(i).into();
            p += v * v.transpose() / l;
        }
    }
    p
}

/// `h⁻¹` for a symmetric positive semi-definite `h` when no eigenvalue of it
/// is below 1e-9 of the largest (the truncation's threshold), so that the
/// truncated inverse is the plain one; `None` when that is not proven (then
/// the eigen decomposition decides). λ_min = det / (λ_a λ_b) ≥ det / tr²
/// and λ_max ≤ tr, so det > 1e-9 tr³ proves it, and that far above zero the
/// determinant's rounding (~1e-15 tr³) cannot fake it. The closed-form
/// 3 × 3 inverse then costs a tenth of the eigen decomposition.
fn well_conditioned_inverse(h: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let t = h.trace();
    (t > 0.0 && t.is_finite() && h.determinant() > 1e-9 * t * t * t)
        .then(|| h.try_inverse())
        .flatten()
}

/// Gauss–Newton on fixed weights from the moments, to the step tolerances (true)
/// or the iteration limit (false).
fn gauss_newton(
    m: &Moments,
    (x, y, th): (&mut f64, &mut f64, &mut f64),
    gate: f64,
    mean_range: f64,
    params: &PointToLineParams,
    iterations: &mut usize,
) -> bool {
    while *iterations < params.max_iterations {
        let (h, g) = normal_equations(m, *x, *y, *th);
        let mut step = -solve_truncated(&h, &g, mean_range);
        // A trust region: one step never moves further than the gate or turns more
        // than a few degrees, so a poor association cannot throw the pose away.
        let (dt, dr) = (Vec2::new(step.x, step.y).norm(), step.z.abs());
        let shrink = (gate / dt.max(1e-300))
            .min(MAX_ROTATION_STEP / dr.max(1e-300))
            .min(1.0);
        step *= shrink;
        *iterations += 1;
        *x += step.x;
        *y += step.y;
        *th = wrap_angle(*th + step.z);
        if Vec2::new(step.x, step.y).norm() < params.tol_translation_m
            && step.z.abs() < params.tol_rotation_rad
        {
            return true;
        }
    }
    false
}

/// Sets every match's weight at pose `v`: 0 outside the gate (across or past the
/// end of the face), else ML × Huber
/// on the residual in units of its own σ. Returns the matches inside the gate.
fn reweight(matches: &mut [Match], v: &[f64; 5], gate: f64, params: &PointToLineParams) -> usize {
    let mut inliers = 0;
    let k2 = params.huber_k * params.huber_k;
    let gate2 = gate * gate;
    for mt in matches.iter_mut() {
        let r = mt.residual(v).abs();
        mt.weight = if r > gate || mt.beyond2 > gate2 {
            0.0
        } else {
            inliers += 1;
            let z2 = r * r * mt.ml;
            if z2 <= k2 {
                mt.ml
            } else {
                mt.ml * params.huber_k / z2.sqrt()
            }
        };
    }
    inliers
}

/// 6 × 1.4826 × the median |residual| of the matches inside the gate, clamped
/// to [min_gate, initial_gate]. The median is taken over at most ~512 of them
/// (every k-th): a scale estimate, not worth a full selection per pass.
fn robust_gate(
    matches: &[Match],
    v: &[f64; 5],
    params: &PointToLineParams,
    abs: &mut Vec<f64>,
) -> f64 {
    let stride = (matches.len() / 512).max(1);
    abs.clear();
    abs.extend(
        matches
            .iter()
            .step_by(stride)
            .filter(|mt| mt.weight > 0.0)
            .map(|mt| mt.residual(v).abs()),
    );
    if abs.is_empty() {
        return params.initial_gate_m;
    }
    let mid = abs.len() / 2;
    let median = *abs.select_nth_unstable_by(mid, f64::total_cmp).1;
    (6.0 * 1.4826 * median).clamp(params.min_gate_m, params.initial_gate_m)
}

/// What one association's Gauss–Newton steps need, from one pass over its
/// matches: M = Σ w u uᵀ (see [`Match`]) and L = Σ w κ u₀,₁ uᵀ.
///
/// The range noise moves a point along its beam: across its face (the
/// residual) and along it at once, so the rotation's lever at the point,
/// n·(R p)⊥, is correlated with the residual, and every face seen at a
/// slant biases the heading and, through it, the position (errors in
/// variables). Where the beam crosses the face's line, κ R p, carries no
/// range noise: the gradient takes its lever there (L). The Hessian keeps
/// the point's (M): they differ by r/ρ, which moves the steps, not where
/// they end.
struct Moments {
    m: [[f64; 5]; 5],
    lever: [[f64; 5]; 2],
}

/// [`Moments`] of the weighted matches, M's 15 distinct entries accumulated
/// unrolled (the loop nest with bounds checks cost twice as much); L only
/// with `lever` (the passes over every point: κ = 1 on the others).
fn moments(matches: &[Match], lever: bool) -> Moments {
    let mut a = [0.0f64; 15];
    let mut l = [0.0f64; 10];
    for mt in matches.iter().filter(|mt| mt.weight > 0.0) {
        let [u0, u1, u2, u3, u4] = mt.u;
        let w = mt.weight;
        let (w0, w1, w2, w3, w4) = (w * u0, w * u1, w * u2, w * u3, w * u4);
        a[0] += w0 * u0;
        a[1] += w0 * u1;
        a[2] += w0 * u2;
        a[3] += w0 * u3;
        a[4] += w0 * u4;
        a[5] += w1 * u1;
        a[6] += w1 * u2;
        a[7] += w1 * u3;
        a[8] += w1 * u4;
        a[9] += w2 * u2;
        a[10] += w2 * u3;
        a[11] += w2 * u4;
        a[12] += w3 * u3;
        a[13] += w3 * u4;
        a[14] += w4 * u4;
        if !lever {
            continue;
        }
        let (k0, k1) = (mt.kappa * w0, mt.kappa * w1);
        l[0] += k0 * u0;
        l[1] += k0 * u1;
        l[2] += k0 * u2;
        l[3] += k0 * u3;
        l[4] += k0 * u4;
        l[5] += k1 * u0;
        l[6] += k1 * u1;
        l[7] += k1 * u2;
        l[8] += k1 * u3;
        l[9] += k1 * u4;
    }
    let m = [
        [a[0], a[1], a[2], a[3], a[4]],
        [a[1], a[5], a[6], a[7], a[8]],
        [a[2], a[6], a[9], a[10], a[11]],
        [a[3], a[7], a[10], a[12], a[13]],
        [a[4], a[8], a[11], a[13], a[14]],
    ];
    // κ = 1 throughout: L is M's first two rows.
    let lever = if lever {
        [
            [l[0], l[1], l[2], l[3], l[4]],
            [l[5], l[6], l[7], l[8], l[9]],
        ]
    } else {
        [m[0], m[1]]
    };
    Moments { m, lever }
}

/// vᵀ M v = Σ w r².
fn quadratic(m: &[[f64; 5]; 5], v: &[f64; 5]) -> f64 {
    (0..5)
        .map(|i| v[i] * (0..5).map(|j| m[i][j] * v[j]).sum::<f64>())
        .sum()
}

/// H = Σ w JᵀJ and g = Σ w r J at (x, y, θ), from the moments: the Jacobian
/// is J = A u with rows (0,0,1,0,0), (0,0,0,1,0), (−sin θ, cos θ, 0,0,0), so
/// H = A M Aᵀ and g = A M v, but for g's heading row, whose lever is the
/// beam's crossing (L, see [`Moments`]).
fn normal_equations(mom: &Moments, x: f64, y: f64, th: f64) -> (Matrix3<f64>, Vector3<f64>) {
    let m = &mom.m;
    let v = pose_vector(x, y, th);
    let (c, s) = (v[0], v[1]);
    let a = [
        [0.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0, 0.0],
        [-s, c, 0.0, 0.0, 0.0],
    ];
    // AM (3×5).
    let mut am = [[0.0; 5]; 3];
    for r in 0..3 {
        for j in 0..5 {
            am[r][j] = (0..5).map(|k| a[r][k] * m[k][j]).sum();
        }
    }
    let mut h = Matrix3::zeros();
    let mut g = Vector3::zeros();
    for r in 0..3 {
        for q in 0..3 {
            h[(r, q)] = (0..5).map(|k| am[r][k] * a[q][k]).sum();
        }
        g[r] = (0..5).map(|k| am[r][k] * v[k]).sum();
    }
    let l = &mom.lever;
    g[2] = (0..5).map(|k| (-s * l[0][k] + c * l[1][k]) * v[k]).sum();
    (h, g)
}

/// The scan points with their beam and the direction of the scan line there,
/// from a principal-axis fit over the neighbours within `half_span` (so that
/// range noise, not beam spacing, sets the baseline); zero where the
/// neighbourhood is not a line (a corner, clutter, a break in the scan), and the
/// normal check then passes, into `out` (`pre` is scratch). Returns the sum of
/// the ranges.
///
/// The window sums come from prefix sums, so each fit is O(1) after the
/// window is found; the window slides with the point (two pointers): along a
/// line the points near pᵢ are a run that moves forward with i, so each bound
/// moves O(1) steps per point on average.
fn scan_points(
    points: &[Point],
    half_span: f64,
    max_gap: f64,
    sin2_max_normal: f64,
    pre: &mut Vec<[f64; 5]>,
    out: &mut Vec<ScanPoint>,
) -> f64 {
    let n = points.len();
    out.clear();
    pre.clear();
    let mut range_sum = 0.0;
    if n == 0 {
        return range_sum;
    }
    // Prefix sums of x, y, x², xy, y² about the first point (smaller numbers,
    // less cancellation in the differences).
    let o = points[0].coords;
    let mut acc = [0.0f64; 5];
    pre.push(acc);
    for p in points {
        let d = p.coords - o;
        acc[0] += d.x;
        acc[1] += d.y;
        acc[2] += d.x * d.x;
        acc[3] += d.x * d.y;
        acc[4] += d.y * d.y;
        pre.push(acc);
    }
    let (span2, gap2) = (half_span * half_span, max_gap * max_gap);
    // A window edge within rounding of half_span is immaterial: plain comparison.
    let near = |a: &Point, b: &Point| (a - b).norm_squared() <= span2;
    // The unbroken run [run_start, run_end) holding i: found once per run.
    let run_end_from = |start: usize| {
        let mut e = start + 1;
        while e < n && (points[e] - points[e - 1]).norm_squared() < gap2 {
            e += 1;
        }
        e
    };
    let (mut lo, mut hi) = (0usize, 0usize);
    let mut run_end = run_end_from(0);
    for (i, c) in points.iter().enumerate() {
        if i == run_end {
            run_end = run_end_from(i);
            (lo, hi) = (i, i);
        }
        while lo < i && !near(&points[lo], c) {
            lo += 1;
        }
        hi = hi.max(i);
        while hi > i && !near(&points[hi], c) {
            hi -= 1;
        }
        while hi + 1 < run_end && near(&points[hi + 1], c) {
            hi += 1;
        }
        let k = hi + 1 - lo;
        let (a, b) = (&pre[lo], &pre[hi + 1]);
        let kf = k as f64;
        let s: [f64; 5] = std::array::from_fn(|j| b[j] - a[j]);
        // k × the scatter matrix (the axis does not depend on the scale): no division.
        let axis = if k < 5 {
            None
        } else {
            principal_axis(
                kf * s[2] - s[0] * s[0],
                kf * s[3] - s[0] * s[1],
                kf * s[4] - s[1] * s[1],
            )
        };
        let (tangent, tangent_limit2) = axis.map_or((Vec2::zeros(), 0.0), |v| {
            (v, sin2_max_normal * v.norm_squared())
        });
        let r = c.coords.norm();
        range_sum += r;
        out.push(ScanPoint {
            p: c.coords,
            inv_range: 1.0 / r.max(1e-12),
            tangent,
            tangent_limit2,
        });
    }
    range_sum
}

/// Per scan point (scan order), the direction of the local scan line (not
/// normalised; zero where the neighbourhood is not a line) and the limit on
/// (n·tangent)² for a face of normal n to run along it: the check
/// [`register_points_to_lines`] makes, for other matchers of the same scan.
pub(crate) fn scan_tangents(points: &[Point], sigma_m: f64) -> Vec<(Vec2, f64)> {
    let sin_max = PointToLineParams::default().max_normal_angle_rad.sin();
    let (mut pre, mut out) = (Vec::new(), Vec::new());
    scan_points(
        points,
        (5.0 * sigma_m).max(0.03),
        0.1,
        sin_max * sin_max,
        &mut pre,
        &mut out,
    );
    out.into_iter()
        .map(|sp| (sp.tangent, sp.tangent_limit2))
        .collect()
}

/// The principal axis (not normalised) of a scatter matrix [[sxx, sxy], [sxy, syy]]
/// that is a line: the minor eigenvalue at most a quarter of the major one.
fn principal_axis(sxx: f64, sxy: f64, syy: f64) -> Option<Vec2> {
    let tr = sxx + syy;
    let disc2 = (sxx - syy).powi(2) + 4.0 * sxy * sxy;
    // l2 ≤ l1/4 with l1,2 = (tr ± disc)/2 ⟺ disc ≥ 0.6 tr: decided before the root.
    if !(tr > 0.0 && disc2 >= 0.36 * tr * tr) {
        return None;
    }
    let l1 = 0.5 * (tr + disc2.sqrt());
    // The eigenvector of l1, from the better-conditioned row of (S − l1 I).
    let v = if sxx >= syy {
        Vec2::new(l1 - syy, sxy)
    } else {
        Vec2::new(sxy, l1 - sxx)
    };
    (v.norm_squared() > 0.0).then_some(v)
}

/// Matches every `stride`-th point to its nearest acceptable face at pose (x, y, θ) and
/// writes the residual coefficients and base weights of each match within the
/// initial gate to `out` (the adaptive gate and Huber act in [`reweight`]).
/// `facing` is scratch space (one flag per segment); `lookups` counts the grid
/// lookups and the candidate segments they measured.
#[allow(clippy::too_many_arguments)]
fn collect_matches(
    scan: &[ScanPoint],
    stride: usize,
    grid: &SegmentGrid,
    (x, y, th): (f64, f64, f64),
    params: &PointToLineParams,
    (facing, ends): (&mut Vec<bool>, &mut [u8]),
    out: &mut Vec<Match>,
    lookups: &mut (usize, usize),
) {
    let joint_margin2 = (JOINT_MARGIN_SIGMAS * params.sigma_m).powi(2);
    out.clear();
    let (s, c) = th.sin_cos();
    let rot = |v: Vec2| Vec2::new(c * v.x - s * v.y, s * v.x + c * v.y);
    let sensor = Point::new(x, y);
    let inv_sigma2 = 1.0 / (params.sigma_m * params.sigma_m);
    let min_cos = params.min_cos_incidence;
    // Which faces are seen from the sensor side depends on the pose only: once per
    // pass, not once per point and candidate.
    let enclosing = grid.enclosing(&sensor);
    facing.clear();
    facing.extend(grid.segments().iter().map(|seg| {
        let side = sensor - seg.segment.a;
        match seg.front(&enclosing) {
            Some(o) => o.dot(&side) > 1e-9,
            None => seg.normal.dot(&side).abs() > 1e-9,
        }
    }));
    for sp in scan.iter().step_by(stride) {
        let rp = rot(sp.p);
        let w = Point::new(x + rp.x, y + rp.y);
        let beam = rp * sp.inv_range;
        let tangent = rot(sp.tangent);
        let limit2 = sp.tangent_limit2;
        let accept = |k: usize| {
            // The face must be seen from the sensor side, not grazing, run
            // along the local scan line, and not lie behind a face the beam
            // crosses first.
            let n = grid.hot(k).normal;
            let along = n.dot(&tangent);
            facing[k]
                && n.dot(&beam).abs() >= min_cos
                && along * along <= limit2
                && !grid.screened(k, &sensor, &w)
        };
        lookups.0 += 1;
        let Some((k, d2)) = grid.nearest_by_index_counted(&w, accept, &mut lookups.1) else {
            continue;
        };
        let seg = grid.hot(k);
        let n = seg.normal;
        let r = n.dot(&(w - seg.a));
        if r.abs() > params.initial_gate_m {
            continue;
        }
        let cos2 = n.dot(&beam).powi(2).max(params.weight_cos2_floor);
        // On the passes over every point (the answer's), the rotation's
        // lever, the past-the-end check and the joints are taken where the
        // beam crosses the face's line, κ R p with n·(κ R p) = n·(a − t)
        // (the incidence limit keeps n·R p away from 0). The coarse passes
        // only walk the pose in and take the point as it is: their residual
        // still holds the pose's error, and a κ from it slowed the
        // convergence (seed g: 12 iterations where 9 had done).
        let (kappa, beyond2) = if stride == 1 {
            let den = n.dot(&rp);
            let kappa = if den.abs() > 1e-9 {
                (1.0 - r / den).clamp(0.5, 1.5)
            } else {
                1.0
            };
            // The point's own foot moves along the face with the range
            // noise: choosing points by it near an end would bias that end.
            let q = sensor + rp * kappa;
            let t = (q - seg.a).dot(&seg.d) * seg.inv_l2;
            // Near a joint with another structure a point cannot tell which
            // face it is on: the range noise carries it across the corner.
            let e = match ends[k] {
                0 => {
                    ends[k] = ENDS_KNOWN | grid.ends_meeting(k, |_| false);
                    ends[k]
                }
                e => e,
            };
            // Within the margin of an end, in shares of the face's length
            // and squared (no root per point): s < m/|d| ⇔ s < 0 or s² < m²/|d|².
            let near = |s: f64| s < 0.0 || s * s < joint_margin2 * seg.inv_l2;
            if (e & 1 != 0 && near(t)) || (e & 2 != 0 && near(1.0 - t)) {
                continue;
            }
            let past = (-t).max(t - 1.0).max(0.0);
            (kappa, past * past * seg.d.norm_squared())
        } else {
            (1.0, (d2 - r * r).max(0.0))
        };
        let p = sp.p;
        out.push(Match {
            u: [
                n.x * p.x + n.y * p.y,
                n.y * p.x - n.x * p.y,
                n.x,
                n.y,
                n.dot(&seg.a.coords),
            ],
            ml: inv_sigma2 / cos2,
            beyond2,
            weight: 0.0,
            kappa,
            owner: seg.owner as u32,
            face: k as u32,
        });
    }
}

/// Solves H δ = g in the well-constrained subspace only: eigen-directions whose
/// information is negligible keep the prior (δ = 0 there).
fn solve_truncated(h: &Matrix3<f64>, g: &Vector3<f64>, length: f64) -> Vector3<f64> {
    pseudo_inverse(h, length) * g
}

/// Covariance (pseudo-inverse in the constrained subspace, a large variance
/// along unconstrained directions) and the list of weak directions.
pub(crate) fn covariance_and_degeneracy(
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

fn owner_stats(matches: &[Match], v: &[f64; 5]) -> Vec<OwnerResidual> {
    let owners = matches
        .iter()
        .map(|m| m.owner as usize + 1)
        .max()
        .unwrap_or(0);
    // Indexed by owner (few structures): no map, one allocation.
    let mut by = vec![(0usize, 0.0f64, 0.0f64); owners];
    for m in matches.iter().filter(|m| m.weight > 0.0) {
        let r = m.residual(v);
        let e = &mut by[m.owner as usize];
        e.0 += 1;
        e.1 += r;
        e.2 += r * r;
    }
    by.into_iter()
        .enumerate()
        .filter(|(_, e)| e.0 > 0)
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

    /// The closed-form inverse is taken only where the truncation keeps
    /// every direction, and there it is the eigen decomposition's.
    #[test]
    fn the_fast_inverse_is_the_truncated_one_where_it_is_taken() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut taken, mut refused) = (0, 0);
        for case in 0..3000 {
            let q = nalgebra::Rotation3::from_scaled_axis(Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            ));
            // Eigenvalues from 1e4 down to 1e-14 of it, some exactly zero.
            let l = Vector3::from_fn(|_, _| match rng.random_range(0..10) {
                0 => 0.0,
                _ => 1e4 * 10f64.powf(-rng.random_range(0.0..18.0)),
            });
            let h = q.matrix() * Matrix3::from_diagonal(&l) * q.matrix().transpose();
            let want = truncated_inverse(&h);
            match well_conditioned_inverse(&h) {
                Some(inv) => {
                    taken += 1;
                    let rel = (inv - want).norm() / want.norm();
                    assert!(rel < 1e-6, "{case}: {l:?}: {rel}");
                    assert!(l.min() > 1e-9 * l.max(), "{case}: {l:?} taken");
                }
                None => refused += 1,
            }
        }
        assert!(
            taken > 300 && refused > 300,
            "{taken} taken, {refused} refused"
        );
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
