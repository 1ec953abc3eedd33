//! The walls measured so far, as one Gaussian: every wall's offset from its
//! drawn pose and the correlations between them.
//!
//! A station measures the walls in view together with the robot's pose, so
//! their offsets share that pose's error: a heading error turns every wall
//! seen there by the same angle. Carried wall by wall, those shared errors
//! would be averaged away at the next station as if independent, and the
//! pose there would be overconfident. The map keeps them: a station's
//! posterior over the walls in view V replaces their joint belief, and every
//! other wall W correlated with them follows by Gaussian conditioning
//! (the data touched V only):
//!
//! μ_W ← μ_W + A (μ'_V − μ_V), Σ_WV ← A Σ'_VV, Σ_WW ← Σ_WW − A (Σ_VV − Σ'_VV) Aᵀ,
//! with A = Σ_WV Σ_VV⁻¹.
//!
//! The dense part is bounded ([`MAX_CORRELATED_WALLS`]): beyond it the walls
//! seen longest ago keep their own belief and lose their correlations.

use super::joint::OffsetBelief;
use nalgebra::{DMatrix, DVector, Matrix4, Vector4};
use std::collections::BTreeMap;

/// Walls whose correlations are carried, at most: a station's update costs
/// O(n² · walls in view), n four times this. A robot that comes back to a
/// wall after this many others were measured sees it as independent.
pub const MAX_CORRELATED_WALLS: usize = 64;

/// A joint belief over some walls: their ids, and mean and covariance of
/// their offsets stacked four by four in that order.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointBelief {
    /// Wall or fixed-structure ids.
    pub ids: Vec<String>,
    /// Stacked offsets (normal shift, along shift, rotation, thickness change).
    pub mean: DVector<f64>,
    /// Their covariance.
    pub cov: DMatrix<f64>,
}

impl JointBelief {
    /// Wall `i`'s own belief.
    pub fn marginal(&self, i: usize) -> OffsetBelief {
        block(&self.mean, &self.cov, i)
    }
}

/// The belief of wall `i` of offsets stacked four by four.
pub(crate) fn block(mean: &DVector<f64>, cov: &DMatrix<f64>, i: usize) -> OffsetBelief {
    let m = Vector4::from_iterator(mean.rows(4 * i, 4).iter().copied());
    let c: Matrix4<f64> = cov.fixed_view::<4, 4>(4 * i, 4 * i).into_owned();
    OffsetBelief::from_parts(&m, &c)
}

/// The walls measured so far (see the module's text).
///
/// The dense mean and covariance are held at a capacity of
/// [`MAX_CORRELATED_WALLS`] and some slack, the correlated walls in the
/// first slots and zeros beyond them: a station's new walls take the next
/// slots and a detached wall's slot takes the last one's, so an update
/// neither reallocates nor moves the matrices.
#[derive(Clone, Debug, Default)]
pub struct WallMap {
    /// The walls whose correlations are carried, by slot.
    ids: Vec<String>,
    slot: BTreeMap<String, usize>,
    /// The slots' stacked offsets, 4 · capacity rows (zero past the walls).
    mean: DVector<f64>,
    /// Their covariance, 4 · capacity square (zero past the walls).
    cov: DMatrix<f64>,
    /// When each slot was last measured (update count).
    seen: Vec<u64>,
    /// When each slot's wall became correlated (a count): of the walls
    /// measured longest ago, the first correlated is detached first.
    joined: Vec<u64>,
    joins: u64,
    clock: u64,
    /// Walls measured but no longer correlated with the rest.
    detached: BTreeMap<String, OffsetBelief>,
}

/// Slots held beyond [`MAX_CORRELATED_WALLS`]: a station's new walls
/// before the oldest are detached (more grow the matrices).
const SLACK_WALLS: usize = 16;

impl WallMap {
    /// An empty map: every wall at its tolerance prior.
    pub fn new() -> WallMap {
        WallMap::default()
    }

    /// True when no wall has been measured.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty() && self.detached.is_empty()
    }

    /// Wall `id`'s own belief, when it has been measured.
    pub fn belief(&self, id: &str) -> Option<OffsetBelief> {
        match self.slot.get(id) {
            Some(&s) => Some(block(&self.mean, &self.cov, s)),
            None => self.detached.get(id).cloned(),
        }
    }

    /// True when wall `id`'s correlations with the other walls are carried.
    pub fn is_correlated(&self, id: &str) -> bool {
        self.slot.contains_key(id)
    }

    /// The joint belief over the correlated walls `ids` (each must be
    /// [`is_correlated`](Self::is_correlated)).
    pub fn joint(&self, ids: &[&str]) -> Option<JointBelief> {
        let slots: Vec<usize> = ids
            .iter()
            .map(|id| self.slot.get(*id).copied())
            .collect::<Option<_>>()?;
        let rows = stacked(&slots);
        Some(JointBelief {
            ids: ids.iter().map(|s| s.to_string()).collect(),
            mean: self.mean.select_rows(rows.iter()),
            cov: self
                .cov
                .select_rows(rows.iter())
                .select_columns(rows.iter()),
        })
    }

    /// Takes in a station's posterior over the walls it measured. Walls
    /// correlated before entered the station with their joint belief
    /// here; the others with a belief independent of every wall. A
    /// posterior whose mean or covariance does not match its walls is
    /// ignored.
    ///
    /// Beyond [`MAX_CORRELATED_WALLS`] the walls measured longest ago are
    /// detached (of those measured as long ago, the first correlated). Which
    /// they are is known before anything moves, so a detached wall's belief
    /// is its block of the conditioned map (or of the posterior), and only
    /// the walls kept are written: a station that sees more walls than are
    /// correlated costs no more than one that sees as many.
    pub fn update(&mut self, post: &JointBelief) {
        let np = 4 * post.ids.len();
        if post.mean.len() != np || post.cov.shape() != (np, np) {
            return;
        }
        self.clock += 1;
        // (index in `post`, slot) of the walls the map correlates already.
        let old: Vec<(usize, usize)> = (post.ids.iter().enumerate())
            .filter_map(|(i, id)| self.slot.get(id).map(|&s| (i, s)))
            .collect();
        let mut in_post = vec![false; self.ids.len()];
        for &(_, s) in &old {
            in_post[s] = true;
        }
        // Each wall's detach order after the update (seen, joined): the
        // posterior's are seen now, its new walls join in its order.
        let mut joins = self.joins;
        let post_keys: Vec<(u64, u64)> = (post.ids.iter())
            .map(|id| match self.slot.get(id) {
                Some(&s) => (self.clock, self.joined[s]),
                None => {
                    joins += 1;
                    (self.clock, joins - 1)
                }
            })
            .collect();
        let rest: Vec<usize> = (0..self.ids.len()).filter(|&s| !in_post[s]).collect();
        let mut keys: Vec<(u64, u64)> = (rest.iter())
            .map(|&s| (self.seen[s], self.joined[s]))
            .chain(post_keys.iter().copied())
            .collect();
        let excess = keys.len().saturating_sub(MAX_CORRELATED_WALLS);
        let cut = (excess > 0).then(|| *keys.select_nth_unstable(excess - 1).1);
        let gone = |k: (u64, u64)| cut.is_some_and(|c| k <= c);
        let (rest_gone, rest_kept): (Vec<usize>, Vec<usize>) =
            (rest.iter()).partition(|&&s| gone((self.seen[s], self.joined[s])));
        let post_kept: Vec<usize> = (0..post.ids.len())
            .filter(|&i| !gone(post_keys[i]))
            .collect();

        let conditioned = self.condition(post, &old, &rest_kept, &rest_gone, &post_kept);
        // The detached: their blocks of the conditioned map, of the posterior.
        for (j, &s) in rest_gone.iter().enumerate() {
            let mut b = block(&self.mean, &self.cov, s);
            if let Some(c) = &conditioned {
                let m = b.mean()
                    + Vector4::from_iterator(
                        c.d_mean.rows(4 * (rest_kept.len() + j), 4).iter().copied(),
                    );
                b = OffsetBelief::from_parts(&m, &(b.cov() - c.gone_cov[j]));
            }
            self.detached.insert(self.ids[s].clone(), b);
        }
        for i in (0..post.ids.len()).filter(|&i| gone(post_keys[i])) {
            (self.detached).insert(post.ids[i].clone(), block(&post.mean, &post.cov, i));
        }
        // The rest kept: conditioned in place.
        if let Some(c) = &conditioned {
            let rw = stacked(&rest_kept);
            for (i, &r) in rw.iter().enumerate() {
                self.mean[r] += c.d_mean[i];
            }
            for (j, &k) in rw.iter().enumerate() {
                for (i, &r) in rw.iter().enumerate() {
                    self.cov[(r, k)] -= c.d_cov[(i, j)];
                }
            }
        }
        // Only the kept walls keep their slots; the posterior's new walls
        // take the next.
        let mut keep = vec![false; self.ids.len()];
        for &s in &rest_kept {
            keep[s] = true;
        }
        for &i in &post_kept {
            if let Some(&s) = self.slot.get(&post.ids[i]) {
                keep[s] = true;
            }
        }
        let rest_ids: Vec<String> = rest_kept.iter().map(|&s| self.ids[s].clone()).collect();
        self.retain_slots(&keep);
        for &i in &post_kept {
            let id = &post.ids[i];
            if !self.slot.contains_key(id) {
                self.detached.remove(id);
                self.grow(id, post_keys[i].1);
            }
        }
        self.joins = joins;
        let rp = stacked(
            &(post_kept
                .iter()
                .map(|&i| self.slot[&post.ids[i]])
                .collect::<Vec<_>>()),
        );
        let pk = stacked(&post_kept);
        for (b, &rb) in rp.iter().enumerate() {
            for (a, &ra) in rp.iter().enumerate() {
                self.cov[(ra, rb)] = post.cov[(pk[a], pk[b])];
            }
        }
        for (a, &ra) in rp.iter().enumerate() {
            self.mean[ra] = post.mean[pk[a]];
        }
        if let Some(c) = &conditioned {
            let rw = stacked(&(rest_ids.iter().map(|id| self.slot[id]).collect::<Vec<_>>()));
            // Each loop down the columns it writes (the matrix is larger
            // than the cache).
            for (j, &k) in rp.iter().enumerate() {
                for (i, &r) in rw.iter().enumerate() {
                    self.cov[(r, k)] = c.cross[(i, j)];
                }
            }
            for (i, &r) in rw.iter().enumerate() {
                for (j, &k) in rp.iter().enumerate() {
                    self.cov[(k, r)] = c.cross[(i, j)];
                }
            }
        }
        for &i in &post_kept {
            let s = self.slot[&post.ids[i]];
            self.seen[s] = self.clock;
        }
        symmetrize(&mut self.cov, 4 * self.ids.len());
    }

    /// What conditioning on `post` does to the correlated walls not in it
    /// (`kept` then `gone`, by slot); `old` pairs each of `post`'s walls in
    /// the map (its index in `post`, its slot). The covariance's change in
    /// full for the kept, as blocks for the gone (they are detached), and
    /// the kept's covariance with `post_kept` (indices in `post`). `None`
    /// when nothing changes.
    fn condition(
        &self,
        post: &JointBelief,
        old: &[(usize, usize)],
        kept: &[usize],
        gone: &[usize],
        post_kept: &[usize],
    ) -> Option<Conditioned> {
        if old.is_empty() || kept.len() + gone.len() == 0 {
            return None;
        }
        let rv = stacked(&old.iter().map(|&(_, s)| s).collect::<Vec<_>>());
        let rp = stacked(&old.iter().map(|&(i, _)| i).collect::<Vec<_>>());
        let rw = stacked(&kept.iter().chain(gone).copied().collect::<Vec<_>>());
        let nk = 4 * kept.len();
        let s_vv = DMatrix::from_fn(rv.len(), rv.len(), |i, j| self.cov[(rv[i], rv[j])]);
        let s_vw = DMatrix::from_fn(rv.len(), rw.len(), |i, j| self.cov[(rv[i], rw[j])]);
        // Aᵀ = Σ_VV⁻¹ Σ_VW, by Cholesky (Σ_VV is a covariance), by LU when
        // rounding left it not quite positive definite.
        let at = match s_vv.clone().cholesky() {
            Some(c) => c.solve(&s_vw),
            None => s_vv.clone().lu().solve(&s_vw)?,
        };
        let a = at.transpose();
        let diff = DVector::from_fn(rv.len(), |i, _| post.mean[rp[i]] - self.mean[rv[i]]);
        let d_mean = &a * diff;
        let m = DMatrix::from_fn(rv.len(), rv.len(), |i, j| {
            s_vv[(i, j)] - post.cov[(rp[i], rp[j])]
        });
        let m_at = m * &at;
        let d_cov = a.rows(0, nk) * m_at.columns(0, nk);
        let gone_cov = (0..gone.len())
            .map(|j| {
                let c = nk + 4 * j;
                Matrix4::from_fn(|r, k| a.row(c + r).dot(&m_at.column(c + k).transpose()))
            })
            .collect();
        // The kept reach the posterior's walls only through the old ones.
        let pk = stacked(post_kept);
        let post_v = DMatrix::from_fn(rp.len(), pk.len(), |i, j| post.cov[(rp[i], pk[j])]);
        let cross = a.rows(0, nk) * post_v;
        Some(Conditioned {
            d_mean,
            d_cov,
            gone_cov,
            cross,
        })
    }

    /// Drops the slots not in `keep`, the others moved down in order (their
    /// beliefs and correlations unchanged), zeros past them.
    fn retain_slots(&mut self, keep: &[bool]) {
        let n = self.ids.len();
        let to: Vec<usize> = (0..n).filter(|&s| keep[s]).collect();
        if to.len() == n {
            return;
        }
        // Column by column, each moved to an index no higher: a source is
        // read before anything is written over it.
        for (cn, &co) in to.iter().enumerate() {
            for k in 0..4 {
                for (rn, &ro) in to.iter().enumerate() {
                    for l in 0..4 {
                        self.cov[(4 * rn + l, 4 * cn + k)] = self.cov[(4 * ro + l, 4 * co + k)];
                    }
                }
            }
            for k in 0..4 {
                self.mean[4 * cn + k] = self.mean[4 * co + k];
            }
        }
        let (m, old) = (4 * to.len(), 4 * n);
        self.cov.view_mut((m, 0), (old - m, old)).fill(0.0);
        self.cov.view_mut((0, m), (m, old - m)).fill(0.0);
        self.mean.rows_mut(m, old - m).fill(0.0);
        for s in (0..n).filter(|&s| !keep[s]) {
            self.slot.remove(&self.ids[s]);
        }
        self.ids = to
            .iter()
            .map(|&s| std::mem::take(&mut self.ids[s]))
            .collect();
        self.seen = to.iter().map(|&s| self.seen[s]).collect();
        self.joined = to.iter().map(|&s| self.joined[s]).collect();
        for (s, id) in self.ids.iter().enumerate() {
            self.slot.insert(id.clone(), s);
        }
    }

    /// A new slot for `id`, uncorrelated with every other (its rows are
    /// zero already), joined at `joined`.
    fn grow(&mut self, id: &str, joined: u64) {
        let n = self.ids.len();
        if 4 * (n + 1) > self.mean.len() {
            let cap = 4 * (MAX_CORRELATED_WALLS + SLACK_WALLS).max(2 * n);
            let mut cov = DMatrix::zeros(cap, cap);
            cov.view_mut((0, 0), (4 * n, 4 * n))
                .copy_from(&self.cov.view((0, 0), (4 * n, 4 * n)));
            let mut mean = DVector::zeros(cap);
            mean.rows_mut(0, 4 * n).copy_from(&self.mean.rows(0, 4 * n));
            (self.cov, self.mean) = (cov, mean);
        }
        self.slot.insert(id.to_string(), n);
        self.ids.push(id.to_string());
        self.seen.push(self.clock);
        self.joined.push(joined);
    }
}

/// Conditioning the rest of the map on a station's posterior.
struct Conditioned {
    /// The means' change, the kept walls' then the gone's.
    d_mean: DVector<f64>,
    /// The kept walls' covariance change.
    d_cov: DMatrix<f64>,
    /// Each gone wall's covariance change.
    gone_cov: Vec<Matrix4<f64>>,
    /// The kept walls' covariance with the posterior's kept walls.
    cross: DMatrix<f64>,
}

/// Makes the leading `n` × `n` block of `m` symmetric again (rounding):
/// each pair of entries becomes their mean, as ½ (M + Mᵀ) does. Tile by
/// tile, so that the transposed reads stay in the cache.
fn symmetrize(m: &mut DMatrix<f64>, n: usize) {
    const TILE: usize = 16;
    for bj in (0..n).step_by(TILE) {
        for bi in (bj..n).step_by(TILE) {
            for j in bj..(bj + TILE).min(n) {
                for i in bi.max(j + 1)..(bi + TILE).min(n) {
                    let v = 0.5 * (m[(i, j)] + m[(j, i)]);
                    m[(i, j)] = v;
                    m[(j, i)] = v;
                }
            }
        }
    }
}

/// The rows of the stacked offsets of `slots`.
fn stacked(slots: &[usize]) -> Vec<usize> {
    slots.iter().flat_map(|&s| 4 * s..4 * s + 4).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The map as first written (dense matrices grown and shrunk per
    /// station, Σ_VV inverted by LU): the reference the map must agree with.
    mod reference {
        use super::super::{JointBelief, MAX_CORRELATED_WALLS, OffsetBelief, block, stacked};
        use nalgebra::{DMatrix, DVector};
        use std::collections::BTreeMap;

        /// Conditioning the rest of the map on a station's posterior.
        struct Conditioned {
            d_mean: DVector<f64>,
            d_cov: DMatrix<f64>,
            cross: DMatrix<f64>,
        }

        #[derive(Default)]
        pub struct Reference {
            pub ids: Vec<String>,
            slot: BTreeMap<String, usize>,
            mean: DVector<f64>,
            cov: DMatrix<f64>,
            seen: Vec<u64>,
            clock: u64,
            detached: BTreeMap<String, OffsetBelief>,
        }

        impl Reference {
            pub fn belief(&self, id: &str) -> Option<OffsetBelief> {
                match self.slot.get(id) {
                    Some(&s) => Some(block(&self.mean, &self.cov, s)),
                    None => self.detached.get(id).cloned(),
                }
            }

            pub fn is_correlated(&self, id: &str) -> bool {
                self.slot.contains_key(id)
            }

            /// Mean and covariance over the correlated walls `ids`.
            pub fn joint(&self, ids: &[&str]) -> (DVector<f64>, DMatrix<f64>) {
                let slots: Vec<usize> = ids.iter().map(|id| self.slot[*id]).collect();
                let rows = stacked(&slots);
                (
                    self.mean.select_rows(rows.iter()),
                    self.cov
                        .select_rows(rows.iter())
                        .select_columns(rows.iter()),
                )
            }

            /// Takes in a station's posterior over the walls it measured. Walls
            /// correlated before entered the station with their joint belief
            /// here; the others with a belief independent of every wall.
            pub fn update(&mut self, post: &JointBelief) {
                self.clock += 1;
                // (index in `post`, slot) of the walls the map correlates already.
                let old: Vec<(usize, usize)> = (post.ids.iter().enumerate())
                    .filter_map(|(i, id)| self.slot.get(id).map(|&s| (i, s)))
                    .collect();
                let in_post: Vec<usize> = old.iter().map(|&(_, s)| s).collect();
                let rest: Vec<usize> = (0..self.ids.len())
                    .filter(|s| !in_post.contains(s))
                    .collect();
                let conditioned = self.condition(post, &old, &rest);
                for id in &post.ids {
                    if !self.slot.contains_key(id) {
                        self.detached.remove(id);
                        self.grow(id);
                    }
                }
                let rp = stacked(&(post.ids.iter().map(|id| self.slot[id]).collect::<Vec<_>>()));
                for (a, &ra) in rp.iter().enumerate() {
                    self.mean[ra] = post.mean[a];
                    for (b, &rb) in rp.iter().enumerate() {
                        self.cov[(ra, rb)] = post.cov[(a, b)];
                    }
                }
                if let Some(c) = conditioned {
                    let rw = stacked(&rest);
                    for (i, &r) in rw.iter().enumerate() {
                        self.mean[r] += c.d_mean[i];
                        for (j, &k) in rw.iter().enumerate() {
                            self.cov[(r, k)] -= c.d_cov[(i, j)];
                        }
                        for (j, &k) in rp.iter().enumerate() {
                            self.cov[(r, k)] = c.cross[(i, j)];
                            self.cov[(k, r)] = c.cross[(i, j)];
                        }
                    }
                }
                for id in &post.ids {
                    let s = self.slot[id];
                    self.seen[s] = self.clock;
                }
                self.cov = 0.5 * (&self.cov + self.cov.transpose());
                while self.ids.len() > MAX_CORRELATED_WALLS {
                    self.detach_oldest();
                }
            }

            /// What conditioning on `post` does to the correlated walls `rest` not
            /// in it; `old` pairs each of `post`'s walls in the map (its index in
            /// `post`, its slot). `None` when nothing changes.
            fn condition(
                &self,
                post: &JointBelief,
                old: &[(usize, usize)],
                rest: &[usize],
            ) -> Option<Conditioned> {
                if old.is_empty() || rest.is_empty() {
                    return None;
                }
                let rv = stacked(&old.iter().map(|&(_, s)| s).collect::<Vec<_>>());
                let rp = stacked(&old.iter().map(|&(i, _)| i).collect::<Vec<_>>());
                let rw = stacked(rest);
                let s_vv = self.cov.select_rows(rv.iter()).select_columns(rv.iter());
                let s_wv = self.cov.select_rows(rw.iter()).select_columns(rv.iter());
                let a = &s_wv * s_vv.clone().try_inverse()?;
                let d_mean =
                    &a * (post.mean.select_rows(rp.iter()) - self.mean.select_rows(rv.iter()));
                let post_vv = post.cov.select_rows(rp.iter()).select_columns(rp.iter());
                let d_cov = &a * (s_vv - post_vv) * a.transpose();
                // The rest reach the posterior's new walls only through the old ones.
                let cross = &a * post.cov.select_rows(rp.iter());
                Some(Conditioned {
                    d_mean,
                    d_cov,
                    cross,
                })
            }

            /// A new slot for `id`, uncorrelated with every other.
            fn grow(&mut self, id: &str) {
                let n = 4 * self.ids.len();
                self.slot.insert(id.to_string(), self.ids.len());
                self.ids.push(id.to_string());
                self.seen.push(self.clock);
                self.mean = self.mean.clone().insert_rows(n, 4, 0.0);
                self.cov = self
                    .cov
                    .clone()
                    .insert_rows(n, 4, 0.0)
                    .insert_columns(n, 4, 0.0);
            }

            /// The wall measured longest ago keeps its own belief and loses its
            /// correlations.
            fn detach_oldest(&mut self) {
                let Some(s) = (0..self.ids.len()).min_by_key(|&s| (self.seen[s], s)) else {
                    return;
                };
                let id = self.ids[s].clone();
                if let Some(b) = self.belief(&id) {
                    self.detached.insert(id, b);
                }
                self.ids.remove(s);
                self.seen.remove(s);
                self.mean = self.mean.clone().remove_rows(4 * s, 4);
                self.cov = self
                    .cov
                    .clone()
                    .remove_rows(4 * s, 4)
                    .remove_columns(4 * s, 4);
                self.slot = (self.ids.iter().enumerate())
                    .map(|(i, id)| (id.clone(), i))
                    .collect();
            }
        }
    }

    /// A linear station: measures `seen` walls' offsets through `h` (rows ×
    /// 4·|seen|) with noise σ. Its posterior over `seen` from the map's
    /// belief (the joint where correlated, else `prior`), by the Kalman
    /// update.
    fn station(
        map: &WallMap,
        seen: &[&str],
        prior: &OffsetBelief,
        h: &DMatrix<f64>,
        z: &DVector<f64>,
        sigma: f64,
    ) -> JointBelief {
        let n = 4 * seen.len();
        let (mut mean, mut cov) = (DVector::zeros(n), DMatrix::zeros(n, n));
        let correlated: Vec<usize> = (0..seen.len())
            .filter(|&i| map.is_correlated(seen[i]))
            .collect();
        let ids: Vec<&str> = correlated.iter().map(|&i| seen[i]).collect();
        let j = map.joint(&ids).unwrap();
        for (a, &ia) in correlated.iter().enumerate() {
            mean.rows_mut(4 * ia, 4).copy_from(&j.mean.rows(4 * a, 4));
            for (b, &ib) in correlated.iter().enumerate() {
                cov.view_mut((4 * ia, 4 * ib), (4, 4))
                    .copy_from(&j.cov.view((4 * a, 4 * b), (4, 4)));
            }
        }
        for i in (0..seen.len()).filter(|i| !correlated.contains(i)) {
            let b = map.belief(seen[i]).unwrap_or_else(|| prior.clone());
            mean.rows_mut(4 * i, 4).copy_from(&b.mean());
            cov.view_mut((4 * i, 4 * i), (4, 4)).copy_from(&b.cov());
        }
        let r = DMatrix::identity(h.nrows(), h.nrows()) * sigma * sigma;
        let s = h * &cov * h.transpose() + r;
        let k = &cov * h.transpose() * s.try_inverse().unwrap();
        let mean = &mean + &k * (z - h * &mean);
        let cov = (DMatrix::identity(n, n) - &k * h) * &cov;
        JointBelief {
            ids: seen.iter().map(|s| s.to_string()).collect(),
            mean,
            cov,
        }
    }

    /// Stations that see overlapping sets of walls, taken in one at a time,
    /// give the posterior that all of them together give (the batch
    /// least-squares solution): the map loses nothing between stations.
    #[test]
    fn station_by_station_equals_all_at_once() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let walls = ["a", "b", "c", "d", "e"];
        let prior = OffsetBelief::tolerance(0.01, 0.002);
        let views: [&[&str]; 4] = [&["a", "b"], &["b", "c", "d"], &["d", "e"], &["a", "e"]];
        let sigma = 0.003;
        let mut map = WallMap::new();
        // The batch: every station's rows over all five walls.
        let (mut big_h, mut big_z) = (Vec::new(), Vec::new());
        for seen in views {
            let m = 5;
            let h = DMatrix::from_fn(m, 4 * seen.len(), |_, _| rng.random_range(-1.0..1.0));
            let z = DVector::from_fn(m, |_, _| rng.random_range(-0.01..0.01));
            for r in 0..m {
                let mut row = vec![0.0; 20];
                for (i, id) in seen.iter().enumerate() {
                    let w = walls.iter().position(|x| x == id).unwrap();
                    for c in 0..4 {
                        row[4 * w + c] = h[(r, 4 * i + c)];
                    }
                }
                big_h.push(row);
                big_z.push(z[r]);
            }
            let post = station(&map, seen, &prior, &h, &z, sigma);
            map.update(&post);
        }
        let h = DMatrix::from_fn(big_h.len(), 20, |r, c| big_h[r][c]);
        let z = DVector::from_vec(big_z);
        let p0 = DMatrix::from_fn(20, 20, |r, c| {
            if r == c {
                prior.cov()[(r % 4, r % 4)]
            } else {
                0.0
            }
        });
        let info = p0.try_inverse().unwrap() + h.transpose() * &h / (sigma * sigma);
        let cov = info.try_inverse().unwrap();
        let mean = &cov * h.transpose() * z / (sigma * sigma);
        let all = map.joint(&walls).unwrap();
        for r in 0..20 {
            assert!(
                (all.mean[r] - mean[r]).abs() < 1e-9,
                "mean {r}: {} vs {}",
                all.mean[r],
                mean[r]
            );
            for c in 0..20 {
                let tol = 1e-9 * cov[(r, r)].max(cov[(c, c)]);
                assert!((all.cov[(r, c)] - cov[(r, c)]).abs() < tol, "cov {r},{c}");
            }
        }
    }

    #[test]
    fn beyond_the_bound_the_oldest_walls_keep_their_own_belief() {
        let mut map = WallMap::new();
        let b = OffsetBelief::tolerance(0.004, 0.001);
        for i in 0..MAX_CORRELATED_WALLS + 3 {
            let id = format!("w{i}");
            map.update(&JointBelief {
                ids: vec![id],
                mean: DVector::from_element(4, i as f64 * 1e-4),
                cov: DMatrix::from_fn(4, 4, |r, c| b.covariance[r][c]),
            });
        }
        for i in 0..3 {
            let id = format!("w{i}");
            assert!(!map.is_correlated(&id));
            assert_eq!(map.belief(&id).unwrap().mean[0], i as f64 * 1e-4);
        }
        assert!(map.is_correlated(&format!("w{}", MAX_CORRELATED_WALLS + 2)));
    }

    /// `a` agrees with the reference's `b` to 1e-9 of the scale: of the
    /// mean or its σ, of the σ's product for a covariance.
    fn agree(what: &str, a: (&DVector<f64>, &DMatrix<f64>), b: (&DVector<f64>, &DMatrix<f64>)) {
        let n = b.0.len();
        assert_eq!((a.0.len(), a.1.shape()), (n, (n, n)), "{what}");
        for r in 0..n {
            let sd = b.1[(r, r)].sqrt();
            let tol = 1e-9 * b.0[r].abs().max(sd);
            assert!(
                (a.0[r] - b.0[r]).abs() <= tol,
                "{what}: mean {r}: {} vs {}",
                a.0[r],
                b.0[r]
            );
            for c in 0..n {
                let tol = 1e-9 * (sd * b.1[(c, c)].sqrt());
                let (x, y) = (a.1[(r, c)], b.1[(r, c)]);
                assert!((x - y).abs() <= tol, "{what}: cov {r},{c}: {x} vs {y}");
            }
        }
    }

    /// A long drive (fixed seed) through the map and through the reference:
    /// stations that see a few walls near the robot, old and new, the robot
    /// going round a site of more walls than are correlated (so walls are
    /// detached, and seen again later) and sometimes back, now and then
    /// seeing more walls than are correlated. After every
    /// station the two agree to 1e-9: which walls are correlated, every
    /// wall's belief, and the joint belief over the correlated walls.
    #[test]
    fn the_map_updates_as_the_reference_does() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let prior = OffsetBelief::tolerance(0.01, 0.002);
        let walls: Vec<String> = (0..160).map(|i| format!("w{i}")).collect();
        let (mut map, mut reference) = (WallMap::new(), reference::Reference::default());
        let (mut at, mut reseen, mut most, mut wide) = (0usize, 0, 0, 0);
        for step in 0..600 {
            at = if step % 97 == 60 {
                (at + walls.len() - 70) % walls.len()
            } else {
                (at + rng.random_range(0..4)) % walls.len()
            };
            let mut seen: Vec<&str> = Vec::new();
            // Now and then a station that sees more walls than are correlated.
            let (draws, spread) = if step % 53 == 20 {
                (200, 150)
            } else {
                (10, 12)
            };
            for _ in 0..rng.random_range(1..=draws) {
                let w = walls[(at + rng.random_range(0..spread)) % walls.len()].as_str();
                if !seen.contains(&w) {
                    seen.push(w);
                }
            }
            reseen += (seen.iter())
                .filter(|w| map.belief(w).is_some() && !map.is_correlated(w))
                .count();
            wide += usize::from(seen.len() > MAX_CORRELATED_WALLS);
            let m = 4 * seen.len() + 2;
            let h = DMatrix::from_fn(m, 4 * seen.len(), |_, _| rng.random_range(-1.0..1.0));
            let z = DVector::from_fn(m, |_, _| rng.random_range(-0.01..0.01));
            let post = station(&map, &seen, &prior, &h, &z, 0.003);
            map.update(&post);
            reference.update(&post);
            most = most.max(reference.ids.len());
            for w in &walls {
                assert_eq!(
                    map.is_correlated(w),
                    reference.is_correlated(w),
                    "{step}: {w}"
                );
                match (map.belief(w), reference.belief(w)) {
                    (Some(a), Some(b)) => {
                        let dense = |o: &OffsetBelief| {
                            (
                                DVector::from_column_slice(o.mean().as_slice()),
                                DMatrix::from_column_slice(4, 4, o.cov().as_slice()),
                            )
                        };
                        let (a, b) = (dense(&a), dense(&b));
                        agree(&format!("{step}: {w}"), (&a.0, &a.1), (&b.0, &b.1));
                    }
                    (None, None) => {}
                    (a, b) => panic!("{step}: {w}: {a:?} against {b:?}"),
                }
            }
            let ids: Vec<&str> = reference.ids.iter().map(String::as_str).collect();
            let (b_mean, b_cov) = reference.joint(&ids);
            let a = map.joint(&ids).unwrap();
            agree(
                &format!("{step}: joint"),
                (&a.mean, &a.cov),
                (&b_mean, &b_cov),
            );
        }
        assert_eq!(most, MAX_CORRELATED_WALLS);
        assert!(reseen > 20, "walls detached and seen again: {reseen}");
        assert!(
            wide >= 3,
            "stations that saw more walls than are correlated: {wide}"
        );
    }

    /// A posterior whose mean or covariance does not match its walls is
    /// left out, not a panic.
    #[test]
    fn a_posterior_of_the_wrong_shape_is_ignored() {
        let mut map = WallMap::new();
        for (mean, cov) in [(3, 4), (4, 3), (8, 8)] {
            map.update(&JointBelief {
                ids: vec!["w".into()],
                mean: DVector::zeros(mean),
                cov: DMatrix::identity(cov, cov),
            });
        }
        assert!(map.is_empty());
        map.update(&JointBelief {
            ids: vec!["w".into()],
            mean: DVector::zeros(4),
            cov: DMatrix::identity(4, 4),
        });
        assert!(map.is_correlated("w"));
    }

    /// The tiled symmetrization is ½ (M + Mᵀ) on the leading block, to the
    /// bit, and leaves the rest alone.
    #[test]
    fn symmetrize_is_the_mean_with_the_transpose() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for n in [0, 1, 15, 16, 17, 37, 48] {
            let m = DMatrix::from_fn(50, 50, |_, _| rng.random_range(-1.0..1.0));
            let mut t = m.clone();
            symmetrize(&mut t, n);
            let b = m.view((0, 0), (n, n));
            let want = 0.5 * (b + b.transpose());
            for c in 0..50 {
                for r in 0..50 {
                    let w = if r < n && c < n {
                        want[(r, c)]
                    } else {
                        m[(r, c)]
                    };
                    assert_eq!(t[(r, c)].to_bits(), w.to_bits(), "{n}: {r},{c}");
                }
            }
        }
    }
}
