//! `plan`, `predict`, `check` and `advise` end to end on the shipped examples:
//! exit codes, the key numbers (from `--json`, and as the text tables show
//! them), and the error paths. The numbers are cross-checked against the
//! library where it computes them independently of the command.

use plansight::sequence::Project;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tasks(name: &str) -> String {
    root()
        .join(format!("tasks/{name}.toml"))
        .to_string_lossy()
        .into_owned()
}

fn plansight(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(args)
        .output()
        .unwrap()
}

/// Runs and expects `code`; returns stdout.
fn expect(args: &[&str], code: i32) -> String {
    let out = plansight(args);
    assert_eq!(
        out.status.code(),
        Some(code),
        "{args:?}\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn json(args: &[&str], code: i32) -> Value {
    let text = expect(args, code);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{args:?}: {e}\n{text}"))
}

/// The text row of a table that starts with `first` (its whitespace-split cells).
fn row<'a>(text: &'a str, first: &str) -> Vec<&'a str> {
    text.lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .find(|c| c.first() == Some(&first))
        .unwrap_or_else(|| panic!("no row `{first}` in\n{text}"))
}

fn strs(v: &Value) -> Vec<&str> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap())
        .collect()
}

const SEED: [&str; 6] = ["b", "c", "e", "g", "i", "k"];

#[test]
fn plan_lists_the_build_sequence_in_text_and_json() {
    let t = tasks("seed-site");
    let p = Project::load(&t).unwrap();
    let v = json(&["plan", &t, "--json"], 0);
    assert_eq!(
        (&v["walls"], &v["reflectors"], &v["stations"], &v["fixed"]),
        (&6.into(), &4.into(), &6.into(), &0.into())
    );
    assert!(v["never_built"].as_array().unwrap().is_empty());
    let rows = v["tasks"].as_array().unwrap();
    let ids: Vec<&str> = rows.iter().map(|r| r["task"].as_str().unwrap()).collect();
    assert_eq!(ids, SEED);
    let text = expect(&["plan", &t], 0);
    assert!(text.contains("6 walls, 4 reflectors, 6 stations, 0 fixed structures"));
    for (k, r) in rows.iter().enumerate() {
        // One plate per task, built after the robot localized: k stand at task k.
        assert_eq!(r["standing"], k, "{r}");
        assert_eq!(strs(&r["build"]), [format!("2{k}").as_str()], "{r}");
        let planned = &p.tasks[k].planned;
        let (x, y, th) = (
            r["planned"]["x"].as_f64().unwrap(),
            r["planned"]["y"].as_f64().unwrap(),
            r["planned"]["theta"].as_f64().unwrap(),
        );
        assert!((x - planned.translation.x).abs() < 1e-9, "{r}");
        assert!((y - planned.translation.y).abs() < 1e-9, "{r}");
        assert!((th - planned.rotation.angle()).abs() < 1e-9, "{r}");
        // The text row: task, station, x, y, θ in degrees, standing, built here.
        let c = row(&text, ids[k]);
        assert_eq!(c.len(), 7, "{c:?}");
        assert_eq!(c[1], ids[k]);
        assert!((c[2].parse::<f64>().unwrap() - x).abs() < 6e-4, "{c:?}");
        assert!((c[3].parse::<f64>().unwrap() - y).abs() < 6e-4, "{c:?}");
        assert!(
            (c[4].parse::<f64>().unwrap() - th.to_degrees()).abs() < 6e-3,
            "{c:?}"
        );
        assert_eq!(c[5], k.to_string());
        assert_eq!(c[6], format!("2{k}"));
    }
}

#[test]
fn predict_gives_the_working_conditions_and_what_is_in_view() {
    let t = tasks("seed-site");
    let v = json(&["predict", &t, "--json"], 0);
    let rows = v["tasks"].as_array().unwrap();
    let get = |k: &str| -> Vec<u64> { rows.iter().map(|r| r[k].as_u64().unwrap()).collect() };
    // Reflectors at b, both from c (the first plate stands), walls only at k
    // (README, seed site; paper §4).
    assert_eq!(get("condition"), [1, 2, 2, 2, 2, 3]);
    // Each new plate hides a reflector and is one more wall in view.
    assert_eq!(get("reflectors_visible"), [4, 3, 2, 2, 1, 0]);
    assert_eq!(get("walls_visible"), [0, 1, 2, 3, 4, 5]);
    for (k, r) in rows.iter().enumerate() {
        // Only the visible reflectors are listed.
        let visible = r["reflectors"].as_array().unwrap();
        assert_eq!(
            visible.len() as u64,
            r["reflectors_visible"].as_u64().unwrap(),
            "{r}"
        );
        assert!(
            visible.iter().all(|x| x["hits"].as_u64().unwrap() >= 3),
            "{r}"
        );
        assert_eq!(r["beams"], 2117, "0.17° over 360°");
        assert!(r["total_hits"].as_u64().unwrap() <= 2117);
        // One wall more stands at each task; the visible walls are listed, or
        // named when the same as at the task before.
        assert_eq!(r["walls_standing"], k as u64, "{r}");
        let listed =
            r["walls"].as_array().unwrap().len() + r["walls_unchanged"].as_array().unwrap().len();
        assert!(listed as u64 >= r["walls_visible"].as_u64().unwrap(), "{r}");
        for w in r["walls"].as_array().unwrap() {
            assert!(
                w["hits"].as_u64().unwrap() > 0 && w["intervals"][0]["from"].is_array(),
                "{w}"
            );
        }
    }
    // The text table shows the same conditions.
    let text = expect(&["predict", &t], 0);
    for (id, cond) in SEED.iter().zip([1, 2, 2, 2, 2, 3]) {
        assert_eq!(row(&text, id)[2], cond.to_string(), "{text}");
    }
    // --task: that task only.
    let one = expect(&["predict", &t, "--task", "e"], 0);
    assert_eq!(row(&one, "e")[2], "2");
    assert!(
        SEED.iter()
            .filter(|s| **s != "e")
            .all(|s| !one.lines().any(|l| l.starts_with(&format!("{s} ")))),
        "{one}"
    );
    let v = json(&["predict", &t, "--task", "k", "--json"], 0);
    assert_eq!(v["tasks"].as_array().unwrap().len(), 1);
    assert_eq!(v["tasks"][0]["condition"], 3);

    // The hidden corner: T3 sees walls only.
    let v = json(&["predict", &tasks("hidden-corner"), "--json"], 0);
    let c: Vec<u64> = v["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["condition"].as_u64().unwrap())
        .collect();
    assert_eq!(c, [1, 2, 3, 2]);
}

/// A copy of the seed site's task file with a 0.2 m lidar: at b nothing is in
/// reach (no plate stands yet, the reflectors are metres away).
fn short_lidar(dir: &Path) -> String {
    let text = std::fs::read_to_string(tasks("seed-site")).unwrap();
    let plan = root().join("plans/seed-site.dxf");
    let t = text
        .replace(
            "\"../plans/seed-site.dxf\"",
            &format!("{:?}", plan.to_str().unwrap()),
        )
        .replace("max_range_m = 30.0", "max_range_m = 0.2");
    assert_ne!(t, text);
    let path = dir.join("short.toml");
    std::fs::write(&path, t).unwrap();
    path.to_string_lossy().into_owned()
}

#[test]
fn predict_exits_1_where_nothing_is_in_view() {
    let dir = tempfile::tempdir().unwrap();
    let t = short_lidar(dir.path());
    let v = json(&["predict", &t, "--json"], 1);
    assert_eq!(v["tasks"][0]["task"], "b");
    assert_eq!(v["tasks"][0]["condition"], 0);
    let text = expect(&["predict", &t, "--task", "b"], 1);
    assert_eq!(row(&text, "b")[2], "0", "{text}");
}

#[test]
fn check_gives_each_stations_verdict_and_where_reflectors_are_lost() {
    // The hidden corner: T3 UNLOCALIZABLE (exit 1), x free along the corridor.
    let t = tasks("hidden-corner");
    let v = json(&["check", &t, "--json"], 1);
    let verdicts: Vec<&str> = v["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["verdict"].as_str().unwrap())
        .collect();
    assert_eq!(verdicts, ["OK", "OK", "UNLOCALIZABLE", "OK"]);
    let t3 = &v["tasks"][2];
    assert!(t3["sigma_x_mm"].is_null(), "{t3}");
    // OK: 3σ within the 10 mm / 0.5° tolerance, on every axis.
    for r in v["tasks"].as_array().unwrap() {
        if r["verdict"] == "OK" {
            for (k, tol) in [
                ("sigma_x_mm", 10.0),
                ("sigma_y_mm", 10.0),
                ("sigma_theta_deg", 0.5),
            ] {
                let s = r[k].as_f64().unwrap();
                assert!(s > 0.0 && 3.0 * s <= tol, "{} {k} = {s}", r["task"]);
            }
        }
    }
    let text = expect(&["check", &t], 1);
    for (id, want) in ["T1", "T2", "T3", "T4"].iter().zip(&verdicts) {
        assert_eq!(row(&text, id).last(), Some(want), "{text}");
    }
    assert_eq!(row(&text, "T3")[4], "free", "{text}");
    assert!(
        text.contains("UNLOCALIZABLE at T3: run `plansight advise`"),
        "{text}"
    );
    let lost: Vec<(&str, &str)> = v["reflectors_lost"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["id"].as_str().unwrap(), r["first_task"].as_str().unwrap()))
        .collect();
    assert_eq!(
        lost,
        [("R1", "T3"), ("R2", "T3"), ("R3", "T2"), ("R4", "T2")]
    );

    // The seed site: every station OK (exit 0); each reflector is lost at the
    // first task whose prediction no longer sees it.
    let t = tasks("seed-site");
    let v = json(&["check", &t, "--json"], 0);
    assert!(
        v["tasks"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r["verdict"] == "OK")
    );
    let predicted = json(&["predict", &t, "--json"], 0);
    for r in v["reflectors_lost"].as_array().unwrap() {
        let id = r["id"].as_str().unwrap();
        let first = predicted["tasks"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| {
                // Only the visible reflectors are listed: lost where it is not.
                !t["reflectors"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|x| x["id"] == id)
            })
            .map(|t| t["task"].as_str().unwrap());
        assert_eq!(r["first_task"].as_str(), first, "{id}");
    }
    let firsts: Vec<&str> = v["reflectors_lost"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["first_task"].as_str().unwrap())
        .collect();
    assert_eq!(firsts, ["k", "i", "e", "c"]);
    let text = expect(&["check", &t], 0);
    assert!(
        SEED.iter().all(|s| row(&text, s).last() == Some(&"OK")),
        "{text}"
    );
}

#[test]
fn advise_adds_one_reflector_that_makes_the_hidden_corner_ok() {
    let t = tasks("hidden-corner");
    let v = json(&["advise", &t, "--json"], 0);
    let before: Vec<&str> = v["before"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["verdict"].as_str().unwrap())
        .collect();
    assert_eq!(before, ["OK", "OK", "UNLOCALIZABLE", "OK"]);
    let after = v["after"].as_array().unwrap();
    assert_eq!(after.len(), 4);
    assert!(after.iter().all(|r| r["verdict"] == "OK"), "{v}");
    let pos = v["positions"].as_array().unwrap();
    assert_eq!(pos.len(), 1, "{v}");
    assert_eq!(pos[0]["id"], "ADV1");
    assert_eq!(strs(&pos[0]["rescues"]), ["T3"]);
    assert!(strs(&pos[0]["seen_from"]).contains(&"T3"));
    // In the corridor (y 3.0..4.5 m), clear of its walls.
    let (x, y) = (pos[0]["x"].as_f64().unwrap(), pos[0]["y"].as_f64().unwrap());
    assert!(y > 3.35 && y < 4.15, "{x} {y}");
    assert!(v["candidates"].as_u64().unwrap() > 100);

    let text = expect(&["advise", &t], 0);
    assert!(text.contains("Not OK without new reflectors: T3"), "{text}");
    assert!(
        text.contains(&format!(
            "1. ADV1 at x = {x:.3} m, y = {y:.3} m — rescues: T3"
        )),
        "{text}"
    );
    assert!(text.contains("With these, every station is OK."), "{text}");

    // --write: a copy of the drawing with ADV1 where advised; checked again
    // with it, every station is OK.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("advised.dxf");
    expect(&["advise", &t, "--write", out.to_str().unwrap()], 0);
    let plan = plansight::plan::SitePlan::load(&out, &Default::default()).unwrap();
    let adv = plan.reflectors.iter().find(|r| r.id == "ADV1").unwrap();
    assert!((adv.center.x - x).abs() < 1e-6 && (adv.center.y - y).abs() < 1e-6);

    // Candidates along the fixed structures cannot help T3: none is advised,
    // the text says T3 is still not OK, and the exit code says the check failed.
    let text = expect(&["advise", &t, "--candidates", "fixed", "--add", "2"], 1);
    assert!(
        text.contains("No candidate position improves any station."),
        "{text}"
    );
    assert!(text.contains("Still not OK: T3 UNLOCALIZABLE"), "{text}");

    // The shipped examples need none.
    let v = json(&["advise", &tasks("seed-site"), "--json"], 0);
    assert!(v["positions"].as_array().unwrap().is_empty(), "{v}");
    assert!(
        v["after"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r["verdict"] == "OK")
    );
}

#[test]
fn plan_predict_check_advise_name_a_missing_task_file_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-tasks.toml");
    let missing = missing.to_str().unwrap();
    for cmd in ["plan", "predict", "check", "advise"] {
        for json in [false, true] {
            let mut args = vec![cmd, missing];
            if json {
                args.push("--json");
            }
            let out = plansight(&args);
            assert_eq!(out.status.code(), Some(2), "{args:?}");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(
                err.contains(missing) && err.contains("cannot read task file"),
                "{args:?}: {err}"
            );
            assert!(out.stdout.is_empty(), "{args:?}: wrote to stdout");
        }
    }
    // An unknown task: exit 2, naming it and the tasks there are.
    let out = plansight(&["predict", &tasks("seed-site"), "--task", "zz"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no task `zz`") && err.contains("b, c, e, g, i, k"),
        "{err}"
    );
    // advise refuses to overwrite the drawing it read.
    let drawing = root().join("plans/hidden-corner.dxf");
    let before = std::fs::read(&drawing).unwrap();
    let out = plansight(&[
        "advise",
        &tasks("hidden-corner"),
        "--write",
        drawing.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("refusing to overwrite"));
    assert_eq!(std::fs::read(&drawing).unwrap(), before);
}
