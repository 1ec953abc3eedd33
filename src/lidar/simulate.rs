//! The lidar simulator: the as-built scene seen from a TRUE pose, with noise.
//!
//! Built on the visibility ray caster (one caster, two uses). Deterministic for
//! a given seed: every random draw comes from one ChaCha8 stream.

use super::{LidarModel, Scan};
use crate::geom::{Pose, Vec2, pose, wrap_angle};
use crate::visibility::{SceneCaster, Target};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Noise and intensity model of the simulator. Defaults: no jitter, no
/// dropouts, the range noise of the lidar model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimParams {
    /// Range noise σ, metres; `None` = the lidar model's `range_sigma_m`.
    pub range_sigma_m: Option<f64>,
    /// Bearing jitter σ, degrees (the beam is cast at a slightly wrong angle).
    pub angular_jitter_deg: f64,
    /// Probability that a beam returns nothing.
    pub dropout_probability: f64,
    /// Intensity of reflector film seen head-on at 1 m.
    pub reflector_intensity: f64,
    /// Intensity of walls and fixed structures seen head-on at 1 m.
    pub surface_intensity: f64,
    /// Relative intensity noise (σ as a fraction).
    pub intensity_noise: f64,
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams {
            range_sigma_m: None,
            angular_jitter_deg: 0.0,
            dropout_probability: 0.0,
            reflector_intensity: 2000.0,
            surface_intensity: 60.0,
            intensity_noise: 0.05,
        }
    }
}

/// A simulated scan with its ground truth.
#[derive(Clone, Debug)]
pub struct SimulatedScan {
    /// The scan as the robot would record it.
    pub scan: Scan,
    /// What each beam really hit (`None` for no return).
    pub truth: Vec<Option<Target>>,
    /// The true pose the scan was cast from: the lidar's (`world_from_lidar`;
    /// the robot's when `[lidar] mount` is zero).
    pub true_pose: Pose,
}

/// Intensity falling with incidence and range. Retro-reflective film keeps most of its
/// return up to steep angles, so its fall-off with incidence is gentle.
fn intensity(base: f64, range: f64, incidence: f64, film: bool) -> f64 {
    let c = incidence.cos().max(0.0);
    let angular = if film { c.sqrt() } else { c };
    base * angular / (1.0 + 0.1 * range)
}

/// Simulates one scan of the scene `caster` was built from, seen from
/// `true_pose`, the lidar's pose (`world_from_lidar`: a robot pose times
/// [`LidarModel::lidar_pose`] when the lidar is mounted off the reference point).
pub fn simulate_scan(
    caster: &SceneCaster,
    true_pose: &Pose,
    lidar: &LidarModel,
    params: &SimParams,
    seed: u64,
) -> SimulatedScan {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sigma = params.range_sigma_m.unwrap_or(lidar.range_sigma_m).max(0.0);
    let range_noise = Normal::new(0.0, sigma.max(f64::MIN_POSITIVE)).ok();
    let jitter = Normal::new(
        0.0,
        params
            .angular_jitter_deg
            .to_radians()
            .max(f64::MIN_POSITIVE),
    )
    .ok();
    let inten_noise = Normal::new(0.0, params.intensity_noise.max(f64::MIN_POSITIVE)).ok();
    let origin = crate::geom::Point::from(true_pose.translation.vector);
    let heading = true_pose.rotation.angle();
    let n = lidar.beam_count();
    let (mut angles, mut ranges, mut intens, mut truth) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for i in 0..n {
        let nominal = lidar.beam_angle(i);
        // Draw every variate for every beam, so a change in one beam's outcome never
        // shifts the random stream of the others.
        let dj = if params.angular_jitter_deg > 0.0 {
            jitter.map_or(0.0, |d| d.sample(&mut rng))
        } else {
            0.0
        };
        let dr = if sigma > 0.0 {
            range_noise.map_or(0.0, |d| d.sample(&mut rng))
        } else {
            0.0
        };
        let di = inten_noise.map_or(0.0, |d| d.sample(&mut rng));
        let drop = rng.random::<f64>() < params.dropout_probability;
        let a = heading + nominal + dj;
        let hit = caster.cast_ray(&origin, &Vec2::new(a.cos(), a.sin()), lidar.max_range_m);
        angles.push(nominal);
        match hit {
            Some(h) if !drop => {
                let r = h.range + dr;
                if r >= lidar.min_range_m && r <= lidar.max_range_m {
                    let film = matches!(h.target, Target::Reflector(_));
                    let base = if film {
                        params.reflector_intensity
                    } else {
                        params.surface_intensity
                    };
                    ranges.push(r);
                    intens
                        .push((intensity(base, h.range, h.incidence, film) * (1.0 + di)).max(0.0));
                    truth.push(Some(h.target));
                } else {
                    ranges.push(f64::NAN);
                    intens.push(f64::NAN);
                    truth.push(None);
                }
            }
            _ => {
                ranges.push(f64::NAN);
                intens.push(f64::NAN);
                truth.push(None);
            }
        }
    }
    // Lengths match and angles are finite by construction.
    let scan = Scan::new(angles, ranges, intens)
        .unwrap_or_else(|_| unreachable!("simulator builds consistent scans"));
    SimulatedScan {
        scan,
        truth,
        true_pose: *true_pose,
    }
}

/// A true pose off the plan, as a robot that never stops exactly on its mark:
/// uniform within a disc of `max_offset_m` and ±`max_heading_rad`.
pub fn draw_true_pose(planned: &Pose, max_offset_m: f64, max_heading_rad: f64, seed: u64) -> Pose {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let r = max_offset_m * rng.random::<f64>().sqrt();
    let phi = rng.random::<f64>() * std::f64::consts::TAU;
    let dth = (rng.random::<f64>() * 2.0 - 1.0) * max_heading_rad;
    pose(
        planned.translation.x + r * phi.cos(),
        planned.translation.y + r * phi.sin(),
        wrap_angle(planned.rotation.angle() + dth),
    )
}
