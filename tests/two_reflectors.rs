//! Two reflectors in view, the robot stopped off its mark by more than the
//! association gate allows at their range: the pair is associated by its
//! distance against the drawing's pairs, not through the heading prior, and
//! the prior only breaks ties.

use plansight::geom::{Point, Pose, pose, wrap_angle};
use plansight::lidar::{LidarModel, SimParams, simulate_scan};
use plansight::localize::{FixStatus, ReflectorStage, WeakReason};
use plansight::plan::{Reflector, Source};
use plansight::sequence::Scene;
use plansight::visibility::SceneCaster;

fn reflector(id: &str, x: f64, y: f64) -> Reflector {
    Reflector {
        id: id.into(),
        source: Source {
            layer: "REFLECTORS".into(),
            handle: id.into(),
        },
        center: Point::new(x, y),
        diameter: 0.1,
        sigma_m: None,
    }
}

fn scene(reflectors: Vec<Reflector>) -> Scene {
    Scene {
        task_index: 0,
        fixed: Vec::new(),
        reflectors,
        walls: Vec::new(),
    }
}

/// The fix from one simulated scan at `truth` (a 0.1° lidar), associated
/// from `plan`.
fn fix_at(s: &Scene, truth: &Pose, plan: &Pose, seed: u64) -> ReflectorStage {
    let lidar = LidarModel {
        angular_resolution_deg: 0.1,
        ..LidarModel::default()
    };
    let scan = simulate_scan(
        &SceneCaster::new(s),
        truth,
        &lidar,
        &SimParams::default(),
        seed,
    )
    .scan;
    ReflectorStage::run(&scan, &s.reflectors, plan, &lidar)
}

fn error(got: &Pose, truth: &Pose) -> (f64, f64) {
    (
        (got.translation.vector - truth.translation.vector).norm(),
        wrap_angle(got.rotation.angle() - truth.rotation.angle()).abs(),
    )
}

#[test]
fn two_reflectors_eleven_metres_away_fix_a_stop_1_5_degrees_off() {
    // Both about 11 m from the mark: 1.5° of heading moves them 0.29 m,
    // as far as the 0.3 m association gate.
    let s = scene(vec![reflector("R1", 11.0, 1.0), reflector("R2", 9.0, -6.5)]);
    let plan = pose(0.0, 0.0, 0.0);
    for seed in 0..10u64 {
        let a = seed as f64 * 0.7;
        let dth = if seed % 2 == 0 { 1.5 } else { -1.5 };
        let truth = plan * pose(0.02 * a.cos(), 0.02 * a.sin(), f64::to_radians(dth));
        let stage = fix_at(&s, &truth, &plan, seed);
        assert_eq!(stage.detections.len(), 2, "seed {seed}");
        assert_eq!(
            stage.fix.status,
            FixStatus::Weak(WeakReason::TwoReflectors),
            "seed {seed}: {:?}",
            stage.fix
        );
        let (dp, dth) = error(&stage.fix.pose.expect("a pose"), &truth);
        let c = stage.fix.covariance.expect("a covariance");
        // The fix's own σ covers its error: at 11 m a 0.1 m column takes
        // about five beams, so the centres are ±10 mm (measured 0.5–24 mm,
        // at most 1.7 σ; σ 10–22 mm).
        let (sp, sth) = ((c[(0, 0)] + c[(1, 1)]).sqrt(), c[(2, 2)].sqrt());
        assert!(
            dp <= 3.0 * sp && dth <= 3.0 * sth,
            "seed {seed}: {dp} m ({sp}), {dth} rad ({sth})"
        );
        assert!(dp < 0.05, "seed {seed}: {dp} m");
    }
}

#[test]
fn the_prior_breaks_the_tie_between_equally_distant_pairs() {
    // A 6 × 6 m square: every side is a pair 6 m apart. Below its bottom
    // side two reflectors are in view; the pair's distance fits four drawn
    // pairs in two orders, and only the prior picks the one where the robot
    // stands. 8° of heading off puts them 0.44 m from where the plan has
    // them: beyond the gate.
    let s = scene(vec![
        reflector("A", 0.0, 0.0),
        reflector("B", 6.0, 0.0),
        reflector("C", 6.0, 6.0),
        reflector("D", 0.0, 6.0),
    ]);
    let lidar = LidarModel {
        max_range_m: 6.5, // sees the two near corners only
        ..LidarModel::default()
    };
    let plan = pose(3.0, -1.0, 0.5);
    let truth = plan * pose(0.015, -0.01, 8f64.to_radians());
    let scan = simulate_scan(
        &SceneCaster::new(&s),
        &truth,
        &lidar,
        &SimParams::default(),
        5,
    )
    .scan;
    let stage = ReflectorStage::run(&scan, &s.reflectors, &plan, &lidar);
    assert_eq!(stage.detections.len(), 2, "{:?}", stage.detections);
    let (dp, _) = error(&stage.fix.pose.expect("a pose"), &truth);
    assert!(dp < 0.01, "{dp} m: {:?}", stage.fix);
    let mut used = stage.fix.used.clone();
    used.sort();
    assert_eq!(used, ["A", "B"]);
}

#[test]
fn a_pair_at_a_distance_no_drawn_pair_has_gives_no_fix() {
    // A ghost 4 m from the real reflector: no drawn pair is 4 m apart.
    let drawn = scene(vec![reflector("R1", 5.0, 0.0), reflector("R2", 0.0, 7.0)]);
    let seen = scene(vec![
        reflector("R1", 5.0, 0.0),
        reflector("ghost", 5.0, 4.0),
    ]);
    let plan = pose(0.0, 0.0, 0.0);
    let lidar = LidarModel::default();
    let scan = simulate_scan(
        &SceneCaster::new(&seen),
        &plan,
        &lidar,
        &SimParams::default(),
        2,
    )
    .scan;
    let stage = ReflectorStage::run(&scan, &drawn.reflectors, &plan, &lidar);
    assert_eq!(stage.detections.len(), 2);
    assert_eq!(stage.fix.status, FixStatus::NotEnough, "{:?}", stage.fix);
}
