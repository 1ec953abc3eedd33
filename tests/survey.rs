//! Issue 24: reflectors as they really stand. The survey import, the mapping
//! (`map-reflectors`) and the run that reads the mapped survey, on the demo
//! floor with its reflectors mounted 1–5 cm off their drawn spots (seeded),
//! two of them surveyed exactly, and its walls built off their lines within
//! the wall tolerance.

mod bags;

use plansight::geom::Point;
use plansight::lidar::Scan;
use plansight::mapping::{MapParams, MapStatus, ReflectorMap, map_reflectors};
use plansight::pipeline::{Runner, ScanSource, SimFaults, StationRecord};
use plansight::plan::{SurveyRow, WallFrame, survey_text};
use plansight::sequence::Project;
use plansight::verify::Verdict;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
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
/// reflectors where they really stand (`truth`), whatever `p` believes, and
/// its walls as [`walls_off`] builds them for `seed`.
fn simulator(p: &Project, truth: &BTreeMap<String, Point>, seed: u64) -> ScanSource {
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
            wall_offsets: walls_off(p, seed),
            ..SimFaults::default()
        },
    }
}

/// The walls as built: each shifted N(0, 8 mm) along its normal and turned
/// N(0, 0.1°) (as in tests/as_built.rs), so that the station poses the walls
/// give carry the as-built error their covariance allows for.
fn walls_off(p: &Project, seed: u64) -> BTreeMap<String, (f64, f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x3a11);
    let shift = Normal::new(0.0, 0.008).unwrap();
    let turn = Normal::new(0.0, 0.1f64.to_radians()).unwrap();
    (p.plan.walls.iter())
        .map(|w| {
            let s: f64 = shift.sample(&mut rng);
            let th: f64 = turn.sample(&mut rng);
            let f = WallFrame::of(&w.geometry);
            (w.id.clone(), (s * f.normal.x, s * f.normal.y, th))
        })
        .collect()
}

fn scans(p: &Project, truth: &BTreeMap<String, Point>, seed: u64) -> Vec<Scan> {
    let src = simulator(p, truth, seed);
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
    let mut squared: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut predicted = BTreeMap::new();
    let (mut chi2, mut factors) = (Vec::new(), Vec::new());
    for seed in SEEDS {
        let (truth, map, site, _dir) = map_seed(seed);
        if predicted.is_empty() {
            // check's prediction does not depend on the seed: the survey
            // moves R1 and R3 by their seeded offsets, a few cm.
            predicted = (plansight::check::check_project(&site).mapping.into_iter())
                .map(|m| (m.id.clone(), m))
                .collect();
        }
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
            squared
                .entry(r.id.clone())
                .or_default()
                .push(e.norm_squared());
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
        chi2.push(map.reduced_chi2.unwrap());
        factors.push(map.sightings_variance_factor.unwrap());
    }
    let med = median(errors.clone());
    let mean_nees = nees.iter().sum::<f64>() / nees.len() as f64;
    eprintln!(
        "{} reflectors: median error {:.2} mm, mean NEES {mean_nees:.2}; χ²/dof {:.2}–{:.2}; \
         sightings' variance factor {:.2}–{:.2} (median {:.2})",
        errors.len(),
        med * 1e3,
        chi2.iter().copied().fold(f64::INFINITY, f64::min),
        chi2.iter().copied().fold(0.0, f64::max),
        factors.iter().copied().fold(f64::INFINITY, f64::min),
        factors.iter().copied().fold(0.0, f64::max),
        median(factors.clone()),
    );
    // check's predicted σ (weakest direction) against the RMS error: for a
    // 2D error of covariance Σ, RMS = √trace Σ, between σ_max and √2 σ_max.
    for (id, sq) in &squared {
        let p = &predicted[id];
        let rms = (sq.iter().sum::<f64>() / sq.len() as f64).sqrt() * 1e3;
        let ratio = rms / p.sigma_mm.unwrap();
        eprintln!(
            "{id}: predicted σ {:.2} mm ({}), RMS error {rms:.2} mm over {} seeds: {ratio:.2}",
            p.sigma_mm.unwrap(),
            p.status.word(),
            sq.len()
        );
        assert_eq!(p.status, MapStatus::Mapped, "{id}");
        assert!((0.5..=1.6).contains(&ratio), "{id}: {ratio}");
    }
    assert!(errors.len() >= 40, "{}", errors.len());
    assert!(med < 0.002, "median {:.2} mm", med * 1e3);
    // A consistent σ gives a mean NEES of 2 (2 dof); the detections' own
    // covariance, conservative for single fits, gives 1.6–1.7 here unless
    // the adjustment estimates the sightings' variance factor.
    assert!((2.0..=4.0).contains(&mean_nees), "NEES {mean_nees}");
    // The factor is the detections' known conservatism at 5 beams or more
    // (landmarks::circle_fit): below 1, and not far.
    let mid = median(factors);
    assert!((0.65..=0.95).contains(&mid), "variance factor {mid}");
}

/// What a run made of the demo floor: fused position errors of the stations
/// with a pose, stations that did not PASS, and reflector exclusions that
/// blame the reflector ("moved or surveyed wrong?").
#[derive(Default)]
struct RunOutcome {
    errors: Vec<f64>,
    not_passed: usize,
    blamed: usize,
    verdicts: BTreeMap<String, usize>,
}

fn run(p: &Project, truth: &BTreeMap<String, Point>, seed: u64, out: &mut RunOutcome) {
    let mut r = Runner::new(p, simulator(p, truth, seed), seed);
    for k in 0..p.tasks.len() {
        let rec: StationRecord = r.step(k).unwrap();
        out.errors.extend(rec.truth.and_then(|t| t.position_error));
        out.not_passed += usize::from(rec.verdict != Verdict::Pass);
        *out.verdicts
            .entry(format!("{:?}", rec.verdict))
            .or_default() += 1;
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
    eprintln!("verdicts as drawn: {:?}", d.verdicts);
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

fn plansight(dir: &Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_plansight"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

/// Each bad survey row: exit 2, with the survey file, the line and what is wrong.
#[test]
fn issue_24_a_bad_survey_row_is_an_error_with_file_and_line() {
    for (rows, line, what) in [
        (
            "R1,-1500,-1500\nR2,25500,x7\n",
            3,
            "y `x7` is not a finite number",
        ),
        (
            "R1,-1500,-1500\nR07,2000,7000\n",
            3,
            "unknown reflector id `R07`",
        ),
        (
            "R1,-1500,-1500\n# again\nR1,-1490,-1500\n",
            4,
            "duplicate reflector id `R1` (first at line 2)",
        ),
        ("R5,2000,7000,-1\n", 2, "sigma_mm must be over 0"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let tasks = task_file(dir.path(), Some(&format!("id,x,y,sigma_mm\n{rows}")));
        for cmd in ["plan", "run", "map-reflectors"] {
            let mut args = vec![cmd, tasks.to_str().unwrap()];
            if cmd == "map-reflectors" {
                args.extend(["--scans", "."]);
            }
            let out = plansight(dir.path(), &args);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{cmd} {rows}: {err}");
            assert!(
                err.contains(&format!("survey.csv:{line}: {what}")),
                "{cmd}: {err}"
            );
        }
    }
    // Not text, and a file that never ends: refused, not read forever.
    let dir = tempfile::tempdir().unwrap();
    let tasks = task_file(dir.path(), Some(""));
    std::fs::write(dir.path().join("survey.csv"), b"R1,1,2\nR2,\xff,3\n").unwrap();
    let out = plansight(dir.path(), &["plan", tasks.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.code() == Some(2) && err.contains("survey.csv:2: not UTF-8"),
        "{err}"
    );
    if Path::new("/dev/zero").exists() {
        let text = std::fs::read_to_string(&tasks)
            .unwrap()
            .replace("survey.csv", "/dev/zero");
        std::fs::write(&tasks, text).unwrap();
        let out = plansight(dir.path(), &["plan", tasks.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.code() == Some(2) && err.contains("larger than"),
            "{err}"
        );
    }
    // An unknown id names the drawn ids it may be a typo of.
    let dir = tempfile::tempdir().unwrap();
    let tasks = task_file(dir.path(), Some("R07,2000,7000\n"));
    let out = plansight(dir.path(), &["plan", tasks.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("did you mean `R7`?"));
}

/// A new reflector, an offset over 0.5 m, and the offsets `plan` and
/// `inspect --survey` list.
#[test]
fn issue_24_plan_and_inspect_list_the_surveyed_offsets() {
    let dir = tempfile::tempdir().unwrap();
    let survey = "# total station, 12 May\nid,x,y,sigma_mm\nR5,2030,7040,0.5\nR6,22800,7000\nR8,12000,3000,2,new\n";
    let tasks = task_file(dir.path(), Some(survey));
    let p = Project::load(&tasks).unwrap();
    assert_eq!(p.plan.reflectors.len(), 8);
    let r5 = p.plan.reflectors.iter().find(|r| r.id == "R5").unwrap();
    assert!((r5.center - Point::new(2.03, 7.04)).norm() < 1e-12);
    assert!((r5.sigma_m.unwrap() - 0.0005).abs() < 1e-12);
    let r8 = p.plan.reflectors.iter().find(|r| r.id == "R8").unwrap();
    assert!((r8.sigma_m.unwrap() - 0.002).abs() < 1e-12);
    let out = plansight(dir.path(), &["plan", tasks.to_str().unwrap()]);
    let (text, err) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert_eq!(out.status.code(), Some(0), "{err}");
    let row = |id: &str| {
        text.lines()
            .find(|l| l.starts_with(id))
            .unwrap_or_default()
            .to_string()
    };
    assert!(
        row("R5").contains("30.0") && row("R5").contains("40.0") && row("R5").contains("50.0"),
        "{text}"
    );
    assert!(row("R8").contains("new"), "{text}");
    // R6 surveyed 0.8 m from its drawn spot: probably another reflector's id.
    assert!(
        err.contains("reflector R6 stands 0.800 m") && err.contains("wrong id?"),
        "{err}"
    );
    assert!(!err.contains("R5"), "{err}");
    let plan = root().join("plans/demo-floor.dxf");
    let out = plansight(
        dir.path(),
        &[
            "inspect",
            plan.to_str().unwrap(),
            "--units",
            "mm",
            "--survey",
            "survey.csv",
        ],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("surveyed  3 reflectors"), "{text}");
    assert!(
        text.lines()
            .any(|l| l.contains("R6") && l.contains("800.0")),
        "{text}"
    );
}

/// A surveyed reflector's σ reaches the fix's covariance (the map variance
/// of each centre residual), and a survey equal to the drawing with the
/// drawing's own σ changes nothing.
#[test]
fn issue_24_the_survey_sigma_is_in_the_fix_covariance() {
    use plansight::localize::ReflectorStage;
    let (_d, drawn) = project(None);
    let k = drawn.task_index("S1").unwrap();
    let truth: BTreeMap<String, Point> = (drawn.plan.reflectors.iter())
        .map(|r| (r.id.clone(), r.center))
        .collect();
    let scan = &scans(&drawn, &truth, 7)[k];
    let cov = |p: &Project| {
        let stage = ReflectorStage::run(scan, &p.plan.reflectors, &p.tasks[k].planned, &p.lidar);
        stage.fix.covariance.unwrap()
    };
    let all = |sigma_mm: f64| {
        let rows: String = (drawn.plan.reflectors.iter())
            .map(|r| {
                format!(
                    "{},{},{},{sigma_mm}\n",
                    r.id,
                    r.center.x * 1e3,
                    r.center.y * 1e3
                )
            })
            .collect();
        project(Some(&rows)).1
    };
    let (c0, c1, c10) = (cov(&drawn), cov(&all(1.0)), cov(&all(10.0)));
    assert!((c1 - c0).norm() <= 1e-9 * c0.norm(), "{c0} {c1}");
    assert!(
        c10[(0, 0)] > 4.0 * c0[(0, 0)] && c10[(1, 1)] > 4.0 * c0[(1, 1)],
        "{c0} {c10}"
    );
    // check predicts the same: the reflector fix alone at S1 loses accuracy.
    let predicted = |p: &Project| {
        let c = plansight::check::check_project(p);
        c.tasks[k].reflectors.sigma_x_mm.unwrap()
    };
    let (s0, s1, s10) = (
        predicted(&drawn),
        predicted(&all(1.0)),
        predicted(&all(10.0)),
    );
    // A 1 mm survey is what the fix assumes of the drawing: the same prediction.
    assert!(
        (s1 - s0).abs() < 1e-9 * s0 && s10 > 2.0 * s0,
        "{s0} {s1} {s10}"
    );
}

/// `simulate` on the site as it stands (a survey of every true position),
/// then `map-reflectors` on the drawing with two reflectors surveyed: the
/// default output folder, the survey it writes read back by the next run,
/// the drawing copy with the mapped layer, and the table.
#[test]
fn issue_24_map_reflectors_writes_a_survey_the_next_run_reads() {
    let (_d, drawn) = project(None);
    let truth = mounted(&drawn, 99);
    let ids: Vec<&str> = truth.keys().map(String::as_str).collect();
    let dir = tempfile::tempdir().unwrap();
    let stands = tempfile::tempdir().unwrap();
    let as_built = task_file(stands.path(), Some(&exact_survey(&truth, &ids)));
    let out = plansight(
        dir.path(),
        &[
            "simulate",
            as_built.to_str().unwrap(),
            "--out",
            "scans",
            "--seed",
            "5",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tasks = task_file(dir.path(), Some(&exact_survey(&truth, &SURVEYED)));
    let out = plansight(
        dir.path(),
        &[
            "map-reflectors",
            tasks.to_str().unwrap(),
            "--scans",
            "scans",
        ],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let folder = dir.path().join("out/site/map-reflectors");
    let table = std::fs::read_to_string(folder.join("map-reflectors.txt")).unwrap();
    assert!(text.starts_with(&table), "{text}");
    let csv = std::fs::read_to_string(folder.join("reflectors.csv")).unwrap();
    // Every reflector the table calls mapped or surveyed is in the survey.
    for line in table.lines().skip(1).take(truth.len()) {
        let id = line.split_whitespace().next().unwrap();
        let written = csv.lines().any(|l| l.starts_with(&format!("{id},")));
        assert_eq!(
            written,
            line.contains("mapped") || line.contains("surveyed"),
            "{line}\n{csv}"
        );
    }
    // The next run reads it: each mapped reflector within 5 mm of where it stands.
    std::fs::copy(folder.join("reflectors.csv"), dir.path().join("mapped.csv")).unwrap();
    let next = std::fs::read_to_string(&tasks)
        .unwrap()
        .replace("survey.csv", "mapped.csv");
    std::fs::write(&tasks, next).unwrap();
    let p = Project::load(&tasks).unwrap();
    assert!(p.plan.survey.len() >= 5, "{csv}");
    for s in &p.plan.survey {
        assert!(
            (s.surveyed - truth[&s.id]).norm() < 0.005,
            "{}: {csv}",
            s.id
        );
        assert!(s.sigma_m > 0.0 && s.sigma_m < 0.005);
    }
    // The drawing copy: the drawn reflectors, plus the written ones on REFLECTORS-MAPPED.
    let dxf = plansight::plan::SitePlan::load(
        folder.join("demo-floor-mapped.dxf"),
        &plansight::plan::ImportOptions::default(),
    )
    .unwrap();
    let on_layer = |l: &str| {
        dxf.reflectors
            .iter()
            .filter(|r| r.source.layer == l)
            .count()
    };
    assert_eq!(on_layer("REFLECTORS"), drawn.plan.reflectors.len());
    assert_eq!(on_layer("REFLECTORS-MAPPED"), p.plan.survey.len());
    let mapped_r7 = (dxf.reflectors.iter())
        // The reader renames the second `R7` in one drawing `R7~2`.
        .find(|r| r.id == "R7~2" && r.source.layer == "REFLECTORS-MAPPED")
        .expect("R7, seen from most stations, is mapped");
    assert!((mapped_r7.center - truth["R7"]).norm() < 0.005);
}

/// `map-reflectors --bag --stations`: the scans as a rosbag2 MCAP (f32
/// ranges and angles), one per task at the times a stations CSV names, map
/// as the same scans do in memory.
#[test]
fn issue_24_map_reflectors_reads_a_bag() {
    use plansight::lidar::bag::LaserScanMsg;
    let (truth, _, site, dir) = map_seed(3);
    let scans = scans(&site, &truth, 3);
    let msgs: Vec<LaserScanMsg> = (scans.iter().enumerate())
        .map(|(k, s)| LaserScanMsg {
            sec: 10 * k as i32 + 1,
            nanosec: 0,
            frame_id: "laser".into(),
            angle_min: s.angles[0] as f32,
            angle_max: *s.angles.last().unwrap() as f32,
            angle_increment: (s.angles[1] - s.angles[0]) as f32,
            time_increment: 0.0,
            scan_time: 0.1,
            range_min: 0.05,
            range_max: 30.0,
            ranges: s.ranges.iter().map(|r| *r as f32).collect(),
            intensities: s.intensities.iter().map(|i| *i as f32).collect(),
        })
        .collect();
    bags::write_mcap(
        &dir.path().join("run.mcap"),
        &[bags::Channel::scans("/scan", &msgs, true)],
    );
    let stations: String = (site.tasks.iter().enumerate())
        .map(|(k, t)| format!("{},{}\n", t.id, 10 * k + 5))
        .collect();
    std::fs::write(dir.path().join("stations.csv"), stations).unwrap();
    let tasks = dir.path().join("site.toml");
    let out = plansight(
        dir.path(),
        &[
            "map-reflectors",
            tasks.to_str().unwrap(),
            "--bag",
            "run.mcap",
            "--stations",
            "stations.csv",
            "--out",
            "bag",
            "--json",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let want = map_reflectors(&site, &scans, &MapParams::for_project(&site));
    let got = v["reflectors"].as_array().unwrap();
    assert_eq!(got.len(), want.reflectors.len());
    for (g, w) in got.iter().zip(&want.reflectors) {
        assert_eq!(g["id"], w.id.as_str());
        assert_eq!(
            g["status"]["status"],
            serde_json::to_value(&w.status).unwrap()["status"]
        );
        if let Some(p) = w.position {
            let (x, y) = (
                g["position"][0].as_f64().unwrap(),
                g["position"][1].as_f64().unwrap(),
            );
            assert!(
                (Point::new(x, y) - p).norm() < 1e-4,
                "{}: {x} {y} vs {p}",
                w.id
            );
        }
    }
    assert!(dir.path().join("bag/reflectors.csv").is_file());
}

/// A reflector seen from one station, and one whose stations fix it only
/// along one direction, are reported and not written; one seen twice is.
#[test]
fn issue_24_a_reflector_the_stations_do_not_fix_is_reported_not_written() {
    use nalgebra::{Matrix2, Matrix3};
    use plansight::mapping::{PredictedStation, predict_map};
    let (_d, p) = project(None);
    let index = |id: &str| p.plan.reflectors.iter().position(|r| r.id == id).unwrap();
    // Walls fix each pose to 0.1 mm / 0.006°; centres seen to 1 mm, or (R7)
    // to 1 mm along the world's x and 10 m along y.
    let walls = Matrix3::identity() * 1e8;
    let sees = |ids: &[(&str, Matrix2<f64>)]| -> Vec<(usize, Matrix2<f64>)> {
        ids.iter().map(|(id, i)| (index(id), *i)).collect()
    };
    let round = Matrix2::identity() * 1e6;
    let stations: Vec<PredictedStation> = (p.tasks.iter().enumerate())
        .map(|(k, t)| {
            // R7 fixed along the world's x only, seen from this robot frame.
            let r = t.planned.rotation.to_rotation_matrix().into_inner();
            let one_way = r.transpose() * Matrix2::new(1e6, 0.0, 0.0, 1e-2) * r;
            PredictedStation {
                planned: t.planned,
                wall_information: walls,
                centres: match k {
                    0 => sees(&[("R5", round)]),
                    1 | 2 => sees(&[("R6", round), ("R7", one_way)]),
                    _ => Vec::new(),
                },
            }
        })
        .collect();
    let map = predict_map(&p, &stations, &MapParams::for_project(&p));
    let status = |id: &str| map.reflectors[index(id)].status.clone();
    assert_eq!(status("R5"), MapStatus::TooFewStations);
    assert_eq!(status("R6"), MapStatus::Mapped);
    assert!(
        matches!(status("R7"), MapStatus::DirectionNotFixed { sigma_m, .. } if sigma_m > 0.025)
    );
    assert_eq!(status("R1"), MapStatus::NotSeen);
    let rows = map.survey_rows(&p);
    assert_eq!(
        rows.iter().map(|r| r.id.as_str()).collect::<Vec<_>>(),
        ["R6"]
    );
    let table = map.render_table();
    for (id, why) in [
        ("R5", "fewer than 2"),
        ("R7", "do not fix it"),
        ("R1", "no station saw it"),
    ] {
        assert!(
            table
                .lines()
                .any(|l| l.contains(&format!("{id}:")) && l.contains(why)),
            "{table}"
        );
    }
}
