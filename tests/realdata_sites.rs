//! The real architects' drawings in `../shared/realdata/dxf/` that have walls,
//! each made a test site (issue 19, part 3): a task file that names the wall
//! layers and the true units and says `[layers] reflectors = []` (none of
//! these drawings has reflectors), stations in free space chosen by a seeded
//! generator, scans simulated at true poses 20 mm / 0.5° off each station, and
//! walls-only localization through the per-scan estimator checked: median and
//! p95 position error, and no confident wrong pose (status OK with the pose
//! more than 3σ of its own covariance *and* 5 mm from the truth).
//!
//! Every one of these drawings draws its walls as pairs of LINEs (the two faces
//! of a wall, or the outline of a wall piece); they import as thin faces, seen
//! from both sides, which is what the lidar sees of them.
//!
//! Without the real data the tests skip with the reason; under
//! `PLANSIGHT_STRICT=1` (CI) that is a failure.

mod common;

use plansight::check::{StationModel, Verdict};
use plansight::geom::{Point, Segment, pose};
use plansight::lidar::{SimParams, simulate_scan};
use plansight::pipeline::{ScanStatus, StationParams, estimate_scan};
use plansight::plan::{Geometry, ImportOptions, LayerRoles, SitePlan, Units};
use plansight::sequence::Project;
use plansight::visibility::SceneCaster;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// One drawing made a site.
struct Site {
    /// Under `../shared/realdata/`.
    rel: &'static str,
    /// `[plan] units`: what the drawing is really drawn in.
    units: &'static str,
    /// `[layers] walls` (each built at the first task, so every station sees all).
    walls: &'static [&'static str],
    /// `[layers] fixed`.
    fixed: &'static [&'static str],
    /// Stations kept, and scans simulated per station.
    stations: usize,
    seeds: u64,
    /// Generator seed for the stations.
    seed: u64,
    /// Bounds on the position error over stations × seeds, mm: (median, p95,
    /// worst), about twice what was measured and never looser than the issue's
    /// 1 mm median, 3 mm p95.
    bounds: (f64, f64, f64),
    /// Scans allowed a status other than OK (each must still give a pose).
    max_not_ok: usize,
}

/// Least distance from a station to any wall or fixed face, metres.
const CLEARANCE_M: f64 = 0.5;
/// Share of the beams that must return at a station: the robot stands inside
/// the building, not in the open beside it.
const MIN_RETURNS: f64 = 0.8;
/// How far the true pose is off the station.
const OFFSET_M: f64 = 0.020;
const OFFSET_DEG: f64 = 0.5;

/// Every face of the plan's walls and fixed structures as segments, and its circles.
fn faces(plan: &SitePlan) -> (Vec<Segment>, Vec<(Point, f64)>) {
    let (mut segs, mut circles) = (Vec::new(), Vec::new());
    let geoms = plan
        .walls
        .iter()
        .map(|w| &w.geometry)
        .chain(plan.fixed.iter().map(|f| &f.geometry));
    for g in geoms {
        match g {
            Geometry::Circle { center, radius } => circles.push((*center, *radius)),
            g => segs.extend(g.segments()),
        }
    }
    (segs, circles)
}

/// A bucket grid over the segments, for the clearance test on the large drawings.
struct Grid {
    min: Point,
    cell: f64,
    nx: usize,
    ny: usize,
    buckets: Vec<Vec<usize>>,
}

impl Grid {
    fn new(plan: &SitePlan, segs: &[Segment], cell: f64) -> Grid {
        let min = plan.extents.min;
        let size = plan.extents.size();
        let nx = (size.x / cell).ceil() as usize + 1;
        let ny = (size.y / cell).ceil() as usize + 1;
        let mut buckets = vec![Vec::new(); nx * ny];
        let ix =
            |v: f64, lo: f64, n: usize| (((v - lo) / cell).floor().max(0.0) as usize).min(n - 1);
        for (i, s) in segs.iter().enumerate() {
            let (x0, x1) = (s.a.x.min(s.b.x), s.a.x.max(s.b.x));
            let (y0, y1) = (s.a.y.min(s.b.y), s.a.y.max(s.b.y));
            for gx in ix(x0 - CLEARANCE_M, min.x, nx)..=ix(x1 + CLEARANCE_M, min.x, nx) {
                for gy in ix(y0 - CLEARANCE_M, min.y, ny)..=ix(y1 + CLEARANCE_M, min.y, ny) {
                    buckets[gy * nx + gx].push(i);
                }
            }
        }
        Grid {
            min,
            cell,
            nx,
            ny,
            buckets,
        }
    }

    /// Whether `p` is at least [`CLEARANCE_M`] from every segment (cells hold
    /// every segment within the clearance of them).
    fn clear(&self, p: &Point, segs: &[Segment]) -> bool {
        let gx = (((p.x - self.min.x) / self.cell).floor().max(0.0) as usize).min(self.nx - 1);
        let gy = (((p.y - self.min.y) / self.cell).floor().max(0.0) as usize).min(self.ny - 1);
        self.buckets[gy * self.nx + gx]
            .iter()
            .all(|&i| segs[i].distance(p) >= CLEARANCE_M)
    }
}

fn toml_list(items: &[String]) -> String {
    let q: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", q.join(", "))
}

/// The task file: task `build` raises every wall layer at the first pose,
/// then one task per further pose (x, y in metres, heading in degrees).
fn task_file(
    site: &Site,
    dxf: &Path,
    scale_to_m: f64,
    wall_layers: &[String],
    poses: &[(f64, f64, f64)],
) -> String {
    let own = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut t = format!(
        "# {}: walls-only test site, stations chosen by a seeded generator.\n\
         [plan]\nfile = {:?}\nunits = {:?}\n\n\
         [layers]\nwalls = {}\nreflectors = []\nstations = []\nfixed = {}\n\n\
         [lidar]\nangular_resolution_deg = 0.25\n\n",
        site.rel,
        dxf.display().to_string(),
        site.units,
        toml_list(&own(site.walls)),
        toml_list(&own(site.fixed)),
    );
    for (i, (x, y, h)) in poses.iter().enumerate() {
        let id = if i == 0 {
            "build".to_string()
        } else {
            format!("s{i}")
        };
        let build = if i == 0 {
            toml_list(wall_layers)
        } else {
            "[]".to_string()
        };
        t.push_str(&format!(
            "[[task]]\nid = \"{id}\"\npose = {{ x = {:.9}, y = {:.9}, heading_deg = {h:.6} }}\nbuild = {build}\n\n",
            x / scale_to_m,
            y / scale_to_m,
        ));
    }
    t
}

fn roles(site: &Site) -> LayerRoles {
    LayerRoles {
        walls: site.walls.iter().map(|s| s.to_string()).collect(),
        reflectors: Vec::new(),
        stations: Vec::new(),
        fixed: site.fixed.iter().map(|s| s.to_string()).collect(),
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

/// Runs one site; returns nothing, asserts everything.
fn run_site(site: &Site) {
    let Some(dxf) = common::realdata(site.rel) else {
        return;
    };
    let units: Units = site.units.parse().unwrap();
    let opts = ImportOptions {
        units_override: Some(units),
        roles: roles(site),
    };
    let plan = SitePlan::load(&dxf, &opts).unwrap();
    assert!(
        !plan.walls.is_empty(),
        "{}: no walls on {:?}",
        site.rel,
        site.walls
    );
    assert!(
        plan.extents_implausible().is_none(),
        "{}: {:?}",
        site.rel,
        plan.extents_implausible()
    );
    let mut wall_layers: Vec<String> = plan.walls.iter().map(|w| w.source.layer.clone()).collect();
    wall_layers.sort();
    wall_layers.dedup();

    // Candidate stations: uniform in the extents, clear of every face.
    let (segs, circles) = faces(&plan);
    let grid = Grid::new(&plan, &segs, 2.0);
    let mut rng = ChaCha8Rng::seed_from_u64(site.seed);
    let (lo, size) = (plan.extents.min, plan.extents.size());
    let mut candidates = Vec::new();
    for _ in 0..200_000 {
        if candidates.len() == 8 * site.stations {
            break;
        }
        let p = Point::new(
            lo.x + rng.random::<f64>() * size.x,
            lo.y + rng.random::<f64>() * size.y,
        );
        let heading: f64 = rng.random_range(0.0..360.0);
        let clear_of_circles = circles
            .iter()
            .all(|(c, r)| ((p - c).norm() - r).abs() >= CLEARANCE_M);
        if clear_of_circles && grid.clear(&p, &segs) {
            candidates.push((p.x, p.y, heading));
        }
    }
    assert!(
        candidates.len() > site.stations,
        "{}: too few clear points",
        site.rel
    );

    // Screen them: the walls alone must determine the pose (`check`'s
    // prediction OK for the tolerance) and most beams must return.
    let dir = tempfile::tempdir().unwrap();
    let screen_path = dir.path().join("screen.toml");
    std::fs::write(
        &screen_path,
        task_file(site, &dxf, plan.scale_to_m, &wall_layers, &candidates),
    )
    .unwrap();
    let screen = Project::load(&screen_path).unwrap();
    let mut chosen = vec![candidates[0]];
    for (k, candidate) in candidates.iter().enumerate().skip(1) {
        if chosen.len() > site.stations {
            break;
        }
        let m = StationModel::new(&screen, k);
        let returns = m.prediction.returns as f64 / m.prediction.beams as f64;
        if returns >= MIN_RETURNS && m.walls().verdict(&screen.tolerance) == Verdict::Ok {
            chosen.push(*candidate);
        }
    }
    assert_eq!(
        chosen.len(),
        site.stations + 1,
        "{}: too few stations the walls determine",
        site.rel
    );

    // The site's task file proper.
    let path = dir.path().join("site.toml");
    let text = task_file(site, &dxf, plan.scale_to_m, &wall_layers, &chosen);
    std::fs::write(&path, &text).unwrap();
    let project = Project::load(&path).unwrap();
    assert!(
        project
            .plan
            .warnings
            .iter()
            .any(|w| w.contains("reflectors = []")),
        "{:?}",
        project.plan.warnings
    );
    let lidar = &project.lidar;
    // Simulated on the drawing itself: walls exactly where drawn.
    let exact = plansight::verify::Tolerance {
        wall_mm: 0.0,
        ..project.tolerance.clone()
    };
    let params = StationParams::new(lidar, &exact);

    let mut errors_mm = Vec::new();
    let mut statuses = Vec::new();
    let mut confident_wrong = Vec::new();
    for k in 1..project.tasks.len() {
        let task = &project.tasks[k];
        let scene = project.scene_at(k);
        let caster = SceneCaster::new(&scene);
        for seed in 0..site.seeds {
            let mut r = ChaCha8Rng::seed_from_u64(site.seed ^ (1000 * k as u64 + seed));
            let phi: f64 = r.random_range(0.0..std::f64::consts::TAU);
            let turn = if r.random::<bool>() {
                OFFSET_DEG
            } else {
                -OFFSET_DEG
            };
            let truth = task.planned
                * pose(
                    OFFSET_M * phi.cos(),
                    OFFSET_M * phi.sin(),
                    turn.to_radians(),
                );
            let scan = simulate_scan(&caster, &truth, lidar, &SimParams::default(), seed).scan;
            let fix = estimate_scan(&scene, &[], &scan, &task.planned, lidar, &params);
            statuses.push((task.id.clone(), seed, fix.status, fix.concerns.clone()));
            let Some(est) = fix.estimate else { continue };
            let e = est.pose.translation.vector - truth.translation.vector;
            let err = e.norm();
            errors_mm.push(err * 1e3);
            let cov = est.covariance.fixed_view::<2, 2>(0, 0).into_owned();
            let d2 = cov
                .try_inverse()
                .map_or(f64::INFINITY, |inv| (e.transpose() * inv * e)[(0, 0)]);
            if fix.status == ScanStatus::Ok && d2 > 9.0 && err > 0.005 {
                confident_wrong.push((task.id.clone(), seed, err * 1e3, d2.sqrt()));
            }
        }
    }
    let n = statuses.len();
    let ok = statuses.iter().filter(|s| s.2 == ScanStatus::Ok).count();
    let mut sorted = errors_mm.clone();
    sorted.sort_by(f64::total_cmp);
    let (median, p95, worst) = (
        percentile(&sorted, 0.5),
        percentile(&sorted, 0.95),
        *sorted.last().unwrap(),
    );
    eprintln!(
        "{}: {} walls, {} stations × {} seeds: {ok}/{n} OK, {} poses; position error median {median:.3} mm, p95 {p95:.3} mm, worst {worst:.3} mm",
        site.rel,
        project.plan.walls.len(),
        site.stations,
        site.seeds,
        errors_mm.len()
    );
    for w in &project.plan.warnings {
        eprintln!("  import: {w}");
    }
    let not_ok: Vec<_> = statuses.iter().filter(|s| s.2 != ScanStatus::Ok).collect();
    for (id, seed, st, c) in &not_ok {
        let t = project.tasks.iter().find(|t| &t.id == id).unwrap();
        eprintln!(
            "  {id} at ({:.3}, {:.3}) m, seed {seed}: {st:?} {c:?}",
            t.planned.translation.x, t.planned.translation.y
        );
    }
    assert!(
        confident_wrong.is_empty(),
        "{}: confident wrong poses (task, seed, mm, σ): {confident_wrong:?}",
        site.rel
    );
    assert_eq!(errors_mm.len(), n, "{}: scans without a pose", site.rel);
    assert!(
        not_ok.len() <= site.max_not_ok,
        "{}: {} scans not OK, {} allowed",
        site.rel,
        not_ok.len(),
        site.max_not_ok
    );
    let (b_median, b_p95, b_worst) = site.bounds;
    assert!(
        median <= b_median,
        "{}: median {median:.3} mm > {b_median} mm",
        site.rel
    );
    assert!(p95 <= b_p95, "{}: p95 {p95:.3} mm > {b_p95} mm", site.rel);
    assert!(
        worst <= b_worst,
        "{}: worst {worst:.3} mm > {b_worst} mm",
        site.rel
    );
}

/// Barcelona Pavilion (QCAD, metres, true): `Walls` 60 LINEs as walls, the
/// cruciform steel columns on `Columns` (96 LINEs) as fixed. Left out: glass
/// (`Crystal`), doors, furniture, flooring, `Cancel`, `Projection`.
#[test]
fn barcelona_pavilion() {
    run_site(&Site {
        rel: "dxf/barcelona_pavilion_plan_AC1027.dxf",
        units: "m",
        walls: &["Walls"],
        fixed: &["Columns"],
        stations: 6,
        seeds: 3,
        seed: 19_01,
        // Measured: median 0.274 mm, p95 0.650 mm, worst 0.973 mm; 18/18 OK.
        bounds: (0.6, 1.3, 1.9),
        max_not_ok: 0,
    });
}

/// US house plan, `$INSUNITS` mm but drawn in inches: the bound-xref layer
/// `xref-Bishop-Overland-08$0$A-WALL` matched by its last part `A-WALL` (170
/// LINEs, 7 LWPOLYLINEs of which 6 closed; 2 zero-length LINEs skipped).
/// Left out: `S-STEM-WALL` and `S-FOOTER` (the foundation, below the floor),
/// openings, headers, casework, dimensions and notes (13 HATCHes on `A-DIMS-1`,
/// which the reader drops).
#[test]
fn bjnortier_house_with_xref_wall_layers() {
    run_site(&Site {
        rel: "dxf/bjnortier_floorplan_AC1018.dxf",
        units: "in",
        walls: &["A-WALL"],
        fixed: &[],
        stations: 6,
        seeds: 3,
        seed: 19_02,
        // Measured: median 0.283 mm, p95 0.701 mm, worst 0.778 mm; 18/18 OK.
        bounds: (0.6, 1.4, 1.6),
        max_not_ok: 0,
    });
}

/// Rawseeds Bicocca building map, `$INSUNITS` mm but drawn in metres: layer `M`
/// (8887 LINEs and 29 two-vertex POLYLINEs), every one a thin face. Left out:
/// `valid_area` (the mapped area's outline).
#[test]
fn bicocca_university_building() {
    run_site(&Site {
        rel: "dxf/cslibs_rawseeds_bicocca_AC1027.dxf",
        units: "m",
        walls: &["M"],
        fixed: &[],
        stations: 6,
        seeds: 3,
        seed: 19_03,
        // Measured: median 0.430 mm, p95 0.764 mm, worst 0.897 mm; 18/18 OK.
        bounds: (0.9, 1.5, 1.8),
        max_not_ok: 0,
    });
}

/// Tübingen "Sand" building, unitless (metres): `walls` (731 LINEs, 81 ARCs;
/// 3 zero-length LINEs skipped). Left out: doors, windows (56 INSERTs),
/// stairs, objects, `valid_area`.
#[test]
fn tuebingen_sand_building() {
    run_site(&Site {
        rel: "dxf/cslibs_sand_building_AC1027.dxf",
        units: "m",
        walls: &["walls"],
        fixed: &[],
        stations: 6,
        seeds: 3,
        seed: 19_04,
        // Measured: median 0.258 mm, p95 0.637 mm, worst 0.778 mm; 18/18 OK.
        bounds: (0.5, 1.3, 1.6),
        max_not_ok: 0,
    });
}

/// Ceco.NET architecture plan, metres: `wall high` and `wall low` (191
/// LINEs, 2 ARCs). Left out: doors and windows, topography, projection,
/// texture and plants (INSERTs), 4 HATCHes on `Ceco.NET 53` (dropped by the reader).
#[test]
fn ceco_architecture_plan() {
    run_site(&Site {
        rel: "dxf/bjnortier_ceco_architecture_AC1015.dxf",
        units: "m",
        walls: &["wall high", "wall low"],
        fixed: &[],
        stations: 6,
        seeds: 3,
        seed: 19_05,
        // Measured: median 0.271 mm, p95 0.561 mm, worst 0.747 mm; 18/18 OK.
        bounds: (0.55, 1.1, 1.5),
        max_not_ok: 0,
    });
}

/// `inspect` (the import's warnings) flags extents absurd for the units: the
/// house plan drawn in inches but labelled mm comes out under 1 m across.
#[test]
fn absurd_extents_for_the_units_are_warned() {
    let Some(dxf) = common::realdata("dxf/bjnortier_floorplan_AC1018.dxf") else {
        return;
    };
    let as_read = plansight::plan::inspect(&dxf, &ImportOptions::default()).unwrap();
    let w = as_read
        .warnings
        .iter()
        .find(|w| w.contains("too small for a site"))
        .unwrap_or_else(|| panic!("{:?}", as_read.warnings));
    assert!(
        w.contains("read as mm") && w.contains("[plan] units") && w.contains("--units"),
        "{w}"
    );
    let opts = ImportOptions {
        units_override: Some(Units::In),
        ..ImportOptions::default()
    };
    let inches = plansight::plan::inspect(&dxf, &opts).unwrap();
    assert!(
        !inches.warnings.iter().any(|w| w.contains("for a site")),
        "{:?}",
        inches.warnings
    );
    // The Bicocca building: $INSUNITS mm, drawn in metres.
    let Some(bicocca) = common::realdata("dxf/cslibs_rawseeds_bicocca_AC1027.dxf") else {
        return;
    };
    let r = plansight::plan::inspect(&bicocca, &ImportOptions::default()).unwrap();
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("too small for a site")),
        "{:?}",
        r.warnings
    );
}

/// A drawing without reflectors loads with a warning naming the patterns
/// (perhaps a typo); `[layers] reflectors = []` says the site has none.
#[test]
fn no_reflectors_is_a_warning_and_an_empty_list_says_so() {
    let Some(dxf) = common::realdata("dxf/barcelona_pavilion_plan_AC1027.dxf") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.toml");
    let text = format!(
        "[plan]\nfile = {:?}\n\n[layers]\nwalls = [\"Walls\"]\n\n[[task]]\nid = \"a\"\npose = {{ x = 10.0, y = 10.0, heading_deg = 0.0 }}\nbuild = [\"Walls\"]\n",
        dxf.display().to_string()
    );
    std::fs::write(&path, &text).unwrap();
    let p = Project::load(&path).unwrap();
    let w = (p.plan.warnings.iter()).find(|w| w.contains("no reflectors (no CIRCLE"));
    assert!(
        w.is_some_and(|w| w.contains("reflectors = []")),
        "{:?}",
        p.plan.warnings
    );
    let text = text.replace(
        "walls = [\"Walls\"]",
        "walls = [\"Walls\"]\nreflectors = []",
    );
    std::fs::write(&path, &text).unwrap();
    let p = Project::load(&path).unwrap();
    assert!(p.plan.reflectors.is_empty());
    assert!(
        !p.plan
            .warnings
            .iter()
            .any(|w| w.contains("no reflectors (no CIRCLE"))
    );
}
