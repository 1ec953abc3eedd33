//! What `plansight plan` prints: the sequence as a table or JSON.

use super::Project;
use crate::geom::PoseXYT;
use serde::Serialize;
use std::fmt::Write;

/// One row of the sequence.
#[derive(Clone, Debug, Serialize)]
pub struct TaskRow {
    /// Task id.
    pub task: String,
    /// Station id, when the task names one.
    pub station: Option<String>,
    /// Planned pose, metres and radians, drawing frame.
    pub planned: PoseXYT,
    /// How many walls stand while the robot localizes here: those the earlier
    /// tasks build (a count, not the ids: listed per task, 10,000 tasks over
    /// 2,000 walls made 20 million strings; the ids follow from `build`).
    pub standing: usize,
    /// Ids of the walls built at this task (after localizing).
    pub build: Vec<String>,
}

/// The whole sequence.
#[derive(Clone, Debug, Serialize)]
pub struct SequenceSummary {
    /// The task file.
    pub task_file: String,
    /// The drawing.
    pub plan: String,
    /// Units the drawing was read in.
    pub units: String,
    /// Counts of the drawing's walls, reflectors, stations and fixed structures.
    pub walls: usize,
    /// Reflector count.
    pub reflectors: usize,
    /// Station count.
    pub stations: usize,
    /// Fixed-structure count.
    pub fixed: usize,
    /// Walls no task builds.
    pub never_built: Vec<String>,
    /// The tasks in order.
    pub tasks: Vec<TaskRow>,
    /// Surveyed reflectors (`[plan] survey`) and their offsets from the drawing.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub survey: Vec<crate::plan::SurveyedReflector>,
}

impl Project {
    /// The sequence as rows: planned pose, walls standing, walls built.
    pub fn summary(&self) -> SequenceSummary {
        let ids = |idx: &[usize]| {
            idx.iter()
                .map(|&i| self.plan.walls[i].id.clone())
                .collect::<Vec<_>>()
        };
        let mut built = vec![false; self.plan.walls.len()];
        self.tasks
            .iter()
            .flat_map(|t| &t.build)
            .for_each(|&i| built[i] = true);
        SequenceSummary {
            task_file: self.task_file.display().to_string(),
            plan: self.plan.path.display().to_string(),
            units: format!(
                "{}{}",
                self.plan.units,
                if self.plan.units_overridden {
                    " (set in task file)"
                } else {
                    ""
                }
            ),
            walls: self.plan.walls.len(),
            reflectors: self.plan.reflectors.len(),
            stations: self.plan.stations.len(),
            fixed: self.plan.fixed.len(),
            never_built: self
                .plan
                .walls
                .iter()
                .zip(&built)
                .filter(|(_, b)| !**b)
                .map(|(w, _)| w.id.clone())
                .collect(),
            tasks: self
                .tasks
                .iter()
                .scan(0, |built_before, t| {
                    let standing = *built_before;
                    *built_before += t.build.len();
                    Some((standing, t))
                })
                .map(|(standing, t)| TaskRow {
                    task: t.id.clone(),
                    station: t.station.clone(),
                    planned: PoseXYT::from(&t.planned),
                    standing,
                    build: ids(&t.build),
                })
                .collect(),
            survey: self.plan.survey.clone(),
        }
    }
}

impl SequenceSummary {
    /// A fixed-width table for the terminal.
    pub fn render_table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "task file  {}", self.task_file);
        let _ = writeln!(s, "plan       {} ({})", self.plan, self.units);
        let _ = writeln!(
            s,
            "site       {} walls, {} reflectors, {} stations, {} fixed structures\n",
            self.walls, self.reflectors, self.stations, self.fixed
        );
        let _ = writeln!(
            s,
            "{:<10} {:<10} {:>9} {:>9} {:>8}  {:>8}  built here",
            "task", "station", "x [m]", "y [m]", "θ [°]", "standing"
        );
        for t in &self.tasks {
            let _ = writeln!(
                s,
                "{:<10} {:<10} {:>9.3} {:>9.3} {:>8.2}  {:>8}  {}",
                t.task,
                t.station.as_deref().unwrap_or("-"),
                t.planned.x,
                t.planned.y,
                t.planned.theta.to_degrees(),
                t.standing,
                if t.build.is_empty() {
                    "-".to_string()
                } else {
                    t.build.join(", ")
                }
            );
        }
        if !self.survey.is_empty() {
            let _ = writeln!(
                s,
                "\nsurveyed reflectors ({} of {}):\n{}",
                self.survey.len(),
                self.reflectors,
                crate::plan::survey_table(&self.survey)
            );
        }
        if !self.never_built.is_empty() {
            let _ = writeln!(
                s,
                "\nwalls in the drawing that no task builds: {}",
                self.never_built.join(", ")
            );
        }
        s
    }
}
