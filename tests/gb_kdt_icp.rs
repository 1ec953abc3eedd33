//! The paper's Gb-Kdt-ICP (scan to scan on the generated-building points):
//! which points it matches, and how near the truth it ends, on simulated
//! scans of the seed site with fixed seeds.

use plansight::lidar::{SimParams, draw_true_pose, simulate_scan};
use plansight::localize::icp::{LabelTolerance, WallModel};
use plansight::pipeline::{ExtraMethods, Runner, ScanSource};
use plansight::sequence::Project;
use plansight::visibility::{SceneCaster, Target};

fn project(name: &str) -> Project {
    Project::load(format!("{}/tasks/{name}.toml", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn gb_points_on_walls_built_since_the_previous_station_are_left_out() {
    let p = project("seed-site");
    for pair in p.tasks.windows(2) {
        let (k0, k1) = (
            p.task_index(&pair[0].id).unwrap(),
            p.task_index(&pair[1].id).unwrap(),
        );
        let (before, now) = (p.scene_at(k0), p.scene_at(k1));
        let m1 = WallModel::new(&now, true, &[], 0.3);
        let stood_ids: Vec<String> = before.walls.iter().map(|w| w.id.clone()).collect();
        let planned = p.tasks[k1].planned;
        let truth = draw_true_pose(&planned, 0.03, 1f64.to_radians(), 7 + k1 as u64);
        let sim = simulate_scan(
            &SceneCaster::new(&now),
            &truth,
            &p.lidar,
            &SimParams::default(),
            7,
        );
        let scan = &sim.scan;
        // Labelled at the truth, and at the plan (up to 30 mm / 1° off it: a
        // return near the joint of an old and a new wall may lie nearer the
        // wrong one there). At the truth only the range noise (σ 10 mm) can
        // put a return nearer another wall's face. Allowed misjudged, per cent.
        let at_truth = LabelTolerance {
            base_m: 0.035,
            per_metre: 0.0,
        };
        for (label_pose, tol, allowed) in
            [(truth, at_truth, 1.0), (planned, LabelTolerance::PLAN, 4.0)]
        {
            let faces = m1.building_faces(scan, &label_pose, p.lidar.intensity_threshold, &tol);
            let labels: Vec<bool> = faces.iter().map(Option::is_some).collect();
            let kept = m1.on_walls_among(&stood_ids, &faces);
            // The known answer, from the simulator: the wall each labelled
            // return truly came from, and whether it stood before.
            let (mut wrong, mut kept_n, mut labelled) = (0usize, 0usize, 0usize);
            for i in 0..scan.len() {
                if !labels[i] {
                    assert!(!kept[i], "beam {i}: kept without a label");
                    continue;
                }
                labelled += 1;
                let stood = match sim.truth[i] {
                    Some(Target::Wall(w)) => before.walls.iter().any(|b| b.id == now.walls[w].id),
                    _ => false,
                };
                wrong += usize::from(kept[i] != stood);
                kept_n += usize::from(kept[i]);
            }
            let pct = 100.0 * wrong as f64 / labelled.max(1) as f64;
            eprintln!(
                "{} → {}: {labelled} labelled, {kept_n} on walls standing before, {wrong} misjudged ({pct:.1} %)",
                pair[0].id, pair[1].id
            );
            assert!(
                pct <= allowed,
                "{} → {}: {wrong} of {labelled} labelled returns misjudged",
                pair[0].id,
                pair[1].id
            );
            // Every station after the first wall sees some of it again.
            assert_eq!(
                kept_n > 0,
                !before.walls.is_empty(),
                "{} → {}",
                pair[0].id,
                pair[1].id
            );
        }
    }
}

#[test]
fn gb_kdt_icp_ends_near_the_truth_at_every_station_it_runs() {
    // Matching every Gb point, the returns off the walls built since the
    // previous station paired with old walls and dragged gb-kdt-icp 180 mm
    // off at e and 1.9° off at g, i and k.
    let p = project("seed-site");
    // gb-kdt-icp's per-run errors spread widely (at k 0.01–0.9°): over 12
    // runs its medians moved by 2× when the previous station's pose moved by
    // micrometres; over 36 they hold.
    let runs = 36;
    let n = p.tasks.len();
    let mut pos: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut head: Vec<Vec<f64>> = vec![Vec::new(); n];
    for r in 0..runs {
        let source = ScanSource::simulated(0.03, 1f64.to_radians());
        let mut runner =
            Runner::new(&p, source, 500 + r).with_extra(ExtraMethods { all_points: true });
        for k in 0..n {
            let rec = runner.step(k).unwrap();
            let m = rec
                .methods
                .iter()
                .find(|m| m.method == "gb-kdt-icp")
                .unwrap();
            if let Some([e, h]) = m.error_to_truth {
                pos[k].push(e * 1e3);
                head[k].push(h.to_degrees());
            }
        }
    }
    for k in 0..n {
        let id = &p.tasks[k].id;
        // b has no previous station, c's had no wall in view.
        if matches!(id.as_str(), "b" | "c") {
            assert!(pos[k].is_empty(), "{id}: gb-kdt-icp ran");
            continue;
        }
        assert_eq!(pos[k].len(), runs as usize, "{id}: runs without a pose");
        let (mp, mh) = (median(pos[k].clone()), median(head[k].clone()));
        eprintln!("{id}: gb-kdt-icp median {mp:.2} mm, {mh:.3}°");
        // About 2× the medians measured over the 36 runs (e 5.88 mm / 0.421°,
        // g 3.96 / 0.143, i 2.60 / 0.245, k 3.07 / 0.239), at most the 8 mm /
        // 0.5° this held before.
        let (bound_mm, bound_deg) = match id.as_str() {
            "e" => (8.0, 0.5),
            "g" => (8.0, 0.29),
            "i" => (5.2, 0.5),
            _ => (6.2, 0.48),
        };
        assert!(
            mp < bound_mm && mh < bound_deg,
            "{id}: median {mp:.2} mm {mh:.3}°"
        );
    }
}

/// A wall drawn as a closed outline, 200 mm and 30 mm thick, scanned from
/// stations on either side of it: the points a station shares with another
/// are those on the faces both saw.
#[test]
fn gb_points_on_a_face_the_previous_station_did_not_see_are_left_out() {
    use plansight::geom::{Point, Pose, pose};
    use plansight::lidar::LidarModel;
    use plansight::plan::{Geometry, Source, Wall};
    use plansight::sequence::Scene;

    for thickness in [0.2, 0.03] {
        let wall = Wall {
            id: "W".into(),
            source: Source {
                layer: "WALL".into(),
                handle: "W".into(),
            },
            geometry: Geometry::Polyline {
                points: [(0.0, 0.0), (4.0, 0.0), (4.0, thickness), (0.0, thickness)]
                    .iter()
                    .map(|&(x, y)| Point::new(x, y))
                    .collect(),
                closed: true,
            },
        };
        let scene = Scene {
            task_index: 1,
            fixed: Vec::new(),
            reflectors: Vec::new(),
            walls: vec![wall],
        };
        let lidar = LidarModel::default();
        let model = WallModel::new(&scene, true, &[], 0.3);
        // Labelled from a prior 30 mm and 1° off the truth, as from a plan:
        // on the 30 mm plate many returns lie nearer its far face, which
        // the lidar cannot have hit.
        let faces_from = |at: &Pose, seed: u64| {
            let scan = simulate_scan(
                &SceneCaster::new(&scene),
                at,
                &lidar,
                &SimParams::default(),
                seed,
            )
            .scan;
            let prior = at * pose(0.03, 0.0, 1f64.to_radians());
            let nearest = model.building_faces(
                &scan,
                &prior,
                lidar.intensity_threshold,
                &LabelTolerance::PLAN,
            );
            model.facing_faces(&scan, &prior, &nearest)
        };
        let labelled = |f: &[Option<usize>]| f.iter().filter(|f| f.is_some()).count();
        let kept = |v: Vec<bool>| v.into_iter().filter(|&k| k).count();
        let (first, below, above) = (
            faces_from(&pose(2.0, -1.0, 0.0), 1),
            faces_from(&pose(1.0, -1.5, 0.3), 2),
            faces_from(&pose(2.0, thickness + 1.0, 0.0), 3),
        );
        let seen = model.faces_seen(&first, 5);
        assert_eq!(
            seen.len(),
            1,
            "{thickness} m: the bottom face only: {seen:?}"
        );
        assert!(seen.iter().all(|f| f.wall == "W"));
        // Seen from the same side: every building point has its partner face.
        assert!(labelled(&below) > 100);
        assert_eq!(
            kept(model.on_faces_among(&seen, &below)),
            labelled(&below),
            "{thickness} m"
        );
        // From the other side: the same wall, but no face in common, which
        // the wall ids alone do not tell.
        assert!(labelled(&above) > 100);
        assert_eq!(
            kept(model.on_faces_among(&seen, &above)),
            0,
            "{thickness} m"
        );
        assert_eq!(
            kept(model.on_walls_among(&["W".to_string()], &above)),
            labelled(&above)
        );
    }
}

/// On the demo floor the rooms of the last stations share no face with the
/// station before (seen from the corridor, or the room next door): matched
/// wall by wall, gb-kdt-icp ended a partition's thickness off (132–177 mm)
/// and MALOBAL passed that on as "ok". Now the paper's scan-to-scan methods
/// and MALOBAL say "ok" only within the placement tolerance of the truth,
/// and gb-kdt-icp is near the truth at S10 and final.
#[test]
fn no_scan_to_scan_result_is_ok_when_it_matched_the_wrong_structure() {
    let p = project("demo-floor");
    let tol_m = p.tolerance.position_mm / 1000.0;
    let mut flagged = 0;
    let mut gb_at = Vec::new();
    for seed in [1, 2] {
        let source = ScanSource::simulated(0.005, 0.25f64.to_radians());
        let mut runner =
            Runner::new(&p, source, seed).with_extra(ExtraMethods { all_points: true });
        for k in 0..p.tasks.len() {
            let rec = runner.step(k).unwrap();
            for m in &rec.methods {
                if !matches!(
                    m.method.as_str(),
                    "all-icp" | "all-kdt-icp" | "gb-kdt-icp" | "malobal"
                ) {
                    continue;
                }
                let Some([e, _]) = m.error_to_truth else {
                    continue;
                };
                if m.method == "gb-kdt-icp" && matches!(p.tasks[k].id.as_str(), "S10" | "final") {
                    gb_at.push((p.tasks[k].id.clone(), e));
                }
                // The fused estimate is within a few mm of the truth here.
                if m.status.is_ok() {
                    assert!(
                        e < tol_m + 0.005,
                        "seed {seed} {}: {} ok {:.1} mm off",
                        p.tasks[k].id,
                        m.method,
                        e * 1e3
                    );
                } else if e > 0.1 {
                    flagged += 1;
                }
            }
        }
    }
    // all-kdt-icp at S10, S11 and final on both seeds at least.
    assert!(flagged >= 6, "{flagged} results flagged");
    for (id, e) in gb_at {
        assert!(e < 0.02, "gb-kdt-icp at {id}: {:.1} mm off", e * 1e3);
    }
}
