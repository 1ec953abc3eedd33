//! Walls and fixed structures (visible fraction, intervals), the working
//! condition, and the report.

use super::common::*;
use approx::assert_relative_eq;
use plansight::geom::{Point, pose};
use plansight::plan::{Fixed, Geometry};
use plansight::visibility::{
    PredictionReport, PredictionWriter, SceneCaster, TaskPrediction, WorkingCondition, predict,
};

#[test]
fn visible_fraction_is_the_facing_side_only() {
    // 4 m x 0.2 m wall; outline 8.4 m; bottom face (segment 0) faces y < 0.
    let s = scene(vec![rect("W", -2.0, 0.0, 2.0, 0.2)], vec![], vec![]);
    let c = SceneCaster::new(&s);
    let l = lidar(0.1);
    let front = predict(&s, &c, &pose(0.0, -3.0, 0.0), &l);
    let w = &front.walls[0];
    assert_relative_eq!(w.length, 8.4, epsilon = 1e-12);
    assert_relative_eq!(w.visible_fraction, 4.0 / 8.4, epsilon = 0.005);
    assert_eq!(w.intervals.len(), 1);
    let i = &w.intervals[0];
    assert_eq!(i.segment, 0);
    assert!(i.t0 < 0.005 && i.t1 > 0.995, "{i:?}");
    assert_relative_eq!(i.from.y, 0.0, epsilon = 1e-12);
    let back = predict(&s, &c, &pose(0.0, 3.2, 0.0), &l);
    let w = &back.walls[0];
    assert!(w.intervals.iter().all(|i| i.segment == 2));
    assert_relative_eq!(w.visible_fraction, 4.0 / 8.4, epsilon = 0.005);
    // A wall hidden behind another one: hits 0, fraction 0.
    let s2 = scene(
        vec![
            rect("near", -3.0, -1.0, 3.0, -0.8),
            rect("far", -1.0, 2.0, 1.0, 2.2),
        ],
        vec![],
        vec![],
    );
    let p = predict(&s2, &SceneCaster::new(&s2), &pose(0.0, -3.0, 0.0), &l);
    assert_eq!((p.walls[1].hits, p.walls[1].visible_fraction), (0, 0.0));
    assert!(p.walls[1].intervals.is_empty());
}

#[test]
fn round_column_visible_arc_across_the_seam_matches_tangent_geometry() {
    // Seen from +x, the visible arc of a circle spans polar angle 0 (the seam):
    // half-angle acos(r/d), so fraction acos(r/d)/π.
    let (r, d) = (0.5, 4.0);
    let column = Fixed {
        id: "C".into(),
        source: source("C"),
        geometry: Geometry::Circle {
            center: Point::new(0.0, 0.0),
            radius: r,
        },
    };
    let s = scene(vec![], vec![], vec![column]);
    // Heading 0 puts the column on beam 0: the run also wraps round the scan.
    for heading in [1.0, 0.0, 0.0004, -0.0004] {
        let p = predict(
            &s,
            &SceneCaster::new(&s),
            &pose(d, 0.0, heading),
            &lidar(0.05),
        );
        let f = &p.fixed[0];
        let exact = (r / d).acos() / std::f64::consts::PI;
        // Near a tangent point the beams thin out: the arc between the tangent and
        // the last beam is at most sqrt(2·r·L·Δφ) (L the tangent length) per end.
        let res = 0.05f64.to_radians();
        let gap =
            2.0 * (2.0 * r * (d * d - r * r).sqrt() * res).sqrt() / (std::f64::consts::TAU * r);
        assert!(
            f.visible_fraction <= exact + 1e-9 && f.visible_fraction >= exact - gap,
            "fraction {} not in [{}, {exact}]",
            f.visible_fraction,
            exact - gap
        );
        assert_eq!(f.intervals.len(), 2, "{:?}", f.intervals);
        assert_relative_eq!(f.intervals[0].t0, 0.0);
        assert_relative_eq!(f.intervals[1].t1, 1.0);
        assert!(p.walls.is_empty() && p.condition == WorkingCondition::Unlocalizable);
    }
}

#[test]
fn each_working_condition_comes_from_a_hand_made_scene() {
    let l = lidar(0.17);
    let at = pose(0.0, 0.0, 0.0);
    let refl = || {
        vec![
            reflector("R1", 8.0, 0.0, 0.1),
            reflector("R2", 0.0, 8.0, 0.1),
        ]
    };
    let column = Fixed {
        id: "C".into(),
        source: source("C"),
        geometry: Geometry::Circle {
            center: Point::new(-3.0, 0.0),
            radius: 0.3,
        },
    };
    let cases = [
        // Only a fixed column: fixed structures do not count.
        (
            scene(vec![], vec![], vec![column.clone()]),
            WorkingCondition::Unlocalizable,
        ),
        (
            scene(vec![], refl(), vec![]),
            WorkingCondition::ReflectorsOnly,
        ),
        (
            scene(vec![rect("W", -1.0, -4.0, 1.0, -3.8)], refl(), vec![]),
            WorkingCondition::ReflectorsAndWalls,
        ),
        // A closed room around the robot hides every reflector.
        (
            scene(vec![rect("room", -4.0, -4.0, 4.0, 4.0)], refl(), vec![]),
            WorkingCondition::WallsOnly,
        ),
    ];
    for (k, (s, want)) in cases.iter().enumerate() {
        let p = predict(s, &SceneCaster::new(s), &at, &l);
        assert_eq!(p.condition, *want, "case {k}");
        assert_eq!(p.condition.number() as usize, k);
    }
    let p = predict(&cases[0].0, &SceneCaster::new(&cases[0].0), &at, &l);
    assert!(p.fixed[0].hits > 0 && p.walls.is_empty());
}

#[test]
fn report_json_and_table_carry_every_reflector_and_a_loud_condition_0() {
    let s = scene(
        vec![rect("W1", 5.0, -1.0, 5.2, 1.0)],
        vec![
            reflector("R1", 10.0, 0.0, 0.1),
            reflector("R2", 0.0, 6.0, 0.1),
        ],
        vec![],
    );
    let empty = scene(vec![], vec![reflector("R9", 100.0, 0.0, 0.1)], vec![]);
    let l = lidar(0.17);
    let (a, b) = (pose(0.0, 0.0, 0.5), pose(1.0, 2.0, -0.25));
    let pa = predict(&s, &SceneCaster::new(&s), &a, &l);
    let pb = predict(&empty, &SceneCaster::new(&empty), &b, &l);
    let report = PredictionReport {
        tasks: vec![
            TaskPrediction::new("t1", Some("S1"), &a, &pa),
            TaskPrediction::new("t2", None, &b, &pb),
        ],
    };
    let v = serde_json::to_value(&report).unwrap();
    let t1 = &v["tasks"][0];
    assert_eq!(t1["task"], "t1");
    assert_eq!(t1["station"], "S1");
    assert_relative_eq!(t1["pose"]["theta"].as_f64().unwrap(), 0.5);
    assert_eq!(t1["condition"], 2);
    assert_eq!(t1["reflectors"][0]["state"], "occluded");
    assert_eq!(t1["reflectors"][0]["occluded_by"]["kind"], "wall");
    assert_eq!(t1["reflectors"][0]["occluded_by"]["id"], "W1");
    assert_eq!(t1["reflectors"][1]["state"], "visible");
    assert!(t1["reflectors"][1]["occluded_by"].is_null());
    assert_relative_eq!(t1["reflectors"][1]["range"].as_f64().unwrap(), 6.0);
    assert_relative_eq!(
        t1["reflectors"][1]["bearing"].as_f64().unwrap(),
        std::f64::consts::FRAC_PI_2 - 0.5,
        epsilon = 1e-12
    );
    assert!(t1["walls"][0]["visible_fraction"].as_f64().unwrap() > 0.0);
    assert!(t1["walls"][0]["intervals"][0]["from"].is_array());
    let t2 = &v["tasks"][1];
    assert!(t2["station"].is_null());
    assert_eq!(t2["condition"], 0);
    assert_eq!(t2["reflectors"][0]["state"], "out_of_range");

    let table = report.render_table();
    let lines: Vec<&str> = table.lines().collect();
    assert!(lines[1].starts_with("t1") && lines[1].contains("R1(W1)") && lines[1].contains("R2"));
    assert!(lines[2].contains("0 UNLOCALIZABLE") && lines[2].contains("R9(range)"));
    assert!(lines[3].contains("UNLOCALIZABLE") && lines[3].contains("t2"));
}

#[test]
fn prediction_writer_lists_visible_items_and_names_walls_unchanged_since_the_entry_before() {
    let s = scene(
        vec![
            rect("W1", 5.0, -1.0, 5.2, 1.0),
            rect("W2", -3.0, 4.0, 3.0, 4.2),
        ],
        vec![
            reflector("R1", 10.0, 0.0, 0.1),
            reflector("R2", 0.0, -6.0, 0.1),
        ],
        vec![],
    );
    let l = lidar(0.17);
    let c = SceneCaster::new(&s);
    let (a, b) = (pose(0.0, 0.0, 0.5), pose(0.5, 0.0, 0.5));
    let (pa, pb) = (predict(&s, &c, &a, &l), predict(&s, &c, &b, &l));
    let mut w = PredictionWriter::new(Vec::new()).unwrap();
    w.push("t1", Some("S1"), &a, &pa).unwrap();
    w.push("t2", None, &a, &pa).unwrap(); // the same again: nothing repeated
    w.push("t3", None, &b, &pb).unwrap(); // moved: both walls listed anew
    let text = String::from_utf8(w.finish().unwrap()).unwrap();
    assert_eq!(text.lines().count(), 5, "one line per task: {text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let t = v["tasks"].as_array().unwrap();
    let ids = |x: &serde_json::Value| -> Vec<String> {
        (x.as_array().unwrap().iter())
            .map(|e| {
                e.as_str()
                    .map_or_else(|| e["id"].as_str().unwrap().to_string(), str::to_string)
            })
            .collect()
    };
    // R1 stands behind W1: only R2 is listed, with its hits.
    assert_eq!(ids(&t[0]["reflectors"]), ["R2"]);
    assert!(t[0]["reflectors"][0]["hits"].as_u64().unwrap() >= 3);
    assert_eq!(t[0]["condition"], 2);
    assert_eq!(t[0]["walls_standing"], 2);
    assert_eq!(ids(&t[0]["walls"]), ["W1", "W2"]);
    assert!(t[0]["walls"][0]["intervals"][0]["from"].is_array());
    assert!(ids(&t[0]["walls_unchanged"]).is_empty());
    assert!(ids(&t[1]["walls"]).is_empty());
    assert_eq!(ids(&t[1]["walls_unchanged"]), ["W1", "W2"]);
    assert_eq!(ids(&t[2]["walls"]), ["W1", "W2"]);
    assert!(ids(&t[2]["walls_unchanged"]).is_empty());
    assert_eq!(t[2]["walls_visible"], pb.walls_visible);
}
