//! What `run`, `eval` and `simulate` share: the shipped seed-site example and
//! the simulator with its offsets.

use anyhow::{Context, Result, bail};
use plansight::pipeline::{ScanSource, SimFaults};
use plansight::sequence::Project;
use std::path::{Path, PathBuf};

/// The shipped seed-site example, built into the binary so a fresh install
/// runs with no arguments.
const SEED_TASKS: &str = include_str!("../../tasks/seed-site.toml");
const SEED_PLAN: &[u8] = include_bytes!("../../plans/seed-site.dxf");

/// Writes the embedded example under `dir` and returns its task file.
pub fn materialize_example(dir: &Path) -> Result<PathBuf> {
    let tasks = dir.join("example/tasks/seed-site.toml");
    let plan = dir.join("example/plans/seed-site.dxf");
    std::fs::create_dir_all(tasks.parent().unwrap_or(dir))?;
    std::fs::create_dir_all(plan.parent().unwrap_or(dir))?;
    std::fs::write(&tasks, SEED_TASKS).with_context(|| format!("writing {}", tasks.display()))?;
    std::fs::write(&plan, SEED_PLAN).with_context(|| format!("writing {}", plan.display()))?;
    Ok(tasks)
}

/// How the simulated site is built: walls off their drawn lines by these σ
/// (`--walls-off-mm`, `--walls-off-deg`).
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct BuiltOff {
    /// Simulate every wall built off its drawn line: shifted N(0, MM) along
    /// its normal (seeded; default 0: where drawn).
    #[arg(long, value_name = "MM", default_value_t = 0.0)]
    pub walls_off_mm: f64,
    /// ... and turned N(0, DEG) about its centre.
    #[arg(long, value_name = "DEG", default_value_t = 0.0)]
    pub walls_off_deg: f64,
}

/// The simulator, with true poses off the plan by at most the given amounts,
/// and the walls built off the drawing as `built` says (seeded by `seed`).
pub fn simulator(
    project: &Project,
    (mm, deg): (Option<f64>, Option<f64>),
    built: &BuiltOff,
    seed: u64,
) -> Result<ScanSource> {
    let mm = mm.unwrap_or(project.tolerance.position_mm / 2.0);
    let deg = deg.unwrap_or(project.tolerance.heading_deg / 2.0);
    if !(mm.is_finite() && mm >= 0.0 && deg.is_finite() && deg >= 0.0) {
        bail!("--offset-mm and --heading-deg must be non-negative numbers");
    }
    let (wmm, wdeg) = (built.walls_off_mm, built.walls_off_deg);
    if !(wmm.is_finite() && wmm >= 0.0 && wdeg.is_finite() && wdeg >= 0.0) {
        bail!("--walls-off-mm and --walls-off-deg must be non-negative numbers");
    }
    let mut source = ScanSource::simulated(mm / 1000.0, deg.to_radians());
    if let ScanSource::Simulate { faults, .. } = &mut source {
        let walls = &project.plan.walls;
        *faults = SimFaults::walls_built_off(walls, wmm / 1000.0, wdeg.to_radians(), seed).0;
    }
    Ok(source)
}
