//! Localization speed on simulated scans of the shipped sites (issue 5, "Speed
//! to reach"), single thread:
//! - `gb_model/*`: model-aided Gb-ICP (`locate_on_walls`) with a prebuilt
//!   `WallModel`: seed-site stations g, i, k (0.17°: 2,117 beams) and demo-floor
//!   stations (0.1°: 3,600 beams). Measured 2026-12-14 (Xeon VM, load ≈ 1.5,
//!   test and release profiles) and 2026-12-17 (AMD EPYC VM, test profile):
//!   seed 0.14–0.24 ms, demo S4 0.17–0.23, S8 0.27–0.39, final 0.30–0.46 ms
//!   (issue target 0.3 ms on 2,118 beams);
//! - `reflectors/seed_b`: reflector extraction + trilateration (0.03 ms);
//! - `full/*`: extraction + trilateration + gb-model + information fusion
//!   (seed e, g; demo-floor S8, condition 2): 0.13–0.18, 0.15–0.23,
//!   0.33–0.50 ms (target 0.5 ms);
//! - `scan_to_scan/*`: the paper's point-to-point family between two adjacent
//!   seed stations and two demo-floor ones (`all-icp`, `all-kdt-icp`,
//!   `gb-kdt-icp`; Anderson-accelerated, the default). gb-kdt-icp matches the
//!   building points on faces the previous station saw too
//!   (`WallModel::facing_faces`, `faces_seen`, `on_faces_among`, as the
//!   pipeline picks them);
//! - `scan_to_scan_clutter/*`: `all-kdt-icp` against `gb-kdt-icp` on the same
//!   scans of a bare and a cluttered site (`pipeline::site_clutter` with a
//!   hoarding, layout seed 1; 40 items as `plansight eval --clutter 40`, and
//!   160 at S7→S8): seed g→i, demo S5→S6 (the shell nearly closed) and S7→S8
//!   (closed shell, corridor). Building points are labelled from the plan as
//!   the pipeline labels them without a reflector fix
//!   (`WallModel::building_mask`, `LabelTolerance::PLAN`). The printed lines
//!   give the point counts, pairs, iterations and nearest-neighbour passes,
//!   and the errors. The seed pairs e→g, g→i, i→k also run in a room
//!   (`--room 2`: the paper's lab). Measured 2026-12-17 (session 6, voxel-
//!   downsampled clouds, one run: ±30–50 % host noise), all/gb: room 9.5
//!   (e→g), 3.1 (g→i), 5.8 (i→k); bare seed g→i 1.5, with 40 items 1.9;
//!   S5→S6 bare 1.5, 40 items 3.9 (gb-kdt-icp 106 mm off); S7→S8 bare 1.6,
//!   40 items 1.1, 160 items 0.91 (README "Accuracy and speed" has the
//!   table);
//! - `wall_model_build/*`: the lookup grid, once per scene state.
//! - `track_step/*`: one scan of a driving robot (`track::Tracker::step`:
//!   odometry prediction, the per-scan estimator on a `PreparedScene`, the
//!   information-form update) on the demo floor at S8 (corridor, shell
//!   closed), at 3,600 beams (0.1°) and 720 beams (0.5°).
//!
//! Run with `taskset -c 0 cargo bench --bench localize` (`--profile test`
//! gives opt-level 2 without rebuilding the release dependencies). Times are on-CPU time
//! of the bench thread (`CLOCK_THREAD_CPUTIME_ID`, see `support/cpu_time.rs`).

#[path = "support/cpu_time.rs"]
mod cpu_time;

use cpu_time::CpuTime;
use criterion::{BenchmarkGroup, Criterion, SamplingMode, criterion_group, criterion_main};
use plansight::geom::{Point, Pose, wrap_angle};
use plansight::landmarks::{ExtractParams, extract_reflectors, nominal_diameter};
use plansight::lidar::{Scan, SimParams, draw_true_pose, simulate_scan};
use plansight::localize::fusion::{CHI2_3DOF_999, Fusion, PoseEstimate, fuse_information};
use plansight::localize::icp::{
    LabelTolerance, NeighbourSearch, PointToLineParams, PointToPointParams, WallModel,
    locate_on_walls, register_points_to_points,
};
use plansight::localize::{LocalizeParams, locate_with_reflectors};
use plansight::pipeline::{
    ClutterParams, FACE_SEEN_POINTS, SiteClutter, StationParams, estimate_scan, site_clutter,
};
use plansight::sequence::{Project, Scene};
use plansight::visibility::SceneCaster;
use std::hint::black_box;
use std::time::Duration;

fn project(name: &str) -> Project {
    Project::load(format!("{}/tasks/{name}.toml", env!("CARGO_MANIFEST_DIR")))
        .expect("shipped task file loads")
}

/// One station: its scene, model, a simulated scan from a true pose near the plan,
/// and the face of each beam the prediction at the planned pose labels as a built wall.
struct Station {
    scene: Scene,
    model: WallModel,
    planned: Pose,
    truth: Pose,
    scan: Scan,
    wall_faces: Vec<Option<usize>>,
}

/// A station of the bare site (see [`station_in`]).
fn station(p: &Project, id: &str, seed: u64) -> Station {
    station_in(p, id, seed, None)
}

fn wall_params(p: &Project) -> PointToLineParams {
    PointToLineParams {
        sigma_m: p.lidar.range_sigma_m,
        ..Default::default()
    }
}

fn error_mm_mdeg(got: &Pose, truth: &Pose) -> (f64, f64) {
    (
        (got.translation.vector - truth.translation.vector).norm() * 1e3,
        wrap_angle(got.rotation.angle() - truth.rotation.angle()).to_degrees() * 1e3,
    )
}

/// Reflector fix + gb-model + fusion: the per-station work of `fused`.
fn locate_fused(p: &Project, s: &Station, extract: &ExtractParams) -> Result<Pose, String> {
    let dets = extract_reflectors(&s.scan, extract);
    let fix = locate_with_reflectors(
        &dets,
        &s.scene.reflectors,
        Some(&s.planned),
        &LocalizeParams::default(),
    );
    let walls = locate_on_walls(
        &s.model,
        &s.scan,
        &s.planned,
        p.lidar.intensity_threshold,
        &wall_params(p),
    )
    .map_err(|e| e.to_string())?;
    let w = PoseEstimate {
        pose: walls.pose,
        covariance: walls.covariance,
    };
    let (Some(pose), Some(covariance)) = (fix.pose, fix.covariance) else {
        return Ok(w.pose);
    };
    let r = PoseEstimate { pose, covariance };
    match fuse_information(&r, &w, CHI2_3DOF_999) {
        Fusion::Consistent { estimate, .. } => Ok(estimate.pose),
        Fusion::Inconsistent { d2 } => Err(format!(
            "inconsistent, d² = {d2:.1}: reflectors {:?} walls {:?}",
            r.pose, w.pose
        )),
    }
}

fn extract_params(p: &Project, scene: &Scene) -> ExtractParams {
    ExtractParams::from_lidar(
        &p.lidar,
        nominal_diameter(&scene.reflectors).unwrap_or(0.06),
    )
}

fn bench_gb_model(c: &mut Criterion<CpuTime>, seed: &Project, demo: &Project) {
    let mut g = c.benchmark_group("gb_model");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    let cases = [("g", seed), ("i", seed), ("k", seed)]
        .into_iter()
        .map(|(id, p)| (format!("seed_{id}"), p, station(p, id, 7)))
        .chain(
            ["S4", "S8", "final"]
                .into_iter()
                .map(|id| (format!("demo_{id}"), demo, station(demo, id, 7))),
        );
    for (name, p, s) in cases {
        let params = wall_params(p);
        let r = locate_on_walls(
            &s.model,
            &s.scan,
            &s.planned,
            p.lidar.intensity_threshold,
            &params,
        )
        .expect("walls in view");
        let (e, h) = error_mm_mdeg(&r.pose, &s.truth);
        eprintln!(
            "gb_model/{name}: {} beams, {} inliers, {} iterations, error {e:.2} mm {h:.1} mdeg",
            s.scan.len(),
            r.inliers,
            r.iterations
        );
        g.bench_function(&name, |b| {
            b.iter(|| {
                locate_on_walls(
                    &s.model,
                    black_box(&s.scan),
                    &s.planned,
                    p.lidar.intensity_threshold,
                    &params,
                )
            })
        });
    }
    g.finish();
}

fn bench_reflectors_and_fusion(c: &mut Criterion<CpuTime>, seed: &Project, demo: &Project) {
    let mut g = c.benchmark_group("reflectors");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    let s = station(seed, "b", 7);
    let extract = extract_params(seed, &s.scene);
    let fix = locate_with_reflectors(
        &extract_reflectors(&s.scan, &extract),
        &s.scene.reflectors,
        Some(&s.planned),
        &LocalizeParams::default(),
    );
    eprintln!(
        "reflectors/seed_b: {} used, status {:?}, error {:?}",
        fix.used.len(),
        fix.status,
        fix.pose.map(|p| error_mm_mdeg(&p, &s.truth))
    );
    g.bench_function("seed_b", |b| {
        b.iter(|| {
            let dets = extract_reflectors(black_box(&s.scan), &extract);
            locate_with_reflectors(
                &dets,
                &s.scene.reflectors,
                Some(&s.planned),
                &LocalizeParams::default(),
            )
        })
    });
    g.finish();

    let mut g = c.benchmark_group("full");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    // Seed e, g: condition 2 on 2,117 beams; demo S8: condition 2 (corridor
    // reflectors and walls) on 3,600 beams.
    for (name, p, id) in [
        ("seed_e", seed, "e"),
        ("seed_g", seed, "g"),
        ("demo_S8", demo, "S8"),
    ] {
        let s = station(p, id, 7);
        let extract = extract_params(p, &s.scene);
        // Timed either way: an inconsistent pair costs the same work.
        match locate_fused(p, &s, &extract) {
            Ok(fused) => eprintln!("full/{name}: error {:?}", error_mm_mdeg(&fused, &s.truth)),
            Err(e) => eprintln!("full/{name}: {e}"),
        }
        g.bench_function(name, |b| {
            b.iter(|| locate_fused(p, black_box(&s), &extract))
        });
    }
    g.finish();
}

/// Robot-frame points of the scan; only the predicted wall beams when `walls_only`.
fn points(s: &Station, walls_only: bool) -> Vec<Point> {
    (0..s.scan.len())
        .filter(|&i| !walls_only || s.wall_faces[i].is_some())
        .filter_map(|i| s.scan.point(i))
        .collect()
}

/// Times the point-to-point registration of `cur`'s scan onto `prev`'s (placed in
/// the world at its true pose), all points or building points only, and prints
/// the point counts, iterations and error.
fn bench_pair(
    g: &mut BenchmarkGroup<'_, CpuTime>,
    group: &str,
    name: &str,
    (prev, cur): (&Station, &Station),
    walls_only: bool,
    search: NeighbourSearch,
) {
    let target: Vec<Point> = points(prev, walls_only)
        .iter()
        .map(|q| prev.truth * q)
        .collect();
    // gb-kdt-icp's source, as the pipeline picks it: the building points on
    // faces the previous station saw too.
    let source = if walls_only {
        let facing = |s: &Station| s.model.facing_faces(&s.scan, &s.planned, &s.wall_faces);
        let seen = prev.model.faces_seen(&facing(prev), FACE_SEEN_POINTS);
        let old = cur.model.on_faces_among(&seen, &facing(cur));
        (0..cur.scan.len())
            .filter(|&i| old[i])
            .filter_map(|i| cur.scan.point(i))
            .collect()
    } else {
        points(cur, false)
    };
    let params = PointToPointParams {
        search,
        ..Default::default()
    };
    match register_points_to_points(&source, &target, &cur.planned, &params) {
        Ok(r) => {
            let (e, h) = error_mm_mdeg(&r.pose, &cur.truth);
            eprintln!(
                "{group}/{name}: {} → {} points, {} pairs, {} iterations ({} passes), error {e:.2} mm {h:.1} mdeg",
                source.len(),
                target.len(),
                r.pairs,
                r.iterations,
                r.searches
            );
        }
        Err(e) => eprintln!("{group}/{name}: {e}"),
    }
    g.bench_function(name, |b| {
        b.iter(|| register_points_to_points(black_box(&source), &target, &cur.planned, &params))
    });
}

fn bench_scan_to_scan(c: &mut Criterion<CpuTime>, seed: &Project, demo: &Project) {
    let mut g = c.benchmark_group("scan_to_scan");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    // The previous station's scan (placed in the world at its true pose) is the
    // target of the next one's. At the seed site only the plates and reflectors are
    // in view; on the demo floor, also the fixed structures.
    let pairs = [
        ("seed_g_i", station(seed, "g", 7), station(seed, "i", 8)),
        ("demo_S7_S8", station(demo, "S7", 7), station(demo, "S8", 8)),
    ];
    for (pair, prev, cur) in &pairs {
        for (method, search, walls_only) in [
            ("all_icp", NeighbourSearch::BruteForce, false),
            ("all_kdt_icp", NeighbourSearch::KdTree, false),
            ("gb_kdt_icp", NeighbourSearch::KdTree, true),
        ] {
            bench_pair(
                &mut g,
                "scan_to_scan",
                &format!("{pair}/{method}"),
                (prev, cur),
                walls_only,
                search,
            );
        }
    }
    g.finish();
}

/// A station of a site cluttered with `clutter` (none when `None`): the scan
/// sees the clutter, the labels come from the drawing at the planned pose
/// with the pipeline's range check.
fn station_in(p: &Project, id: &str, seed: u64, clutter: Option<&SiteClutter>) -> Station {
    let k = p.task_index(id).expect("station exists");
    let scene = p.scene_at(k);
    let mut as_built = scene.clone();
    if let Some(c) = clutter {
        c.add_to_scene(&mut as_built);
    }
    let planned = p.tasks[k].planned;
    let truth = draw_true_pose(&planned, 0.03, 1f64.to_radians(), seed);
    let scan = simulate_scan(
        &SceneCaster::new(&as_built),
        &truth,
        &p.lidar,
        &SimParams::default(),
        seed,
    )
    .scan;
    let model = WallModel::new(&scene, true, &[], 0.3);
    let wall_faces = model.building_faces(
        &scan,
        &planned,
        p.lidar.intensity_threshold,
        &LabelTolerance::PLAN,
    );
    Station {
        model,
        scene,
        planned,
        truth,
        scan,
        wall_faces,
    }
}

fn bench_scan_to_scan_clutter(c: &mut Criterion<CpuTime>, seed: &Project, demo: &Project) {
    let mut g = c.benchmark_group("scan_to_scan_clutter");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    // (pair, project, previous, current, clutter items: 0 = the bare site,
    // room: a hoarding this far outside the site, metres).
    let cases = [
        ("seed_e_g", seed, "e", "g", 0, Some(2.0)),
        ("seed_g_i", seed, "g", "i", 0, None),
        ("seed_g_i", seed, "g", "i", 0, Some(2.0)),
        ("seed_i_k", seed, "i", "k", 0, Some(2.0)),
        ("seed_g_i", seed, "g", "i", 40, None),
        ("demo_S5_S6", demo, "S5", "S6", 0, None),
        ("demo_S5_S6", demo, "S5", "S6", 40, None),
        ("demo_S7_S8", demo, "S7", "S8", 0, None),
        ("demo_S7_S8", demo, "S7", "S8", 40, None),
        ("demo_S7_S8", demo, "S7", "S8", 160, None),
    ];
    for (pair, p, a, b, items, room) in cases {
        let mut layout = ClutterParams::new(items, 1);
        if let Some(m) = room {
            layout.fence = true;
            layout.fence_margin_m = m;
        }
        let clutter = site_clutter(p, &layout);
        let scene = match (items, room) {
            (0, None) => "bare".to_string(),
            (0, Some(m)) => format!("room{m}"),
            (n, _) => format!("clutter{n}"),
        };
        let clutter = (items > 0 || room.is_some()).then_some(&clutter);
        let (prev, cur) = (station_in(p, a, 7, clutter), station_in(p, b, 8, clutter));
        let (all, building) = (points(&cur, false).len(), points(&cur, true).len());
        eprintln!(
            "scan_to_scan_clutter/{pair}_{scene}: {} of {} items placed; {building} of {all} returns are building points ({:.1} %)",
            clutter.map_or(0, |c| c.items.len()),
            items,
            100.0 * building as f64 / all.max(1) as f64
        );
        for (method, walls_only) in [("all_kdt_icp", false), ("gb_kdt_icp", true)] {
            let name = format!("{pair}_{scene}/{method}");
            bench_pair(
                &mut g,
                "scan_to_scan_clutter",
                &name,
                (&prev, &cur),
                walls_only,
                NeighbourSearch::KdTree,
            );
        }
    }
    g.finish();
}

fn bench_model_build(c: &mut Criterion<CpuTime>, seed: &Project, demo: &Project) {
    let mut g = c.benchmark_group("wall_model_build");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    for (name, p) in [("seed_final", seed), ("demo_final", demo)] {
        let scene = p.scene_at(p.tasks.len() - 1);
        g.bench_function(name, |b| {
            b.iter(|| WallModel::new(black_box(&scene), true, &[], 0.3))
        });
    }
    g.finish();
}

fn bench(c: &mut Criterion<CpuTime>) {
    let (seed, demo) = (project("seed-site"), project("demo-floor"));
    bench_gb_model(c, &seed, &demo);
    bench_reflectors_and_fusion(c, &seed, &demo);
    bench_scan_to_scan(c, &seed, &demo);
    bench_scan_to_scan_clutter(c, &seed, &demo);
    bench_model_build(c, &seed, &demo);
    bench_estimate_scan(c, &seed, &demo);
    bench_track_step(c, &demo);
}

/// The tracker's step at scan rate: a robot standing at demo S8, one scan
/// after another (each its own noise), odometry reporting no motion.
fn bench_track_step(c: &mut Criterion<CpuTime>, demo: &Project) {
    use plansight::track::{TrackParams, Tracker};
    let mut g = c.benchmark_group("track_step");
    g.sample_size(30)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    for (name, res) in [("demo_S8_3600", 0.1), ("demo_S8_720", 0.5)] {
        let mut p = demo.clone();
        p.lidar.angular_resolution_deg = res;
        let k = p.task_index("S8").expect("S8");
        let truth = draw_true_pose(&p.tasks[k].planned, 0.005, 0.2f64.to_radians(), 3);
        let caster = SceneCaster::new(&p.scene_at(k));
        let scans: Vec<Scan> = (0..16)
            .map(|i| simulate_scan(&caster, &truth, &p.lidar, &SimParams::default(), i).scan)
            .collect();
        let mut tracker = Tracker::new(&p, TrackParams::new(&p), &truth, (0.01, 0.01));
        let odom = Pose::identity();
        let mut t = 0.0;
        let first = tracker
            .step(t, &scans[0], Some(&odom), k)
            .expect("a scan of the model's size");
        eprintln!(
            "track_step/{name}: {} beams, {:?} {:?}",
            scans[0].len(),
            first.status,
            first.reasons
        );
        let mut i = 0;
        g.bench_function(name, |b| {
            b.iter(|| {
                t += 0.1;
                i += 1;
                tracker.step(t, black_box(&scans[i % scans.len()]), Some(&odom), k)
            })
        });
    }
    g.finish();
}

/// The per-scan estimator that run, locate and eval call: reflectors, the
/// station's lookup grid, gb-model, the fusion and the scan check.
fn bench_estimate_scan(c: &mut Criterion<CpuTime>, seed: &Project, demo: &Project) {
    let mut g = c.benchmark_group("estimate_scan");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    for (name, p, id) in [
        ("seed_e", seed, "e"),
        ("seed_g", seed, "g"),
        ("demo_S8", demo, "S8"),
    ] {
        let s = station(p, id, 7);
        let params = StationParams::new(&p.lidar, &p.tolerance);
        let est = estimate_scan(&s.scene, &[], &s.scan, &s.planned, &p.lidar, &params);
        eprintln!("estimate_scan/{name}: {:?}, {:?}", est.status, est.concerns);
        g.bench_function(name, |b| {
            b.iter(|| {
                estimate_scan(
                    &s.scene,
                    &[],
                    black_box(&s.scan),
                    &s.planned,
                    &p.lidar,
                    &params,
                )
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().with_measurement(CpuTime);
    targets = bench
}
criterion_main!(benches);
