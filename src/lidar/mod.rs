//! `lidar`: the sensor model (`[lidar]` in the task file), scans, the simulator,
//! CSV scans, and real scans in: ROS 2 bags and CARMEN logs ([`bag`]), matched
//! to tasks by [`stations`].
//!
//! # Units
//! Beam angles in radians in the lidar's frame (0 = the lidar's forward,
//! counter-clockwise positive; the robot's frame when `mount` is zero);
//! ranges in metres from the lidar's origin.
//!
//! # Mount
//! [`LidarModel::mount`] is the lidar's pose on the robot. Scans, the
//! simulator ([`simulate_scan`]) and ray casting take the lidar's pose
//! (`world_from_lidar`); the poses plansight reports are the robot's
//! reference point. [`Mount`] converts between the two.

pub mod bag;
mod carmen;
mod clutter;
mod csv;
pub mod drive;
mod mount;
mod scan;
mod simulate;
mod source;
pub mod stations;

pub use bag::{BagError, BagScans, OdomSample, read_bag, read_timed_scans};
pub use clutter::{ClutterItem, ClutterKind, ClutterParams, SiteClutter, site_clutter};
pub use csv::{ScanFileError, parse_scan_csv, parse_scan_csv_bytes, read_scan_csv, write_scan_csv};
pub use mount::{MAX_MOUNT_OFFSET_M, Mount};
pub use scan::{Scan, ScanError};
pub use simulate::{SimParams, SimulatedScan, draw_true_pose, simulate_scan};
pub use source::{ScanSource, SimFaults, SimSceneCache, SourceError, task_seed};
pub use stations::{StationTiming, StopParams, scans_for_tasks};

use serde::{Deserialize, Serialize};

/// A 2D lidar: beam layout, range and noise. Every key has a default that
/// matches the paper's sensor (0.17°... see each field) closely enough to just work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarModel {
    /// Angle between adjacent beams, degrees.
    pub angular_resolution_deg: f64,
    /// Angle of the first beam in the lidar's frame, degrees.
    pub first_beam_deg: f64,
    /// Field of view covered from the first beam counter-clockwise, degrees.
    pub fov_deg: f64,
    /// Longest range that returns, metres.
    pub max_range_m: f64,
    /// Shortest range that returns, metres.
    pub min_range_m: f64,
    /// Standard deviation of the range noise, metres.
    pub range_sigma_m: f64,
    /// Intensity at or above which a return is reflector film.
    pub intensity_threshold: f64,
    /// Beams that must hit a reflector first for it to count as visible.
    pub min_reflector_hits: usize,
    /// The lidar's pose in the robot frame (`mount = { x_m, y_m, heading_deg }`;
    /// default: at the robot's reference point, facing forward).
    pub mount: Mount,
}

impl Default for LidarModel {
    fn default() -> Self {
        LidarModel {
            angular_resolution_deg: 0.25,
            first_beam_deg: -180.0,
            fov_deg: 360.0,
            max_range_m: 30.0,
            min_range_m: 0.05,
            range_sigma_m: 0.010,
            intensity_threshold: 200.0,
            min_reflector_hits: 3,
            mount: Mount::default(),
        }
    }
}

impl LidarModel {
    /// Checks the values; the message names the offending key.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |v: f64, k: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("[lidar] {k} must be a positive number, got {v}"))
            }
        };
        pos(self.angular_resolution_deg, "angular_resolution_deg")?;
        pos(self.fov_deg, "fov_deg")?;
        pos(self.max_range_m, "max_range_m")?;
        if self.fov_deg > 360.0 {
            return Err(format!(
                "[lidar] fov_deg must be at most 360, got {}",
                self.fov_deg
            ));
        }
        if !self.first_beam_deg.is_finite() {
            return Err("[lidar] first_beam_deg must be a finite number".into());
        }
        if !(self.min_range_m.is_finite()
            && self.min_range_m >= 0.0
            && self.min_range_m < self.max_range_m)
        {
            return Err(format!(
                "[lidar] min_range_m must be in [0, max_range_m), got {}",
                self.min_range_m
            ));
        }
        if !(self.range_sigma_m.is_finite() && self.range_sigma_m >= 0.0) {
            return Err(format!(
                "[lidar] range_sigma_m must be >= 0, got {}",
                self.range_sigma_m
            ));
        }
        if self.min_reflector_hits == 0 {
            return Err("[lidar] min_reflector_hits must be at least 1".into());
        }
        self.mount.validate()?;
        if self.beam_count() > 1_000_000 {
            return Err(
                "[lidar] more than a million beams per scan: check angular_resolution_deg".into(),
            );
        }
        Ok(())
    }

    /// The lidar's pose in the robot frame (`robot_from_lidar`).
    pub fn robot_to_lidar(&self) -> crate::geom::Pose {
        self.mount.robot_from_lidar()
    }

    /// The lidar's pose in the world with the robot at `world_from_robot`.
    pub fn lidar_pose(&self, world_from_robot: &crate::geom::Pose) -> crate::geom::Pose {
        self.mount.lidar_pose(world_from_robot)
    }

    /// The robot's pose in the world with the lidar at `world_from_lidar`.
    pub fn robot_pose(&self, world_from_lidar: &crate::geom::Pose) -> crate::geom::Pose {
        self.mount.robot_pose(world_from_lidar)
    }

    /// Number of beams per scan. A 360° scan does not repeat its first beam.
    pub fn beam_count(&self) -> usize {
        let n = self.fov_deg / self.angular_resolution_deg;
        let full = (self.fov_deg - 360.0).abs() < 1e-9;
        let k = (n + 1e-9).floor() as usize;
        if full { k.max(1) } else { k + 1 }
    }

    /// Angle of beam `i` in the lidar's frame, radians.
    pub fn beam_angle(&self, i: usize) -> f64 {
        (self.first_beam_deg + i as f64 * self.angular_resolution_deg).to_radians()
    }

    /// All beam angles, radians.
    pub fn beam_angles(&self) -> Vec<f64> {
        (0..self.beam_count()).map(|i| self.beam_angle(i)).collect()
    }

    /// Angular resolution in radians.
    pub fn resolution_rad(&self) -> f64 {
        self.angular_resolution_deg.to_radians()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beam_layout_counts_full_and_partial_fov() {
        let full = LidarModel {
            angular_resolution_deg: 0.25,
            ..Default::default()
        };
        assert_eq!(full.beam_count(), 1440);
        let paper = LidarModel {
            angular_resolution_deg: 0.17,
            ..Default::default()
        };
        assert_eq!(paper.beam_count(), 2117);
        let sick = LidarModel {
            angular_resolution_deg: 0.5,
            first_beam_deg: -135.0,
            fov_deg: 270.0,
            ..Default::default()
        };
        assert_eq!(sick.beam_count(), 541);
        assert!((sick.beam_angle(540) - 135f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn validation_names_the_key() {
        let bad = LidarModel {
            max_range_m: -1.0,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("max_range_m"));
        assert!(LidarModel::default().validate().is_ok());
    }
}
