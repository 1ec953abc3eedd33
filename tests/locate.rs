//! `plansight locate` (issues 4 and 5): one scan, one task, any method. Scans
//! come from `plansight simulate`, whose `truth.json` holds the true poses.

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn plansight() -> Command {
    Command::new(env!("CARGO_BIN_EXE_plansight"))
}

const TASKS: &str = "tasks/seed-site.toml";

/// Simulated scans of the seed site and their true poses.
fn simulate(dir: &Path, seed: u64) -> Value {
    let out = plansight()
        .args(["simulate", TASKS, "--seed", &seed.to_string(), "--out"])
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&std::fs::read(dir.join("truth.json")).unwrap()).unwrap()
}

fn locate(dir: &Path, task: &str, extra: &[&str]) -> Output {
    plansight()
        .args(["locate", TASKS, "--task", task, "--json", "--scan"])
        .arg(dir.join(format!("{task}.csv")))
        .args(extra)
        .output()
        .unwrap()
}

fn json(out: &Output) -> Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{e}: {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// Position (m) and heading (rad) error of `v["pose"]` against the truth.
fn error(v: &Value, truth: &Value) -> (f64, f64) {
    let p = &v["pose"];
    let f = |v: &Value, k: &str| v[k].as_f64().unwrap();
    let (dx, dy) = (f(p, "x") - f(truth, "x"), f(p, "y") - f(truth, "y"));
    let dth = (f(p, "theta") - f(truth, "theta") + std::f64::consts::PI)
        .rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI;
    (dx.hypot(dy), dth.abs())
}

#[test]
fn fused_locates_every_seed_station_near_the_truth_with_its_covariance() {
    let dir = tempfile::tempdir().unwrap();
    let truth = simulate(dir.path(), 5);
    for task in ["b", "c", "e", "g", "i", "k"] {
        let out = locate(dir.path(), task, &[]);
        assert_eq!(out.status.code(), Some(0), "{task}");
        let v = json(&out);
        assert_eq!(v["method"], "fused");
        assert_eq!(v["status"], "OK", "{task}: {v}");
        let (ep, eh) = error(&v, &truth["true_poses"][task]);
        // Measured ≤ 1.97 mm and ≤ 0.104° (b) on this seed: about 2×.
        assert!(
            ep < 0.004 && eh < 0.21f64.to_radians(),
            "{task}: {ep} m, {eh} rad"
        );
        let c = v["covariance"].as_array().unwrap();
        assert_eq!(c.len(), 3);
        let m: Vec<Vec<f64>> = c
            .iter()
            .map(|row| {
                row.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect();
        for (i, row) in m.iter().enumerate() {
            assert_eq!(row.len(), 3);
            assert!(row[i] > 0.0);
            for (j, a) in row.iter().enumerate() {
                let b = m[j][i];
                assert!(
                    (a - b).abs() <= 1e-9 * a.abs().max(1e-12),
                    "{task}: not symmetric"
                );
            }
        }
        // The error is consistent with the stated uncertainty (5σ).
        let sigma = (c[0][0].as_f64().unwrap() + c[1][1].as_f64().unwrap()).sqrt();
        assert!(ep < 5.0 * sigma + 1e-3, "{task}: {ep} m vs σ {sigma} m");
        assert_eq!(v["placement"]["verdict"], "PASS", "{task}: {v}");
    }
}

#[test]
fn reflectors_method_names_each_reflector_with_its_residual() {
    let dir = tempfile::tempdir().unwrap();
    let truth = simulate(dir.path(), 8);
    let v = json(&locate(dir.path(), "b", &["--method", "reflectors"]));
    assert_eq!(v["method"], "arti-ref-m");
    assert_eq!(v["status"], "OK");
    let mut ids: Vec<&str> = v["reflectors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let res = r["residual"].as_f64().unwrap();
            assert!((0.0..0.01).contains(&res), "{r}");
            r["id"].as_str().unwrap()
        })
        .collect();
    ids.sort();
    assert_eq!(ids, ["R1", "R2", "R3", "R4"]);
    let (ep, _) = error(&v, &truth["true_poses"]["b"]);
    assert!(ep < 0.006, "{ep}");
    // Two reflectors in view at e: a pose, flagged weak.
    let v = json(&locate(dir.path(), "e", &["--method", "reflectors"]));
    assert_eq!(v["status"], "WEAK", "{v}");
    assert_eq!(v["reflectors"].as_array().unwrap().len(), 2);
}

#[test]
fn every_method_answers_by_name_and_the_scan_to_scan_ones_need_the_previous_scan() {
    let dir = tempfile::tempdir().unwrap();
    let truth = simulate(dir.path(), 9);
    let prev = dir.path().join("g.csv");
    let prev = prev.to_str().unwrap();
    for method in [
        "arti-ref-m",
        "all-icp",
        "all-kdt-icp",
        "gb-kdt-icp",
        "malobal",
        "gb-model",
        "fused",
    ] {
        let out = locate(dir.path(), "i", &["--method", method, "--previous", prev]);
        let v = json(&out);
        assert_eq!(v["method"], method);
        // i sees one reflector: the reflector fix alone is LOST (exit 1).
        if method == "arti-ref-m" {
            assert_eq!(v["status"], "LOST", "{v}");
            assert_eq!(out.status.code(), Some(1));
            assert!(v["pose"].is_null());
            continue;
        }
        assert_eq!(out.status.code(), Some(0), "{method}: {v}");
        let (ep, eh) = error(&v, &truth["true_poses"]["i"]);
        eprintln!("{method} at i: {:.2} mm {:.4}°", ep * 1e3, eh.to_degrees());
        // About 2× what each reaches: on this scan (all-icp and all-kdt-icp
        // 11.93 mm / 0.517°, gb-kdt-icp and malobal 1.05 mm / 0.0020°, gb-model
        // and fused 0.63 mm / 0.0210°) or the 95th percentile at i of
        // `plansight eval --runs 20` (5.36 mm / 0.417°, 1.59 mm / 0.197°,
        // 0.39 mm / 0.058°), whichever is larger: one scan's error is one draw.
        let (bound_m, bound_deg) = match method {
            "all-icp" | "all-kdt-icp" => (0.024, 1.0),
            "gb-kdt-icp" | "malobal" => (0.0032, 0.4),
            _ => (0.0015, 0.12),
        };
        assert!(
            ep < bound_m && eh.to_degrees() < bound_deg,
            "{method}: {ep} m, {eh} rad"
        );
        if method != "malobal" {
            assert!(v["covariance"].is_array(), "{method}");
        }
        if method.ends_with("icp") || method == "gb-model" {
            assert!(v["iterations"].as_u64().unwrap() >= 1, "{method}");
        }
    }
    // Without --previous the scan-to-scan methods say what they need.
    let out = locate(dir.path(), "i", &["--method", "gb-kdt-icp"]);
    assert_eq!(out.status.code(), Some(1));
    let v = json(&out);
    assert_eq!(v["status"], "LOST");
    assert!(v["reason"].as_str().unwrap().contains("--previous"), "{v}");
    // gb-model names the walls it matched.
    let v = json(&locate(dir.path(), "k", &["--method", "gb-model"]));
    assert_eq!(v["walls_used"].as_array().unwrap().len(), 5, "{v}");
}

#[test]
fn a_prior_3_m_off_is_recovered_and_text_output_reads_well() {
    // The demo floor's reflectors are laid out asymmetrically: one global fit.
    let dir = tempfile::tempdir().unwrap();
    let demo = "tasks/demo-floor.toml";
    let out = plansight()
        .args(["simulate", demo, "--seed", "4", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success());
    let truth: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("truth.json")).unwrap()).unwrap();
    let t = &truth["true_poses"]["S1"];
    let prior = format!(
        "{},{},{}",
        t["x"].as_f64().unwrap() + 2.5,
        t["y"].as_f64().unwrap() - 1.7,
        t["theta"].as_f64().unwrap() + 1.6
    );
    for method in ["reflectors", "fused"] {
        let out = plansight()
            .args(["locate", demo, "--task", "S1", "--json", "--method", method])
            .args(["--prior", &prior, "--scan"])
            .arg(dir.path().join("S1.csv"))
            .output()
            .unwrap();
        let v = json(&out);
        assert_eq!(v["status"], "OK", "{method}: {v}");
        let (ep, eh) = error(&v, t);
        assert!(ep < 0.006 && eh < 0.01, "{method}: {ep} m {eh} rad");
    }

    // The seed site's four reflectors are symmetric: from 3 m off, two poses
    // fit them equally. That is said, and never verified as a pass.
    let dir = tempfile::tempdir().unwrap();
    let truth = simulate(dir.path(), 11);
    let t = &truth["true_poses"]["b"];
    let prior = format!(
        "{},{},{}",
        t["x"].as_f64().unwrap() + 2.5,
        t["y"].as_f64().unwrap() - 1.7,
        t["theta"].as_f64().unwrap() + 1.6
    );
    let v = json(&locate(
        dir.path(),
        "b",
        &["--prior", &prior, "--method", "reflectors"],
    ));
    assert_eq!(v["status"], "WEAK", "{v}");
    assert!(v["reason"].as_str().unwrap().contains("symmetric"), "{v}");
    assert_ne!(v["placement"]["verdict"], "PASS");
    let out = locate(dir.path(), "b", &["--prior", &prior]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(json(&out)["status"], "LOST");

    let out = plansight()
        .args(["locate", TASKS, "--task", "b", "--scan"])
        .arg(dir.path().join("b.csv"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for want in [
        "task b",
        "fused",
        "status    OK",
        "pose",
        "covariance",
        "R1",
        "placement PASS",
    ] {
        assert!(text.contains(want), "missing `{want}` in\n{text}");
    }
}

#[test]
fn bad_requests_are_errors_that_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    simulate(dir.path(), 2);
    let expect = |args: &[&str], code: i32, want: &str| {
        let out = plansight().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: `{want}` not in {err}");
    };
    let scan = dir.path().join("b.csv");
    let scan = scan.to_str().unwrap();
    expect(
        &["locate", TASKS, "--task", "zz", "--scan", scan],
        2,
        "no task `zz`",
    );
    expect(
        &[
            "locate", TASKS, "--task", "b", "--scan", scan, "--method", "icp",
        ],
        2,
        "unknown method `icp`",
    );
    expect(
        &[
            "locate",
            TASKS,
            "--task",
            "b",
            "--scan",
            scan,
            "--previous",
            scan,
        ],
        2,
        "first of the sequence",
    );
    expect(
        &[
            "locate",
            TASKS,
            "--task",
            "b",
            "--scan",
            "/nonexistent/b.csv",
        ],
        2,
        "/nonexistent/b.csv",
    );
    // A scan with no return at all: LOST, exit 1, with the reason (the
    // pipeline's handling of it: tests/faults.rs).
    let nan = dir.path().join("nan.csv");
    let rows: String = (0..2118)
        .map(|i| format!("{},nan,0\n", -std::f64::consts::PI + i as f64 * 0.00296))
        .collect();
    std::fs::write(&nan, format!("angle,range,intensity\n{rows}")).unwrap();
    let out = plansight()
        .args(["locate", TASKS, "--task", "e", "--json", "--scan"])
        .arg(&nan)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let v = json(&out);
    assert_eq!(v["status"], "LOST");
    assert_eq!(v["placement"]["verdict"], "LOST");
    assert!(v["pose"].is_null());
    // The per-scan estimator's reasons, as `run` gives them.
    assert_eq!(
        v["reason"],
        "the scan has no returns: all 2118 beams are empty (sensor blocked, dirty or disconnected?); neither the reflectors nor the walls gave a usable pose",
        "{v}"
    );
}
