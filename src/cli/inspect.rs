//! `plansight inspect`: a summary of a DXF drawing.

use super::{Outcome, print_report};
use anyhow::Result;
use plansight::plan::{self, ImportOptions, Units};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The DXF drawing.
    plan: PathBuf,
    /// Read coordinates in these units instead of $INSUNITS (mm, cm, m, in, ft).
    #[arg(long)]
    units: Option<Units>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<Outcome> {
    let opts = ImportOptions {
        units_override: a.units,
        ..ImportOptions::default()
    };
    let report = plan::inspect(&a.plan, &opts)?;
    print_report(&report, a.json, |r| r.render_text())?;
    Ok(Outcome::Ok)
}
