//! `plansight plan`: the build sequence of a task file.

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
    super::warn_survey(&project);
    print_report(&project.summary(), a.json, |s| s.render_table())?;
    Ok(Outcome::Ok)
}
