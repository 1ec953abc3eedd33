//! Exact nearest-segment lookup in O(1): a uniform grid over the model whose
//! cells list every segment that can be the nearest within the gate distance.
//! Built once per scene state; queried for every scan point at every iteration.

use crate::geom::{Aabb, Point, Segment, Vec2};

/// A model segment with its unit normal, ready for point-to-line residuals.
#[derive(Clone, Copy, Debug)]
pub struct ModelSegment {
    /// The segment (metres, drawing frame).
    pub segment: Segment,
    /// Unit normal (left of a→b).
    pub normal: crate::geom::Vec2,
    /// Index of the structure it belongs to in the caller's list.
    pub owner: usize,
    /// For a face of a closed outline, its outward normal (from the winding):
    /// the face is only seen from that side by a lidar outside the outline,
    /// and only from the other by one inside it (a room, a hoarding). `None`
    /// for a thin face, seen from both sides. [`Self::front`] decides per pose.
    pub outward: Option<crate::geom::Vec2>,
    /// The closed outline it belongs to, as an index into the grid's
    /// [`SegmentGrid::outlines`].
    pub outline: Option<u32>,
}

impl ModelSegment {
    /// A face; `outward_left` says which side is outside for a closed outline
    /// (`Some(true)`: the left of a→b), `None` for a two-sided thin face.
    /// `None` for a zero-length or non-finite segment (it has no normal).
    pub fn new(segment: Segment, owner: usize, outward_left: Option<bool>) -> Option<ModelSegment> {
        let d = segment.b - segment.a;
        let l = d.norm();
        if !(l > 1e-9 && l.is_finite()) {
            return None;
        }
        let normal = crate::geom::Vec2::new(-d.y / l, d.x / l);
        let outward = outward_left.map(|left| if left { normal } else { -normal });
        Some(ModelSegment {
            segment,
            normal,
            owner,
            outward,
            outline: None,
        })
    }

    /// This face as part of closed outline `k` of the grid.
    pub fn in_outline(mut self, k: usize) -> ModelSegment {
        self.outline = Some(k as u32);
        self
    }

    /// The normal of the side this face is seen from, given which outlines
    /// enclose the lidar ([`SegmentGrid::enclosing`]): the outward normal, turned
    /// round when the lidar stands inside the outline. `None`: seen from both sides.
    #[inline]
    pub fn front(&self, enclosing: &[bool]) -> Option<Vec2> {
        let inside = self
            .outline
            .is_some_and(|k| enclosing.get(k as usize).copied().unwrap_or(false));
        self.outward.map(|o| if inside { -o } else { o })
    }

    /// True when the face can be seen from `sensor` ([`Self::front`]).
    #[inline]
    pub fn seen_from(&self, sensor: &Point, enclosing: &[bool]) -> bool {
        self.front(enclosing)
            .is_none_or(|n| n.dot(&(sensor - self.segment.a)) > 0.0)
    }
}

pub use crate::geom::polygon_contains;

/// The grid. Cells hold indices into `segments`.
#[derive(Clone, Debug)]
pub struct SegmentGrid {
    segments: Vec<ModelSegment>,
    origin: Point,
    /// 1/cell size: a query multiplies instead of dividing.
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// `starts[c]..starts[c + 1]` indexes `items` for cell `c` (CSR layout: one allocation).
    starts: Vec<u32>,
    items: Vec<u32>,
    gate: f64,
    /// Per segment, what a query needs in one cache line: no recomputation of
    /// b − a or 1/|b − a|² per point and candidate.
    hot: Vec<HotSegment>,
    /// The closed outlines the faces belong to ([`ModelSegment::outline`]).
    outlines: Vec<Vec<Point>>,
    /// Per segment, the thin faces that hide it from a lidar on their far
    /// side ([`Self::with_screens`]); empty when none.
    screens: Vec<Vec<u32>>,
}

/// The per-query data of a segment: start, direction, 1/|d|² and unit normal.
#[derive(Clone, Copy, Debug)]
pub(crate) struct HotSegment {
    /// Start point a.
    pub a: Point,
    /// b − a.
    pub d: Vec2,
    /// 1/|b − a|² (segments are never zero-length: `ModelSegment::new` drops those).
    pub inv_l2: f64,
    /// Unit normal (left of a→b).
    pub normal: Vec2,
    /// The owner (as [`ModelSegment::owner`]), here so a match touches one cache line.
    pub owner: usize,
}

/// How near two structures' faces must come to meet, metres: the drawing's
/// abutting walls share a vertex or a face.
pub(crate) const MEET_M: f64 = 0.002;

/// Points within this many range σ of a face's end where it meets another
/// structure cannot tell which face they are on: the range noise carries
/// them across the corner, or onto an end face bared where abutting walls
/// were built apart. Both matchers leave them out: 2σ keeps 95 % of the
/// other face's points out and costs a 0.4 m plate on a 10 mm lidar a tenth
/// of its points. With them, the seed site's corners between plates biased
/// `gb-model`'s x by 0.4–0.8 of the Cramér–Rao σ at g, i and k.
pub(crate) const JOINT_MARGIN_SIGMAS: f64 = 2.0;

/// Set in a cache of [`SegmentGrid::ends_meeting`] once looked up.
pub(crate) const ENDS_KNOWN: u8 = 0x80;

impl SegmentGrid {
    /// Which ends of segment `k` meet another structure's face, or a point
    /// `also` takes as met (bit 0: `a`, bit 1: `b`).
    pub(crate) fn ends_meeting(&self, k: usize, also: impl Fn(&Point) -> bool) -> u8 {
        let s = &self.segments[k];
        let meets = |p: &Point| {
            (self.nearest_where(p, |o| o.owner != s.owner)).is_some_and(|(_, d)| d <= MEET_M)
                || also(p)
        };
        u8::from(meets(&s.segment.a)) | (u8::from(meets(&s.segment.b)) << 1)
    }

    /// Builds the grid for segments `(segment, owner)`. `gate` is the largest
    /// point-to-segment distance a query will accept; `cell` the cell size (metres).
    /// Zero-length segments are dropped (they carry no normal).
    pub fn new(
        segments: impl IntoIterator<Item = (Segment, usize)>,
        gate: f64,
        cell: f64,
    ) -> SegmentGrid {
        let segments = segments
            .into_iter()
            .filter_map(|(s, owner)| ModelSegment::new(s, owner, None))
            .collect();
        Self::from_segments(segments, gate, cell)
    }

    /// This grid with the closed outlines its faces name
    /// ([`ModelSegment::in_outline`]).
    pub fn with_outlines(mut self, outlines: Vec<Vec<Point>>) -> SegmentGrid {
        self.outlines = outlines;
        self
    }

    /// This grid with, per segment, the faces that screen it (indices into
    /// [`segments`](Self::segments)): parallel faces in front of it that
    /// cover its length, such as the near face of a wall drawn as two LINEs.
    /// Through such a face the segment cannot be seen ([`Self::screened`]).
    pub fn with_screens(mut self, screens: Vec<Vec<u32>>) -> SegmentGrid {
        self.screens = screens;
        self
    }

    /// True when a return at `p` cannot come from segment `k`: the beam from
    /// `sensor` to `p` crosses one of `k`'s screens ([`Self::with_screens`])
    /// within its extent before reaching `p`. A beam that passes a screen's
    /// end (an open wall end, a door jamb) still reaches `k`.
    #[inline]
    pub fn screened(&self, k: usize, sensor: &Point, p: &Point) -> bool {
        let Some(screens) = self.screens.get(k) else {
            return false;
        };
        screens.iter().any(|&s| {
            let screen = &self.segments[s as usize];
            let (a, d) = (screen.segment.a, screen.segment.b - screen.segment.a);
            let (ds, dp) = (
                screen.normal.dot(&(sensor - a)),
                screen.normal.dot(&(p - a)),
            );
            if ds * dp >= 0.0 {
                return false;
            }
            let cross = sensor + (p - sensor) * (ds / (ds - dp));
            (0.0..=1.0).contains(&((cross - a).dot(&d) / d.norm_squared()))
        })
    }

    /// The closed outlines the faces belong to.
    pub fn outlines(&self) -> &[Vec<Point>] {
        &self.outlines
    }

    /// Per closed outline: does it enclose `sensor`? What decides, per pose,
    /// which side of an outline's faces is their front ([`ModelSegment::front`]).
    pub fn enclosing(&self, sensor: &Point) -> Vec<bool> {
        self.outlines
            .iter()
            .map(|o| polygon_contains(o, sensor))
            .collect()
    }

    /// Builds the grid over prepared faces (see [`ModelSegment::new`]).
    pub fn from_segments(segments: Vec<ModelSegment>, gate: f64, cell: f64) -> SegmentGrid {
        let mut bounds = Aabb::empty();
        for s in &segments {
            bounds.extend(&s.segment.a);
            bounds.extend(&s.segment.b);
        }
        if bounds.is_empty() {
            bounds.extend(&Point::origin());
        }
        let cell = cell.max(1e-3);
        // Cap the grid size so a huge sparse drawing cannot exhaust memory.
        let size = bounds.size();
        let cell = cell.max(((size.x + 2.0 * gate) * (size.y + 2.0 * gate) / 4.0e6).sqrt());
        let origin = Point::new(bounds.min.x - gate - cell, bounds.min.y - gate - cell);
        let nx = ((size.x + 2.0 * gate) / cell).ceil() as usize + 3;
        let ny = ((size.y + 2.0 * gate) / cell).ceil() as usize + 3;

        // For each cell, the segments within (gate + half-diagonal) of its centre, pruned
        // to those that can be nearest for some point of the cell: a segment farther
        // from the centre than (nearest + diagonal) never wins.
        let half_diag = cell * std::f64::consts::FRAC_1_SQRT_2;
        // From the cell's column and row (an index division per cell cost a
        // third of the build).
        let centre = |cx: usize, cy: usize| {
            Point::new(
                origin.x + (cx as f64 + 0.5) * cell,
                origin.y + (cy as f64 + 0.5) * cell,
            )
        };
        // (cell, segment, distance) in one flat list, then a counting sort into CSR:
        // a Vec per cell cost more in allocations than the distances themselves.
        let mut pairs: Vec<(u32, u32, f64)> = Vec::new();
        for (i, s) in segments.iter().enumerate() {
            let mut b = Aabb::empty();
            b.extend(&s.segment.a);
            b.extend(&s.segment.b);
            let reach = gate + half_diag;
            let (x0, y0) =
                Self::cell_of(origin, cell, &Point::new(b.min.x - reach, b.min.y - reach));
            let (x1, y1) =
                Self::cell_of(origin, cell, &Point::new(b.max.x + reach, b.max.y + reach));
            for cy in y0..=y1.min(ny - 1) {
                for cx in x0..=x1.min(nx - 1) {
                    let ci = cy * nx + cx;
                    let d = s.segment.distance(&centre(cx, cy));
                    if d <= reach {
                        pairs.push((ci as u32, i as u32, d));
                    }
                }
            }
        }
        Self::assemble(segments, origin, cell, (nx, ny), gate, pairs)
    }

    /// [`from_segments`](Self::from_segments) with each segment's cells given:
    /// `cells[i]`, `lattice_cells` of `segments[i]` with this `gate` and
    /// `cell`, computed once for a segment that is in many grids (a build
    /// sequence's walls, one grid per station). The grid lies on the
    /// lattice those cells are on, so its cells are not those of
    /// `from_segments`, but its [`nearest`](Self::nearest) answers are: a
    /// cell lists every segment that can be the nearest within the gate for
    /// some point of it, in segment order, and the grid covers every point
    /// within the gate of a segment. A filtered search
    /// ([`nearest_where`](Self::nearest_where)) depends on the cells (a cell
    /// drops the segments its nearest one always beats): grids on the same
    /// lattice answer it alike.
    /// The segments back where `from_segments` would take larger cells (a
    /// region of more than 4e6 cells), or a list is not a segment's.
    pub fn from_segments_on_lattice(
        segments: Vec<ModelSegment>,
        gate: f64,
        cell: f64,
        cells: &[&[LatticeCell]],
    ) -> Result<SegmentGrid, Vec<ModelSegment>> {
        match Self::lattice_pairs(&segments, gate, cell, cells) {
            Some((origin, n, pairs)) => Ok(Self::assemble(segments, origin, cell, n, gate, pairs)),
            None => Err(segments),
        }
    }

    /// The lattice grid's origin, size and (cell, segment, distance) pairs.
    #[allow(clippy::type_complexity)]
    fn lattice_pairs(
        segments: &[ModelSegment],
        gate: f64,
        cell: f64,
        cells: &[&[LatticeCell]],
    ) -> Option<(Point, (usize, usize), Vec<(u32, u32, f64)>)> {
        if cells.len() != segments.len() || segments.is_empty() || cell.is_nan() || cell < 1e-3 {
            return None;
        }
        let mut bounds = Aabb::empty();
        for s in segments {
            bounds.extend(&s.segment.a);
            bounds.extend(&s.segment.b);
        }
        let size = bounds.size();
        if cell < ((size.x + 2.0 * gate) * (size.y + 2.0 * gate) / 4.0e6).sqrt() {
            return None;
        }
        // Lattice cells [ox, ox + nx) × [oy, oy + ny), covering the segments
        // and a gate and a cell round them, as `from_segments`' grid does.
        let first = |v: f64| ((v - gate - cell) / cell).floor();
        let (fx, fy) = (first(bounds.min.x), first(bounds.min.y));
        let count = |lo: f64, hi: f64| ((hi + gate + cell) / cell - lo).ceil() + 1.0;
        let (nxf, nyf) = (count(fx, bounds.max.x), count(fy, bounds.max.y));
        let limit = f64::from(i32::MAX);
        if !(fx.abs() < limit && fy.abs() < limit && nxf * nyf <= 8.0e6) {
            return None;
        }
        let (ox, oy, nx, ny) = (fx as i64, fy as i64, nxf as usize, nyf as usize);
        let origin = Point::new(ox as f64 * cell, oy as f64 * cell);
        let mut pairs: Vec<(u32, u32, f64)> = Vec::new();
        for (i, list) in cells.iter().enumerate() {
            // A face always reaches the cell of its middle: none is a list
            // for another face (or too far out for the lattice).
            if list.is_empty() {
                return None;
            }
            for c in list.iter() {
                let (cx, cy) = (i64::from(c.x) - ox, i64::from(c.y) - oy);
                // Inside by construction; a list made for another cell size
                // or gate is refused rather than trusted.
                if !(0..nx as i64).contains(&cx) || !(0..ny as i64).contains(&cy) {
                    return None;
                }
                pairs.push((
                    (cy as usize * nx + cx as usize) as u32,
                    i as u32,
                    c.distance,
                ));
            }
        }
        Some((origin, (nx, ny), pairs))
    }

    /// The grid from its (cell, segment, distance to the cell's centre)
    /// pairs, in segment order.
    fn assemble(
        segments: Vec<ModelSegment>,
        origin: Point,
        cell: f64,
        (nx, ny): (usize, usize),
        gate: f64,
        pairs: Vec<(u32, u32, f64)>,
    ) -> SegmentGrid {
        let half_diag = cell * std::f64::consts::FRAC_1_SQRT_2;
        let (starts, items) = prune_cells(csr(pairs, nx * ny), half_diag);
        let hot = segments
            .iter()
            .map(|s| {
                let d = s.segment.b - s.segment.a;
                HotSegment {
                    a: s.segment.a,
                    d,
                    inv_l2: 1.0 / d.norm_squared(),
                    normal: s.normal,
                    owner: s.owner,
                }
            })
            .collect();
        SegmentGrid {
            hot,
            outlines: Vec::new(),
            screens: Vec::new(),
            segments,
            origin,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            starts,
            items,
            gate,
        }
    }

    fn cell_of(origin: Point, cell: f64, p: &Point) -> (usize, usize) {
        let fx = ((p.x - origin.x) / cell).floor().max(0.0);
        let fy = ((p.y - origin.y) / cell).floor().max(0.0);
        (fx as usize, fy as usize)
    }

    /// All model segments.
    pub fn segments(&self) -> &[ModelSegment] {
        &self.segments
    }

    /// The gate distance the grid was built for.
    pub fn gate(&self) -> f64 {
        self.gate
    }

    /// The nearest segment to `p` within the gate: its index and distance.
    /// `None` outside the grid or when nothing is within the gate.
    pub fn nearest(&self, p: &Point) -> Option<(usize, f64)> {
        self.nearest_accepted(p, |_, _| true)
    }

    /// Like [`nearest`](Self::nearest), but only among segments `accept` allows
    /// (e.g. faces turned toward the sensor).
    pub fn nearest_where(
        &self,
        p: &Point,
        accept: impl Fn(&ModelSegment) -> bool,
    ) -> Option<(usize, f64)> {
        self.nearest_accepted(p, |_, s| accept(s))
    }

    /// The search behind [`nearest_where`](Self::nearest_where); `accept` also gets
    /// the segment's index.
    pub(crate) fn nearest_accepted(
        &self,
        p: &Point,
        accept: impl Fn(usize, &ModelSegment) -> bool,
    ) -> Option<(usize, f64)> {
        self.nearest_by_index(p, |i| accept(i, &self.segments[i]))
            .map(|(i, s2)| (i, s2.sqrt()))
    }

    /// The per-query data of segment `i` (for the registration's hot loop).
    #[inline]
    pub(crate) fn hot(&self, i: usize) -> &HotSegment {
        &self.hot[i]
    }

    /// The nearest segment among those `accept` allows: its index and *squared*
    /// distance. Candidates are compared on squared distances, with the square
    /// root taken only to break near-ties exactly as comparing distances would
    /// (the first of equal distances wins).
    #[inline]
    pub(crate) fn nearest_by_index(
        &self,
        p: &Point,
        accept: impl Fn(usize) -> bool,
    ) -> Option<(usize, f64)> {
        self.nearest_by_index_counted(p, accept, &mut 0)
    }

    /// Like [`nearest_by_index`](Self::nearest_by_index), and adds the number of
    /// candidate segments the lookup looked at (those listed in the point's cell)
    /// to `candidates`: the cost of the lookup, O(1) by construction of the grid.
    #[inline]
    pub(crate) fn nearest_by_index_counted(
        &self,
        p: &Point,
        accept: impl Fn(usize) -> bool,
        candidates: &mut usize,
    ) -> Option<(usize, f64)> {
        let fx = (p.x - self.origin.x) * self.inv_cell;
        let fy = (p.y - self.origin.y) * self.inv_cell;
        // Also rejects NaN coordinates.
        if !(fx >= 0.0 && fy >= 0.0 && fx < self.nx as f64 && fy < self.ny as f64) {
            return None;
        }
        // SAFETY: fx and fy are finite, non-negative and below nx, ny (checked just
        // above), so truncation to usize is exact and in range. The checked `as`
        // cast saturates, which cost a quarter of the lookup.
        let (ix, iy): (usize, usize) = unsafe { (fx.to_int_unchecked(), fy.to_int_unchecked()) };
        let c = iy * self.nx + ix;
        // Ties within rounding of the gate or of each other are immaterial to a
        // registration: plain comparisons of squared distances (the first of equal
        // distances wins).
        let mut best_i = usize::MAX;
        let mut best2 = self.gate * self.gate;
        let (lo, hi) = (self.starts[c] as usize, self.starts[c + 1] as usize);
        *candidates += hi - lo;
        for &i in &self.items[lo..hi] {
            let i = i as usize;
            if !accept(i) {
                continue;
            }
            let s2 = self.distance2(i, p);
            if s2 < best2 || (best_i == usize::MAX && s2 == best2) {
                best_i = i;
                best2 = s2;
            }
        }
        (best_i != usize::MAX).then_some((best_i, best2))
    }

    /// Squared distance from `p` to segment `i`.
    #[inline]
    fn distance2(&self, i: usize, p: &Point) -> f64 {
        let h = &self.hot[i];
        let t = ((p - h.a).dot(&h.d) * h.inv_l2).clamp(0.0, 1.0);
        ((h.a + h.d * t) - p).norm_squared()
    }
}

/// Counting sort of (cell, segment, distance) pairs into CSR: `starts` (one
/// more than the cells) and the segments of each cell, with their distance
/// to its centre, in pair order.
fn csr(pairs: Vec<(u32, u32, f64)>, cells: usize) -> (Vec<u32>, Vec<(u32, f64)>) {
    let mut starts = vec![0u32; cells + 1];
    for &(ci, _, _) in &pairs {
        starts[ci as usize + 1] += 1;
    }
    for ci in 0..cells {
        starts[ci + 1] += starts[ci];
    }
    let mut fill = starts.clone();
    let mut sorted = vec![(0u32, 0.0); pairs.len()];
    // Pairs come segment by segment, so each cell's list stays in segment order.
    for &(ci, i, d) in &pairs {
        sorted[fill[ci as usize] as usize] = (i, d);
        fill[ci as usize] += 1;
    }
    (starts, sorted)
}

/// Prunes each cell to the segments that can be nearest for some point of it:
/// a segment farther from the centre than (nearest + diagonal) never wins.
fn prune_cells(
    (starts, sorted): (Vec<u32>, Vec<(u32, f64)>),
    half_diag: f64,
) -> (Vec<u32>, Vec<u32>) {
    let cells = starts.len() - 1;
    let mut items = Vec::with_capacity(sorted.len());
    let mut kept = Vec::with_capacity(cells + 1);
    kept.push(0u32);
    for ci in 0..cells {
        let list = &sorted[starts[ci] as usize..starts[ci + 1] as usize];
        if list.len() > 1 {
            let best = list.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            (items).extend(
                (list.iter())
                    .filter(|p| p.1 <= best + 2.0 * half_diag + 1e-12)
                    .map(|p| p.0),
            );
        } else {
            items.extend(list.iter().map(|p| p.0));
        }
        kept.push(items.len() as u32);
    }
    (kept, items)
}

/// A cell of the lattice of cells `cell` anchored at the drawing's origin
/// (cell (x, y) spans `[x·cell, (x + 1)·cell)` × `[y·cell, (y + 1)·cell)`),
/// and a segment's distance to its centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatticeCell {
    /// Column.
    pub x: i32,
    /// Row.
    pub y: i32,
    /// The segment's distance to the cell's centre, metres.
    pub distance: f64,
}

/// The lattice cells (see [`LatticeCell`]) whose centre lies within `gate`
/// plus half a cell diagonal of `s`: what a grid over `s` lists it in
/// ([`SegmentGrid::from_segments_on_lattice`]). Empty for a segment too far
/// from the origin for the lattice's `i32` indices.
pub fn lattice_cells(s: &Segment, gate: f64, cell: f64) -> Vec<LatticeCell> {
    let reach = gate + cell * std::f64::consts::FRAC_1_SQRT_2;
    let lo = |v: f64| ((v - reach) / cell).floor();
    let hi = |v: f64| ((v + reach) / cell).floor();
    let (x0, x1) = (lo(s.a.x.min(s.b.x)), hi(s.a.x.max(s.b.x)));
    let (y0, y1) = (lo(s.a.y.min(s.b.y)), hi(s.a.y.max(s.b.y)));
    let limit = f64::from(i32::MAX) - 1.0;
    if ![x0, x1, y0, y1].iter().all(|v| v.abs() < limit) {
        return Vec::new();
    }
    let mut out = Vec::new();
    for y in y0 as i32..=y1 as i32 {
        for x in x0 as i32..=x1 as i32 {
            let c = Point::new((f64::from(x) + 0.5) * cell, (f64::from(y) + 0.5) * cell);
            let distance = s.distance(&c);
            if distance <= reach {
                out.push(LatticeCell { x, y, distance });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn grid_nearest_equals_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let segs: Vec<(Segment, usize)> = (0..200)
            .map(|i| {
                let a = Point::new(rng.random_range(0.0..20.0), rng.random_range(0.0..12.0));
                let b = a + crate::geom::Vec2::new(
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-2.0..2.0),
                );
                (Segment::new(a, b), i)
            })
            .collect();
        let gate = 0.5;
        let grid = SegmentGrid::new(segs.clone(), gate, 0.1);
        for _ in 0..5000 {
            let p = Point::new(rng.random_range(-1.0..21.0), rng.random_range(-1.0..13.0));
            let brute = segs
                .iter()
                .map(|(s, _)| s.distance(&p))
                .fold(f64::INFINITY, f64::min);
            match grid.nearest(&p) {
                Some((_, d)) => assert!((d - brute).abs() < 1e-12, "grid {d} brute {brute}"),
                None => assert!(brute > gate, "missed a segment at {brute}"),
            }
        }
    }

    #[test]
    fn empty_model_and_bad_points_find_nothing() {
        let g = SegmentGrid::new(Vec::new(), 0.3, 0.05);
        assert!(g.nearest(&Point::new(0.0, 0.0)).is_none());
        let g = SegmentGrid::new(
            [(Segment::new(Point::new(0.0, 0.0), Point::new(1.0, 0.0)), 0)],
            0.3,
            0.05,
        );
        assert!(g.nearest(&Point::new(f64::NAN, 0.0)).is_none());
        assert!(g.nearest(&Point::new(1e9, 0.0)).is_none());
        assert_eq!(g.nearest(&Point::new(0.5, 0.2)).map(|x| x.0), Some(0));
    }
}
