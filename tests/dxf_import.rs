//! Hand-made DXF drawings with known answers: units, curves, blocks, roles,
//! object coordinate systems; broken files in `fixtures/broken.rs`.

#[path = "fixtures/broken.rs"]
mod broken;
#[path = "fixtures/build.rs"]
mod build;

use approx::assert_relative_eq;
use build::*;
use plansight::geom::Point;
use plansight::plan::{ImportOptions, Units, inspect};

// ---- R12 style: no handles, no subclass markers --------------------------------

fn r12(insunits: &str) -> String {
    let ents = line("", "WALLS", (0.0, 0.0), (1000.0, 0.0))
        + &pairs(&[(0, "ARC"), (8, "WALLS"), (10, "0"), (20, "0"), (30, "0")])
        + &pairs(&[(40, "1000"), (50, "0"), (51, "90")])
        + &pairs(&[(0, "CIRCLE"), (8, "REFLECTORS"), (10, "5000"), (20, "5000")])
        + &pairs(&[(30, "0"), (40, "50")])
        + &pairs(&[
            (0, "POINT"),
            (8, "STATIONS"),
            (10, "2000"),
            (20, "3000"),
            (30, "0"),
        ])
        + &pairs(&[(0, "TEXT"), (8, "WALLS"), (10, "0"), (20, "0"), (30, "0")])
        + &pairs(&[(40, "100"), (1, "label")]);
    drawing(
        &[("$ACADVER", 1, "AC1009"), ("$INSUNITS", 70, insunits)],
        "",
        &ents,
    )
}

#[test]
fn r12_millimetres_become_metres_with_synthesized_ids() {
    let plan = load(&r12("4"));
    assert_eq!(plan.version, "R12 (AC1009)");
    assert_eq!(plan.units, Units::Mm);
    assert_relative_eq!(plan.scale_to_m, 0.001);
    assert_eq!(plan.walls.len(), 2);
    let (pts, closed) = points(&plan.walls[0].geometry);
    assert!(!closed);
    assert_point(&pts[0], 0.0, 0.0);
    assert_point(&pts[1], 1.0, 0.0);
    // Entities without handles are named by their position in modelspace.
    assert_eq!(plan.walls[0].id, "E1");
    assert_eq!(plan.walls[1].id, "E2");
    let (arc, _) = points(&plan.walls[1].geometry);
    assert_point(&arc[0], 1.0, 0.0);
    assert_point(arc.last().unwrap(), 0.0, 1.0);
    for p in arc {
        assert_relative_eq!((p - Point::origin()).norm(), 1.0, epsilon = 1e-12);
    }
    let r = &plan.reflectors[0];
    assert_eq!(r.id, "E3");
    assert_point(&r.center, 5.0, 5.0);
    assert_relative_eq!(r.diameter, 0.1, epsilon = 1e-12);
    let s = &plan.stations[0];
    assert_point(&s.position, 2.0, 3.0);
    assert_eq!(s.heading, None);
    assert_eq!(plan.entity_counts.get("TEXT"), Some(&1));
    assert_eq!(plan.entity_counts.get("LINE"), Some(&1));
    assert_point(&plan.extents.min, 0.0, 0.0);
    assert_point(&plan.extents.max, 5.05, 5.05);
    // Ids are stable across loads.
    assert_eq!(load(&r12("4")).walls[1].id, "E2");
}

#[test]
fn inches_and_override_scale() {
    let inches = load(&r12("1"));
    assert_eq!(inches.units, Units::In);
    let (pts, _) = points(&inches.walls[0].geometry);
    assert_point(&pts[1], 25.4, 0.0);

    let opts = ImportOptions {
        units_override: Some(Units::Cm),
        ..ImportOptions::default()
    };
    let cm = load_with(&r12("4"), &opts);
    assert!(cm.units_overridden);
    let (pts, _) = points(&cm.walls[0].geometry);
    assert_point(&pts[1], 10.0, 0.0);
}

#[test]
fn exotic_units_warn_and_read_as_unitless() {
    let plan = load(&r12("3")); // miles
    assert_eq!(plan.units, Units::Unitless);
    assert!(
        plan.warnings.iter().any(|w| w.contains("$INSUNITS 3")),
        "{:?}",
        plan.warnings
    );
}

#[test]
fn r12_bulged_2d_polyline_and_3d_polyline_skipped() {
    let vertex = |x: &str, y: &str, bulge: &str| {
        pairs(&[
            (0, "VERTEX"),
            (8, "WALLS"),
            (10, x),
            (20, y),
            (30, "0"),
            (42, bulge),
        ])
    };
    let poly = |flags: &str| {
        pairs(&[
            (0, "POLYLINE"),
            (8, "WALLS"),
            (66, "1"),
            (10, "0"),
            (20, "0"),
            (30, "0"),
        ]) + &pairs(&[(70, flags)])
            + &vertex("0", "0", "1")
            + &vertex("2", "0", "0")
            + &pairs(&[(0, "SEQEND"), (8, "WALLS")])
    };
    let plan = load(&drawing(
        &[("$INSUNITS", 70, "6")],
        "",
        &(poly("0") + &poly("8")),
    ));
    assert_eq!(plan.entity_counts.get("POLYLINE"), Some(&2));
    assert_eq!(plan.walls.len(), 1);
    let (pts, _) = points(&plan.walls[0].geometry);
    assert_point(&pts[0], 0.0, 0.0);
    assert_point(pts.last().unwrap(), 2.0, 0.0);
    assert!(pts.iter().all(|p| p.y <= 1e-12));
    assert!(
        plan.warnings.iter().any(|w| w.contains("3D polyline")),
        "{:?}",
        plan.warnings
    );
}

fn r2000() -> String {
    let header = [("$ACADVER", 1, "AC1015"), ("$INSUNITS", 70, "6")];
    let blocks = block(
        "DOOR",
        (1.0, 0.0),
        &(line("B1", "0", (2.0, 0.0), (1.0, 1.0)) + &line("B2", "NOTES", (1.0, 0.0), (3.0, 0.0))),
    ) + &block(
        "INNER",
        (0.0, 0.0),
        &line("C1", "0", (0.0, 0.0), (0.0, 1.0)),
    ) + &block(
        "OUTER",
        (0.0, 0.0),
        &insert("D1", "0", "INNER", (1.0, 0.0), (1.0, 1.0), 0.0),
    ) + &block(
        "ROBOT",
        (0.0, 0.0),
        &pairs(&[
            (0, "POINT"),
            (5, "F1"),
            (100, "AcDbEntity"),
            (8, "0"),
            (100, "AcDbPoint"),
            (10, "0"),
            (20, "0"),
            (30, "0"),
        ]),
    ) + &block(
        "PRISM",
        (0.0, 0.0),
        &pairs(&[
            (0, "CIRCLE"),
            (5, "F2"),
            (100, "AcDbEntity"),
            (8, "0"),
            (100, "AcDbCircle"),
            (10, "0"),
            (20, "0"),
            (30, "0"),
            (40, "0.05"),
        ]),
    );
    let mut station = insert("300", "STATIONS", "ROBOT", (4.0, 5.0), (1.0, 1.0), 30.0);
    station = station.replacen("0\nINSERT\n", "0\nINSERT\n66\n1\n", 1)
        + &attribs("STATIONS", &[("301", "ID", "S1")]);
    let mut prism = insert("310", "REFLECTOR", "PRISM", (3.0, 4.0), (2.0, 2.0), 0.0);
    prism = prism.replacen("0\nINSERT\n", "0\nINSERT\n66\n1\n", 1)
        + &attribs("REFLECTOR", &[("311", "name", "R7")]);
    let ents = lwpolyline("2F3", "A-WALL", true, &[(0.0, 0.0, 0.0), (4.0, 0.0, 0.0), (4.0, 3.0, 0.0), (0.0, 3.0, 0.0)])
        + &lwpolyline("2F4", "A-WALL", false, &[(0.0, 0.0, 1.0), (2.0, 0.0, 0.0)])
        + &insert("2A", "A-WALL", "DOOR", (10.0, 20.0), (-1.0, 1.0), 90.0)
        + &insert("2B", "A-WALL", "OUTER", (100.0, 0.0), (2.0, 2.0), 0.0)
        + &station
        + &insert("302", "STATIONS", "ROBOT", (0.0, 0.0), (-1.0, 1.0), 0.0)
        + &prism
        // OCS normal (0, 0, -1): x is mirrored.
        + &pairs(&[(0, "CIRCLE"), (5, "320"), (100, "AcDbEntity"), (8, "REFLECTOR"), (100, "AcDbCircle")])
        + &pairs(&[(10, "5"), (20, "1"), (30, "0"), (40, "0.04"), (210, "0"), (220, "0"), (230, "-1")])
        + &pairs(&[(0, "ARC"), (5, "321"), (100, "AcDbEntity"), (8, "A-WALL"), (100, "AcDbCircle")])
        + &pairs(&[(10, "0"), (20, "0"), (30, "0"), (40, "1"), (210, "0"), (220, "0"), (230, "-1")])
        + &pairs(&[(100, "AcDbArc"), (50, "0"), (51, "90")]);
    drawing(&header, &blocks, &ents)
}

#[test]
fn lwpolylines_closed_open_and_bulge_semicircle() {
    let plan = load(&r2000());
    assert_eq!(plan.version, "R2000 (AC1015)");
    let square = plan.wall("2F3").unwrap();
    let (pts, closed) = points(&square.geometry);
    assert!(closed);
    assert_eq!(pts.len(), 4);
    assert_point(&pts[2], 4.0, 3.0);
    assert_relative_eq!(square.geometry.length(), 14.0, epsilon = 1e-12);

    let (arc, closed) = points(&plan.wall("2F4").unwrap().geometry);
    assert!(!closed);
    assert_eq!(arc[0], Point::new(0.0, 0.0));
    assert_eq!(*arc.last().unwrap(), Point::new(2.0, 0.0));
    // bulge 1 from (0,0) to (2,0): half circle of radius 1 about (1,0), below the chord.
    let c = Point::new(1.0, 0.0);
    for w in arc.windows(2) {
        assert_relative_eq!((w[0] - c).norm(), 1.0, epsilon = 1e-9);
        let mid = Point::from((w[0].coords + w[1].coords) / 2.0);
        assert!(
            1.0 - (mid - c).norm() <= 0.001 + 1e-12,
            "chord error too large"
        );
        assert!(w[1].y <= 1e-12);
    }
    assert!(arc.iter().any(|p| (p.y + 1.0).abs() < 1e-3));
}

#[test]
fn insert_mirror_rotation_base_point_and_layer_zero() {
    let plan = load(&r2000());
    // Block point p ↦ R(90°)·S(-1, 1)·(p − base) + insertion.
    let (pts, _) = points(&plan.wall("2A/B1").unwrap().geometry);
    assert_point(&pts[0], 10.0, 19.0);
    assert_point(&pts[1], 9.0, 20.0);
    let w = plan.wall("2A/B1").unwrap();
    assert_eq!(w.source.layer, "A-WALL");
    // A block entity on its own layer keeps it: NOTES is no wall layer.
    assert!(plan.wall("2A/B2").is_none());
    // Nested: INNER at (1,0) in OUTER, OUTER at (100,0) scaled 2.
    let (pts, _) = points(&plan.wall("2B/D1/C1").unwrap().geometry);
    assert_point(&pts[0], 102.0, 0.0);
    assert_point(&pts[1], 102.0, 2.0);
    assert_eq!(plan.entity_counts.get("INSERT"), Some(&5));
}

#[test]
fn station_inserts_take_attribute_id_and_heading() {
    let plan = load(&r2000());
    let s1 = plan.station("S1").unwrap();
    assert_point(&s1.position, 4.0, 5.0);
    assert_relative_eq!(s1.heading.unwrap(), 30f64.to_radians(), epsilon = 1e-12);
    assert_eq!(s1.source.handle, "300");
    // Mirrored in x: the symbol's +x axis points along −x.
    let mirrored = plan.station("302").unwrap();
    assert_relative_eq!(
        mirrored.heading.unwrap().abs(),
        std::f64::consts::PI,
        epsilon = 1e-12
    );
}

#[test]
fn reflector_block_and_ocs_mirrored_circle_and_arc() {
    let plan = load(&r2000());
    let r7 = plan.reflectors.iter().find(|r| r.id == "R7").unwrap();
    assert_point(&r7.center, 3.0, 4.0);
    assert_relative_eq!(r7.diameter, 0.2, epsilon = 1e-12);
    let ocs = plan.reflectors.iter().find(|r| r.id == "320").unwrap();
    assert_point(&ocs.center, -5.0, 1.0);
    assert_relative_eq!(ocs.diameter, 0.08, epsilon = 1e-12);
    let (arc, _) = points(&plan.wall("321").unwrap().geometry);
    assert_point(&arc[0], -1.0, 0.0);
    assert_point(arc.last().unwrap(), 0.0, 1.0);
    assert!(arc.iter().all(|p| p.x <= 1e-12 && p.y >= -1e-12));
}

#[test]
fn minsert_array_expands_every_cell() {
    let blocks = block("POST", (0.0, 0.0), &line("B1", "0", (0.0, 0.0), (0.0, 1.0)));
    let ents = insert("40", "A-WALL", "POST", (0.0, 0.0), (1.0, 1.0), 0.0)
        + &pairs(&[(70, "3"), (71, "2"), (44, "5"), (45, "10")]);
    let plan = load(&drawing(&[("$INSUNITS", 70, "6")], &blocks, &ents));
    assert_eq!(plan.walls.len(), 6);
    let (pts, _) = points(&plan.wall("40@1,2/B1").unwrap().geometry);
    assert_point(&pts[0], 10.0, 10.0);
}

#[test]
fn inspect_reports_roles_layers_and_ids() {
    let f = write_temp(r2000().as_bytes());
    let rep = inspect(f.path(), &ImportOptions::default()).unwrap();
    assert_eq!(rep.roles["wall"], 5);
    assert_eq!(rep.roles["reflector"], 2);
    assert_eq!(rep.roles["station"], 2);
    assert_eq!(rep.roles["fixed"], 0);
    assert!(rep.ids.stations.contains(&"S1".to_string()));
    let json = serde_json::to_value(&rep).unwrap();
    for key in [
        "version",
        "units",
        "scale_to_m",
        "extents",
        "entities",
        "roles",
        "layers",
        "ids",
    ] {
        assert!(json.get(key).is_some(), "missing {key}");
    }
    let text = rep.render_text();
    assert!(
        text.contains("R2000 (AC1015)") && text.contains("A-WALL"),
        "{text}"
    );
}
