//! Reflector states: occlusion by walls and reflectors, range and FOV edges,
//! task k, and hits against the analytic angular width.

use super::common::*;
use approx::assert_relative_eq;
use plansight::geom::pose;
use plansight::lidar::LidarModel;
use plansight::visibility::{ReflectorState, SceneCaster, TargetKind, WorkingCondition, predict};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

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
