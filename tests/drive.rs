//! The simulated drive (issue 17, item 7): odometry errors as configured,
//! true motion within the speed and turn-rate limits, stations.csv times in
//! the stops, the scene changing when each task's walls go up, the bag read
//! back as simulated, and `simulate --drive` on the shipped demo floor.

use plansight::geom::{Pose, wrap_angle};
use plansight::lidar::bag::read_bag_with_odometry;
use plansight::lidar::drive::{Drive, DriveBagTopics, DriveParams, OdomErrorModel, simulate_drive};
use plansight::lidar::stations::{StopParams, detect_stops, median_range_change};
use plansight::sequence::Project;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The demo floor with a 1° lidar (360 beams): the drive's timeline does
/// not depend on the beam count, and scans are 10× cheaper.
fn coarse_demo(dir: &Path) -> Project {
    let text = std::fs::read_to_string(root().join("tasks/demo-floor.toml")).unwrap();
    let plan = root().join("plans/demo-floor.dxf");
    let text = text
        .replace(
            "\"../plans/demo-floor.dxf\"",
            &format!("{:?}", plan.display().to_string()),
        )
        .replace(
            "angular_resolution_deg = 0.1 ",
            "angular_resolution_deg = 1.0 ",
        );
    let p = dir.join("demo-coarse.toml");
    std::fs::write(&p, text).unwrap();
    let project = Project::load(&p).unwrap();
    assert_eq!(project.lidar.beam_count(), 360);
    project
}

fn drive(project: &Project, params: &DriveParams, seed: u64) -> Drive {
    simulate_drive(project, params, seed).unwrap()
}

/// The increment `a⁻¹ b` as (distance, dx, dy, dθ).
fn increment(a: &Pose, b: &Pose) -> (f64, f64, f64, f64) {
    let d = a.inverse() * b;
    let (x, y) = (d.translation.x, d.translation.y);
    (x.hypot(y), x, y, d.rotation.angle())
}

#[test]
fn odometry_errors_match_the_configured_scale_and_drift() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    let model = OdomErrorModel::default();
    let (mut true_m, mut odom_m, mut excess_rad, mut turned_rad) = (0.0, 0.0, 0.0, 0.0);
    for seed in 1..=4 {
        let d = drive(&project, &DriveParams::default(), seed);
        assert!(d.notes.is_empty(), "{:?}", d.notes);
        // Odometry runs at 20 Hz, scans at 10 Hz: sample 2i is at scan i.
        for i in 1..d.len() {
            let (o0, o1) = (&d.odometry[2 * i - 2], &d.odometry[2 * i]);
            assert_eq!(o1.stamp, d.truth[i].0);
            let (dt, ..) = increment(&d.truth[i - 1].1, &d.truth[i].1);
            let (_, _, _, th_true) = increment(&d.truth[i - 1].1, &d.truth[i].1);
            let (dm, _, _, th_odom) = increment(&o0.pose, &o1.pose);
            true_m += dt;
            odom_m += dm;
            excess_rad += wrap_angle(th_odom - th_true);
            turned_rad += th_true.abs();
        }
    }
    // Scale: noise 2 mm/√m over ~340 m is ~4 cm, i.e. ~1e-4 relative.
    let scale = odom_m / true_m - 1.0;
    assert!((scale - model.scale_error).abs() < 1e-3, "scale {scale}");
    // Drift per metre, against 4σ of the rotation noise summed over the drives.
    let drift = excess_rad / true_m;
    let sigma = (model.noise_rad_per_sqrt_rad.powi(2) * turned_rad
        + model.noise_rad_per_sqrt_m.powi(2) * true_m)
        .sqrt()
        / true_m;
    let want = model.drift_deg_per_m.to_radians();
    assert!(
        (drift - want).abs() < 4.0 * sigma,
        "drift {:.4}°/m, want {:.4} ± {:.4}",
        drift.to_degrees(),
        want.to_degrees(),
        4.0 * sigma.to_degrees()
    );
    assert!(true_m > 200.0, "{true_m}");
}

#[test]
fn perfect_odometry_is_the_truth_seen_from_the_start() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    let params = DriveParams {
        odometry: OdomErrorModel::perfect(),
        ..DriveParams::default()
    };
    let d = drive(&project, &params, 7);
    let start = d.truth[0].1;
    for i in 0..d.len() {
        let o = &d.odometry[2 * i];
        let want = start.inverse() * d.truth[i].1;
        assert!((o.pose.translation.vector - want.translation.vector).norm() < 1e-9);
        assert!(wrap_angle(o.pose.rotation.angle() - want.rotation.angle()).abs() < 1e-9);
    }
    // With the default errors the end is well off (1.5 % of ~80 m, drift).
    let e = drive(&project, &DriveParams::default(), 7);
    let o = start * e.odometry.last().unwrap().pose;
    let t = e.truth.last().unwrap().1;
    assert!((o.translation.vector - t.translation.vector).norm() > 0.3);
}

#[test]
fn truth_keeps_the_speed_and_turn_rate_and_stops_are_still() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    let params = DriveParams::default();
    let d = drive(&project, &params, 3);
    let w = params.turn_rate_deg_s.to_radians();
    for p in d.truth.windows(2) {
        let dt = p[1].0 - p[0].0;
        assert!((dt - 0.1).abs() < 1e-6);
        let (dist, _, _, dth) = increment(&p[0].1, &p[1].1);
        assert!(
            dist <= params.speed_mps * dt * (1.0 + 1e-6),
            "{dist} m in {dt} s"
        );
        assert!(dth.abs() <= w * dt * (1.0 + 1e-6), "{dth} rad in {dt} s");
    }
    // Task order, stops of stop_s at the drawn stop poses.
    assert_eq!(d.stops.len(), project.tasks.len());
    for (k, s) in d.stops.iter().enumerate() {
        assert_eq!(s.task_id, project.tasks[k].id);
        assert!((s.end - s.start - params.stop_s).abs() < 1e-9);
        for (t, p) in d.truth.iter().filter(|(t, _)| *t >= s.start && *t <= s.end) {
            assert_eq!(*p, s.pose, "moved at {t} during stop {k}");
        }
        let off = (s.pose.translation.vector - project.tasks[k].planned.translation.vector).norm();
        assert!(off <= project.tolerance.position_mm / 2000.0 + 1e-12);
    }
    assert!(d.stops.windows(2).all(|s| s[1].start > s[0].end));
}

#[test]
fn legs_keep_clear_of_what_stands() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    let params = DriveParams::default();
    let d = drive(&project, &params, 6);
    let mut closest = f64::INFINITY;
    let mut last_step = usize::MAX;
    let mut segs = Vec::new();
    for (i, (t, p)) in d.truth.iter().enumerate() {
        if d.stops
            .iter()
            .any(|s| *t >= s.start - 2.0 && *t <= s.end + 2.0)
        {
            continue; // near a station the robot may stand close to a wall
        }
        if d.scene_step[i] != last_step {
            last_step = d.scene_step[i];
            let scene = project.scene_at(last_step);
            segs = scene
                .walls
                .iter()
                .map(|w| &w.geometry)
                .chain(scene.fixed.iter().map(|f| &f.geometry))
                .flat_map(|g| g.segments())
                .collect();
        }
        let at = plansight::geom::Point::from(p.translation.vector);
        let dist = segs
            .iter()
            .map(|s| s.distance(&at))
            .fold(f64::INFINITY, f64::min);
        closest = closest.min(dist);
    }
    // The route keeps 0.3 m (0.8 × that after pulling the grid path taut).
    assert!(
        closest >= 0.8 * params.clearance_m - 1e-9,
        "{closest} m from a wall"
    );
}

#[test]
fn a_kidnap_moves_the_scans_not_the_odometry() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    let mut d = drive(&project, &DriveParams::default(), 8);
    let odom = d.odometry.clone();
    let (i, t) = (100, d.truth[100].0);
    let before = d.truth[i].1;
    d.kidnap(t, &plansight::geom::pose(2.0, 0.0, 0.0));
    assert!((d.truth[i].1.translation.x - before.translation.x - 2.0).abs() < 1e-12);
    assert_eq!(
        d.truth[i - 1].1,
        drive(&project, &DriveParams::default(), 8).truth[i - 1].1
    );
    assert_eq!(d.odometry, odom);
}

#[test]
fn stations_csv_times_fall_in_the_stops_before_the_walls_go_up() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    let d = drive(&project, &DriveParams::default(), 5);
    let stamps: Vec<f64> = d.truth.iter().map(|t| t.0).collect();
    for (k, (row, stop)) in d.stations.iter().zip(&d.stops).enumerate() {
        assert_eq!(row.task_id, project.tasks[k].id);
        assert!(
            row.time > stop.start && row.time < stop.walls_at,
            "{row:?} {stop:?}"
        );
        // The scan `run --bag --stations` takes: the last at or before the time.
        let i = stamps.partition_point(|&t| t <= row.time) - 1;
        assert_eq!(
            d.scene_step[i], k,
            "task {k}: the walls of task {k} are not up yet"
        );
        // It and its neighbours half a second either way stand at the stop.
        for j in i - 5..=i + 5 {
            assert_eq!(d.truth[j].1, stop.pose);
        }
        let (a, b) = (d.scan(i - 5), d.scan(i));
        let change = median_range_change(&a, &b).unwrap();
        assert!(change < 0.02, "task {k}: {change} m between still scans");
    }
}

#[test]
fn the_scene_changes_when_each_tasks_walls_go_up() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    let d = drive(&project, &DriveParams::default(), 2);
    assert!(
        d.scene_step
            .windows(2)
            .all(|w| w[1] == w[0] || w[1] == w[0] + 1)
    );
    assert_eq!(d.scene_step[0], 0);
    assert_eq!(*d.scene_step.last().unwrap(), project.tasks.len());
    for (k, s) in d.stops.iter().enumerate() {
        let first = d.scene_step.iter().position(|&x| x == k + 1).unwrap();
        assert!(d.truth[first].0 >= s.walls_at && d.truth[first - 1].0 < s.walls_at);
        assert_eq!(
            d.truth[first].1, s.pose,
            "walls of task {k} go up during its stop"
        );
        // Where the task builds walls, the same pose sees them afterwards:
        // scans from the stop pose on both sides of the change differ.
        if !project.tasks[k].build.is_empty() {
            let before = d.scan(first - 1);
            let after = d.scan(first);
            let changed = before
                .ranges
                .iter()
                .zip(&after.ranges)
                .filter(|(a, b)| a.is_nan() != b.is_nan() || (*a - *b).abs() >= 0.05)
                .count();
            assert!(changed > 0, "task {k}: nothing new in view");
        }
    }
}

#[test]
fn bag_reads_back_as_simulated() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    let params = DriveParams {
        stop_s: 2.0,
        speed_mps: 1.0,
        ..DriveParams::default()
    };
    let d = drive(&project, &params, 11);
    let bag = tmp.path().join("drive");
    let written = d.write_bag(&bag, &DriveBagTopics::default()).unwrap();
    assert_eq!(written.messages as usize, d.len() + d.odometry.len());
    let rec = read_bag_with_odometry(&bag, Some("/scan"), Some("/odom")).unwrap();
    let scans = d.scans();
    assert_eq!(rec.scans.scans.len(), scans.len());
    for ((t, s), (t2, s2)) in scans.iter().zip(&rec.scans.scans) {
        assert!((t - t2).abs() < 1e-6);
        for (a, b) in s.ranges.iter().zip(&s2.ranges) {
            assert!(a.is_nan() && b.is_nan() || (a - b).abs() < 1e-5, "{a} {b}");
        }
    }
    let od = rec.odometry.unwrap();
    assert_eq!(
        (od.frame_id.as_str(), od.child_frame_id.as_str()),
        ("odom", "base_link")
    );
    assert_eq!(od.samples.len(), d.odometry.len());
    for (a, b) in d.odometry.iter().zip(&od.samples) {
        assert!((a.stamp - b.stamp).abs() < 1e-6);
        assert!((a.pose.translation.vector - b.pose.translation.vector).norm() < 1e-12);
        assert!(wrap_angle(a.pose.rotation.angle() - b.pose.rotation.angle()).abs() < 1e-12);
        assert_eq!(a.velocity, b.velocity);
    }
}

#[test]
fn bad_drive_parameters_are_errors_naming_them() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    for (p, key) in [
        (
            DriveParams {
                speed_mps: 0.0,
                ..Default::default()
            },
            "speed_mps",
        ),
        (
            DriveParams {
                rate_hz: f64::NAN,
                ..Default::default()
            },
            "rate_hz",
        ),
        (
            DriveParams {
                stop_s: 0.1,
                ..Default::default()
            },
            "stop_s",
        ),
        (
            DriveParams {
                walls_appear_at: 0.2,
                ..Default::default()
            },
            "walls_appear_at",
        ),
    ] {
        let e = simulate_drive(&project, &p, 1).unwrap_err().to_string();
        assert!(e.contains(key), "{e}");
    }
    let mut p = DriveParams::default();
    p.odometry.scale_error = -1.5;
    let e = simulate_drive(&project, &p, 1).unwrap_err().to_string();
    assert!(e.contains("scale_error"), "{e}");
}

fn plansight(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(args)
        .output()
        .unwrap()
}

/// The verdict column of `run`'s table.
fn verdicts(out: &std::process::Output) -> Vec<String> {
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .skip_while(|l| !l.starts_with("task "))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().nth(3).unwrap_or("").to_owned())
        .collect()
}

#[test]
fn demo_floor_driven_gives_the_verdicts_of_the_stops() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    let tasks = root().join("tasks/demo-floor.toml");
    let (tasks, out_s) = (tasks.to_str().unwrap(), out.to_str().unwrap());
    let o = plansight(&["simulate", tasks, "--drive", "--out", out_s, "--seed", "4"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "drive/metadata.yaml",
        "drive/drive_0.mcap",
        "stations.csv",
        "truth.tum",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let tum = std::fs::read_to_string(out.join("truth.tum")).unwrap();
    let row: Vec<f64> = tum
        .lines()
        .nth(1)
        .unwrap()
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(row.len(), 8);
    assert!((row[6].powi(2) + row[7].powi(2) - 1.0).abs() < 1e-6);
    // Written again over the old bag: replaced, not refused.
    let o = plansight(&["simulate", tasks, "--drive", "--out", out_s, "--seed", "4"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let bag = out.join("drive");
    let stations = out.join("stations.csv");
    let driven = plansight(&[
        "run",
        tasks,
        "--bag",
        bag.to_str().unwrap(),
        "--stations",
        stations.to_str().unwrap(),
        "--out",
        tmp.path().join("a").to_str().unwrap(),
    ]);
    let stops = plansight(&[
        "run",
        tasks,
        "--seed",
        "4",
        "--out",
        tmp.path().join("b").to_str().unwrap(),
    ]);
    let (a, b) = (verdicts(&driven), verdicts(&stops));
    assert_eq!(a.len(), 12, "{}", String::from_utf8_lossy(&driven.stdout));
    assert_eq!(a, b);
}

#[test]
fn drive_flags_need_drive_and_bad_values_exit_2() {
    let tasks = root().join("tasks/demo-floor.toml");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().to_str().unwrap();
    let o = plansight(&[
        "simulate",
        tasks.to_str().unwrap(),
        "--out",
        out,
        "--rate-hz",
        "5",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--drive"));
    let o = plansight(&[
        "simulate",
        tasks.to_str().unwrap(),
        "--drive",
        "--out",
        out,
        "--speed-mps",
        "-1",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("speed_mps"));
}

/// Stop detection (`run --bag` without `--stations`) on a drive, for the
/// record: every real stop is found, but driving along a wall keeps most
/// beams' ranges the same (false stops on long legs), and walls going up
/// near the robot can cut a stop short. A drive needs its stations.csv, or
/// stop detection from odometry (the robot's wheels stand still).
#[test]
fn stop_detection_on_a_drive_finds_every_stop() {
    let tmp = tempfile::tempdir().unwrap();
    let project = coarse_demo(tmp.path());
    let d = drive(&project, &DriveParams::default(), 1);
    let stops = detect_stops(&d.scans(), &StopParams::default());
    let overlaps = |k: &plansight::lidar::drive::DriveStop| {
        stops
            .iter()
            .any(|s| s.start_s < k.walls_at && s.end_s > k.start)
    };
    for k in &d.stops {
        assert!(overlaps(k), "stop of {} not detected", k.task_id);
    }
    let real = stops
        .iter()
        .filter(|s| {
            d.stops
                .iter()
                .any(|k| s.start_s < k.end + 0.1 && s.end_s > k.start)
        })
        .count();
    eprintln!(
        "{} stops detected ({} overlapping the {} real ones)",
        stops.len(),
        real,
        d.stops.len()
    );
}
