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
    let runs = 12;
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
        assert!(mp < 8.0 && mh < 0.5, "{id}: median {mp:.2} mm {mh:.3}°");
    }
}
