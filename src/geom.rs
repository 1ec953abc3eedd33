//! Small 2D geometry shared by every stage: points, poses, segments, boxes.
//!
//! # Units
//! Metres and radians everywhere. Poses are `world_from_robot` isometries in the
//! drawing frame (x right, y up, heading counter-clockwise from +x).

use serde::{Deserialize, Serialize};

/// A point in metres.
pub type Point = nalgebra::Point2<f64>;
/// A free vector in metres.
pub type Vec2 = nalgebra::Vector2<f64>;
/// A rigid 2D pose (`world_from_robot`).
pub type Pose = nalgebra::Isometry2<f64>;

/// Builds a pose from x, y (metres) and heading (radians).
pub fn pose(x: f64, y: f64, theta: f64) -> Pose {
    Pose::new(Vec2::new(x, y), theta)
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let mut w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w -= std::f64::consts::TAU;
    }
    w
}

/// True when `p` lies inside the closed polygon `poly` (even-odd rule).
pub fn polygon_contains(poly: &[Point], p: &Point) -> bool {
    let mut inside = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + n - 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
    }
    inside
}

/// A pose as plain numbers, for reports and files: metres and radians.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseXYT {
    /// x in metres, drawing frame.
    pub x: f64,
    /// y in metres, drawing frame.
    pub y: f64,
    /// Heading in radians, counter-clockwise from +x, wrapped to (-π, π].
    pub theta: f64,
}

impl From<&Pose> for PoseXYT {
    fn from(p: &Pose) -> Self {
        PoseXYT {
            x: p.translation.x,
            y: p.translation.y,
            theta: wrap_angle(p.rotation.angle()),
        }
    }
}

impl From<PoseXYT> for Pose {
    fn from(p: PoseXYT) -> Self {
        pose(p.x, p.y, p.theta)
    }
}

/// A line segment between two points (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Start point.
    pub a: Point,
    /// End point.
    pub b: Point,
}

impl Segment {
    /// Makes a segment from its end points.
    pub fn new(a: Point, b: Point) -> Self {
        Segment { a, b }
    }

    /// Length in metres.
    pub fn length(&self) -> f64 {
        (self.b - self.a).norm()
    }

    /// Point at parameter `t` in [0, 1] along the segment.
    pub fn at(&self, t: f64) -> Point {
        self.a + (self.b - self.a) * t
    }

    /// Closest point on the segment to `p` and its parameter `t` in [0, 1].
    pub fn closest(&self, p: &Point) -> (Point, f64) {
        let d = self.b - self.a;
        let l2 = d.norm_squared();
        // A zero-length segment (duplicate DXF vertices) degenerates to its start point.
        let t = if l2 > 0.0 {
            ((p - self.a).dot(&d) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (self.a + d * t, t)
    }

    /// Euclidean distance from `p` to the segment.
    pub fn distance(&self, p: &Point) -> f64 {
        (self.closest(p).0 - p).norm()
    }
}

/// An axis-aligned box (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Lower-left corner.
    pub min: Point,
    /// Upper-right corner.
    pub max: Point,
}

impl Aabb {
    /// The empty box: `extend` with any point makes it that point.
    pub fn empty() -> Self {
        Aabb {
            min: Point::new(f64::INFINITY, f64::INFINITY),
            max: Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        }
    }

    /// True when no point was added.
    pub fn is_empty(&self) -> bool {
        !(self.min.x <= self.max.x && self.min.y <= self.max.y)
    }

    /// Grows the box to hold `p`.
    pub fn extend(&mut self, p: &Point) {
        self.min.x = self.min.x.min(p.x);
        self.min.y = self.min.y.min(p.y);
        self.max.x = self.max.x.max(p.x);
        self.max.y = self.max.y.max(p.y);
    }

    /// Grows the box to hold another box.
    pub fn merge(&mut self, o: &Aabb) {
        if !o.is_empty() {
            self.extend(&o.min);
            self.extend(&o.max);
        }
    }

    /// True when `p` lies inside the box grown by `margin` on every side.
    pub fn contains(&self, p: &Point, margin: f64) -> bool {
        p.x >= self.min.x - margin
            && p.x <= self.max.x + margin
            && p.y >= self.min.y - margin
            && p.y <= self.max.y + margin
    }

    /// Width and height.
    pub fn size(&self) -> Vec2 {
        self.max - self.min
    }

    /// True when the two boxes share a point (never for an empty one).
    pub fn intersects(&self, o: &Aabb) -> bool {
        !self.is_empty()
            && !o.is_empty()
            && self.min.x <= o.max.x
            && o.min.x <= self.max.x
            && self.min.y <= o.max.y
            && o.min.y <= self.max.y
    }

    /// The part the two boxes share (empty when they do not meet).
    pub fn intersection(&self, o: &Aabb) -> Aabb {
        let b = Aabb {
            min: Point::new(self.min.x.max(o.min.x), self.min.y.max(o.min.y)),
            max: Point::new(self.max.x.min(o.max.x), self.max.y.min(o.max.y)),
        };
        if b.is_empty() { Aabb::empty() } else { b }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn boxes_intersect_where_they_overlap_and_not_when_empty() {
        let b = |x0: f64, y0: f64, x1: f64, y1: f64| Aabb {
            min: Point::new(x0, y0),
            max: Point::new(x1, y1),
        };
        let (a, c) = (b(0.0, 0.0, 2.0, 2.0), b(1.0, 1.5, 3.0, 4.0));
        assert!(a.intersects(&c) && c.intersects(&a));
        assert_eq!(a.intersection(&c), b(1.0, 1.5, 2.0, 2.0));
        let far = b(5.0, 5.0, 6.0, 6.0);
        assert!(!a.intersects(&far));
        assert!(a.intersection(&far).is_empty());
        assert!(!a.intersects(&Aabb::empty()) && !Aabb::empty().intersects(&a));
        // Touching edges share a point.
        assert!(a.intersects(&b(2.0, 0.0, 3.0, 1.0)));
    }

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        assert_relative_eq!(wrap_angle(3.0 * std::f64::consts::PI), std::f64::consts::PI);
        assert_relative_eq!(wrap_angle(-std::f64::consts::PI), std::f64::consts::PI);
        assert_relative_eq!(wrap_angle(-0.5), -0.5);
        assert_relative_eq!(wrap_angle(7.0), 7.0 - std::f64::consts::TAU);
    }

    #[test]
    fn segment_closest_point_clamps_to_ends() {
        let s = Segment::new(Point::new(0.0, 0.0), Point::new(2.0, 0.0));
        assert_relative_eq!(s.distance(&Point::new(1.0, 1.5)), 1.5);
        assert_relative_eq!(s.distance(&Point::new(-3.0, 4.0)), 5.0);
        let z = Segment::new(Point::new(1.0, 1.0), Point::new(1.0, 1.0));
        assert_relative_eq!(z.distance(&Point::new(4.0, 5.0)), 5.0);
    }

    #[test]
    fn aabb_grows_and_contains() {
        let mut b = Aabb::empty();
        assert!(b.is_empty());
        b.extend(&Point::new(1.0, 2.0));
        b.extend(&Point::new(-1.0, 5.0));
        assert!(!b.is_empty());
        assert!(b.contains(&Point::new(0.0, 3.0), 0.0));
        assert!(!b.contains(&Point::new(0.0, 5.5), 0.0));
        assert!(b.contains(&Point::new(0.0, 5.5), 1.0));
        assert_relative_eq!(b.size().x, 2.0);
    }
}
