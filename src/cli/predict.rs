//! `plansight predict`: what the lidar will see at every planned station.

use super::{Outcome, print_text, task_index};
use anyhow::{Context, Result};
use plansight::sequence::Project;
use plansight::visibility::{
    PredictParams, Prediction, PredictionTable, PredictionWriter, SequenceScene,
};
use rayon::prelude::*;
use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// Only this task.
    #[arg(long)]
    task: Option<String>,
    /// Print JSON instead of a table: per task the condition, the counts and
    /// what is visible (walls the same as at the task before are named, not
    /// repeated; docs/formats.md), written as the tasks are predicted.
    #[arg(long)]
    json: bool,
}

/// Tasks predicted in parallel at a time, then written in order.
const BATCH: usize = 16;

pub fn run(a: Args) -> Result<Outcome> {
    let project = Project::load(&a.tasks)?;
    let indices: Vec<usize> = match a.task.as_deref() {
        Some(id) => vec![task_index(&project, &a.tasks, id)?],
        None => (0..project.tasks.len()).collect(),
    };
    // One scene and caster for the whole sequence, the walls masked by build step.
    let sequence = SequenceScene::new(&project);
    let params = PredictParams::default();
    let predict_task = |&k: &usize| {
        let planned = &project.tasks[k].planned;
        sequence.predict_at(k, planned, &project.lidar, &params)
    };
    // Batches in parallel (rayon), each handed on in task order.
    let each = |f: &mut dyn FnMut(usize, Prediction) -> Result<()>| -> Result<()> {
        for batch in indices.chunks(BATCH) {
            let done: Vec<Prediction> = batch.par_iter().map(predict_task).collect();
            for (&k, p) in batch.iter().zip(done) {
                f(k, p)?;
            }
        }
        Ok(())
    };
    let mut unlocalizable = 0;
    if a.json {
        let out = std::io::BufWriter::new(std::io::stdout().lock());
        let mut w = PredictionWriter::new(out).context("writing JSON to stdout")?;
        each(&mut |k, p| {
            let t = &project.tasks[k];
            unlocalizable += usize::from(p.condition.number() == 0);
            w.push(&t.id, t.station.as_deref(), &t.planned, &p)
                .context("writing JSON to stdout")
        })?;
        w.finish().context("writing JSON to stdout")?.flush()?;
    } else {
        // Row by row: the table needs none of the tasks' surfaces afterwards.
        let mut table = PredictionTable::default();
        each(&mut |k, p| {
            let t = &project.tasks[k];
            table.push_prediction(&t.id, t.station.as_deref(), &p);
            Ok(())
        })?;
        print_text(&table.render())?;
        unlocalizable = table.unlocalizable();
    }
    if unlocalizable > 0 {
        eprintln!("plansight: {unlocalizable} station(s) in condition 0: nothing to localize on");
        return Ok(Outcome::CheckFailed);
    }
    Ok(Outcome::Ok)
}
