//! `plansight scans`: what a ROS 2 bag or CARMEN log holds.

use super::{Outcome, print_report};
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The rosbag2 directory, its `.mcap` file, or a CARMEN log (plain or .gz).
    path: PathBuf,
    /// Only decode this LaserScan topic.
    #[arg(long)]
    topic: Option<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<Outcome> {
    let report = plansight::lidar::bag::describe_scans(&a.path, a.topic.as_deref())?;
    print_report(&report, a.json, |r| r.render_text())?;
    Ok(Outcome::Ok)
}
