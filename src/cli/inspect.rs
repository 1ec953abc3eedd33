//! `plansight inspect`: a summary of a DXF drawing.

use super::{Outcome, print_report};
use anyhow::Result;
use plansight::plan::{ImportOptions, InspectReport, SitePlan, Units, load_survey};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The DXF drawing.
    plan: PathBuf,
    /// Read coordinates in these units instead of $INSUNITS (mm, cm, m, in, ft).
    #[arg(long)]
    units: Option<Units>,
    /// Apply this survey (`id,x,y[,sigma_mm[,new]]` CSV, drawing units) and
    /// list each surveyed reflector's offset from the drawing.
    #[arg(long, value_name = "CSV")]
    survey: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<Outcome> {
    let opts = ImportOptions {
        units_override: a.units,
        ..ImportOptions::default()
    };
    let mut plan = SitePlan::load(&a.plan, &opts)?;
    if let Some(survey) = &a.survey {
        load_survey(survey, &mut plan)?;
    }
    let report = InspectReport::from_plan(&plan);
    print_report(&report, a.json, |r| r.render_text())?;
    Ok(Outcome::Ok)
}
