//! Which scene stands when: the build follows the robot's stations in time.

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
