//! The motion between scans: wheel odometry (or, without it, constant
//! velocity) predicts the pose, and a scan's pose estimate corrects it in
//! information form.
//!
//! The filter's state is the pose (x, y, θ) and the odometry's two systematic
//! errors, its distance scale `s` and its heading drift per metre `b`: a wheel
//! a little small or two wheels a little unequal bias every increment the same
//! way, so over a leg their error grows with the distance, not with its root.
//! Where the scans fix the pose, they calibrate both; where they do not (a
//! corridor's length), the covariance grows as the odometry's error does.
//!
//! # Units
//! Metres, radians, seconds; `s` is a fraction, `b` radians per metre.

use crate::geom::{Pose, wrap_angle};
use nalgebra::{Matrix3, Matrix5, SMatrix, Vector3, Vector5};
use serde::{Deserialize, Serialize};

/// How wrong the wheel odometry may be: the task file's `[odometry]`.
/// Defaults for a differential-drive layout robot on a concrete slab.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdometryModel {
    /// 1σ of the systematic distance scale error, percent.
    pub scale_percent: f64,
    /// 1σ of the systematic heading drift, degrees per metre driven.
    pub drift_deg_per_m: f64,
    /// White noise of each increment's length, percent of it.
    pub distance_noise_percent: f64,
    /// White sideways slip, percent of the distance.
    pub lateral_noise_percent: f64,
    /// White noise of a turn, percent of the angle turned.
    pub turn_noise_percent: f64,
    /// Pose noise that grows with time alone (vibration, a nudge while
    /// standing), millimetres per √s.
    pub standstill_mm_per_sqrt_s: f64,
    /// Heading noise that grows with time alone, degrees per √s.
    pub standstill_deg_per_sqrt_s: f64,
    /// Without odometry: the constant-velocity model's acceleration, m/s².
    pub acceleration_mps2: f64,
    /// Without odometry: its angular acceleration, degrees/s².
    pub angular_acceleration_dps2: f64,
}

impl Default for OdometryModel {
    fn default() -> Self {
        OdometryModel {
            scale_percent: 2.0,
            drift_deg_per_m: 0.5,
            distance_noise_percent: 1.0,
            lateral_noise_percent: 0.5,
            turn_noise_percent: 1.0,
            standstill_mm_per_sqrt_s: 0.5,
            standstill_deg_per_sqrt_s: 0.01,
            acceleration_mps2: 0.5,
            angular_acceleration_dps2: 60.0,
        }
    }
}

impl OdometryModel {
    /// Every value finite and not negative; else which one is not.
    pub fn validate(&self) -> Result<(), String> {
        let fields = [
            ("scale_percent", self.scale_percent),
            ("drift_deg_per_m", self.drift_deg_per_m),
            ("distance_noise_percent", self.distance_noise_percent),
            ("lateral_noise_percent", self.lateral_noise_percent),
            ("turn_noise_percent", self.turn_noise_percent),
            ("standstill_mm_per_sqrt_s", self.standstill_mm_per_sqrt_s),
            ("standstill_deg_per_sqrt_s", self.standstill_deg_per_sqrt_s),
            ("acceleration_mps2", self.acceleration_mps2),
            ("angular_acceleration_dps2", self.angular_acceleration_dps2),
        ];
        match fields.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            Some((k, v)) => Err(format!("[odometry] {k} = {v}: must be a finite number ≥ 0")),
            None => Ok(()),
        }
    }
}

/// A motion between two scans, in the robot frame at the first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    /// The wheel odometry's increment (dx, dy, dθ).
    Odometry(Vector3<f64>),
    /// No odometry: the last velocity (robot frame, per second) carried on.
    ConstantVelocity(Vector3<f64>),
}

/// The filter: pose and odometry biases, with their covariance.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionFilter {
    /// (x, y, θ, scale error, drift per metre).
    pub state: Vector5<f64>,
    /// Its covariance.
    pub covariance: Matrix5<f64>,
}

/// A σ above this (metres, or radians for the heading) means the direction
/// is not measured at all: the estimator's stand-in for "unconstrained".
const UNMEASURED_SIGMA: f64 = 1.0;

impl MotionFilter {
    /// Starts at `pose` with covariance `pose_cov` and the odometry's bias priors.
    pub fn new(pose: &Pose, pose_cov: &Matrix3<f64>, model: &OdometryModel) -> MotionFilter {
        let mut covariance = Matrix5::zeros();
        covariance.fixed_view_mut::<3, 3>(0, 0).copy_from(pose_cov);
        covariance[(3, 3)] = (model.scale_percent / 100.0).powi(2);
        covariance[(4, 4)] = model.drift_deg_per_m.to_radians().powi(2);
        MotionFilter {
            state: Vector5::new(
                pose.translation.x,
                pose.translation.y,
                pose.rotation.angle(),
                0.0,
                0.0,
            ),
            covariance,
        }
    }

    /// The pose.
    pub fn pose(&self) -> Pose {
        crate::geom::pose(self.state[0], self.state[1], self.state[2])
    }

    /// The pose's covariance (x, y, θ).
    pub fn pose_covariance(&self) -> Matrix3<f64> {
        self.covariance.fixed_view::<3, 3>(0, 0).into_owned()
    }

    /// Moves the filter by `motion` over `dt` seconds.
    pub fn predict(&mut self, motion: &Motion, dt: f64, model: &OdometryModel) {
        let dt = dt.max(0.0);
        let (u, cv) = match motion {
            Motion::Odometry(u) => (*u, false),
            Motion::ConstantVelocity(v) => (v * dt, true),
        };
        let (x, th, s, b) = (self.state, self.state[2], self.state[3], self.state[4]);
        let d = u.xy().norm();
        // Constant velocity carries no wheel biases: the increment is a guess.
        let (k, drift) = if cv { (1.0, 0.0) } else { (1.0 + s, b * d) };
        let (sn, c) = th.sin_cos();
        let world = Vector3::new(c * u.x - sn * u.y, sn * u.x + c * u.y, u.z);
        self.state = Vector5::new(
            x[0] + k * world.x,
            x[1] + k * world.y,
            wrap_angle(th + u.z + drift),
            s,
            b,
        );
        let mut f = Matrix5::identity();
        f[(0, 2)] = -k * world.y;
        f[(1, 2)] = k * world.x;
        if !cv {
            f[(0, 3)] = world.x;
            f[(1, 3)] = world.y;
            f[(2, 4)] = d;
        }
        // White increment noise, robot frame, rotated into the world.
        let q_robot = if cv {
            let a = model.acceleration_mps2 * dt * dt;
            let alpha = model.angular_acceleration_dps2.to_radians() * dt * dt;
            Vector3::new(
                (a + 0.2 * u.x.abs()).powi(2),
                (a + 0.2 * u.y.abs()).powi(2),
                (alpha + 0.2 * u.z.abs()).powi(2),
            )
        } else {
            let lat = model.lateral_noise_percent / 100.0 * d;
            let dist = model.distance_noise_percent / 100.0;
            let turn = model.turn_noise_percent / 100.0 * u.z.abs();
            Vector3::new(
                (dist * u.x).powi(2) + lat * lat,
                (dist * u.y).powi(2) + lat * lat,
                turn * turn,
            )
        };
        let g = SMatrix::<f64, 5, 3>::from_row_slice(&[
            c, -sn, 0.0, //
            sn, c, 0.0, //
            0.0, 0.0, 1.0, //
            0.0, 0.0, 0.0, //
            0.0, 0.0, 0.0,
        ]);
        let mut q = g * Matrix3::from_diagonal(&q_robot) * g.transpose();
        let pos = model.standstill_mm_per_sqrt_s / 1000.0;
        let head = model.standstill_deg_per_sqrt_s.to_radians();
        q[(0, 0)] += pos * pos * dt;
        q[(1, 1)] += pos * pos * dt;
        q[(2, 2)] += head * head * dt;
        self.covariance = f * self.covariance * f.transpose() + q;
        self.symmetrize();
    }

    /// The Mahalanobis distance² of a measured pose from the filter's, in
    /// the directions the measurement constrains (3 degrees of freedom at most).
    pub fn distance2(&self, z: &Pose, z_cov: &Matrix3<f64>) -> f64 {
        let nu = self.innovation(z);
        let s = self.pose_covariance() + z_cov;
        match s.try_inverse() {
            Some(si) => (nu.transpose() * si * nu)[0].max(0.0),
            None => f64::INFINITY,
        }
    }

    /// Corrects the filter with a measured pose `z` of covariance `z_cov`, in
    /// information form: directions `z_cov` leaves unmeasured (σ > 1 m, the
    /// estimator's "unconstrained") carry no information, so the prediction
    /// keeps them, and a step cannot slide along them.
    pub fn update(&mut self, z: &Pose, z_cov: &Matrix3<f64>) {
        let info = information(z_cov);
        let nu = self.innovation(z);
        let mut p = self.covariance;
        for i in 0..5 {
            p[(i, i)] += 1e-15;
        }
        let Some(y) = p.cholesky().map(|c| c.inverse()) else {
            return;
        };
        let mut h_info = Matrix5::zeros();
        h_info.fixed_view_mut::<3, 3>(0, 0).copy_from(&info);
        let Some(post) = (y + h_info).cholesky().map(|c| c.inverse()) else {
            return;
        };
        let mut g = Vector5::zeros();
        g.fixed_rows_mut::<3>(0).copy_from(&(info * nu));
        self.state += post * g;
        self.state[2] = wrap_angle(self.state[2]);
        self.covariance = post;
        self.symmetrize();
    }

    fn innovation(&self, z: &Pose) -> Vector3<f64> {
        Vector3::new(
            z.translation.x - self.state[0],
            z.translation.y - self.state[1],
            wrap_angle(z.rotation.angle() - self.state[2]),
        )
    }

    fn symmetrize(&mut self) {
        self.covariance = 0.5 * (self.covariance + self.covariance.transpose());
    }
}

/// The information matrix of a pose covariance, with no information along
/// its unmeasured directions.
pub fn information(cov: &Matrix3<f64>) -> Matrix3<f64> {
    let eig = (0.5 * (cov + cov.transpose())).symmetric_eigen();
    let mut info = Matrix3::zeros();
    for i in 0..3 {
        let l = eig.eigenvalues[i];
        if l > 0.0 && l < UNMEASURED_SIGMA * UNMEASURED_SIGMA {
            let v = eig.eigenvectors.column(i);
            info += v * v.transpose() / l;
        }
    }
    info
}

/// The increment from odometry pose `a` to `b`, in the robot frame at `a`.
pub fn increment(a: &Pose, b: &Pose) -> Vector3<f64> {
    let d = a.inverse() * b;
    Vector3::new(d.translation.x, d.translation.y, d.rotation.angle())
}

/// How many directions of a pose covariance are unmeasured.
pub fn unmeasured_directions(cov: &Matrix3<f64>) -> usize {
    let eig = cov.symmetric_eigen();
    (eig.eigenvalues.iter())
        .filter(|l| l.is_nan() || **l >= UNMEASURED_SIGMA * UNMEASURED_SIGMA)
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::pose;

    #[test]
    fn a_straight_leg_grows_the_along_variance_with_the_scale_error() {
        let m = OdometryModel::default();
        let mut f = MotionFilter::new(&pose(0.0, 0.0, 0.0), &Matrix3::zeros(), &m);
        for _ in 0..100 {
            f.predict(&Motion::Odometry(Vector3::new(0.1, 0.0, 0.0)), 0.1, &m);
        }
        assert!((f.state[0] - 10.0).abs() < 1e-9);
        let sx = f.covariance[(0, 0)].sqrt();
        // Systematic 2 % over 10 m is 0.2 m; the white 1 % adds √100 · 1 mm.
        assert!(
            (sx - (0.2f64.powi(2) + 0.01f64.powi(2)).sqrt()).abs() < 0.002,
            "{sx}"
        );
        // The heading drift 0.5°/m over 10 m, and its lever arm sideways.
        let sth = f.covariance[(2, 2)].sqrt().to_degrees();
        assert!((sth - 5.0).abs() < 0.1, "{sth}");
        assert!(f.covariance[(1, 1)].sqrt() > 0.3);
    }

    #[test]
    fn a_measurement_that_fixes_only_y_leaves_x_to_the_prediction() {
        let m = OdometryModel::default();
        let p0 = Matrix3::from_diagonal(&Vector3::new(0.04, 0.04, 0.01));
        let mut f = MotionFilter::new(&pose(1.0, 2.0, 0.0), &p0, &m);
        let z_cov = Matrix3::from_diagonal(&Vector3::new(1e6, 1e-6, 1e-6));
        f.update(&pose(5.0, 2.1, 0.01), &z_cov);
        assert!((f.state[0] - 1.0).abs() < 1e-9, "x slid to {}", f.state[0]);
        assert!((f.state[1] - 2.1).abs() < 1e-4);
        assert!((f.covariance[(0, 0)] - 0.04).abs() < 1e-9);
        assert!(f.covariance[(1, 1)] < 2e-6);
        assert_eq!(unmeasured_directions(&z_cov), 1);
    }

    #[test]
    fn repeated_fixes_calibrate_the_scale_error() {
        let m = OdometryModel::default();
        let mut f = MotionFilter::new(&pose(0.0, 0.0, 0.0), &Matrix3::zeros(), &m);
        let z_cov = Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, 1e-8));
        // The wheels report 0.1 m per step; the robot drives 0.103 m.
        for k in 1..=200 {
            f.predict(&Motion::Odometry(Vector3::new(0.1, 0.0, 0.0)), 0.1, &m);
            f.update(&pose(0.103 * k as f64, 0.0, 0.0), &z_cov);
        }
        assert!((f.state[3] - 0.03).abs() < 0.003, "scale {}", f.state[3]);
    }
}
