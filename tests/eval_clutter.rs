//! `plansight eval --clutter N`: the cluttered site of the paper's §5 scene.
//! The report states the clutter, and per station the share of returns that
//! are building points, which the clutter lowers where beams used to leave the
//! site; localization stays millimetre-accurate.

use std::path::Path;
use std::process::Command;

fn eval_json(args: &[&str], cwd: &Path) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(["eval", "--runs", "1", "--quiet", "--json"])
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Task id → building fraction.
fn fractions(report: &serde_json::Value) -> Vec<(String, f64)> {
    report["stations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            let (all, b) = (
                s["returns_mean"].as_f64().unwrap(),
                s["building_points_mean"].as_f64().unwrap(),
            );
            let f = s["building_fraction"].as_f64().unwrap();
            assert!(b <= all && (f - b / all.max(1.0)).abs() < 1e-9, "{s}");
            (s["task"].as_str().unwrap().to_string(), f)
        })
        .collect()
}

#[test]
fn eval_with_clutter_states_it_and_lowers_the_building_fraction() {
    let dir = tempfile::tempdir().unwrap();
    let tasks = concat!(env!("CARGO_MANIFEST_DIR"), "/tasks/demo-floor.toml");
    let bare = eval_json(&[tasks, "--out", "bare"], dir.path());
    let clut = eval_json(&[tasks, "--out", "clut", "--clutter", "40"], dir.path());

    assert_eq!(bare["clutter"]["items_requested"], 0);
    assert_eq!(bare["clutter"]["items_placed"], 0);
    assert_eq!(bare["clutter"]["fence"], false);
    let c = &clut["clutter"];
    assert_eq!(c["items_requested"], 40);
    assert_eq!(c["fence"], true);
    assert_eq!(c["seed"], 1);
    assert!(c["fence_size_m"][0].as_f64().unwrap() > 6.0, "{c}"); // 3 m outside the site
    let placed = c["items_placed"].as_u64().unwrap();
    assert!((20..=40).contains(&placed), "{c}");
    let by_kind: u64 = c["kinds"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(by_kind, placed);
    // The file holds what stdout printed.
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("clut/eval.json")).unwrap())
            .unwrap();
    assert_eq!(file["clutter"], clut["clutter"]);

    let (fb, fc) = (fractions(&bare), fractions(&clut));
    assert_eq!(fb.len(), 12);
    for ((task, b), (_, c)) in fb.iter().zip(&fc) {
        assert!(c <= &(b + 1e-9), "{task}: {c:.3} > {b:.3}");
    }
    // The open shell (S2..S5): beams that left the site now hit the hoarding
    // and the stacks; the building points are then a minority of the returns.
    let open: Vec<f64> = fc[1..5].iter().map(|(_, f)| *f).collect();
    assert!(
        open.iter().all(|f| *f < 0.4),
        "open shell cluttered: {open:?}"
    );
    // Localization is not thrown by the clutter: fused stays millimetre-accurate
    // (2 mm median and 5 mm p95 in the Monte Carlo; 1 run: measured
    // ≤ 1.57 mm (S5), so < 3.2 mm).
    for r in clut["rows"].as_array().unwrap() {
        if r["method"] == "fused" {
            let e = r["position_median_mm"].as_f64().unwrap();
            assert!(e < 3.2, "fused at {}: {e} mm", r["task"]);
        }
    }
}

#[test]
fn eval_refuses_an_absurd_clutter_count() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(["eval", "--runs", "1", "--quiet", "--clutter", "100000"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--clutter 100000"), "{err}");
}

/// `--room M`: the paper's tabletop site in its lab. The room is stated with
/// its size (the site's bounds, 2.30 m × 2.03 m, plus M on every side), and
/// at the first stations, where few plates stand, its walls are most of the
/// scan: the setting in which the paper timed Gb-Kdt-ICP against All-Kdt-ICP.
#[test]
fn eval_in_a_room_states_it_and_the_building_points_are_a_minority_early_on() {
    let dir = tempfile::tempdir().unwrap();
    let room = eval_json(&["--out", "room", "--room", "2"], dir.path());
    let c = &room["clutter"];
    assert_eq!(c["fence"], true);
    assert_eq!(c["items_requested"], 0);
    let size: Vec<f64> = c["fence_size_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (size[0] - 6.30).abs() < 0.02 && (size[1] - 6.03).abs() < 0.02,
        "{size:?}"
    );
    let f = fractions(&room);
    let bare = fractions(&eval_json(&["--out", "bare"], dir.path()));
    for ((task, r), (_, b)) in f.iter().zip(&bare) {
        assert!(r <= &(b + 1e-9), "{task}: {r:.3} > {b:.3}");
    }
    // c and e: one and two plates stand; the lab's walls fill the rest.
    assert!(f[1].1 < 0.3 && f[2].1 < 0.5, "{f:?}");
    for bad in ["-1", "nan", "1000"] {
        let out = Command::new(env!("CARGO_BIN_EXE_plansight"))
            .args(["eval", "--runs", "1", "--quiet", &format!("--room={bad}")])
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "--room {bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--room"), "{err}");
    }
}
