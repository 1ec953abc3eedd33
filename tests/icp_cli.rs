//! `plansight icp`: known transforms between CSV clouds (the peers' format) are
//! recovered by every method; bad files are errors naming the file and line.

use std::path::{Path, PathBuf};
use std::process::Command;

fn plansight() -> Command {
    Command::new(env!("CARGO_BIN_EXE_plansight"))
}

/// A 6 m × 4 m room with an inner wall: segments and a dense target sampling.
fn room() -> Vec<[f64; 4]> {
    vec![
        [0.0, 0.0, 6.0, 0.0],
        [6.0, 0.0, 6.0, 4.0],
        [6.0, 4.0, 0.0, 4.0],
        [0.0, 4.0, 0.0, 0.0],
        [3.5, 0.0, 3.5, 1.5],
    ]
}

/// Noise-free scan (sensor frame, beam order) of `segs` from (x, y, θ).
fn scan(segs: &[[f64; 4]], (x, y, th): (f64, f64, f64), beams: usize) -> Vec<[f64; 2]> {
    (0..beams)
        .filter_map(|i| {
            let a = i as f64 * std::f64::consts::TAU / beams as f64;
            let (dx, dy) = ((th + a).cos(), (th + a).sin());
            let r = segs
                .iter()
                .filter_map(|&[x0, y0, x1, y1]| {
                    let (ex, ey) = (x1 - x0, y1 - y0);
                    let den = dx * ey - dy * ex;
                    if den.abs() < 1e-12 {
                        return None;
                    }
                    let (wx, wy) = (x0 - x, y0 - y);
                    let t = (wx * ey - wy * ex) / den;
                    let u = (wx * dy - wy * dx) / den;
                    (t > 1e-9 && (0.0..=1.0).contains(&u)).then_some(t)
                })
                .fold(f64::INFINITY, f64::min);
            r.is_finite().then(|| [r * a.cos(), r * a.sin()])
        })
        .collect()
}

fn write(dir: &Path, name: &str, header: &str, rows: impl Iterator<Item = String>) -> PathBuf {
    let p = dir.join(name);
    let mut text = format!("{header}\n");
    for r in rows {
        text += &r;
        text.push('\n');
    }
    std::fs::write(&p, text).unwrap();
    p
}

fn v_u64(v: &serde_json::Value, key: &str) -> Option<u64> {
    v[key].as_u64()
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn every_method_recovers_the_pose_against_segments_or_a_cloud() {
    let dir = tempfile::tempdir().unwrap();
    let truth = (2.2, 1.3, 0.3);
    let segs = write(
        dir.path(),
        "segments.csv",
        "x0,y0,x1,y1",
        room()
            .into_iter()
            .map(|s| format!("{},{},{},{}", s[0], s[1], s[2], s[3])),
    );
    let src = write(
        dir.path(),
        "source.csv",
        "x,y",
        scan(&room(), truth, 1440)
            .into_iter()
            .map(|[x, y]| format!("{x:.9},{y:.9}")),
    );
    // Target: the walls sampled every 2 mm, world frame (as the peers' model.csv).
    let tgt = write(
        dir.path(),
        "model.csv",
        "x,y",
        room().into_iter().flat_map(|[x0, y0, x1, y1]| {
            let n = ((x1 - x0).hypot(y1 - y0) / 0.002).ceil() as usize;
            (0..=n).map(move |k| {
                let t = k as f64 / n as f64;
                format!("{},{}", x0 + t * (x1 - x0), y0 + t * (y1 - y0))
            })
        }),
    );
    let init = "2.25,1.27,0.31";
    let out = plansight()
        .args(["icp", src.to_str().unwrap(), "--segments"])
        .arg(&segs)
        .args(["--init", init, "--repeat", "3", "--json"])
        .output()
        .unwrap();
    let v = json(&out);
    assert_eq!(v["method"], "gb-model");
    assert!((v["x"].as_f64().unwrap() - truth.0).abs() < 1e-6, "{v}");
    assert!((v["y"].as_f64().unwrap() - truth.1).abs() < 1e-6, "{v}");
    assert!((v["theta"].as_f64().unwrap() - truth.2).abs() < 1e-7, "{v}");
    assert!(v["iterations"].as_u64().unwrap() <= 10, "{v}");
    // A few association passes (the per-point work), at least one on every point.
    let passes = v["passes"].as_u64().unwrap();
    assert!((1..=6).contains(&passes), "{v}");
    assert!(v["median_ms"].as_f64().unwrap() > 0.0);
    assert_eq!(v["repeats"], 3);

    for method in ["all-kdt-icp", "all-icp"] {
        let out = plansight()
            .args(["icp", src.to_str().unwrap(), tgt.to_str().unwrap()])
            .args(["--init", init, "--method", method, "--json"])
            .output()
            .unwrap();
        let v = json(&out);
        assert_eq!(v["method"], method);
        // Point-to-point against a 2 mm sampling: millimetres, not micrometres.
        assert!(
            (v["x"].as_f64().unwrap() - truth.0).abs() < 3e-3,
            "{method}: {v}"
        );
        assert!(
            (v["y"].as_f64().unwrap() - truth.1).abs() < 3e-3,
            "{method}: {v}"
        );
        assert!(
            (v["theta"].as_f64().unwrap() - truth.2).abs() < 1e-3,
            "{method}: {v}"
        );
        // Every iteration pairs once, and the last pairing is one more pass.
        assert!(
            v["passes"].as_u64().unwrap() > v["iterations"].as_u64().unwrap(),
            "{method}: {v}"
        );
    }

    // The paper's iteration as written: as near the truth, never fewer
    // iterations than the accelerated one.
    let run = |extra: &[&str]| {
        let out = plansight()
            .args(["icp", src.to_str().unwrap(), tgt.to_str().unwrap()])
            .args(["--init", init, "--method", "all-kdt-icp", "--json"])
            .args(extra)
            .output()
            .unwrap();
        json(&out)
    };
    let (fast, plain) = (run(&[]), run(&["--no-accelerate"]));
    for v in [&fast, &plain] {
        assert!((v["x"].as_f64().unwrap() - truth.0).abs() < 3e-3, "{v}");
        assert!((v["theta"].as_f64().unwrap() - truth.2).abs() < 1e-3, "{v}");
    }
    assert_eq!(
        plain["passes"].as_u64(),
        plain["iterations"].as_u64().map(|i| i + 1),
        "no jumps to take back: {plain}"
    );
    assert!(
        plain["iterations"].as_u64() >= fast["iterations"].as_u64(),
        "{plain} against {fast}"
    );

    // Downsampled by default: the 2 mm target to its 2 cm voxels' centroids;
    // with --no-downsample every point is matched. Both near the truth.
    let every = run(&["--no-downsample"]);
    let kept = |v: &serde_json::Value| (v["kept"][0].as_u64(), v["kept"][1].as_u64());
    assert_eq!(
        kept(&every),
        (
            v_u64(&every, "source_points"),
            v_u64(&every, "target_items")
        ),
        "{every}"
    );
    let (_, t) = kept(&fast);
    assert!(
        t.unwrap() * 5 < v_u64(&fast, "target_items").unwrap(),
        "{fast}"
    );
    assert!(
        (every["x"].as_f64().unwrap() - truth.0).abs() < 3e-3,
        "{every}"
    );

    // Text output names the method and the timing.
    let out = plansight()
        .args(["icp", src.to_str().unwrap(), "--segments"])
        .arg(&segs)
        .args(["--init", init])
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.starts_with("gb-model: x 2.200000 m  y 1.300000 m"),
        "{text}"
    );
    assert!(text.contains("median"), "{text}");
}

#[test]
fn bad_files_and_arguments_are_errors_naming_the_cause() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write(
        dir.path(),
        "bad.csv",
        "x,y",
        ["1,2".to_string(), "3;4".to_string()].into_iter(),
    );
    let good = write(
        dir.path(),
        "good.csv",
        "x,y",
        ["1,2".to_string()].into_iter(),
    );
    let run = |args: &[&str]| {
        let out = plansight().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        String::from_utf8(out.stderr).unwrap()
    };
    let (b, g) = (bad.to_str().unwrap(), good.to_str().unwrap());
    let e = run(&["icp", b, g, "--init", "0,0,0"]);
    assert!(
        e.contains("bad.csv:3: expected 2 numbers, found 1 fields"),
        "{e}"
    );
    let e = run(&["icp", g, "--init", "0,0,0", "--method", "gb-model"]);
    assert!(e.contains("gb-model needs --segments SEGMENTS.csv"), "{e}");
    let e = run(&["icp", g, "--init", "0,0,0", "--method", "all-icp"]);
    assert!(e.contains("all-icp needs a TARGET.csv"), "{e}");
    let e = run(&["icp", g, g, "--init", "0,0"]);
    assert!(e.contains("not X,Y,THETA"), "{e}");
    let e = run(&["icp", g, g, "--init", "0,0,0", "--method", "ndt"]);
    assert!(e.contains("unknown method `ndt`"), "{e}");
    // One target point is too few for point-to-point.
    let e = run(&["icp", g, g, "--init", "-1,0,0"]);
    assert!(e.contains("fewer than 3 points"), "{e}");
}
