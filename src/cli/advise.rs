//! `plansight advise`: where to add reflectors so that every station is OK.

use super::{Outcome, print_report};
use anyhow::Result;
use plansight::check::{AdviseParams, CandidateSource};
use plansight::sequence::Project;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// Reflectors to add, at most.
    #[arg(long, default_value_t = 1)]
    add: usize,
    /// Candidate positions: `grid` over the drawing, `fixed` along fixed
    /// structures, or `all`.
    #[arg(long, default_value = "grid")]
    candidates: CandidateSource,
    /// Grid spacing, metres (default: adapted to the site size).
    #[arg(long)]
    spacing: Option<f64>,
    /// Write the advised reflectors into a copy of the drawing.
    #[arg(long)]
    write: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<Outcome> {
    let project = Project::load(&a.tasks)?;
    let params = AdviseParams {
        add: a.add,
        candidates: a.candidates,
        spacing_m: a.spacing,
        ..Default::default()
    };
    let advice = plansight::check::advise(&project, &params)?;
    if let Some(out) = &a.write {
        plansight::check::write_advice_dxf(&project, &advice, out)?;
    }
    print_report(&advice, a.json, |r| r.render_text())?;
    // A station still not OK with every advised reflector: the check failed.
    Ok(Outcome::passed(advice.all_ok))
}
