//! Round trips of [`PlanWriter`] output through `dxf::Drawing::load_file`.

use super::*;
use approx::assert_relative_eq;
use dxf::entities::EntityType;

fn p(x: f64, y: f64) -> Point {
    Point::new(x, y)
}

fn reload(w: &PlanWriter) -> (tempfile::TempDir, Drawing) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.dxf");
    w.save(&path).unwrap();
    let d = Drawing::load_file(&path).unwrap();
    (dir, d)
}

fn by_handle<'a>(d: &'a Drawing, h: &str) -> &'a Entity {
    d.entities()
        .find(|e| format!("{:X}", e.common.handle.0) == h)
        .unwrap_or_else(|| panic!("no entity with handle {h}"))
}

#[test]
fn entities_round_trip_in_millimetres() {
    let mut w = PlanWriter::new(Units::Mm);
    w.add_layer_coloured("WALL-A", 1).add_layer("EMPTY");
    let wall = w.closed_outline(
        "WALL-A",
        &[p(0.7, 1.17), p(1.05, 1.17), p(1.05, 1.2), p(0.7, 1.2)],
    );
    let open = w.polyline("NOTES", &[p(0.0, 0.0), p(2.5, 0.0)], false);
    let line = w.line("NOTES", p(0.1, 0.2), p(0.3, 0.4));
    let circ = w.circle("COLUMNS", p(2.24, 1.97), 0.03);
    let pt = w.point("NOTES", p(0.886, 0.985));
    let (_dir, d) = reload(&w);

    assert_eq!(d.header.version, AcadVersion::R2018);
    assert_eq!(d.header.default_drawing_units, DxfUnits::Millimeters);
    assert!(d.layers().any(|l| l.name == "EMPTY"));
    let red = d.layers().find(|l| l.name == "WALL-A").unwrap();
    assert_eq!(red.color.index(), Some(1));

    let e = by_handle(&d, &wall);
    assert_eq!(e.common.layer, "WALL-A");
    let EntityType::LwPolyline(pl) = &e.specific else {
        panic!("wall is {:?}", e.specific)
    };
    assert!(pl.is_closed());
    let xy: Vec<(f64, f64)> = pl.vertices.iter().map(|v| (v.x, v.y)).collect();
    // Exact: metres are converted and rounded, so 0.886 m is 886.0 mm.
    assert_eq!(
        xy,
        vec![
            (700.0, 1170.0),
            (1050.0, 1170.0),
            (1050.0, 1200.0),
            (700.0, 1200.0)
        ]
    );

    let EntityType::LwPolyline(pl) = &by_handle(&d, &open).specific else {
        panic!()
    };
    assert!(!pl.is_closed());
    assert_eq!(pl.vertices[1].x, 2500.0);
    let EntityType::Line(l) = &by_handle(&d, &line).specific else {
        panic!()
    };
    assert_eq!(
        (l.p1.x, l.p1.y, l.p2.x, l.p2.y),
        (100.0, 200.0, 300.0, 400.0)
    );
    let EntityType::Circle(c) = &by_handle(&d, &circ).specific else {
        panic!()
    };
    assert_eq!((c.center.x, c.center.y, c.radius), (2240.0, 1970.0, 30.0));
    let EntityType::ModelPoint(m) = &by_handle(&d, &pt).specific else {
        panic!()
    };
    assert_eq!((m.location.x, m.location.y), (886.0, 985.0));
}

#[test]
fn insert_keeps_rotation_scale_and_attributes() {
    let mut w = PlanWriter::new(Units::M);
    w.define_block(
        "REFLECTOR",
        &[WriteEntity::Circle {
            center: p(0.0, 0.0),
            radius: 0.05,
        }],
    );
    let h = w.insert(
        "REFLECTORS",
        "REFLECTOR",
        p(1.5, -2.0),
        -0.94,
        2.0,
        &[("ID", "R7"), ("NOTE", "x")],
    );
    let (_dir, d) = reload(&w);
    assert_eq!(d.header.default_drawing_units, DxfUnits::Meters);

    let block = d.blocks().find(|b| b.name == "REFLECTOR").unwrap();
    assert_eq!(block.entities.len(), 1);
    assert_eq!(block.entities[0].common.layer, "0");
    let EntityType::Circle(c) = &block.entities[0].specific else {
        panic!()
    };
    assert_relative_eq!(c.radius, 0.05);

    let e = by_handle(&d, &h);
    assert_eq!(e.common.layer, "REFLECTORS");
    let EntityType::Insert(ins) = &e.specific else {
        panic!()
    };
    assert_eq!(ins.name, "REFLECTOR");
    assert_eq!((ins.location.x, ins.location.y), (1.5, -2.0));
    assert_relative_eq!(ins.rotation.to_radians(), -0.94, epsilon = 1e-6);
    assert_eq!((ins.x_scale_factor, ins.y_scale_factor), (2.0, 2.0));
    let atts: Vec<(String, String)> = ins
        .attributes()
        .map(|a| (a.attribute_tag.clone(), a.value.clone()))
        .collect();
    assert_eq!(
        atts,
        vec![("ID".into(), "R7".into()), ("NOTE".into(), "x".into())]
    );
    // dxf 0.6.2's own output would leak ATTRIB/MTEXT/SEQEND into modelspace here.
    assert_eq!(d.entities().count(), 1, "only the INSERT is in modelspace");
}

#[test]
fn redefining_a_block_replaces_it() {
    let mut w = PlanWriter::new(Units::Mm);
    w.define_block("B", &[WriteEntity::Point(p(0.0, 0.0))]);
    w.define_block(
        "B",
        &[
            WriteEntity::Point(p(0.0, 0.0)),
            WriteEntity::Point(p(1.0, 0.0)),
        ],
    );
    let blocks: Vec<_> = w.drawing().blocks().filter(|b| b.name == "B").collect();
    assert_eq!(blocks.len(), 1);
    assert_eq!(blocks[0].entities.len(), 2);
}

#[test]
fn insert_of_undefined_block_is_a_write_error() {
    let mut w = PlanWriter::new(Units::Mm);
    let h = w.insert("STATIONS", "NOPE", p(0.0, 0.0), 0.0, 1.0, &[]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.dxf");
    let err = w.save(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.dxf") && err.contains("`NOPE`") && err.contains(&h),
        "{err}"
    );
    assert!(!path.exists(), "nothing is written on error");
}

#[test]
fn unwritable_path_is_a_write_error() {
    let w = PlanWriter::new(Units::Mm);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no-such-dir").join("x.dxf");
    assert!(matches!(w.save(&path), Err(PlanError::Write { .. })));
}

#[test]
fn same_input_gives_identical_bytes() {
    let build = || {
        let mut w = PlanWriter::new(Units::Mm);
        w.closed_outline("WALL-A", &[p(0.0, 0.0), p(1.0, 0.0), p(1.0, 0.2)]);
        w.define_block("S", &[WriteEntity::Point(p(0.0, 0.0))]);
        w.insert("STATIONS", "S", p(1.0, 1.0), 1.0, 1.0, &[("ID", "a")]);
        w
    };
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.dxf"), dir.path().join("b.dxf"));
    build().save(&a).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1100));
    build().save(&b).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn continuing_an_r12_drawing_raises_it_to_r2018() {
    let mut old = Drawing::new();
    old.header.version = AcadVersion::R12;
    let _ = old.add_entity(Entity::new(EntityType::Line(Line::new(
        dxf::Point::new(0.0, 0.0, 0.0),
        dxf::Point::new(5.0, 0.0, 0.0),
    ))));
    let mut w = PlanWriter::from_drawing(old, Units::Cm);
    let h = w.circle("REFLECTORS", p(1.0, 2.0), 0.05);
    let (_dir, d) = reload(&w);
    assert_eq!(d.header.version, AcadVersion::R2018);
    assert_eq!(d.header.default_drawing_units, DxfUnits::Centimeters);
    assert_eq!(d.entities().count(), 2);
    let EntityType::Circle(c) = &by_handle(&d, &h).specific else {
        panic!()
    };
    assert_eq!((c.center.x, c.center.y, c.radius), (100.0, 200.0, 5.0));
}
