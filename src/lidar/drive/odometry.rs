//! Wheel odometry with the errors of a real differential drive: each true
//! increment between two odometry times (robot frame) is measured with a
//! scale error, a heading drift per metre driven and white noise, and the
//! measured increments are chained from the origin of the `odom` frame.
//!
//! For a true increment of `d` metres (components `dx`, `dy`) and `dθ`:
//!
//! ```text
//! dx' = (1 + scale_error)·dx + N(0, σt²·d)      σt = noise_m_per_sqrt_m
//! dy' = (1 + scale_error)·dy + N(0, σt²·d)
//! dθ' = dθ + drift·d + N(0, σr²·|dθ| + σrm²·d)  σr = noise_rad_per_sqrt_rad,
//!                                               σrm = noise_rad_per_sqrt_m
//! ```
//!
//! A robot standing still measures no motion (encoders do not tick). The
//! reported covariance is propagated from the white-noise terms only: like a
//! real driver's, it knows nothing of the two biases, which dominate over
//! any distance (1.5 % and 0.4°/m are 1.3 m and 32° after the demo floor's
//! 84 m). A tracker must bring its own motion model.

use super::super::bag::OdomSample;
use crate::geom::{Pose, pose, wrap_angle};
use nalgebra::Matrix3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The odometry error model (see the module doc). Defaults: 1.5 % scale
/// error, 0.4°/m heading drift, 2 mm/√m and 0.3°/√rad plus 0.03°/√m noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdomErrorModel {
    /// Relative distance error (0.015: odometry says 1.015 m per true metre).
    pub scale_error: f64,
    /// Heading drift, degrees per metre driven (counter-clockwise positive).
    pub drift_deg_per_m: f64,
    /// Translation noise, metres per √metre.
    pub noise_m_per_sqrt_m: f64,
    /// Rotation noise from turning, radians per √radian.
    pub noise_rad_per_sqrt_rad: f64,
    /// Rotation noise from driving, radians per √metre.
    pub noise_rad_per_sqrt_m: f64,
}

impl Default for OdomErrorModel {
    fn default() -> Self {
        OdomErrorModel {
            scale_error: 0.015,
            drift_deg_per_m: 0.4,
            noise_m_per_sqrt_m: 0.002,
            noise_rad_per_sqrt_rad: 0.3f64.to_radians(),
            noise_rad_per_sqrt_m: 0.03f64.to_radians(),
        }
    }
}

impl OdomErrorModel {
    /// No error at all: odometry equals the true motion.
    pub fn perfect() -> OdomErrorModel {
        OdomErrorModel {
            scale_error: 0.0,
            drift_deg_per_m: 0.0,
            noise_m_per_sqrt_m: 0.0,
            noise_rad_per_sqrt_rad: 0.0,
            noise_rad_per_sqrt_m: 0.0,
        }
    }

    /// Checks the values; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (v, k) in [
            (self.scale_error, "scale_error"),
            (self.drift_deg_per_m, "drift_deg_per_m"),
        ] {
            if !(v.is_finite() && v.abs() < 1.0e3) {
                return Err(format!("odometry {k} must be a finite number, got {v}"));
            }
        }
        if self.scale_error <= -1.0 {
            return Err(format!(
                "odometry scale_error must be above -1 (a distance), got {}",
                self.scale_error
            ));
        }
        for (v, k) in [
            (self.noise_m_per_sqrt_m, "noise_m_per_sqrt_m"),
            (self.noise_rad_per_sqrt_rad, "noise_rad_per_sqrt_rad"),
            (self.noise_rad_per_sqrt_m, "noise_rad_per_sqrt_m"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("odometry {k} must be >= 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// Odometry at `times` of a robot whose true pose is `truth(t)`: the first
/// sample is the `odom` origin (identity), later ones chain the measured
/// increments. Deterministic for a `seed`.
pub(super) fn integrate(
    times: &[f64],
    truth: impl Fn(f64) -> Pose,
    model: &OdomErrorModel,
    seed: u64,
) -> Vec<OdomSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
    let drift = model.drift_deg_per_m.to_radians();
    let mut out = Vec::with_capacity(times.len());
    let mut odom = Pose::identity();
    let mut cov = Matrix3::<f64>::zeros();
    let mut prev: Option<(f64, Pose)> = None;
    for &t in times {
        let now = truth(t);
        let mut velocity = [0.0; 3];
        if let Some((t0, before)) = prev {
            let inc = before.inverse() * now;
            let (dx, dy) = (inc.translation.x, inc.translation.y);
            let dth = inc.rotation.angle();
            let d = dx.hypot(dy);
            // Draw every variate every step so the stream never shifts.
            let (n1, n2, n3) = (gauss(), gauss(), gauss());
            let st = model.noise_m_per_sqrt_m * d.sqrt();
            let sr = (model.noise_rad_per_sqrt_rad.powi(2) * dth.abs()
                + model.noise_rad_per_sqrt_m.powi(2) * d)
                .sqrt();
            let k = 1.0 + model.scale_error;
            let (mx, my) = (k * dx + st * n1, k * dy + st * n2);
            let mth = dth + drift * d + sr * n3;
            // Covariance: Σ ← F Σ Fᵀ + G Q Gᵀ for odom ⊕ (mx, my, mth).
            let th = odom.rotation.angle();
            let (s, c) = th.sin_cos();
            let f = Matrix3::new(
                1.0,
                0.0,
                -mx * s - my * c,
                0.0,
                1.0,
                mx * c - my * s,
                0.0,
                0.0,
                1.0,
            );
            let g = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
            let q = Matrix3::from_diagonal(&nalgebra::Vector3::new(st * st, st * st, sr * sr));
            cov = f * cov * f.transpose() + g * q * g.transpose();
            odom *= pose(mx, my, mth);
            odom = pose(
                odom.translation.x,
                odom.translation.y,
                wrap_angle(odom.rotation.angle()),
            );
            let dt = t - t0;
            if dt > 0.0 {
                velocity = [mx / dt, my / dt, mth / dt];
            }
        }
        prev = Some((t, now));
        out.push(OdomSample {
            stamp: t,
            pose: odom,
            velocity,
            pose_covariance: cov.into(),
        });
    }
    out
}
