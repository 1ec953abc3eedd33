//! Which scene stands when: the build follows the robot's stations in time.

use crate::lidar::bag::OdomSample;
use crate::lidar::stations::StationTime;
use crate::sequence::Project;

/// The times the robot localized at each task's station: a scan after the
/// time of task k sees task k's walls (the robot localizes, then the crew
/// builds), so the scene of a scan at `t` is the one of build step
/// `#{k : time_k < t}`.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneSchedule {
    /// Station time per task, in task order, s.
    times: Vec<f64>,
}

impl SceneSchedule {
    /// From `stations.csv` rows (`task_id,time`), which must name every task
    /// of `project` once, in an order whose times do not go backwards.
    pub fn from_stations(project: &Project, rows: &[StationTime]) -> Result<SceneSchedule, String> {
        let mut times = vec![None; project.tasks.len()];
        for r in rows {
            let Some(k) = project.task_index(&r.task_id) else {
                return Err(format!(
                    "line {}: task {:?} is not in {}",
                    r.line,
                    r.task_id,
                    project.task_file.display()
                ));
            };
            times[k] = Some(r.time);
        }
        let mut out = Vec::with_capacity(times.len());
        for (k, t) in times.into_iter().enumerate() {
            let id = &project.tasks[k].id;
            let Some(t) = t else {
                return Err(format!("no station time for task {id}"));
            };
            if let Some(prev) = out.last()
                && t < *prev
            {
                return Err(format!(
                    "task {id}'s time {t} s is before the previous task's ({prev} s): the build goes in task order"
                ));
            }
            out.push(t);
        }
        Ok(SceneSchedule { times: out })
    }

    /// From the times of the robot's stops, one per task in order (extra
    /// stops are ignored; too few leave the last tasks unbuilt).
    pub fn from_times(times: Vec<f64>) -> SceneSchedule {
        SceneSchedule { times }
    }

    /// The build step at time `t`: how many stations lie before it.
    pub fn step_at(&self, t: f64) -> usize {
        self.times.partition_point(|&s| s < t)
    }

    /// The station time of task `k`.
    pub fn time_of(&self, k: usize) -> Option<f64> {
        self.times.get(k).copied()
    }
}

/// The robot's stops by its odometry: runs of at least `min_still_s` in
/// which it moves less than 2 mm and 0.1° per second; each stop's
/// `(start, end)` time.
pub fn odometry_stops(samples: &[OdomSample], min_still_s: f64) -> Vec<(f64, f64)> {
    const SPEED_MPS: f64 = 0.002;
    const TURN_RAD_S: f64 = 0.1 * std::f64::consts::PI / 180.0;
    let mut stops = Vec::new();
    let mut start: Option<f64> = None;
    for w in samples.windows(2) {
        let dt = w[1].stamp - w[0].stamp;
        let d = w[0].pose.inverse() * w[1].pose;
        let still = dt > 0.0
            && d.translation.vector.norm() <= SPEED_MPS * dt
            && d.rotation.angle().abs() <= TURN_RAD_S * dt;
        match (still, start) {
            (true, None) => start = Some(w[0].stamp),
            (false, Some(s)) => {
                if w[0].stamp - s >= min_still_s {
                    stops.push((s, w[0].stamp));
                }
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(last)) = (start, samples.last())
        && last.stamp - s >= min_still_s
    {
        stops.push((s, last.stamp));
    }
    stops
}

/// How long the wheels must stand still for a stop to count as a station, s.
pub const STATION_STILL_S: f64 = 2.0;

/// The station times the odometry shows: the middle of each stop of at least
/// [`STATION_STILL_S`], in time order (one per task when the drive is a
/// station-to-station drive).
pub fn odometry_station_times(samples: &[OdomSample]) -> Vec<f64> {
    (odometry_stops(samples, STATION_STILL_S).iter())
        .map(|(s, e)| 0.5 * (s + e))
        .collect()
}
