//! The walls as uncertain references: the lidar's pose estimated jointly
//! with how far each wall in view stands off its drawn pose.
//!
//! Every wall (and fixed structure) matched gets an offset from its drawn
//! pose, in its own frame: x = (normal shift, along shift, rotation about its
//! centre, thickness change). Its prior is the wall tolerance (or, for a wall
//! measured at earlier stations, its posterior there). A scan point on face f
//! of wall o, at lidar pose (t, θ), has the residual
//!
//! r = n_f·(w − a_f) − n_f·(n v + t u + φ (w − c)^⊥) − ½ τ n_f·outward_f
//!
//! (w = R p + t; u, v the wall's axis and its left normal; c its centre; the
//! thickness term only on the faces along the axis): the face moved by the
//! wall's offset, to first order. Each point touches the pose and one wall,
//! so the normal equations have an arrow shape and the walls are eliminated
//! wall by wall (Schur complement): the pose's marginal covariance then
//! includes the walls' own uncertainty. With walls only and no control in
//! view it cannot be better than the walls' as-built tolerance, and it says so.
//!
//! Given a pose from elsewhere (the fusion with the reflectors), each wall's
//! offset follows from its conditional: x_o | p = x̂_o − K_o (p − p̂),
//! K_o = H_oo⁻¹ H_op, with covariance H_oo⁻¹ + K_o P Kᵀ_o. That is exact for
//! the linearized problem, because the reflectors measure the pose only.

use super::super::icp::{
    Degeneracy, ENDS_KNOWN, JOINT_MARGIN_SIGMAS, MEET_M, ModelOwner, ModelSegment,
    PointToLineParams, WallModel, covariance_and_degeneracy, pseudo_inverse, scan_tangents,
};
use super::map::{JointBelief, WallMap};
use crate::geom::{Point, Pose, Segment, Vec2, pose, wrap_angle};
use crate::plan::WallFrame;
use crate::sequence::Scene;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, Matrix4, Vector3, Vector4};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A wall's offset from its drawn pose, in its own frame: normal shift
/// (metres, along its left normal), along shift (metres), rotation about its
/// centre (radians), thickness change (metres).
pub type Offset = Vector4<f64>;

/// σ of a wall's thickness against the drawing, metres: set by the block or
/// the formwork, far tighter than where the wall was laid out. It lets one
/// face seen place the wall (seen from both sides, the thickness is measured).
pub const THICKNESS_SIGMA_M: f64 = 0.002;

/// What is known of one wall's offset: mean and covariance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OffsetBelief {
    /// The mean offset.
    pub mean: [f64; 4],
    /// Its covariance, row-major 4 × 4.
    pub covariance: [[f64; 4]; 4],
}

impl OffsetBelief {
    /// The tolerance prior: zero mean, σ = (`shift_m`, `shift_m`, `rot_rad`,
    /// [`THICKNESS_SIGMA_M`]).
    pub fn tolerance(shift_m: f64, rot_rad: f64) -> OffsetBelief {
        let d = Vector4::new(shift_m, shift_m, rot_rad, THICKNESS_SIGMA_M.min(shift_m));
        OffsetBelief::from_parts(
            &Offset::zeros(),
            &Matrix4::from_diagonal(&d.component_mul(&d)),
        )
    }

    /// From a mean and a covariance.
    pub fn from_parts(mean: &Offset, cov: &Matrix4<f64>) -> OffsetBelief {
        let mut c = [[0.0; 4]; 4];
        for (i, row) in c.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = 0.5 * (cov[(i, j)] + cov[(j, i)]);
            }
        }
        OffsetBelief {
            mean: [mean[0], mean[1], mean[2], mean[3]],
            covariance: c,
        }
    }

    /// The mean as a vector.
    pub fn mean(&self) -> Offset {
        Offset::from_row_slice(&self.mean)
    }

    /// The covariance as a matrix.
    pub fn cov(&self) -> Matrix4<f64> {
        Matrix4::from_fn(|i, j| self.covariance[i][j])
    }

    /// σ of each component.
    pub fn sigma(&self) -> [f64; 4] {
        std::array::from_fn(|i| self.covariance[i][i].max(0.0).sqrt())
    }
}

/// ∂(face displacement along its normal)/∂offset at point `w` of face `s`
/// of the wall whose frame is `f`.
fn face_jacobian(f: &WallFrame, s: &ModelSegment, w: &Point) -> Vector4<f64> {
    let n = s.normal;
    let rel = w - f.centre;
    let thick = match s.outward {
        // Only the faces along the wall's axis move with its thickness.
        Some(out) if f.solid && out.dot(&f.normal).abs() > 0.9 => 0.5 * n.dot(&out),
        _ => 0.0,
    };
    Vector4::new(
        n.dot(&f.normal),
        n.dot(&f.axis),
        n.dot(&Vec2::new(-rel.y, rel.x)),
        thick,
    )
}

/// How uncertain the drawing's references are (`[tolerance]`).
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceSigmas {
    /// A wall's position, metres (1σ; `wall_mm`).
    pub wall_m: f64,
    /// A wall's rotation, radians (1σ; `wall_deg`).
    pub wall_rad: f64,
    /// A fixed structure's position, metres (1σ; `fixed_mm`).
    pub fixed_m: f64,
}

impl ReferenceSigmas {
    /// The tolerance prior of a wall or a fixed structure whose longest edge
    /// is `length_m` long. The position tolerance holds at every point of
    /// it, ends included: a long wall cannot turn by more than the shift at
    /// its ends allows.
    pub fn prior(&self, fixed: bool, length_m: f64) -> OffsetBelief {
        let shift = if fixed { self.fixed_m } else { self.wall_m };
        let turn = self.wall_rad.min(shift / (0.5 * length_m).max(1e-3));
        OffsetBelief::tolerance(shift, turn)
    }
}

/// One wall of a joint fit.
#[derive(Clone, Debug)]
pub struct JointWall {
    /// The model owner.
    pub owner: usize,
    /// Wall or fixed-structure id.
    pub id: String,
    /// A fixed structure (survey control), not a wall.
    pub fixed: bool,
    /// Its frame.
    pub frame: WallFrame,
    /// Scan points on it.
    pub points: usize,
    /// The prior it entered with.
    pub prior: OffsetBelief,
    /// Left out of the pose: its prior is dropped, so it measures nothing of it.
    pub free: bool,
    /// Its prior is correlated with other walls in view (the map's).
    correlated: bool,
    h_oo: Matrix4<f64>,
    h_po: Matrix3x4<f64>,
    x: Offset,
}

/// The pose and the walls' offsets, fitted together.
#[derive(Clone, Debug)]
pub struct JointFit {
    /// The lidar's pose.
    pub pose: Pose,
    /// The pose's marginal covariance (the walls' uncertainty included).
    pub covariance: Matrix3<f64>,
    /// Directions left unconstrained.
    pub degenerate: Vec<Degeneracy>,
    /// Points used.
    pub inliers: usize,
    /// The walls in view.
    pub walls: Vec<JointWall>,
    /// The pose part of the data's information (the walls' priors excluded).
    h_pp: Matrix3<f64>,
    /// The joint prior of the correlated walls in view.
    group: Option<GroupPrior>,
    /// Their H_CC⁻¹ and H_pC at the fit (data scaled by χ²).
    group_solved: Option<(DMatrix<f64>, DMatrix<f64>)>,
    /// χ² scale (≥ 1) the covariances are widened by.
    scale: f64,
    mean_range: f64,
}

/// Gauss–Newton iterations at most.
const MAX_ITERATIONS: usize = 8;
/// The first association's gate, metres: a wall 50 mm off plus the prior's error.
const FIRST_GATE_M: f64 = 0.08;
/// The gate never shrinks below this, metres.
const MIN_GATE_M: f64 = 0.015;
/// A wall with fewer points measures nothing.
const MIN_POINTS: usize = 6;
/// The points' faces are found again once the pose has moved this far
/// (metres at the scan's mean range) from where they were found: the fit
/// starts at gb-model's converged pose and mostly moves it by millimetres.
const REASSOCIATE_M: f64 = 0.002;

/// Each scan point's face (an index into the model's grid), and the pose
/// they were found at.
struct Association {
    at: Pose,
    faces: Vec<Option<u32>>,
    /// Per face of the grid, which of its ends meet another structure
    /// (bit 0: `a`, bit 1: `b`; [`ENDS_KNOWN`] once looked up).
    ends: Vec<u8>,
}

impl Association {
    /// How far `at` is from where the faces were found (metres, the
    /// rotation at `length`).
    fn moved(&self, at: &Pose, length: f64) -> f64 {
        let d = self.at.inverse() * at;
        d.translation.vector.norm() + length * d.rotation.angle().abs()
    }
}

/// One wall's state during a fit.
#[derive(Clone)]
struct OwnerState {
    x: Offset,
    frame: WallFrame,
    prior: OffsetBelief,
    fixed: bool,
    id: String,
    free: bool,
    correlated: bool,
}

/// The joint prior of the walls in view whose correlations the map carries:
/// their owners in order, the mean and the covariance P of their joint belief.
///
/// The fit never inverts P: with the data's blocks D = U Uᵀ (block diagonal,
/// a wall's points touch that wall only), H_CC⁻¹ = (P⁻¹ + D)⁻¹ follows by
/// the Woodbury identity from the r × r matrix I + Uᵀ P U, r the rank of D
/// ([`GroupSolve`]): one small Cholesky per step where the information form
/// took two inverses and a Cholesky of P's size.
#[derive(Clone, Debug)]
struct GroupPrior {
    owners: Vec<usize>,
    cov: DMatrix<f64>,
    mean: DVector<f64>,
}

impl GroupPrior {
    /// The joint prior of `owners` (in `state`) from `map`; `None` for fewer
    /// than two (one wall alone is its own belief).
    fn of(owners: Vec<usize>, state: &BTreeMap<usize, OwnerState>, map: &WallMap) -> Option<Self> {
        if owners.len() < 2 {
            return None;
        }
        let ids: Vec<&str> = owners.iter().map(|o| state[o].id.as_str()).collect();
        let j = map.joint(&ids)?;
        Some(GroupPrior {
            owners,
            cov: j.cov,
            mean: j.mean,
        })
    }

    /// The group's offsets stacked, from `x`.
    fn stack(&self, x: impl Fn(usize) -> Offset) -> DVector<f64> {
        let mut v = DVector::zeros(4 * self.owners.len());
        for (i, &o) in self.owners.iter().enumerate() {
            v.rows_mut(4 * i, 4).copy_from(&x(o));
        }
        v
    }

    /// The group's data, scaled by 1 / `scale`: its H_oo blocks in order
    /// and H_pC = [H_po].
    fn data(
        &self,
        blocks: impl Fn(usize) -> (Matrix4<f64>, Matrix3x4<f64>),
        scale: f64,
    ) -> (Vec<Matrix4<f64>>, DMatrix<f64>) {
        let mut h_pc = DMatrix::zeros(3, 4 * self.owners.len());
        let mut h_oo = Vec::with_capacity(self.owners.len());
        for (i, &o) in self.owners.iter().enumerate() {
            let (h, h_po) = blocks(o);
            h_oo.push(h / scale);
            h_pc.view_mut((0, 4 * i), (3, 4)).copy_from(&(h_po / scale));
        }
        (h_oo, h_pc)
    }
}

/// H_CC⁻¹ = (P⁻¹ + D)⁻¹ of a group, D = blockdiag(H_oo) = U Uᵀ, by Woodbury:
/// H_CC⁻¹ = P − P U M⁻¹ Uᵀ P with M = I + Uᵀ P U (symmetric, ≥ I), and
/// H_CC⁻¹ P⁻¹ = I − P U M⁻¹ Uᵀ.
struct GroupSolve<'a> {
    p: &'a DMatrix<f64>,
    /// Per wall, its factor U_o (4 × r_o) and its first column in U.
    u: Vec<(nalgebra::OMatrix<f64, nalgebra::U4, nalgebra::Dyn>, usize)>,
    /// P U (n × r).
    pu: DMatrix<f64>,
    m: nalgebra::Cholesky<f64, nalgebra::Dyn>,
}

impl<'a> GroupSolve<'a> {
    /// The solver for prior covariance `p` and data blocks `h_oo` (in the
    /// group's order); `None` when M is not positive definite (P not a
    /// covariance).
    fn new(p: &'a DMatrix<f64>, h_oo: &[Matrix4<f64>]) -> Option<Self> {
        let n = p.nrows();
        let mut u = Vec::with_capacity(h_oo.len());
        let mut r = 0;
        for h in h_oo {
            // H_oo = V Λ Vᵀ: U_o = V Λ^½, its null directions left out.
            let eig = (0.5 * (h + h.transpose())).symmetric_eigen();
            let floor = eig.eigenvalues.amax() * 1e-12;
            let keep: Vec<usize> = (0..4).filter(|&k| eig.eigenvalues[k] > floor).collect();
            let f = nalgebra::OMatrix::<f64, nalgebra::U4, nalgebra::Dyn>::from_fn(
                keep.len(),
                |i, j| eig.eigenvectors[(i, keep[j])] * eig.eigenvalues[keep[j]].sqrt(),
            );
            u.push((f, r));
            r += keep.len();
        }
        let mut pu = DMatrix::zeros(n, r);
        for (i, (f, c)) in u.iter().enumerate() {
            pu.columns_mut(*c, f.ncols())
                .gemm(1.0, &p.columns(4 * i, 4), f, 0.0);
        }
        let mut m = DMatrix::identity(r, r);
        for (i, (f, c)) in u.iter().enumerate() {
            m.rows_mut(*c, f.ncols())
                .gemm_tr(1.0, f, &pu.rows(4 * i, 4), 1.0);
        }
        let m = (0.5 * (&m + m.transpose())).cholesky()?;
        Some(GroupSolve { p, u, pu, m })
    }

    /// Uᵀ v for `v` with n rows.
    fn ut(&self, v: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(self.pu.ncols(), v.ncols());
        for (i, (f, c)) in self.u.iter().enumerate() {
            out.rows_mut(*c, f.ncols())
                .gemm_tr(1.0, f, &v.rows(4 * i, 4), 0.0);
        }
        out
    }

    /// H_CC⁻¹ v.
    fn apply(&self, v: &DMatrix<f64>) -> DMatrix<f64> {
        let pv = self.p * v;
        let z = self.m.solve(&self.ut(&pv));
        &pv - &self.pu * z
    }

    /// H_CC⁻¹ P⁻¹ δ (the prior's pull toward its mean, solved).
    fn apply_prior_inverse(&self, delta: &DMatrix<f64>) -> DMatrix<f64> {
        let z = self.m.solve(&self.ut(delta));
        delta - &self.pu * z
    }

    /// H_CC⁻¹ itself: P − Wᵀ W with W = L⁻¹ (P U)ᵀ, M = L Lᵀ.
    fn covariance(&self) -> DMatrix<f64> {
        let mut w = self.pu.transpose();
        self.m
            .l_dirty()
            .solve_lower_triangular_unchecked_mut(&mut w);
        let c = self.p - w.transpose() * &w;
        0.5 * (&c + c.transpose())
    }
}

/// One wall's share of the normal equations.
#[derive(Clone, Copy)]
struct Block {
    h_oo: Matrix4<f64>,
    h_po: Matrix3x4<f64>,
    g_o: Vector4<f64>,
    points: usize,
}

impl Default for Block {
    fn default() -> Self {
        Block {
            h_oo: Matrix4::zeros(),
            h_po: Matrix3x4::zeros(),
            g_o: Vector4::zeros(),
            points: 0,
        }
    }
}

/// The normal equations of one association: the pose block and, per wall,
/// its blocks (the arrow shape).
#[derive(Default)]
struct Normal {
    h_pp: Matrix3<f64>,
    g_p: Vector3<f64>,
    blocks: BTreeMap<usize, Block>,
    chi2: f64,
    n: usize,
    abs: Vec<f64>,
}

/// What a joint fit works on.
struct Problem<'a> {
    model: &'a WallModel,
    scene: &'a Scene,
    points: &'a [Point],
    tangents: Vec<(Vec2, f64)>,
    sigma2: f64,
    /// gb-model's Huber threshold, incidence limit and cos²β floor: the two
    /// fits weigh a point alike.
    p2l: PointToLineParams,
    sigmas: &'a ReferenceSigmas,
    beliefs: &'a WallMap,
    free: &'a [String],
    /// Faces of structures standing but not in the model (left out): their
    /// joints count too.
    aside: &'a [Segment],
    /// Points this near a face's end where it meets another structure are
    /// left out (metres, [`JOINT_MARGIN_SIGMAS`] range σ).
    joint_margin: f64,
}

impl Problem<'_> {
    /// A wall's state on first sight: its belief, else its tolerance prior.
    fn owner_state(&self, owner: usize) -> OwnerState {
        let (id, fixed, g) = match self.model.owner(owner) {
            ModelOwner::Wall(i, id) => (id.clone(), false, &self.scene.walls[*i].geometry),
            ModelOwner::Fixed(i, id) => (id.clone(), true, &self.scene.fixed[*i].geometry),
        };
        let frame = WallFrame::of(g);
        let prior =
            (self.beliefs.belief(&id)).unwrap_or_else(|| self.sigmas.prior(fixed, frame.length));
        let free = self.free.contains(&id);
        OwnerState {
            x: prior.mean(),
            frame,
            fixed,
            correlated: !free && self.beliefs.is_correlated(&id),
            free,
            id,
            prior,
        }
    }

    /// Each point's face at `at` (as gb-model picks it: a face seen from the
    /// sensor, not grazed, running along the local scan line, so no corner
    /// point lands on the wrong face).
    fn associate(&self, at: &Pose) -> Association {
        let grid = self.model.grid();
        let sensor = Point::from(at.translation.vector);
        let enclosing = grid.enclosing(&sensor);
        let faces: Vec<Option<u32>> = (self.points.iter().zip(&self.tangents))
            .map(|(p, (tangent, limit2))| {
                let w = at * p;
                let tangent = at.rotation * tangent;
                let beam = (w - sensor).try_normalize(1e-12).unwrap_or_default();
                let accept = |s: &ModelSegment| {
                    let along = s.normal.dot(&tangent);
                    s.seen_from(&sensor, &enclosing)
                        && s.normal.dot(&beam).abs() >= self.p2l.min_cos_incidence
                        && along * along <= *limit2
                };
                (grid.nearest_where(&w, accept))
                    .filter(|&(_, d)| d <= FIRST_GATE_M)
                    .map(|(k, _)| k as u32)
            })
            .collect();
        let mut ends = vec![0u8; grid.segments().len()];
        for k in faces.iter().flatten() {
            let e = &mut ends[*k as usize];
            if *e & ENDS_KNOWN == 0 {
                *e = ENDS_KNOWN | self.meeting_ends(*k as usize);
            }
        }
        Association {
            at: *at,
            faces,
            ends,
        }
    }

    /// Which ends of face `k` meet another structure (bit 0: `a`, bit 1:
    /// `b`). Abutting walls hide each other's end faces in the drawing; built
    /// off their lines, they step apart and bare an end face that the model
    /// does not hold, and its points land on the neighbour's face at the
    /// joint. Near such an end a point cannot tell which face it is on.
    fn meeting_ends(&self, k: usize) -> u8 {
        (self.model.grid()).ends_meeting(k, |p| self.aside.iter().any(|f| f.distance(p) <= MEET_M))
    }

    /// Accumulates the normal equations at `at` (Huber-weighted, residuals
    /// of `gate` or less) on the points' faces in `assoc`, found again when
    /// the pose has moved from where they were found.
    fn accumulate(
        &self,
        at: &Pose,
        gate: f64,
        state: &mut BTreeMap<usize, OwnerState>,
        assoc: &mut Option<Association>,
        length: f64,
    ) -> Normal {
        if assoc
            .as_ref()
            .is_none_or(|a| a.moved(at, length) > REASSOCIATE_M)
        {
            *assoc = Some(self.associate(at));
        }
        let Association { faces, ends, .. } = assoc.as_ref().expect("associated above");
        let grid = self.model.grid();
        let joint_margin = self.joint_margin;
        let sensor = Point::from(at.translation.vector);
        let mut out = Normal {
            abs: Vec::with_capacity(self.points.len()),
            ..Normal::default()
        };
        // The walls met in this pass: owner, frame, offset, block; and each
        // owner's index among them (no map lookup per point).
        let mut met: Vec<(usize, WallFrame, Offset, Block)> = Vec::new();
        let mut index = vec![u32::MAX; self.model.owner_count()];
        for (p, face) in self.points.iter().zip(faces) {
            let Some(k) = face else {
                continue;
            };
            let s = &grid.segments()[*k as usize];
            let w = at * p;
            let beam = (w - sensor).try_normalize(1e-12).unwrap_or_default();
            let across = s.normal.dot(&(w - s.segment.a));
            // The range noise moves a point along its beam: across the face
            // (the residual) and along it at once. So the point's own place
            // along the face is correlated with its residual: levers taken
            // from it bias the rotations (of the wall, and of the pose), and
            // choosing points by it near an end biases that end. Where the
            // beam crosses the face's line carries no range noise.
            let q = beam_crossing(s, &sensor, &w);
            let len = s.segment.length();
            let t = (q - s.segment.a).dot(&(s.segment.b - s.segment.a)) / len.max(1e-12);
            // A point past the end of its face (a neighbour's corner) is near
            // the face's line, not the face: it must not tilt it.
            if t < -gate || t > len + gate {
                continue;
            }
            // Near a joint with another structure the point may be on a bared
            // end face (see `meeting_ends`).
            let e = ends[*k as usize];
            if e & 3 != 0
                && ((e & 1 != 0 && t < joint_margin) || (e & 2 != 0 && t > len - joint_margin))
            {
                continue;
            }
            let i = match index[s.owner] {
                u32::MAX => {
                    let st = state
                        .entry(s.owner)
                        .or_insert_with(|| self.owner_state(s.owner));
                    met.push((s.owner, st.frame, st.x, Block::default()));
                    index[s.owner] = (met.len() - 1) as u32;
                    met.len() - 1
                }
                i => i as usize,
            };
            let (_, frame, x, b) = &mut met[i];
            let jo = face_jacobian(frame, s, &q);
            let r = across - jo.dot(x);
            if r.abs() > gate || !r.is_finite() {
                continue;
            }
            let floor = self.p2l.weight_cos2_floor;
            let ml = 1.0 / (self.sigma2 * s.normal.dot(&beam).powi(2).max(floor));
            let k = self.p2l.huber_k;
            let z = r.abs() * ml.sqrt();
            let wt = if z <= k { ml } else { ml * k / z };
            let rel = q - sensor;
            let jp = Vector3::new(
                s.normal.x,
                s.normal.y,
                s.normal.dot(&Vec2::new(-rel.y, rel.x)),
            );
            let jo = -jo;
            out.h_pp += jp * jp.transpose() * wt;
            out.g_p += jp * (wt * r);
            b.h_oo += jo * jo.transpose() * wt;
            b.h_po += jp * jo.transpose() * wt;
            b.g_o += jo * (wt * r);
            b.points += 1;
            out.chi2 += wt * r * r;
            out.n += 1;
            out.abs.push(r.abs());
        }
        out.blocks = (met.into_iter())
            .filter(|m| m.3.points > 0)
            .map(|(owner, _, _, b)| (owner, b))
            .collect();
        out
    }
}

/// Where the beam from `sensor` through `w` crosses the line of face `s`;
/// `w` itself where the beam runs (nearly) along the line.
fn beam_crossing(s: &ModelSegment, sensor: &Point, w: &Point) -> Point {
    let ray = w - sensor;
    let den = s.normal.dot(&ray);
    if den.abs() <= 1e-9 * ray.norm() {
        return *w;
    }
    sensor + ray * (s.normal.dot(&(s.segment.a - sensor)) / den)
}

/// One Gauss–Newton step with the walls eliminated (Schur complement):
/// (H_pp − Σ H_po H_oo⁻¹ H_op) δp = −(g_p − Σ H_po H_oo⁻¹ g_o), then each
/// wall's δo = −H_oo⁻¹ (g_o + H_op δp), priors included; the walls whose
/// priors are correlated are eliminated together. Moves the walls in
/// `state`; returns δp and the correlated walls' prior.
fn schur_step(
    normal: &Normal,
    state: &mut BTreeMap<usize, OwnerState>,
    length: f64,
    map: &WallMap,
    group: Option<GroupPrior>,
) -> (Vector3<f64>, Option<GroupPrior>) {
    let (mut s_pp, mut s_g) = (normal.h_pp, normal.g_p);
    // Per wall: owner, H_oo⁻¹, H_po, its gradient with the prior.
    type Solved = (usize, Matrix4<f64>, Matrix3x4<f64>, Vector4<f64>);
    let mut solved: Vec<Solved> = Vec::new();
    let mut correlated = Vec::new();
    for (&owner, b) in &normal.blocks {
        let st = &state[&owner];
        if st.correlated {
            correlated.push(owner);
            continue;
        }
        let lam = prior_information(&st.prior, st.free);
        let g = b.g_o + lam * (st.x - st.prior.mean());
        let Some(hi) = (b.h_oo + lam).try_inverse() else {
            continue;
        };
        s_pp -= b.h_po * hi * b.h_po.transpose();
        s_g -= b.h_po * hi * g;
        solved.push((owner, hi, b.h_po, g));
    }
    // The same group as the last step keeps its prior (no new inverse).
    let group = match group {
        Some(g) if g.owners == correlated => Some(g),
        _ => GroupPrior::of(correlated.clone(), state, map),
    };
    if group.is_none() {
        // One correlated wall alone: its own belief, as any other.
        for owner in correlated {
            let (st, b) = (&state[&owner], &normal.blocks[&owner]);
            let lam = prior_information(&st.prior, false);
            let g = b.g_o + lam * (st.x - st.prior.mean());
            if let Some(hi) = (b.h_oo + lam).try_inverse() {
                s_pp -= b.h_po * hi * b.h_po.transpose();
                s_g -= b.h_po * hi * g;
                solved.push((owner, hi, b.h_po, g));
            }
        }
    }
    let mut dense = None;
    if let Some(gp) = &group {
        let (h_oo, h_pc) = gp.data(|o| (normal.blocks[&o].h_oo, normal.blocks[&o].h_po), 1.0);
        if let Some(solve) = GroupSolve::new(&gp.cov, &h_oo) {
            // H_CC⁻¹ H_Cp and H_CC⁻¹ g_C, g_C = g_o + P⁻¹ (x − μ).
            let x = solve.apply(&h_pc.transpose());
            let g_o = gp.stack(|o| normal.blocks[&o].g_o);
            let delta = gp.stack(|o| state[&o].x) - &gp.mean;
            let y = solve.apply(&DMatrix::from_column_slice(g_o.len(), 1, g_o.as_slice()))
                + solve.apply_prior_inverse(&DMatrix::from_column_slice(
                    delta.len(),
                    1,
                    delta.as_slice(),
                ));
            s_pp -= fixed3(&(&h_pc * &x));
            s_g -= Vector3::from_iterator((&h_pc * &y).iter().copied());
            dense = Some((x, DVector::from_column_slice(y.as_slice())));
        }
    }
    let dp = solve3(&s_pp, &s_g, length);
    for (owner, hi, h_po, g) in solved {
        if let Some(st) = state.get_mut(&owner) {
            st.x -= hi * (g + h_po.transpose() * dp);
        }
    }
    if let (Some(gp), Some((x, y))) = (&group, dense) {
        let dp_dyn = DVector::from_column_slice(dp.as_slice());
        let dx = -(y + x * dp_dyn);
        for (i, o) in gp.owners.iter().enumerate() {
            if let Some(st) = state.get_mut(o) {
                st.x += Vector4::from_iterator(dx.rows(4 * i, 4).iter().copied());
            }
        }
    }
    (dp, group)
}

/// A 3 × 3 dynamic matrix as a fixed one.
fn fixed3(m: &DMatrix<f64>) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[(i, j)])
}

/// Fits the lidar pose and the offsets of the walls of `model` jointly to
/// `points` (lidar frame), from `start`. `beliefs` are what earlier stations
/// measured; other walls enter with the tolerance prior `sigmas`. `None` when
/// fewer than 6 points match. The walls `free` are left out of the pose:
/// their layout prior is dropped, so they measure nothing of it (their
/// offsets are still measured). `aside` are the faces of structures that
/// stand but are not in `model` (walls left out): points near their joints
/// with the model's faces are left out as near any joint.
#[allow(clippy::too_many_arguments)]
pub fn fit_jointly(
    model: &WallModel,
    scene: &Scene,
    points: &[Point],
    start: &Pose,
    range_sigma_m: f64,
    sigmas: &ReferenceSigmas,
    beliefs: &WallMap,
    free: &[String],
    aside: &[Segment],
) -> Option<JointFit> {
    let problem = Problem {
        model,
        scene,
        points,
        tangents: scan_tangents(points, range_sigma_m.max(1e-4)),
        sigma2: range_sigma_m.max(1e-4).powi(2),
        p2l: PointToLineParams::default(),
        sigmas,
        beliefs,
        free,
        aside,
        joint_margin: JOINT_MARGIN_SIGMAS * range_sigma_m.max(1e-4),
    };
    let mean_range =
        (points.iter().map(|p| p.coords.norm()).sum::<f64>() / points.len().max(1) as f64).max(0.5);
    let mut at = *start;
    let mut state: BTreeMap<usize, OwnerState> = BTreeMap::new();
    let mut gate = FIRST_GATE_M;
    let mut last = None;
    let mut group = None;
    let mut assoc = None;
    for _ in 0..MAX_ITERATIONS {
        let mut normal = problem.accumulate(&at, gate, &mut state, &mut assoc, mean_range);
        if normal.n < MIN_POINTS {
            return None;
        }
        let (dp, g) = schur_step(&normal, &mut state, mean_range, beliefs, group.take());
        group = g;
        at = pose(
            at.translation.x + dp.x,
            at.translation.y + dp.y,
            wrap_angle(at.rotation.angle() + dp.z),
        );
        // The gate follows a robust scale of the residuals (as gb-model's).
        let mid = normal.abs.len() / 2;
        let median = *normal.abs.select_nth_unstable_by(mid, f64::total_cmp).1;
        gate = (6.0 * 1.4826 * median).clamp(MIN_GATE_M, FIRST_GATE_M);
        last = Some(normal);
        if dp.xy().norm() + mean_range * dp.z.abs() < 1e-6 {
            break;
        }
    }
    let normal = last?;
    // Every wall with a point is in the fit: its points are in H_pp.
    let walls: Vec<JointWall> = (normal.blocks.iter())
        .map(|(&owner, b)| {
            let st = state[&owner].clone();
            JointWall {
                owner,
                id: st.id,
                fixed: st.fixed,
                frame: st.frame,
                points: b.points,
                free: st.free,
                correlated: group.as_ref().is_some_and(|g| g.owners.contains(&owner)),
                prior: st.prior,
                h_oo: b.h_oo,
                h_po: b.h_po,
                x: st.x,
            }
        })
        .collect();
    let n = normal.n;
    let mut fit = JointFit {
        pose: at,
        covariance: Matrix3::zeros(),
        degenerate: Vec::new(),
        inliers: n,
        walls,
        h_pp: normal.h_pp,
        group,
        group_solved: None,
        scale: (normal.chi2 / (n as f64 - 3.0).max(1.0)).max(1.0),
        mean_range,
    };
    fit.marginalize();
    Some(fit)
}

/// The information of a covariance; a free (huge) direction gets none.
fn information(cov: &Matrix4<f64>) -> Matrix4<f64> {
    cov.try_inverse().unwrap_or_else(Matrix4::zeros)
}

/// Solves S δ = −g in the constrained subspace (directions S leaves free do not move).
fn solve3(s: &Matrix3<f64>, g: &Vector3<f64>, length: f64) -> Vector3<f64> {
    -(pseudo_inverse(s, length) * g)
}

/// A prior's information; `free`: its layout part dropped (a weak prior keeps
/// H_oo invertible where the data leave a component free), its thickness
/// kept: the face seen still places the wall.
fn prior_information(prior: &OffsetBelief, free: bool) -> Matrix4<f64> {
    if free {
        let mut m = Matrix4::from_diagonal_element(1.0);
        m[(3, 3)] = 1.0 / (THICKNESS_SIGMA_M * THICKNESS_SIGMA_M);
        m
    } else {
        information(&prior.cov())
    }
}

impl JointWall {
    /// Its prior's information (its layout part dropped when freed).
    fn prior_information(&self) -> Matrix4<f64> {
        prior_information(&self.prior, self.free)
    }
}

impl JointFit {
    /// The correlated walls' H_CC⁻¹ and H_pC (data scaled by χ²), when there
    /// is such a group.
    fn group_solution(&self) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
        let g = self.group.as_ref()?;
        let wall = |o: usize| self.walls.iter().find(|w| w.owner == o);
        let (h_oo, h_pc) = g.data(
            |o| wall(o).map_or((Matrix4::zeros(), Matrix3x4::zeros()), |w| (w.h_oo, w.h_po)),
            self.scale,
        );
        Some((GroupSolve::new(&g.cov, &h_oo)?.covariance(), h_pc))
    }

    /// The pose's marginal covariance from the data and the walls' priors
    /// (the freed walls' left out).
    fn marginalize(&mut self) {
        let mut s = self.h_pp / self.scale;
        for w in self.walls.iter().filter(|w| !w.correlated) {
            let h = w.h_oo / self.scale + w.prior_information();
            if let Some(hi) = h.try_inverse() {
                let hpo = w.h_po / self.scale;
                s -= hpo * hi * hpo.transpose();
            }
        }
        self.group_solved = self.group_solution();
        if let Some((hi, h_pc)) = &self.group_solved {
            s -= fixed3(&(h_pc * hi * h_pc.transpose()));
        }
        let s = 0.5 * (s + s.transpose());
        let (cov, degenerate) = covariance_and_degeneracy(&s, self.mean_range, 1.0);
        self.covariance = cov;
        self.degenerate = degenerate;
    }

    /// The walls' offsets given the lidar pose `p` (covariance `cov`), jointly:
    /// x | p = x̂ − K (p − p̂), K = H_xx⁻¹ H_xp, covariance H_xx⁻¹ + K P Kᵀ (the
    /// pose's error is common to every wall measured here). The walls `keep`
    /// allows, in `self.walls` order.
    fn posterior(
        &self,
        p: &Pose,
        cov: &Matrix3<f64>,
        keep: impl Fn(&JointWall) -> bool,
    ) -> (DVector<f64>, DMatrix<f64>) {
        // Each kept wall's place in the posterior.
        let mut n = 0;
        let place: Vec<Option<usize>> = (self.walls.iter())
            .map(|w| {
                keep(w).then(|| {
                    n += 1;
                    n - 1
                })
            })
            .collect();
        let dp = self.step_to(p);
        let mut inv = DMatrix::zeros(4 * n, 4 * n);
        let mut k = DMatrix::zeros(4 * n, 3);
        let mut mean = DVector::zeros(4 * n);
        let place_of = |o: usize| {
            let i = self.walls.iter().position(|w| w.owner == o)?;
            place[i]
        };
        let mut grouped = false;
        if let (Some(g), Some((hi, h_pc))) = (&self.group, &self.group_solved) {
            let kg = hi * h_pc.transpose();
            let at: Vec<(usize, usize)> = (g.owners.iter().enumerate())
                .filter_map(|(a, &o)| Some((a, place_of(o)?)))
                .collect();
            for &(b, sb) in &at {
                for &(a, sa) in &at {
                    inv.view_mut((4 * sa, 4 * sb), (4, 4))
                        .copy_from(&hi.view((4 * a, 4 * b), (4, 4)));
                }
                k.view_mut((4 * sb, 0), (4, 3))
                    .copy_from(&kg.view((4 * b, 0), (4, 3)));
            }
            grouped = true;
        }
        for (w, i) in self.walls.iter().zip(&place) {
            let Some(i) = *i else { continue };
            if !(grouped && w.correlated) {
                let h = w.h_oo / self.scale + w.prior_information();
                let Some(hi) = h.try_inverse() else {
                    inv.view_mut((4 * i, 4 * i), (4, 4))
                        .copy_from(&w.prior.cov());
                    mean.rows_mut(4 * i, 4).copy_from(&w.prior.mean());
                    continue;
                };
                inv.view_mut((4 * i, 4 * i), (4, 4)).copy_from(&hi);
                k.view_mut((4 * i, 0), (4, 3))
                    .copy_from(&(hi * (w.h_po.transpose() / self.scale)));
            }
            let ki: nalgebra::Matrix4x3<f64> = k.fixed_view::<4, 3>(4 * i, 0).into_owned();
            mean.rows_mut(4 * i, 4).copy_from(&(w.x - ki * dp));
        }
        let c = DMatrix::from_column_slice(3, 3, cov.as_slice());
        inv.gemm(1.0, &(&k * c), &k.transpose(), 1.0);
        for j in 0..inv.ncols() {
            for i in j + 1..inv.nrows() {
                let v = 0.5 * (inv[(i, j)] + inv[(j, i)]);
                (inv[(i, j)], inv[(j, i)]) = (v, v);
            }
        }
        (mean, inv)
    }

    /// The walls' offsets given the lidar pose `p` (covariance `cov`): what
    /// this station measured of each, its prior included. Each wall's block
    /// of the joint posterior ([`joint_at`](Self::joint_at)), without the rest of it.
    pub fn offsets_at(&self, p: &Pose, cov: &Matrix3<f64>) -> Vec<(&JointWall, OffsetBelief)> {
        let dp = self.step_to(p);
        let group = match (&self.group, &self.group_solved) {
            (Some(g), Some((hi, h_pc))) => Some((g, hi, hi * h_pc.transpose())),
            _ => None,
        };
        (self.walls.iter())
            .map(|w| {
                let in_group = (group.as_ref())
                    .filter(|_| w.correlated)
                    .and_then(|(g, hi, kg)| {
                        let a = g.owners.iter().position(|&o| o == w.owner)?;
                        let hi: Matrix4<f64> = hi.fixed_view::<4, 4>(4 * a, 4 * a).into_owned();
                        let k: nalgebra::Matrix4x3<f64> = kg.fixed_view::<4, 3>(4 * a, 0).into();
                        Some((hi, k))
                    });
                let gain = in_group.or_else(|| {
                    let h = w.h_oo / self.scale + w.prior_information();
                    let hi = h.try_inverse()?;
                    Some((hi, hi * (w.h_po.transpose() / self.scale)))
                });
                let b = match gain {
                    Some((hi, k)) => {
                        OffsetBelief::from_parts(&(w.x - k * dp), &(hi + k * cov * k.transpose()))
                    }
                    None => w.prior.clone(),
                };
                (w, b)
            })
            .collect()
    }

    /// p − p̂ (the heading wrapped).
    fn step_to(&self, p: &Pose) -> Vector3<f64> {
        let at = &self.pose;
        Vector3::new(
            p.translation.x - at.translation.x,
            p.translation.y - at.translation.y,
            wrap_angle(p.rotation.angle() - at.rotation.angle()),
        )
    }

    /// The joint posterior over the walls kept in the pose (the freed ones
    /// left out), given the lidar pose `p` (covariance `cov`): what the map
    /// takes in.
    pub fn joint_at(&self, p: &Pose, cov: &Matrix3<f64>) -> JointBelief {
        let (mean, cov) = self.posterior(p, cov, |w| !w.free);
        JointBelief {
            ids: (self.walls.iter().filter(|w| !w.free))
                .map(|w| w.id.clone())
                .collect(),
            mean,
            cov,
        }
    }
}

/// What one scan measured of one wall (or fixed structure): its offset
/// from the drawn pose at the final estimate, its prior included.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasuredWall {
    /// Wall or fixed-structure id.
    pub id: String,
    /// A fixed structure (survey control).
    pub fixed: bool,
    /// Scan points on it.
    pub points: usize,
    /// The drawing-frame direction of a positive normal shift (the left
    /// normal of its longest edge).
    pub normal: [f64; 2],
    /// Its offset: normal shift, along shift, rotation, thickness change.
    pub offset: OffsetBelief,
    /// Left out of the pose as off-plan.
    pub left_out: bool,
}

impl JointFit {
    /// The walls measured at the lidar pose `p` (covariance `cov`).
    pub fn measured(&self, p: &Pose, cov: &Matrix3<f64>) -> Vec<MeasuredWall> {
        self.offsets_at(p, cov)
            .into_iter()
            .filter(|(w, _)| w.points >= MIN_POINTS)
            .map(|(w, b)| MeasuredWall {
                id: w.id.clone(),
                fixed: w.fixed,
                points: w.points,
                normal: [w.frame.normal.x, w.frame.normal.y],
                offset: b,
                left_out: w.free,
            })
            .collect()
    }

    /// The wall whose offset at `p` is most beyond `limit_sigmas` of what a
    /// wall within its tolerance would show (see `off_plan_z`), or beyond the
    /// gross limits, if any: built off-plan. With its offset and that many σ
    /// (infinite beyond a gross limit). Walls already left out and fixed
    /// structures are not judged.
    pub fn most_off_plan(
        &self,
        p: &Pose,
        cov: &Matrix3<f64>,
        sigmas: &ReferenceSigmas,
        limit_sigmas: f64,
        gross: (f64, f64),
    ) -> Option<(String, OffsetBelief, f64)> {
        self.offsets_at(p, cov)
            .into_iter()
            .filter(|(w, _)| !w.free && !w.fixed && w.points >= MIN_POINTS)
            .map(|(w, b)| {
                let z = off_plan_z(&b, &sigmas.prior(false, w.frame.length));
                let gross = b.mean[0].abs() > gross.0 || b.mean[2].abs() > gross.1;
                (w, b, if gross { f64::INFINITY } else { z })
            })
            .filter(|(_, _, z)| *z > limit_sigmas)
            .max_by(|a, b| a.2.total_cmp(&b.2))
            .map(|(w, b, z)| (w.id.clone(), b, z))
    }
}

/// How far a wall's offset `b` (all the scans of it, the control's pose
/// included) stands from the drawing, in σ of a wall within its tolerance
/// prior `t`: the larger of the normal shift's and the rotation's.
///
/// A leave-one-out (innovation) test: had the wall stood within `t`, the
/// data would have moved its offset from the drawn 0 by N(0, T − Σ) — the
/// variance the data took off the prior. So a wall the scans measure poorly
/// is judged by the little they moved it, and not against the whole
/// tolerance; a well-measured one, against the tolerance. A component is
/// judged only where the scans resolved it, Σ ≤ T/2: where they barely move
/// the prior, T − Σ vanishes and any small model error would pass for
/// evidence. The gross limits still judge it.
fn off_plan_z(b: &OffsetBelief, t: &OffsetBelief) -> f64 {
    let (p, s) = (t.cov(), b.cov());
    [0, 2]
        .iter()
        .filter(|&&i| s[(i, i)] <= 0.5 * p[(i, i)])
        .map(|&i| b.mean[i].abs() / (p[(i, i)] - s[(i, i)]).sqrt())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{Geometry, Source, Wall};

    fn wall(id: &str, pts: &[(f64, f64)]) -> Wall {
        Wall {
            id: id.into(),
            source: Source {
                layer: "W".into(),
                handle: id.into(),
            },
            geometry: Geometry::Polyline {
                points: pts.iter().map(|&(x, y)| Point::new(x, y)).collect(),
                closed: true,
            },
        }
    }

    /// Points of the segment a→b seen from the origin, every `step` metres.
    fn sample(a: (f64, f64), b: (f64, f64), step: f64) -> Vec<Point> {
        let (a, b) = (Point::new(a.0, a.1), Point::new(b.0, b.1));
        let n = ((b - a).norm() / step) as usize;
        (0..=n)
            .map(|i| a + (b - a) * (i as f64 / n as f64))
            .collect()
    }

    /// Three solid walls around the origin (north, east, south), and their model.
    fn three_walls() -> (Scene, WallModel) {
        let scene = Scene {
            task_index: 0,
            fixed: vec![],
            reflectors: vec![],
            walls: vec![
                wall("N", &[(-4.0, 3.0), (4.0, 3.0), (4.0, 3.2), (-4.0, 3.2)]),
                wall("E", &[(4.0, -3.0), (4.2, -3.0), (4.2, 3.0), (4.0, 3.0)]),
                wall("S", &[(-4.0, -3.2), (4.0, -3.2), (4.0, -3.0), (-4.0, -3.0)]),
            ],
        };
        let model = WallModel::new(&scene, false, &[], 0.3);
        (scene, model)
    }

    /// The default wall tolerance: 10 mm, 0.1°.
    /// A noise-free scan from the origin of [`three_walls`] with the north
    /// wall standing 20 mm north of its drawn line.
    fn north_wall_off_scan() -> Vec<Point> {
        let mut pts = sample((-3.9, 3.02), (3.9, 3.02), 0.02);
        pts.extend(sample((4.0, -2.9), (4.0, 2.9), 0.02));
        pts.extend(sample((-3.9, -3.0), (3.9, -3.0), 0.02));
        pts
    }

    /// The joint fit of [`north_wall_off_scan`] from the true pose, with
    /// `map`'s beliefs and the walls `free` left out.
    fn fit_north_wall_off(map: &WallMap, free: &[String]) -> JointFit {
        let (scene, model) = three_walls();
        let pts = north_wall_off_scan();
        let at = pose(0.0, 0.0, 0.0);
        fit_jointly(
            &model,
            &scene,
            &pts,
            &at,
            0.003,
            &tolerance(),
            map,
            free,
            &[],
        )
        .unwrap()
    }

    fn tolerance() -> ReferenceSigmas {
        ReferenceSigmas {
            wall_m: 0.01,
            wall_rad: 0.1f64.to_radians(),
            fixed_m: 0.002,
        }
    }

    /// A 0.4 m plate seen at a slant (34–43° of incidence) beside
    /// [`three_walls`], on a 10 mm lidar: its rotation comes out unbiased.
    /// The range noise moves each point along its beam, so along the plate
    /// as well as across it; levers taken at the points turn the plate by
    /// 0.016° here, seven times this test's standard error.
    #[test]
    fn a_plate_seen_at_a_slant_is_not_turned_by_the_range_noise() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (mut scene, _) = three_walls();
        scene.walls.push(wall(
            "P",
            &[(1.0, 1.5), (1.4, 1.5), (1.4, 1.53), (1.0, 1.53)],
        ));
        let model = WallModel::new(&scene, false, &[], 0.3);
        // What the beams from the origin hit: N where P does not hide it.
        let mut truth = sample((-3.9, 3.0), (1.9, 3.0), 0.01);
        truth.extend(sample((1.0, 1.5), (1.4, 1.5), 0.002));
        truth.extend(sample((2.9, 3.0), (3.9, 3.0), 0.01));
        truth.extend(sample((4.0, 2.9), (4.0, -2.9), 0.01));
        truth.extend(sample((3.9, -3.0), (-3.9, -3.0), 0.01));
        let sigma = 0.01;
        let noise = Normal::new(0.0, sigma).unwrap();
        let turns: Vec<f64> = (0..100)
            .map(|seed| {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let pts: Vec<Point> = (truth.iter())
                    .map(|p| p + p.coords.normalize() * noise.sample(&mut rng))
                    .collect();
                let fit = fit_jointly(
                    &model,
                    &scene,
                    &pts,
                    &pose(0.0, 0.0, 0.0),
                    sigma,
                    &tolerance(),
                    &WallMap::default(),
                    &[],
                    &[],
                )
                .unwrap();
                let offsets = fit.offsets_at(&fit.pose, &fit.covariance);
                let (_, b) = offsets.iter().find(|(w, _)| w.id == "P").unwrap();
                b.mean[2] + fit.pose.rotation.angle()
            })
            .collect();
        let n = turns.len() as f64;
        let mean = turns.iter().sum::<f64>() / n;
        let sd = (turns.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        assert!(
            mean.abs() <= 3.0 * sd / n.sqrt(),
            "turned {:.4}° (standard error {:.4}°)",
            mean.to_degrees(),
            (sd / n.sqrt()).to_degrees()
        );
    }

    #[test]
    fn walls_where_drawn_give_the_pose_exactly() {
        let (scene, model) = three_walls();
        // The lidar at (0.3, -0.2, 0.1): points in its frame.
        let truth = pose(0.3, -0.2, 0.1);
        let mut world = sample((-3.9, 3.0), (3.9, 3.0), 0.02);
        world.extend(sample((4.0, -2.9), (4.0, 2.9), 0.02));
        world.extend(sample((-3.9, -3.0), (3.9, -3.0), 0.02));
        let pts: Vec<Point> = world.iter().map(|w| truth.inverse() * w).collect();
        let sig = tolerance();
        let start = pose(0.31, -0.21, 0.102);
        let fit = fit_jointly(
            &model,
            &scene,
            &pts,
            &start,
            0.003,
            &sig,
            &WallMap::new(),
            &[],
            &[],
        )
        .unwrap();
        let e = fit.pose.inverse() * truth;
        assert!(
            e.translation.vector.norm() < 1e-6 && e.rotation.angle().abs() < 1e-8,
            "{e:?}"
        );
    }

    #[test]
    fn a_wall_off_its_line_is_measured_and_widens_the_pose() {
        // Three solid walls around the origin; the north wall stands 20 mm
        // north of its drawn line. Scan noise-free from the true pose (0, 0, 0).
        let fit = fit_north_wall_off(&WallMap::new(), &[]);
        // Walls only: the pose is as uncertain as the walls (σ ≈ 10 mm / √k),
        // never the sub-millimetre of a drawing taken as exact.
        let sy = fit.covariance[(1, 1)].sqrt();
        assert!(sy > 0.004 && sy < 0.012, "σ_y {sy}");
        // Given the true pose exactly, the north wall's offset is its 20 mm,
        // the others' zero.
        let at = fit.offsets_at(&pose(0.0, 0.0, 0.0), &Matrix3::zeros());
        for (w, b) in at {
            let shift_north = b.mean[0] * w.frame.normal.y;
            let want = if w.id == "N" { 0.02 } else { 0.0 };
            if w.id != "E" {
                assert!((shift_north - want).abs() < 5e-4, "{} {:?}", w.id, b.mean);
            }
            // One face seen: the centreline is known to the thickness's σ.
            assert!(b.sigma()[0] < 0.0015, "{} {:?}", w.id, b.sigma());
        }
    }

    /// Each wall's offset is its block of the joint posterior, with the
    /// walls' priors correlated (a second station on the map of a first)
    /// and at a pose and covariance other than the fit's.
    #[test]
    fn offsets_are_the_blocks_of_the_joint_posterior() {
        let fit = |map: &WallMap| fit_north_wall_off(map, &[]);
        let mut map = WallMap::new();
        let first = fit(&map);
        map.update(&first.joint_at(&first.pose, &first.covariance));
        let second = fit(&map);
        assert!(second.group.is_some() && second.group_solved.is_some());
        let p = pose(0.001, -0.002, 0.0005);
        let c = Matrix3::from_diagonal(&Vector3::new(4e-6, 9e-6, 1e-7));
        let (mean, cov) = second.posterior(&p, &c, |_| true);
        for (i, (w, b)) in second.offsets_at(&p, &c).into_iter().enumerate() {
            let want = super::super::map::block(&mean, &cov, i);
            let m = (b.mean() - want.mean()).amax();
            let v = (b.cov() - want.cov()).amax() / want.cov().amax();
            assert!(m < 1e-12 && v < 1e-9, "{}: mean {m}, cov {v}", w.id);
        }
        // A wall left out is left out of the map's posterior, the others'
        // rows as the whole posterior has them.
        let freed = second.walls[0].id.clone();
        let third = fit_north_wall_off(&map, std::slice::from_ref(&freed));
        let (mean, cov) = third.posterior(&p, &c, |_| true);
        let j = third.joint_at(&p, &c);
        assert!(!j.ids.contains(&freed) && j.ids.len() + 1 == third.walls.len());
        let rows: Vec<usize> = (third.walls.iter().enumerate())
            .filter(|(_, w)| !w.free)
            .flat_map(|(i, _)| 4 * i..4 * i + 4)
            .collect();
        let want = cov.select_rows(rows.iter()).select_columns(rows.iter());
        assert!((j.cov - &want).amax() <= 1e-12 * want.amax());
        assert!((j.mean - mean.select_rows(rows.iter())).amax() < 1e-12);
    }

    /// The Woodbury solve is the information form's: H_CC⁻¹ = (P⁻¹ + D)⁻¹,
    /// its products and H_CC⁻¹ P⁻¹ δ, on random covariances and data blocks
    /// of rank 1 to 4 (a wall seen on one face has no along-shift data).
    #[test]
    fn the_group_solve_is_the_inverse_of_the_information() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for walls in [2, 5, 17] {
            let n = 4 * walls;
            // P: a correlated covariance at the scale of the tolerances.
            let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-0.01..0.01));
            let p = &a * a.transpose() + DMatrix::identity(n, n) * 1e-6;
            let h_oo: Vec<Matrix4<f64>> = (0..walls)
                .map(|i| {
                    let rank = 1 + i % 4;
                    let j = nalgebra::OMatrix::<f64, nalgebra::Dyn, nalgebra::U4>::from_fn(
                        rank,
                        |_, _| rng.random_range(-300.0..300.0),
                    );
                    j.transpose() * j
                })
                .collect();
            let mut h_cc = p.clone().try_inverse().unwrap();
            for (i, h) in h_oo.iter().enumerate() {
                let mut d = h_cc.view_mut((4 * i, 4 * i), (4, 4));
                d += h;
            }
            let want = h_cc.clone().try_inverse().unwrap();
            let solve = GroupSolve::new(&p, &h_oo).unwrap();
            let got = solve.covariance();
            let rel = |a: &DMatrix<f64>, b: &DMatrix<f64>| (a - b).amax() / b.amax();
            assert!(rel(&got, &want) < 1e-8, "{walls}: {}", rel(&got, &want));
            let v = DMatrix::from_fn(n, 3, |_, _| rng.random_range(-1.0..1.0));
            assert!(
                rel(&solve.apply(&v), &(&want * &v)) < 1e-8,
                "{walls}: apply"
            );
            let delta = DMatrix::from_fn(n, 1, |_, _| rng.random_range(-0.01..0.01));
            let pull = &want * p.clone().try_inverse().unwrap() * &delta;
            let rel_pull = rel(&solve.apply_prior_inverse(&delta), &pull);
            assert!(rel_pull < 1e-8, "{walls}: prior pull {rel_pull}");
        }
    }
}
