//! The lidar simulator (`lidar::simulate_scan`) against answers worked out by
//! hand, not by the ray caster it is built on: hand-placed scenes whose ranges
//! are known in closed form (a wall at distance d: d / cos a; a circle: the
//! first root of the ray–circle quadratic), the range noise's mean and σ over
//! many beams, dropouts, the range limits and the intensities (reflector film
//! at or above the threshold, walls and fixed structures below it).

use plansight::geom::{Point, Pose, pose, wrap_angle};
use plansight::lidar::{LidarModel, SimParams, simulate_scan};
use plansight::plan::{Fixed, Geometry, Reflector, Source, Wall};
use plansight::sequence::Scene;
use plansight::visibility::{SceneCaster, Target};

fn source() -> Source {
    Source {
        layer: "TEST".into(),
        handle: String::new(),
    }
}

fn wall(a: (f64, f64), b: (f64, f64)) -> Wall {
    Wall {
        id: "W".into(),
        source: source(),
        geometry: Geometry::Polyline {
            points: vec![Point::new(a.0, a.1), Point::new(b.0, b.1)],
            closed: false,
        },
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

/// The robot: off the origin and turned, so the beam angles (robot frame) and
/// the world directions differ.
fn robot() -> Pose {
    pose(1.0, 2.0, 0.7)
}

/// No noise at all.
fn exact() -> SimParams {
    SimParams {
        range_sigma_m: Some(0.0),
        intensity_noise: 0.0,
        ..SimParams::default()
    }
}

/// World direction of beam `i`.
fn direction(lidar: &LidarModel, robot: &Pose, i: usize) -> f64 {
    robot.rotation.angle() + lidar.beam_angle(i)
}

/// An infinitely long wall (100 m) along y at x = robot + d: beam i, at world
/// angle a, meets it at d / cos a when cos a > 0.
fn far_wall(d: f64) -> Scene {
    let x = robot().translation.x + d;
    scene(vec![wall((x, -100.0), (x, 100.0))], vec![], vec![])
}

fn wall_range(lidar: &LidarModel, i: usize, d: f64) -> Option<f64> {
    let c = direction(lidar, &robot(), i).cos();
    (c > 1e-9).then(|| d / c)
}

#[test]
fn a_wall_at_a_known_distance_is_seen_at_d_over_cos_a_and_nowhere_else() {
    let lidar = LidarModel::default();
    let d = 4.0;
    let s = far_wall(d);
    let caster = SceneCaster::new(&s);
    let sim = simulate_scan(&caster, &robot(), &lidar, &exact(), 1);
    assert_eq!(sim.scan.len(), lidar.beam_count());
    assert_eq!(sim.scan.len(), 1440);
    let (mut hits, mut beyond) = (0, 0);
    for i in 0..sim.scan.len() {
        // The scan is in the robot frame, at the nominal beam angles.
        assert_eq!(sim.scan.angles[i], lidar.beam_angle(i));
        let got = sim.scan.ranges[i];
        match wall_range(&lidar, i, d) {
            Some(r) if r <= lidar.max_range_m => {
                assert!((got - r).abs() < 1e-9, "beam {i}: {got} against {r}");
                assert_eq!(sim.truth[i], Some(Target::Wall(0)));
                hits += 1;
            }
            // Behind the robot, or past the lidar's reach: no return.
            other => {
                assert!(
                    got.is_nan(),
                    "beam {i}: {got} where the wall is at {other:?}"
                );
                assert_eq!(sim.truth[i], None);
                beyond += usize::from(other.is_some());
            }
        }
    }
    // The wall fills ±cos⁻¹(4/30) = ±82.3° of the 360°: 658 beams of 1440;
    // the beams beyond ±82.3° but in front meet it past 30 m.
    assert_eq!(hits, 658);
    assert!(beyond > 0);
    assert_eq!(sim.true_pose, robot());
}

#[test]
fn a_reflector_is_seen_where_the_ray_meets_its_circle() {
    let lidar = LidarModel {
        angular_resolution_deg: 0.1,
        ..LidarModel::default()
    };
    let r0 = robot();
    let o = Point::from(r0.translation.vector);
    // A 100 mm reflector 3 m away, and a 0.4 m round column (fixed) 6 m away.
    let (c, rho) = (
        Point::new(o.x + 3.0 * 0.3f64.cos(), o.y + 3.0 * 0.3f64.sin()),
        0.05,
    );
    let (k, kr) = (Point::new(o.x - 6.0, o.y + 1.0), 0.2);
    let s = scene(
        vec![],
        vec![Reflector {
            id: "R1".into(),
            source: source(),
            center: c,
            diameter: 2.0 * rho,
            sigma_m: None,
        }],
        vec![Fixed {
            id: "C1".into(),
            source: source(),
            geometry: Geometry::Circle {
                center: k,
                radius: kr,
            },
        }],
    );
    let caster = SceneCaster::new(&s);
    let sim = simulate_scan(&caster, &r0, &lidar, &exact(), 2);
    // |o + t u − c|² = ρ²: t = b − √(b² − |o − c|² + ρ²), b = u·(c − o).
    let first_root = |a: f64, c: Point, rho: f64| {
        let u = nalgebra::Vector2::new(a.cos(), a.sin());
        let b = u.dot(&(c - o));
        let disc = b * b - (c - o).norm_squared() + rho * rho;
        (disc >= 0.0 && b > 0.0).then(|| b - disc.sqrt())
    };
    let (mut on_reflector, mut on_column) = (0, 0);
    for i in 0..sim.scan.len() {
        let a = direction(&lidar, &r0, i);
        let got = sim.scan.ranges[i];
        match (first_root(a, c, rho), first_root(a, k, kr)) {
            (Some(t), _) => {
                assert!((got - t).abs() < 1e-9, "beam {i}: {got} against {t}");
                assert_eq!(sim.truth[i], Some(Target::Reflector(0)));
                on_reflector += 1;
            }
            (None, Some(t)) => {
                assert!((got - t).abs() < 1e-9, "beam {i}: {got} against {t}");
                assert_eq!(sim.truth[i], Some(Target::Fixed(0)));
                on_column += 1;
            }
            (None, None) => assert!(got.is_nan(), "beam {i}: {got}"),
        }
    }
    // 2·asin(ρ / 3 m) = 1.91° of beams at 0.1°; 2·asin(0.2 / 6.08 m) = 3.77°.
    assert!((18..=20).contains(&on_reflector), "{on_reflector}");
    assert!((37..=39).contains(&on_column), "{on_column}");
}

/// Range residuals (measured − d / cos a) of every return off the wall at
/// distance `d`, over `seeds` scans.
fn residuals(lidar: &LidarModel, params: &SimParams, d: f64, seeds: u64) -> Vec<f64> {
    let s = far_wall(d);
    let caster = SceneCaster::new(&s);
    let mut out = Vec::new();
    for seed in 0..seeds {
        let sim = simulate_scan(&caster, &robot(), lidar, params, seed);
        for i in 0..sim.scan.len() {
            if let (Some(r), true) = (wall_range(lidar, i, d), sim.scan.ranges[i].is_finite()) {
                out.push(sim.scan.ranges[i] - r);
            }
        }
    }
    out
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

#[test]
fn range_noise_is_unbiased_with_the_sigma_asked_for() {
    // The lidar's own σ (SimParams::range_sigma_m = None), and an override.
    // Walls at 2 m, well inside the 30 m reach: every noisy return is kept.
    for (lidar_sigma, over, want) in [
        (0.01, None, 0.01),
        (0.01, Some(0.003), 0.003),
        (0.02, None, 0.02),
    ] {
        let lidar = LidarModel {
            range_sigma_m: lidar_sigma,
            ..LidarModel::default()
        };
        let params = SimParams {
            range_sigma_m: over,
            ..SimParams::default()
        };
        let r = residuals(&lidar, &params, 2.0, 20);
        let n = r.len() as f64;
        let (m, s) = mean_std(&r);
        let within_1 = r.iter().filter(|x| x.abs() <= want).count() as f64 / n;
        eprintln!(
            "σ {want}: {} returns, mean {:.2e} m, σ {:.5} m ({:.3}×), {:.3} within 1σ",
            r.len(),
            m,
            s,
            s / want,
            within_1
        );
        // 20 scans, 690 returns each off the wall: the sample σ to ±0.6 % (1σ)
        // and the mean to σ/117. Bounds at about 5 sampling errors (measured,
        // the same normalised draws for every σ: 0.995 σ, mean −0.010 σ,
        // 68.2 % within 1σ).
        assert!(r.len() > 13_000, "{}", r.len());
        assert!(m.abs() < 0.045 * want, "mean {m} for σ {want}");
        assert!((0.97..=1.03).contains(&(s / want)), "σ {s} for {want}");
        // Gaussian: 68.3 % within 1σ (±0.4 % sampling error).
        assert!((0.663..=0.703).contains(&within_1), "{within_1}");
    }
}

#[test]
fn the_noise_is_seeded_and_independent_from_beam_to_beam() {
    let lidar = LidarModel::default();
    let s = far_wall(3.0);
    let caster = SceneCaster::new(&s);
    let a = simulate_scan(&caster, &robot(), &lidar, &SimParams::default(), 5);
    let b = simulate_scan(&caster, &robot(), &lidar, &SimParams::default(), 5);
    let c = simulate_scan(&caster, &robot(), &lidar, &SimParams::default(), 6);
    let same = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
    assert!(same(&a.scan.ranges, &b.scan.ranges));
    assert!(!same(&a.scan.ranges, &c.scan.ranges));
    // Neighbouring beams' errors are uncorrelated (|ρ| < 4/√n at n ≈ 650).
    let e: Vec<f64> = (0..a.scan.len())
        .filter_map(|i| Some(a.scan.ranges[i] - wall_range(&lidar, i, 3.0)?))
        .filter(|x| x.is_finite())
        .collect();
    let (m, sd) = mean_std(&e);
    let rho = e.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum::<f64>()
        / ((e.len() - 1) as f64 * sd * sd);
    assert!(
        rho.abs() < 4.0 / (e.len() as f64).sqrt(),
        "lag-1 correlation {rho}"
    );
}

#[test]
fn dropouts_and_range_limits_leave_beams_empty() {
    let lidar = LidarModel::default();
    let d = 4.0;
    // 30 % dropouts: over 12 scans about 7900 beams toward the wall.
    let params = SimParams {
        dropout_probability: 0.3,
        ..SimParams::default()
    };
    let s = far_wall(d);
    let caster = SceneCaster::new(&s);
    let (mut toward, mut empty) = (0, 0);
    for seed in 0..12 {
        let sim = simulate_scan(&caster, &robot(), &lidar, &params, seed);
        for i in 0..sim.scan.len() {
            if wall_range(&lidar, i, d).is_some_and(|r| r <= 29.9) {
                toward += 1;
                empty += usize::from(sim.scan.ranges[i].is_nan());
            }
        }
    }
    let f = empty as f64 / toward as f64;
    // ±0.5 % sampling error.
    assert!((0.28..=0.32).contains(&f), "{empty} of {toward} empty");

    // A wall closer than min_range, or one past max_range, returns nothing.
    for (dist, lidar) in [
        (
            0.5,
            LidarModel {
                min_range_m: 2.0,
                ..LidarModel::default()
            },
        ),
        (
            4.0,
            LidarModel {
                max_range_m: 3.0,
                ..LidarModel::default()
            },
        ),
    ] {
        let s = far_wall(dist);
        let caster = SceneCaster::new(&s);
        let sim = simulate_scan(&caster, &robot(), &lidar, &exact(), 1);
        for i in 0..sim.scan.len() {
            let r = wall_range(&lidar, i, dist);
            let seen = r.is_some_and(|r| r >= lidar.min_range_m && r <= lidar.max_range_m);
            assert_eq!(sim.scan.ranges[i].is_finite(), seen, "beam {i}: {r:?}");
        }
    }
}

#[test]
fn reflector_film_returns_at_or_above_the_threshold_and_surfaces_below() {
    let lidar = LidarModel::default();
    let threshold = lidar.intensity_threshold;
    assert_eq!(threshold, 200.0);
    let r0 = pose(0.0, 0.0, 0.0);
    // A 100 mm reflector straight ahead at 1..25 m, a wall 0.3 m behind it,
    // and a fixed outline (a column 0.5 m square) to the side.
    for dist in [1.0, 5.0, 12.0, 25.0] {
        let fixed = Fixed {
            id: "F".into(),
            source: source(),
            geometry: Geometry::Polyline {
                points: vec![
                    Point::new(1.0, -2.0),
                    Point::new(1.5, -2.0),
                    Point::new(1.5, -1.5),
                    Point::new(1.0, -1.5),
                ],
                closed: true,
            },
        };
        let s = scene(
            vec![wall((dist + 0.3, -50.0), (dist + 0.3, 50.0))],
            vec![Reflector {
                id: "R1".into(),
                source: source(),
                center: Point::new(dist, 0.0),
                diameter: 0.1,
                sigma_m: None,
            }],
            vec![fixed],
        );
        let caster = SceneCaster::new(&s);
        let lidar = LidarModel {
            angular_resolution_deg: 0.05,
            ..lidar.clone()
        };
        let (mut film, mut surfaces) = (0, 0);
        // With the default 5 % intensity noise, over a few scans.
        for seed in 0..4 {
            let sim = simulate_scan(&caster, &r0, &lidar, &SimParams::default(), seed);
            for i in 0..sim.scan.len() {
                let v = sim.scan.intensities[i];
                match sim.truth[i] {
                    Some(Target::Reflector(_)) => {
                        // Incidence on the circle: the beam's offset from the
                        // centre line over the radius is its sine.
                        let a = wrap_angle(lidar.beam_angle(i));
                        let sin_inc = (dist * a.sin() / 0.05).abs();
                        if sin_inc < 0.9 {
                            assert!(v >= threshold, "{dist} m, beam {i}: film {v}");
                            film += 1;
                        }
                    }
                    Some(_) => {
                        assert!(v < threshold, "{dist} m, beam {i}: surface {v}");
                        surfaces += 1;
                    }
                    None => assert!(v.is_nan()),
                }
            }
        }
        // Film beams within 64° incidence: 2·0.9·0.05 m / (dist · 0.05°) per scan.
        assert!(film >= 4, "{dist} m: {film} film returns");
        assert!(surfaces > 1000, "{dist} m: {surfaces} surface returns");
    }
}
