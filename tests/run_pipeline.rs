//! `plansight run` end to end: reports, scans from files, verdicts against
//! known offsets and faults, resume after a kill, and the HTML in a browser.

mod common;

use plansight::geom::{Pose, pose};
use plansight::pipeline::{Runner, ScanSource, SimFaults, StationRecord};
use plansight::sequence::Project;
use plansight::verify::Verdict;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn plansight(args: &[&str], cwd: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// The report without wall-clock times (they differ between any two runs).
fn without_times(mut v: serde_json::Value) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.remove("time_ms");
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    v
}

#[test]
fn run_without_arguments_runs_the_seed_site_and_writes_the_reports() {
    let dir = tempfile::tempdir().unwrap();
    let out = plansight(&["run", "--quiet"], dir.path());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.code().is_some_and(|c| c == 0 || c == 1),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let o = dir.path().join("out/seed-site");
    for f in [
        "report.json",
        "report.html",
        "run.jsonl",
        "station01-b.svg",
        "station06-k.svg",
    ] {
        assert!(o.join(f).is_file(), "{f} missing");
    }
    let r = report(&o);
    let st = r["stations"].as_array().unwrap();
    assert_eq!(st.len(), 6);
    let conditions: Vec<u64> = st
        .iter()
        .map(|s| s["condition"].as_u64().unwrap())
        .collect();
    assert_eq!(conditions, [1, 2, 2, 2, 2, 3]);
    for s in st {
        for k in [
            "task",
            "station",
            "verdict",
            "planned",
            "estimate",
            "error_to_plan",
            "correction",
            "methods",
        ] {
            assert!(s.get(k).is_some(), "{k} missing");
        }
        // Fault-free simulated stations within half the tolerance pass.
        assert_eq!(s["verdict"], "PASS", "{s}");
        let e = s["truth"]["position_error"].as_f64().unwrap();
        assert!(e < 0.003, "{}: {e} m from the truth", s["task"]);
    }
    assert!(stdout.contains("6 PASS"), "{stdout}");
}

#[test]
fn demo_floor_runs_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let tasks = root().join("tasks/demo-floor.toml");
    let out = plansight(
        &["run", tasks.to_str().unwrap(), "--out", "o", "--quiet"],
        dir.path(),
    );
    assert!(
        out.status.code().is_some_and(|c| c == 0 || c == 1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = report(&dir.path().join("o"));
    let st = r["stations"].as_array().unwrap();
    assert_eq!(st.len(), 12);
    let lost = st
        .iter()
        .filter(|s| s["verdict"] == "LOST" || s["verdict"] == "FAIL")
        .count();
    assert_eq!(
        lost, 0,
        "fault-free stations within half the tolerance never FAIL or get LOST"
    );
    // Where the reflectors used differ from those predicted at the planned
    // pose, the record says why: a note names each one, or it is excluded.
    let ids = |v: &serde_json::Value| -> Vec<String> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap().to_string())
            .collect()
    };
    let mut differences = 0;
    for s in st {
        let (predicted, used) = (ids(&s["reflectors_predicted"]), ids(&s["reflectors_used"]));
        let notes: Vec<&str> = s["notes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap())
            .collect();
        let excluded: Vec<&str> = s["reflectors_excluded"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["id"].as_str().unwrap())
            .collect();
        let noted = |id: &str| {
            notes
                .iter()
                .any(|n| n.contains(&format!("reflector {id} ")))
        };
        for id in used.iter().filter(|id| !predicted.contains(id)) {
            differences += 1;
            assert!(
                noted(id),
                "{}: {id} used, not predicted, no note: {notes:?}",
                s["task"]
            );
        }
        for id in predicted.iter().filter(|id| !used.contains(id)) {
            differences += 1;
            assert!(
                noted(id) || excluded.contains(&id.as_str()),
                "{}: {id} predicted, not used, not explained: {notes:?} {excluded:?}",
                s["task"]
            );
        }
    }
    // (At the shipped seed, S3 uses R4, which the plan's pose sees with too
    // few beams, and S11 and final lose their one reflector.)
    assert!(
        differences > 0,
        "the check above must have something to check"
    );
}

#[test]
fn scans_from_simulate_give_the_same_verdicts_as_the_simulated_run() {
    let dir = tempfile::tempdir().unwrap();
    let tasks = root().join("tasks/demo-floor.toml");
    let t = tasks.to_str().unwrap();
    assert!(
        plansight(
            &[
                "simulate",
                t,
                "--out",
                "scans",
                "--seed",
                "7",
                "--offset-mm",
                "12"
            ],
            dir.path()
        )
        .status
        .success()
    );
    assert!(
        dir.path().join("scans/S1.csv").is_file() && dir.path().join("scans/truth.json").is_file()
    );
    plansight(
        &[
            "run",
            t,
            "--out",
            "sim",
            "--seed",
            "7",
            "--offset-mm",
            "12",
            "--quiet",
        ],
        dir.path(),
    );
    plansight(
        &["run", t, "--out", "csv", "--scans", "scans", "--quiet"],
        dir.path(),
    );
    let verdicts = |d: &str| -> Vec<(String, String)> {
        report(&dir.path().join(d))["stations"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                (
                    s["task"].as_str().unwrap().to_string(),
                    s["verdict"].as_str().unwrap().to_string(),
                )
            })
            .collect()
    };
    let (sim, csv) = (verdicts("sim"), verdicts("csv"));
    assert_eq!(sim, csv);
    // The two runs saw the same scans, so the estimates agree exactly.
    let est = |d: &str| report(&dir.path().join(d))["stations"][3]["estimate"].clone();
    assert_eq!(est("sim"), est("csv"));
}

fn run_all(p: &Project, source: ScanSource) -> Vec<StationRecord> {
    let mut r = Runner::new(p, source, 3);
    (0..p.tasks.len()).map(|k| r.step(k).unwrap()).collect()
}

fn with_truth(p: &Project, truth: BTreeMap<String, Pose>, faults: SimFaults) -> ScanSource {
    let ScanSource::Simulate {
        params,
        max_offset_m,
        max_heading_rad,
        ..
    } = ScanSource::simulated(0.002, 0.001)
    else {
        unreachable!()
    };
    let _ = p;
    ScanSource::Simulate {
        params,
        max_offset_m,
        max_heading_rad,
        true_poses: truth,
        faults,
    }
}

#[test]
fn stations_three_tolerances_off_fail_with_a_correction_that_brings_them_back() {
    let p = Project::load(root().join("tasks/demo-floor.toml")).unwrap();
    let tol = p.tolerance.position_mm / 1000.0;
    let mut truth = BTreeMap::new();
    for (k, t) in p.tasks.iter().enumerate() {
        // Every other station 3× the tolerance off in a varying direction.
        if k % 2 == 0 {
            let a = k as f64;
            let (x, y, th) = (
                t.planned.translation.x,
                t.planned.translation.y,
                t.planned.rotation.angle(),
            );
            truth.insert(
                t.id.clone(),
                pose(x + 3.0 * tol * a.cos(), y + 3.0 * tol * a.sin(), th + 0.002),
            );
        }
    }
    let recs = run_all(&p, with_truth(&p, truth.clone(), SimFaults::default()));
    for (k, r) in recs.iter().enumerate() {
        if k % 2 == 0 {
            assert_eq!(r.verdict, Verdict::Fail, "{}: {:?}", r.task, r.reasons);
            // Applying the correction (robot frame) to the TRUE pose lands within tolerance.
            let c = r.correction.unwrap();
            let t = truth[&r.task];
            let moved = t * pose(c.dx, c.dy, c.dtheta);
            let planned = &p.tasks[k].planned;
            let d = (moved.translation.vector - planned.translation.vector).norm();
            assert!(
                d < tol,
                "{}: {d} m from the plan after the correction",
                r.task
            );
        } else {
            assert_eq!(r.verdict, Verdict::Pass, "{}: {:?}", r.task, r.reasons);
        }
    }
}

#[test]
fn a_station_with_every_reflector_removed_and_no_wall_in_view_is_lost() {
    // Task 0 of the demo floor (S1) has no built wall; columns and the stair core
    // are fixed structures. Take the reflectors away and the fixed structures too.
    let p = Project::load(root().join("tasks/demo-floor.toml")).unwrap();
    let mut p_no_fixed = p.clone();
    p_no_fixed.plan.fixed.clear();
    let faults = SimFaults {
        missing_reflectors: p.plan.reflectors.iter().map(|r| r.id.clone()).collect(),
        ..Default::default()
    };
    let mut r = Runner::new(
        &p_no_fixed,
        with_truth(&p_no_fixed, BTreeMap::new(), faults),
        3,
    );
    let rec = r.step(0).unwrap();
    assert_eq!(rec.verdict, Verdict::Lost, "{:?}", rec.reasons);
    assert!(rec.estimate.is_none());
    assert!(!rec.reasons.is_empty());
}

#[test]
fn resuming_after_a_kill_gives_the_same_report_as_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let tasks = root().join("tasks/demo-floor.toml");
    let t = tasks.to_str().unwrap();
    plansight(&["run", t, "--out", "full", "--quiet"], dir.path());
    let full = without_times(report(&dir.path().join("full")));

    // A real SIGKILL mid-run, then resume.
    let mut child = Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(["run", t, "--out", "killed", "--quiet"])
        .current_dir(dir.path())
        .spawn()
        .unwrap();
    let log = dir.path().join("killed/run.jsonl");
    let start = std::time::Instant::now();
    while start.elapsed().as_secs() < 60 {
        let lines = std::fs::read_to_string(&log)
            .map(|s| s.lines().count())
            .unwrap_or(0);
        if lines >= 4 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let _ = child.kill();
    let _ = child.wait();
    plansight(
        &["run", t, "--out", "killed", "--resume", "--quiet"],
        dir.path(),
    );
    assert_eq!(without_times(report(&dir.path().join("killed"))), full);

    // The state a kill can leave, made exactly: a log cut in the middle of a line.
    let cut = dir.path().join("cut");
    std::fs::create_dir_all(&cut).unwrap();
    let text = std::fs::read_to_string(dir.path().join("full/run.jsonl")).unwrap();
    let keep: String = text.lines().take(6).map(|l| format!("{l}\n")).collect();
    let half = &text.lines().nth(6).unwrap()[..40];
    std::fs::write(cut.join("run.jsonl"), format!("{keep}{half}")).unwrap();
    plansight(
        &["run", t, "--out", "cut", "--resume", "--quiet"],
        dir.path(),
    );
    assert_eq!(without_times(report(&cut)), full);
    let log_lines = std::fs::read_to_string(cut.join("run.jsonl"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(log_lines, 13, "header + 12 stations, no duplicates");

    // A log from another run is refused.
    let out = plansight(
        &[
            "run", t, "--out", "cut", "--resume", "--seed", "9", "--quiet",
        ],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("another run"));
}

#[test]
fn report_html_renders_every_station_panel_in_headless_chromium() {
    // A skip without chromium; a failure under PLANSIGHT_STRICT=1 (.ci/run).
    let Some(chromium) = common::chromium() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    plansight(&["run", "--quiet"], dir.path());
    let html = dir.path().join("out/seed-site/report.html");
    let profile = dir.path().join("profile");
    let out = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            &format!("--user-data-dir={}", profile.display()),
            "--dump-dom",
            &format!("file://{}", html.display()),
        ])
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        dom.matches("<section class=\"panel\"").count(),
        6,
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(dom.matches("<svg").count(), 6);
    assert!(dom.contains("class=\"scan\""), "the scan is drawn");
    assert_eq!(
        dom.matches("class=\"check\"").count(),
        6,
        "the check strip has one cell per station"
    );
}

#[test]
fn run_takes_scans_from_a_ros2_bag_with_a_stations_csv() {
    let Some(bag) = common::realdata("lidar/ros2/tim781s_scan_mcap") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // Six stations one second apart on the bag's clock (it starts at 37595.43 s).
    let rows: String = "bcegik"
        .chars()
        .enumerate()
        .map(|(i, t)| format!("{t},{}\n", 37596.0 + i as f64))
        .collect();
    std::fs::write(
        dir.path().join("stations.csv"),
        format!("task_id,time\n{rows}"),
    )
    .unwrap();
    let tasks = root().join("tasks/seed-site.toml");
    let out = plansight(
        &[
            "run",
            tasks.to_str().unwrap(),
            "--bag",
            bag.to_str().unwrap(),
            "--stations",
            "stations.csv",
            "--out",
            "o",
            "--quiet",
        ],
        dir.path(),
    );
    // The bag is a scanner in an office, not the seed site: every station is LOST, never a PASS.
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = report(&dir.path().join("o"));
    assert_eq!(r["stations"].as_array().unwrap().len(), 6);
    assert!(
        r["stations"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["verdict"] == "LOST"),
        "{}",
        r["stations"]
    );
    assert!(r["source"].as_str().unwrap().starts_with("given"));
}

/// A big run's pictures are linked from report.html, not put in it: with no
/// inline budget every panel shows its station's SVG file, lazily loaded, and
/// the page holds no picture of its own. Within the budget they are inline.
#[test]
fn report_html_links_the_pictures_when_they_are_too_big_to_inline() {
    use plansight::report::{RunReport, Summary, write_html_with};
    let p = Project::load(root().join("tasks/seed-site.toml")).unwrap();
    let stations = run_all(&p, ScanSource::simulated(0.002, 0.001));
    let report = RunReport {
        plansight: "test".into(),
        task_file: "seed-site.toml".into(),
        plan: "seed-site.dxf".into(),
        seed: 3,
        source: "simulator".into(),
        tolerance: [10.0, 0.5],
        summary: Summary::of(&stations),
        stations,
        as_built: Vec::new(),
    };
    for (budget, linked) in [(0, true), (usize::MAX, false)] {
        let dir = tempfile::tempdir().unwrap();
        let written = write_html_with(dir.path(), &p, &report, &|_| None, budget).unwrap();
        assert_eq!(written.len(), report.stations.len() + 1);
        let html = std::fs::read_to_string(dir.path().join("report.html")).unwrap();
        let svgs = html.matches("<svg").count();
        let imgs = html.matches("<img src=\"station").count();
        if linked {
            assert_eq!((svgs, imgs), (0, 6), "linked");
            assert!(html.contains("are linked files beside this page"));
            for r in &report.stations {
                let name = format!("station{:02}-{}.svg", r.index + 1, r.task);
                assert!(
                    html.contains(&format!("<img src=\"{name}\" loading=\"lazy\"")),
                    "{name}"
                );
                assert!(dir.path().join(&name).is_file(), "{name}");
            }
        } else {
            assert_eq!((svgs, imgs), (6, 0), "inline");
        }
    }
}

/// On a site larger than the lidar's reach, a station's picture shows the
/// drawing within reach only, and says so; a site within reach is shown whole.
#[test]
fn station_pictures_of_a_site_beyond_the_lidars_reach_are_cropped_to_it() {
    use plansight::report::station_svg;
    let p = Project::load(root().join("tasks/seed-site.toml")).unwrap();
    let records = run_all(&p, ScanSource::simulated(0.002, 0.001));
    let walls = |svg: &str| svg.matches("<title>wall ").count();
    let whole = station_svg(&p, &records[0], None);
    assert_eq!(walls(&whole), p.plan.walls.len());
    assert!(!whole.contains("within the lidar's"));
    // A 0.2 m lidar on the 2.3 m site: station b's picture holds only the
    // plates within 0.2 m of it.
    let mut short = p.clone();
    short.lidar.max_range_m = 0.2;
    let near = station_svg(&short, &records[0], None);
    let shown = walls(&near);
    assert!(shown < p.plan.walls.len(), "{shown} walls shown");
    assert!(near.contains("within the lidar's 0.2 m range"), "caption");
}
