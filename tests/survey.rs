//! Issue 24: reflectors as they really stand. The survey import, the mapping
//! (`map-reflectors`) and the run that reads the mapped survey, on the demo
//! floor with its reflectors mounted 1–5 cm off their drawn spots (seeded)
//! and two of them surveyed exactly.

use plansight::geom::Point;
use plansight::lidar::Scan;
use plansight::mapping::{MapParams, MapStatus, ReflectorMap, map_reflectors};
use plansight::pipeline::{Runner, ScanSource, SimFaults, StationRecord};
use plansight::plan::{SurveyRow, survey_text};
use plansight::sequence::Project;
use plansight::verify::Verdict;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const SURVEYED: [&str; 2] = ["R1", "R3"];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The demo floor's task file with the drawing's absolute path and, when
/// given, `[plan] survey` naming `survey` (written into `dir`).
fn task_file(dir: &Path, survey: Option<&str>) -> PathBuf {
    let text = std::fs::read_to_string(root().join("tasks/demo-floor.toml")).unwrap();
    let plan = root().join("plans/demo-floor.dxf");
    let mut key = format!("file = {:?}", plan.display().to_string());
    if let Some(s) = survey {
        std::fs::write(dir.join("survey.csv"), s).unwrap();
        key.push_str("\nsurvey = \"survey.csv\"");
    }
    let text = text.replace("file = \"../plans/demo-floor.dxf\"", &key);
    assert!(text.contains(&key));
    let path = dir.join("site.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn project(survey: Option<&str>) -> (tempfile::TempDir, Project) {
    let dir = tempfile::tempdir().unwrap();
    let p = Project::load(task_file(dir.path(), survey)).unwrap();
    (dir, p)
}

/// Where each reflector really stands: its drawn spot moved 10–50 mm in a
/// random direction.
fn mounted(drawn: &Project, seed: u64) -> BTreeMap<String, Point> {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5EED_0024 ^ seed);
    (drawn.plan.reflectors.iter())
        .map(|r| {
            let d = rng.random_range(0.010..0.050);
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            (
                r.id.clone(),
                r.center + d * nalgebra::Vector2::new(a.cos(), a.sin()),
            )
        })
        .collect()
}

/// The simulator for `p`: true poses within 2 mm / 0.06° of the plan, its
/// reflectors where they really stand (`truth`), whatever `p` believes.
fn simulator(p: &Project, truth: &BTreeMap<String, Point>) -> ScanSource {
    let moved = (p.plan.reflectors.iter())
        .map(|r| {
            let d = truth[&r.id] - r.center;
            (r.id.clone(), (d.x, d.y))
        })
        .collect();
    ScanSource::Simulate {
        params: Default::default(),
        max_offset_m: 0.002,
        max_heading_rad: 0.001,
        true_poses: BTreeMap::new(),
        faults: SimFaults {
            moved_reflectors: moved,
            ..SimFaults::default()
        },
    }
}

fn scans(p: &Project, truth: &BTreeMap<String, Point>, seed: u64) -> Vec<Scan> {
    let src = simulator(p, truth);
    (0..p.tasks.len())
        .map(|k| src.scan_for(p, seed, k).unwrap().0)
        .collect()
}

/// The survey text of the reflectors `ids` at their true positions (σ
/// default), in the demo floor's millimetres.
fn exact_survey(truth: &BTreeMap<String, Point>, ids: &[&str]) -> String {
    let rows: Vec<SurveyRow> = ids
        .iter()
        .map(|id| SurveyRow {
            id: id.to_string(),
            position: truth[*id],
            sigma_m: 0.001,
            new: false,
        })
        .collect();
    survey_text(&rows, 0.001, "surveyed exactly")
}

/// Maps seed `seed`'s site: the drawn project sees the scans of the true site.
fn map_seed(
    seed: u64,
) -> (
    BTreeMap<String, Point>,
    ReflectorMap,
    Project,
    tempfile::TempDir,
) {
    let (_d, drawn) = project(None);
    let truth = mounted(&drawn, seed);
    let (dir, site) = project(Some(&exact_survey(&truth, &SURVEYED)));
    let scans = scans(&site, &truth, seed);
    let map = map_reflectors(&site, &scans, &MapParams::for_project(&site));
    (truth, map, site, dir)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

const SEEDS: std::ops::RangeInclusive<u64> = 1..=40;

#[test]
fn issue_24_mapped_reflectors_stand_within_2_mm_with_a_consistent_sigma() {
    let (mut errors, mut nees) = (Vec::new(), Vec::new());
    for seed in SEEDS {
        let (truth, map, _, _dir) = map_seed(seed);
        for r in &map.reflectors {
            if SURVEYED.contains(&r.id.as_str()) {
                assert_eq!(r.status, MapStatus::Surveyed);
                continue;
            }
            if r.stations < 3 {
                continue;
            }
            assert_eq!(
                r.status,
                MapStatus::Mapped,
                "seed {seed} {}: {:?}",
                r.id,
                r.status
            );
            let e = r.position.unwrap() - truth[&r.id];
            let c = r.covariance.unwrap();
            errors.push(e.norm());
            nees.push((e.transpose() * c.try_inverse().unwrap() * e)[0]);
            eprintln!(
                "seed {seed} {} n={} err {:.2} mm σ {:.2} mm nees {:.2}",
                r.id,
                r.stations,
                e.norm() * 1e3,
                r.sigma_m.unwrap() * 1e3,
                nees.last().unwrap()
            );
        }
        eprintln!(
            "seed {seed}: χ²/dof {:?} rejected {}",
            map.reduced_chi2, map.rejected
        );
    }
    let med = median(errors.clone());
    let mean_nees = nees.iter().sum::<f64>() / nees.len() as f64;
    eprintln!(
        "{} reflectors: median error {:.2} mm, mean NEES {mean_nees:.2}",
        errors.len(),
        med * 1e3
    );
    assert!(errors.len() >= 40, "{}", errors.len());
    assert!(med < 0.002, "median {:.2} mm", med * 1e3);
    assert!((1.0..=4.0).contains(&mean_nees), "NEES {mean_nees}");
}

/// What a run made of the demo floor: fused position errors of the stations
/// with a pose, stations that did not PASS, and reflector exclusions that
/// blame the reflector ("moved or surveyed wrong?").
#[derive(Default)]
struct RunOutcome {
    errors: Vec<f64>,
    not_passed: usize,
    blamed: usize,
}

fn run(p: &Project, truth: &BTreeMap<String, Point>, seed: u64, out: &mut RunOutcome) {
    let mut r = Runner::new(p, simulator(p, truth), seed);
    for k in 0..p.tasks.len() {
        let rec: StationRecord = r.step(k).unwrap();
        out.errors.extend(rec.truth.and_then(|t| t.position_error));
        out.not_passed += usize::from(rec.verdict != Verdict::Pass);
        out.blamed += (rec.reflectors_excluded.iter())
            .filter(|e| e.reason.contains("moved or surveyed wrong"))
            .count();
    }
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

/// The mapped survey in a run: fused accuracy against the run on a drawing
/// that was right, and today's run on the drawing as drawn.
#[test]
fn issue_24_a_run_on_the_mapped_survey_is_as_good_as_on_a_right_drawing() {
    let (mut mapped, mut right, mut drawn) = Default::default();
    let mut stations = 0;
    for seed in RUN_SEEDS {
        let (truth, map, site, dir) = map_seed(seed);
        // The run reads what map-reflectors writes.
        let text = survey_text(&map.survey_rows(&site), site.plan.scale_to_m, "mapped");
        let with_survey = Project::load(task_file(dir.path(), Some(&text))).unwrap();
        let mut right_drawing = project(None).1;
        for r in &mut right_drawing.plan.reflectors {
            r.center = truth[&r.id];
        }
        run(&with_survey, &truth, seed, &mut mapped);
        run(&right_drawing, &truth, seed, &mut right);
        run(&project(None).1, &truth, seed, &mut drawn);
        stations += site.tasks.len();
    }
    let (m, r, d): (&RunOutcome, &RunOutcome, &RunOutcome) = (&mapped, &right, &drawn);
    eprintln!(
        "{stations} stations: fused RMS position error {:.3} mm on the mapped survey ({} not PASS, {} reflectors blamed), {:.3} mm on a right drawing ({} not PASS), as drawn {:.3} mm over the {} stations with a pose ({} not PASS, {} reflectors blamed)",
        rms(&m.errors) * 1e3,
        m.not_passed,
        m.blamed,
        rms(&r.errors) * 1e3,
        r.not_passed,
        rms(&d.errors) * 1e3,
        d.errors.len(),
        d.not_passed,
        d.blamed
    );
    assert_eq!(m.errors.len(), stations);
    assert_eq!(r.errors.len(), stations);
    let (em, er) = (rms(&m.errors), rms(&r.errors));
    assert!((em - er).abs() <= 0.10 * er, "mapped {em} vs right {er}");
    assert!(
        m.not_passed <= r.not_passed,
        "{} vs {}",
        m.not_passed,
        r.not_passed
    );
    // Today's behaviour on the drawing as drawn: the reflectors mounted off
    // their spots are blamed ("moved or surveyed wrong?") and left out, and
    // stations where the walls alone cannot outvote them are DEGRADED or LOST.
    assert!(d.blamed >= stations, "{}", d.blamed);
    assert!(
        d.not_passed > m.not_passed,
        "{} vs {}",
        d.not_passed,
        m.not_passed
    );
}

const RUN_SEEDS: std::ops::RangeInclusive<u64> = 1..=4;
