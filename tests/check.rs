//! `check` and `advise` (issue 8): the predicted σ against the Monte Carlo
//! spread of the real estimators, the built-to-fail hidden corner and its fix,
//! the reflector-loss table, the DXF copy, and bad input.

#[path = "check/montecarlo.rs"]
mod montecarlo;
#[path = "check/sites.rs"]
mod sites;

use montecarlo::{Source, spread};
use plansight::check::{
    AdviseParams, CandidateSource, StationModel, Verdict, advise, check_project, write_advice_dxf,
};
use plansight::plan::{ImportOptions, SitePlan};
use plansight::sequence::Project;
use plansight::visibility::WorkingCondition;

fn shipped(name: &str) -> Project {
    Project::load(format!("{}/tasks/{name}.toml", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// Stations where the estimator, not the prediction, falls short, listed so
/// the test says when the estimator catches up. Empty since gb-model stopped
/// matching the hidden faces where two plates abut (seed-site `k` was 4.3× the
/// wall bound in x before).
const ESTIMATOR_SHORTFALL: &[(&str, &str)] = &[];

/// Validates every station of `p` whose source can be checked: reflectors at
/// condition 1, walls at condition 3, at condition 2 the fusion when both
/// sources alone fix a pose (else the one that does). Returns the failures
/// (empirical/predicted σ outside 0.7..1.3 on an axis; 0.6..1.3 for the
/// reflector-only heading) and the stations checked.
fn validate(name: &str, p: &Project, runs: u64) -> (Vec<String>, usize) {
    let mut failures = Vec::new();
    let mut checked = 0;
    for k in 0..p.tasks.len() {
        let s = StationModel::new(p, k);
        let (refl, walls) = (s.reflectors().is_determined(), s.walls().is_determined());
        let (source, acc) = match (s.prediction.condition, refl, walls) {
            (WorkingCondition::ReflectorsOnly, true, _) => (Source::Reflectors, s.reflectors()),
            (WorkingCondition::WallsOnly, _, true) => (Source::Walls, s.walls()),
            (WorkingCondition::ReflectorsAndWalls, true, true) => (Source::Fused, s.fused()),
            (WorkingCondition::ReflectorsAndWalls, true, false) => {
                (Source::Reflectors, s.reflectors())
            }
            (WorkingCondition::ReflectorsAndWalls, false, true) => (Source::Walls, s.walls()),
            _ => continue,
        };
        let cov = acc
            .covariance
            .expect("a determined source has a covariance");
        let predicted = [cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt(), cov[(2, 2)].sqrt()];
        let m = spread(p, k, source, runs);
        checked += 1;
        let ratio: Vec<f64> = (0..3).map(|i| m.std[i] / predicted[i]).collect();
        eprintln!(
            "{name} {:<6} {:?}: predicted {:.3} {:.3} mm {:.4}° | empirical {:.3} {:.3} mm {:.4}° | ratio {:.2} {:.2} {:.2} | {} failed",
            p.tasks[k].id,
            source,
            predicted[0] * 1e3,
            predicted[1] * 1e3,
            predicted[2].to_degrees(),
            m.std[0] * 1e3,
            m.std[1] * 1e3,
            m.std[2].to_degrees(),
            ratio[0],
            ratio[1],
            ratio[2],
            m.failures
        );
        let bias: Vec<f64> = (0..3).map(|i| m.mean[i] / predicted[i]).collect();
        eprintln!(
            "{name} {:<6} bias {:.3} {:.3} mm {:.4}° = {:.2} {:.2} {:.2} predicted σ",
            p.tasks[k].id,
            m.mean[0] * 1e3,
            m.mean[1] * 1e3,
            m.mean[2].to_degrees(),
            bias[0],
            bias[1],
            bias[2]
        );
        // The reflector fit beats the linearised prediction in heading at short
        // range (many beams per reflector; see check::accuracy): allowed on the
        // safe side down to 0.6 for the reflector-only heading.
        let band = |axis: usize| {
            if source == Source::Reflectors && axis == 2 {
                0.6..=1.3
            } else {
                0.7..=1.3
            }
        };
        let within = (0..3).all(|i| band(i).contains(&ratio[i]));
        if ESTIMATOR_SHORTFALL.contains(&(name, p.tasks[k].id.as_str())) {
            if within {
                failures.push(format!(
                    "{name} {}: now within ±30 %: remove it from ESTIMATOR_SHORTFALL",
                    p.tasks[k].id
                ));
            }
            continue;
        }
        if m.failures * 10 > runs as usize {
            failures.push(format!(
                "{name} {}: {} runs failed",
                p.tasks[k].id, m.failures
            ));
        }
        for (i, (axis, r)) in ["x", "y", "θ"].iter().zip(&ratio).enumerate() {
            if !band(i).contains(r) {
                failures.push(format!(
                    "{name} {} {source:?} {axis}: empirical/predicted = {r:.2}",
                    p.tasks[k].id
                ));
            }
            // The spread is about the mean: a constant error would pass the
            // band. Measured |mean| ≤ 0.44 predicted σ at every station but
            // seed-site i (0.73 in x: gb-model's plate ends, tests/gb_model.rs);
            // 100 runs estimate a mean to 0.1 σ. A 1.5 mm bias is 1.1 σ at
            // seed-site b (reflectors, σ 1.3 mm) and 3–14 σ at the wall stations.
            if bias[i].abs() > 0.9 {
                failures.push(format!(
                    "{name} {} {source:?} {axis}: bias {:.2} predicted σ",
                    p.tasks[k].id, bias[i]
                ));
            }
        }
    }
    (failures, checked)
}

#[test]
fn predicted_sigma_matches_the_monte_carlo_spread_on_the_shipped_sites() {
    let mut failures = Vec::new();
    let mut checked = 0;
    for name in ["seed-site", "demo-floor", "hidden-corner"] {
        let (f, n) = validate(name, &shipped(name), 100);
        failures.extend(f);
        checked += n;
    }
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(checked >= 15, "only {checked} stations validated");
}

#[test]
fn predicted_sigma_matches_the_monte_carlo_spread_on_generated_sites() {
    let dir = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    let mut checked = 0;
    for seed in [3, 11] {
        let p = sites::generated_site(dir.path(), seed);
        let (f, n) = validate(&format!("generated-{seed}"), &p, 100);
        failures.extend(f);
        checked += n;
    }
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(checked >= 4, "only {checked} stations validated");
}

#[test]
fn hidden_corner_is_unlocalizable_in_the_corridor_and_one_advised_reflector_fixes_it() {
    let p = shipped("hidden-corner");
    let report = check_project(&p);
    let verdicts: Vec<(&str, Verdict)> = report
        .tasks
        .iter()
        .map(|t| (t.task.as_str(), t.verdict))
        .collect();
    assert_eq!(
        verdicts,
        [
            ("T1", Verdict::Ok),
            ("T2", Verdict::Ok),
            ("T3", Verdict::Unlocalizable),
            ("T4", Verdict::Ok)
        ]
    );
    let t3 = &report.tasks[2];
    // Every reflector hidden, only the corridor's parallel faces: x is free,
    // y and heading are still known from the walls; no division by zero.
    assert!(t3.reflectors_visible.is_empty());
    assert_eq!(t3.sigma_x_mm, None);
    assert!(t3.sigma_y_mm.unwrap() < 1.0);
    assert_eq!(
        t3.weakest.direction_deg.map(|d| d.round() % 180.0),
        Some(0.0)
    );
    assert!(report.any_unlocalizable());
    // The corridor walls hide R1 and R2 at T3, R3 and R4 already at T2.
    let lost: Vec<(&str, Option<&str>)> = report
        .reflectors_lost
        .iter()
        .map(|r| (r.id.as_str(), r.first_task.as_deref()))
        .collect();
    assert_eq!(
        lost,
        [
            ("R1", Some("T3")),
            ("R2", Some("T3")),
            ("R3", Some("T2")),
            ("R4", Some("T2"))
        ]
    );

    let advice = advise(&p, &AdviseParams::default()).unwrap();
    assert_eq!(advice.positions.len(), 1, "{advice:#?}");
    let a = &advice.positions[0];
    assert_eq!(
        (a.id.as_str(), a.rescues.as_slice()),
        ("ADV1", &["T3".to_string()][..])
    );
    assert!(advice.all_ok);
    // Inside the corridor or in view through its ends, clear of its walls.
    assert!(a.y > 3.0 + 0.35 && a.y < 4.5 - 0.35, "{a:?}");
    // Re-checked with the reflector in the drawing: every station OK.
    let mut fixed = p.clone();
    fixed
        .plan
        .reflectors
        .extend(advice.reflectors("REFLECTORS"));
    let again = check_project(&fixed);
    assert!(
        again.tasks.iter().all(|t| t.verdict == Verdict::Ok),
        "{}",
        again.render_table()
    );
    assert!(
        again.tasks[2]
            .reflectors_visible
            .contains(&"ADV1".to_string())
    );
}

#[test]
fn shipped_examples_need_no_reflector() {
    for name in ["seed-site", "demo-floor"] {
        let p = shipped(name);
        let report = check_project(&p);
        assert!(!report.any_unlocalizable(), "{}", report.render_table());
        let advice = advise(&p, &AdviseParams::default()).unwrap();
        assert!(advice.positions.is_empty() && advice.all_ok);
    }
}

#[test]
fn advised_reflectors_are_written_into_a_copy_of_the_drawing() {
    let p = shipped("hidden-corner");
    let advice = advise(&p, &AdviseParams::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("advised.dxf");
    write_advice_dxf(&p, &advice, &out).unwrap();
    let plan = SitePlan::load(&out, &ImportOptions::default()).unwrap();
    assert_eq!(plan.reflectors.len(), p.plan.reflectors.len() + 1);
    let adv = plan.reflectors.iter().find(|r| r.id == "ADV1").unwrap();
    let a = &advice.positions[0];
    assert!((adv.center.x - a.x).abs() < 1e-6 && (adv.center.y - a.y).abs() < 1e-6);
    assert!((adv.diameter - 0.1).abs() < 1e-9);
    assert_eq!(adv.source.layer, "REFLECTORS");
    assert_eq!(plan.walls.len(), p.plan.walls.len());
    // The original is never the target.
    let err = write_advice_dxf(&p, &advice, &p.plan.path).unwrap_err();
    assert!(err.to_string().contains("refusing to overwrite"), "{err}");
}

#[test]
fn advise_rejects_bad_spacing_and_too_fine_grids() {
    let p = shipped("hidden-corner");
    for bad in [0.0, -1.0, f64::NAN] {
        let e = advise(
            &p,
            &AdviseParams {
                spacing_m: Some(bad),
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("--spacing"), "{e}");
    }
    let e = advise(
        &p,
        &AdviseParams {
            spacing_m: Some(0.001),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("candidate positions"), "{e}");
}

#[test]
fn candidates_along_fixed_structures_cannot_fix_the_hidden_corner() {
    // The columns stand west, out of the corridor's view: no column-mounted
    // reflector helps T3, and advise says so instead of adding useless ones.
    let p = shipped("hidden-corner");
    let advice = advise(
        &p,
        &AdviseParams {
            candidates: CandidateSource::Fixed,
            add: 2,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(advice.candidates > 0);
    assert!(advice.positions.is_empty(), "{advice:#?}");
    assert!(!advice.all_ok);
}

#[test]
fn check_json_has_the_documented_fields() {
    let v = serde_json::to_value(check_project(&shipped("hidden-corner"))).unwrap();
    let t3 = &v["tasks"][2];
    assert_eq!(t3["task"], "T3");
    assert_eq!(t3["verdict"], "UNLOCALIZABLE");
    assert!(t3["sigma_x_mm"].is_null() && t3["sigma_y_mm"].is_number());
    assert!(t3["sigma_theta_deg"].is_number() && t3["reflector_dop"].is_null());
    assert!(v["tasks"][0]["reflector_dop"].is_number());
    assert_eq!(v["reflectors_lost"][0]["id"], "R1");
    assert_eq!(v["reflectors_lost"][0]["first_task"], "T3");
}
