//! `plansight locate`: localize one scan at one task.

use super::{Outcome, print_report, task_index};
use anyhow::Result;
use plansight::lidar::read_scan_csv;
use plansight::localize::icp::InitPose;
use plansight::locate::{LocateRequest, LocateStatus};
use plansight::pipeline::Method;
use plansight::sequence::Project;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// The task the scan was taken at (its scene state and planned pose).
    #[arg(long)]
    task: String,
    /// The scan (CSV `angle,range,intensity`).
    #[arg(long)]
    scan: PathBuf,
    /// reflectors (= arti-ref-m), all-icp, all-kdt-icp, gb-kdt-icp,
    /// malobal, gb-model or fused.
    #[arg(long, default_value = "fused")]
    method: Method,
    /// The previous task's scan, for the scan-to-scan methods (all-icp,
    /// all-kdt-icp, gb-kdt-icp, malobal).
    #[arg(long, value_name = "CSV")]
    previous: Option<PathBuf>,
    /// Prior pose X,Y,THETA (metres, radians, drawing frame) instead of the
    /// planned pose: e.g. where the robot believes it is.
    #[arg(long, allow_hyphen_values = true)]
    prior: Option<InitPose>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<Outcome> {
    let project = Project::load(&a.tasks)?;
    let k = task_index(&project, &a.tasks, &a.task)?;
    let scan = read_scan_csv(&a.scan)?;
    let previous = a.previous.as_deref().map(read_scan_csv).transpose()?;
    let located = plansight::locate::locate(
        &project,
        &LocateRequest {
            task: k,
            scan: &scan,
            previous_scan: previous.as_ref(),
            prior: a.prior.map(|p| p.0),
            method: a.method,
        },
    )?;
    print_report(&located, a.json, |r| r.render_text())?;
    Ok(Outcome::passed(located.status != LocateStatus::Lost))
}
