//! `plansight predict`: what the lidar will see at every planned station.

use super::{Outcome, print_json, print_text, task_index};
use anyhow::Result;
use plansight::sequence::Project;
use plansight::visibility::{self, PredictionReport, PredictionTable, SceneCaster, TaskPrediction};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// Only this task.
    #[arg(long)]
    task: Option<String>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<Outcome> {
    let project = Project::load(&a.tasks)?;
    let indices: Vec<usize> = match a.task.as_deref() {
        Some(id) => vec![task_index(&project, &a.tasks, id)?],
        None => (0..project.tasks.len()).collect(),
    };
    let predict_task = |k: usize| {
        let task = &project.tasks[k];
        let scene = project.scene_at(k);
        let caster = SceneCaster::new(&scene);
        let p = visibility::predict(&scene, &caster, &task.planned, &project.lidar);
        TaskPrediction::new(&task.id, task.station.as_deref(), &task.planned, &p)
    };
    let unlocalizable = if a.json {
        let report = PredictionReport {
            tasks: indices.into_iter().map(predict_task).collect(),
        };
        print_json(&report)?;
        report
            .tasks
            .iter()
            .filter(|t| t.condition.number() == 0)
            .count()
    } else {
        // Row by row: the table needs none of the tasks' surfaces afterwards.
        let mut table = PredictionTable::default();
        for k in indices {
            table.push(&predict_task(k));
        }
        print_text(&table.render())?;
        table.unlocalizable()
    };
    if unlocalizable > 0 {
        eprintln!("plansight: {unlocalizable} station(s) in condition 0: nothing to localize on");
        return Ok(Outcome::CheckFailed);
    }
    Ok(Outcome::Ok)
}
