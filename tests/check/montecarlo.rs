//! Seeded Monte Carlo of the real estimators at one station: scans simulated
//! from true poses off the plan, localized with the reflector fix, gb-model,
//! and their information fusion; the spread per axis.

use plansight::geom::{Pose, wrap_angle};
use plansight::landmarks::{ExtractParams, extract_reflectors, nominal_diameter};
use plansight::lidar::{SimParams, draw_true_pose, simulate_scan};
use plansight::localize::fusion::{CHI2_3DOF_999, Fusion, PoseEstimate, fuse_information};
use plansight::localize::icp::{PointToLineParams, WallModel, locate_on_walls};
use plansight::localize::{LocalizeParams, locate_with_reflectors};
use plansight::sequence::Project;
use plansight::visibility::SceneCaster;

/// Which estimate to collect.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Source {
    Reflectors,
    Walls,
    Fused,
}

/// Empirical standard deviation and mean error (the bias) per axis (x m, y m,
/// θ rad), and how many runs gave no estimate.
pub struct Spread {
    pub std: [f64; 3],
    pub mean: [f64; 3],
    pub failures: usize,
}

fn errors(got: &Pose, truth: &Pose) -> [f64; 3] {
    [
        got.translation.x - truth.translation.x,
        got.translation.y - truth.translation.y,
        wrap_angle(got.rotation.angle() - truth.rotation.angle()),
    ]
}

/// `runs` scans at task `k` from true poses up to 30 mm / 1° off the plan.
pub fn spread(p: &Project, k: usize, source: Source, runs: u64) -> Spread {
    let scene = p.scene_at(k);
    let caster = SceneCaster::new(&scene);
    let model = WallModel::new(&scene, true, &[], 0.3);
    let planned = p.tasks[k].planned;
    let lidar = &p.lidar;
    let extract = ExtractParams::from_lidar(lidar, nominal_diameter(&scene.reflectors).unwrap());
    let icp = PointToLineParams {
        sigma_m: lidar.range_sigma_m,
        ..Default::default()
    };
    let mut errs: Vec<[f64; 3]> = Vec::new();
    let mut failures = 0;
    for seed in 0..runs {
        let s = 7919 * k as u64 + seed;
        let truth = draw_true_pose(&planned, 0.03, 1f64.to_radians(), s);
        let sim = simulate_scan(&caster, &truth, lidar, &SimParams::default(), s);
        let refl = || {
            let dets = extract_reflectors(&sim.scan, &extract);
            let fix = locate_with_reflectors(
                &dets,
                &scene.reflectors,
                Some(&planned),
                &LocalizeParams::default(),
            );
            Some(PoseEstimate {
                pose: fix.pose?,
                covariance: fix.covariance?,
            })
        };
        let walls = || {
            let r = locate_on_walls(&model, &sim.scan, &planned, lidar.intensity_threshold, &icp)
                .ok()?;
            Some(PoseEstimate {
                pose: r.pose,
                covariance: r.covariance,
            })
        };
        let est = match source {
            Source::Reflectors => refl().map(|e| e.pose),
            Source::Walls => walls().map(|e| e.pose),
            Source::Fused => match (refl(), walls()) {
                (Some(a), Some(b)) => match fuse_information(&a, &b, CHI2_3DOF_999) {
                    Fusion::Consistent { estimate, .. } => Some(estimate.pose),
                    Fusion::Inconsistent { .. } => None,
                },
                _ => None,
            },
        };
        match est {
            Some(e) => errs.push(errors(&e, &truth)),
            None => failures += 1,
        }
    }
    let n = errs.len().max(2) as f64;
    let (mut std, mut mean) = ([0.0; 3], [0.0; 3]);
    for i in 0..3 {
        mean[i] = errs.iter().map(|e| e[i]).sum::<f64>() / n;
        std[i] = (errs.iter().map(|e| (e[i] - mean[i]).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    }
    Spread {
        std,
        mean,
        failures,
    }
}
