//! `plansight track` end to end: a simulated drive of the seed site written
//! by `simulate --drive`, tracked from the bag; the same bag re-written by
//! the Python `rosbags` package; and the bad inputs, each exit 2 with a
//! message naming the file and what is wrong.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[path = "common/mod.rs"]
mod common;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn plansight(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(args)
        .output()
        .unwrap()
}

fn expect(args: &[&str], code: i32) -> (String, String) {
    let out = plansight(args);
    let (so, se) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert_eq!(out.status.code(), Some(code), "{args:?}\n{so}{se}");
    (so, se)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The seed site driven into `dir` (bag `dir/drive`, `stations.csv`, `truth.tum`).
fn drive(dir: &Path) -> String {
    let tasks = root().join("tasks/seed-site.toml");
    expect(&["simulate", s(&tasks), "--drive", "--out", s(dir)], 0);
    tasks.to_string_lossy().into_owned()
}

fn tum_poses(path: &Path) -> Vec<Vec<f64>> {
    (std::fs::read_to_string(path).unwrap().lines())
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split(' ').map(|v| v.parse().unwrap()).collect())
        .collect()
}

#[test]
fn a_driven_seed_site_is_tracked_from_its_bag() {
    let dir = tempfile::tempdir().unwrap();
    let tasks = drive(dir.path());
    let out = dir.path().join("track");
    let (bag, csv, truth) = (
        dir.path().join("drive"),
        dir.path().join("stations.csv"),
        dir.path().join("truth.tum"),
    );
    let args = [
        "track",
        &tasks,
        "--bag",
        s(&bag),
        "--stations",
        s(&csv),
        "--truth",
        s(&truth),
        "--out",
        s(&out),
        "--json",
    ];
    let (stdout, _) = expect(&args, 0);
    let summary: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let scans = summary["scans"].as_u64().unwrap() as usize;
    println!(
        "seed site driven: {scans} scans, {}% OK; error median {:.2} mm, max {:.2} mm",
        summary["ok_percent"],
        summary["error"]["median_mm"].as_f64().unwrap_or(f64::NAN),
        summary["error"]["max_mm"].as_f64().unwrap_or(f64::NAN)
    );
    assert_eq!(summary["lost"], 0);
    assert!(summary["ok_percent"].as_f64().unwrap() >= 99.0, "{summary}");
    assert!(
        summary["error"]["median_mm"].as_f64().unwrap() <= 2.0,
        "{summary}"
    );
    assert!(
        summary["error"]["max_mm"].as_f64().unwrap() <= 20.0,
        "{summary}"
    );
    // One TUM line and one JSON line per scan, at the truth's times.
    let tracked = tum_poses(&out.join("track.tum"));
    let truth_poses = tum_poses(&truth);
    assert_eq!(tracked.len(), scans);
    assert_eq!(truth_poses.len(), scans);
    for (a, b) in tracked.iter().zip(&truth_poses) {
        assert!((a[0] - b[0]).abs() < 1e-6);
        assert!((a[1] - b[1]).hypot(a[2] - b[2]) < 0.02);
    }
    let lines = std::fs::read_to_string(out.join("track.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), scans);
    let first: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    assert_eq!(first["status"], "OK");
    assert_eq!(first["odometry"], true);
    assert!(
        std::fs::read_to_string(out.join("track.svg"))
            .unwrap()
            .contains("position error against the truth")
    );
    // The Foxglove MCAP: a scan, a pose, frames and an ellipse per scan, the
    // drawing at each of the seven build steps the drive passes (0 ... 6).
    let bytes = std::fs::read(out.join("track.mcap")).unwrap();
    let mut per_topic = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *per_topic
            .entry(m.unwrap().channel.topic.clone())
            .or_default() += 1;
    }
    for t in ["/scan", "/pose", "/tf", "/pose_covariance"] {
        assert_eq!(per_topic.get(t), Some(&scans), "{t}: {per_topic:?}");
    }
    assert_eq!(per_topic.get("/drawing"), Some(&7), "{per_topic:?}");
    assert_eq!(per_topic.get("/status"), Some(&1), "{per_topic:?}");
    // Without stations.csv, the odometry's stops give the same build times.
    let out2 = dir.path().join("track-stops");
    expect(
        &[
            "track",
            &tasks,
            "--bag",
            s(&bag),
            "--out",
            s(&out2),
            "--quiet",
        ],
        0,
    );
    let by_stops = tum_poses(&out2.join("track.tum"));
    let worst = (tracked.iter().zip(&by_stops))
        .map(|(a, b)| (a[1] - b[1]).hypot(a[2] - b[2]))
        .fold(0.0, f64::max);
    assert!(worst < 0.002, "stops-derived schedule differs by {worst} m");

    // The same bag re-written by another tool tracks the same.
    let Some(()) = rosbags() else { return };
    let copy = dir.path().join("copy");
    let py = Command::new("python3")
        .arg(root().join("tests/rosbags_copy.py"))
        .args([s(&bag), s(&copy)])
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let out3 = dir.path().join("track-copy");
    expect(
        &[
            "track",
            &tasks,
            "--bag",
            s(&copy),
            "--scan-topic",
            "/lidar",
            "--odom-topic",
            "/wheels",
            "--stations",
            s(&csv),
            "--out",
            s(&out3),
            "--quiet",
        ],
        0,
    );
    assert_eq!(tum_poses(&out3.join("track.tum")), tracked);
}

/// `python3` with `rosbags`, else `None` after saying why (a failure under
/// PLANSIGHT_STRICT=1).
fn rosbags() -> Option<()> {
    let ok = Command::new("python3")
        .args(["-c", "import rosbags"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        common::skip("python3 with rosbags is absent (pip install rosbags==0.11.9; .ci/run does)");
        return None;
    }
    Some(())
}

#[test]
fn bad_inputs_name_the_file_and_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let tasks = drive(dir.path());
    let bag = dir.path().join("drive");
    let out = dir.path().join("out");
    let base = |extra: &[&str]| {
        let mut v = vec![
            "track".to_string(),
            tasks.clone(),
            "--bag".into(),
            s(&bag).into(),
            "--out".into(),
            s(&out).into(),
        ];
        v.extend(extra.iter().map(|x| x.to_string()));
        v
    };
    let run = |args: Vec<String>| {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        expect(&a, 2).1
    };
    // An odometry topic named but absent.
    let e = run(base(&["--odom-topic", "/wheel_odom"]));
    assert!(e.contains("/wheel_odom") && e.contains("/odom"), "{e}");
    // A LaserScan topic named but absent.
    let e = run(base(&["--scan-topic", "/front"]));
    assert!(e.contains("/front") && e.contains("/scan"), "{e}");
    // stations.csv naming a task that does not exist.
    let csv = dir.path().join("bad-stations.csv");
    std::fs::write(&csv, "task_id,time\nb,1700000002.0\nzz,1700000003.0\n").unwrap();
    let e = run(base(&["--stations", s(&csv)]));
    assert!(e.contains("bad-stations.csv") && e.contains("zz"), "{e}");
    // stations.csv whose times go backwards.
    let rows: String = ["b", "c", "e", "g", "i", "k"]
        .iter()
        .zip([30.0, 20.0, 40.0, 50.0, 60.0, 70.0])
        .map(|(t, s)| format!("{t},{}\n", 1_700_000_000.0 + s))
        .collect();
    std::fs::write(&csv, format!("task_id,time\n{rows}")).unwrap();
    let e = run(base(&["--stations", s(&csv)]));
    assert!(
        e.contains("bad-stations.csv") && e.contains("before the previous"),
        "{e}"
    );
    // A lidar model that does not match the scans: both beam counts named.
    let text = std::fs::read_to_string(&tasks).unwrap().replace(
        "angular_resolution_deg = 0.17",
        "angular_resolution_deg = 0.25",
    );
    let moved = dir.path().join("seed-025.toml");
    let plan = root().join("plans/seed-site.dxf");
    std::fs::write(&moved, text.replace("../plans/seed-site.dxf", s(&plan))).unwrap();
    let args: Vec<String> = vec![
        "track".into(),
        s(&moved).into(),
        "--bag".into(),
        s(&bag).into(),
        "--out".into(),
        s(&out).into(),
    ];
    let e = run(args);
    assert!(e.contains("2117 beams") && e.contains("1440"), "{e}");
    // A bag without a LaserScan topic.
    let empty = dir.path().join("no-scans");
    let mut w = plansight::lidar::bag::BagWriter::create(&empty).unwrap();
    w.add_odometry_topic("/odom").unwrap();
    w.finish().unwrap();
    let args: Vec<String> = vec![
        "track".into(),
        tasks.clone(),
        "--bag".into(),
        s(&empty).into(),
        "--out".into(),
        s(&out).into(),
    ];
    let e = run(args);
    assert!(e.contains("no sensor_msgs/msg/LaserScan topic"), "{e}");
}

#[test]
fn run_on_the_driven_bag_gives_the_verdicts_of_run_on_the_stops() {
    let dir = tempfile::tempdir().unwrap();
    let tasks = drive(dir.path());
    let bag = dir.path().join("drive");
    let verdicts = |args: &[&str]| -> Vec<String> {
        let out = plansight(args);
        let report =
            std::fs::read_to_string(dir.path().join(args[args.len() - 1]).join("report.json"))
                .unwrap_or_else(|e| {
                    panic!("{args:?}: {e}\n{}", String::from_utf8_lossy(&out.stderr))
                });
        let v: serde_json::Value = serde_json::from_str(&report).unwrap();
        (v["stations"].as_array().unwrap().iter())
            .map(|s| format!("{} {}", s["task"], s["verdict"]))
            .collect()
    };
    let out_bag = dir.path().join("run-bag");
    let out_sim = dir.path().join("run-sim");
    // Without stations.csv: the stops come from the odometry.
    let from_bag = verdicts(&[
        "run",
        &tasks,
        "--bag",
        s(&bag),
        "--quiet",
        "--out",
        s(&out_bag),
    ]);
    let simulated = verdicts(&["run", &tasks, "--quiet", "--out", s(&out_sim)]);
    assert_eq!(from_bag.len(), 6);
    assert_eq!(from_bag, simulated);
}

/// The demo floor (10 mm wall tolerance) driven past walls built off the
/// drawing, N(0, 8 mm) and N(0, 0.1°): `track` hands over the walls as
/// `run` does, `as-built.json` and `as-built.dxf`, with the offsets of the
/// walls seen from two stations or more recovered against the simulator's
/// truth, and a covariance that covers their error.
#[test]
fn a_drive_past_walls_built_off_hands_over_the_walls_as_built() {
    use plansight::lidar::SimFaults;
    let dir = tempfile::tempdir().unwrap();
    let tasks = root().join("tasks/demo-floor.toml");
    let project = plansight::sequence::Project::load(&tasks).unwrap();
    assert!(project.tolerance.wall_mm > 0.0);
    let seed = 3u64;
    let sim = [
        "simulate",
        s(&tasks),
        "--drive",
        "--walls-off-mm",
        "8",
        "--walls-off-deg",
        "0.1",
        "--seed",
        "3",
        "--out",
        s(dir.path()),
    ];
    expect(&sim, 0);
    let out = dir.path().join("track");
    let (bag, csv, tum) = (
        dir.path().join("drive"),
        dir.path().join("stations.csv"),
        dir.path().join("truth.tum"),
    );
    let args = [
        "track",
        s(&tasks),
        "--bag",
        s(&bag),
        "--stations",
        s(&csv),
        "--truth",
        s(&tum),
        "--out",
        s(&out),
        "--json",
    ];
    let (stdout, _) = expect(&args, 0);
    let summary: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert!(
        summary["error"]["median_mm"].as_f64().unwrap() <= 2.0,
        "{summary}"
    );
    let (_, truth) =
        SimFaults::walls_built_off(&project.plan.walls, 0.008, 0.1f64.to_radians(), seed);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("as-built.json")).unwrap()).unwrap();
    assert!(out.join("as-built.dxf").is_file());
    let (mut errors, mut nees) = (Vec::new(), Vec::new());
    for w in json["walls"].as_array().unwrap() {
        if w["kind"] != "wall" || w["stations"].as_array().unwrap().len() < 2 {
            continue;
        }
        let (s_true, th_true) = truth[w["id"].as_str().unwrap()];
        let m = &w["estimate"]["mean"];
        let c = &w["estimate"]["covariance"];
        let e = [
            m[0].as_f64().unwrap() - s_true,
            m[2].as_f64().unwrap() - th_true,
        ];
        let cov = nalgebra::Matrix2::new(
            c[0][0].as_f64().unwrap(),
            c[0][2].as_f64().unwrap(),
            c[2][0].as_f64().unwrap(),
            c[2][2].as_f64().unwrap(),
        );
        let v = nalgebra::Vector2::from(e);
        nees.push((v.transpose() * cov.try_inverse().unwrap() * v)[0]);
        errors.push(e[0].abs());
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let mean_nees = nees.iter().sum::<f64>() / nees.len() as f64;
    println!(
        "{} walls seen from ≥ 2 stations: offset error median {:.2} mm, NEES {mean_nees:.2} (2 dof)",
        errors.len(),
        median * 1e3
    );
    assert!(errors.len() >= 15, "{}", errors.len());
    assert!(median <= 0.001, "median {median}");
    assert!((1.0..=4.0).contains(&mean_nees), "NEES {mean_nees}");
}
