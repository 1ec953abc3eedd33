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
    /// Mean error per axis (x m, y m, θ rad): the bias.
    mean: [f64; 3],
    /// The σ per axis gb-model states (root mean of its covariance's diagonal).
    stated: [f64; 3],
    /// gb-model's information matrix (its weights: Σ wᵢ Jᵢᵀ Jᵢ) over the
    /// predicted beams' Fisher information, per diagonal entry, mean of the runs.
    information_ratio: [f64; 3],
    bound: [f64; 3],
    median_pos: f64,
    p95_pos: f64,
    median_heading: f64,
    max_iterations: usize,
    /// Nearest-segment lookups per point looked up per association pass, over
    /// every run (at most one: a pass looks each of its points up once).
    lookups_per_point_pass: f64,
    /// Candidate segments measured per lookup: the mean and the largest mean of a run.
    candidates_per_lookup: f64,
    max_candidates_per_lookup: f64,
}

/// `runs` scans from true poses up to 30 mm / 1° off the plan; gb-model from the plan.
fn monte_carlo(p: &Project, k: usize, runs: u64) -> Option<Stats> {
    let scene = p.scene_at(k);
    let caster = SceneCaster::new(&scene);
    let model = WallModel::new(&scene, true, &[], 0.3);
    let planned = p.tasks[k].planned;
    let fisher = wall_fisher_information(&scene, &caster, &planned, &p.lidar, true);
    let bound = wall_crlb(&fisher)?;
    let params = PointToLineParams {
        sigma_m: p.lidar.range_sigma_m,
        ..Default::default()
    };
    let mut sq = [0.0; 3];
    let mut sum = [0.0; 3];
    let mut var = [0.0; 3];
    let mut info = [0.0; 3];
    let (mut lookups, mut offered, mut candidates, mut worst_candidates) = (0, 0, 0, 0.0f64);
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
            sum[i] += e[i];
            var[i] += r.covariance[(i, i)];
            info[i] += r.information[(i, i)] / fisher[(i, i)] / runs as f64;
        }
        // The points each pass looked up: every one in a full pass, every
        // `stride`-th in a coarse one (as register_points_to_lines strides).
        let n =
            plansight::localize::icp::building_points(&sim.scan, p.lidar.intensity_threshold).len();
        let coarse = n.div_ceil((n / 200).max(1));
        offered += r.full_passes * n + (r.associations - r.full_passes) * coarse;
        lookups += r.lookups;
        candidates += r.candidates;
        worst_candidates = worst_candidates.max(r.candidates as f64 / r.lookups.max(1) as f64);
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
        mean: sum.map(|s| s / runs as f64),
        stated: var.map(|s| (s / runs as f64).sqrt()),
        information_ratio: info,
        bound: [
            bound[(0, 0)].sqrt(),
            bound[(1, 1)].sqrt(),
            bound[(2, 2)].sqrt(),
        ],
        median_pos: q(&mut pos, 0.5),
        p95_pos: q(&mut pos, 0.95),
        median_heading: q(&mut head, 0.5),
        max_iterations: max_it,
        lookups_per_point_pass: lookups as f64 / offered.max(1) as f64,
        candidates_per_lookup: candidates as f64 / lookups.max(1) as f64,
        max_candidates_per_lookup: worst_candidates,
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
        eprintln!(
            "{}: bias {:.3} {:.3} mm {:.4}° = {:.2} {:.2} {:.2} CRLB | lookups/point/pass {:.3}, candidates/lookup {:.2} (worst run {:.2})",
            p.tasks[k].id,
            s.mean[0] * 1e3,
            s.mean[1] * 1e3,
            s.mean[2].to_degrees(),
            s.mean[0] / s.bound[0],
            s.mean[1] / s.bound[1],
            s.mean[2] / s.bound[2],
            s.lookups_per_point_pass,
            s.candidates_per_lookup,
            s.max_candidates_per_lookup
        );
        eprintln!(
            "{}: rmse/stated σ {:.2} {:.2} {:.2}",
            p.tasks[k].id,
            s.rmse[0] / s.stated[0],
            s.rmse[1] / s.stated[1],
            s.rmse[2] / s.stated[2]
        );
        // 100 runs estimate an RMSE to about ±7 %; 1.2 is the bound.
        // Measured 0.81–1.18 (both lidars): two-sided, so a simulator with too
        // little noise (or an estimator that beats the bound) fails too.
        for (i, r) in ratio.iter().enumerate() {
            if !(0.75..=1.2).contains(r) {
                failures.push(format!("{} axis {i}: RMSE/CRLB = {r:.2}", p.tasks[k].id));
            }
        }
        failures.extend(common_checks(&p.tasks[k].id, &s, DEMO_LIMITS));
    }
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(
        checked >= 8,
        "only {checked} demo-floor stations had walls to check"
    );
}

/// Bounds on one station's Monte Carlo besides RMSE/CRLB.
struct Limits {
    median_m: f64,
    p95_m: f64,
    median_heading_deg: f64,
    /// |mean error| per axis over the CRLB σ of that axis (100 runs: the
    /// sampling error of a mean is 0.1 CRLB σ).
    bias_crlb: f64,
}

/// Demo floor, both lidars, 100 runs: measured median ≤ 0.87 mm, p95 ≤ 2.14 mm,
/// median heading ≤ 0.0020°, |bias| ≤ 0.40 CRLB σ (S7 y, 0.17°); about 2× that.
const DEMO_LIMITS: Limits = Limits {
    median_m: 0.0018,
    p95_m: 0.0043,
    median_heading_deg: 0.0045,
    bias_crlb: 0.75,
};

/// Seed site g, i, k (plates only), 100 runs: measured median ≤ 0.53 mm, p95
/// ≤ 1.41 mm, median heading ≤ 0.0357°, |bias| ≤ 0.22 CRLB σ (i x, 0.09 mm);
/// about 2× that. With the points at the plates' joints kept, the bias was
/// 0.8 CRLB σ; with the rotation's lever at the points, 0.3 in heading.
const SEED_LIMITS: Limits = Limits {
    median_m: 0.0012,
    p95_m: 0.0028,
    median_heading_deg: 0.075,
    bias_crlb: 0.45,
};

/// The checks both sites share: accuracy against `limits`, the bias, the
/// covariance gb-model states against its spread, and the speed smoke.
fn common_checks(id: &str, s: &Stats, limits: Limits) -> Vec<String> {
    let mut failures = Vec::new();
    if s.median_pos > limits.median_m
        || s.p95_pos > limits.p95_m
        || s.median_heading > limits.median_heading_deg.to_radians()
    {
        failures.push(format!(
            "{id}: median {:.2} mm, p95 {:.2} mm, heading {:.4}° over the limits",
            s.median_pos * 1e3,
            s.p95_pos * 1e3,
            s.median_heading.to_degrees()
        ));
    }
    for i in 0..3 {
        let b = s.mean[i] / s.bound[i];
        if b.abs() > limits.bias_crlb {
            failures.push(format!("{id} axis {i}: bias {b:.2} CRLB σ"));
        }
        // The covariance gb-model states (it weights gb-model in the fusion):
        // RMSE / stated σ measured 0.72–1.21 on every station of both sites
        // (0.72: demo S5 along x, since the stated covariance carries each
        // face's model error, issue 19; 0.80 before).
        let c = s.rmse[i] / s.stated[i];
        if !(0.7..=1.35).contains(&c) {
            failures.push(format!("{id} axis {i}: RMSE / stated σ = {c:.2}"));
        }
    }
    // The weights themselves: gb-model's information against the Fisher
    // information of the predicted beams (the stated covariance, rescaled by
    // the residuals, does not show weights off by a constant factor). Measured
    // 0.86–1.07 per entry at every station but demo S8 (y 0.68–0.80, heading
    // 0.50–0.63: returns the registration gates out), so 0.45–1.3: weights 2×
    // too high give ≥ 1.3 wherever they are ≥ 0.65 now.
    for (i, r) in s.information_ratio.iter().enumerate() {
        if !(0.45..=1.3).contains(r) {
            failures.push(format!("{id} axis {i}: information / Fisher = {r:.3}"));
        }
    }
    // Speed smoke (the O(1) claim, counted, not timed): a pass looks each of its
    // points up once (measured exactly 1.000 lookups per point per pass), and a
    // lookup measures the few segments of the point's grid cell (measured mean
    // 1.04–2.80 per lookup; 2.82 in the worst run).
    if s.lookups_per_point_pass > 1.0 {
        failures.push(format!(
            "{id}: {:.3} nearest-segment lookups per point per pass",
            s.lookups_per_point_pass
        ));
    }
    if s.max_candidates_per_lookup > 6.0 {
        failures.push(format!(
            "{id}: {:.2} candidate segments per lookup",
            s.max_candidates_per_lookup
        ));
    }
    failures
}

#[test]
fn seed_site_wall_stations_localize_within_millimetres() {
    let p = project("seed-site");
    let mut failures = Vec::new();
    let mut checked = Vec::new();
    for k in 1..p.tasks.len() {
        let Some(s) = monte_carlo(&p, k, 100) else {
            continue;
        };
        let id = &p.tasks[k].id;
        checked.push(id.as_str());
        let ratio = [0, 1, 2].map(|i| s.rmse[i] / s.bound[i]);
        eprintln!(
            "{id}: median {:.2} mm p95 {:.2} mm {:.4}° | rmse/crlb {:.2} {:.2} {:.2}",
            s.median_pos * 1e3,
            s.p95_pos * 1e3,
            s.median_heading.to_degrees(),
            ratio[0],
            ratio[1],
            ratio[2]
        );
        eprintln!(
            "{id}: bias {:.3} {:.3} mm {:.4}° = {:.2} {:.2} {:.2} CRLB | lookups/point/pass {:.3}, candidates/lookup {:.2} (worst run {:.2})",
            s.mean[0] * 1e3,
            s.mean[1] * 1e3,
            s.mean[2].to_degrees(),
            s.mean[0] / s.bound[0],
            s.mean[1] / s.bound[1],
            s.mean[2] / s.bound[2],
            s.lookups_per_point_pass,
            s.candidates_per_lookup,
            s.max_candidates_per_lookup
        );
        // Measured 0.91–1.24 (i x 1.24, g x 1.21: the plates' ends, not in the
        // bound); two-sided.
        for (i, r) in ratio.iter().enumerate() {
            if !(0.8..=1.3).contains(r) {
                failures.push(format!("{id} axis {i}: RMSE/CRLB = {r:.2}"));
            }
        }
        failures.extend(common_checks(id, &s, SEED_LIMITS));
    }
    // The stations where walls bound every axis: g, i, k (plates only).
    assert_eq!(checked, ["g", "i", "k"]);
    assert!(failures.is_empty(), "{failures:#?}");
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

/// The Cramér–Rao bound every Monte Carlo here is held to, against an
/// independent calculation: a corner of two long walls (x = 4 m, y = 3 m),
/// whose ranges have a closed form (the nearer of (4 − x)/cos a and
/// (3 − y)/sin a), differentiated numerically in x, y and θ: FIM = Σ JJᵀ/σ².
#[test]
fn the_wall_crlb_matches_finite_differences_of_closed_form_ranges() {
    use plansight::geom::pose;
    use plansight::lidar::LidarModel;
    use plansight::plan::{Geometry, Source, Wall};
    use plansight::sequence::Scene;
    let wall = |id: &str, a: (f64, f64), b: (f64, f64)| Wall {
        id: id.into(),
        source: Source {
            layer: "WALLS".into(),
            handle: String::new(),
        },
        geometry: Geometry::Polyline {
            points: vec![
                plansight::geom::Point::new(a.0, a.1),
                plansight::geom::Point::new(b.0, b.1),
            ],
            closed: false,
        },
    };
    let scene = Scene {
        task_index: 0,
        fixed: Vec::new(),
        reflectors: Vec::new(),
        walls: vec![
            wall("X", (4.0, -200.0), (4.0, 200.0)),
            wall("Y", (-200.0, 3.0), (200.0, 3.0)),
        ],
    };
    let caster = SceneCaster::new(&scene);
    let lidar = LidarModel::default();
    let truth = pose(0.5, -0.2, 0.4);
    let fim = wall_fisher_information(&scene, &caster, &truth, &lidar, false);
    let range = |x: f64, y: f64, th: f64, i: usize| -> Option<f64> {
        let a = th + lidar.beam_angle(i);
        let (c, s) = (a.cos(), a.sin());
        let tx = (c > 1e-6).then(|| (4.0 - x) / c);
        let ty = (s > 1e-6).then(|| (3.0 - y) / s);
        let t = match (tx, ty) {
            (Some(p), Some(q)) => p.min(q),
            (p, q) => p.or(q)?,
        };
        (t <= lidar.max_range_m).then_some(t)
    };
    let (x, y, th) = (
        truth.translation.x,
        truth.translation.y,
        truth.rotation.angle(),
    );
    let h = 1e-6;
    let mut want = nalgebra::Matrix3::<f64>::zeros();
    let mut beams = 0;
    for i in 0..lidar.beam_count() {
        let Some(r) = range(x, y, th, i) else {
            continue;
        };
        let d = |dx: f64, dy: f64, dt: f64| {
            (range(x + dx, y + dy, th + dt, i).unwrap_or(r)
                - range(x - dx, y - dy, th - dt, i).unwrap_or(r))
                / (2.0 * h)
        };
        let j = nalgebra::Vector3::new(d(h, 0.0, 0.0), d(0.0, h, 0.0), d(0.0, 0.0, h));
        want += j * j.transpose() / lidar.range_sigma_m.powi(2);
        beams += 1;
    }
    assert!(beams > 300, "{beams} beams on the corner");
    let scale = want.abs().max();
    assert!(
        (fim - want).abs().max() < 1e-6 * scale,
        "wall_fisher_information\n{fim}\nfinite differences\n{want}"
    );
    let (b, w) = (wall_crlb(&fim).unwrap(), want.try_inverse().unwrap());
    for i in 0..3 {
        assert!(
            (b[(i, i)].sqrt() / w[(i, i)].sqrt() - 1.0).abs() < 1e-5,
            "axis {i}"
        );
    }
}
