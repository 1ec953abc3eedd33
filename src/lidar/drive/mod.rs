//! `lidar::drive`: a simulated robot driving the build sequence station to
//! station, scanning at the lidar rate, with wheel odometry (issue 17).
//!
//! [`Project`] + [`DriveParams`] → [`simulate_drive`] → [`Drive`]: the true
//! pose and the scene standing at every scan time, odometry samples, the
//! stops and a `stations.csv` row per task. Scans are simulated on demand
//! ([`Drive::scan`], [`Drive::scans`]), so a long drive costs little memory
//! until its scans are asked for; [`Drive::write_bag`] streams them into a
//! rosbag2.
//!
//! # The drive
//! The robot stands at task 0's station, then for every task k: stands
//! `stop_s` at its stop pose (the planned station pose plus the seeded
//! placement offset `run` and `simulate` draw, [`draw_true_pose`] with
//! [`task_seed`]); `walls_appear_at` of the way into the stop, task k's walls
//! appear (the scene goes from `scene_at(k)` to `scene_at(k + 1)`); then it
//! turns on the spot and drives straight legs at `speed_mps` to the next stop,
//! around the walls standing then (a grid search keeping `clearance_m`), and
//! turns to the stop's heading. The `stations.csv` time of task k is the
//! middle of stop k: the robot stands still and the walls of task k are not
//! up yet, and it is the scan that stop detection (`run --bag` without
//! `--stations`) takes too.
//!
//! # Units
//! Seconds on the bag's clock (from `start_time_s`), metres, radians; poses
//! are the robot's reference point in the drawing frame (`world_from_robot`),
//! odometry poses are in the `odom` frame (identity at the first sample).

mod odometry;
mod output;
mod route;
mod timeline;

pub use odometry::OdomErrorModel;
pub use output::{DriveBagTopics, write_stations_csv, write_tum};

use super::bag::OdomSample;
use super::stations::StationTime;
use super::{LidarModel, Scan, SimFaults, SimParams, draw_true_pose, simulate_scan, task_seed};
use crate::geom::{Point, Pose};
use crate::sequence::Project;
use crate::visibility::SceneCaster;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use timeline::Timeline;

/// How the robot drives and what it records. Defaults: 10 Hz scans, 20 Hz
/// odometry, 0.5 m/s, 30°/s, 4 s stops, walls up 75 % into each stop.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriveParams {
    /// Scan rate, Hz.
    pub rate_hz: f64,
    /// Odometry rate, Hz.
    pub odom_rate_hz: f64,
    /// Speed on straight legs, m/s.
    pub speed_mps: f64,
    /// Turn rate on the spot, degrees per second.
    pub turn_rate_deg_s: f64,
    /// Time standing at each station, seconds.
    pub stop_s: f64,
    /// When task k's walls appear, as a fraction of stop k (after the
    /// `stations.csv` time at one half).
    pub walls_appear_at: f64,
    /// Stamp of the first scan, seconds (a ROS time; 0 would read as "unset").
    pub start_time_s: f64,
    /// Stop poses lie within this distance of the plan, metres (`None`: half
    /// the position tolerance, as `run` and `simulate`).
    pub max_offset_m: Option<f64>,
    /// ... and this heading error, radians (`None`: half the heading tolerance).
    pub max_heading_rad: Option<f64>,
    /// Distance legs keep from walls, structures and columns, metres.
    pub clearance_m: f64,
    /// Odometry errors.
    pub odometry: OdomErrorModel,
    /// Lidar noise model.
    pub sim: SimParams,
    /// As-built differences the lidar sees (none by default).
    #[serde(skip)]
    pub faults: SimFaults,
}

impl Default for DriveParams {
    fn default() -> Self {
        DriveParams {
            rate_hz: 10.0,
            odom_rate_hz: 20.0,
            speed_mps: 0.5,
            turn_rate_deg_s: 30.0,
            stop_s: 4.0,
            walls_appear_at: 0.75,
            start_time_s: 1_700_000_000.0,
            max_offset_m: None,
            max_heading_rad: None,
            clearance_m: 0.3,
            odometry: OdomErrorModel::default(),
            sim: SimParams::default(),
            faults: SimFaults::default(),
        }
    }
}

/// Most scans one drive may have (10 hours at 25 Hz): a bound on bad input,
/// not on real use.
pub const MAX_DRIVE_SCANS: usize = 900_000;

impl DriveParams {
    /// Checks the values; the message names the parameter.
    pub fn validate(&self) -> Result<(), DriveError> {
        let bad = |m: String| Err(DriveError::Param(m));
        for (v, k, hi) in [
            (self.rate_hz, "rate_hz", 1000.0),
            (self.odom_rate_hz, "odom_rate_hz", 10_000.0),
            (self.speed_mps, "speed_mps", 10.0),
            (self.turn_rate_deg_s, "turn_rate_deg_s", 3600.0),
            (self.clearance_m, "clearance_m", 10.0),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= hi) {
                return bad(format!("drive {k} must be in (0, {hi}], got {v}"));
            }
        }
        if !(self.stop_s.is_finite() && self.stop_s * self.rate_hz >= 4.0 && self.stop_s <= 3600.0)
        {
            return bad(format!(
                "drive stop_s must hold at least 4 scans (>= {} s at {} Hz) and be at most 3600, got {}",
                4.0 / self.rate_hz,
                self.rate_hz,
                self.stop_s
            ));
        }
        if !(self.walls_appear_at > 0.5 && self.walls_appear_at < 1.0) {
            return bad(format!(
                "drive walls_appear_at must be in (0.5, 1): after the stations.csv time, got {}",
                self.walls_appear_at
            ));
        }
        if !(self.start_time_s.is_finite() && self.start_time_s > 0.0 && self.start_time_s < 2e9) {
            return bad(format!(
                "drive start_time_s must be in (0, 2e9) s (a ROS stamp), got {}",
                self.start_time_s
            ));
        }
        for (v, k) in [
            (self.max_offset_m, "max_offset_m"),
            (self.max_heading_rad, "max_heading_rad"),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v >= 0.0)
            {
                return bad(format!("drive {k} must be >= 0, got {v}"));
            }
        }
        self.odometry.validate().map_err(DriveError::Param)
    }
}

/// Why a drive cannot be simulated.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriveError {
    /// A parameter is out of range.
    #[error("{0}")]
    Param(String),
    /// The drive would be absurdly long.
    #[error(
        "the drive takes {seconds:.0} s, {scans} scans at the rate asked (at most {MAX_DRIVE_SCANS}); \
         check the speeds and the drawing's units"
    )]
    TooLong {
        /// Duration, seconds.
        seconds: f64,
        /// Scans it would have.
        scans: f64,
    },
}

/// One stop of the drive.
#[derive(Clone, Debug, PartialEq)]
pub struct DriveStop {
    /// Index of the task.
    pub task: usize,
    /// The task's id.
    pub task_id: String,
    /// Where the robot stands (the true stop pose).
    pub pose: Pose,
    /// When it arrives, seconds.
    pub start: f64,
    /// When the task's walls appear, seconds.
    pub walls_at: f64,
    /// When it leaves, seconds.
    pub end: f64,
}

/// A simulated drive: the timeline of every scan, the odometry, the stops.
/// Scans are simulated on demand from the stored casters.
#[derive(Clone, Debug)]
pub struct Drive {
    /// `(stamp, true world_from_robot)` of every scan.
    pub truth: Vec<(f64, Pose)>,
    /// Per scan, the scene standing: walls of tasks `0..scene_step[i]`
    /// (`Project::scene_at(scene_step[i])`).
    pub scene_step: Vec<usize>,
    /// Odometry samples (`odom` frame), at `odom_rate_hz`.
    pub odometry: Vec<OdomSample>,
    /// One `stations.csv` row per task (line numbers as [`write_stations_csv`] writes them).
    pub stations: Vec<StationTime>,
    /// The stops, one per task.
    pub stops: Vec<DriveStop>,
    /// Legs that could not keep clear of what stands (driven straight through).
    pub notes: Vec<String>,
    /// The lidar of the project.
    pub lidar: LidarModel,
    sim: SimParams,
    seed: u64,
    rate_hz: f64,
    /// One caster per scene step `0..=tasks`.
    casters: Vec<SceneCaster>,
}

/// Simulates the drive of `project` (see the module doc); deterministic for
/// a `seed` (the stop poses are those `run` draws with the same seed).
pub fn simulate_drive(
    project: &Project,
    params: &DriveParams,
    seed: u64,
) -> Result<Drive, DriveError> {
    params.validate()?;
    let n = project.tasks.len();
    let max_offset = params
        .max_offset_m
        .unwrap_or(project.tolerance.position_mm / 2000.0);
    let max_heading = params
        .max_heading_rad
        .unwrap_or((project.tolerance.heading_deg / 2.0).to_radians());
    let scenes: Vec<_> = (0..=n)
        .map(|k| params.faults.apply(project.scene_at(k)))
        .collect();
    let stop_poses: Vec<Pose> = project
        .tasks
        .iter()
        .enumerate()
        .map(|(k, t)| draw_true_pose(&t.planned, max_offset, max_heading, task_seed(seed, k)))
        .collect();

    let t_start = params.start_time_s;
    let rate = params.turn_rate_deg_s.to_radians();
    let mut tl = Timeline::default();
    let mut stops = Vec::with_capacity(n);
    let mut notes = Vec::new();
    for (k, &stop) in stop_poses.iter().enumerate() {
        let start = tl.end(t_start);
        tl.stand(t_start, stop, params.stop_s);
        stops.push(DriveStop {
            task: k,
            task_id: project.tasks[k].id.clone(),
            pose: stop,
            start,
            walls_at: start + params.walls_appear_at * params.stop_s,
            end: start + params.stop_s,
        });
        let Some(&next) = stop_poses.get(k + 1) else {
            break;
        };
        // The leg is driven in the scene after task k's walls went up.
        let obs = route::Obstacles::of(&scenes[k + 1]);
        let (from, to) = (
            Point::from(stop.translation.vector),
            Point::from(next.translation.vector),
        );
        let (way, ok) = route::route(&obs, from, to, params.clearance_m);
        if !ok {
            notes.push(format!(
                "{} → {}: no way around what stands; the robot drives straight through",
                project.tasks[k].id,
                project.tasks[k + 1].id
            ));
        }
        let mut at = stop;
        for p in &way[1..] {
            at = tl.drive_to(t_start, at, *p, params.speed_mps, rate);
        }
        tl.turn_to(t_start, at, next.rotation.angle(), rate);
        let scans = (tl.end(t_start) - t_start) * params.rate_hz;
        if scans > MAX_DRIVE_SCANS as f64 {
            return Err(DriveError::TooLong {
                seconds: tl.end(t_start) - t_start,
                scans,
            });
        }
    }
    let t_end = tl.end(t_start);
    let times = |hz: f64| -> Vec<f64> {
        let m = ((t_end - t_start) * hz + 1e-9).floor() as usize;
        (0..=m).map(|i| t_start + i as f64 / hz).collect()
    };
    let scan_times = times(params.rate_hz);
    let truth: Vec<(f64, Pose)> = scan_times.iter().map(|&t| (t, tl.pose_at(t))).collect();
    let scene_step = scan_times
        .iter()
        .map(|&t| stops.iter().filter(|s| s.walls_at <= t).count())
        .collect();
    let odometry = odometry::integrate(
        &times(params.odom_rate_hz),
        |t| tl.pose_at(t),
        &params.odometry,
        task_seed(seed ^ ODOM_SALT, 0),
    );
    let stations = stops
        .iter()
        .map(|s| StationTime {
            task_id: s.task_id.clone(),
            time: s.start + 0.5 * params.stop_s,
            line: s.task + 2,
        })
        .collect();
    Ok(Drive {
        truth,
        scene_step,
        odometry,
        stations,
        stops,
        notes,
        lidar: project.lidar.clone(),
        sim: params.sim.clone(),
        seed,
        rate_hz: params.rate_hz,
        casters: scenes.iter().map(SceneCaster::new).collect(),
    })
}

/// Salts keep the odometry and scan noise streams apart from the stop poses'.
const ODOM_SALT: u64 = 0x0D0_3E7E4;
const SCAN_SALT: u64 = 0x5CA_2D41E;

impl Drive {
    /// Number of scans.
    pub fn len(&self) -> usize {
        self.truth.len()
    }

    /// Whether the drive has no scan (never, for a project with tasks).
    pub fn is_empty(&self) -> bool {
        self.truth.is_empty()
    }

    /// Scan rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// Simulates scan `i` (stamped) from its true pose in its scene (cast
    /// from the lidar, `[lidar] mount` on the robot). Panics if `i >= len()`.
    pub fn scan(&self, i: usize) -> Scan {
        self.scan_from(i, &self.lidar.lidar_pose(&self.truth[i].1))
    }

    /// Simulates scan `i`'s scene and noise from another pose (a kidnapped
    /// robot, a lidar mount offset). Panics if `i >= len()`.
    pub fn scan_from(&self, i: usize, world_from_lidar: &Pose) -> Scan {
        let caster = &self.casters[self.scene_step[i].min(self.casters.len() - 1)];
        let seed = task_seed(self.seed ^ SCAN_SALT, i);
        let mut scan = simulate_scan(caster, world_from_lidar, &self.lidar, &self.sim, seed).scan;
        scan.stamp = Some(self.truth[i].0);
        scan
    }

    /// Scans `range` (in parallel), stamped.
    pub fn scans_in(&self, range: std::ops::Range<usize>) -> Vec<(f64, Scan)> {
        range
            .into_par_iter()
            .map(|i| (self.truth[i].0, self.scan(i)))
            .collect()
    }

    /// Every scan, stamped, in memory (about 3 × 8 bytes per beam per scan:
    /// 86 kB for 3,600 beams).
    pub fn scans(&self) -> Vec<(f64, Scan)> {
        self.scans_in(0..self.len())
    }

    /// Kidnaps the robot at `at_s`: from the first scan at or after it, the
    /// true pose is `jump * truth` (a world-frame jump), so those scans see
    /// the site from elsewhere, while the odometry, which never felt the
    /// jump, goes on unchanged. The stops and stations keep their values.
    pub fn kidnap(&mut self, at_s: f64, jump: &Pose) {
        for (_, p) in self.truth.iter_mut().filter(|(t, _)| *t >= at_s) {
            *p = jump * *p;
        }
    }

    /// Duration from the first to the last scan, seconds.
    pub fn duration_s(&self) -> f64 {
        match (self.truth.first(), self.truth.last()) {
            (Some(a), Some(b)) => b.0 - a.0,
            _ => 0.0,
        }
    }

    /// Length of the true path, metres.
    pub fn path_length_m(&self) -> f64 {
        self.truth
            .windows(2)
            .map(|w| (w[1].1.translation.vector - w[0].1.translation.vector).norm())
            .sum()
    }
}
