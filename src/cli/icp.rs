//! `plansight icp`: register two point clouds, or a scan against model
//! segments, and time it.

use super::{Outcome, print_report};
use anyhow::Result;
use plansight::localize::icp::{CloudMethod, CloudRegistration, InitPose, register_cloud_files};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The source cloud (e.g. the scan, sensor frame).
    source: PathBuf,
    /// The target cloud (the point-to-point methods).
    target: Option<PathBuf>,
    /// Initial guess X,Y,THETA (metres, radians).
    #[arg(long, allow_hyphen_values = true)]
    init: InitPose,
    /// Model segments for gb-model / point-to-line (two-sided faces).
    #[arg(long)]
    segments: Option<PathBuf>,
    /// gb-model (= point-to-line), all-icp or all-kdt-icp [default: gb-model
    /// with --segments, else all-kdt-icp].
    #[arg(long)]
    method: Option<CloudMethod>,
    /// Timed repeats; the median is reported.
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// Largest correspondence distance, metres [default: the method's].
    #[arg(long)]
    max_corr: Option<f64>,
    /// Iteration limit [default: the method's].
    #[arg(long)]
    max_iter: Option<usize>,
    /// Point-to-point methods: no Anderson acceleration, the paper's
    /// iteration as written (more iterations, an answer as near the truth).
    #[arg(long)]
    no_accelerate: bool,
    /// Point-to-point methods: match every point, as the peers do (no
    /// voxel downsampling).
    #[arg(long)]
    no_downsample: bool,
    /// Print one JSON object (x, y, theta, iterations, median_ms, ...).
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<Outcome> {
    let report = register_cloud_files(&CloudRegistration {
        source: a.source,
        target: a.target,
        segments: a.segments,
        init: a.init.0,
        method: a.method,
        repeat: a.repeat,
        max_correspondence_m: a.max_corr,
        max_iterations: a.max_iter,
        accelerate: !a.no_accelerate,
        downsample: !a.no_downsample,
    })?;
    print_report(&report, a.json, |r| r.render_text())?;
    Ok(Outcome::Ok)
}
