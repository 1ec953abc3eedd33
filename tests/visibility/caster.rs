//! The ray caster: empty scenes,
//! grazing rays, a robot touching or inside a wall.

use super::common::*;
use approx::assert_relative_eq;
use plansight::geom::{Point, Vec2, pose};
use plansight::visibility::{SceneCaster, WorkingCondition, predict};

// The first hit against brute force on random scenes and rays: the property
// `ray_caster_matches_brute_force` in tests/properties.rs (an independent
// ray–segment and ray–circle solver, every primitive kind, up to 150 walls).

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
