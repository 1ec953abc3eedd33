//! The drawing as a registration target: the segments of the walls standing at
//! a task (and optionally the fixed structures), in an O(1) lookup grid built
//! once per scene state.

use super::grid::{LatticeCell, ModelSegment, SegmentGrid, lattice_cells};
use super::point_to_line::{IcpError, PointToLineParams, Registration, register_points_to_lines};
use crate::geom::{Point, Pose, Segment};
use crate::lidar::Scan;
use crate::sequence::Scene;

/// Which structure a model segment belongs to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ModelOwner {
    /// `scene.walls[i]`.
    Wall(usize, String),
    /// `scene.fixed[i]`.
    Fixed(usize, String),
}

impl ModelOwner {
    /// The wall or fixed-structure id.
    pub fn id(&self) -> &str {
        match self {
            ModelOwner::Wall(_, id) | ModelOwner::Fixed(_, id) => id,
        }
    }
}

/// A wall's drawn face, the same in every model of the site (station models
/// hold different structures, so a face's index does not carry over): the
/// wall's id and the face's end points, to the micrometre.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FaceKey {
    /// The wall's id.
    pub wall: String,
    ends: [i64; 4],
}

/// Circles (round columns) become polygons with this many sides for matching.
const CIRCLE_SIDES: usize = 32;

/// The registration target of `gb-model`.
#[derive(Clone, Debug)]
pub struct WallModel {
    grid: SegmentGrid,
    owners: Vec<ModelOwner>,
}

impl WallModel {
    /// The model of the walls standing in `scene`, plus its fixed structures
    /// when `include_fixed` (they are in the drawing too), leaving out the walls
    /// whose ids are in `exclude` (e.g. flagged as built off-plan).
    pub fn new(scene: &Scene, include_fixed: bool, exclude: &[String], gate_m: f64) -> WallModel {
        Self::within(scene, include_fixed, exclude, gate_m, None)
    }

    /// [`new`](Self::new), keeping only the structures whose bounding box
    /// meets `region` (when given): e.g. what a lidar can reach from a
    /// station. On a site far larger than the lidar's reach the lookup grid
    /// then covers the reach, not the site.
    pub fn within(
        scene: &Scene,
        include_fixed: bool,
        exclude: &[String],
        gate_m: f64,
        region: Option<&crate::geom::Aabb>,
    ) -> WallModel {
        Self::build(scene, include_fixed, exclude, gate_m, region, None)
    }

    /// [`within`](Self::within), its lookup grid assembled from `cells` (each
    /// face's grid cells, computed once for a whole build sequence) where
    /// they hold this scene's faces: the same model, the same answers,
    /// without each station computing every face's cells again (a third of
    /// `within` on a site of thousands of walls).
    pub fn within_cached(
        scene: &Scene,
        include_fixed: bool,
        exclude: &[String],
        gate_m: f64,
        region: Option<&crate::geom::Aabb>,
        cells: &ModelCells,
    ) -> WallModel {
        Self::build(scene, include_fixed, exclude, gate_m, region, Some(cells))
    }

    fn build(
        scene: &Scene,
        include_fixed: bool,
        exclude: &[String],
        gate_m: f64,
        region: Option<&crate::geom::Aabb>,
        cells: Option<&ModelCells>,
    ) -> WallModel {
        let inside = |g: &crate::plan::Geometry| region.is_none_or(|r| r.intersects(&g.aabb()));
        let mut owners = Vec::new();
        let mut segs: Vec<ModelSegment> = Vec::new();
        let mut outlines: Vec<Vec<Point>> = Vec::new();
        // Per face, its cells from `cells` (`None`: not there).
        let mut lists: Vec<Option<&[LatticeCell]>> = Vec::new();
        let mut add = |owner: ModelOwner, g: &crate::plan::Geometry| {
            let k = owners.len();
            let cached = cells.and_then(|c| c.of(&owner, g, gate_m));
            owners.push(owner);
            let (faces, outline) = faces(g, k);
            let o = outline.as_ref().map(|_| outlines.len());
            let n = faces.len();
            segs.extend(faces.into_iter().map(|s| match o {
                Some(o) => s.in_outline(o),
                None => s,
            }));
            match cached {
                Some(c) if c.len() == n => lists.extend(c.iter().map(|l| Some(l.as_slice()))),
                _ => lists.extend(std::iter::repeat_n(None, n)),
            }
            outlines.extend(outline);
        };
        for (i, w) in scene.walls.iter().enumerate() {
            if !exclude.iter().any(|e| e == &w.id) && inside(&w.geometry) {
                add(ModelOwner::Wall(i, w.id.clone()), &w.geometry);
            }
        }
        if include_fixed {
            for (i, f) in scene.fixed.iter().enumerate() {
                if inside(&f.geometry) {
                    add(ModelOwner::Fixed(i, f.id.clone()), &f.geometry);
                }
            }
        }
        let hidden = shared_faces(&segs);
        let mut k = 0;
        segs.retain(|_| {
            k += 1;
            !hidden[k - 1]
        });
        let mut k = 0;
        lists.retain(|_| {
            k += 1;
            !hidden[k - 1]
        });
        let screens = thin_face_screens(&segs, gate_m);
        // The grid on the lattice of its cells, from the cells held where
        // every face's are, else computed here: the same grid either way
        // (a grid's cells decide which faces a filtered search can still
        // find, so both must be the same cells).
        let held: Option<Vec<&[LatticeCell]>> = match cells {
            Some(c) if c.gate == gate_m && c.cell == GRID_CELL_M => lists.into_iter().collect(),
            _ => None,
        };
        let computed: Vec<Vec<LatticeCell>>;
        let lists: Vec<&[LatticeCell]> = match held {
            Some(l) => l,
            None => {
                computed = (segs.iter())
                    .map(|s| lattice_cells(&s.segment, gate_m, GRID_CELL_M))
                    .collect();
                computed.iter().map(Vec::as_slice).collect()
            }
        };
        let grid = match SegmentGrid::from_segments_on_lattice(segs, gate_m, GRID_CELL_M, &lists) {
            Ok(grid) => grid,
            Err(segs) => SegmentGrid::from_segments(segs, gate_m, GRID_CELL_M),
        };
        WallModel {
            grid: grid.with_outlines(outlines).with_screens(screens),
            owners,
        }
    }

    /// True when the model has no segment.
    pub fn is_empty(&self) -> bool {
        self.grid.segments().is_empty()
    }

    /// How many structures (owner indices) the model has.
    pub fn owner_count(&self) -> usize {
        self.owners.len()
    }

    /// The structure behind an owner index of a [`Registration`].
    pub fn owner(&self, k: usize) -> &ModelOwner {
        &self.owners[k]
    }

    /// The lookup grid.
    pub fn grid(&self) -> &SegmentGrid {
        &self.grid
    }

    /// Labels each beam of `scan`: is its return a generated-building point
    /// (the paper's Gb points)? It is when, placed at `prior`, it lies within
    /// `tolerance` of a built wall's face (nearer to it than to any fixed
    /// structure in the model) and is not bright enough to be a reflector.
    ///
    /// Distance to the drawn faces rather than a ray cast at `prior`: a cast
    /// from a prior 1° off hits a far or oblique wall at a range 0.15 m or more
    /// from the measured one, which dropped a quarter of the wall returns on
    /// the demo floor, the far ones that fix the heading first.
    pub fn building_mask(
        &self,
        scan: &Scan,
        prior: &Pose,
        intensity_threshold: f64,
        tolerance: &LabelTolerance,
    ) -> Vec<bool> {
        self.building_faces(scan, prior, intensity_threshold, tolerance)
            .iter()
            .map(Option::is_some)
            .collect()
    }

    /// [`building_mask`](Self::building_mask) with the face each building
    /// point lies on: its index in [`grid`](Self::grid)`().segments()`.
    pub fn building_faces(
        &self,
        scan: &Scan,
        prior: &Pose,
        intensity_threshold: f64,
        tolerance: &LabelTolerance,
    ) -> Vec<Option<usize>> {
        (0..scan.len())
            .map(|i| {
                if scan.intensities[i] >= intensity_threshold {
                    return None;
                }
                let q = scan.point(i)?;
                let tol = tolerance.at_range(scan.ranges[i]);
                let (k, d) = self.grid.nearest(&(prior * q))?;
                let on_wall = matches!(
                    self.owner(self.grid.segments()[k].owner),
                    ModelOwner::Wall(..)
                );
                (d <= tol && on_wall).then_some(k)
            })
            .collect()
    }

    /// Of the building points `faces` names (from
    /// [`building_faces`](Self::building_faces)), those on one of `walls`
    /// (ids): e.g. the walls that already stood at the previous station.
    ///
    /// What two adjacent stations can both have seen: a return off a wall
    /// built since has no partner in the previous scan, and point-to-point ICP
    /// pairs it with the nearest old wall anyway. On the seed site that
    /// dragged `gb-kdt-icp` 180 mm off at station e (the paper: Gb-Kdt-ICP
    /// "reduces the likelihoods of mismatches").
    pub fn on_walls_among(&self, walls: &[String], faces: &[Option<usize>]) -> Vec<bool> {
        let among: std::collections::HashSet<&str> = walls.iter().map(String::as_str).collect();
        let stood: Vec<bool> = self
            .owners
            .iter()
            .map(|o| matches!(o, ModelOwner::Wall(..)) && among.contains(o.id()))
            .collect();
        faces
            .iter()
            .map(|f| f.is_some_and(|k| stood[self.grid.segments()[k].owner]))
            .collect()
    }

    /// The key of model face `k`; `None` for a fixed structure's.
    fn face_key(&self, k: usize) -> Option<FaceKey> {
        let seg = &self.grid.segments()[k];
        let ModelOwner::Wall(_, id) = &self.owners[seg.owner] else {
            return None;
        };
        let um = |v: f64| (v * 1e6).round() as i64;
        let (a, b) = (seg.segment.a, seg.segment.b);
        Some(FaceKey {
            wall: id.clone(),
            ends: [um(a.x), um(a.y), um(b.x), um(b.y)],
        })
    }

    /// The wall faces that at least `min_points` of the building points
    /// `faces` names (best from [`facing_faces`](Self::facing_faces)) lie
    /// on, sorted: what a station saw of the building, face by face.
    pub fn faces_seen(&self, faces: &[Option<usize>], min_points: usize) -> Vec<FaceKey> {
        let mut count = std::collections::HashMap::<usize, usize>::new();
        for k in faces.iter().flatten() {
            *count.entry(*k).or_default() += 1;
        }
        let mut seen: Vec<FaceKey> = count
            .into_iter()
            .filter(|&(_, n)| n >= min_points.max(1))
            .filter_map(|(k, _)| self.face_key(k))
            .collect();
        seen.sort();
        seen.dedup();
        seen
    }

    /// Of the building points `faces` names (best from
    /// [`facing_faces`](Self::facing_faces)), those on one of the faces
    /// `seen` (sorted, from [`faces_seen`](Self::faces_seen) on another
    /// station's model): the returns two stations can both have.
    ///
    /// Finer than [`on_walls_among`](Self::on_walls_among): a wall seen from
    /// its other side, or one whose faces toward this station the other
    /// could not see, has no partner in the other scan. On the demo floor a
    /// station in a room matched the room's side of a partition with the
    /// corridor's side that the station before had seen, and gb-kdt-icp
    /// ended a wall's thickness (132–177 mm) off.
    pub fn on_faces_among(&self, seen: &[FaceKey], faces: &[Option<usize>]) -> Vec<bool> {
        let mut on: Vec<Option<bool>> = vec![None; self.grid.segments().len()];
        faces
            .iter()
            .map(|f| {
                f.is_some_and(|k| {
                    *on[k].get_or_insert_with(|| {
                        self.face_key(k)
                            .is_some_and(|key| seen.binary_search(&key).is_ok())
                    })
                })
            })
            .collect()
    }

    /// The faces of the building points `faces` names (from
    /// [`building_faces`](Self::building_faces) at `prior`), each moved to
    /// the nearest wall face turned toward the station: the face the lidar
    /// can have hit. The nearest face alone cannot tell the two faces of a
    /// thin plate apart from a prior 30 mm off; the one turned away from
    /// the lidar it cannot have hit.
    pub fn facing_faces(
        &self,
        scan: &Scan,
        prior: &Pose,
        faces: &[Option<usize>],
    ) -> Vec<Option<usize>> {
        let station = Point::from(prior.translation.vector);
        let enclosing = self.grid.enclosing(&station);
        faces
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let k = (*f)?;
                let q = prior * scan.point(i)?;
                let toward = station - q;
                let facing =
                    |s: &ModelSegment| s.front(&enclosing).is_none_or(|n| n.dot(&toward) > 0.0);
                // Most returns are labelled on a face turned toward the lidar
                // already: only the others are searched again.
                if facing(&self.grid.segments()[k]) {
                    return Some(k);
                }
                self.grid
                    .nearest_where(&q, |s| {
                        matches!(self.owners[s.owner], ModelOwner::Wall(..)) && facing(s)
                    })
                    .map(|(k, _)| k)
            })
            .collect()
    }
}

/// How far off a drawn face a return may lie and still be labelled as on it:
/// `base_m + range × per_metre`, the prior's position and heading
/// uncertainty (a heading error moves a return by its range times the angle).
/// Never more than the model's gate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelTolerance {
    /// At zero range, metres: the prior's position uncertainty plus the noise.
    pub base_m: f64,
    /// Growth with range, metres per metre: the prior's heading uncertainty.
    pub per_metre: f64,
}

impl LabelTolerance {
    /// Around a planned station, when no reflector fix is there to label
    /// from: the robot parks within a few centimetres and a degree or so of
    /// its station (the simulator draws up to 30 mm / 1°).
    pub const PLAN: LabelTolerance = LabelTolerance {
        base_m: 0.08,
        per_metre: 0.026, // tan 1.5°
    };

    /// The tolerance at `range_m`.
    pub fn at_range(&self, range_m: f64) -> f64 {
        self.base_m + range_m * self.per_metre
    }
}

/// Shoelace area: positive for counter-clockwise outlines.
fn signed_area(points: &[Point]) -> f64 {
    let n = points.len();
    (0..n)
        .map(|i| {
            let (a, b) = (points[i], points[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        / 2.0
}

/// The scan points that may lie on buildings: returns below the reflector
/// intensity threshold, in scan order (robot frame).
///
/// The same points as [`Scan::point`] to within 1e-14 relative: on evenly
/// spaced beams (every simulated or real scan) the beam directions come from
/// a rotation recurrence, re-seeded with an exact `sin_cos` every 32 beams,
/// instead of one `sin_cos` per beam (a tenth of the `gb-model` time).
pub fn building_points(scan: &Scan, intensity_threshold: f64) -> Vec<Point> {
    const RESEED: usize = 32;
    let n = scan.len();
    let a = &scan.angles;
    let step = if n > 1 { a[1] - a[0] } else { 0.0 };
    let even = n > 1
        && step.is_finite()
        && a.windows(2)
            .all(|w| ((w[1] - w[0]) - step).abs() <= 1e-12 * step.abs().max(1.0));
    let (ds, dc) = step.sin_cos();
    let mut out = Vec::with_capacity(n);
    let (mut s, mut c) = (0.0, 1.0);
    for (i, &angle) in a.iter().enumerate() {
        if even {
            if i % RESEED == 0 {
                (s, c) = angle.sin_cos();
            } else {
                (s, c) = (s * dc + c * ds, c * dc - s * ds);
            }
        }
        // Unknown intensity (NaN) counts as a building point.
        let building = scan.intensities[i].is_nan() || scan.intensities[i] < intensity_threshold;
        let r = scan.ranges[i];
        if building && r.is_finite() {
            if !even {
                (s, c) = angle.sin_cos();
            }
            out.push(Point::new(r * c, r * s));
        }
    }
    out
}

/// `gb-model`: registers the scan's building points to the drawing's standing walls.
pub fn locate_on_walls(
    model: &WallModel,
    scan: &Scan,
    prior: &Pose,
    intensity_threshold: f64,
    params: &PointToLineParams,
) -> Result<Registration, IcpError> {
    let pts = building_points(scan, intensity_threshold);
    register_points_to_lines(&pts, model.grid(), prior, params)
}

/// The faces where two outlines touch (walls drawn as abutting rectangles),
/// to be removed: such a face is inside the masonry and can never be
/// scanned, but would attract points near the joint and invent a constraint
/// along the wall.
fn shared_faces(segs: &[ModelSegment]) -> Vec<bool> {
    const TOUCH_M: f64 = 0.002;
    let n = segs.len();
    let mut hidden = vec![false; n];
    for i in 0..n {
        let (a, oa) = (&segs[i], segs[i].outward);
        let Some(oa) = oa else { continue };
        for (j, b) in segs.iter().enumerate() {
            let Some(ob) = b.outward else { continue };

            if i == j || a.owner == b.owner || oa.dot(&ob) > -0.999 {
                continue;
            }
            // Collinear within TOUCH_M, and `a` lies within `b`'s extent.
            let on_b = |p: &Point| b.segment.distance(p) <= TOUCH_M;
            if on_b(&a.segment.a) && on_b(&a.segment.b) {
                hidden[i] = true;
                break;
            }
        }
    }
    hidden
}

/// The faces of outline `g` of owner `k` (degenerate ones left out), and
/// the outline's points when it is closed (its faces' front side then
/// follows from the winding and, per pose, from whether it encloses the
/// lidar; the faces still need [`ModelSegment::in_outline`]).
fn faces(g: &crate::plan::Geometry, k: usize) -> (Vec<ModelSegment>, Option<Vec<Point>>) {
    match g {
        crate::plan::Geometry::Circle { center, radius } => {
            let pts: Vec<Point> = (0..=CIRCLE_SIDES)
                .map(|i| {
                    let a = i as f64 * std::f64::consts::TAU / CIRCLE_SIDES as f64;
                    Point::new(center.x + radius * a.cos(), center.y + radius * a.sin())
                })
                .collect();
            // Counter-clockwise: the outside is on the right.
            let segs = (pts.windows(2))
                .filter_map(|w| ModelSegment::new(Segment::new(w[0], w[1]), k, Some(false)))
                .collect();
            (segs, Some(pts))
        }
        crate::plan::Geometry::Polyline { points, closed } => {
            // A closed outline is a solid seen from outside, or a room
            // seen from inside. A thin open face is seen from both sides.
            let outward_left = (*closed && points.len() > 2).then(|| signed_area(points) < 0.0);
            let segs = (g.segments().into_iter())
                .filter_map(|s| ModelSegment::new(s, k, outward_left))
                .collect();
            (segs, outward_left.map(|_| points.clone()))
        }
    }
}

/// Cell size of a model's lookup grid, metres.
const GRID_CELL_M: f64 = 0.05;

/// Each face's lookup-grid cells (`lattice_cells`) for every wall and
/// fixed structure of a scene, computed once: a build sequence's stations
/// build their models ([`WallModel::within_cached`]) from the scene of its
/// last task, of which theirs are a part.
#[derive(Clone, Debug, Default)]
pub struct ModelCells {
    gate: f64,
    cell: f64,
    /// By structure id: its outline and, per face, its cells.
    walls: std::collections::HashMap<String, Structure>,
    fixed: std::collections::HashMap<String, Structure>,
}

#[derive(Clone, Debug)]
struct Structure {
    geometry: crate::plan::Geometry,
    faces: Vec<Vec<LatticeCell>>,
}

impl ModelCells {
    /// The cells of every structure of `scene` for models of gate `gate_m`.
    pub fn new(scene: &Scene, gate_m: f64) -> ModelCells {
        let of = |g: &crate::plan::Geometry| Structure {
            geometry: g.clone(),
            faces: (faces(g, 0).0.iter())
                .map(|s| lattice_cells(&s.segment, gate_m, GRID_CELL_M))
                .collect(),
        };
        ModelCells {
            gate: gate_m,
            cell: GRID_CELL_M,
            walls: (scene.walls.iter())
                .map(|w| (w.id.clone(), of(&w.geometry)))
                .collect(),
            fixed: (scene.fixed.iter())
                .map(|f| (f.id.clone(), of(&f.geometry)))
                .collect(),
        }
    }

    /// The faces' cells of `owner` drawn as `g`, when held (with the same
    /// outline) for `gate_m`.
    fn of(
        &self,
        owner: &ModelOwner,
        g: &crate::plan::Geometry,
        gate_m: f64,
    ) -> Option<&Vec<Vec<LatticeCell>>> {
        let held = match owner {
            ModelOwner::Wall(_, id) => self.walls.get(id),
            ModelOwner::Fixed(_, id) => self.fixed.get(id),
        }?;
        (self.gate == gate_m && held.geometry == *g).then_some(&held.faces)
    }
}

/// Per face, the thin faces that screen it (see [`SegmentGrid::with_screens`]):
/// a wall drawn as two LINEs is two thin faces, seen from both sides, but
/// from the room only the near one is seen; the far one lies behind it. Open
/// to the match, the far face takes the near face's returns wherever a prior
/// off in heading puts them nearer to it: at 10 m, 0.5° moves a return
/// 87 mm, half of a 160 mm wall, and the fit then settles there and reports
/// the far face off the drawing. A beam that passes the near face's end (an
/// open wall end) still reaches the far face.
///
/// A thin face screens another when they are parallel, `max_gap` or less
/// apart, and its extent covers the other's but for the gap at each end (where a
/// cross wall closes the corner).
fn thin_face_screens(segs: &[ModelSegment], max_gap: f64) -> Vec<Vec<u32>> {
    const PARALLEL_COS: f64 = 0.999;
    const TOUCH_M: f64 = 0.002;
    // A screen passes within `max_gap` of the middle of the face it screens:
    // each thin face is listed in the cells it runs through, and a face
    // looks for its screens in the 3 × 3 cells around its middle (cells of
    // at least 4 gaps: a sample every half cell is within a gap and a
    // quarter cell of any point of the face). Linear in the faces, not
    // quadratic: a large drawing has thousands.
    let cell = (4.0 * max_gap).max(1.0);
    let key = |p: &Point| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64);
    let mut cells: std::collections::HashMap<(i64, i64), Vec<u32>> =
        std::collections::HashMap::new();
    for (k, seg) in segs.iter().enumerate() {
        if seg.outward.is_some() {
            continue;
        }
        let (a, b) = (seg.segment.a, seg.segment.b);
        let steps = ((b - a).norm() / (0.5 * cell)).ceil().max(1.0) as usize;
        let mut last = None;
        for i in 0..=steps {
            let c = key(&(a + (b - a) * (i as f64 / steps as f64)));
            if last != Some(c) {
                let list = cells.entry(c).or_default();
                if list.last() != Some(&(k as u32)) {
                    list.push(k as u32);
                }
                last = Some(c);
            }
        }
    }
    let mut screens = vec![Vec::new(); segs.len()];
    let mut seen = vec![usize::MAX; segs.len()];
    for (j, hidden) in segs.iter().enumerate() {
        if hidden.outward.is_some() {
            continue;
        }
        let (cx, cy) = key(&nalgebra::center(&hidden.segment.a, &hidden.segment.b));
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &k in cells.get(&(cx + dx, cy + dy)).into_iter().flatten() {
                    let k = k as usize;
                    if k == j || seen[k] == j {
                        continue;
                    }
                    seen[k] = j;
                    if screens_face(&segs[k], hidden, max_gap, PARALLEL_COS, TOUCH_M) {
                        screens[j].push(k as u32);
                    }
                }
            }
        }
    }
    screens
}

/// True when the thin face `screen` screens `hidden` (see
/// [`thin_face_screens`]).
fn screens_face(
    screen: &ModelSegment,
    hidden: &ModelSegment,
    max_gap: f64,
    parallel_cos: f64,
    touch: f64,
) -> bool {
    if screen.normal.dot(&hidden.normal).abs() < parallel_cos {
        return false;
    }
    let (a, b) = (screen.segment.a, screen.segment.b);
    let gap = |p: &Point| screen.normal.dot(&(p - a));
    let (ga, gb) = (gap(&hidden.segment.a), gap(&hidden.segment.b));
    let g = 0.5 * (ga + gb);
    if (ga - gb).abs() > touch || !(touch..=max_gap).contains(&g.abs()) {
        return false;
    }
    // Along the screen, from a (0) to b (its length).
    let dir = b - a;
    let len = dir.norm();
    let along = |p: &Point| (p - a).dot(&dir) / len;
    let (u, v) = (along(&hidden.segment.a), along(&hidden.segment.b));
    let slack = g.abs() + touch;
    u.min(v) >= -slack && u.max(v) <= len + slack
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::icp::{PointToLineParams, register_points_to_lines};
    use crate::sequence::Project;
    use rand::{Rng, SeedableRng};

    fn same_segments(a: &WallModel, b: &WallModel) {
        let (sa, sb) = (a.grid().segments(), b.grid().segments());
        assert_eq!(sa.len(), sb.len());
        for (x, y) in sa.iter().zip(sb) {
            assert_eq!((x.segment.a, x.segment.b), (y.segment.a, y.segment.b));
            assert_eq!(
                (x.normal, x.owner, x.outward, x.outline),
                (y.normal, y.owner, y.outward, y.outline)
            );
        }
        assert_eq!(a.owners, b.owners);
        assert_eq!(a.grid().outlines(), b.grid().outlines());
        assert_eq!(a.grid().gate(), b.grid().gate());
    }

    fn structure(
        id: &str,
        geometry: crate::plan::Geometry,
    ) -> (String, crate::plan::Source, crate::plan::Geometry) {
        let source = crate::plan::Source {
            layer: "W".into(),
            handle: id.into(),
        };
        (id.into(), source, geometry)
    }

    fn polyline(pts: &[(f64, f64)], closed: bool) -> crate::plan::Geometry {
        crate::plan::Geometry::Polyline {
            points: pts.iter().map(|&(x, y)| Point::new(x, y)).collect(),
            closed,
        }
    }

    /// A drawn scene with every kind of face: a thin open wall, two solid
    /// walls drawn as abutting rectangles (their shared face hidden), a
    /// room seen from inside, a round wall, a wall crossing another, and a
    /// fixed column and slab.
    fn every_kind() -> Scene {
        let circle = |x: f64, y: f64, r: f64| crate::plan::Geometry::Circle {
            center: Point::new(x, y),
            radius: r,
        };
        let walls = [
            structure(
                "thin",
                polyline(&[(-3.0, -2.0), (2.0, -2.0), (2.5, -1.0)], false),
            ),
            structure(
                "a",
                polyline(&[(0.0, 0.0), (2.0, 0.0), (2.0, 0.2), (0.0, 0.2)], true),
            ),
            structure(
                "b",
                polyline(&[(2.0, 0.0), (4.0, 0.0), (4.0, 0.2), (2.0, 0.2)], true),
            ),
            structure(
                "room",
                polyline(&[(-6.0, -5.0), (6.0, -5.0), (6.0, 5.0), (-6.0, 5.0)], true),
            ),
            structure("round", circle(-2.0, 2.0, 0.6)),
            structure(
                "cross",
                polyline(&[(1.0, -1.0), (1.0, 3.0), (1.1, 3.0), (1.1, -1.0)], true),
            ),
            structure("far", polyline(&[(-5.5, 4.0), (-4.0, 4.0)], false)),
        ];
        let fixed = [
            structure("column", circle(3.0, 3.0, 0.25)),
            structure(
                "slab",
                polyline(&[(-1.0, 3.5), (0.5, 3.5), (0.5, 3.8), (-1.0, 3.8)], true),
            ),
        ];
        Scene {
            task_index: walls.len(),
            fixed: (fixed.into_iter())
                .map(|(id, source, geometry)| crate::plan::Fixed {
                    id,
                    source,
                    geometry,
                })
                .collect(),
            reflectors: Vec::new(),
            walls: (walls.into_iter())
                .map(|(id, source, geometry)| crate::plan::Wall {
                    id,
                    source,
                    geometry,
                })
                .collect(),
        }
    }

    /// On a drawn scene of every kind of face, the model assembled from the
    /// cells of the whole scene is the model `within` builds: for the whole
    /// scene and for parts of it (a wall left out, a wall excluded, a wall
    /// drawn elsewhere than the cells hold it, a region filter, with and
    /// without the fixed structures), the same faces, the same nearest face
    /// (index and distance to the bit) with and without the front-face
    /// filter of a pose, the same screens, and the same registration.
    #[test]
    fn cached_cells_answer_as_within_on_every_kind_of_face() {
        let full = every_kind();
        let cells = ModelCells::new(&full, 0.3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut region = crate::geom::Aabb::empty();
        region.extend(&Point::new(-2.5, -2.5));
        region.extend(&Point::new(1.5, 1.5));
        let mut moved = full.clone();
        if let crate::plan::Geometry::Polyline { points, .. } = &mut moved.walls[1].geometry {
            points[1].x += 0.03;
        }
        // The cells are held for the drawn walls, not for one drawn elsewhere
        // (that model computes its own).
        for (w, m) in full.walls.iter().zip(&moved.walls) {
            let owner = ModelOwner::Wall(0, w.id.clone());
            assert!(cells.of(&owner, &w.geometry, 0.3).is_some());
            assert!(cells.of(&owner, &w.geometry, 0.25).is_none());
            assert_eq!(cells.of(&owner, &m.geometry, 0.3).is_some(), w.id != "a");
        }
        let mut partial = full.clone();
        partial.walls.retain(|w| w.id != "b" && w.id != "far");
        let cases: [(&Scene, bool, Vec<String>, Option<&crate::geom::Aabb>); 6] = [
            (&full, true, vec![], None),
            (&full, false, vec!["room".into()], None),
            (&full, true, vec!["cross".into()], Some(&region)),
            (&moved, true, vec![], None),
            (&partial, false, vec![], Some(&region)),
            (&partial, true, vec!["round".into(), "thin".into()], None),
        ];
        for (case, (scene, fixed, exclude, region)) in cases.iter().enumerate() {
            let fresh = WallModel::within(scene, *fixed, exclude, 0.3, *region);
            let cached = WallModel::within_cached(scene, *fixed, exclude, 0.3, *region, &cells);
            same_segments(&fresh, &cached);
            assert!(fresh.grid().segments().len() > 8, "case {case}");
            let mut answered = 0;
            for _ in 0..20 {
                let sensor = Point::new(rng.random_range(-5.5..5.5), rng.random_range(-4.5..4.5));
                let enclosing = fresh.grid().enclosing(&sensor);
                assert_eq!(enclosing, cached.grid().enclosing(&sensor));
                for _ in 0..300 {
                    let p = Point::new(rng.random_range(-7.0..7.0), rng.random_range(-6.0..6.0));
                    let bits = |x: Option<(usize, f64)>| x.map(|x| (x.0, x.1.to_bits()));
                    let a = fresh.grid().nearest(&p);
                    assert_eq!(
                        bits(a),
                        bits(cached.grid().nearest(&p)),
                        "case {case} at {p}"
                    );
                    answered += usize::from(a.is_some());
                    let facing = |s: &ModelSegment| {
                        (s.front(&enclosing)).is_none_or(|n| n.dot(&(sensor - s.segment.a)) > 0.0)
                    };
                    let a = fresh.grid().nearest_where(&p, facing);
                    let b = cached.grid().nearest_where(&p, facing);
                    assert_eq!(bits(a), bits(b), "case {case} at {p}");
                    if let Some((k, _)) = a {
                        assert_eq!(
                            fresh.grid().screened(k, &sensor, &p),
                            cached.grid().screened(k, &sensor, &p)
                        );
                    }
                }
            }
            // Not a test of empty space: many points fall within the gate.
            assert!(answered > 300, "case {case}: {answered}");
            let pts: Vec<Point> = (fresh.grid().segments().iter())
                .flat_map(|s| {
                    (0..5)
                        .map(move |i| s.segment.a + (s.segment.b - s.segment.a) * (i as f64 / 5.0))
                })
                .collect();
            let prior = crate::geom::pose(0.04, -0.02, 0.01);
            registers_alike(&fresh, &cached, &pts, &prior);
        }
    }

    /// Registering `pts` from `prior` on both models gives the same answer,
    /// to the bit.
    fn registers_alike(fresh: &WallModel, cached: &WallModel, pts: &[Point], prior: &Pose) {
        let params = PointToLineParams::default();
        let a = register_points_to_lines(pts, fresh.grid(), prior, &params);
        let b = register_points_to_lines(pts, cached.grid(), prior, &params);
        match (a, b) {
            (Ok(a), Ok(b)) => {
                assert_eq!(a.pose, b.pose);
                assert_eq!(a.covariance, b.covariance);
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            (a, b) => panic!("{a:?} against {b:?}"),
        }
    }

    /// A model assembled from a sequence's cells is the model built afresh:
    /// at random build steps, with random walls left out and random regions,
    /// the same faces and owners, the same nearest face (index and distance,
    /// to the bit) for random points, with and without a filter, the same
    /// screens, and the same registration.
    #[test]
    fn cached_cells_give_the_model_built_afresh() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(61);
        for name in ["demo-floor", "seed-site", "hidden-corner"] {
            let path = format!("{}/tasks/{name}.toml", env!("CARGO_MANIFEST_DIR"));
            let project = Project::load(path).unwrap();
            let n = project.tasks.len();
            let cells = ModelCells::new(&project.scene_at(n), 0.3);
            let ext = project.plan.extents;
            let span = ext.size();
            for round in 0..40 {
                let mut scene = project.scene_at(rng.random_range(0..=n));
                scene.walls.retain(|_| rng.random_bool(0.85));
                if round % 10 == 9 && !scene.walls.is_empty() {
                    // A wall not drawn as the sequence draws it: built afresh.
                    if let crate::plan::Geometry::Polyline { points, .. } =
                        &mut scene.walls[0].geometry
                    {
                        points[0].x += 0.01;
                    }
                }
                let exclude: Vec<String> = (scene.walls.iter())
                    .filter(|_| rng.random_bool(0.1))
                    .map(|w| w.id.clone())
                    .collect();
                let region = (round % 3 != 0).then(|| {
                    let c = Point::new(
                        ext.min.x + rng.random_range(0.0..1.0) * span.x,
                        ext.min.y + rng.random_range(0.0..1.0) * span.y,
                    );
                    let r = rng.random_range(0.5..1.0) * span.x.max(span.y);
                    let mut b = crate::geom::Aabb::empty();
                    b.extend(&Point::new(c.x - r, c.y - r));
                    b.extend(&Point::new(c.x + r, c.y + r));
                    b
                });
                let fixed = round % 2 == 0;
                let fresh = WallModel::within(&scene, fixed, &exclude, 0.3, region.as_ref());
                let cached =
                    WallModel::within_cached(&scene, fixed, &exclude, 0.3, region.as_ref(), &cells);
                same_segments(&fresh, &cached);
                let sensor = Point::new(ext.min.x + 0.5 * span.x, ext.min.y + 0.5 * span.y);
                // The grid on the lattice finds the nearest face a grid of
                // the faces' own bounds finds.
                let own =
                    SegmentGrid::from_segments(fresh.grid().segments().to_vec(), 0.3, GRID_CELL_M);
                for _ in 0..3000 {
                    let p = Point::new(
                        ext.min.x - 1.0 + rng.random_range(0.0..1.0) * (span.x + 2.0),
                        ext.min.y - 1.0 + rng.random_range(0.0..1.0) * (span.y + 2.0),
                    );
                    let (a, b) = (fresh.grid().nearest(&p), cached.grid().nearest(&p));
                    assert_eq!(
                        a.map(|x| (x.0, x.1.to_bits())),
                        b.map(|x| (x.0, x.1.to_bits()))
                    );
                    let c = own.nearest(&p);
                    assert_eq!(
                        a.map(|x| (x.0, x.1.to_bits())),
                        c.map(|x| (x.0, x.1.to_bits()))
                    );
                    let walls = |s: &ModelSegment| s.owner.is_multiple_of(2);
                    let (a, b) = (
                        fresh.grid().nearest_where(&p, walls),
                        cached.grid().nearest_where(&p, walls),
                    );
                    assert_eq!(
                        a.map(|x| (x.0, x.1.to_bits())),
                        b.map(|x| (x.0, x.1.to_bits()))
                    );
                    if let Some((k, _)) = a {
                        assert_eq!(
                            fresh.grid().screened(k, &sensor, &p),
                            cached.grid().screened(k, &sensor, &p)
                        );
                    }
                }
                // A registration from 5 cm and 1° off, on points of the model's faces.
                let pts: Vec<Point> = (fresh.grid().segments().iter())
                    .take(200)
                    .map(|s| nalgebra::center(&s.segment.a, &s.segment.b))
                    .collect();
                let prior = crate::geom::pose(0.05, -0.03, 0.017);
                registers_alike(&fresh, &cached, &pts, &prior);
            }
        }
    }
}
