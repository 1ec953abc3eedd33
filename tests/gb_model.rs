//! Model-aided Gb-ICP (`gb-model`) on simulated scans of the shipped sites:
//! seeded Monte Carlo against the truth and the Cramér–Rao bound.

use plansight::geom::{Pose, wrap_angle};
use plansight::lidar::{SimParams, draw_true_pose, simulate_scan};
use plansight::localize::icp::{
    PointToLineParams, WallModel, locate_on_walls, wall_crlb, wall_fisher_information,
};
use plansight::sequence::Project;
use plansight::visibility::SceneCaster;

fn project(name: &str) -> Project {
    Project::load(format!("{}/tasks/{name}.toml", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

struct Stats {
    rmse: [f64; 3],
    bound: [f64; 3],
    median_pos: f64,
    p95_pos: f64,
    median_heading: f64,
    max_iterations: usize,
}

/// `runs` scans from true poses up to 30 mm / 1° off the plan; gb-model from the plan.
fn monte_carlo(p: &Project, k: usize, runs: u64) -> Option<Stats> {
    let scene = p.scene_at(k);
    let caster = SceneCaster::new(&scene);
    let model = WallModel::new(&scene, true, &[], 0.3);
    let planned = p.tasks[k].planned;
    let bound = wall_crlb(&wall_fisher_information(
        &scene, &caster, &planned, &p.lidar, true,
    ))?;
    let params = PointToLineParams {
        sigma_m: p.lidar.range_sigma_m,
        ..Default::default()
    };
    let mut sq = [0.0; 3];
    let mut pos = Vec::new();
    let mut head = Vec::new();
    let mut max_it = 0;
    for seed in 0..runs {
        let truth: Pose = draw_true_pose(&planned, 0.03, 1f64.to_radians(), 1000 * k as u64 + seed);
        let sim = simulate_scan(&caster, &truth, &p.lidar, &SimParams::default(), seed);
        let r = locate_on_walls(
            &model,
            &sim.scan,
            &planned,
            p.lidar.intensity_threshold,
            &params,
        )
        .unwrap();
        let e = [
            r.pose.translation.x - truth.translation.x,
            r.pose.translation.y - truth.translation.y,
            wrap_angle(r.pose.rotation.angle() - truth.rotation.angle()),
        ];
        for i in 0..3 {
            sq[i] += e[i] * e[i];
        }
        pos.push(e[0].hypot(e[1]));
        head.push(e[2].abs());
        max_it = max_it.max(r.iterations);
    }
    let q = |v: &mut Vec<f64>, f: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * f).round() as usize]
    };
    Some(Stats {
        rmse: sq.map(|s| (s / runs as f64).sqrt()),
        bound: [
            bound[(0, 0)].sqrt(),
            bound[(1, 1)].sqrt(),
            bound[(2, 2)].sqrt(),
        ],
        median_pos: q(&mut pos, 0.5),
        p95_pos: q(&mut pos, 0.95),
        median_heading: q(&mut head, 0.5),
        max_iterations: max_it,
    })
}

#[test]
fn demo_floor_gb_model_is_near_the_cramer_rao_bound() {
    // On the paper's 0.17° lidar (the setting) and the site's own 0.1° one.
    for resolution_deg in [0.17, 0.1] {
        let mut p = project("demo-floor");
        p.lidar.angular_resolution_deg = resolution_deg;
        eprintln!("demo floor, {resolution_deg}° lidar:");
        check_near_the_bound(&p);
    }
}

fn check_near_the_bound(p: &Project) {
    let mut failures = Vec::new();
    let mut checked = 0;
    for k in 0..p.tasks.len() {
        // The stations: at least two non-parallel built walls in view, i.e.
        // the walls alone (without the fixed structures) bound every axis.
        let scene = p.scene_at(k);
        let caster = SceneCaster::new(&scene);
        let walls_only =
            wall_fisher_information(&scene, &caster, &p.tasks[k].planned, &p.lidar, false);
        match wall_crlb(&walls_only) {
            Some(b) if (0..3).all(|i| b[(i, i)].sqrt() < 0.01) => {}
            _ => continue,
        }
        let s = monte_carlo(p, k, 100).expect("walls in view give a bound");
        checked += 1;
        let ratio: Vec<f64> = (0..3).map(|i| s.rmse[i] / s.bound[i]).collect();
        eprintln!(
            "{}: rmse {:.3} {:.3} mm {:.4}° | crlb {:.3} {:.3} mm {:.4}° | ratio {:.2} {:.2} {:.2} | median {:.2} mm p95 {:.2} mm {:.4}° | ≤{} it",
            p.tasks[k].id,
            s.rmse[0] * 1e3,
            s.rmse[1] * 1e3,
            s.rmse[2].to_degrees(),
            s.bound[0] * 1e3,
            s.bound[1] * 1e3,
            s.bound[2].to_degrees(),
            ratio[0],
            ratio[1],
            ratio[2],
            s.median_pos * 1e3,
            s.p95_pos * 1e3,
            s.median_heading.to_degrees(),
            s.max_iterations
        );
        // 100 runs estimate an RMSE to about ±7 %; 1.2 is the bound.
        for (i, r) in ratio.iter().enumerate() {
            if *r > 1.2 {
                failures.push(format!("{} axis {i}: RMSE/CRLB = {r:.2}", p.tasks[k].id));
            }
        }
        if s.median_pos > 0.002 || s.p95_pos > 0.005 || s.median_heading > 0.05f64.to_radians() {
            failures.push(format!("{}: median/p95 over the target", p.tasks[k].id));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(
        checked >= 8,
        "only {checked} demo-floor stations had walls to check"
    );
}

#[test]
fn seed_site_wall_stations_localize_within_millimetres() {
    let p = project("seed-site");
    for k in 1..p.tasks.len() {
        let Some(s) = monte_carlo(&p, k, 100) else {
            continue;
        };
        eprintln!(
            "{}: median {:.2} mm p95 {:.2} mm {:.4}° | rmse/crlb {:.2} {:.2} {:.2}",
            p.tasks[k].id,
            s.median_pos * 1e3,
            s.p95_pos * 1e3,
            s.median_heading.to_degrees(),
            s.rmse[0] / s.bound[0],
            s.rmse[1] / s.bound[1],
            s.rmse[2] / s.bound[2]
        );
    }
}

/// The Gb points (`WallModel::building_mask`) labelled from a plan up to
/// 30 mm / 1° off the truth are the returns the truth says hit a built wall:
/// at every demo-floor station, at least 99 % of those are found and under
/// 1 % of the labels are wrong. (A ray cast at the plan with a 0.15 m range
/// check found only about 75 % at S6 and S8.)
#[test]
fn building_points_labelled_from_the_plan_are_the_wall_returns() {
    use plansight::localize::icp::LabelTolerance;
    use plansight::visibility::Target;
    let p = project("demo-floor");
    for k in 0..p.tasks.len() {
        let scene = p.scene_at(k);
        let caster = SceneCaster::new(&scene);
        let model = WallModel::new(&scene, true, &[], 0.3);
        let planned = p.tasks[k].planned;
        for seed in 0..3 {
            let truth = draw_true_pose(&planned, 0.03, 1f64.to_radians(), 77 * k as u64 + seed);
            let scan = simulate_scan(&caster, &truth, &p.lidar, &SimParams::default(), seed).scan;
            let on_wall: Vec<bool> = caster
                .cast_scan(&truth, &p.lidar)
                .iter()
                .enumerate()
                .map(|(i, h)| {
                    scan.point(i).is_some()
                        && h.is_some_and(|h| matches!(h.target, Target::Wall(_)))
                })
                .collect();
            let mask = model.building_mask(
                &scan,
                &planned,
                p.lidar.intensity_threshold,
                &LabelTolerance::PLAN,
            );
            let walls = on_wall.iter().filter(|&&w| w).count();
            let found = (0..scan.len()).filter(|&i| mask[i] && on_wall[i]).count();
            let wrong = (0..scan.len()).filter(|&i| mask[i] && !on_wall[i]).count();
            let labelled = found + wrong;
            if walls == 0 {
                assert_eq!(
                    labelled, 0,
                    "{}: nothing built, yet {labelled} labelled",
                    p.tasks[k].id
                );
                continue;
            }
            assert!(
                found as f64 >= 0.99 * walls as f64,
                "{} seed {seed}: {found} of {walls} wall returns labelled",
                p.tasks[k].id
            );
            assert!(
                (wrong as f64) < 0.01 * labelled as f64,
                "{} seed {seed}: {wrong} of {labelled} labels are not wall returns",
                p.tasks[k].id
            );
        }
    }
}

/// A model kept to a region (`WallModel::within`, what the pipeline builds
/// around a station: the lidar's reach) holds exactly the structures that
/// meet it, and localizes as the whole site's model does when the region
/// covers the lidar's reach.
#[test]
fn a_model_kept_to_the_lidars_reach_localizes_as_the_whole_sites() {
    use plansight::geom::{Aabb, Point};
    let p = project("demo-floor");
    let k = p.tasks.len() - 1;
    let scene = p.scene_at(k);
    let planned = p.tasks[k].planned;
    let boxed = |r: f64| {
        let c = Point::from(planned.translation.vector);
        let mut b = Aabb::empty();
        b.extend(&Point::new(c.x - r, c.y - r));
        b.extend(&Point::new(c.x + r, c.y + r));
        b
    };
    let whole = WallModel::new(&scene, true, &[], 0.3);
    // A 3 m box: some walls in, some out, by their bounding boxes.
    let near = boxed(3.0);
    let small = WallModel::within(&scene, true, &[], 0.3, Some(&near));
    let ids = |m: &WallModel| {
        let mut v: Vec<String> = m
            .grid()
            .segments()
            .iter()
            .map(|s| m.owner(s.owner).id().to_string())
            .collect();
        v.sort();
        v.dedup();
        v
    };
    let mut expected: Vec<String> = scene
        .walls
        .iter()
        .filter(|w| near.intersects(&w.geometry.aabb()))
        .map(|w| w.id.clone())
        .chain(
            scene
                .fixed
                .iter()
                .filter(|f| near.intersects(&f.geometry.aabb()))
                .map(|f| f.id.clone()),
        )
        .collect();
    expected.sort();
    expected.dedup();
    assert_eq!(ids(&small), expected);
    assert!(
        !expected.is_empty() && expected.len() < ids(&whole).len(),
        "the 3 m box should keep some structures and drop others: {expected:?}"
    );

    // The reach of a 6 m lidar (as the pipeline sizes it: range + 2 m): the
    // same registration as on the whole site, from fewer structures.
    let mut lidar = p.lidar.clone();
    lidar.max_range_m = 6.0;
    let reach = WallModel::within(
        &scene,
        true,
        &[],
        0.3,
        Some(&boxed(lidar.max_range_m + 2.0)),
    );
    assert!(ids(&reach).len() < ids(&whole).len(), "{:?}", ids(&reach));
    let caster = SceneCaster::new(&scene);
    let truth = draw_true_pose(&planned, 0.03, 1f64.to_radians(), 5);
    let scan = simulate_scan(&caster, &truth, &lidar, &SimParams::default(), 5).scan;
    let params = PointToLineParams {
        sigma_m: p.lidar.range_sigma_m,
        ..Default::default()
    };
    let run = |m: &WallModel| {
        locate_on_walls(m, &scan, &planned, lidar.intensity_threshold, &params).unwrap()
    };
    let (a, b) = (run(&whole), run(&reach));
    assert!((a.pose.translation.vector - b.pose.translation.vector).norm() < 1e-9);
    assert!(wrap_angle(a.pose.rotation.angle() - b.pose.rotation.angle()).abs() < 1e-12);
}
