//! The ray caster over a [`Scene`]: one BVH (parry's `Bvh`) over every wall and
//! fixed-structure segment and every circle (reflectors, round columns).
//!
//! # Units
//! Metres and radians, drawing frame. nalgebra types are converted to parry's
//! glam vectors here and only here ([`to_glam`], [`from_glam`]).

use super::ray_shapes::{LeafHit, ray_circle, ray_segment};
use crate::geom::{Point, Pose, Vec2};
use crate::lidar::LidarModel;
use crate::plan::Geometry;
use crate::sequence::Scene;
use parry2d_f64::bounding_volume::Aabb;
use parry2d_f64::math::Vector;
use parry2d_f64::partitioning::{Bvh, BvhBuildStrategy};
use serde::Serialize;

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
#[derive(Clone, Debug)]
pub struct SceneCaster {
    leaves: Vec<Leaf>,
    bvh: Bvh,
}

impl SceneCaster {
    /// Builds the BVH over walls, fixed structures and reflectors. Degenerate
    /// items (non-finite coordinates, non-positive radius) are left out; an
    /// empty scene gives a caster where every ray misses.
    pub fn new(scene: &Scene) -> SceneCaster {
        let mut leaves = Vec::new();
        for (i, w) in scene.walls.iter().enumerate() {
            push_geometry(&mut leaves, &w.geometry, Target::Wall(i));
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
        let aabbs: Vec<Aabb> = leaves.iter().map(Leaf::aabb).collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);
        SceneCaster { leaves, bvh }
    }

    /// Number of primitives (segments and circles) in the BVH.
    pub fn primitive_count(&self) -> usize {
        self.leaves.len()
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
        if self.leaves.is_empty() || !origin.is_finite() {
            return None;
        }
        // Best-first BVH search with our own slab test: the reciprocal direction
        // is computed once per ray (parry's generic `Aabb` ray cast does not).
        let inv = Vector::ONE / dir;
        let (leaf_id, (_, h)) = self.bvh.find_best(
            max_range,
            |node, best| slab(node.mins(), node.maxs(), origin, inv, best),
            |id, best| {
                let h = self.leaves[id as usize].cast(origin, dir, best)?;
                Some((h.toi, h))
            },
        )?;
        let leaf = &self.leaves[leaf_id as usize];
        let cos = (-dir.dot(h.normal)).clamp(0.0, 1.0);
        Some(Hit {
            range: h.toi,
            target: leaf.target,
            part: leaf.part,
            param: h.param,
            incidence: cos.acos(),
            point: from_glam(origin + dir * h.toi),
        })
    }

    /// One simulated scan without noise: the first hit of every beam of `lidar`
    /// from the robot at `world_from_robot`, within `max_range_m`, `None` where
    /// a beam returns nothing. Hits closer than `min_range_m` are kept: they
    /// still block the beam; the caller decides whether they return.
    pub fn cast_scan(&self, world_from_robot: &Pose, lidar: &LidarModel) -> Vec<Option<Hit>> {
        let origin = to_glam(&Point::from(world_from_robot.translation.vector));
        let heading = world_from_robot.rotation.angle();
        (0..lidar.beam_count())
            .map(|i| {
                let (s, c) = (heading + lidar.beam_angle(i)).sin_cos();
                self.cast_unit(origin, Vector::new(c, s), lidar.max_range_m)
            })
            .collect()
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
