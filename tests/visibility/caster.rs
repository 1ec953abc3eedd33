//! The ray caster: first hits against a brute-force oracle, empty scenes,
//! grazing rays, a robot touching or inside a wall.

use super::common::*;
use approx::assert_relative_eq;
use parry2d_f64::query::{Ray, RayCast};
use plansight::geom::{Point, Vec2, pose};
use plansight::plan::Reflector;
use plansight::visibility::{SceneCaster, Target, WorkingCondition, predict};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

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
