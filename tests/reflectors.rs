//! Reflector pipeline (issue 4, parts 4–6): extraction, association,
//! trilateration, against an analytic test-only caster with fixed seeds.

mod reflector_sim;

use plansight::geom::{Point, Pose, Segment, pose, wrap_angle};
use plansight::landmarks::{
    ExtractParams, cluster_beams, extract_reflectors, is_full_circle, median_filter,
};
use plansight::lidar::{LidarModel, Scan};
use plansight::localize::{
    FixStatus, LocalizeParams, RejectReason, WeakReason, locate_with_reflectors,
    reflector_pose_crlb,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reflector_sim::*;

fn params(lidar: &LidarModel) -> ExtractParams {
    ExtractParams::from_lidar(lidar, 0.06)
}

/// Position error (m) and absolute heading error (rad) of a fix.
fn errors(got: &Pose, truth: &Pose) -> (f64, f64) {
    (
        (got.translation.vector - truth.translation.vector).norm(),
        wrap_angle(got.rotation.angle() - truth.rotation.angle()).abs(),
    )
}

/// A true pose up to 30 mm and 1° off the plan.
fn jitter(plan: &Pose, rng: &mut impl Rng) -> Pose {
    let (r, a) = (
        0.030 * rng.random::<f64>().sqrt(),
        rng.random_range(-3.2..3.2),
    );
    let dth = rng.random_range(-1.0f64..1.0).to_radians();
    pose(
        plan.translation.x + r * f64::cos(a),
        plan.translation.y + r * f64::sin(a),
        plan.rotation.angle() + dth,
    )
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn noise_free_circle_fit_is_exact() {
    let lidar = paper_lidar();
    let map = vec![reflector("A", 1.3, 0.4, 0.06)];
    let truth = pose(0.1, -0.2, 0.3);
    let scan = world_of(&map).scan(&truth, &lidar, 0.0, &mut ChaCha8Rng::seed_from_u64(1));
    let dets = extract_reflectors(&scan, &params(&lidar));
    assert_eq!(dets.len(), 1, "{dets:?}");
    let expect = truth.inverse_transform_point(&map[0].center);
    assert!(
        (dets[0].center - expect).norm() < 1e-9,
        "{:?}",
        dets[0].center
    );
    assert!(dets[0].points >= 10 && dets[0].rms_residual < 1e-9);
}

#[test]
fn clustering_splits_a_column_from_the_wall_behind_and_keeps_the_wall_whole() {
    let lidar = paper_lidar();
    // Wall 1.6 m ahead, a dull column 10 cm in front of it.
    let mut w = World::default();
    w.segments.push((
        Segment::new(Point::new(1.6, -1.0), Point::new(1.6, 1.0)),
        DULL,
    ));
    w.circles.push((Point::new(1.53, 0.0), 0.03, DULL));
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let scan = w.scan(&pose(0.0, 0.0, 0.0), &lidar, 0.01, &mut rng);
    let wrap = is_full_circle(&scan.angles, lidar.resolution_rad());
    let f = median_filter(&scan.ranges, 3, wrap);
    let clusters = cluster_beams(&scan.angles, &f, 10f64.to_radians(), 0.01, wrap);
    // Left wall, column, right wall: the column edge is a break on both sides.
    assert_eq!(clusters.len(), 3, "{clusters:?}");
    let column = clusters
        .iter()
        .find(|c| c.len < 30)
        .expect("a column cluster");
    let mid = column.start + column.len / 2;
    assert!(scan.ranges[mid] < 1.55);
    let walls: usize = clusters.iter().filter(|c| c.len >= 30).map(|c| c.len).sum();
    assert_eq!(walls + column.len, scan.returns());
}

#[test]
fn reflector_on_the_scan_seam_is_one_detection() {
    let lidar = paper_lidar();
    // Beam 0 points at −180°: a reflector straight behind straddles the seam.
    let map = vec![reflector("B", -0.8, 0.0, 0.06)];
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let scan = world_of(&map).scan(&pose(0.0, 0.0, 0.0), &lidar, 0.01, &mut rng);
    let dets = extract_reflectors(&scan, &params(&lidar));
    assert_eq!(dets.len(), 1, "{dets:?}");
    assert!(dets[0].beams.end > scan.len(), "{:?}", dets[0].beams);
    assert!((dets[0].center - Point::new(-0.8, 0.0)).norm() < 0.01);
}

#[test]
fn dropouts_do_not_invent_or_split_reflectors() {
    let lidar = paper_lidar();
    let map = seed_map();
    let truth = station_b();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut scan = world_of(&map).scan(&truth, &lidar, 0.01, &mut rng);
    // Knock out one beam in the middle of every reflector, and every 7th beam.
    let clean = extract_reflectors(&scan, &params(&lidar));
    assert_eq!(clean.len(), 4);
    for d in &clean {
        let mid = (d.beams.start + d.beams.end) / 2 % scan.len();
        scan.ranges[mid] = f64::NAN;
    }
    for i in (0..scan.len()).step_by(97) {
        scan.ranges[i] = f64::NAN;
    }
    let dets = extract_reflectors(&scan, &params(&lidar));
    assert_eq!(dets.len(), 4, "{dets:?}");
    for (a, b) in clean.iter().zip(&dets) {
        assert!((a.center - b.center).norm() < 0.005);
        assert!(b.points < a.points);
    }
    // (An all-NaN scan: tests/faults.rs, through the whole pipeline.)
    let fix = locate_with_reflectors(&[], &map, Some(&truth), &LocalizeParams::default());
    assert_eq!(fix.status, FixStatus::NotEnough);
    assert!(fix.pose.is_none());
    let empty = Scan::new(vec![], vec![], vec![]).unwrap();
    assert!(extract_reflectors(&empty, &params(&lidar)).is_empty());
}

/// Position errors, heading errors, CRLB position variances, CRLB heading
/// variances, mean signed error (x m, y m, θ rad).
type StationB = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, [f64; 3]);

/// Monte Carlo at seed-site station b: 200 true poses up to 30 mm / 1° off the
/// plan, prior = plan.
fn station_b_monte_carlo(runs: usize, seed: u64) -> StationB {
    let lidar = paper_lidar();
    let map = seed_map();
    let world = world_of(&map);
    let plan = station_b();
    let ex = params(&lidar);
    let lp = LocalizeParams::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut ep, mut eh, mut cp, mut ch) = (vec![], vec![], vec![], vec![]);
    let mut mean = [0.0; 3];
    for run in 0..runs {
        let truth = jitter(&plan, &mut rng);
        let scan = world.scan(&truth, &lidar, 0.01, &mut rng);
        let dets = extract_reflectors(&scan, &ex);
        assert_eq!(dets.len(), 4, "run {run}: {dets:?}");
        let fix = locate_with_reflectors(&dets, &map, Some(&plan), &lp);
        assert_eq!(fix.status, FixStatus::Ok, "run {run}: {fix:?}");
        let got = fix.pose.unwrap();
        let (p, h) = errors(&got, &truth);
        ep.push(p);
        eh.push(h);
        let signed = signed_errors(&got, &truth);
        for i in 0..3 {
            mean[i] += signed[i] / runs as f64;
        }
        let bound = reflector_pose_crlb(&map, &truth, &lidar).unwrap();
        cp.push(bound[(0, 0)] + bound[(1, 1)]);
        ch.push(bound[(2, 2)]);
    }
    (ep, eh, cp, ch, mean)
}

/// Signed errors (x m, y m, θ rad) of a fix.
fn signed_errors(got: &Pose, truth: &Pose) -> [f64; 3] {
    [
        got.translation.x - truth.translation.x,
        got.translation.y - truth.translation.y,
        wrap_angle(got.rotation.angle() - truth.rotation.angle()),
    ]
}

#[test]
fn station_b_meets_the_accuracy_targets_and_the_crlb() {
    let (mut ep, mut eh, cp, ch, mean) = station_b_monte_carlo(200, 2020);
    let rmse_p = (ep.iter().map(|e| e * e).sum::<f64>() / ep.len() as f64).sqrt();
    let rmse_h = (eh.iter().map(|e| e * e).sum::<f64>() / eh.len() as f64).sqrt();
    let crlb_p = (cp.iter().sum::<f64>() / cp.len() as f64).sqrt();
    let crlb_h = (ch.iter().sum::<f64>() / ch.len() as f64).sqrt();
    let med_p = percentile(&mut ep, 0.5);
    let p95 = percentile(&mut ep, 0.95);
    let med_h = percentile(&mut eh, 0.5).to_degrees();
    eprintln!(
        "station b: median {:.2} mm, p95 {:.2} mm, median heading {:.4}°, \
         RMSE {:.2} mm vs CRLB {:.2} mm ({:.2}×), heading RMSE {:.4}° vs {:.4}° ({:.2}×)",
        med_p * 1e3,
        p95 * 1e3,
        med_h,
        rmse_p * 1e3,
        crlb_p * 1e3,
        rmse_p / crlb_p,
        rmse_h.to_degrees(),
        crlb_h.to_degrees(),
        rmse_h / crlb_h
    );
    eprintln!(
        "station b: bias {:.3} {:.3} mm {:.4}° (CRLB per axis {:.3} mm)",
        mean[0] * 1e3,
        mean[1] * 1e3,
        mean[2].to_degrees(),
        crlb_p / 2f64.sqrt() * 1e3
    );
    // Measured: median 1.38 mm, p95 2.87 mm, median heading 0.0206°.
    assert!(med_p <= 0.002, "median position error {med_p}");
    assert!(p95 <= 0.005, "95th percentile {p95}");
    assert!(med_h <= 0.04, "median heading error {med_h}°");
    // Two-sided: measured 1.01× (position) and 0.86× (heading) the CRLB; a
    // simulator with too little noise fails as well as a poor estimator.
    assert!(
        (0.8..=1.25).contains(&(rmse_p / crlb_p)),
        "position RMSE/CRLB {}",
        rmse_p / crlb_p
    );
    assert!(
        (0.65..=1.25).contains(&(rmse_h / crlb_h)),
        "heading RMSE/CRLB {}",
        rmse_h / crlb_h
    );
    // The bias: measured 0.08, 0.06 mm and 0.002° (0.07 CRLB σ, 200 runs:
    // sampling error 0.07 CRLB σ); a constant 1.5 mm error is 1.3 CRLB σ.
    let axis = crlb_p / 2f64.sqrt();
    for (i, b) in [mean[0] / axis, mean[1] / axis, mean[2] / crlb_h]
        .iter()
        .enumerate()
    {
        assert!(b.abs() <= 0.35, "axis {i}: bias {b:.2} CRLB σ");
    }
}

/// Scans of station b (true pose jittered) from `world`, run through
/// extraction and the fix; returns position and heading errors and statuses.
fn run_station_b(
    world: &World,
    map: &[plansight::plan::Reflector],
    prior: impl Fn(&Pose) -> Pose,
    runs: usize,
    seed: u64,
) -> Vec<(f64, f64, plansight::localize::ReflectorFix)> {
    let lidar = paper_lidar();
    let ex = params(&lidar);
    let lp = LocalizeParams::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..runs)
        .map(|_| {
            let truth = jitter(&station_b(), &mut rng);
            let scan = world.scan(&truth, &lidar, 0.01, &mut rng);
            let dets = extract_reflectors(&scan, &ex);
            let fix = locate_with_reflectors(&dets, map, Some(&prior(&truth)), &lp);
            let (p, h) = fix
                .pose
                .map_or((f64::INFINITY, f64::INFINITY), |p| errors(&p, &truth));
            (p, h, fix)
        })
        .collect()
}

#[test]
fn a_ghost_reflector_is_rejected_not_averaged() {
    let map = seed_map();
    // A bright 60 mm blob (a hi-vis vest) 0.5 m from R2 finds no reflector in
    // its gate. One 0.12 m from R4 while R4 itself is hidden is paired with
    // R4 and must be thrown out by the consistency check.
    let cases = [
        (Point::new(1.74, 0.0), None, 4),
        (Point::new(0.0, 1.85), Some(3), 3),
    ];
    for (ghost, hidden, used) in cases {
        let visible: Vec<_> = (0..4)
            .filter(|&k| Some(k) != hidden)
            .map(|k| map[k].clone())
            .collect();
        let mut world = world_of(&visible);
        world.circles.push((ghost, 0.03, BRIGHT));
        let out = run_station_b(&world, &map, |_| station_b(), 50, 31);
        let mut ep: Vec<f64> = out.iter().map(|o| o.0).collect();
        for (_, _, fix) in &out {
            assert_eq!(fix.used.len(), used, "{fix:?}");
            assert_eq!(fix.status, FixStatus::Ok);
            assert_eq!(fix.rejected.len(), 1, "{fix:?}");
            let rej = &fix.rejected[0];
            if hidden.is_none() {
                assert_eq!(rej.reason, RejectReason::NoReflectorInGate);
            } else {
                assert!(
                    matches!(rej.reason, RejectReason::Inconsistent { .. }),
                    "{rej:?}"
                );
                assert_eq!(rej.nearest_id.as_deref(), Some("R4"));
            }
        }
        assert!(percentile(&mut ep, 0.5) <= 0.002 && percentile(&mut ep, 0.95) <= 0.005);
    }
}

#[test]
fn three_reflectors_left_still_give_a_good_fix() {
    let map = seed_map();
    // R3 occluded by a pallet: the scan does not see it, the map still has it.
    let world = world_of(&[map[0].clone(), map[1].clone(), map[3].clone()]);
    let out = run_station_b(&world, &map, |_| station_b(), 100, 41);
    let mut ep: Vec<f64> = out.iter().map(|o| o.0).collect();
    let mut eh: Vec<f64> = out.iter().map(|o| o.1).collect();
    for (_, _, fix) in &out {
        assert_eq!(fix.status, FixStatus::Ok);
        assert_eq!(fix.used.len(), 3);
        assert!(!fix.used.contains(&"R3".to_string()));
    }
    let (med, p95) = (percentile(&mut ep, 0.5), percentile(&mut ep, 0.95));
    eprintln!(
        "3 reflectors: median {:.2} mm, p95 {:.2} mm, heading {:.4}°",
        med * 1e3,
        p95 * 1e3,
        percentile(&mut eh, 0.5).to_degrees()
    );
    // Measured: median 1.43 mm, p95 2.82 mm, median heading 0.0292°.
    assert!(med <= 0.003 && p95 <= 0.0055, "{med} {p95}");
    assert!(percentile(&mut eh, 0.5).to_degrees() <= 0.06);
}

// A robot far from where it believes it is (kidnapped): the global
// association without a prior is a property in tests/properties.rs (exact
// detections, any layout; symmetric layouts give a WEAK fix naming its
// alternatives), and end to end in tests/faults.rs (the verdict and the
// correction) and tests/locate.rs (`--prior` on a real scan).

#[test]
fn two_reflectors_give_a_weak_fix_and_one_gives_none() {
    let map = seed_map();
    let two = world_of(&[map[0].clone(), map[1].clone()]);
    let out = run_station_b(&two, &map, |_| station_b(), 50, 61);
    let mut ep: Vec<f64> = out.iter().map(|o| o.0).collect();
    for (_, _, fix) in &out {
        assert_eq!(fix.status, FixStatus::Weak(WeakReason::TwoReflectors));
        assert!(fix.covariance.is_some());
    }
    // Two centres still fix the pose, only less well.
    let mut eh: Vec<f64> = out.iter().map(|o| o.1).collect();
    eprintln!(
        "2 reflectors: median {:.2} mm, p95 {:.2} mm, heading {:.4}°",
        percentile(&mut ep, 0.5) * 1e3,
        percentile(&mut ep, 0.95) * 1e3,
        percentile(&mut eh, 0.5).to_degrees()
    );
    // Measured: median 2.50 mm, p95 5.06 mm, median heading 0.0549°.
    assert!(percentile(&mut ep, 0.5) <= 0.005);
    assert!(percentile(&mut ep, 0.95) <= 0.01);
    assert!(percentile(&mut eh, 0.5).to_degrees() <= 0.11);
    let one = world_of(&map[..1]);
    for (_, _, fix) in run_station_b(&one, &map, |_| station_b(), 5, 62) {
        assert_eq!(fix.status, FixStatus::NotEnough);
        assert!(fix.pose.is_none() && fix.used.is_empty());
    }
}
