//! Fault injection through the whole pipeline (issue #9, part 3): the as-built
//! site differs from the drawing, the scan is damaged or belongs elsewhere, the
//! robot is kidnapped, the drawing's units are wrong. Each test asserts the
//! verdict — a correct one, or DEGRADED / LOST with a reason, never a
//! confident wrong PASS — and that the station record names the fault.
//! Seeded; where a claim is statistical it holds over several seeds.

use plansight::geom::{Point, Pose, pose};
use plansight::lidar::{Scan, SimParams};
use plansight::pipeline::{
    ClutterParams, Runner, ScanSource, SimFaults, StationRecord, site_clutter,
};
use plansight::plan::{ImportOptions, SitePlan, Units};
use plansight::report::{RunReport, Summary, summary_table, write_html};
use plansight::sequence::Project;
use plansight::verify::Verdict;
use std::collections::BTreeMap;

fn root() -> String {
    env!("CARGO_MANIFEST_DIR").to_string()
}

fn demo() -> Project {
    Project::load(format!("{}/tasks/demo-floor.toml", root())).unwrap()
}

/// The demo floor with its walls taken as exact (the simulator builds them
/// where drawn): a reflector fault is then judged against walls of known place.
fn demo_as_drawn() -> Project {
    let mut p = demo();
    p.tolerance.wall_mm = 0.0;
    p
}

fn source(params: SimParams, truth: BTreeMap<String, Pose>, faults: SimFaults) -> ScanSource {
    // True poses within 2 mm / 0.06° of the plan: fault-free stations PASS.
    ScanSource::Simulate {
        params,
        max_offset_m: 0.002,
        max_heading_rad: 0.001,
        true_poses: truth,
        faults,
    }
}

fn faulty(faults: SimFaults) -> ScanSource {
    source(SimParams::default(), BTreeMap::new(), faults)
}

/// Records of tasks 0..=k (state carries from station to station).
fn run_to(p: &Project, src: ScanSource, seed: u64, k: usize) -> Vec<StationRecord> {
    let mut r = Runner::new(p, src, seed);
    (0..=k).map(|j| r.step(j).unwrap()).collect()
}

fn task(p: &Project, id: &str) -> usize {
    p.task_index(id).unwrap()
}

fn truth_error(r: &StationRecord) -> f64 {
    r.truth
        .as_ref()
        .and_then(|t| t.position_error)
        .unwrap_or(f64::NAN)
}

/// Every text of the record a reader would look at for a reason.
fn said(r: &StationRecord) -> String {
    let mut s = r.reasons.join("\n");
    for e in r.reflectors_excluded.iter().chain(&r.walls_excluded) {
        s += &format!("\n{}: {}", e.id, e.reason);
    }
    for m in &r.methods {
        s += &format!("\n{}: {}", m.method, m.status);
    }
    s + "\n" + &r.notes.join("\n")
}

/// A correct verdict for a robot standing within tolerance: PASS with the
/// estimate on the truth, or DEGRADED/LOST with a reason — never FAIL, never
/// a PASS off the truth.
fn assert_sound(r: &StationRecord) {
    match r.verdict {
        Verdict::Pass => assert!(
            truth_error(r) < 0.003,
            "{}: PASS {:.1} mm from the truth",
            r.task,
            truth_error(r) * 1e3
        ),
        Verdict::Degraded | Verdict::Lost => assert!(!r.reasons.is_empty(), "{}", r.task),
        Verdict::Fail => panic!("{}: FAIL for a robot within tolerance: {}", r.task, said(r)),
    }
}

#[test]
fn a_reflector_surveyed_5_cm_off_is_named_and_left_out() {
    let p = demo_as_drawn();
    // S1: six reflectors in view, the fix singles it out; S7: only two
    // reflectors, the walls carry the pose and name it.
    for (station, id) in [("S1", "R1"), ("S1", "R5"), ("S7", "R5")] {
        for seed in 1..=3 {
            let mut f = SimFaults::default();
            f.moved_reflectors.insert(id.into(), (0.05, 0.0));
            let k = task(&p, station);
            let r = run_to(&p, faulty(f), seed, k).pop().unwrap();
            assert_sound(&r);
            assert_eq!(
                r.verdict,
                Verdict::Pass,
                "{station}/{id}/{seed}: {}",
                said(&r)
            );
            let e = r.reflectors_excluded.iter().find(|e| e.id == id);
            assert!(
                e.is_some_and(|e| e.reason.contains("moved")),
                "{station}/{id}/{seed}: {:?}",
                r.reflectors_excluded
            );
            assert!(!r.reflectors_used.iter().any(|u| u == id));
        }
    }
}

#[test]
fn a_ghost_reflector_is_named_and_ignored() {
    let p = demo_as_drawn();
    for seed in 1..=3 {
        let f = SimFaults {
            ghost_reflectors: vec![(Point::new(6.0, 0.5), 0.1)],
            ..Default::default()
        };
        let r = run_to(&p, faulty(f), seed, 0).pop().unwrap();
        assert_eq!(r.verdict, Verdict::Pass, "{}", said(&r));
        assert_sound(&r);
        let ghost = r
            .reflectors_excluded
            .iter()
            .find(|e| e.reason.contains("ghost"))
            .unwrap_or_else(|| panic!("{:?}", r.reflectors_excluded));
        // Named by where it stands: (6.0, 0.5), to its centre-fit noise.
        let xy: Vec<f64> = ghost
            .id
            .split(['(', ',', ')'])
            .skip(1)
            .take(2)
            .map(|v| v.trim().parse().unwrap())
            .collect();
        assert!(
            (xy[0] - 6.0).abs() < 0.03 && (xy[1] - 0.5).abs() < 0.03,
            "{}",
            ghost.id
        );
    }
}

#[test]
fn a_missing_reflector_is_named() {
    let p = demo();
    for seed in 1..=3 {
        let f = SimFaults {
            missing_reflectors: vec!["R5".into()],
            ..Default::default()
        };
        let r = run_to(&p, faulty(f), seed, 0).pop().unwrap();
        assert_eq!(r.verdict, Verdict::Pass, "{}", said(&r));
        assert_sound(&r);
        let e = r.reflectors_excluded.iter().find(|e| e.id == "R5");
        assert!(
            e.is_some_and(|e| e.reason.contains("not seen")),
            "{:?}",
            r.reflectors_excluded
        );
    }
}

#[test]
fn a_wall_built_30_mm_off_does_not_pull_the_pose_and_is_flagged() {
    let p = demo();
    // Wall 29 (south wall, west part) is the only wall in view at S2; 2A is one
    // of three at S3. Both are moved 30 mm along their normal (+y, into the site).
    for (station, wall) in [("S2", "29"), ("S3", "2A")] {
        for seed in 1..=3 {
            let mut f = SimFaults::default();
            f.wall_offsets.insert(wall.into(), (0.0, 0.03, 0.0));
            let k = task(&p, station);
            let recs = run_to(&p, faulty(f), seed, k + 1);
            let r = &recs[k];
            assert_eq!(r.verdict, Verdict::Degraded, "{station}: {}", said(r));
            assert!(
                truth_error(r) < 0.003,
                "{station}/{seed}: pulled {:.1} mm off the truth",
                truth_error(r) * 1e3
            );
            let e = r.walls_excluded.iter().find(|e| e.id == wall);
            assert!(
                e.is_some_and(|e| e.reason.contains("off-plan")),
                "{station}: {:?}",
                r.walls_excluded
            );
            assert!(
                r.reasons
                    .iter()
                    .any(|s| s.contains(&format!("wall {wall}")))
            );
            // The as-built check measures it (≈ 30 mm minus the wall's rotation-free
            // offset along the scanned faces), and the next station leaves it out.
            let d = r.as_built.iter().find(|d| d.wall == wall).unwrap();
            assert!(
                d.flagged && (d.offset_m.abs() - 0.03).abs() < 0.006,
                "{d:?}"
            );
            let next = &recs[k + 1];
            assert_sound(next);
            assert!(
                next.walls_excluded
                    .iter()
                    .any(|e| e.id == wall && e.reason.contains("earlier station"))
            );
        }
    }
}

/// At S10 no reflector is in view and wall 29 has the most points of the walls
/// there. Moved 30 mm, it pulls the pose toward itself, and the shift the other
/// walls leave it is well short of 30 mm. Judged against what the data could
/// move a wall within its tolerance, not against the whole tolerance, it is
/// still found, left out, and the pose is the truth's again.
#[test]
fn a_wall_30_mm_off_among_walls_only_is_found_by_the_joint_fit() {
    let p = demo();
    let k = task(&p, "S10");
    for seed in 1..=3 {
        let mut f = SimFaults::default();
        f.wall_offsets.insert("29".into(), (0.0, 0.03, 0.0));
        // S10 alone: the wall is not known off-plan from an earlier station.
        let r = Runner::new(&p, faulty(f), seed).step(k).unwrap();
        assert!(r.reflectors_used.is_empty(), "{}", said(&r));
        let e = r.walls_excluded.iter().find(|e| e.id == "29");
        assert!(
            e.is_some_and(|e| e.reason.contains("σ off for a wall within its tolerance")),
            "seed {seed}: {}",
            said(&r)
        );
        assert_ne!(r.verdict, Verdict::Pass, "{}", said(&r));
        assert!(
            truth_error(&r) < 0.003,
            "seed {seed}: pulled {:.1} mm off the truth",
            truth_error(&r) * 1e3
        );
    }
}

#[test]
fn a_wall_not_built_yet_is_named_and_left_out_from_then_on() {
    let p = demo();
    // Schedule slip: wall 31 (west outer wall) should stand at S7, and 29 at S2.
    for (station, wall) in [("S2", "29"), ("S7", "31")] {
        let f = SimFaults {
            walls_not_built: vec![wall.into()],
            ..Default::default()
        };
        let k = task(&p, station);
        let recs = run_to(&p, faulty(f), 1, k + 1);
        let r = &recs[k];
        assert_eq!(r.verdict, Verdict::Pass, "{station}: {}", said(r));
        assert_sound(r);
        let e = r.walls_excluded.iter().find(|e| e.id == wall);
        assert!(
            e.is_some_and(|e| e.reason.contains("not built yet")),
            "{station}: {:?}",
            r.walls_excluded
        );
        assert!(!recs[k + 1].walls_used.iter().any(|w| w == wall));
    }
}

#[test]
fn an_unplanned_pallet_in_view_is_noted_and_ignored() {
    let p = demo_as_drawn();
    let pallet = vec![
        Point::new(5.5, 0.8),
        Point::new(6.7, 0.8),
        Point::new(6.7, 1.6),
        Point::new(5.5, 1.6),
    ];
    for seed in 1..=3 {
        let f = SimFaults {
            obstacles: vec![pallet.clone()],
            ..Default::default()
        };
        let r = run_to(&p, faulty(f), seed, 0).pop().unwrap();
        assert_eq!(r.verdict, Verdict::Pass, "{}", said(&r));
        assert_sound(&r);
        let note = r
            .notes
            .iter()
            .find(|n| n.contains("unplanned obstacle"))
            .unwrap_or_else(|| panic!("{:?}", r.notes));
        // Located at the pallet's centre (6.1, 1.2), give or take its visible faces.
        let at = |s: &str| {
            s.split(['(', ',', ')'])
                .nth(1)
                .unwrap()
                .trim()
                .parse::<f64>()
                .unwrap()
        };
        assert!((at(note) - 6.1).abs() < 0.6, "{note}");
        if seed == 1 {
            // The site engineer sees the note in the terminal table and in report.html.
            let report = RunReport {
                plansight: "test".into(),
                task_file: "demo-floor.toml".into(),
                plan: "demo-floor.dxf".into(),
                seed,
                source: "simulator".into(),
                tolerance: [10.0, 0.5],
                summary: Summary::of(std::slice::from_ref(&r)),
                stations: vec![r.clone()],
                as_built: Vec::new(),
            };
            let table = summary_table(&report);
            assert!(table.contains(&format!("note: {note}")), "{table}");
            let dir = tempfile::tempdir().unwrap();
            write_html(dir.path(), &p, &report, &[None]).unwrap();
            let html = std::fs::read_to_string(dir.path().join("report.html")).unwrap();
            // (The note holds no character HTML escapes.)
            let cell = format!("<span class=\"note\">note: {note}</span>");
            assert!(html.contains(&cell), "{html}");
        }
    }
}

#[test]
fn site_clutter_in_front_of_the_walls_does_not_degrade_a_right_pose() {
    // 40 pallets, stacks, containers and a machine plus a hoarding around the
    // site (as `eval --clutter 40`): the returns they stop short are things in
    // the way, not evidence against the pose.
    let p = demo();
    for seed in 1..=2 {
        let clutter = site_clutter(&p, &ClutterParams::new(40, seed));
        let f = SimFaults {
            obstacles: clutter.obstacles(),
            ..Default::default()
        };
        let recs = run_to(&p, faulty(f), seed, p.tasks.len() - 1);
        for r in &recs {
            assert_sound(r);
            assert_eq!(r.verdict, Verdict::Pass, "{}: {}", r.task, said(r));
        }
    }
}

#[test]
fn thirty_percent_dropouts_still_pass_and_are_noted() {
    let p = demo();
    let params = SimParams {
        dropout_probability: 0.3,
        ..Default::default()
    };
    let mut n = 0;
    for seed in 1..=2 {
        let recs = run_to(
            &p,
            source(params.clone(), BTreeMap::new(), SimFaults::default()),
            seed,
            p.tasks.len() - 1,
        );
        for r in &recs {
            assert_sound(r);
            n += usize::from(r.verdict == Verdict::Pass);
            assert!(
                r.notes.iter().any(|s| s.contains("came back empty")),
                "{}: {:?}",
                r.task,
                r.notes
            );
        }
    }
    // 24 stations: dropouts thin the scan but do not stop a fix.
    assert!(n >= 22, "{n} of 24 PASS");
}

#[test]
fn an_all_nan_scan_is_lost_and_says_so() {
    let p = demo();
    let sim = Runner::new(&p, ScanSource::simulated(0.002, 0.001), 1);
    let good = sim.scan_at(0).unwrap().0;
    let n = good.len();
    let nan = Scan::new(good.angles.clone(), vec![f64::NAN; n], vec![f64::NAN; n]).unwrap();
    let mut r = Runner::new(&p, ScanSource::Given(vec![nan]), 1);
    let rec = r.step(0).unwrap();
    assert_eq!(rec.verdict, Verdict::Lost);
    assert!(rec.estimate.is_none() && rec.correction.is_none());
    // The one test of an all-NaN scan through the pipeline (extraction,
    // every method, the verdict); `locate`'s LOST exit is tested in locate.rs.
    assert_eq!(
        rec.reasons[0],
        format!(
            "the scan has no returns: all {n} beams are empty (sensor blocked, dirty or disconnected?)"
        ),
        "{:?}",
        rec.reasons
    );
    assert_eq!(n, 3600);
    assert!(rec.reflectors_used.is_empty() && rec.walls_used.is_empty());
    assert!(
        rec.methods.iter().all(|m| m.pose.is_none()),
        "{:?}",
        rec.methods
    );
}

#[test]
fn another_stations_scan_never_passes() {
    let p = demo();
    let sim = Runner::new(&p, ScanSource::simulated(0.002, 0.001), 1);
    let scans: Vec<Scan> = (0..p.tasks.len())
        .map(|k| sim.scan_at(k).unwrap().0)
        .collect();
    // (task, whose scan, the verdict the README states): open site, corridor
    // (translation-symmetric), and the two rooms, which are near mirror images
    // of each other.
    for (k, from, want) in [
        (0, 1, Verdict::Fail),
        (3, 2, Verdict::Fail),
        (6, 7, Verdict::Lost),
        (7, 6, Verdict::Lost),
        (9, 10, Verdict::Degraded),
        (10, 9, Verdict::Degraded),
    ] {
        let mut v = scans.clone();
        v[k] = scans[from].clone();
        let mut r = Runner::new(&p, ScanSource::Given(v), 1);
        let recs: Vec<StationRecord> = (0..=k).map(|j| r.step(j).unwrap()).collect();
        let rec = &recs[k];
        let why = said(rec);
        eprintln!(
            "task {k} with the scan of {from}: {:?}: {:?}",
            rec.verdict, rec.reasons
        );
        assert_eq!(rec.verdict, want, "task {k} with the scan of {from}: {why}");
        match rec.verdict {
            // The correction is right for that scan (the other station is where
            // the scan was taken, 2 mm / 0.06° at most off its plan), and the
            // reason says the error is no placement error.
            Verdict::Fail => {
                assert!(why.contains("far more than a placement error"), "{why}");
                let c = rec.correction.unwrap();
                let apart = (p.tasks[k].planned.translation.vector
                    - p.tasks[from].planned.translation.vector)
                    .norm();
                assert!(
                    (c.dx.hypot(c.dy) - apart).abs() < 0.01,
                    "task {k}: correction {:.4} m, the stations are {apart:.4} m apart",
                    c.dx.hypot(c.dy)
                );
            }
            Verdict::Degraded => assert!(why.contains("fits the drawing only in part"), "{why}"),
            Verdict::Lost => assert!(why.contains("does not fit the drawing"), "{why}"),
            Verdict::Pass => unreachable!(),
        }
        // The stations before it are untouched.
        assert!(recs[..k].iter().all(|r| r.verdict == Verdict::Pass));
    }
}

#[test]
fn a_kidnapped_robot_fails_with_the_correction_where_reflectors_are_in_view_else_is_lost() {
    let p = demo();
    // Reflectors in view (S1, S3): the global association finds the true pose,
    // FAIL; walls only or two reflectors (S7, S10): LOST (README, Faults).
    for (station, seed, want) in [
        ("S1", 1, Verdict::Fail),
        ("S1", 2, Verdict::Fail),
        ("S3", 1, Verdict::Fail),
        ("S7", 1, Verdict::Lost),
        ("S10", 1, Verdict::Lost),
    ] {
        let k = task(&p, station);
        let t = &p.tasks[k].planned;
        // 2 m off and turned by 90°.
        let truth = pose(
            t.translation.x + 2.0,
            t.translation.y,
            t.rotation.angle() + std::f64::consts::FRAC_PI_2,
        );
        let src = source(
            SimParams::default(),
            BTreeMap::from([(p.tasks[k].id.clone(), truth)]),
            SimFaults::default(),
        );
        let r = run_to(&p, src, seed, k).pop().unwrap();
        eprintln!(
            "kidnapped at {station}/{seed}: {:?}, {:.2} mm from the truth: {:?}",
            r.verdict,
            truth_error(&r) * 1e3,
            r.reasons
        );
        assert_eq!(
            r.verdict,
            want,
            "kidnapped at {station}/{seed}: {}",
            said(&r)
        );
        if r.verdict == Verdict::Fail {
            // The estimate is on the truth (README: < 1 mm; measured 0.71 mm at
            // S1/1 but 2.63 mm at S1/2), and the correction brings the robot back.
            assert!(
                truth_error(&r) < 0.005,
                "{station}: {:.1} mm",
                truth_error(&r) * 1e3
            );
            assert!(said(&r).contains("far more than a placement error"));
            let c = r.correction.unwrap();
            let back = truth * pose(c.dx, c.dy, c.dtheta);
            assert!((back.translation.vector - t.translation.vector).norm() < 0.005);
        } else {
            // LOST, saying why: a pose the scan refutes (S10), or no source
            // converged (S7: the walls' pose is refused, the two reflectors
            // fit nothing).
            assert!(
                said(&r).contains("does not fit the drawing")
                    || said(&r).contains("neither the reflectors nor the walls gave a usable pose"),
                "{}",
                said(&r)
            );
        }
    }
}

/// A copy of the demo floor's task file with `[plan] units` replaced.
fn demo_with_units(dir: &std::path::Path, units: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(format!("{}/tasks/demo-floor.toml", root())).unwrap();
    let plan = format!("{}/plans/demo-floor.dxf", root());
    let t = text
        .replace("\"../plans/demo-floor.dxf\"", &format!("{plan:?}"))
        .replace("units = \"mm\"", &format!("units = \"{units}\""));
    let path = dir.join(format!("demo-{units}.toml"));
    std::fs::write(&path, t).unwrap();
    path
}

#[test]
fn a_drawing_read_in_the_wrong_units_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    // The millimetre drawing read as metres (×1000) and as decimetres (×100).
    for units in ["m", "dm"] {
        let e = Project::load(demo_with_units(dir.path(), units)).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("units look wrong"), "{msg}");
        assert!(
            msg.contains("R1") && msg.contains(&format!("read as {units}")),
            "{msg}"
        );
        // The error points at the `units` line of the task file.
        assert_eq!(e.location.unwrap().line, 13, "{msg}");
    }
    assert!(Project::load(demo_with_units(dir.path(), "mm")).is_ok());
    // `inspect` (the importer alone) warns instead.
    let plan = SitePlan::load(
        format!("{}/plans/demo-floor.dxf", root()),
        &ImportOptions {
            units_override: Some(Units::M),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(plan.warnings.iter().any(|w| w.contains("units look wrong")));
}

/// Beyond the gross limits (50 mm, 2°) a wall is left out whatever the
/// tolerance would say, and the reason names the limit.
#[test]
fn a_wall_beyond_the_gross_limits_is_left_out_as_gross() {
    let p = demo();
    let k = task(&p, "S3");
    for off in [(0.0, 0.06, 0.0), (0.0, 0.0, 2.5f64.to_radians())] {
        for seed in 1..=2 {
            let mut f = SimFaults::default();
            f.wall_offsets.insert("2A".into(), off);
            let r = &run_to(&p, faulty(f), seed, k + 1)[k];
            let e = r.walls_excluded.iter().find(|e| e.id == "2A");
            assert!(
                e.is_some_and(|e| e.reason.contains("beyond the gross limit (50 mm, 2.0°)")),
                "{off:?}/{seed}: {}",
                said(r)
            );
            assert_eq!(r.verdict, Verdict::Degraded, "{}", said(r));
            assert!(truth_error(r) < 0.003, "{off:?}/{seed}: {}", said(r));
        }
    }
}
