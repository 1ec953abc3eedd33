//! `plansight check`: the predicted accuracy at every station before work starts.

use super::{Outcome, print_report};
use anyhow::Result;
use plansight::sequence::Project;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<Outcome> {
    let project = Project::load(&a.tasks)?;
    let report = plansight::check::check_project(&project);
    print_report(&report, a.json, |r| r.render_table())?;
    Ok(Outcome::passed(!report.any_unlocalizable()))
}
