//! `plansight run`'s Foxglove MCAP, read back by an independent reader: the
//! Python `mcap` and `foxglove-schemas-protobuf` packages (`.ci/run` installs
//! them). tests/foxglove_mcap_check.py checks the channels, their schemas and
//! encodings, the counts per channel, the time, and the poses and verdicts
//! against report.json. Without Python or the packages the test skips (a
//! failure under `PLANSIGHT_STRICT=1`).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn plansight(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(args)
        .output()
        .unwrap()
}

/// `python3`, when it can import the reader packages; else the reason.
fn python_reader() -> Result<(), String> {
    let probe = Command::new("python3")
        .args(["-c", "import mcap.reader, foxglove_schemas_protobuf"])
        .output();
    match probe {
        Err(e) => Err(format!("no python3 ({e})")),
        Ok(o) if !o.status.success() => Err(format!(
            "python3 lacks the MCAP reader packages (pip install mcap==1.6.0 \
             foxglove-schemas-protobuf==0.4.0 protobuf): {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        )),
        Ok(_) => Ok(()),
    }
}

fn check(mcap: &Path, report: &Path) -> String {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/foxglove_mcap_check.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(mcap)
        .arg(report)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the MCAP check failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn seed_site_run_mcap_reads_back_in_python() {
    if let Err(reason) = python_reader() {
        common::skip(&reason);
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let run = plansight(&["run", "--quiet", "--out", out.to_str().unwrap()]);
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    // The default output: run.mcap beside report.json.
    let mcap = out.join("run.mcap");
    assert!(mcap.is_file(), "no {}", mcap.display());
    let counts = check(&mcap, &out.join("report.json"));
    eprintln!("{counts}");
    let counts: serde_json::Value = serde_json::from_str(&counts).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let n = report["stations"].as_array().unwrap().len() as u64;
    assert!(n > 1);
    assert_eq!(counts["/verdict"][1], n);
    assert_eq!(counts["/drawing"][1], n + 1);

    // --mcap FILE puts it elsewhere, and the same.
    let elsewhere = dir.path().join("seed.mcap");
    let out2 = dir.path().join("out2");
    let run = plansight(&[
        "run",
        "--quiet",
        "--json",
        "--out",
        out2.to_str().unwrap(),
        "--mcap",
        elsewhere.to_str().unwrap(),
    ]);
    assert_eq!(run.status.code(), Some(0));
    assert!(!out2.join("run.mcap").exists());
    check(&elsewhere, &out2.join("report.json"));
    assert_eq!(
        std::fs::read(&elsewhere).unwrap(),
        std::fs::read(&mcap).unwrap(),
        "the same run gives the same bytes"
    );
}

#[test]
fn unwritable_mcap_path_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("no-such-dir/run.mcap");
    let out = dir.path().join("out");
    let run = plansight(&[
        "run",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--mcap",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(run.status.code(), Some(2));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains(bad.to_str().unwrap()), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // A directory is not a file either.
    let run = plansight(&[
        "run",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--mcap",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(run.status.code(), Some(2));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains(dir.path().to_str().unwrap()), "{err}");
}

#[test]
fn shipped_layout_shows_map_and_the_verdicts() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs/foxglove-layout.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let panels = layout["configById"].as_object().unwrap();
    let three_d = panels
        .iter()
        .find(|(id, _)| id.starts_with("3D!"))
        .expect("a 3D panel")
        .1;
    assert_eq!(three_d["followTf"], "map");
    for topic in ["/drawing", "/scan", "/pose", "/plan", "/pose_covariance"] {
        assert_eq!(three_d["topics"][topic]["visible"], true, "{topic}");
    }
    let log = panels
        .iter()
        .find(|(id, _)| id.starts_with("RosOut!"))
        .expect("a Log panel")
        .1;
    assert_eq!(log["topicToRender"], "/verdict");
    // Both panels are placed.
    let placed = layout["layout"].to_string();
    for id in panels.keys() {
        assert!(placed.contains(id.as_str()), "{id} not in the layout tree");
    }
}

#[test]
fn bag_run_mcap_is_on_the_scans_clock() {
    let Some(bag) = common::realdata("lidar/ros2/tim781s_scan_mcap") else {
        return;
    };
    if let Err(reason) = python_reader() {
        common::skip(&reason);
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // Six stations one second apart on the bag's clock (as in run_pipeline.rs).
    let rows: String = "bcegik"
        .chars()
        .enumerate()
        .map(|(i, t)| format!("{t},{}\n", 37596.0 + i as f64))
        .collect();
    let stations = dir.path().join("stations.csv");
    std::fs::write(&stations, format!("task_id,time\n{rows}")).unwrap();
    let tasks = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tasks/seed-site.toml");
    let out = dir.path().join("o");
    let run = plansight(&[
        "run",
        tasks.to_str().unwrap(),
        "--bag",
        bag.to_str().unwrap(),
        "--stations",
        stations.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    // An office bag, not the seed site: every station LOST (exit 1), no /pose.
    assert_eq!(
        run.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let counts = check(&out.join("run.mcap"), &out.join("report.json"));
    let counts: serde_json::Value = serde_json::from_str(&counts).unwrap();
    assert_eq!(counts["/pose"][1], 0);
    assert_eq!(counts["/scan"][1], 6);
    // The scans' stamps, near the stations' times, not the 1 s clock from 0.
    let times: Vec<f64> = counts["station_times_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_f64().unwrap())
        .collect();
    for (i, t) in times.iter().enumerate() {
        assert!((t - (37596.0 + i as f64)).abs() < 0.5, "{times:?}");
    }
}
