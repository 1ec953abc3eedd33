//! The shipped example sites (`plans/*.dxf`, `tasks/*.toml`): reproducible,
//! committed as generated, readable with the dxf crate, consistent with their
//! task files, and showing the working conditions they are meant to show.
//!
//! The checks read the *files* (DXF via `dxf::Drawing`, tasks via `toml`), not
//! the site definitions, so they test what ships.

#[path = "../examples/sites/mod.rs"]
mod sites;

use dxf::Drawing;
use dxf::entities::EntityType;
use dxf::enums::{AcadVersion, Units as DxfUnits};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const NAMES: [&str; 2] = ["seed-site", "demo-floor"];

fn generated() -> (tempfile::TempDir, Vec<PathBuf>) {
    let dir = tempfile::tempdir().unwrap();
    let files = sites::generate(dir.path()).unwrap();
    (dir, files)
}

#[test]
fn generation_is_deterministic() {
    let (a, files_a) = generated();
    let (b, files_b) = generated();
    assert_eq!(files_a.len(), 6);
    for (fa, fb) in files_a.iter().zip(&files_b) {
        assert_eq!(fa.strip_prefix(a.path()), fb.strip_prefix(b.path()));
        assert!(
            std::fs::read(fa).unwrap() == std::fs::read(fb).unwrap(),
            "{} differs between runs",
            fa.display()
        );
    }
}

#[test]
fn committed_files_equal_fresh_ones() {
    let (dir, files) = generated();
    for f in files {
        let rel = f.strip_prefix(dir.path()).unwrap();
        let committed = Path::new(ROOT).join(rel);
        let old =
            std::fs::read(&committed).unwrap_or_else(|e| panic!("{}: {e}", committed.display()));
        assert!(
            old == std::fs::read(&f).unwrap(),
            "{} is stale: run `cargo run --example make_examples`",
            rel.display()
        );
    }
}

/// What the test needs from a drawing, read straight from the DXF.
struct Plan {
    /// Closed outlines by layer name: (handle, vertices in mm).
    outlines: Vec<(String, String, Vec<[f64; 2]>)>,
    /// Reflector id → centre (mm).
    reflectors: BTreeMap<String, [f64; 2]>,
    /// Station id → (position mm, rotation degrees).
    stations: BTreeMap<String, ([f64; 2], f64)>,
}

fn id_of(ins: &dxf::entities::Insert) -> String {
    let ids: Vec<_> = ins
        .attributes()
        .filter(|a| a.attribute_tag == "ID")
        .collect();
    assert_eq!(
        ids.len(),
        1,
        "INSERT of {} needs exactly one ID attribute",
        ins.name
    );
    ids[0].value.clone()
}

fn load(name: &str) -> (Drawing, Plan) {
    let path = Path::new(ROOT).join("plans").join(format!("{name}.dxf"));
    let d = Drawing::load_file(&path).unwrap();
    let mut plan = Plan {
        outlines: vec![],
        reflectors: BTreeMap::new(),
        stations: BTreeMap::new(),
    };
    for e in d.entities() {
        let layer = e.common.layer.clone();
        match &e.specific {
            EntityType::LwPolyline(pl) if pl.is_closed() => {
                let pts = pl.vertices.iter().map(|v| [v.x, v.y]).collect();
                plan.outlines
                    .push((layer, format!("{:X}", e.common.handle.0), pts));
            }
            EntityType::Insert(ins) if layer == "REFLECTORS" => {
                assert_eq!(ins.name, "REFLECTOR");
                plan.reflectors
                    .insert(id_of(ins), [ins.location.x, ins.location.y]);
            }
            EntityType::Insert(ins) if layer == "STATIONS" => {
                assert_eq!(ins.name, "STATION");
                plan.stations
                    .insert(id_of(ins), ([ins.location.x, ins.location.y], ins.rotation));
            }
            EntityType::Line(_) | EntityType::LwPolyline(_) => {}
            other => panic!("{name}: unexpected modelspace entity {other:?} on {layer}"),
        }
    }
    (d, plan)
}

fn is_wall(layer: &str) -> bool {
    layer.to_ascii_uppercase().contains("WALL")
}

fn is_fixed(layer: &str) -> bool {
    let l = layer.to_ascii_uppercase();
    l.contains("COLUMN") || l.contains("FIXED")
}

#[test]
fn drawings_are_r2018_in_mm_with_the_expected_content() {
    for name in NAMES {
        let (d, plan) = load(name);
        assert_eq!(d.header.version, AcadVersion::R2018, "{name}");
        assert_eq!(
            d.header.default_drawing_units,
            DxfUnits::Millimeters,
            "{name}"
        );
        let block = d
            .blocks()
            .find(|b| b.name == "REFLECTOR")
            .expect("REFLECTOR block");
        let [e] = block.entities.as_slice() else {
            panic!("{name}: REFLECTOR block is one circle")
        };
        let EntityType::Circle(c) = &e.specific else {
            panic!("{name}: REFLECTOR block is a circle")
        };
        assert_eq!(
            (c.center.x, c.center.y, e.common.layer.as_str()),
            (0.0, 0.0, "0")
        );
        let want_d = if name == "seed-site" { 60.0 } else { 100.0 };
        assert_eq!(c.radius * 2.0, want_d, "{name}: reflector diameter");
        assert!(d.blocks().any(|b| b.name == "STATION"));
        let walls = plan.outlines.iter().filter(|o| is_wall(&o.0)).count();
        if name == "seed-site" {
            assert_eq!(
                (walls, plan.reflectors.len(), plan.stations.len()),
                (6, 4, 6)
            );
            assert_eq!(plan.reflectors["R1"], [0.0, 0.0]);
            assert_eq!(plan.reflectors["R3"], [2240.0, 1970.0]);
            // Table 1 of the paper, θ in rad (-3.14 is measured, not π).
            #[allow(clippy::approx_constant)]
            for (id, x, th) in [
                ("b", 886.0, 2.41),
                ("c", 886.0, 0.84),
                ("e", 1118.0, 0.0),
                ("g", 1355.0, -0.94),
                ("i", 1355.0, -2.51),
                ("k", 1118.0, -3.14),
            ] {
                let (p, rot) = plan.stations[id];
                assert_eq!(p, [x, 985.0], "station {id}");
                approx::assert_abs_diff_eq!(rot.to_radians(), th, epsilon = 1e-6);
            }
        } else {
            assert!(walls >= 20, "demo floor has {walls} walls");
            assert!(plan.reflectors.len() >= 6 && plan.stations.len() >= 10);
            let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
            for p in plan
                .outlines
                .iter()
                .filter(|o| is_wall(&o.0))
                .flat_map(|o| &o.2)
            {
                lo = [lo[0].min(p[0]), lo[1].min(p[1])];
                hi = [hi[0].max(p[0]), hi[1].max(p[1])];
            }
            assert!(hi[0] - lo[0] >= 20000.0 && hi[1] - lo[1] >= 12000.0);
            assert!(plan.outlines.iter().any(|o| o.0 == "COLUMNS"));
            assert!(plan.outlines.iter().any(|o| o.0 == "FIXED-EXISTING"));
        }
        // Real thicknesses: every wall is a rectangle 30 mm (seed plates) or 100..240 mm thin.
        for (layer, h, pts) in plan.outlines.iter().filter(|o| is_wall(&o.0)) {
            let w = (pts[1][0] - pts[0][0])
                .abs()
                .max((pts[1][1] - pts[0][1]).abs());
            let t = (pts[2][0] - pts[1][0])
                .abs()
                .max((pts[2][1] - pts[1][1]).abs());
            let thin = w.min(t);
            let ok = if name == "seed-site" {
                thin == 30.0
            } else {
                (100.0..=240.0).contains(&thin)
            };
            assert!(
                pts.len() == 4 && ok,
                "{name}: wall {h} on {layer} is {thin} mm thick"
            );
        }
    }
}

/// The parsed task list: (station position mm, walls built as outline indices).
fn tasks(name: &str, plan: &Plan) -> Vec<([f64; 2], Vec<usize>)> {
    let path = Path::new(ROOT).join("tasks").join(format!("{name}.toml"));
    let t: toml::Table = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(
        t["plan"]["file"].as_str(),
        Some(format!("../plans/{name}.dxf").as_str())
    );
    let mut built_once = vec![0; plan.outlines.len()];
    let mut out = Vec::new();
    for task in t["task"].as_array().unwrap() {
        let at = if let Some(s) = task.get("station") {
            plan.stations[s.as_str().unwrap()].0
        } else {
            let p = &task["pose"];
            [p["x"].as_float().unwrap(), p["y"].as_float().unwrap()]
        };
        let mut built = Vec::new();
        for b in task["build"].as_array().unwrap() {
            let b = b.as_str().unwrap();
            let hits: Vec<usize> = (0..plan.outlines.len())
                .filter(|&i| {
                    is_wall(&plan.outlines[i].0)
                        && (plan.outlines[i].0 == b || plan.outlines[i].1 == b)
                })
                .collect();
            assert!(
                !hits.is_empty(),
                "{name}: build entry `{b}` names no wall layer or handle"
            );
            hits.iter().for_each(|&i| built_once[i] += 1);
            built.extend(hits);
        }
        out.push((at, built));
    }
    for (i, n) in built_once.iter().enumerate() {
        let (layer, h, _) = &plan.outlines[i];
        assert!(
            !is_wall(layer) || *n == 1,
            "{name}: wall {h} on {layer} is built {n} times"
        );
    }
    out
}

/// Orientation of c relative to a→b (>0 counter-clockwise).
fn orient(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// True when segments p–q and a–b cross at a point inside both.
fn crosses(p: [f64; 2], q: [f64; 2], a: [f64; 2], b: [f64; 2]) -> bool {
    orient(p, q, a) * orient(p, q, b) < 0.0 && orient(a, b, p) * orient(a, b, q) < 0.0
}

/// Reflector ids visible from each task: the sight line to the reflector centre
/// crosses no standing wall (walls of earlier tasks) and no fixed structure.
fn visibility(name: &str) -> Vec<Vec<String>> {
    let (_, plan) = load(name);
    let tasks = tasks(name, &plan);
    let mut standing: Vec<usize> = (0..plan.outlines.len())
        .filter(|&i| is_fixed(&plan.outlines[i].0))
        .collect();
    let mut out = Vec::new();
    for (at, built) in tasks {
        let hidden = |r: [f64; 2]| {
            standing.iter().any(|&i| {
                let pts = &plan.outlines[i].2;
                (0..pts.len()).any(|j| crosses(at, r, pts[j], pts[(j + 1) % pts.len()]))
            })
        };
        out.push(
            plan.reflectors
                .iter()
                .filter(|(_, r)| !hidden(**r))
                .map(|(id, _)| id.clone())
                .collect(),
        );
        standing.extend(built);
    }
    out
}

#[test]
fn seed_site_shows_the_papers_three_working_conditions() {
    let vis = visibility("seed-site");
    // 1: every reflector visible; 3: none; 2: some hidden behind plates.
    let condition: Vec<u8> = vis
        .iter()
        .map(|v| match v.len() {
            4 => 1,
            0 => 3,
            _ => 2,
        })
        .collect();
    assert_eq!(
        condition,
        vec![1, 2, 2, 2, 2, 3],
        "visible per task b,c,e,g,i,k: {vis:?}"
    );
    // The geometry behind it: the top plates go first, so R3/R4 vanish before R1/R2.
    assert_eq!(vis[1], ["R1", "R2", "R3"]);
    assert_eq!(vis[4], ["R1"]);
}

#[test]
fn demo_floor_stations_lose_reflectors_as_walls_go_up() {
    let vis = visibility("demo-floor");
    eprintln!("demo floor, visible reflectors per task: {vis:?}");
    // No walls yet at S1: only the existing stair core shadows a reflector (R3).
    assert!(
        vis[0].len() >= 6,
        "open site at the first task: {:?}",
        vis[0]
    );
    // From S7 on (index 6) the shell stands: outside reflectors R1..R4 are gone.
    for (k, v) in vis.iter().enumerate().skip(6) {
        assert!(
            v.iter().all(|id| ["R5", "R6", "R7"].contains(&id.as_str())),
            "task {k} sees {v:?}"
        );
    }
    let starved = vis.iter().filter(|v| v.len() <= 2).count();
    assert!(
        starved >= 3,
        "at least three tasks must rely on walls: {vis:?}"
    );
    assert!(
        vis[9].len() <= 1 && vis[10].len() <= 1,
        "room stations S10, S11: {vis:?}"
    );
}

#[test]
fn hidden_corner_hides_every_reflector_at_the_corridor_station() {
    let vis = visibility("hidden-corner");
    // T1 open site; T2 south of the corridor; T3 inside it: nothing; T4 north-west.
    assert_eq!(vis[0], ["R1", "R2", "R3", "R4"]);
    assert_eq!(vis[1], ["R1", "R2"]);
    assert!(vis[2].is_empty(), "T3 sees {:?}", vis[2]);
    assert_eq!(vis[3], ["R3", "R4"]);
    // The walls standing at T3 are the two corridor walls, both along x.
    let (_, plan) = load("hidden-corner");
    let tasks = tasks("hidden-corner", &plan);
    let standing: Vec<usize> = tasks[..2].iter().flat_map(|t| t.1.clone()).collect();
    assert_eq!(standing.len(), 2);
    for i in standing {
        let pts = &plan.outlines[i].2;
        let (w, h) = (
            pts.iter().map(|p| p[0]).fold(f64::MIN, f64::max)
                - pts.iter().map(|p| p[0]).fold(f64::MAX, f64::min),
            pts.iter().map(|p| p[1]).fold(f64::MIN, f64::max)
                - pts.iter().map(|p| p[1]).fold(f64::MAX, f64::min),
        );
        assert!(w > 20.0 * h, "wall {} is not along x", plan.outlines[i].1);
    }
}
