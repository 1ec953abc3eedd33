//! `[lidar] mount` (issue 17, item 4): a lidar off the robot's reference
//! point. Scans are simulated from the lidar, every pose reported is the
//! robot's; a project that ignores the mount is off by the mount.

use plansight::geom::{Pose, PoseXYT, pose, wrap_angle};
use plansight::lidar::{Mount, Scan, ScanSource};
use plansight::locate::{LocateRequest, locate};
use plansight::pipeline::Method;
use plansight::pipeline::{Runner, StationParams, estimate_scan};
use plansight::sequence::Project;
use plansight::verify::Verdict;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

const MOUNT: &str = "mount = { x_m = 0.08, y_m = 0.03, heading_deg = 2.0 }";

fn mount() -> Mount {
    Mount {
        x_m: 0.08,
        y_m: 0.03,
        heading_deg: 2.0,
    }
}

/// The demo floor in `dir` (plan path absolute), with `lidar_extra` added to
/// `[lidar]` and the beam resolution `res` (degrees).
fn demo(dir: &Path, name: &str, lidar_extra: &str, res: &str) -> Result<Project, String> {
    let text = std::fs::read_to_string(root().join("tasks/demo-floor.toml")).unwrap();
    let plan = root().join("plans/demo-floor.dxf");
    let text = text
        .replace(
            "\"../plans/demo-floor.dxf\"",
            &format!("{:?}", plan.display().to_string()),
        )
        .replace(
            "angular_resolution_deg = 0.1 ",
            &format!("angular_resolution_deg = {res}\n{lidar_extra}\n"),
        );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    Project::load(&p).map_err(|e| e.to_string())
}

/// Position (mm) and heading (°) of `p` against `truth`.
fn error(p: &PoseXYT, truth: &Pose) -> (f64, f64) {
    let d = (p.x - truth.translation.x).hypot(p.y - truth.translation.y);
    (
        d * 1000.0,
        wrap_angle(p.theta - truth.rotation.angle()).to_degrees(),
    )
}

struct Stations {
    /// Worst position error per method (mm), in method order.
    methods: Vec<(String, f64)>,
    scans: Vec<Scan>,
    truth: Vec<Pose>,
    errors_mm: Vec<f64>,
    verdicts: Vec<Verdict>,
}

/// Every station of `project`, simulated (seed 5) and localized.
fn run(project: &Project) -> Stations {
    let source = ScanSource::simulated(0.005, 0.25f64.to_radians());
    let mut runner = Runner::new(project, source, 5);
    let mut out = Stations {
        methods: Vec::new(),
        scans: Vec::new(),
        truth: Vec::new(),
        errors_mm: Vec::new(),
        verdicts: Vec::new(),
    };
    for k in 0..project.tasks.len() {
        let (scan, truth) = runner.scan_at(k).unwrap();
        let r = runner.step(k).unwrap();
        let truth = truth.unwrap();
        // The record's truth is the robot's, as is its estimate.
        assert_eq!(PoseXYT::from(&truth), r.truth.as_ref().unwrap().pose);
        out.errors_mm
            .push(r.estimate.map_or(f64::INFINITY, |e| error(&e, &truth).0));
        out.verdicts.push(r.verdict);
        for m in &r.methods {
            let e = m.error_to_truth.map_or(0.0, |e| e[0] * 1000.0);
            match out.methods.iter_mut().find(|(n, _)| *n == m.method) {
                Some((_, w)) => *w = w.max(e),
                None => out.methods.push((m.method.clone(), e)),
            }
        }
        out.scans.push(scan);
        out.truth.push(truth);
    }
    out
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, f64::max)
}

#[test]
fn a_mounted_lidar_localizes_the_robot_and_ignoring_the_mount_is_off_by_it() {
    let tmp = tempfile::tempdir().unwrap();
    let plain = demo(tmp.path(), "plain.toml", "", "0.1 ").unwrap();
    let mounted = demo(tmp.path(), "mounted.toml", MOUNT, "0.1 ").unwrap();
    assert_eq!(mounted.lidar.mount, mount());
    assert!(plain.lidar.mount.is_zero());

    let a = run(&plain);
    let b = run(&mounted);
    eprintln!(
        "fused error, robot's reference point: unmounted max {:.2} mm, mean {:.2}; mounted (0.08, 0.03, 2°) max {:.2} mm, mean {:.2}",
        max(&a.errors_mm),
        a.errors_mm.iter().sum::<f64>() / a.errors_mm.len() as f64,
        max(&b.errors_mm),
        b.errors_mm.iter().sum::<f64>() / b.errors_mm.len() as f64,
    );
    assert_eq!(a.verdicts, vec![Verdict::Pass; plain.tasks.len()]);
    assert_eq!(b.verdicts, vec![Verdict::Pass; mounted.tasks.len()]);
    assert!(max(&b.errors_mm) <= max(&a.errors_mm) * 1.5 + 0.5);
    // Every method's record is the robot's: the scan-to-scan methods relate
    // two lidar poses, their results are converted like the rest.
    for ((name, ea), (nb, eb)) in a.methods.iter().zip(&b.methods) {
        assert_eq!(name, nb);
        eprintln!("  {name}: worst {ea:.2} mm unmounted, {eb:.2} mm mounted");
        assert!(*eb <= ea * 2.0 + 2.0, "{name}: {eb:.2} mm vs {ea:.2} mm");
    }

    // `locate` on the same scans: the robot's pose, and the reflectors placed
    // by the lidar's (their residuals stay at the noise).
    for k in [0, 5] {
        let req = LocateRequest {
            task: k,
            scan: &b.scans[k],
            previous_scan: None,
            prior: None,
            method: Method::Fused,
        };
        let l = locate(&mounted, &req).unwrap();
        let (d, th) = error(&l.pose.unwrap(), &b.truth[k]);
        assert!(
            d < 3.0 && th.abs() < 0.05,
            "locate task {k}: {d:.2} mm {th:.3}°"
        );
        let unmounted = locate(
            &plain,
            &LocateRequest {
                scan: &a.scans[k],
                ..req
            },
        )
        .unwrap();
        let worst = |l: &plansight::locate::Located| {
            (l.reflectors.iter()).fold(0.0f64, |w, r| w.max(r.residual * 1000.0))
        };
        let (wa, wb) = (worst(&unmounted), worst(&l));
        eprintln!(
            "locate task {k}: worst reflector residual {wa:.2} mm unmounted, {wb:.2} mm mounted"
        );
        // Placed by the robot's pose instead, they would be ~85 mm off.
        assert!(!l.reflectors.is_empty() && wb <= wa * 2.0 + 3.0);
    }

    // The mounted scans read by a project that puts the lidar at the
    // reference point: the estimate is the lidar's pose, off the robot's by
    // the mount (85 mm, 2°).
    let params = StationParams::new(&plain.lidar, &plain.tolerance);
    let m = mount().robot_from_lidar();
    for k in 0..plain.tasks.len() {
        let scene = plain.scene_at(k);
        let prior = plain.tasks[k].planned;
        let est = estimate_scan(&scene, &[], &b.scans[k], &prior, &plain.lidar, &params);
        let e = PoseXYT::from(&est.estimate.as_ref().expect("a pose").pose);
        let (d_robot, th_robot) = error(&e, &b.truth[k]);
        let (d_lidar, th_lidar) = error(&e, &(b.truth[k] * m));
        if k == 0 {
            eprintln!(
                "without the mount: {d_robot:.1} mm, {th_robot:.3}° off the robot; {d_lidar:.2} mm, {th_lidar:.4}° off its lidar"
            );
        }
        assert!((d_robot - 85.4).abs() < 3.0, "task {k}: {d_robot:.1} mm");
        assert!((th_robot - 2.0).abs() < 0.05, "task {k}: {th_robot:.3}°");
        assert!(d_lidar < 3.0 && th_lidar.abs() < 0.05, "task {k}");
    }
}

#[test]
fn the_estimate_is_the_lidars_converted_pose_and_covariance() {
    let tmp = tempfile::tempdir().unwrap();
    let p = demo(tmp.path(), "mounted.toml", MOUNT, "0.1 ").unwrap();
    let source = ScanSource::simulated(0.005, 0.0);
    let runner = Runner::new(&p, source, 9);
    let (scan, truth) = runner.scan_at(0).unwrap();
    let params = StationParams::new(&p.lidar, &p.tolerance);
    let planned = p.tasks[0].planned;
    let est = estimate_scan(&p.scene_at(0), &[], &scan, &planned, &p.lidar, &params);
    let (robot, lidar) = (est.estimate.unwrap(), est.lidar_estimate.unwrap());
    let back = p.lidar.lidar_pose(&robot.pose);
    assert!((back.translation.vector - lidar.pose.translation.vector).norm() < 1e-12);
    let j = p.lidar.mount.robot_jacobian(&lidar.pose);
    assert!((robot.covariance - j * lidar.covariance * j.transpose()).norm() < 1e-18);
    let (d, _) = error(&PoseXYT::from(&robot.pose), &truth.unwrap());
    assert!(d < 3.0, "{d} mm");
    // Heading uncertainty reaches the robot's position through the lever arm.
    assert!(robot.covariance[(0, 2)] != lidar.covariance[(0, 2)]);
    // J itself is checked against central differences in lidar::mount's tests.
}

#[test]
fn a_drive_with_a_mounted_lidar_is_tracked_within_millimetres() {
    use plansight::lidar::drive::{DriveParams, simulate_drive};
    use plansight::track::{SceneSchedule, TrackParams, Tracker, track_scans};
    let tmp = tempfile::tempdir().unwrap();
    let mut worst = Vec::new();
    for (name, extra) in [("plain.toml", ""), ("mounted.toml", MOUNT)] {
        let p = demo(tmp.path(), name, extra, "0.5").unwrap();
        let drive = simulate_drive(&p, &DriveParams::default(), 2).unwrap();
        let schedule = SceneSchedule::from_stations(&p, &drive.stations).unwrap();
        let mut tracker = Tracker::new(&p, TrackParams::new(&p), &p.tasks[0].planned, (0.3, 0.1));
        let n = 400.min(drive.len());
        let points = track_scans(
            &mut tracker,
            drive.scans_in(0..n),
            Some(&drive.odometry),
            &schedule,
            |_| {},
        )
        .unwrap();
        let mut e: Vec<f64> = (points.iter().zip(&drive.truth))
            .filter_map(|(q, (_, t))| q.pose.map(|q| error(&q, t).0))
            .collect();
        assert_eq!(e.len(), n, "{name}: a pose at every scan");
        e.sort_by(f64::total_cmp);
        let moved = drive.truth[..n]
            .windows(2)
            .map(|w| (w[1].1.translation.vector - w[0].1.translation.vector).norm())
            .sum::<f64>();
        eprintln!(
            "{name}: {n} scans over {moved:.1} m, position median {:.2} p95 {:.2} max {:.2} mm",
            e[n / 2],
            e[n * 95 / 100],
            e[n - 1]
        );
        assert!(moved > 5.0, "{moved} m");
        worst.push(e[n - 1]);
        assert!(e[n / 2] <= 3.0 && e[n - 1] <= 10.0, "{name}");
    }
    assert!(worst[1] <= worst[0] * 2.0 + 2.0, "{worst:?}");
}

#[test]
fn a_bad_mount_is_an_error_naming_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    for (extra, key) in [
        ("mount = { x_m = nan }", "x_m"),
        ("mount = { x_m = 0.0, y_m = 10.0 }", "y_m"),
        ("mount = { heading_deg = inf }", "heading_deg"),
        ("mount = { x_mm = 80.0 }", "x_mm"),
    ] {
        let e = demo(tmp.path(), "bad.toml", extra, "1.0 ").unwrap_err();
        assert!(e.contains(key), "{extra}: {e}");
        // An unknown key: the parser names it, where it is, and the keys there are.
        if key == "x_mm" {
            assert!(e.contains("bad.toml:") && e.contains("`x_m`"), "{e}");
        } else {
            assert!(e.contains("[lidar] mount"), "{extra}: {e}");
        }
    }
}

#[test]
fn predict_sees_from_the_lidar_and_reports_the_robot() {
    use plansight::visibility::{SceneCaster, predict};
    let tmp = tempfile::tempdir().unwrap();
    let plain = demo(tmp.path(), "plain.toml", "", "0.25").unwrap();
    // A lidar 3 m ahead of the reference point sees what a robot 3 m ahead would.
    let far = demo(tmp.path(), "far.toml", "mount = { x_m = 3.0 }", "0.25").unwrap();
    let scene = plain.scene_at(0);
    let caster = SceneCaster::new(&scene);
    let at = plain.tasks[0].planned;
    let ahead = at * pose(3.0, 0.0, 0.0);
    let p = predict(&scene, &caster, &at, &far.lidar);
    assert_eq!(p.pose, at);
    let q = predict(&scene, &caster, &ahead, &plain.lidar);
    assert_eq!(p.reflectors, q.reflectors);
    assert_eq!(p.walls, q.walls);
    assert_ne!(
        predict(&scene, &caster, &at, &plain.lidar).reflectors,
        q.reflectors
    );
}

#[test]
fn check_predicts_from_the_lidar_and_the_accuracy_is_the_robots() {
    use plansight::check::StationModel;
    let tmp = tempfile::tempdir().unwrap();
    let plain = demo(tmp.path(), "plain.toml", "", "0.25").unwrap();
    let far = demo(tmp.path(), "far.toml", "mount = { x_m = 3.0 }", "0.25").unwrap();
    let k = 0;
    let m = StationModel::new(&far, k);
    assert_eq!(m.planned, far.tasks[k].planned);
    assert_eq!(m.lidar_pose, far.tasks[k].planned * pose(3.0, 0.0, 0.0));
    // A lidar 3 m ahead sees the scene a robot 3 m ahead would: the same
    // information about its pose, carried to the robot's by the Jacobian.
    let mut moved = plain.clone();
    moved.tasks[k].planned = m.lidar_pose;
    let at_lidar = StationModel::new(&moved, k);
    let c_lidar = at_lidar.fused().covariance.unwrap();
    let c_robot = m.fused().covariance.unwrap();
    let want = far.lidar.mount.robot_covariance(&m.lidar_pose, &c_lidar);
    assert!(
        (c_robot - want).norm() <= 1e-9 * want.norm(),
        "{c_robot} vs {want}"
    );
    // The lever arm moves heading uncertainty into position.
    assert!((c_robot - c_lidar).norm() > 1e-3 * c_lidar.norm());
}

/// `simulate` writes scans from the mounted lidar and the robot's truth;
/// `run --scans` on them reports the robot's pose.
#[test]
fn simulate_then_run_from_csv_scans_reports_the_robot() {
    use std::process::Command;
    let tmp = tempfile::tempdir().unwrap();
    demo(tmp.path(), "mounted.toml", MOUNT, "0.25").unwrap();
    let tasks = tmp.path().join("mounted.toml");
    let (sim, out) = (tmp.path().join("sim"), tmp.path().join("run"));
    let bin = env!("CARGO_BIN_EXE_plansight");
    let st = Command::new(bin)
        .arg("simulate")
        .arg(&tasks)
        .arg("--out")
        .arg(&sim)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let st = Command::new(bin)
        .arg("run")
        .arg(&tasks)
        .arg("--scans")
        .arg(&sim)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let read = |p: PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let truth = read(sim.join("truth.json"));
    let report = read(out.join("report.json"));
    let mut worst = 0.0f64;
    for s in report["stations"].as_array().unwrap() {
        let id = s["task"].as_str().unwrap();
        let t = &truth["true_poses"][id];
        let e = &s["estimate"];
        let d = (e["x"].as_f64().unwrap() - t["x"].as_f64().unwrap())
            .hypot(e["y"].as_f64().unwrap() - t["y"].as_f64().unwrap());
        worst = worst.max(d * 1000.0);
        assert_eq!(s["verdict"], "PASS", "{id}");
    }
    eprintln!("run --scans of simulated mounted scans: worst {worst:.2} mm to the robot's truth");
    assert!(worst < 5.0, "{worst:.2} mm");
}
