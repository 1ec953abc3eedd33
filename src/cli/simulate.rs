//! `plansight simulate`: one simulated scan per task, and the true poses.

use super::Outcome;
use super::example::simulator;
use anyhow::{Context, Result};
use plansight::lidar::write_scan_csv;
use plansight::pipeline::Runner;
use plansight::sequence::Project;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// Output directory for <task-id>.csv and truth.json.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Seed of the simulator (the same seed as `run` gives the same scans).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// True poses lie up to this far off the plan, mm (default: half the tolerance).
    #[arg(long, value_name = "MM")]
    offset_mm: Option<f64>,
    /// ... and up to this heading error, degrees (default: half the tolerance).
    #[arg(long, value_name = "DEG")]
    heading_deg: Option<f64>,
}

/// Writes one simulated scan per task and `truth.json`.
pub fn run(a: Args) -> Result<Outcome> {
    let (tasks, out, seed) = (&a.tasks, &a.out, a.seed);
    let project = Project::load(tasks)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let source = simulator(&project, (a.offset_mm, a.heading_deg))?;
    let runner = Runner::new(&project, source, seed);

    let mut truth = serde_json::Map::new();
    for (k, t) in project.tasks.iter().enumerate() {
        let (scan, pose) = runner.scan_at(k)?;
        write_scan_csv(&out.join(format!("{}.csv", t.id)), &scan)?;
        if let Some(p) = pose {
            truth.insert(
                t.id.clone(),
                serde_json::to_value(plansight::geom::PoseXYT::from(&p))?,
            );
        }
    }
    let doc = serde_json::json!({ "task_file": tasks.display().to_string(), "seed": seed, "true_poses": truth });
    std::fs::write(
        out.join("truth.json"),
        serde_json::to_string_pretty(&doc)? + "\n",
    )?;
    println!(
        "wrote {} scans and truth.json to {}",
        project.tasks.len(),
        out.display()
    );
    Ok(Outcome::Ok)
}
