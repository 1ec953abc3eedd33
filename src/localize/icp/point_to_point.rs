//! The paper's point-to-point ICP (§3.2.1, eqs. 13–21): nearest-neighbour
//! pairs, centroids removed, the rotation from the SVD of the cross-covariance,
//! the translation from the centroids. Used scan-to-scan between adjacent
//! stations (`all-icp`, `all-kdt-icp`, `gb-kdt-icp`).

use crate::geom::{Point, Pose, Vec2, pose, wrap_angle};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Rotation2, Vector3};

/// How nearest neighbours are found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NeighbourSearch {
    /// Every target point is tried (`all-icp`).
    BruteForce,
    /// A kd-tree over the target (`*-kdt-icp`): kiddo's immutable tree, which
    /// copes with the many equal coordinates of straight CAD walls.
    KdTree,
}

/// Knobs of the point-to-point ICP.
#[derive(Clone, Debug, PartialEq)]
pub struct PointToPointParams {
    /// Pairs farther apart than this are not used, metres (the first gate).
    pub max_pair_distance_m: f64,
    /// The gate shrinks to three median pair distances, but not below this, metres.
    pub min_pair_distance_m: f64,
    /// Iteration limit (point-to-point converges linearly: ~30 iterations).
    pub max_iterations: usize,
    /// Stop when the translation step is below this, metres ...
    pub tol_translation_m: f64,
    /// ... and the rotation step below this, radians.
    pub tol_rotation_rad: f64,
    /// Neighbour search.
    pub search: NeighbourSearch,
    /// Anderson acceleration (AA-ICP, Pavlov et al., ICRA 2018): each new
    /// iterate mixes the last few closed-form steps so that they extrapolate
    /// along the way the iterates creep. Point-to-point ICP on noisy scans
    /// creeps along the walls by a few per cent of the remaining error per
    /// iteration (40–50 iterations on every point of the seed site;
    /// accelerated, 12–26; on downsampled clouds as well, 6–17).
    /// A jump that ends with a higher error than the plain step would have
    /// is taken back (one nearest-neighbour pass lost), so the answer is still
    /// a fixed point of the paper's iteration (eqs. 13–21), as near the truth
    /// as the plain run's: the fixed points along a wall lie within a
    /// fraction of a millimetre of each other. `false` runs the iteration as
    /// the paper has it.
    pub accelerate: bool,
    /// Source downsampling, metres (0 = every point): the first return in
    /// each voxel of this size is kept (KISS-ICP's rule). A wall beside the
    /// robot carries a point every 1.5 mm (0.17° at 0.5 m), a neighbour
    /// search each: kept, it outweighs the whole room in both time and pull.
    /// Points are kept as measured, so a wall's end stays where it was seen.
    pub source_voxel_m: f64,
    /// Target downsampling, metres (0 = every point): the centroid of each
    /// voxel of this size. In a dense noisy target the nearest neighbour is
    /// nearly any point of the noise band, so point-to-point ICP creeps (a
    /// few per cent of the remaining error per iteration); a voxel's
    /// centroid lies within σ/√m of the wall, and the pull is back.
    pub target_voxel_m: f64,
}

impl Default for PointToPointParams {
    /// The defaults, downsampled for the paper's lidar (10 mm range noise).
    fn default() -> Self {
        PointToPointParams::for_range_noise(0.010)
    }
}

impl PointToPointParams {
    /// The defaults with the voxels set for a lidar of range noise `sigma_m`:
    /// source ¾σ, target 2σ (σ = 0: no downsampling). Measured on the seed
    /// site (40 seeded runs, 30 mm / 1° priors): ¾σ keeps gb-kdt-icp within
    /// about a millimetre and 0.1° of its accuracy on every point, and 1σ
    /// cost it a further 0.25° at e, where one plate is all it sees; a 2σ
    /// target averages the noise band down to a line.
    pub fn for_range_noise(sigma_m: f64) -> Self {
        let sigma = if sigma_m.is_finite() {
            sigma_m.max(0.0)
        } else {
            0.0
        };
        PointToPointParams {
            max_pair_distance_m: 0.3,
            min_pair_distance_m: 0.05,
            max_iterations: 50,
            tol_translation_m: 1e-6,
            tol_rotation_rad: 1e-7,
            search: NeighbourSearch::KdTree,
            accelerate: true,
            source_voxel_m: 0.75 * sigma,
            target_voxel_m: 2.0 * sigma,
        }
    }
}

/// The result of a point-to-point registration.
#[derive(Clone, Debug)]
pub struct PointRegistration {
    /// Estimated `target_from_source` (with a world-frame target: `world_from_robot`).
    pub pose: Pose,
    /// Iterations run.
    pub iterations: usize,
    /// True when the step fell below the tolerances.
    pub converged: bool,
    /// Nearest-neighbour passes over the source: one per iteration, one per
    /// accelerated jump taken back, and the final pairing.
    pub searches: usize,
    /// Mean nearest-neighbour distance of the final pairs, metres: the paper's V_s,m (eq. 25).
    pub mean_pair_distance: f64,
    /// RMS pair distance, metres.
    pub rms_pair_distance: f64,
    /// Pairs used in the last iteration.
    pub pairs: usize,
    /// Source and target points matched, after downsampling.
    pub kept: (usize, usize),
    /// Covariance of (x, y, θ) from the final pairs, each constraining the pose
    /// only across the target's local surface (its normal from neighbouring
    /// target points): a point-to-point Hessian would claim a straight wall
    /// fixes the slide along it. Optimistic still: neighbouring scan points are
    /// not independent samples.
    pub covariance: Matrix3<f64>,
    /// Pose directions the matched structure does not constrain (e.g. one
    /// straight wall in both scans): the pose along them is a guess.
    pub degenerate: usize,
}

/// Why a point-to-point registration produced nothing.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum PointIcpError {
    /// Too few pairs within the distance limit.
    #[error("only {0} point pairs within the distance limit (need at least 3)")]
    TooFewPairs(usize),
    /// A cloud is empty or the prior is not finite.
    #[error("{0}")]
    BadInput(&'static str),
}

const ONE: std::num::NonZeroUsize = std::num::NonZeroUsize::MIN;

enum Search<'a> {
    Brute(&'a [Point]),
    Tree(ImmutableKdTree<f64, 2>, &'a [Point]),
}

impl<'a> Search<'a> {
    /// The search over `target` that `kind` names.
    fn new(target: &'a [Point], kind: NeighbourSearch) -> Result<Search<'a>, PointIcpError> {
        Ok(match kind {
            NeighbourSearch::BruteForce => Search::Brute(target),
            NeighbourSearch::KdTree => {
                let flat: Vec<[f64; 2]> = target.iter().map(|p| [p.x, p.y]).collect();
                let tree = ImmutableKdTree::new_from_slice(&flat).map_err(|_| {
                    PointIcpError::BadInput("cannot build a kd-tree over the target")
                })?;
                Search::Tree(tree, target)
            }
        })
    }

    /// The nearest target point within `sqrt(max_d2)` of `p`: its index and
    /// squared distance. With `bounded` the tree search stops at the gate: a
    /// point with no partner near (structure the other scan never saw) is
    /// given up early instead of searched for across the whole cloud. Without
    /// it, the unbounded search (no result allocation) is the cheaper one for
    /// a point that has a partner near. Both give the same answer.
    fn nearest_within(&self, p: &Point, max_d2: f64, bounded: bool) -> Option<(usize, f64)> {
        match self {
            Search::Brute(t) => {
                let (i, d2) = t
                    .iter()
                    .enumerate()
                    .map(|(i, q)| (i, (q - p).norm_squared()))
                    .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
                (d2 <= max_d2).then_some((i, d2))
            }
            Search::Tree(tree, _) if bounded => tree
                .query(&[p.x, p.y])
                .nearest_n::<SquaredEuclidean<f64>>(ONE)
                .within(max_d2)
                .execute()
                .first()
                .map(|n| (n.item as usize, n.distance)),
            Search::Tree(tree, _) => {
                let n = tree
                    .query(&[p.x, p.y])
                    .nearest_one::<SquaredEuclidean<f64>>()
                    .execute();
                (n.distance <= max_d2).then_some((n.item as usize, n.distance))
            }
        }
    }

    fn point(&self, i: usize) -> Point {
        match self {
            Search::Brute(t) | Search::Tree(_, t) => t[i],
        }
    }
}

/// Registers `source` (e.g. the current scan, robot frame) to `target` (e.g. the
/// previous scan in the world frame) from `prior`.
pub fn register_points_to_points(
    source: &[Point],
    target: &[Point],
    prior: &Pose,
    params: &PointToPointParams,
) -> Result<PointRegistration, PointIcpError> {
    if source.len() < 3 || target.len() < 3 {
        return Err(PointIcpError::BadInput(
            "a point cloud has fewer than 3 points",
        ));
    }
    let (mut x, mut y, mut th) = (
        prior.translation.x,
        prior.translation.y,
        prior.rotation.angle(),
    );
    if !(x.is_finite() && y.is_finite() && th.is_finite()) {
        return Err(PointIcpError::BadInput("the prior pose is not finite"));
    }
    let source = downsampled(source, params.source_voxel_m, first_per_voxel);
    let target = downsampled(target, params.target_voxel_m, voxel_centroids);
    let (source, target) = (&source[..], &target[..]);
    let search = Search::new(target, params.search)?;
    let mut max_d2 = params.max_pair_distance_m.powi(2);
    let mut pairing = Pairing::new(source.len());
    let mut anderson = Anderson::new(source);
    // After a jump: the plain step's state and error, to fall back on.
    let mut fallback: Option<([f64; 3], f64)> = None;
    let mut iterations = 0;
    let mut searches = 0;
    let mut converged = false;
    loop {
        searches += 1;
        let cur = pose(x, y, th);
        pairing.pass(source, &search, &cur, max_d2);
        if let Some((plain, e_plain)) = fallback.take()
            && gated_error(pairing.d2s.iter().copied(), source.len(), max_d2) > e_plain
        {
            // The jump did worse than the plain step would have: take that.
            [x, y, th] = plain;
            anderson.reset();
            continue;
        }
        let pairs = &pairing.pairs;
        if pairs.len() >= 3 {
            max_d2 = adapted_gate(&mut pairing.d2s, max_d2, params);
        }
        if pairs.len() < 3 {
            return Err(PointIcpError::TooFewPairs(pairs.len()));
        }
        if converged || iterations == params.max_iterations {
            break;
        }
        let (r, t) = closed_form_step(pairs);
        iterations += 1;
        let new_th = r.angle();
        let (dx, dy, dth) = (t.x - x, t.y - y, wrap_angle(new_th - th));
        x = t.x;
        y = t.y;
        th = wrap_angle(new_th);
        converged = Vec2::new(dx, dy).norm() < params.tol_translation_m
            && dth.abs() < params.tol_rotation_rad;
        if params.accelerate && !converged {
            let u = [cur.translation.x, cur.translation.y, cur.rotation.angle()];
            if let Some(next) = anderson.next(u, [x, y, th]) {
                // The plain step's error, on this iteration's pairs and gate:
                // the fresh pairs at the plain step could only do better.
                let plain = pose(x, y, th);
                let d2 = pairs.iter().map(|(s, q)| (plain * s - q).norm_squared());
                fallback = Some(([x, y, th], gated_error(d2, source.len(), max_d2)));
                [x, y, th] = [next[0], next[1], wrap_angle(next[2])];
            }
        }
    }
    Ok(registration(
        &pairing,
        (source, target),
        pose(x, y, th),
        (iterations, converged, searches),
    ))
}

/// `points` downsampled by `keep` at voxels of `voxel_m` (0: every point).
fn downsampled(
    points: &[Point],
    voxel_m: f64,
    keep: fn(&[Point], f64) -> Vec<Point>,
) -> std::borrow::Cow<'_, [Point]> {
    if voxel_m > 0.0 {
        std::borrow::Cow::Owned(keep(points, voxel_m))
    } else {
        std::borrow::Cow::Borrowed(points)
    }
}

/// The gate following the pairs (Zhang's adaptive threshold): points of
/// structure the other scan never saw — a wall built since — stop pulling
/// once the matched pairs have come close. Reorders `d2s`.
fn adapted_gate(d2s: &mut [f64], max_d2: f64, params: &PointToPointParams) -> f64 {
    let mid = d2s.len() / 2;
    let med = *d2s.select_nth_unstable_by(mid, f64::total_cmp).1;
    let gate = (3.0 * med.sqrt()).clamp(params.min_pair_distance_m, params.max_pair_distance_m);
    max_d2
        .min(gate * gate)
        .max(params.min_pair_distance_m.powi(2))
}

/// The result at pose `cur` from the final pairing; `counts` are
/// (iterations, converged, searches).
fn registration(
    pairing: &Pairing,
    (source, target): (&[Point], &[Point]),
    cur: Pose,
    (iterations, converged, searches): (usize, bool, usize),
) -> PointRegistration {
    let pairs = &pairing.pairs;
    let dists: Vec<f64> = pairs.iter().map(|(s, q)| (cur * s - q).norm()).collect();
    let n = dists.len() as f64;
    let mean = dists.iter().sum::<f64>() / n;
    let rms = (dists.iter().map(|d| d * d).sum::<f64>() / n).sqrt();
    let (covariance, degenerate) = surface_covariance(pairs, &pairing.paired, target, &cur);
    PointRegistration {
        pose: cur,
        iterations,
        converged,
        searches,
        mean_pair_distance: mean,
        rms_pair_distance: rms,
        pairs: pairs.len(),
        kept: (source.len(), target.len()),
        covariance,
        degenerate,
    }
}

/// One nearest-neighbour pass's pairs, and which source points found none.
struct Pairing {
    /// (source point, its target partner).
    pairs: Vec<(Point, Point)>,
    /// The partner's index in the target, per pair.
    paired: Vec<usize>,
    /// The squared pair distance, per pair.
    d2s: Vec<f64>,
    /// Per source point: no partner in the last pass.
    unpaired: Vec<bool>,
}

impl Pairing {
    fn new(n: usize) -> Pairing {
        Pairing {
            pairs: Vec::with_capacity(n),
            paired: Vec::with_capacity(n),
            d2s: Vec::with_capacity(n),
            unpaired: vec![true; n],
        }
    }

    /// Pairs every source point, placed at `cur`, within `sqrt(max_d2)`.
    fn pass(&mut self, source: &[Point], search: &Search<'_>, cur: &Pose, max_d2: f64) {
        self.pairs.clear();
        self.paired.clear();
        self.d2s.clear();
        for (k, s) in source.iter().enumerate() {
            let w = cur * s;
            // A point unpaired last time (or at the start, from a prior that
            // may be far off) is searched within the gate only.
            let found = search.nearest_within(&w, max_d2, self.unpaired[k]);
            self.unpaired[k] = found.is_none();
            if let Some((i, d2)) = found {
                self.pairs.push((*s, search.point(i)));
                self.paired.push(i);
                self.d2s.push(d2);
            }
        }
    }
}

/// The voxel of side `size` holding `p`.
fn voxel(p: &Point, size: f64) -> (i64, i64) {
    // `as` saturates: a point beyond ±9e18 voxels shares the edge voxel.
    ((p.x / size).floor() as i64, (p.y / size).floor() as i64)
}

/// The first point in each voxel of side `size`, in their order (points
/// that are not finite are left out).
pub fn first_per_voxel(points: &[Point], size: f64) -> Vec<Point> {
    let mut seen = hashbrown::HashSet::with_capacity(points.len());
    points
        .iter()
        .filter(|p| p.coords.iter().all(|v| v.is_finite()) && seen.insert(voxel(p, size)))
        .copied()
        .collect()
}

/// The centroid of the points in each voxel of side `size`, in the order the
/// voxels are first met (a scan's centroids stay in scan order, which the
/// surface normals of the covariance rely on; points that are not finite
/// are left out).
pub fn voxel_centroids(points: &[Point], size: f64) -> Vec<Point> {
    let mut slot = hashbrown::HashMap::with_capacity(points.len());
    let mut sums: Vec<(Vec2, f64)> = Vec::with_capacity(points.len());
    for p in points
        .iter()
        .filter(|p| p.coords.iter().all(|v| v.is_finite()))
    {
        let k = *slot.entry(voxel(p, size)).or_insert_with(|| {
            sums.push((Vec2::zeros(), 0.0));
            sums.len() - 1
        });
        sums[k].0 += p.coords;
        sums[k].1 += 1.0;
    }
    sums.into_iter().map(|(s, n)| Point::from(s / n)).collect()
}

/// The truncated quadratic error that the gated pairing minimizes: the mean
/// over all `n` source points of the squared pair distance, capped at the
/// gate (an unpaired point counts as at the gate).
fn gated_error(d2: impl Iterator<Item = f64>, n: usize, max_d2: f64) -> f64 {
    let (sum, paired) = d2.fold((0.0, 0usize), |(s, k), d| (s + d.min(max_d2), k + 1));
    (sum + n.saturating_sub(paired) as f64 * max_d2) / n.max(1) as f64
}

/// Anderson acceleration of the ICP step u ↦ G(u) on the state (x, y, r·θ),
/// r the source's RMS radius (so a heading step counts as the distance it
/// moves the points): the next iterate is the mix of the last few G(u) whose
/// residuals G(u) − u cancel best (type II, Walker and Ni 2011).
struct Anderson {
    scale: f64,
    /// (u, G(u)) of the last iterates, oldest first, θ unwrapped.
    history: Vec<(Vector3<f64>, Vector3<f64>)>,
}

impl Anderson {
    /// Differences mixed: more than the state's three would be underdetermined.
    const DEPTH: usize = 3;

    fn new(source: &[Point]) -> Anderson {
        let n = source.len().max(1) as f64;
        let c = source.iter().fold(Vec2::zeros(), |a, p| a + p.coords) / n;
        let r2 = source
            .iter()
            .map(|p| (p.coords - c).norm_squared())
            .sum::<f64>()
            / n;
        Anderson {
            scale: r2.sqrt().max(1e-3),
            history: Vec::with_capacity(Self::DEPTH + 1),
        }
    }

    fn reset(&mut self) {
        self.history.clear();
    }

    /// Records the step u → g (x, y, θ); returns the accelerated next
    /// iterate once there is a previous step to mix with.
    fn next(&mut self, u: [f64; 3], g: [f64; 3]) -> Option<[f64; 3]> {
        let s = self.scale;
        // θ unwrapped against the last iterate, so no step crosses ±π.
        let th_u = match self.history.last() {
            Some((last_u, _)) => last_u.z / s + wrap_angle(u[2] - last_u.z / s),
            None => u[2],
        };
        let th_g = th_u + wrap_angle(g[2] - u[2]);
        self.history.push((
            Vector3::new(u[0], u[1], th_u * s),
            Vector3::new(g[0], g[1], th_g * s),
        ));
        if self.history.len() > Self::DEPTH + 1 {
            self.history.remove(0);
        }
        let k = self.history.len();
        if k < 2 {
            return None;
        }
        let f = |i: usize| self.history[i].1 - self.history[i].0;
        // γ = argmin ‖f_k − ΔF γ‖ by the normal equations, lightly damped
        // (successive residuals can be nearly parallel).
        let cols = k - 1;
        let mut df = DMatrix::zeros(3, cols);
        let mut dg = DMatrix::zeros(3, cols);
        for j in 0..cols {
            df.set_column(j, &(f(j + 1) - f(j)));
            dg.set_column(j, &(self.history[j + 1].1 - self.history[j].1));
        }
        let mut a = df.transpose() * &df;
        let damping = 1e-10 * a.trace();
        for j in 0..cols {
            a[(j, j)] += damping;
        }
        let rhs = df.transpose() * DVector::from_column_slice(f(k - 1).as_slice());
        let gamma = a.cholesky()?.solve(&rhs);
        let next = self.history[k - 1].1 - Vector3::from_column_slice((dg * gamma).as_slice());
        next.iter()
            .all(|v| v.is_finite())
            .then(|| [next.x, next.y, next.z / s])
    }
}

/// Eqs. (14)–(20): the optimal rigid transform of paired points in closed form.
/// Returns the rotation and translation mapping source onto target.
fn closed_form_step(pairs: &[(Point, Point)]) -> (Rotation2<f64>, Vec2) {
    let n = pairs.len() as f64;
    // Eq. (14): centroids.
    let s_bar = pairs.iter().fold(Vec2::zeros(), |a, (s, _)| a + s.coords) / n;
    let p_bar = pairs.iter().fold(Vec2::zeros(), |a, (_, p)| a + p.coords) / n;
    // Eq. (19): W = Σ P′ S′ᵀ over centred points.
    let mut w = Matrix2::zeros();
    for (s, p) in pairs {
        w += (p.coords - p_bar) * (s.coords - s_bar).transpose();
    }
    // Eq. (20): R = U Vᵀ from the SVD W = U D Vᵀ, with the reflection case fixed
    // (det = −1 would mirror the scan).
    let svd = w.svd(true, true);
    let rot = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let mut r = u * v_t;
            if r.determinant() < 0.0 {
                let fix = Matrix2::new(1.0, 0.0, 0.0, -1.0);
                r = u * fix * v_t;
            }
            Rotation2::from_matrix_unchecked(r)
        }
        _ => Rotation2::identity(),
    };
    // Eq. (20): t = P̄ − R S̄.
    let t = p_bar - rot * s_bar;
    (rot, t)
}

/// Unit normal of the target's surface at point `i`, from its neighbours in
/// scan order (targets are scans: consecutive points are neighbours on a
/// surface unless a range jump separates them). `None` on isolated points.
fn target_normal(target: &[Point], i: usize) -> Option<Vec2> {
    const HALF_WINDOW: usize = 4;
    const RADIUS_M: f64 = 0.1;
    let c = target[i];
    let lo = i.saturating_sub(HALF_WINDOW);
    let hi = (i + HALF_WINDOW + 1).min(target.len());
    let near: Vec<Vec2> = target[lo..hi]
        .iter()
        .filter(|q| (*q - c).norm() < RADIUS_M)
        .map(|q| q.coords)
        .collect();
    if near.len() < 3 {
        return None;
    }
    let mean = near.iter().sum::<Vec2>() / near.len() as f64;
    let cov = near.iter().fold(Matrix2::zeros(), |a, q| {
        a + (q - mean) * (q - mean).transpose()
    });
    let e = cov.symmetric_eigen();
    let k = if e.eigenvalues[0] <= e.eigenvalues[1] {
        0
    } else {
        1
    };
    let n: Vec2 = e.eigenvectors.column(k).into();
    (n.norm() > 0.5).then_some(n)
}

/// Covariance and weak directions of the final pose: every pair constrains
/// it along the target's normal there (the point-to-plane information), with
/// the variance of the normal residuals.
fn surface_covariance(
    pairs: &[(Point, Point)],
    paired: &[usize],
    target: &[Point],
    cur: &Pose,
) -> (Matrix3<f64>, usize) {
    let mut h = Matrix3::zeros();
    let (mut r2, mut n) = (0.0, 0usize);
    let mut range = 0.0;
    for ((s, q), &i) in pairs.iter().zip(paired) {
        let Some(nrm) = target_normal(target, i) else {
            continue;
        };
        let rs = cur.rotation * s.coords;
        // ∂(n·(R s + t − q))/∂(x, y, θ).
        let j = nalgebra::Vector3::new(nrm.x, nrm.y, nrm.x * -rs.y + nrm.y * rs.x);
        h += j * j.transpose();
        r2 += nrm.dot(&(cur * s - q)).powi(2);
        range += rs.norm();
        n += 1;
    }
    if n < 3 {
        return (Matrix3::from_diagonal_element(1e6), 3);
    }
    let var = (r2 / n as f64).max(1e-12);
    let (cov, weak) =
        super::point_to_line::covariance_and_degeneracy(&h, (range / n as f64).max(0.1), var);
    (cov, weak.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's iteration on every point: what the exactness tests check.
    fn every_point() -> PointToPointParams {
        PointToPointParams {
            source_voxel_m: 0.0,
            target_voxel_m: 0.0,
            ..Default::default()
        }
    }

    fn l_shape() -> Vec<Point> {
        let mut v = Vec::new();
        for i in 0..200 {
            v.push(Point::new(i as f64 * 0.02, 0.0));
            v.push(Point::new(0.0, 0.3 + i as f64 * 0.015));
            v.push(Point::new(4.0, 0.1 + i as f64 * 0.01));
        }
        v
    }

    #[test]
    fn closed_form_recovers_a_known_transform_in_one_step() {
        let src = l_shape();
        let truth = pose(0.3, -0.2, 10f64.to_radians());
        let pairs: Vec<(Point, Point)> = src.iter().map(|s| (*s, truth * s)).collect();
        let (r, t) = closed_form_step(&pairs);
        assert!((r.angle() - 10f64.to_radians()).abs() < 1e-12);
        assert!((t - truth.translation.vector).norm() < 1e-12);
    }

    #[test]
    fn brute_force_and_kdtree_agree_and_recover_small_offsets_exactly() {
        let src = l_shape();
        // Small enough that every nearest neighbour is the true partner.
        let truth = pose(0.002, 0.001, 0.02f64.to_radians());
        let tgt: Vec<Point> = src.iter().map(|s| truth * s).collect();
        for search in [NeighbourSearch::BruteForce, NeighbourSearch::KdTree] {
            let p = PointToPointParams {
                search,
                ..every_point()
            };
            let r = register_points_to_points(&src, &tgt, &Pose::identity(), &p).unwrap();
            assert!(r.converged);
            let err = (r.pose.translation.vector - truth.translation.vector).norm();
            assert!(
                err < 1e-9,
                "{search:?}: {err} m after {} iterations",
                r.iterations
            );
            assert!(r.mean_pair_distance < 1e-9);
        }
    }

    #[test]
    fn larger_offsets_converge_against_a_dense_target() {
        // Against a 1 mm-dense target the nearest neighbour approximates the
        // projection on the line, so sampling no longer creates false minima.
        let src = l_shape();
        let truth = pose(0.05, -0.03, 2f64.to_radians());
        let dense: Vec<Point> = (0..4000)
            .flat_map(|i| {
                let f = i as f64 * 0.001;
                [Point::new(f, 0.0), Point::new(0.0, f), Point::new(4.0, f)]
            })
            .map(|q| truth * q)
            .collect();
        let r = register_points_to_points(
            &src,
            &dense,
            &Pose::identity(),
            &PointToPointParams {
                max_iterations: 200,
                ..every_point()
            },
        )
        .unwrap();
        assert!(
            (r.pose.translation.vector - truth.translation.vector).norm() < 2e-3,
            "{:?}",
            r.pose
        );
        assert!((r.pose.rotation.angle() - 2f64.to_radians()).abs() < 0.05f64.to_radians());
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let p = PointToPointParams::default();
        assert!(register_points_to_points(&[], &l_shape(), &Pose::identity(), &p).is_err());
        let far: Vec<Point> = l_shape()
            .iter()
            .map(|q| q + Vec2::new(100.0, 0.0))
            .collect();
        assert!(matches!(
            register_points_to_points(&l_shape(), &far, &Pose::identity(), &p),
            Err(PointIcpError::TooFewPairs(_))
        ));
    }

    /// Scan-ordered samples of a polyline, `step` apart.
    fn walk(corners: &[Point], step: f64) -> Vec<Point> {
        let mut v = Vec::new();
        for w in corners.windows(2) {
            let d = w[1] - w[0];
            let n = (d.norm() / step) as usize;
            v.extend((0..n).map(|i| w[0] + d * (i as f64 / n as f64)));
        }
        v
    }

    #[test]
    fn one_straight_wall_is_flagged_degenerate_and_a_corner_is_not() {
        let wall = walk(&[Point::new(0.0, 1.0), Point::new(3.0, 1.0)], 0.01);
        let truth = pose(0.003, -0.002, 0.001);
        let tgt: Vec<Point> = wall.iter().map(|s| truth * s).collect();
        let p = PointToPointParams::default();
        let r = register_points_to_points(&wall, &tgt, &Pose::identity(), &p).unwrap();
        assert!(r.degenerate >= 1, "{r:?}");
        let corner = walk(
            &[
                Point::new(0.0, 1.0),
                Point::new(3.0, 1.0),
                Point::new(3.0, -1.0),
            ],
            0.01,
        );
        let tgt: Vec<Point> = corner.iter().map(|s| truth * s).collect();
        let r = register_points_to_points(&corner, &tgt, &Pose::identity(), &p).unwrap();
        assert_eq!(r.degenerate, 0, "{r:?}");
        // The surface covariance is small across the walls.
        assert!(r.covariance[(0, 0)].sqrt() < 0.01 && r.covariance[(1, 1)].sqrt() < 0.01);
    }

    #[test]
    fn a_wall_the_target_never_saw_does_not_pull_once_the_gate_has_shrunk() {
        // The previous scan saw a corner; since then a wall went up 0.12 m
        // inside it. Its points have no partner, and a fixed 0.3 m gate pairs
        // them with the old wall anyway.
        let old = walk(
            &[
                Point::new(-2.0, 2.0),
                Point::new(2.0, 2.0),
                Point::new(2.0, -2.0),
            ],
            0.005,
        );
        let new_wall = walk(&[Point::new(-1.5, 1.88), Point::new(0.5, 1.88)], 0.005);
        let truth = pose(0.004, 0.003, 0.1f64.to_radians());
        let tgt: Vec<Point> = old.iter().map(|s| truth * s).collect();
        let mut src = old.clone();
        src.extend(new_wall);
        let err = |min_gate: f64| {
            let p = PointToPointParams {
                min_pair_distance_m: min_gate,
                max_iterations: 100,
                ..Default::default()
            };
            let r = register_points_to_points(&src, &tgt, &Pose::identity(), &p).unwrap();
            (r.pose.translation.vector - truth.translation.vector).norm()
        };
        let (adaptive, fixed) = (err(0.05), err(0.3));
        assert!(adaptive < 0.002, "adaptive gate: {adaptive} m");
        assert!(fixed > 3.0 * adaptive.max(0.002), "fixed gate: {fixed} m");
    }

    /// A room's walls as two noisy scans of it, sampled at different places
    /// along the walls (σ = 10 mm across them): the case where point-to-point
    /// ICP creeps.
    fn noisy_room(step: f64, phase: f64, seed: u64) -> Vec<Point> {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 0.01).unwrap();
        let corners = [
            (-3.0, -2.0),
            (4.0, -2.0),
            (4.0, 2.5),
            (1.0, 2.5),
            (1.0, 1.5),
        ];
        let mut v = Vec::new();
        for w in corners.windows(2) {
            let (a, b) = (Point::new(w[0].0, w[0].1), Point::new(w[1].0, w[1].1));
            let d = b - a;
            let len = d.norm();
            let n = Vec2::new(-d.y, d.x) / len;
            let mut f = phase * step;
            while f < len {
                v.push(a + d * (f / len) + n * noise.sample(&mut rng));
                f += step;
            }
        }
        v
    }

    /// Two scans of the noisy room `step` apart along the walls, sampled
    /// half a step apart, the second seen from the true pose returned.
    fn noisy_room_pair(step: f64, seeds: (u64, u64)) -> (Vec<Point>, Vec<Point>, Pose) {
        let truth = pose(0.02, -0.015, 0.6f64.to_radians());
        let tgt = noisy_room(step, 0.5, seeds.1)
            .iter()
            .map(|q| truth * q)
            .collect();
        (noisy_room(step, 0.0, seeds.0), tgt, truth)
    }

    /// Position and heading error of a registration against `truth`.
    fn off(r: &PointRegistration, truth: &Pose) -> (f64, f64) {
        (
            (r.pose.translation.vector - truth.translation.vector).norm(),
            wrap_angle(r.pose.rotation.angle() - truth.rotation.angle()).abs(),
        )
    }

    #[test]
    fn acceleration_reaches_the_plain_answer_in_fewer_iterations() {
        let (src, tgt, truth) = noisy_room_pair(0.012, (1, 2));
        let run = |accelerate: bool| {
            let p = PointToPointParams {
                accelerate,
                max_iterations: 200,
                ..every_point()
            };
            register_points_to_points(&src, &tgt, &Pose::identity(), &p).unwrap()
        };
        let (plain, fast) = (run(false), run(true));
        assert!(plain.converged && fast.converged, "{plain:?}\n{fast:?}");
        let dp = (plain.pose.translation.vector - fast.pose.translation.vector).norm();
        let dth = wrap_angle(plain.pose.rotation.angle() - fast.pose.rotation.angle()).abs();
        let ((ep, hp), (ef, hf)) = (off(&plain, &truth), off(&fast, &truth));
        eprintln!(
            "plain {} iterations, {ep:.5} m {:.4}° off; accelerated {} ({} passes), {ef:.5} m {:.4}° off; apart {:.4} mm {:.5}°",
            plain.iterations,
            hp.to_degrees(),
            fast.iterations,
            fast.searches,
            hf.to_degrees(),
            dp * 1e3,
            dth.to_degrees()
        );
        // The iteration's fixed points along the walls lie within a fraction
        // of a millimetre of each other; both runs end near the truth, as far
        // as the noise and the sampling let them.
        assert!(
            dp < 5e-4 && dth < 0.01f64.to_radians(),
            "{dp} m {dth} rad apart"
        );
        assert!(ep.max(ef) < 3e-3 && hp.max(hf) < 0.03f64.to_radians());
        // At least a fifth fewer passes (52 iterations against 27 + 10 taken
        // back on this room).
        assert!(
            5 * fast.searches <= 4 * plain.searches,
            "accelerated: {} passes, plain: {}",
            fast.searches,
            plain.searches
        );
    }

    #[test]
    fn voxels_keep_the_first_point_and_the_centroid_in_scan_order() {
        let pts = [
            Point::new(0.001, 0.001),
            Point::new(0.004, 0.002),
            Point::new(0.012, 0.001),
            Point::new(f64::NAN, 0.0),
            Point::new(0.003, 0.009),
            Point::new(-0.001, 0.0),
        ];
        // 1 cm voxels: (0,0) holds the first, second and fifth point.
        assert_eq!(first_per_voxel(&pts, 0.01), vec![pts[0], pts[2], pts[5]]);
        let c = voxel_centroids(&pts, 0.01);
        assert_eq!(c.len(), 3);
        let mean = (pts[0].coords + pts[1].coords + pts[4].coords) / 3.0;
        assert!((c[0].coords - mean).norm() < 1e-15);
        assert_eq!((c[1], c[2]), (pts[2], pts[5]));
    }

    #[test]
    fn downsampled_clouds_register_as_near_the_truth_in_fewer_passes() {
        // A room scanned every 2 mm with 10 mm of noise: a target so dense
        // that a point's nearest neighbour is nearly any of the noise band,
        // so that the iteration creeps.
        let (src, tgt, truth) = noisy_room_pair(0.002, (3, 4));
        let run = |p: PointToPointParams| {
            let p = PointToPointParams {
                max_iterations: 200,
                ..p
            };
            register_points_to_points(&src, &tgt, &Pose::identity(), &p).unwrap()
        };
        let (all, down) = (run(every_point()), run(PointToPointParams::default()));
        let ((ea, ha), (ed, hd)) = (off(&all, &truth), off(&down, &truth));
        eprintln!(
            "every point: {} pairs, {} passes, {:.2} mm {:.4}°; downsampled: {} pairs, {} passes, {:.2} mm {:.4}°",
            all.pairs,
            all.searches,
            ea * 1e3,
            ha.to_degrees(),
            down.pairs,
            down.searches,
            ed * 1e3,
            hd.to_degrees()
        );
        assert!(down.converged);
        // Fewer points (the noise band spreads a wall's points over several
        // voxels across it) and under half the passes.
        assert!(
            5 * down.pairs < 4 * all.pairs,
            "{} of {} pairs",
            down.pairs,
            all.pairs
        );
        assert!(
            2 * down.searches <= all.searches,
            "{} against {} passes",
            down.searches,
            all.searches
        );
        // Both near the truth, as far as the sampling lets point-to-point
        // ICP come (the acceleration test's bound): every point 1.1 mm,
        // downsampled 2.4 mm here.
        assert!(ea.max(ed) < 3e-3 && ha.max(hd) < 0.03f64.to_radians());
    }
}
