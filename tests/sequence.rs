//! Task file → Project: the shipped shape, the scene at task k, and every validation error.

use dxf::entities::{Attribute, Circle, Entity, EntityType, Insert, LwPolyline, ModelPoint};
use dxf::enums::{AcadVersion, Units as DxfUnits};
use dxf::{Block, Drawing, LwPolylineVertex, Point as DxfPoint};
use plansight::sequence::{Project, SequenceErrorKind as K};
use std::path::{Path, PathBuf};

/// A small site in millimetres: three walls (two on layer WALL-A, one on WALL-B),
/// three reflectors, an INSERT station `S1` (heading 90°) and a POINT station.
fn fixture_drawing(reflectors: bool) -> Drawing {
    let mut d = Drawing::new();
    d.header.version = AcadVersion::R2018;
    d.header.default_drawing_units = DxfUnits::Millimeters;
    let add = |d: &mut Drawing, layer: &str, t: EntityType| {
        let mut e = Entity::new(t);
        e.common.layer = layer.to_string();
        d.add_entity(e);
    };
    let rect = |x0: f64, y0: f64, x1: f64, y1: f64| {
        let mut p = LwPolyline::default();
        for (x, y) in [(x0, y0), (x1, y0), (x1, y1), (x0, y1)] {
            p.vertices.push(LwPolylineVertex {
                x,
                y,
                ..Default::default()
            });
        }
        p.set_is_closed(true);
        EntityType::LwPolyline(p)
    };
    add(&mut d, "WALL-A", rect(1000.0, 1000.0, 4000.0, 1200.0));
    add(&mut d, "WALL-A", rect(1000.0, 3000.0, 4000.0, 3200.0));
    add(&mut d, "WALL-B", rect(5000.0, 1000.0, 5200.0, 4000.0));
    if reflectors {
        for (x, y) in [(0.0, 0.0), (8000.0, 0.0), (4000.0, 6000.0)] {
            add(
                &mut d,
                "REFLECTORS",
                EntityType::Circle(Circle::new(DxfPoint::new(x, y, 0.0), 40.0)),
            );
        }
    }
    let mut block = Block {
        name: "STATION".into(),
        ..Default::default()
    };
    block
        .entities
        .push(Entity::new(EntityType::ModelPoint(ModelPoint::new(
            DxfPoint::origin(),
        ))));
    d.add_block(block);
    let mut ins = Insert {
        name: "STATION".into(),
        location: DxfPoint::new(2500.0, 2000.0, 0.0),
        rotation: 90.0,
        ..Default::default()
    };
    ins.add_attribute(
        &mut d,
        Attribute {
            attribute_tag: "ID".into(),
            value: "S1".into(),
            ..Default::default()
        },
    );
    add(&mut d, "STATIONS", EntityType::Insert(ins));
    add(
        &mut d,
        "STATIONS",
        EntityType::ModelPoint(ModelPoint::new(DxfPoint::new(6000.0, 2000.0, 0.0))),
    );
    d
}

/// A temp folder holding `plans/site.dxf`; returns it and the wall handles.
fn site(reflectors: bool) -> (tempfile::TempDir, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("plans")).unwrap();
    let d = fixture_drawing(reflectors);
    let handles = d
        .entities()
        .filter(|e| e.common.layer.starts_with("WALL"))
        .map(|e| format!("{:X}", e.common.handle.0))
        .collect();
    d.save_file(dir.path().join("plans/site.dxf")).unwrap();
    (dir, handles)
}

fn write_tasks(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("tasks.toml");
    std::fs::write(&p, text).unwrap();
    p
}

const HEADER: &str = "[plan]\nfile = \"plans/site.dxf\"\n\n";

#[test]
fn shipped_shape_loads_and_scene_grows_after_each_task() {
    let (dir, h) = site(true);
    let text = format!(
        "{HEADER}[lidar]\nangular_resolution_deg = 0.5\n\n[tolerance]\nposition_mm = 15.0\n\n\
         [[task]]\nid = \"a\"\nstation = \"S1\"\nbuild = [\"WALL-A\"]\n\n\
         [[task]]\nid = \"b\"\npose = {{ x = 6000.0, y = 2000.0, heading_deg = -90.0 }}\nbuild = [\"{}\"]\n\n\
         [[task]]\nid = \"c\"\nstation = \"S1\"\nheading_deg = 180.0\n",
        h[2].to_lowercase()
    );
    let p = Project::load(write_tasks(dir.path(), &text)).unwrap();
    assert_eq!(p.tasks.len(), 3);
    assert_eq!(p.lidar.angular_resolution_deg, 0.5);
    assert_eq!(p.lidar.max_range_m, 30.0, "unset keys keep their defaults");
    assert_eq!(p.tolerance.position_mm, 15.0);
    // Station S1: INSERT at (2.5, 2.0) m rotated 90°.
    let a = &p.tasks[0].planned;
    assert!((a.translation.x - 2.5).abs() < 1e-9 && (a.translation.y - 2.0).abs() < 1e-9);
    assert!((a.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    // Explicit pose in drawing units (mm) and degrees.
    let b = &p.tasks[1].planned;
    assert!((b.translation.x - 6.0).abs() < 1e-9);
    assert!((b.rotation.angle() + std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    // heading_deg overrides the station's heading.
    assert!((p.tasks[2].planned.rotation.angle().abs() - std::f64::consts::PI).abs() < 1e-9);
    // A layer builds both its walls; a handle (any case) builds one.
    assert_eq!(p.tasks[0].build.len(), 2);
    assert_eq!(p.tasks[1].build.len(), 1);
    assert_eq!(p.plan.walls[p.tasks[1].build[0]].id, h[2]);
    // The walls of task k are not standing at task k.
    assert_eq!(p.scene_at(0).walls.len(), 0);
    assert_eq!(p.scene_at(1).walls.len(), 2);
    assert_eq!(p.scene_at(2).walls.len(), 3);
    assert_eq!(p.scene_at(2).reflectors.len(), 3);
    let summary = p.summary();
    assert_eq!(summary.tasks[2].standing, 3);
    for (k, row) in summary.tasks.iter().enumerate() {
        assert_eq!(row.standing, p.standing_at(k).len(), "task {k}");
    }
    assert!(summary.render_table().contains("S1"));
}

/// Loads `text` and returns the error, its line, and its message.
fn load_err(dir: &Path, text: &str) -> (K, Option<usize>, String) {
    let e = Project::load(write_tasks(dir, text)).unwrap_err();
    let msg = e.to_string();
    (*e.kind, e.location.map(|l| l.line), msg)
}

#[test]
fn unknown_wall_is_located_and_suggests_a_close_name() {
    let (dir, _) = site(true);
    let text = format!("{HEADER}[[task]]\nid = \"a\"\nstation = \"S1\"\nbuild = [\"WALL-C\"]\n");
    let (kind, line, msg) = load_err(dir.path(), &text);
    assert!(matches!(kind, K::UnknownWall { .. }), "{msg}");
    assert_eq!(line, Some(7));
    assert!(msg.contains("tasks.toml:7:"), "{msg}");
    assert!(
        msg.contains("WALL-C") && msg.contains("did you mean"),
        "{msg}"
    );
}

#[test]
fn wall_built_twice_names_the_first_task() {
    let (dir, h) = site(true);
    let text = format!(
        "{HEADER}[[task]]\nid = \"a\"\nstation = \"S1\"\nbuild = [\"WALL-A\"]\n\n\
         [[task]]\nid = \"b\"\nstation = \"S1\"\nbuild = [\"{}\"]\n",
        h[0]
    );
    let (kind, line, msg) = load_err(dir.path(), &text);
    assert!(
        matches!(kind, K::WallBuiltTwice { ref first_task, .. } if first_task == "a"),
        "{msg}"
    );
    assert_eq!(line, Some(12));
}

#[test]
fn same_wall_twice_in_one_task_is_an_error() {
    let (dir, h) = site(true);
    let text = format!(
        "{HEADER}[[task]]\nid = \"a\"\nstation = \"S1\"\nbuild = [\"WALL-B\", \"{}\"]\n",
        h[2]
    );
    let (kind, _, msg) = load_err(dir.path(), &text);
    assert!(
        matches!(kind, K::WallBuiltTwice { ref first_task, .. } if first_task == "a"),
        "{msg}"
    );
}

#[test]
fn duplicate_task_ids_are_rejected() {
    let (dir, _) = site(true);
    let text = format!(
        "{HEADER}[[task]]\nid = \"a\"\nstation = \"S1\"\n\n[[task]]\nid = \"a\"\nstation = \"S1\"\n"
    );
    let (kind, line, msg) = load_err(dir.path(), &text);
    assert!(
        matches!(kind, K::DuplicateTask { first_line: 5, .. }),
        "{msg}"
    );
    assert_eq!(line, Some(9));
}

#[test]
fn unknown_station_suggests_a_close_one() {
    let (dir, _) = site(true);
    let text = format!("{HEADER}[[task]]\nid = \"a\"\nstation = \"s1\"\n");
    let (kind, line, msg) = load_err(dir.path(), &text);
    assert!(matches!(kind, K::UnknownStation { .. }), "{msg}");
    assert_eq!(line, Some(6));
    assert!(msg.contains("`S1`"), "{msg}");
}

#[test]
fn point_station_needs_a_heading() {
    let (dir, _) = site(true);
    let plan = Project::load(write_tasks(
        dir.path(),
        &format!("{HEADER}[[task]]\nid = \"a\"\nstation = \"S1\"\n"),
    ))
    .unwrap()
    .plan;
    let point = plan
        .stations
        .iter()
        .find(|s| s.heading.is_none())
        .expect("POINT station")
        .id
        .clone();
    let text = format!("{HEADER}[[task]]\nid = \"a\"\nstation = \"{point}\"\n");
    let (kind, _, msg) = load_err(dir.path(), &text);
    assert!(
        matches!(kind, K::BadTaskPose { .. }) && msg.contains("heading_deg"),
        "{msg}"
    );
    let ok = format!("{HEADER}[[task]]\nid = \"a\"\nstation = \"{point}\"\nheading_deg = 45.0\n");
    let p = Project::load(write_tasks(dir.path(), &ok)).unwrap();
    assert!((p.tasks[0].planned.rotation.angle() - 45f64.to_radians()).abs() < 1e-12);
}

#[test]
fn station_outside_extents_hints_at_units() {
    let (dir, _) = site(true);
    // Metres given where the drawing is in mm: 6.0 mm is inside, 60000 mm is not.
    let text = format!(
        "{HEADER}[[task]]\nid = \"a\"\npose = {{ x = 60000.0, y = 2000.0, heading_deg = 0.0 }}\n"
    );
    let (kind, _, msg) = load_err(dir.path(), &text);
    assert!(matches!(kind, K::StationOutsideExtents { .. }), "{msg}");
    assert!(msg.contains("wrong units"), "{msg}");
}

#[test]
fn missing_plan_file_names_the_path() {
    let (dir, _) = site(true);
    let text = "[plan]\nfile = \"plans/nope.dxf\"\n\n[[task]]\nid = \"a\"\nstation = \"S1\"\n";
    let (kind, line, msg) = load_err(dir.path(), text);
    assert!(matches!(kind, K::MissingPlan(_)), "{msg}");
    assert_eq!(line, Some(2));
    assert!(msg.contains("nope.dxf"), "{msg}");
}

#[test]
fn drawing_without_reflectors_loads_with_a_warning_naming_the_patterns() {
    let (dir, _) = site(false);
    let text = format!("{HEADER}[[task]]\nid = \"a\"\nstation = \"S1\"\n");
    let p = Project::load(write_tasks(dir.path(), &text)).unwrap();
    assert!(p.plan.reflectors.is_empty());
    let w = p
        .plan
        .warnings
        .iter()
        .find(|w| w.contains("no reflectors"))
        .expect("a warning");
    assert!(
        w.contains("[layers] reflectors = []") && w.contains("plansight check"),
        "{w}"
    );
}

#[test]
fn toml_syntax_error_has_line_and_column() {
    let (dir, _) = site(true);
    let text = format!("{HEADER}[[task]]\nid = \"a\nstation = \"S1\"\n");
    let (kind, line, msg) = load_err(dir.path(), &text);
    assert!(matches!(kind, K::Toml(_)), "{msg}");
    assert_eq!(line, Some(5));
}

#[test]
fn unknown_key_is_an_error_not_a_silent_default() {
    let (dir, _) = site(true);
    let text = format!(
        "{HEADER}[lidar]\nangular_resolution = 0.25\n\n[[task]]\nid = \"a\"\nstation = \"S1\"\n"
    );
    let (kind, line, msg) = load_err(dir.path(), &text);
    assert!(matches!(kind, K::Toml(_)), "{msg}");
    assert!(msg.contains("angular_resolution"), "{msg}");
    assert_eq!(line, Some(5));
}

#[test]
fn bad_lidar_value_points_at_its_key() {
    let (dir, _) = site(true);
    let text = format!(
        "{HEADER}[lidar]\nfov_deg = 90.0\nmax_range_m = -3.0\n\n[[task]]\nid = \"a\"\nstation = \"S1\"\n"
    );
    let (kind, line, msg) = load_err(dir.path(), &text);
    assert!(matches!(kind, K::BadValue(_)), "{msg}");
    assert!(msg.contains("max_range_m"), "{msg}");
    assert_eq!(line, Some(6));
}

#[test]
fn bad_units_and_missing_tasks_are_errors() {
    let (dir, _) = site(true);
    let (kind, _, msg) = load_err(
        dir.path(),
        "[plan]\nfile = \"plans/site.dxf\"\nunits = \"furlong\"\n",
    );
    assert!(
        matches!(kind, K::BadValue(_)) && msg.contains("furlong"),
        "{msg}"
    );
    let (kind, _, msg) = load_err(dir.path(), HEADER);
    assert!(matches!(kind, K::NoTasks), "{msg}");
    let (kind, _, msg) = load_err(dir.path(), &format!("{HEADER}[[task]]\nid = \"a\"\n"));
    assert!(matches!(kind, K::BadTaskPose { .. }), "{msg}");
}

#[test]
fn units_override_rescales_poses() {
    let (dir, _) = site(true);
    // Read the mm drawing as cm: everything is 10x larger, so 60000 (cm) lies outside, 600 inside.
    let text = "[plan]\nfile = \"plans/site.dxf\"\nunits = \"cm\"\n\n[[task]]\nid = \"a\"\npose = { x = 600.0, y = 200.0, heading_deg = 0.0 }\n";
    let p = Project::load(write_tasks(dir.path(), text)).unwrap();
    assert!(p.plan.units_overridden);
    assert!((p.tasks[0].planned.translation.x - 6.0).abs() < 1e-9);
    assert!(
        (p.plan.extents.max.x - 80.4).abs() < 1e-6,
        "{:?}",
        p.plan.extents
    );
}

#[test]
fn missing_task_file_is_an_io_error_naming_it() {
    let e = Project::load("/nonexistent/tasks.toml").unwrap_err();
    assert!(matches!(*e.kind, K::Io(_)));
    assert!(e.to_string().contains("/nonexistent/tasks.toml"));
}

#[test]
fn sequence_scene_predicts_every_task_as_a_scene_and_caster_built_for_it() {
    use plansight::visibility::{PredictParams, SceneCaster, SequenceScene, predict_with};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for name in ["seed-site", "demo-floor", "hidden-corner"] {
        let p = Project::load(root.join(format!("tasks/{name}.toml"))).unwrap();
        let seq = SequenceScene::new(&p);
        let params = PredictParams::default();
        for (k, t) in p.tasks.iter().enumerate() {
            let scene = p.scene_at(k);
            assert_eq!(seq.standing_count(k), scene.walls.len());
            assert_eq!(p.standing_count(k), scene.walls.len());
            let fresh = predict_with(
                &scene,
                &SceneCaster::new(&scene),
                &t.planned,
                &p.lidar,
                &params,
            );
            assert_eq!(
                seq.predict_at(k, &t.planned, &p.lidar, &params),
                fresh,
                "{name} {}",
                t.id
            );
        }
    }
}
