//! Known-answer tests of the ray caster and the visibility prediction, on
//! scenes built in code.

use approx::assert_relative_eq;
use parry2d_f64::query::{Ray, RayCast};
use plansight::geom::{Point, Vec2, pose};
use plansight::lidar::LidarModel;
use plansight::plan::{Fixed, Geometry, Reflector, Source, Wall};
use plansight::sequence::Scene;
use plansight::visibility::{
    PredictionReport, ReflectorState, SceneCaster, Target, TargetKind, TaskPrediction,
    WorkingCondition, predict,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn source(handle: &str) -> Source {
    Source {
        layer: "TEST".into(),
        handle: handle.into(),
    }
}

fn wall(id: &str, points: &[(f64, f64)], closed: bool) -> Wall {
    Wall {
        id: id.into(),
        source: source(id),
        geometry: Geometry::Polyline {
            points: points.iter().map(|&(x, y)| Point::new(x, y)).collect(),
            closed,
        },
    }
}

/// A closed rectangle from (x0, y0) to (x1, y1), vertices counter-clockwise
/// from the lower left: segment 0 is the bottom face, 2 the top face.
fn rect(id: &str, x0: f64, y0: f64, x1: f64, y1: f64) -> Wall {
    wall(id, &[(x0, y0), (x1, y0), (x1, y1), (x0, y1)], true)
}

fn reflector(id: &str, x: f64, y: f64, diameter: f64) -> Reflector {
    Reflector {
        id: id.into(),
        source: source(id),
        center: Point::new(x, y),
        diameter,
    }
}

fn scene(walls: Vec<Wall>, reflectors: Vec<Reflector>, fixed: Vec<Fixed>) -> Scene {
    Scene {
        task_index: 0,
        fixed,
        reflectors,
        walls,
    }
}

fn lidar(res_deg: f64) -> LidarModel {
    LidarModel {
        angular_resolution_deg: res_deg,
        ..Default::default()
    }
}

fn state_of(p: &plansight::visibility::Prediction, id: &str) -> ReflectorState {
    p.reflectors
        .iter()
        .find(|r| r.id == id)
        .unwrap()
        .state
        .clone()
}

fn occluder(p: &plansight::visibility::Prediction, id: &str) -> Option<(TargetKind, String)> {
    match state_of(p, id) {
        ReflectorState::Occluded { by } => by.map(|b| (b.kind, b.id)),
        s => panic!("{id} is {s:?}, expected occluded"),
    }
}

#[test]
fn bvh_first_hit_matches_brute_force_on_random_rays() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut walls = Vec::new();
    for i in 0..150 {
        let (x, y) = (rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0));
        let (dx, dy) = (rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
        walls.push(wall(&format!("W{i}"), &[(x, y), (x + dx, y + dy)], false));
    }
    let refl: Vec<Reflector> = (0..25)
        .map(|i| {
            let (x, y) = (rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0));
            reflector(&format!("R{i}"), x, y, rng.random_range(0.05..1.0))
        })
        .collect();
    let s = scene(walls, refl, vec![]);
    let caster = SceneCaster::new(&s);
    assert_eq!(caster.primitive_count(), 175);
    let to_v = |p: Point| parry2d_f64::math::Vector::new(p.x, p.y);
    let (mut hits, max) = (0, 25.0);
    for _ in 0..3000 {
        let o = Point::new(rng.random_range(-22.0..22.0), rng.random_range(-22.0..22.0));
        let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let d = Vec2::new(a.cos(), a.sin());
        // Oracle: parry's own shape ray casts over every item, no BVH.
        let ray = Ray::new(to_v(o), to_v(Point::from(d)));
        let mut best: Option<(f64, Target)> = None;
        let mut keep = |t: Option<f64>, target| {
            if let Some(t) = t.filter(|&t| t > 1e-7)
                && best.is_none_or(|(b, _)| t < b)
            {
                best = Some((t, target));
            }
        };
        for (i, w) in s.walls.iter().enumerate() {
            let seg = w.geometry.segments()[0];
            let shape = parry2d_f64::shape::Segment::new(to_v(seg.a), to_v(seg.b));
            keep(
                shape.cast_ray(&Default::default(), &ray, max, true),
                Target::Wall(i),
            );
        }
        for (i, r) in s.reflectors.iter().enumerate() {
            let ball = parry2d_f64::shape::Ball::new(r.diameter / 2.0);
            let at = parry2d_f64::math::Pose::translation(r.center.x, r.center.y);
            keep(ball.cast_ray(&at, &ray, max, false), Target::Reflector(i));
        }
        let got = caster.cast_ray(&o, &d, max);
        match (got, best) {
            (None, None) => {}
            (Some(h), Some((t, target))) => {
                hits += 1;
                assert_relative_eq!(h.range, t, epsilon = 1e-9);
                assert_eq!(h.target, target);
                assert_relative_eq!(h.point, o + d * t, epsilon = 1e-9);
                assert!((0.0..=std::f64::consts::FRAC_PI_2).contains(&h.incidence));
            }
            (g, b) => panic!("ray from {o} at {a}: caster {g:?}, brute force {b:?}"),
        }
    }
    assert!(
        hits > 1000,
        "too few rays hit anything ({hits}): test is weak"
    );
}

#[test]
fn empty_scene_every_beam_misses_and_is_unlocalizable() {
    let s = scene(vec![], vec![], vec![]);
    let c = SceneCaster::new(&s);
    let l = lidar(0.5);
    assert!(
        c.cast_scan(&pose(1.0, 2.0, 0.3), &l)
            .iter()
            .all(Option::is_none)
    );
    let p = predict(&s, &c, &pose(0.0, 0.0, 0.0), &l);
    assert_eq!(p.condition, WorkingCondition::Unlocalizable);
    assert_eq!((p.returns, p.beams), (0, 720));
}

#[test]
fn wall_between_station_and_reflector_occludes_it() {
    let s = scene(
        vec![rect("W1", 5.0, -1.0, 5.2, 1.0)],
        vec![reflector("R1", 10.0, 0.0, 0.1)],
        vec![],
    );
    let p = predict(
        &s,
        &SceneCaster::new(&s),
        &pose(0.0, 0.0, 0.0),
        &lidar(0.17),
    );
    assert_eq!(occluder(&p, "R1"), Some((TargetKind::Wall, "W1".into())));
    assert_eq!(p.reflectors[0].hits, 0);
    assert!(p.reflectors[0].beams_toward >= 2);
    assert_relative_eq!(p.reflectors[0].range, 10.0);
    assert_relative_eq!(p.reflectors[0].bearing, 0.0);
    assert_eq!(p.condition, WorkingCondition::WallsOnly);
}

#[test]
fn reflector_behind_another_reflector_is_occluded_by_it() {
    let s = scene(
        vec![],
        vec![
            reflector("front", 5.0, 0.0, 0.3),
            reflector("back", 10.0, 0.0, 0.1),
        ],
        vec![],
    );
    let p = predict(
        &s,
        &SceneCaster::new(&s),
        &pose(0.0, 0.0, 0.0),
        &lidar(0.17),
    );
    assert_eq!(state_of(&p, "front"), ReflectorState::Visible);
    assert_eq!(
        occluder(&p, "back"),
        Some((TargetKind::Reflector, "front".into()))
    );
    assert_eq!(p.condition, WorkingCondition::ReflectorsOnly);
}

#[test]
fn reflector_just_inside_and_just_outside_max_range() {
    let l = lidar(0.1); // max range 30 m
    // Near surfaces at 29.90 m and 30.05 m.
    let s = scene(
        vec![],
        vec![
            reflector("in", 30.15, 0.0, 0.5),
            reflector("out", 0.0, 30.30, 0.5),
        ],
        vec![],
    );
    let p = predict(&s, &SceneCaster::new(&s), &pose(0.0, 0.0, 0.0), &l);
    assert_eq!(state_of(&p, "in"), ReflectorState::Visible);
    assert_eq!(state_of(&p, "out"), ReflectorState::OutOfRange);
    assert_eq!(p.reflectors[1].hits, 0);
}

#[test]
fn reflector_just_inside_and_just_outside_a_270_degree_fov() {
    let l = LidarModel {
        angular_resolution_deg: 0.17,
        first_beam_deg: -135.0,
        fov_deg: 270.0,
        ..Default::default()
    };
    // Robot faces +y, so robot-frame bearing = world angle − 90°.
    let heading = 90f64.to_radians();
    let at = |deg: f64, id: &str| {
        let a = (deg + 90.0).to_radians();
        reflector(id, 5.0 * a.cos(), 5.0 * a.sin(), 0.2)
    };
    // Half-width at 5 m: asin(0.1/5) = 1.15°.
    let s = scene(
        vec![],
        vec![
            at(133.5, "inside"),
            at(136.5, "outside"),
            at(-137.0, "outside2"),
            at(135.6, "edge"),
        ],
        vec![],
    );
    let p = predict(&s, &SceneCaster::new(&s), &pose(0.0, 0.0, heading), &l);
    assert_eq!(state_of(&p, "inside"), ReflectorState::Visible);
    assert_relative_eq!(
        p.reflectors[0].bearing,
        133.5f64.to_radians(),
        epsilon = 1e-9
    );
    assert_eq!(state_of(&p, "outside"), ReflectorState::OutsideFov);
    assert_eq!(state_of(&p, "outside2"), ReflectorState::OutsideFov);
    // Straddles the edge: in the FOV, only the beams up to 135° reach it.
    let edge = &p.reflectors[3];
    assert_ne!(edge.state, ReflectorState::OutsideFov);
    assert_eq!(edge.hits, edge.beams_toward);
    assert!(edge.hits >= 1 && edge.hits <= 4, "edge hits {}", edge.hits);
}

#[test]
fn grazing_wall_gives_near_90_degree_incidence_and_consistent_ranges() {
    // A thin face parallel to beam 0, 0.5 m to the left.
    let s = scene(
        vec![wall("G", &[(1.0, 0.5), (40.0, 0.5)], false)],
        vec![],
        vec![],
    );
    let c = SceneCaster::new(&s);
    let l = lidar(0.1);
    let scan = c.cast_scan(&pose(0.0, 0.0, 0.0), &l);
    let along = scan[1800]; // beam at 0°
    assert!(l.beam_angle(1800).abs() < 1e-12 && along.is_none());
    let mut max_inc: f64 = 0.0;
    for (i, h) in scan.iter().enumerate() {
        let Some(h) = h else { continue };
        let a = l.beam_angle(i);
        assert_relative_eq!(h.range * a.sin(), 0.5, epsilon = 1e-9);
        assert_relative_eq!(h.point.y, 0.5, epsilon = 1e-9);
        assert_relative_eq!(h.incidence, std::f64::consts::FRAC_PI_2 - a, epsilon = 1e-9);
        max_inc = max_inc.max(h.incidence);
    }
    // Within 30 m the flattest beam is 1.0° (0.5 / sin 1° = 28.6 m): incidence 89°.
    assert!(max_inc > 88.9f64.to_radians(), "max incidence {max_inc}");
    // A closed outline whose bottom face lies on the beam: the end cap answers, head-on.
    let s = scene(vec![rect("B", 1.0, 0.0, 5.0, 0.2)], vec![], vec![]);
    let h = SceneCaster::new(&s)
        .cast_ray(&Point::new(0.0, 0.0), &Vec2::new(1.0, 0.0), 30.0)
        .unwrap();
    assert_relative_eq!(h.range, 1.0, epsilon = 1e-12);
    assert_eq!(h.part, 3);
    assert_relative_eq!(h.incidence, 0.0, epsilon = 1e-12);
}

#[test]
fn robot_touching_or_inside_a_wall_gets_no_zero_range_hits() {
    let s = scene(vec![rect("W", 0.0, -1.0, 0.2, 1.0)], vec![], vec![]);
    let c = SceneCaster::new(&s);
    let l = lidar(0.25);
    let touching = c.cast_scan(&pose(0.0, 0.0, 0.0), &l);
    assert!(touching.iter().flatten().all(|h| h.range > 1e-6));
    // Beam 0° crosses the wall and meets its far face.
    assert_relative_eq!(touching[720].unwrap().range, 0.2, epsilon = 1e-12);
    let inside = c.cast_scan(&pose(0.1, 0.0, 0.0), &l);
    assert!(
        inside
            .iter()
            .all(|h| h.is_some_and(|h| h.range >= 0.1 - 1e-12))
    );
}

#[test]
fn walls_of_task_k_do_not_occlude_at_task_k() {
    // The wall W1 is built by task k: the scene at k has only earlier walls.
    let refl = vec![reflector("R1", 10.0, 0.0, 0.2)];
    let before = scene(vec![rect("W0", -5.0, 5.0, 5.0, 5.2)], refl.clone(), vec![]);
    let mut after = before.clone();
    after.task_index = 1;
    after.walls.push(rect("W1", 5.0, -1.0, 5.2, 1.0));
    let (l, at) = (lidar(0.17), pose(0.0, 0.0, 0.0));
    let p0 = predict(&before, &SceneCaster::new(&before), &at, &l);
    let p1 = predict(&after, &SceneCaster::new(&after), &at, &l);
    assert_eq!(state_of(&p0, "R1"), ReflectorState::Visible);
    assert_eq!(p0.condition, WorkingCondition::ReflectorsAndWalls);
    assert_eq!(occluder(&p1, "R1"), Some((TargetKind::Wall, "W1".into())));
    assert_eq!(p1.condition, WorkingCondition::WallsOnly);
}

#[test]
fn reflector_hits_match_the_analytic_angular_width() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let l = lidar(0.17);
    let res = l.resolution_rad();
    for k in 0..60 {
        let d: f64 = rng.random_range(1.5..28.0);
        let diameter: f64 = rng.random_range(0.05..0.4);
        let a: f64 = rng.random_range(-3.1..3.1);
        let s = scene(
            vec![],
            vec![reflector("R", d * a.cos(), d * a.sin(), diameter)],
            vec![],
        );
        let p = predict(&s, &SceneCaster::new(&s), &pose(0.0, 0.0, 0.0), &l);
        let r = &p.reflectors[0];
        let expected = 2.0 * (diameter / 2.0 / d).asin() / res;
        assert!(
            (r.hits as f64 - expected).abs() <= 1.0,
            "case {k}: {} hits, expected {expected:.2} (d {d:.2}, D {diameter:.3})",
            r.hits
        );
        assert_eq!(r.hits, r.beams_toward, "case {k}: nothing is in front");
        assert_relative_eq!(r.angular_width / res, expected, epsilon = 1e-9);
    }
}

#[test]
fn a_reflector_between_beams_is_occluded_by_nothing() {
    // 1 cm at 20 m subtends 0.03°, well under one 0.5° step.
    let s = scene(vec![], vec![reflector("tiny", 20.0, 0.0, 0.01)], vec![]);
    let p = predict(&s, &SceneCaster::new(&s), &pose(0.0, 0.0, 0.0), &lidar(0.5));
    assert_eq!(state_of(&p, "tiny"), ReflectorState::Occluded { by: None });
    assert_eq!(p.reflectors[0].hits, p.reflectors[0].beams_toward);
}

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
