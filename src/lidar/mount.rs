//! Where the lidar sits on the robot (`[lidar] mount`): the lidar's pose in
//! the robot frame, and the conversions between the robot's reference point
//! and the lidar's origin.
//!
//! Scans are polar about the lidar, so the estimators, the simulator, the
//! visibility prediction and the scan check work with the lidar's pose
//! (`world_from_lidar = world_from_robot * robot_from_lidar`); every pose
//! plansight reports is the robot's (`world_from_lidar * lidar_from_robot`).
//! A zero mount (the default) returns its input unchanged, bit for bit.

use crate::geom::{Pose, pose};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Largest |x|, |y| of a mount, metres: further off is a unit mistake.
pub const MAX_MOUNT_OFFSET_M: f64 = 5.0;

/// The lidar's pose in the robot frame (`robot_from_lidar`): metres forward
/// (x) and left (y) of the robot's reference point, heading counter-clockwise.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Mount {
    /// Forward of the reference point, metres.
    pub x_m: f64,
    /// Left of the reference point, metres.
    pub y_m: f64,
    /// The lidar's 0° beam relative to the robot's forward, degrees.
    pub heading_deg: f64,
}

impl Mount {
    /// Checks the values; the message names `[lidar] mount`.
    pub fn validate(&self) -> Result<(), String> {
        for (v, k) in [(self.x_m, "x_m"), (self.y_m, "y_m")] {
            if !(v.is_finite() && v.abs() <= MAX_MOUNT_OFFSET_M) {
                return Err(format!(
                    "[lidar] mount {k} must be a number within ±{MAX_MOUNT_OFFSET_M} m of the robot's reference point, got {v}"
                ));
            }
        }
        if !self.heading_deg.is_finite() {
            return Err(format!(
                "[lidar] mount heading_deg must be a finite number, got {}",
                self.heading_deg
            ));
        }
        Ok(())
    }

    /// True for the default: the lidar at the reference point, facing forward.
    pub fn is_zero(&self) -> bool {
        self.x_m == 0.0 && self.y_m == 0.0 && self.heading_deg == 0.0
    }

    /// `robot_from_lidar`.
    pub fn robot_from_lidar(&self) -> Pose {
        pose(self.x_m, self.y_m, self.heading_deg.to_radians())
    }

    /// The lidar's pose in the world at the robot pose `world_from_robot`.
    pub fn lidar_pose(&self, world_from_robot: &Pose) -> Pose {
        if self.is_zero() {
            return *world_from_robot;
        }
        world_from_robot * self.robot_from_lidar()
    }

    /// The robot's pose in the world at the lidar pose `world_from_lidar`.
    pub fn robot_pose(&self, world_from_lidar: &Pose) -> Pose {
        if self.is_zero() {
            return *world_from_lidar;
        }
        world_from_lidar * self.robot_from_lidar().inverse()
    }

    /// The covariance of (x, y, θ) of the robot pose, from that of the lidar
    /// pose `world_from_lidar`: right-composing with the constant
    /// `lidar_from_robot` moves the translation by R(θ)·m', whose derivative
    /// in θ leaks heading uncertainty into position.
    pub fn robot_covariance(&self, world_from_lidar: &Pose, cov: &Matrix3<f64>) -> Matrix3<f64> {
        if self.is_zero() {
            return *cov;
        }
        let j = self.robot_jacobian(world_from_lidar);
        j * cov * j.transpose()
    }

    /// The information (inverse covariance) of the robot pose from that of the
    /// lidar pose `world_from_lidar`: J⁻ᵀ I J⁻¹ with J [`Self::robot_jacobian`]
    /// (valid for a singular `info` too: a direction the scan leaves open).
    pub fn robot_information(&self, world_from_lidar: &Pose, info: &Matrix3<f64>) -> Matrix3<f64> {
        if self.is_zero() {
            return *info;
        }
        let mut j_inv = self.robot_jacobian(world_from_lidar);
        j_inv[(0, 2)] = -j_inv[(0, 2)];
        j_inv[(1, 2)] = -j_inv[(1, 2)];
        j_inv.transpose() * info * j_inv
    }

    /// ∂(robot x, y, θ)/∂(lidar x, y, θ) at `world_from_lidar`:
    /// [[1, 0, −(R(θ)m')_y], [0, 1, (R(θ)m')_x], [0, 0, 1]], with m' the
    /// translation of `lidar_from_robot`.
    pub fn robot_jacobian(&self, world_from_lidar: &Pose) -> Matrix3<f64> {
        let m = self.robot_from_lidar().inverse().translation.vector;
        let rm = world_from_lidar.rotation * m;
        Matrix3::new(1.0, 0.0, -rm.y, 0.0, 1.0, rm.x, 0.0, 0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{PoseXYT, wrap_angle};

    fn mount() -> Mount {
        Mount {
            x_m: 0.08,
            y_m: 0.03,
            heading_deg: 2.0,
        }
    }

    #[test]
    fn robot_and_lidar_poses_round_trip() {
        let m = mount();
        let robot = pose(3.0, -1.0, 0.7);
        let lidar = m.lidar_pose(&robot);
        let back = m.robot_pose(&lidar);
        assert!((back.translation.vector - robot.translation.vector).norm() < 1e-12);
        assert!(wrap_angle(back.rotation.angle() - 0.7).abs() < 1e-12);
        // The lidar sits 8 cm forward, 3 cm left, along the robot's heading.
        let d = lidar.translation.vector - robot.translation.vector;
        let (c, s) = (0.7f64.cos(), 0.7f64.sin());
        assert!((d.x - (0.08 * c - 0.03 * s)).abs() < 1e-12);
        assert!((d.y - (0.08 * s + 0.03 * c)).abs() < 1e-12);
    }

    #[test]
    fn zero_mount_is_the_identity_bit_for_bit() {
        let m = Mount::default();
        let p = pose(1.234_567_891, -9.876_543_21, 2.5);
        assert_eq!(m.lidar_pose(&p), p);
        assert_eq!(m.robot_pose(&p), p);
        let c = Matrix3::new(1e-6, 2e-7, 3e-8, 2e-7, 4e-6, 1e-8, 3e-8, 1e-8, 5e-7);
        assert_eq!(m.robot_covariance(&p, &c), c);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = mount();
        let lidar = pose(2.0, 5.0, -2.3);
        let j = m.robot_jacobian(&lidar);
        let f = |x: [f64; 3]| {
            let r = PoseXYT::from(&m.robot_pose(&pose(x[0], x[1], x[2])));
            [r.x, r.y, r.theta]
        };
        let x0 = [2.0, 5.0, -2.3];
        let h = 1e-6;
        for k in 0..3 {
            let (mut a, mut b) = (x0, x0);
            a[k] += h;
            b[k] -= h;
            let (fa, fb) = (f(a), f(b));
            for i in 0..3 {
                let d = if i == 2 {
                    wrap_angle(fa[i] - fb[i])
                } else {
                    fa[i] - fb[i]
                };
                assert!((d / (2.0 * h) - j[(i, k)]).abs() < 1e-8, "J[{i},{k}]");
            }
        }
    }

    #[test]
    fn information_is_the_inverse_of_the_covariance() {
        let m = mount();
        let lidar = pose(-1.0, 4.0, 1.1);
        let c = Matrix3::new(4e-6, 1e-7, 2e-7, 1e-7, 9e-6, -3e-7, 2e-7, -3e-7, 1e-6);
        let info = c.try_inverse().unwrap();
        let want = m.robot_covariance(&lidar, &c).try_inverse().unwrap();
        let got = m.robot_information(&lidar, &info);
        assert!((got - want).norm() / want.norm() < 1e-9);
    }

    #[test]
    fn bad_mounts_name_the_key() {
        for bad in [
            Mount {
                x_m: f64::NAN,
                ..Mount::default()
            },
            Mount {
                y_m: 10.0,
                ..Mount::default()
            },
            Mount {
                heading_deg: f64::INFINITY,
                ..Mount::default()
            },
        ] {
            assert!(bad.validate().unwrap_err().contains("[lidar] mount"));
        }
        assert!(mount().validate().is_ok());
    }
}
