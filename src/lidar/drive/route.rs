//! The way from one station to the next around what stands: a straight leg
//! when it keeps clear of every wall, fixed structure and reflector column,
//! else the shortest way on a grid (A*, 8-connected) pulled taut into a few
//! straight legs.

use crate::geom::{Point, Segment, Vec2};
use crate::sequence::Scene;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// What the robot must keep clear of: segments and discs, metres.
pub(super) struct Obstacles {
    segments: Vec<Segment>,
    discs: Vec<(Point, f64)>,
}

impl Obstacles {
    pub fn of(scene: &Scene) -> Obstacles {
        let mut segments = Vec::new();
        let mut discs = Vec::new();
        let geoms = scene
            .walls
            .iter()
            .map(|w| &w.geometry)
            .chain(scene.fixed.iter().map(|f| &f.geometry));
        for g in geoms {
            match g {
                crate::plan::Geometry::Circle { center, radius } => discs.push((*center, *radius)),
                _ => segments.extend(g.segments()),
            }
        }
        discs.extend(
            scene
                .reflectors
                .iter()
                .map(|r| (r.center, r.diameter / 2.0)),
        );
        segments.retain(|s| {
            s.a.coords
                .iter()
                .chain(s.b.coords.iter())
                .all(|v| v.is_finite())
        });
        discs.retain(|(c, r)| c.coords.iter().all(|v| v.is_finite()) && r.is_finite());
        Obstacles { segments, discs }
    }

    /// Distance from `p` to the nearest obstacle (infinite when there is none).
    pub fn distance(&self, p: &Point) -> f64 {
        let s = self.segments.iter().map(|s| s.distance(p));
        let d = self
            .discs
            .iter()
            .map(|(c, r)| ((p - c).norm() - r).max(0.0));
        s.chain(d).fold(f64::INFINITY, f64::min)
    }

    /// Whether the straight leg `a → b` stays at least `clearance` from everything.
    pub fn clear(&self, a: &Point, b: &Point, clearance: f64) -> bool {
        let leg = Segment::new(*a, *b);
        self.segments
            .iter()
            .all(|s| segment_distance(&leg, s) >= clearance)
            && self
                .discs
                .iter()
                .all(|(c, r)| leg.distance(c) >= r + clearance)
    }
}

/// Distance between two segments: zero when they cross, else the least of
/// the four endpoint-to-segment distances.
fn segment_distance(p: &Segment, q: &Segment) -> f64 {
    let cross = |o: &Point, a: &Point, b: &Point| (a - o).perp(&(b - o));
    let (d1, d2) = (cross(&q.a, &q.b, &p.a), cross(&q.a, &q.b, &p.b));
    let (d3, d4) = (cross(&p.a, &p.b, &q.a), cross(&p.a, &p.b, &q.b));
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return 0.0;
    }
    q.distance(&p.a)
        .min(q.distance(&p.b))
        .min(p.distance(&q.a))
        .min(p.distance(&q.b))
}

/// The way from `from` to `to` as waypoints (both ends included), and whether
/// it keeps the clearance. The clearance is `clearance` or, when a station
/// itself stands closer to something, 90 % of that distance. When no way
/// exists, the straight leg is returned with `false`.
pub(super) fn route(obs: &Obstacles, from: Point, to: Point, clearance: f64) -> (Vec<Point>, bool) {
    let finite = |p: &Point| p.x.is_finite() && p.y.is_finite();
    if !(finite(&from) && finite(&to)) {
        return (vec![from, to], false);
    }
    let c = clearance
        .min(0.9 * obs.distance(&from))
        .min(0.9 * obs.distance(&to))
        .max(0.0);
    if obs.clear(&from, &to, c) {
        return (vec![from, to], true);
    }
    match grid_path(obs, from, to, c) {
        Some(cells) => (pull_taut(obs, from, to, &cells, 0.8 * c), true),
        None => (vec![from, to], false),
    }
}

/// Grid over the obstacles' extent (plus 2 m), at most ~1 million cells.
struct Grid {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
}

impl Grid {
    fn centre(&self, i: usize) -> Point {
        let (cx, cy) = (i % self.nx, i / self.nx);
        Point::new(
            self.x0 + (cx as f64 + 0.5) * self.cell,
            self.y0 + (cy as f64 + 0.5) * self.cell,
        )
    }

    fn index(&self, p: &Point) -> usize {
        let cx = (((p.x - self.x0) / self.cell) as usize).min(self.nx - 1);
        let cy = (((p.y - self.y0) / self.cell) as usize).min(self.ny - 1);
        cy * self.nx + cx
    }
}

/// A* over free cells (centre at least `c` from every obstacle); the start
/// and goal cells count as free. The cell centres of the path, start to goal.
fn grid_path(obs: &Obstacles, from: Point, to: Point, c: f64) -> Option<Vec<Point>> {
    let pts = obs
        .segments
        .iter()
        .flat_map(|s| [s.a, s.b])
        .chain(obs.discs.iter().map(|d| d.0))
        .chain([from, to]);
    let (mut lo, mut hi) = (
        Point::new(f64::MAX, f64::MAX),
        Point::new(f64::MIN, f64::MIN),
    );
    for p in pts {
        lo = lo.inf(&p);
        hi = hi.sup(&p);
    }
    let (w, h) = (hi.x - lo.x + 4.0, hi.y - lo.y + 4.0);
    let cell = 0.1f64.max((w * h / 1e6).sqrt()).max(c / 2.0);
    let grid = Grid {
        x0: lo.x - 2.0,
        y0: lo.y - 2.0,
        cell,
        nx: (w / cell).ceil() as usize + 1,
        ny: (h / cell).ceil() as usize + 1,
    };
    let n = grid.nx * grid.ny;
    let (start, goal) = (grid.index(&from), grid.index(&to));
    let free = free_cells(obs, &grid, c, [start, goal]);
    let goal_p = grid.centre(goal);
    let mut cost = vec![f64::INFINITY; n];
    let mut came = vec![usize::MAX; n];
    let mut open = BinaryHeap::new();
    cost[start] = 0.0;
    // Costs are non-negative, so their bit patterns order like the values.
    open.push(Reverse((0u64, start)));
    while let Some(Reverse((_, i))) = open.pop() {
        if i == goal {
            let mut path = vec![grid.centre(i)];
            let mut j = i;
            while came[j] != usize::MAX {
                j = came[j];
                path.push(grid.centre(j));
            }
            path.reverse();
            return Some(path);
        }
        let (cx, cy) = ((i % grid.nx) as i64, (i / grid.nx) as i64);
        for (dx, dy) in [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ] {
            let (x, y) = (cx + dx, cy + dy);
            if x < 0 || y < 0 || x >= grid.nx as i64 || y >= grid.ny as i64 {
                continue;
            }
            let j = y as usize * grid.nx + x as usize;
            if !free[j] {
                continue;
            }
            let step = if dx != 0 && dy != 0 {
                std::f64::consts::SQRT_2
            } else {
                1.0
            } * cell;
            let g = cost[i] + step;
            if g < cost[j] {
                cost[j] = g;
                came[j] = i;
                let f = g + (grid.centre(j) - goal_p).norm();
                open.push(Reverse((f.to_bits(), j)));
            }
        }
    }
    None
}

/// Which cells are free (centre at least `c` from every obstacle): each
/// obstacle marks only the cells of its box grown by `c`, so the cost is the
/// obstacles' area, not cells × obstacles. The `keep` cells stay free.
fn free_cells(obs: &Obstacles, grid: &Grid, c: f64, keep: [usize; 2]) -> Vec<bool> {
    let mut free = vec![true; grid.nx * grid.ny];
    let mut block = |lo: Point, hi: Point, near: &dyn Fn(&Point) -> bool| {
        let (a, b) = (
            grid.index(&(lo - Vec2::new(c, c))),
            grid.index(&(hi + Vec2::new(c, c))),
        );
        let (x0, y0, x1, y1) = (a % grid.nx, a / grid.nx, b % grid.nx, b / grid.nx);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let i = y * grid.nx + x;
                if free[i] && near(&grid.centre(i)) {
                    free[i] = false;
                }
            }
        }
    };
    for s in &obs.segments {
        block(s.a.inf(&s.b), s.a.sup(&s.b), &|p| s.distance(p) < c);
    }
    for (centre, r) in &obs.discs {
        let d = Vec2::new(*r, *r);
        block(centre - d, centre + d, &|p| (p - centre).norm() - r < c);
    }
    for k in keep {
        free[k] = true;
    }
    free
}

/// The grid path as few straight legs: from each waypoint, go along the path
/// while the straight line from the waypoint still keeps clearance `c`, and
/// put the next waypoint at the last point that did.
fn pull_taut(obs: &Obstacles, from: Point, to: Point, cells: &[Point], c: f64) -> Vec<Point> {
    let mut path: Vec<Point> = Vec::with_capacity(cells.len());
    path.push(from);
    path.extend(cells.iter().skip(1).take(cells.len().saturating_sub(2)));
    path.push(to);
    let mut out = vec![from];
    let mut i = 0;
    while i + 1 < path.len() {
        let mut j = i + 1;
        while j + 1 < path.len() && obs.clear(&path[i], &path[j + 1], c) {
            j += 1;
        }
        out.push(path[j]);
        i = j;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall(a: (f64, f64), b: (f64, f64)) -> Obstacles {
        Obstacles {
            segments: vec![Segment::new(Point::new(a.0, a.1), Point::new(b.0, b.1))],
            discs: vec![],
        }
    }

    #[test]
    fn straight_when_clear_and_around_a_wall_when_not() {
        let obs = wall((5.0, -3.0), (5.0, 3.0));
        let (p, ok) = route(&obs, Point::new(0.0, 5.0), Point::new(10.0, 5.0), 0.3);
        assert!(ok && p.len() == 2);
        let (p, ok) = route(&obs, Point::new(0.0, 0.0), Point::new(10.0, 0.0), 0.3);
        assert!(ok && p.len() > 2, "{p:?}");
        for w in p.windows(2) {
            assert!(obs.clear(&w[0], &w[1], 0.2), "{w:?}");
        }
        assert_eq!(segment_distance(&obs.segments[0], &obs.segments[0]), 0.0);
    }
}
