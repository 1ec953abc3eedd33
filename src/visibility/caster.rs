//! The ray caster over a [`Scene`]: one BVH (parry's `Bvh`) over every wall and
//! fixed-structure segment and every circle (reflectors, round columns).
//!
//! One caster serves a whole build sequence: built over the scene of the last
//! task, [`SceneCaster::standing`] gives the caster of an earlier task (the
//! walls not yet built are masked, skipped in the fan sweep and the BVH
//! search) without building anything. The BVH itself is built on the first
//! cast that needs it: a uniform fan (every lidar scan) sweeps the leaves.
//!
//! # Units
//! Metres and radians, drawing frame. nalgebra types are converted to parry's
//! glam vectors here and only here ([`to_glam`], [`from_glam`]).

use super::ray_shapes::{LeafHit, ray_circle, ray_segment};
use crate::geom::{Point, Pose, Vec2};
use crate::lidar::LidarModel;
use crate::plan::Geometry;
use crate::sequence::{Project, Scene};
use parry2d_f64::bounding_volume::{Aabb, BoundingVolume};
use parry2d_f64::math::Vector;
use parry2d_f64::partitioning::{Bvh, BvhBuildStrategy};
use serde::Serialize;
use std::f64::consts::TAU;
use std::ops::Range;
use std::sync::{Arc, OnceLock};

/// What a beam hit, by index into the scene's vectors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Target {
    /// `scene.reflectors[i]`.
    Reflector(usize),
    /// `scene.walls[i]`.
    Wall(usize),
    /// `scene.fixed[i]`.
    Fixed(usize),
}

/// The kind of a [`Target`], for reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetKind {
    /// A reflector column.
    Reflector,
    /// A wall built during the sequence.
    Wall,
    /// A fixed structure.
    Fixed,
}

impl TargetKind {
    /// As written in reports: `reflector`, `wall` or `fixed`.
    pub fn name(&self) -> &'static str {
        match self {
            TargetKind::Reflector => "reflector",
            TargetKind::Wall => "wall",
            TargetKind::Fixed => "fixed",
        }
    }
}

impl Target {
    /// The kind, without the index.
    pub fn kind(&self) -> TargetKind {
        match self {
            Target::Reflector(_) => TargetKind::Reflector,
            Target::Wall(_) => TargetKind::Wall,
            Target::Fixed(_) => TargetKind::Fixed,
        }
    }

    /// The id of the item in `scene` (`None` if the index is not in it).
    pub fn id<'s>(&self, scene: &'s Scene) -> Option<&'s str> {
        match *self {
            Target::Reflector(i) => scene.reflectors.get(i).map(|r| r.id.as_str()),
            Target::Wall(i) => scene.walls.get(i).map(|w| w.id.as_str()),
            Target::Fixed(i) => scene.fixed.get(i).map(|f| f.id.as_str()),
        }
    }
}

/// The first surface a ray meets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance from the ray origin, metres.
    pub range: f64,
    /// What was hit.
    pub target: Target,
    /// Segment index within the target's outline (as in `Geometry::segments`);
    /// 0 for a circle.
    pub part: usize,
    /// Position along the part in [0, 1]: the segment parameter from its start,
    /// or for a circle the polar angle of the hit point / 2π.
    pub param: f64,
    /// Angle between the reversed beam and the surface normal, radians in
    /// [0, π/2]: 0 head-on, π/2 grazing.
    pub incidence: f64,
    /// Hit point, metres, drawing frame.
    pub point: Point,
}

#[derive(Clone, Copy, Debug)]
enum Shape {
    Segment { a: Vector, b: Vector },
    Circle { center: Vector, radius: f64 },
}

#[derive(Clone, Copy, Debug)]
struct Leaf {
    shape: Shape,
    target: Target,
    part: usize,
}

impl Leaf {
    fn cast(&self, origin: Vector, dir: Vector, max_toi: f64) -> Option<LeafHit> {
        match self.shape {
            Shape::Segment { a, b } => ray_segment(origin, dir, a, b, max_toi),
            Shape::Circle { center, radius } => ray_circle(origin, dir, center, radius, max_toi),
        }
    }

    /// The angle the leaf subtends from `origin` (start, counter-clockwise
    /// extent, radians; the whole circle from inside a circle), or `None`
    /// when it lies beyond `max_range`.
    fn subtends(&self, origin: Vector, max_range: f64) -> Option<(f64, f64)> {
        match self.shape {
            Shape::Segment { a, b } => {
                let (pa, pb) = (a - origin, b - origin);
                let e = b - a;
                let t = (-pa.dot(e) / e.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
                if (pa + e * t).length() > max_range {
                    return None;
                }
                let c = pa.x * pb.y - pa.y * pb.x;
                let span = c.abs().atan2(pa.dot(pb));
                let from = if c >= 0.0 { pa } else { pb };
                Some((from.y.atan2(from.x), span))
            }
            Shape::Circle { center, radius } => {
                let p = center - origin;
                let d = p.length();
                if d - radius > max_range {
                    return None;
                }
                if d <= radius * (1.0 + 1e-9) {
                    return Some((0.0, std::f64::consts::TAU));
                }
                let half = (radius / d).asin();
                Some((p.y.atan2(p.x) - half, 2.0 * half))
            }
        }
    }

    fn aabb(&self) -> Aabb {
        // Padded so that axis-aligned segments never give a flat box.
        let pad = Vector::splat(1e-6);
        match self.shape {
            Shape::Segment { a, b } => Aabb::new(a.min(b) - pad, a.max(b) + pad),
            Shape::Circle { center, radius } => {
                let r = Vector::splat(radius);
                Aabb::new(center - r - pad, center + r + pad)
            }
        }
    }
}

/// Beams at uniformly spaced angles `first + i·step`, `i < n`, spanning at
/// most a turn: a lidar scan.
struct Fan {
    first: f64,
    step: f64,
    n: usize,
}

impl Fan {
    /// The fan `angles` form, if they are finite, increasing, uniformly
    /// spaced (to 1e-9 rad) and span at most a turn.
    fn of(angles: &[f64]) -> Option<Fan> {
        let (&first, &last) = (angles.first()?, angles.last()?);
        let n = angles.len();
        if n < 2 {
            return None;
        }
        let step = (last - first) / (n - 1) as f64;
        let uniform =
            (angles.iter().enumerate()).all(|(i, a)| (a - (first + i as f64 * step)).abs() <= 1e-9);
        (step > 0.0 && step.is_finite() && uniform && step * n as f64 <= TAU + 1e-6)
            .then_some(Fan { first, step, n })
    }

    /// The beams whose angle lies within `[start, start + span]` (modulo a
    /// turn), padded by a nanoradian so that a beam through a vertex is
    /// tested against both of its segments.
    fn beams_within(&self, start: f64, span: f64) -> impl Iterator<Item = usize> + use<> {
        const PAD: f64 = 1e-9;
        let rel = (start - PAD - self.first).rem_euclid(TAU);
        let (lo, hi) = (rel / self.step, (rel + span + 2.0 * PAD) / self.step);
        let turn = TAU / self.step;
        let last = self.n as f64 - 1.0;
        let range = move |lo: f64, hi: f64| {
            let (a, b) = (lo.ceil().max(0.0), hi.floor().min(last));
            if a <= b {
                a as usize..b as usize + 1
            } else {
                0..0
            }
        };
        range(lo, hi).chain(range(lo - turn, hi - turn))
    }
}

/// nalgebra point → parry (glam) vector.
pub(crate) fn to_glam(p: &Point) -> Vector {
    Vector::new(p.x, p.y)
}

/// parry (glam) vector → nalgebra point.
pub(crate) fn from_glam(v: Vector) -> Point {
    Point::new(v.x, v.y)
}

/// A ray caster built once per scene. Owns its geometry (no borrow of the
/// scene); the [`Target`] indices refer to the scene it was built from.
/// Cloning it, or taking [`standing`](Self::standing), shares the geometry.
#[derive(Clone, Debug)]
pub struct SceneCaster {
    shared: Arc<Shared>,
    /// The leaves of the walls not standing (`Target::Wall(i)` with `i` at
    /// or beyond the standing count): skipped. Empty when every wall stands.
    masked: Range<usize>,
}

/// The geometry every view of one caster shares.
#[derive(Debug)]
struct Shared {
    /// Walls (in scene order), then fixed structures, then reflectors.
    leaves: Vec<Leaf>,
    /// `wall_end[i]`: the end of wall `i`'s leaves (walls come first).
    wall_end: Vec<usize>,
    /// Built on the first cast that searches it.
    bvh: OnceLock<Bvh>,
    /// The leaves by grid cell, for the fan sweep.
    grid: Grid,
}

/// The leaves bucketed on a uniform grid by the centre of their box, each
/// cell with the box of its leaves: a fan sweep visits only the cells whose
/// box comes within the lidar's reach (the leaves of the others are out of
/// range).
#[derive(Debug)]
struct Grid {
    /// Per cell: the union of its leaves' boxes (`None` when empty), and
    /// its leaves as `ids[starts[c]..starts[c + 1]]`.
    boxes: Vec<Option<Aabb>>,
    starts: Vec<usize>,
    ids: Vec<u32>,
}

impl Grid {
    fn new(leaves: &[Leaf]) -> Grid {
        let aabbs: Vec<Aabb> = leaves.iter().map(Leaf::aabb).collect();
        let (mut min, mut max) = (Vector::splat(f64::MAX), Vector::splat(f64::MIN));
        for b in &aabbs {
            (min, max) = (min.min(b.center()), max.max(b.center()));
        }
        // About 8 leaves a cell, on a grid as square as the site.
        let size = (max - min).max(Vector::splat(1e-9));
        let cells = (leaves.len() / 8).clamp(1, 1 << 16) as f64;
        let side = (size.x * size.y / cells).sqrt().max(1e-9);
        let nx = ((size.x / side).ceil() as usize).clamp(1, 1 << 16);
        let ny = ((size.y / side).ceil() as usize).clamp(1, 1 << 16);
        let cell = Vector::new(size.x / nx as f64, size.y / ny as f64);
        let at = |b: &Aabb| {
            let c = (b.center() - min) / cell;
            let (i, j) = (c.x.max(0.0) as usize, c.y.max(0.0) as usize);
            i.min(nx - 1) + nx * j.min(ny - 1)
        };
        let n = if leaves.is_empty() { 0 } else { nx * ny };
        let mut counts = vec![0usize; n + 1];
        let mut boxes: Vec<Option<Aabb>> = vec![None; n];
        for b in &aabbs {
            let c = at(b);
            counts[c + 1] += 1;
            boxes[c] = Some(boxes[c].map_or(*b, |u| u.merged(b)));
        }
        for c in 0..n {
            counts[c + 1] += counts[c];
        }
        let starts = counts.clone();
        let mut ids = vec![0u32; leaves.len()];
        for (id, b) in aabbs.iter().enumerate() {
            let c = at(b);
            ids[counts[c]] = id as u32;
            counts[c] += 1;
        }
        Grid { boxes, starts, ids }
    }

    /// The cells whose box comes within `range` of `origin` (every leaf
    /// within `range` is in one of them), with the box's distance, nearest
    /// first.
    fn near(&self, origin: Vector, range: f64) -> Vec<(f64, usize)> {
        let mut near: Vec<(f64, usize)> = (self.boxes.iter().enumerate())
            .filter_map(|(c, b)| {
                let b = b.as_ref()?;
                let d = (b.mins - origin).max(origin - b.maxs).max(Vector::ZERO);
                let d = d.length();
                (d <= range).then_some((d, c))
            })
            .collect();
        near.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        near
    }

    /// The leaves of cell `c`.
    fn leaves(&self, c: usize) -> &[u32] {
        &self.ids[self.starts[c]..self.starts[c + 1]]
    }

    /// An angle (start, counter-clockwise extent, radians) holding every
    /// direction from `origin` into cell `c`'s box, padded by a microradian:
    /// that of the box's circumcircle. `None` from inside that circle.
    fn subtends(&self, c: usize, origin: Vector) -> Option<(f64, f64)> {
        let b = self.boxes[c].as_ref()?;
        let (p, rho) = (b.center() - origin, b.half_extents().length());
        let d = p.length();
        if d <= rho * (1.0 + 1e-9) {
            return None;
        }
        let half = (rho / d).asin() + 1e-6;
        Some((p.y.atan2(p.x) - half, 2.0 * half))
    }
}

impl SceneCaster {
    /// Builds the caster over walls, fixed structures and reflectors. Degenerate
    /// items (non-finite coordinates, non-positive radius) are left out; an
    /// empty scene gives a caster where every ray misses.
    pub fn new(scene: &Scene) -> SceneCaster {
        let mut leaves = Vec::new();
        let mut wall_end = Vec::with_capacity(scene.walls.len());
        for (i, w) in scene.walls.iter().enumerate() {
            push_geometry(&mut leaves, &w.geometry, Target::Wall(i));
            wall_end.push(leaves.len());
        }
        for (i, f) in scene.fixed.iter().enumerate() {
            push_geometry(&mut leaves, &f.geometry, Target::Fixed(i));
        }
        for (i, r) in scene.reflectors.iter().enumerate() {
            push_circle(
                &mut leaves,
                to_glam(&r.center),
                r.diameter / 2.0,
                Target::Reflector(i),
            );
        }
        let shared = Shared {
            grid: Grid::new(&leaves),
            leaves,
            wall_end,
            bvh: OnceLock::new(),
        };
        SceneCaster {
            shared: Arc::new(shared),
            masked: 0..0,
        }
    }

    /// The caster of a whole build sequence: over the scene of the last
    /// task (every wall the sequence builds); [`standing`](Self::standing)
    /// with `project.standing_count(k)` gives task `k`'s.
    pub fn for_sequence(project: &Project) -> SceneCaster {
        SceneCaster::new(&project.scene_at(project.tasks.len()))
    }

    /// This caster with only the first `walls` walls of its scene standing
    /// (all of them if there are fewer): the caster of the scene whose walls
    /// are that prefix, as a build sequence's scenes are (`Project::scene_at`),
    /// with the same hits. Shares the geometry: nothing is built.
    pub fn standing(&self, walls: usize) -> SceneCaster {
        let ends = &self.shared.wall_end;
        let (Some(&all), from) = (ends.last(), walls.min(ends.len())) else {
            return self.clone();
        };
        let start = if from == 0 { 0 } else { ends[from - 1] };
        SceneCaster {
            shared: Arc::clone(&self.shared),
            masked: start..all,
        }
    }

    /// The BVH over every leaf (masked ones too), built on first use.
    fn bvh(&self) -> &Bvh {
        self.shared.bvh.get_or_init(|| {
            let aabbs: Vec<Aabb> = self.shared.leaves.iter().map(Leaf::aabb).collect();
            Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs)
        })
    }

    /// Number of primitives (segments and circles) that take part.
    pub fn primitive_count(&self) -> usize {
        self.shared.leaves.len() - self.masked.len()
    }

    /// The first hit of the ray from `origin` along `dir` (any length but not
    /// zero) within `max_range` metres. Hits closer than 0.1 µm are ignored, so
    /// a ray starting on a surface does not hit it at range 0.
    pub fn cast_ray(&self, origin: &Point, dir: &Vec2, max_range: f64) -> Option<Hit> {
        let n = dir.norm();
        if !(n > 0.0 && n.is_finite() && max_range > 0.0) {
            return None;
        }
        self.cast_unit(
            to_glam(origin),
            Vector::new(dir.x / n, dir.y / n),
            max_range,
        )
    }

    fn cast_unit(&self, origin: Vector, dir: Vector, max_range: f64) -> Option<Hit> {
        self.cast_hinted(origin, dir, max_range, None)
            .map(|(h, _)| h)
    }

    /// The first hit, trying the leaf `hint` first (the previous beam's of a
    /// fan usually is this one's): its distance bounds the BVH search, which
    /// then prunes almost every node. Returns the hit and its leaf.
    fn cast_hinted(
        &self,
        origin: Vector,
        dir: Vector,
        max_range: f64,
        hint: Option<u32>,
    ) -> Option<(Hit, u32)> {
        if self.primitive_count() == 0 || !origin.is_finite() {
            return None;
        }
        let leaves = &self.shared.leaves;
        let masked = |id: u32| self.masked.contains(&(id as usize));
        let hinted = hint.filter(|&id| !masked(id)).and_then(|id| {
            let h = leaves.get(id as usize)?.cast(origin, dir, max_range)?;
            Some((id, h))
        });
        // A hit at exactly the hinted distance is the hint's: search strictly below it.
        let bound = hinted.as_ref().map_or(max_range, |(_, h)| h.toi);
        // Best-first BVH search with our own slab test: the reciprocal direction
        // is computed once per ray (parry's generic `Aabb` ray cast does not).
        let inv = Vector::ONE / dir;
        let found = self.bvh().find_best(
            bound,
            |node, best| slab(node.mins(), node.maxs(), origin, inv, best),
            |id, best| {
                if masked(id) {
                    return None;
                }
                let h = leaves[id as usize].cast(origin, dir, best)?;
                Some((h.toi, h))
            },
        );
        let (leaf_id, h) = match (found, hinted) {
            (Some((_, (_, h))), Some((_, hh))) if h.toi >= hh.toi => (hint?, hh),
            (Some((id, (_, h))), _) => (id, h),
            (None, Some((id, h))) => (id, h),
            (None, None) => return None,
        };
        Some((self.hit(leaf_id, origin, dir, &h), leaf_id))
    }

    fn hit(&self, leaf_id: u32, origin: Vector, dir: Vector, h: &LeafHit) -> Hit {
        let leaf = &self.shared.leaves[leaf_id as usize];
        let cos = (-dir.dot(h.normal)).clamp(0.0, 1.0);
        Hit {
            range: h.toi,
            target: leaf.target,
            part: leaf.part,
            param: h.param,
            incidence: cos.acos(),
            point: from_glam(origin + dir * h.toi),
        }
    }

    /// A uniform fan swept leaf by leaf: each leaf is tested against the
    /// beams inside the angle it subtends, and each beam keeps its nearest
    /// hit (a z-buffer over beams; at equal range the lower leaf id, so the
    /// order the leaves come in does not matter). Per beam the same exact
    /// tests as a cast. Only the grid cells within reach are visited, nearest
    /// first, and those already hidden behind nearer hits are skipped.
    fn sweep(&self, origin: Vector, fan: &Fan, angles: &[f64], max_range: f64) -> Vec<Option<Hit>> {
        let dirs: Vec<Vector> = (angles.iter())
            .map(|a| {
                let (s, c) = a.sin_cos();
                Vector::new(c, s)
            })
            .collect();
        let mut best: Vec<Option<(u32, LeafHit)>> = vec![None; angles.len()];
        let (leaves, grid) = (&self.shared.leaves, &self.shared.grid);
        // Cells nearest first; a cell whose every beam already stops short
        // of its box is skipped (its leaves could neither hit nor tie).
        for (d, c) in grid.near(origin, max_range) {
            let hidden = |(start, span)| {
                let mut beams = fan.beams_within(start, span);
                beams.all(|i| best[i].is_some_and(|(_, h): (u32, LeafHit)| h.toi < d))
            };
            if grid.subtends(c, origin).is_some_and(hidden) {
                continue;
            }
            for &id in grid.leaves(c) {
                let (id, leaf) = (id as usize, &leaves[id as usize]);
                if self.masked.contains(&id) {
                    continue;
                }
                let Some((start, span)) = leaf.subtends(origin, max_range) else {
                    continue;
                };
                for i in fan.beams_within(start, span) {
                    let bound = best[i].map_or(max_range, |(_, h)| h.toi);
                    if let Some(h) = leaf.cast(origin, dirs[i], bound)
                        && best[i].is_none_or(|(b_id, b)| {
                            h.toi < b.toi || (h.toi == b.toi && (id as u32) < b_id)
                        })
                    {
                        best[i] = Some((id as u32, h));
                    }
                }
            }
        }
        (best.iter().zip(&dirs))
            .map(|(b, d)| b.map(|(id, h)| self.hit(id, origin, *d, &h)))
            .collect()
    }

    /// The first hit of each ray from `origin` at the world angles `angles`,
    /// within `max_range`: [`cast_ray`](Self::cast_ray) for a fan of beams,
    /// faster when neighbouring beams hit the same surface (a lidar scan).
    pub fn cast_fan(
        &self,
        origin: &Point,
        angles: impl IntoIterator<Item = f64>,
        max_range: f64,
    ) -> Vec<Option<Hit>> {
        let o = to_glam(origin);
        let angles: Vec<f64> = angles.into_iter().collect();
        if let Some(fan) = Fan::of(&angles)
            && o.is_finite()
            && max_range > 0.0
        {
            return self.sweep(o, &fan, &angles, max_range);
        }
        let mut hint = None;
        (angles.into_iter())
            .map(|a| {
                if !(a.is_finite() && max_range > 0.0) {
                    return None;
                }
                let (s, c) = a.sin_cos();
                let found = self.cast_hinted(o, Vector::new(c, s), max_range, hint);
                hint = found.as_ref().map(|(_, id)| *id).or(hint);
                found.map(|(h, _)| h)
            })
            .collect()
    }

    /// One simulated scan without noise: the first hit of every beam of `lidar`
    /// from the lidar at `world_from_robot` (the lidar's pose: no `[lidar]
    /// mount` is applied here), within `max_range_m`, `None` where
    /// a beam returns nothing. Hits closer than `min_range_m` are kept: they
    /// still block the beam; the caller decides whether they return.
    pub fn cast_scan(&self, world_from_robot: &Pose, lidar: &LidarModel) -> Vec<Option<Hit>> {
        let origin = Point::from(world_from_robot.translation.vector);
        let heading = world_from_robot.rotation.angle();
        let angles = (0..lidar.beam_count()).map(|i| heading + lidar.beam_angle(i));
        self.cast_fan(&origin, angles, lidar.max_range_m)
    }
}

/// Entry distance of the ray `origin + t·dir` (`inv` = 1/dir per axis) into the
/// box, if it enters within `[0, best)`; `f64::MAX` otherwise (the BVH's "miss").
#[inline]
fn slab(mins: Vector, maxs: Vector, origin: Vector, inv: Vector, best: f64) -> f64 {
    let t1 = (mins - origin) * inv;
    let t2 = (maxs - origin) * inv;
    // f64::min/max drop a NaN (0 · ∞ on a parallel axis with the origin on the
    // box plane): the leaves are padded, so such a ray cannot reach a leaf anyway.
    let lo = t1.x.min(t2.x).max(t1.y.min(t2.y)).max(0.0);
    let hi = t1.x.max(t2.x).min(t1.y.max(t2.y)).min(best);
    if lo <= hi { lo } else { f64::MAX }
}

fn push_geometry(leaves: &mut Vec<Leaf>, g: &Geometry, target: Target) {
    match g {
        Geometry::Polyline { .. } => {
            for (part, s) in g.segments().iter().enumerate() {
                let (a, b) = (to_glam(&s.a), to_glam(&s.b));
                if a.is_finite() && b.is_finite() {
                    let shape = Shape::Segment { a, b };
                    leaves.push(Leaf {
                        shape,
                        target,
                        part,
                    });
                }
            }
        }
        Geometry::Circle { center, radius } => {
            push_circle(leaves, to_glam(center), *radius, target)
        }
    }
}

fn push_circle(leaves: &mut Vec<Leaf>, center: Vector, radius: f64, target: Target) {
    if center.is_finite() && radius.is_finite() && radius > 0.0 {
        let shape = Shape::Circle { center, radius };
        leaves.push(Leaf {
            shape,
            target,
            part: 0,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{Reflector, Source, Wall};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The sweep before the grid: every active leaf in id order, the first
    /// of equal ranges kept.
    fn sweep_in_order(
        c: &SceneCaster,
        o: Vector,
        fan: &Fan,
        angles: &[f64],
        max: f64,
    ) -> Vec<Option<Hit>> {
        let dirs: Vec<Vector> = (angles.iter())
            .map(|a| {
                let (s, c) = a.sin_cos();
                Vector::new(c, s)
            })
            .collect();
        let mut best: Vec<Option<(u32, LeafHit)>> = vec![None; angles.len()];
        for (id, leaf) in c.shared.leaves.iter().enumerate() {
            if c.masked.contains(&id) {
                continue;
            }
            let Some((start, span)) = leaf.subtends(o, max) else {
                continue;
            };
            for i in fan.beams_within(start, span) {
                let bound = best[i].map_or(max, |(_, h)| h.toi);
                if let Some(h) = leaf.cast(o, dirs[i], bound)
                    && best[i].is_none_or(|(_, b)| h.toi < b.toi)
                {
                    best[i] = Some((id as u32, h));
                }
            }
        }
        (best.iter().zip(&dirs))
            .map(|(b, d)| b.map(|(id, h)| c.hit(id, o, *d, &h)))
            .collect()
    }

    #[test]
    fn grid_sweep_gives_the_hits_of_the_sweep_in_leaf_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(2023);
        let source = Source {
            layer: "T".into(),
            handle: "T".into(),
        };
        for _ in 0..20 {
            // Axis-aligned walls on a metre grid, some coincident: exact ties
            // at shared corners and overlapping faces.
            let walls: Vec<Wall> = (0..rng.random_range(1..120))
                .map(|i| {
                    let (x, y) = (
                        rng.random_range(0..30) as f64,
                        rng.random_range(0..30) as f64,
                    );
                    let (w, h) = (
                        rng.random_range(1..5) as f64,
                        rng.random_range(0..3) as f64 * 0.1 + 0.1,
                    );
                    let pts = [(x, y), (x + w, y), (x + w, y + h), (x, y + h)];
                    Wall {
                        id: format!("W{i}"),
                        source: source.clone(),
                        geometry: Geometry::Polyline {
                            points: pts.iter().map(|&(x, y)| Point::new(x, y)).collect(),
                            closed: rng.random_bool(0.7),
                        },
                    }
                })
                .collect();
            let reflectors = (0..5)
                .map(|k| Reflector {
                    id: format!("R{k}"),
                    source: source.clone(),
                    center: Point::new(rng.random_range(0.0..30.0), rng.random_range(0.0..30.0)),
                    diameter: 0.1,
                    sigma_m: None,
                })
                .collect();
            let n = walls.len();
            let scene = Scene {
                task_index: 0,
                fixed: vec![],
                reflectors,
                walls,
            };
            let all = SceneCaster::new(&scene);
            for standing in [0, n / 3, n] {
                let c = all.standing(standing);
                for _ in 0..10 {
                    let o = Vector::new(rng.random_range(-5.0..35.0), rng.random_range(-5.0..35.0));
                    // Origins on the grid too, now and then: beams through corners.
                    let o = if rng.random_bool(0.3) {
                        o.round() + Vector::splat(0.5)
                    } else {
                        o
                    };
                    let (first, step, max) = (
                        rng.random_range(-3.2..3.2),
                        TAU / 720.0,
                        rng.random_range(2.0..30.0),
                    );
                    let angles: Vec<f64> = (0..720).map(|i| first + i as f64 * step).collect();
                    let fan = Fan::of(&angles).unwrap();
                    assert_eq!(
                        c.sweep(o, &fan, &angles, max),
                        sweep_in_order(&c, o, &fan, &angles, max)
                    );
                }
            }
        }
    }
}
