//! Reflector localization on the demo floor against the Cramér–Rao bound
//! (issue 4): every station with at least three reflectors in view, true poses
//! up to 30 mm / 1° off the plan, σ = 10 mm, the project's own simulator and
//! lidar (0.1°: the demo floor's 100 mm reflectors stand up to 19 m away).

use plansight::landmarks::{ExtractParams, extract_reflectors, nominal_diameter};
use plansight::lidar::{SimParams, draw_true_pose, simulate_scan};
use plansight::localize::{LocalizeParams, locate_with_reflectors, reflector_pose_crlb};
use plansight::sequence::Project;
use plansight::visibility::{ReflectorState, SceneCaster, predict};
use std::path::Path;

const RUNS: usize = 60;

#[test]
fn demo_floor_reflector_fixes_are_near_the_crlb_and_unbiased() {
    let project = Project::load(Path::new("tasks/demo-floor.toml")).unwrap();
    let lidar = &project.lidar;
    assert!((lidar.range_sigma_m - 0.01).abs() < 1e-12);
    let mut checked = 0;
    for (k, task) in project.tasks.iter().enumerate() {
        let scene = project.scene_at(k);
        let caster = SceneCaster::new(&scene);
        if predict(&scene, &caster, &task.planned, lidar).reflectors_visible < 3 {
            continue;
        }
        let ex = ExtractParams::from_lidar(lidar, nominal_diameter(&scene.reflectors).unwrap());
        let (mut se_p, mut se_h, mut bound_p, mut bound_h) = (0.0, 0.0, 0.0, 0.0);
        let (mut mean, mut bound_xy) = ([0.0; 3], [0.0; 2]);
        for run in 0..RUNS {
            let seed = 1000 * k as u64 + run as u64;
            let truth = draw_true_pose(&task.planned, 0.03, 1f64.to_radians(), seed);
            let scan = simulate_scan(&caster, &truth, lidar, &SimParams::default(), seed).scan;
            let dets = extract_reflectors(&scan, &ex);
            let fix = locate_with_reflectors(
                &dets,
                &scene.reflectors,
                Some(&task.planned),
                &LocalizeParams::default(),
            );
            let p = fix
                .pose
                .unwrap_or_else(|| panic!("{} run {run}: {fix:?}", task.id));
            se_p += (p.translation.vector - truth.translation.vector).norm_squared();
            mean[0] += (p.translation.x - truth.translation.x) / RUNS as f64;
            mean[1] += (p.translation.y - truth.translation.y) / RUNS as f64;
            mean[2] += plansight::geom::wrap_angle(p.rotation.angle() - truth.rotation.angle())
                / RUNS as f64;
            se_h +=
                plansight::geom::wrap_angle(p.rotation.angle() - truth.rotation.angle()).powi(2);
            // The bound for the reflectors in view from the true pose.
            let seen = predict(&scene, &caster, &truth, lidar);
            let visible: Vec<_> = scene
                .reflectors
                .iter()
                .zip(&seen.reflectors)
                .filter(|(_, v)| matches!(v.state, ReflectorState::Visible))
                .map(|(r, _)| r.clone())
                .collect();
            let b = reflector_pose_crlb(&visible, &truth, lidar).unwrap();
            bound_p += b[(0, 0)] + b[(1, 1)];
            bound_xy[0] += b[(0, 0)] / RUNS as f64;
            bound_xy[1] += b[(1, 1)] / RUNS as f64;
            bound_h += b[(2, 2)];
        }
        let ratio_p = (se_p / bound_p).sqrt();
        let ratio_h = (se_h / bound_h).sqrt();
        eprintln!(
            "{}: position RMSE {:.2} mm = {ratio_p:.2}× CRLB, heading RMSE {:.4}° = {ratio_h:.2}× CRLB",
            task.id,
            (se_p / RUNS as f64).sqrt() * 1e3,
            (se_h / RUNS as f64).sqrt().to_degrees()
        );
        let bias = [
            mean[0] / bound_xy[0].sqrt(),
            mean[1] / bound_xy[1].sqrt(),
            mean[2] / (bound_h / RUNS as f64).sqrt(),
        ];
        eprintln!(
            "{}: bias {:.3} {:.3} mm {:.4}° = {:.2} {:.2} {:.2} CRLB σ",
            task.id,
            mean[0] * 1e3,
            mean[1] * 1e3,
            mean[2].to_degrees(),
            bias[0],
            bias[1],
            bias[2]
        );
        // Measured 0.93–1.16× (position) and 0.94–1.45× (heading) the CRLB;
        // two-sided, so a simulator with too little noise fails.
        assert!(
            (0.8..=1.35).contains(&ratio_p),
            "{}: position RMSE/CRLB {ratio_p:.2}",
            task.id
        );
        assert!(
            (0.8..=1.6).contains(&ratio_h),
            "{}: heading RMSE/CRLB {ratio_h:.2}",
            task.id
        );
        // The bias: measured ≤ 0.44 CRLB σ on every axis (60 runs: sampling
        // error 0.13 CRLB σ).
        for (i, b) in bias.iter().enumerate() {
            assert!(b.abs() <= 0.8, "{} axis {i}: bias {b:.2} CRLB σ", task.id);
        }
        checked += 1;
    }
    // S1–S6 and S9 (README: the 7 stations with ≥ 3 reflectors).
    assert_eq!(checked, 7, "stations with three reflectors");
}
