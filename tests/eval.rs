//! `plansight eval`: the paper's §5 experiment by Monte Carlo on the seed site —
//! every station × method present, the CSV and JSON agree, the statistics are
//! ordered, fused stays near the truth, the plots are well-formed SVG.

use plansight::pipeline::{ExtraMethods, Runner, ScanSource};
use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

const METHODS: [&str; 7] = [
    "arti-ref-m",
    "all-icp",
    "all-kdt-icp",
    "gb-kdt-icp",
    "malobal",
    "gb-model",
    "fused",
];
const STATIONS: [&str; 6] = ["b", "c", "e", "g", "i", "k"];
const RUNS: usize = 4;

fn plansight(args: &[&str], cwd: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

/// Whether `method` localizes at seed-site station `task` (in every run: the
/// simulated true poses stay within half the tolerance of the plan).
fn gives_pose(task: &str, method: &str) -> bool {
    match method {
        // i sees only R1 (P4 hides R2), k no reflector at all.
        "arti-ref-m" => !matches!(task, "i" | "k"),
        // No previous station at b.
        "all-icp" | "all-kdt-icp" => task != "b",
        // ... and at c the previous station b had no building in view.
        "gb-kdt-icp" => !matches!(task, "b" | "c"),
        // No wall stands at b yet.
        "gb-model" => task != "b",
        // Reflectors at b .. g, walls from c on.
        "malobal" | "fused" => true,
        _ => unreachable!("{method}"),
    }
}

/// A CSV line split on commas (the seed site's ids need no quoting).
fn cells(line: &str) -> Vec<&str> {
    line.split(',').collect()
}

fn opt(cell: &str) -> Option<f64> {
    (!cell.is_empty()).then(|| cell.parse::<f64>().unwrap())
}

/// Every element of an XML tree, depth first.
fn elements(e: &xmltree::Element) -> Vec<&xmltree::Element> {
    let mut v = vec![e];
    for c in &e.children {
        v.extend(elements(c));
    }
    v
}

#[test]
fn eval_on_the_seed_site_reports_every_station_and_method() {
    let dir = tempfile::tempdir().unwrap();
    let out = plansight(
        &[
            "eval",
            "--runs",
            &RUNS.to_string(),
            "--quiet",
            "--out",
            "ev",
        ],
        dir.path(),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The terminal table names every method.
    for m in METHODS {
        assert!(stdout.contains(m), "table lacks {m}:\n{stdout}");
    }
    let ev = dir.path().join("ev");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ev.join("eval.json")).unwrap()).unwrap();
    assert_eq!(json["runs"], RUNS);
    let rows = json["rows"].as_array().unwrap();
    assert_eq!(rows.len(), STATIONS.len() * METHODS.len());
    let mut by_key: HashMap<(String, String), &serde_json::Value> = HashMap::new();
    for r in rows {
        let key = (
            r["task"].as_str().unwrap().to_string(),
            r["method"].as_str().unwrap().to_string(),
        );
        assert!(by_key.insert(key, r).is_none(), "duplicate row {r}");
    }
    for s in STATIONS {
        for m in METHODS {
            let r = by_key[&(s.to_string(), m.to_string())];
            assert_eq!(r["runs"], RUNS);
            let with_pose = r["with_pose"].as_u64().unwrap() as usize;
            let expected = if gives_pose(s, m) { RUNS } else { 0 };
            assert_eq!(with_pose, expected, "{s} {m}: {r}");
            for q in ["position", "heading"] {
                let med = r[format!("{q}_median_mm").as_str()]
                    .as_f64()
                    .or(r[format!("{q}_median_deg").as_str()].as_f64());
                let p95 = r[format!("{q}_p95_mm").as_str()]
                    .as_f64()
                    .or(r[format!("{q}_p95_deg").as_str()].as_f64());
                assert_eq!(med.is_some(), with_pose > 0, "{s} {m} {q}");
                if let (Some(med), Some(p95)) = (med, p95) {
                    assert!(0.0 <= med && med <= p95, "{s} {m} {q}: {med} > {p95}");
                }
            }
            // The ICPs count their iterations and passes wherever they gave a
            // pose; point-to-point pairs once per iteration and once more at
            // the end (plus one per accelerated jump taken back).
            let (it, passes) = (r["median_iterations"].as_f64(), r["median_passes"].as_f64());
            let icp = matches!(m, "all-icp" | "all-kdt-icp" | "gb-kdt-icp" | "gb-model");
            assert_eq!(it.is_some(), icp && with_pose > 0, "{s} {m}: {r}");
            assert_eq!(passes.is_some(), it.is_some(), "{s} {m}: {r}");
            if let (Some(it), Some(passes), false) = (it, passes, m == "gb-model") {
                assert!(passes >= it + 1.0, "{s} {m}: {r}");
            }
        }
        // fused: the wall / reflector estimates are millimetre-accurate here
        // (README: < 3 mm from the truth).
        let f = by_key[&(s.to_string(), "fused".to_string())];
        let med = f["position_median_mm"].as_f64().unwrap();
        // (4 runs; measured ≤ 1.18 mm (c) and ≤ 0.085° (i): about 2×.)
        assert!(med < 2.4, "fused at {s}: median {med} mm");
        assert!(f["heading_median_deg"].as_f64().unwrap() < 0.17, "{f}");
    }
    // Brute force and the k-d tree find the same neighbours, so all-icp and
    // all-kdt-icp end at the same poses after the same iterations (their
    // times are the benches' business).
    let f =
        |s: &str, m: &str, k: &str| by_key[&(s.to_string(), m.to_string())][k].as_f64().unwrap();
    for s in &STATIONS[1..] {
        for k in [
            "position_median_mm",
            "heading_median_deg",
            "median_iterations",
        ] {
            let (brute, tree) = (f(s, "all-icp", k), f(s, "all-kdt-icp", k));
            assert!(
                (brute - tree).abs() < 1e-9,
                "{s} {k}: {brute} against {tree}"
            );
        }
    }

    // The CSV holds the same numbers as the JSON, row for row.
    let csv = std::fs::read_to_string(ev.join("eval.csv")).unwrap();
    let mut lines = csv.lines();
    let header = cells(lines.next().unwrap());
    assert_eq!(header[..4], ["task", "station", "condition", "method"]);
    let data: Vec<&str> = lines.collect();
    assert_eq!(data.len(), rows.len());
    for (line, r) in data.iter().zip(rows) {
        let c = cells(line);
        assert_eq!(c.len(), header.len(), "{line}");
        for (name, cell) in header.iter().zip(&c) {
            let j = &r[*name];
            match j {
                serde_json::Value::String(s) => assert_eq!(cell, s, "{name}"),
                serde_json::Value::Null => assert!(cell.is_empty(), "{name}: {cell}"),
                serde_json::Value::Number(n) => {
                    let v = opt(cell).unwrap();
                    let n = n.as_f64().unwrap();
                    assert!(
                        (v - n).abs() <= 1e-6 * n.abs().max(1.0),
                        "{name}: {v} vs {n}"
                    );
                }
                _ => panic!("unexpected JSON field {name}: {j}"),
            }
        }
    }

    // The plots parse as XML; one series per method that gave a value.
    for (file, series) in [
        ("eval-position.svg", 7),
        ("eval-heading.svg", 7),
        ("eval-time.svg", 7),
    ] {
        let text = std::fs::read_to_string(ev.join(file)).unwrap();
        let root = xmltree::Element::parse(text.as_bytes())
            .unwrap_or_else(|e| panic!("{file} is not well-formed: {e}"));
        assert_eq!(root.name, "svg");
        let all = elements(&root);
        let groups: Vec<&&xmltree::Element> = all
            .iter()
            .filter(|e| e.attributes.get("class").map(String::as_str) == Some("series"))
            .collect();
        let names: Vec<&str> = groups
            .iter()
            .map(|g| g.attributes["data-method"].as_str())
            .collect();
        assert_eq!(groups.len(), series, "{file}: {names:?}");
        assert_eq!(names, METHODS, "{file}");
        // A point per station with a value: errors where the method gave a pose,
        // times wherever it ran (the scan-to-scan methods not at the first station).
        for g in groups {
            let m = g.attributes["data-method"].as_str();
            let points = elements(g)
                .iter()
                .filter(|e| e.attributes.get("class").map(String::as_str) == Some("point"))
                .count();
            let expected = if file == "eval-time.svg" {
                STATIONS.len() - usize::from(m.contains("icp"))
            } else {
                STATIONS.iter().filter(|s| gives_pose(s, m)).count()
            };
            assert_eq!(points, expected, "{file} {m}");
        }
    }
}

#[test]
fn eval_with_an_unknown_task_file_exits_2_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = plansight(
        &["eval", "no-such-tasks.toml", "--runs", "1", "--quiet"],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no-such-tasks.toml"), "{err}");
    assert!(
        !dir.path().join("out").exists(),
        "wrote output for a missing task file"
    );

    let out = plansight(&["eval", "--runs", "0", "--quiet"], dir.path());
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--runs must be at least 1"));
}

#[test]
fn eval_draws_true_poses_as_far_off_as_asked_and_refuses_negative_offsets() {
    let dir = tempfile::tempdir().unwrap();
    let out = plansight(
        &[
            "eval",
            "--runs",
            "1",
            "--offset-mm",
            "30",
            "--heading-deg",
            "1",
            "--json",
            "--out",
            "ev",
        ],
        dir.path(),
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["max_offset_mm"].as_f64(), Some(30.0), "{v}");
    assert!(
        (v["max_heading_deg"].as_f64().unwrap() - 1.0).abs() < 1e-12,
        "{v}"
    );

    // The poses drawn: eval's run 0 is the runner of seed 1 (the default) on
    // scans from true poses up to 30 mm / 1° off the plan. The same runner here
    // gives every method's error exactly as the report has it, so those are the
    // poses eval localized (with the default 5 mm / 0.25° the errors differ).
    let p = plansight::sequence::Project::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tasks/seed-site.toml"
    ))
    .unwrap();
    let (off, head) = (0.03, 1f64.to_radians());
    let mut runner = Runner::new(&p, ScanSource::simulated(off, head), 1)
        .with_extra(ExtraMethods { all_points: true });
    let rows = v["rows"].as_array().unwrap();
    let mut compared = 0;
    for k in 0..p.tasks.len() {
        let rec = runner.step(k).unwrap();
        for m in &rec.methods {
            let row = rows
                .iter()
                .find(|r| r["task"] == rec.task && r["method"] == m.method.as_str())
                .unwrap();
            let got = row["position_median_mm"].as_f64();
            let want = m.error_to_truth.map(|e| e[0] * 1000.0);
            assert_eq!(got.is_some(), want.is_some(), "{} {}", rec.task, m.method);
            if let (Some(g), Some(w)) = (got, want) {
                assert!(
                    (g - w).abs() < 1e-6,
                    "{} {}: {g} vs {w}",
                    rec.task,
                    m.method
                );
                compared += 1;
            }
        }
    }
    assert!(compared >= 30, "{compared} errors compared");
    // And those true poses fill the disc and the heading range asked for:
    // uniform in a 30 mm disc (median offset 30/√2 = 21.2 mm), ±1°.
    let mut offsets = Vec::new();
    let mut headings = Vec::new();
    let mut mean = [0.0; 2];
    for seed in 0..50 {
        let r = Runner::new(&p, ScanSource::simulated(off, head), seed);
        for (k, task) in p.tasks.iter().enumerate() {
            let truth = r
                .scan_at(k)
                .unwrap()
                .1
                .expect("simulated scans know the truth");
            let d = truth.translation.vector - task.planned.translation.vector;
            offsets.push(d.norm());
            mean[0] += d.x;
            mean[1] += d.y;
            headings.push(plansight::geom::wrap_angle(
                truth.rotation.angle() - task.planned.rotation.angle(),
            ));
        }
    }
    let n = offsets.len() as f64;
    offsets.sort_by(f64::total_cmp);
    let max_heading = headings.iter().fold(0.0f64, |a, h| a.max(h.abs()));
    let median = offsets[offsets.len() / 2];
    eprintln!(
        "{} true poses: offset max {:.2} mm, median {:.2} mm, mean ({:.2}, {:.2}) mm; heading max {:.4}°",
        offsets.len(),
        offsets.last().unwrap() * 1e3,
        median * 1e3,
        mean[0] / n * 1e3,
        mean[1] / n * 1e3,
        max_heading.to_degrees()
    );
    // Measured: max 29.72 mm, median 22.06 mm, mean (−1.42, 0.88) mm (its
    // sampling error is 0.9 mm), max heading 0.9885°.
    assert!(*offsets.last().unwrap() <= off + 1e-12);
    assert!(*offsets.last().unwrap() >= 0.9 * off);
    assert!(
        (0.018..=0.025).contains(&median),
        "median offset {median} m"
    );
    assert!(mean.iter().all(|m| (m / n).abs() <= 0.003), "{mean:?}");
    assert!(max_heading <= head + 1e-12);
    assert!(max_heading >= 0.95 * head);

    for bad in ["--offset-mm=-1", "--heading-deg=NaN"] {
        let out = plansight(&["eval", "--runs", "1", "--quiet", bad], dir.path());
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("must be non-negative numbers"),
            "{bad:?}: {err}"
        );
    }
}
