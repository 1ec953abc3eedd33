//! Site clutter for the simulator: what a real construction site has around
//! and inside the building that is not in the drawing's walls — a hoarding
//! around the site, pallets of blocks, material stacks, mortar tubs, site
//! containers and a parked machine.
//!
//! The shipped sites hold nothing but walls, reflectors and fixed structures,
//! so 80–98 % of a simulated scan's returns are building points and the
//! paper's Gb subset (§3.2.1) saves little. The paper's own scene had much
//! non-building structure; [`site_clutter`] builds such a scene, seeded and
//! deterministic, for [`SimFaults::obstacles`](super::SimFaults): the clutter
//! is static, so it stands in every station's scan and the scan-to-scan
//! methods see it in both scans of a pair. The localizer never sees it in the
//! drawing.
//!
//! Placement keeps the experiment about matching, not about a changed site:
//! no item overlaps (or stands within `wall_clearance_m` of) any wall of the
//! drawing — also those built later — or a fixed structure or reflector; none
//! stands within `station_clearance_m` of a task's planned position; and none
//! crosses the line of sight from a task's planned position to a reflector that
//! the prediction sees (or nearly sees) there, so every task keeps its working
//! condition. Items may hide parts of walls from some stations, as on a real site.
//!
//! # Units
//! Metres and radians, drawing frame.

use super::SimFaults;
use crate::geom::{Aabb, Point, Segment, Vec2};
use crate::plan::{Fixed, Geometry, Source};
use crate::sequence::{Project, Scene};
use crate::visibility::{ReflectorState, SceneCaster, predict};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// What kind of thing a clutter item is; it fixes the footprint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ClutterKind {
    /// The site hoarding around the site bounds (one closed outline).
    Fence,
    /// A pallet of blocks, 1.2 × 0.8 m.
    Pallet,
    /// A stack of timber, formwork or rebar: 2–4 m × 0.6–1.0 m.
    MaterialStack,
    /// A round mortar tub or water tank, 0.9 m across (a 12-gon).
    Tub,
    /// A 20 ft site container, 6.06 × 2.44 m.
    Container,
    /// A parked telehandler or mini excavator, 4.5 × 2.2 m with chamfered corners.
    Machine,
}

impl ClutterKind {
    /// The name in reports.
    pub fn name(self) -> &'static str {
        match self {
            ClutterKind::Fence => "fence",
            ClutterKind::Pallet => "pallet",
            ClutterKind::MaterialStack => "material_stack",
            ClutterKind::Tub => "tub",
            ClutterKind::Container => "container",
            ClutterKind::Machine => "machine",
        }
    }

    /// An item kind drawn with site-like frequencies: many pallets and
    /// stacks, some tubs, few containers and machines.
    fn draw(rng: &mut ChaCha8Rng) -> ClutterKind {
        match rng.random_range(0..20) {
            0..8 => ClutterKind::Pallet,
            8..13 => ClutterKind::MaterialStack,
            13..16 => ClutterKind::Tub,
            16..18 => ClutterKind::Container,
            _ => ClutterKind::Machine,
        }
    }

    /// The footprint about the origin, counter-clockwise (convex).
    fn footprint(self, rng: &mut ChaCha8Rng) -> Vec<Point> {
        let rect = |l: f64, w: f64| {
            let (a, b) = (l / 2.0, w / 2.0);
            vec![
                Point::new(-a, -b),
                Point::new(a, -b),
                Point::new(a, b),
                Point::new(-a, b),
            ]
        };
        match self {
            ClutterKind::Fence => Vec::new(),
            ClutterKind::Pallet => rect(1.2, 0.8),
            ClutterKind::MaterialStack => {
                let l = rng.random_range(2.0..4.0);
                let w = rng.random_range(0.6..1.0);
                rect(l, w)
            }
            ClutterKind::Tub => (0..12)
                .map(|i| {
                    let a = i as f64 * std::f64::consts::TAU / 12.0;
                    Point::new(0.45 * a.cos(), 0.45 * a.sin())
                })
                .collect(),
            ClutterKind::Container => rect(6.06, 2.44),
            ClutterKind::Machine => {
                let (a, b, c) = (2.25, 1.1, 0.4);
                vec![
                    Point::new(-a + c, -b),
                    Point::new(a - c, -b),
                    Point::new(a, -b + c),
                    Point::new(a, b - c),
                    Point::new(a - c, b),
                    Point::new(-a + c, b),
                    Point::new(-a, b - c),
                    Point::new(-a, -b + c),
                ]
            }
        }
    }
}

/// One clutter item: a closed outline in the drawing frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClutterItem {
    /// What it is.
    pub kind: ClutterKind,
    /// Its closed outline (the last vertex joins the first), metres.
    pub outline: Vec<Point>,
}

/// How to clutter a site. [`ClutterParams::new`] gives the defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct ClutterParams {
    /// Items to place (besides the fence). Fewer are placed when the free
    /// space runs out: [`SiteClutter::items`] says how many.
    pub items: usize,
    /// Put a hoarding around the site.
    pub fence: bool,
    /// The hoarding stands this far outside the bounding box of the drawing's
    /// walls, fixed structures, reflectors and task poses, metres.
    pub fence_margin_m: f64,
    /// Least gap between an item and any wall of the drawing (also one built
    /// later: masons need room to work), metres.
    pub wall_clearance_m: f64,
    /// Least gap between an item and a fixed structure, a reflector, the
    /// hoarding or another item, metres.
    pub clearance_m: f64,
    /// Least distance from an item to any task's planned position, metres.
    pub station_clearance_m: f64,
    /// Least gap between an item and a protected line of sight (task to
    /// reflector), beyond the reflector's radius, metres.
    pub sight_clearance_m: f64,
    /// Random placements tried per item before it is given up.
    pub attempts_per_item: usize,
    /// Seed of the layout.
    pub seed: u64,
}

impl ClutterParams {
    /// `items` items and a hoarding 3 m outside the site, from `seed`; no
    /// fence and no items when `items` is 0.
    pub fn new(items: usize, seed: u64) -> ClutterParams {
        ClutterParams {
            items,
            fence: items > 0,
            fence_margin_m: 3.0,
            wall_clearance_m: 0.5,
            clearance_m: 0.3,
            station_clearance_m: 1.0,
            sight_clearance_m: 0.1,
            attempts_per_item: 400,
            seed,
        }
    }
}

/// A cluttered site: the hoarding and the items placed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SiteClutter {
    /// The hoarding, a closed rectangle, when asked for.
    pub fence: Option<Vec<Point>>,
    /// The items placed, in placement order.
    pub items: Vec<ClutterItem>,
    /// Items asked for (more than placed when the free space ran out).
    pub requested: usize,
    /// The layout's seed.
    pub seed: u64,
}

impl SiteClutter {
    /// Every outline, hoarding first: what [`SimFaults::obstacles`] takes.
    pub fn obstacles(&self) -> Vec<Vec<Point>> {
        self.fence
            .iter()
            .cloned()
            .chain(self.items.iter().map(|i| i.outline.clone()))
            .collect()
    }

    /// Stands the clutter in `scene` as fixed structures (layer `(site
    /// clutter)`, ids `fence`, `pallet3`, ...), as the simulator's as-built
    /// scene does with [`SimFaults::obstacles`].
    pub fn add_to_scene(&self, scene: &mut Scene) {
        let named = self.fence.iter().map(|o| ("fence".to_string(), o)).chain(
            (self.items.iter().enumerate())
                .map(|(i, it)| (format!("{}{}", it.kind.name(), i + 1), &it.outline)),
        );
        for (id, o) in named {
            scene.fixed.push(Fixed {
                id,
                source: Source {
                    layer: "(site clutter)".into(),
                    handle: String::new(),
                },
                geometry: Geometry::Polyline {
                    points: o.clone(),
                    closed: true,
                },
            });
        }
    }

    /// Simulator faults made of this clutter and nothing else.
    pub fn faults(&self) -> SimFaults {
        SimFaults {
            obstacles: self.obstacles(),
            ..Default::default()
        }
    }
}

/// Something an item must keep clear of: segments (closed outlines also as
/// regions), or a disc.
struct Keepout {
    segments: Vec<Segment>,
    /// Vertices of a closed outline: an item inside it overlaps it.
    region: Option<Vec<Point>>,
    /// A disc: centre and radius.
    disc: Option<(Point, f64)>,
    clearance: f64,
}

impl Keepout {
    fn geometry(g: &Geometry, clearance: f64) -> Keepout {
        match g {
            Geometry::Polyline { points, closed } => Keepout {
                segments: g.segments(),
                region: (*closed && points.len() > 2).then(|| points.clone()),
                disc: None,
                clearance,
            },
            Geometry::Circle { center, radius } => Keepout::disc(*center, *radius, clearance),
        }
    }

    fn disc(c: Point, r: f64, clearance: f64) -> Keepout {
        Keepout {
            segments: Vec::new(),
            region: None,
            disc: Some((c, r)),
            clearance,
        }
    }

    fn segment(s: Segment, clearance: f64) -> Keepout {
        Keepout {
            segments: vec![s],
            region: None,
            disc: None,
            clearance,
        }
    }

    /// Whether the closed convex `outline` keeps its clearance from this.
    fn clear_of(&self, outline: &[Point]) -> bool {
        if let Some((c, r)) = self.disc {
            return polygon_point_distance(outline, &c) >= r + self.clearance;
        }
        if let Some(region) = &self.region
            && (outline.iter().any(|p| inside(region, p))
                || region.iter().any(|p| inside(outline, p)))
        {
            return false;
        }
        self.segments
            .iter()
            .all(|s| polygon_segment_distance(outline, s) >= self.clearance)
    }
}

/// Crossing-number test: `p` strictly inside the closed polygon `poly`.
fn inside(poly: &[Point], p: &Point) -> bool {
    let mut c = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            c = !c;
        }
    }
    c
}

fn cross(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Whether two segments touch or cross.
fn segments_meet(s: &Segment, t: &Segment) -> bool {
    let d1 = cross(s.b - s.a, t.a - s.a);
    let d2 = cross(s.b - s.a, t.b - s.a);
    let d3 = cross(t.b - t.a, s.a - t.a);
    let d4 = cross(t.b - t.a, s.b - t.a);
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return true;
    }
    // Collinear or touching cases: an end point on the other segment.
    s.distance(&t.a) == 0.0
        || s.distance(&t.b) == 0.0
        || t.distance(&s.a) == 0.0
        || t.distance(&s.b) == 0.0
}

fn segment_distance(s: &Segment, t: &Segment) -> f64 {
    if segments_meet(s, t) {
        return 0.0;
    }
    s.distance(&t.a)
        .min(s.distance(&t.b))
        .min(t.distance(&s.a))
        .min(t.distance(&s.b))
}

fn edges(poly: &[Point]) -> impl Iterator<Item = Segment> + '_ {
    (0..poly.len()).map(|i| Segment::new(poly[i], poly[(i + 1) % poly.len()]))
}

/// Distance from a closed polygon (as a region) to a point; 0 inside.
fn polygon_point_distance(poly: &[Point], p: &Point) -> f64 {
    if inside(poly, p) {
        return 0.0;
    }
    edges(poly)
        .map(|e| e.distance(p))
        .fold(f64::INFINITY, f64::min)
}

/// Distance from a closed polygon (as a region) to a segment; 0 when they overlap.
fn polygon_segment_distance(poly: &[Point], s: &Segment) -> f64 {
    if inside(poly, &s.a) || inside(poly, &s.b) {
        return 0.0;
    }
    edges(poly)
        .map(|e| segment_distance(&e, s))
        .fold(f64::INFINITY, f64::min)
}

/// The box that the site's hoarding surrounds: walls, fixed structures,
/// reflectors and task positions of the project.
fn site_bounds(project: &Project) -> Aabb {
    let plan = &project.plan;
    let mut b = Aabb::empty();
    for g in plan
        .walls
        .iter()
        .map(|w| &w.geometry)
        .chain(plan.fixed.iter().map(|f| &f.geometry))
    {
        b.merge(&g.aabb());
    }
    for r in &plan.reflectors {
        let h = Vec2::new(r.diameter / 2.0, r.diameter / 2.0);
        b.extend(&(r.center - h));
        b.extend(&(r.center + h));
    }
    for t in &project.tasks {
        b.extend(&Point::from(t.planned.translation.vector));
    }
    b
}

/// Lays out the clutter of a site: the hoarding (when asked for) and up to
/// `params.items` items in free space (see the module doc for the rules).
/// Deterministic for `params.seed`; a project without walls, reflectors or
/// tasks gets no clutter.
pub fn site_clutter(project: &Project, params: &ClutterParams) -> SiteClutter {
    let mut out = SiteClutter {
        fence: None,
        items: Vec::new(),
        requested: params.items,
        seed: params.seed,
    };
    let bounds = site_bounds(project);
    if bounds.is_empty() || (!params.fence && params.items == 0) {
        return out;
    }
    let m = params.fence_margin_m.max(0.0);
    let (lo, hi) = (
        Point::new(bounds.min.x - m, bounds.min.y - m),
        Point::new(bounds.max.x + m, bounds.max.y + m),
    );
    let fence = vec![lo, Point::new(hi.x, lo.y), hi, Point::new(lo.x, hi.y)];
    if params.fence {
        out.fence = Some(fence.clone());
    }

    let keepouts = keepouts(project, params);
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let inner = (
        Point::new(lo.x + params.clearance_m, lo.y + params.clearance_m),
        Point::new(hi.x - params.clearance_m, hi.y - params.clearance_m),
    );
    for _ in 0..params.items {
        let kind = ClutterKind::draw(&mut rng);
        let shape = kind.footprint(&mut rng);
        if let Some(outline) = place(&mut rng, &shape, inner, &keepouts, &out.items, params) {
            out.items.push(ClutterItem { kind, outline });
        }
    }
    out
}

/// What clutter must keep clear of: walls, fixed structures, reflectors,
/// stations and the lines of sight to the reflectors each task sees.
fn keepouts(project: &Project, params: &ClutterParams) -> Vec<Keepout> {
    let plan = &project.plan;
    let mut keepouts: Vec<Keepout> = Vec::new();
    keepouts.extend(
        plan.walls
            .iter()
            .map(|w| Keepout::geometry(&w.geometry, params.wall_clearance_m)),
    );
    keepouts.extend(
        plan.fixed
            .iter()
            .map(|f| Keepout::geometry(&f.geometry, params.clearance_m)),
    );
    keepouts.extend(
        plan.reflectors
            .iter()
            .map(|r| Keepout::disc(r.center, r.diameter / 2.0, params.clearance_m)),
    );
    let positions = project
        .tasks
        .iter()
        .map(|t| Point::from(t.planned.translation.vector))
        .chain(plan.stations.iter().map(|s| s.position));
    keepouts.extend(positions.map(|p| Keepout::disc(p, 0.0, params.station_clearance_m)));
    // Lines of sight to the reflectors each task sees (or nearly sees) in the
    // drawing's scene at that task.
    for (k, task) in project.tasks.iter().enumerate() {
        let scene = project.scene_at(k);
        let caster = SceneCaster::new(&scene);
        let from = Point::from(task.planned.translation.vector);
        for r in predict(&scene, &caster, &task.planned, &project.lidar).reflectors {
            if matches!(
                r.state,
                ReflectorState::Visible | ReflectorState::Occluded { by: None }
            ) {
                let refl = &scene.reflectors[r.index];
                keepouts.push(Keepout::segment(
                    Segment::new(from, refl.center),
                    refl.diameter / 2.0 + params.sight_clearance_m,
                ));
            }
        }
    }
    keepouts
}

/// Up to `params.attempts_per_item` random placements of `shape` within
/// `inner` (corners lo, hi); the first outline clear of `keepouts` and of the
/// items placed so far, if any.
fn place(
    rng: &mut ChaCha8Rng,
    shape: &[Point],
    inner: (Point, Point),
    keepouts: &[Keepout],
    items: &[ClutterItem],
    params: &ClutterParams,
) -> Option<Vec<Point>> {
    for _ in 0..params.attempts_per_item {
        let c = Vec2::new(
            rng.random_range(inner.0.x..=inner.1.x),
            rng.random_range(inner.0.y..=inner.1.y),
        );
        let (s, co) = rng.random_range(0.0..std::f64::consts::PI).sin_cos();
        let outline: Vec<Point> = shape
            .iter()
            .map(|p| Point::new(co * p.x - s * p.y + c.x, s * p.x + co * p.y + c.y))
            .collect();
        let in_site = outline.iter().all(|p| {
            (inner.0.x..=inner.1.x).contains(&p.x) && (inner.0.y..=inner.1.y).contains(&p.y)
        });
        let clear = in_site
            && keepouts.iter().all(|k| k.clear_of(&outline))
            && items.iter().all(|o| {
                Keepout {
                    segments: edges(&o.outline).collect(),
                    region: Some(o.outline.clone()),
                    disc: None,
                    clearance: params.clearance_m,
                }
                .clear_of(&outline)
            });
        if clear {
            return Some(outline);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{Runner, ScanSource};

    fn project(name: &str) -> Project {
        Project::load(format!("{}/tasks/{name}.toml", env!("CARGO_MANIFEST_DIR"))).unwrap()
    }

    #[test]
    fn geometry_helpers_know_inside_and_distances() {
        let sq = vec![
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(1.0, 1.0),
            Point::new(0.0, 1.0),
        ];
        assert!(inside(&sq, &Point::new(0.5, 0.5)));
        assert!(!inside(&sq, &Point::new(1.5, 0.5)));
        assert_eq!(polygon_point_distance(&sq, &Point::new(0.5, 0.5)), 0.0);
        assert!((polygon_point_distance(&sq, &Point::new(3.0, 1.0)) - 2.0).abs() < 1e-12);
        // A segment crossing the square, one inside it, one 0.5 m away.
        let s =
            |a: (f64, f64), b: (f64, f64)| Segment::new(Point::new(a.0, a.1), Point::new(b.0, b.1));
        assert_eq!(
            polygon_segment_distance(&sq, &s((-1.0, 0.5), (2.0, 0.5))),
            0.0
        );
        assert_eq!(
            polygon_segment_distance(&sq, &s((0.2, 0.2), (0.8, 0.8))),
            0.0
        );
        assert!((polygon_segment_distance(&sq, &s((-0.5, -1.0), (-0.5, 2.0))) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn zero_items_is_no_clutter() {
        let p = project("seed-site");
        let c = site_clutter(&p, &ClutterParams::new(0, 1));
        assert!(c.fence.is_none() && c.items.is_empty());
        assert!(c.obstacles().is_empty());
    }

    #[test]
    fn layout_is_deterministic_for_a_seed_and_differs_between_seeds() {
        let p = project("demo-floor");
        let a = site_clutter(&p, &ClutterParams::new(30, 5));
        let b = site_clutter(&p, &ClutterParams::new(30, 5));
        let c = site_clutter(&p, &ClutterParams::new(30, 6));
        assert_eq!(a, b);
        assert_ne!(a.items, c.items);
        assert_eq!(a.obstacles().len(), a.items.len() + 1);
    }

    #[test]
    fn items_keep_clear_of_walls_stations_reflectors_and_each_other() {
        for name in ["demo-floor", "seed-site"] {
            let p = project(name);
            let params = ClutterParams::new(30, 3);
            let c = site_clutter(&p, &params);
            assert!(!c.items.is_empty(), "{name}: nothing placed");
            let fence = c.fence.as_ref().unwrap();
            let kinds: std::collections::BTreeSet<&str> =
                c.items.iter().map(|i| i.kind.name()).collect();
            eprintln!("{name}: {} of 30 placed, kinds {kinds:?}", c.items.len());
            for (i, item) in c.items.iter().enumerate() {
                let o = &item.outline;
                assert!(
                    o.iter().all(|q| inside(fence, q)),
                    "{name}: item {i} outside the fence"
                );
                for w in &p.plan.walls {
                    for s in w.geometry.segments() {
                        assert!(
                            polygon_segment_distance(o, &s) >= 0.5,
                            "{name}: item {i} at wall {}",
                            w.id
                        );
                    }
                    if let Geometry::Polyline { points, .. } = &w.geometry {
                        assert!(points.iter().all(|q| !inside(o, q)));
                    }
                }
                for t in &p.tasks {
                    let d = polygon_point_distance(o, &Point::from(t.planned.translation.vector));
                    assert!(d >= 1.0, "{name}: item {i} {d:.2} m from task {}", t.id);
                }
                for r in &p.plan.reflectors {
                    assert!(polygon_point_distance(o, &r.center) > r.diameter / 2.0);
                }
                for (j, other) in c.items.iter().enumerate().filter(|(j, _)| *j != i) {
                    let d = edges(&other.outline)
                        .map(|e| polygon_segment_distance(o, &e))
                        .fold(f64::INFINITY, f64::min);
                    assert!(d >= 0.3, "{name}: items {i} and {j} {d:.2} m apart");
                }
            }
        }
    }

    #[test]
    fn clutter_keeps_every_tasks_reflectors_in_view() {
        let p = project("demo-floor");
        let c = site_clutter(&p, &ClutterParams::new(40, 2));
        for k in 0..p.tasks.len() {
            let bare = p.scene_at(k);
            let mut cluttered = bare.clone();
            c.add_to_scene(&mut cluttered);
            let visible = |s: &Scene| {
                predict(s, &SceneCaster::new(s), &p.tasks[k].planned, &p.lidar).reflectors_visible
            };
            assert_eq!(
                visible(&bare),
                visible(&cluttered),
                "task {}",
                p.tasks[k].id
            );
        }
    }

    /// Mean fraction of returns that the prediction labels as building points,
    /// per task, over one simulated run.
    fn building_fractions(p: &Project, faults: SimFaults) -> Vec<f64> {
        let source = ScanSource::simulated(0.005, 0.2f64.to_radians()).with_faults(faults);
        let mut r = Runner::new(p, source, 11);
        (0..p.tasks.len())
            .map(|k| {
                r.step(k).unwrap();
                let prev = r.previous().unwrap();
                prev.building_points.len() as f64 / prev.all_points.len().max(1) as f64
            })
            .collect()
    }

    #[test]
    fn clutter_lowers_the_building_fraction() {
        let p = project("demo-floor");
        let c = site_clutter(&p, &ClutterParams::new(40, 2));
        let bare = building_fractions(&p, SimFaults::default());
        let clut = building_fractions(&p, c.faults());
        for (k, (b, c)) in bare.iter().zip(&clut).enumerate() {
            // Clutter adds returns that are not building points, and may hide
            // a wall in part: the fraction never grows.
            assert!(c <= b, "task {}: {c:.3} > {b:.3}", p.tasks[k].id);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        eprintln!("building fraction bare {bare:.2?}\n                cluttered {clut:.2?}");
        assert!(
            mean(&bare) - mean(&clut) > 0.15,
            "{} vs {}",
            mean(&bare),
            mean(&clut)
        );
    }
}
