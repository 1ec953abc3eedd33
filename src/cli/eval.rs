//! `plansight eval`: the paper's §5 experiment by Monte Carlo — the library's
//! `eval::evaluate` with a progress bar, and its files.

use super::example::materialize_example;
use super::{Outcome, print_json, print_text, progress_bar, say, stem};
use anyhow::{Context, Result, bail};
use plansight::eval::{EvalParams, evaluate, render_table, write_eval};
use plansight::sequence::Project;
use std::path::PathBuf;

/// Largest `--room`, metres: beyond the lidar's range a room adds nothing.
const MAX_ROOM_M: f64 = 100.0;

/// Largest `--clutter`: placement tries each item hundreds of times.
const MAX_CLUTTER: usize = 1000;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML); default: the built-in seed-site example.
    tasks: Option<PathBuf>,
    /// Seeded runs (the seed site: 0.03 s per run bare, 0.2 s with --room 2, most of it all-icp's brute force).
    #[arg(long, default_value_t = 20)]
    runs: usize,
    /// Seed of the first run; run r uses seed + r (run 0 = `run --seed S`).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output directory (default out/<task-file-stem>/eval/).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print eval.json to stdout instead of the table.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Clutter the simulated site with N items (pallets, material stacks,
    /// tubs, containers, a machine) and a hoarding around it, laid out
    /// once from --seed; 0 = the drawing's structures only.
    #[arg(long, value_name = "N", default_value_t = 0)]
    clutter: usize,
    /// Stand the site in a room: a hoarding M metres outside the site's
    /// bounds (with --clutter the default is 3). The paper's tabletop site
    /// stood in a lab whose walls fill most of each scan.
    #[arg(long, value_name = "M")]
    room: Option<f64>,
    /// Simulated true poses lie up to this far off the plan, mm (default:
    /// half the tolerance; the paper's experiment: 30).
    #[arg(long, value_name = "MM")]
    offset_mm: Option<f64>,
    /// ... and up to this heading error, degrees (default: half the tolerance).
    #[arg(long, value_name = "DEG")]
    heading_deg: Option<f64>,
}

/// Refuses arguments out of range, before anything is read or written.
fn check_args(a: &Args) -> Result<()> {
    if a.runs == 0 {
        bail!("--runs must be at least 1");
    }
    if !(a.offset_mm.is_none_or(|v| v.is_finite() && v >= 0.0)
        && a.heading_deg.is_none_or(|v| v.is_finite() && v >= 0.0))
    {
        bail!("--offset-mm and --heading-deg must be non-negative numbers");
    }
    if a.room
        .is_some_and(|m| !(m.is_finite() && (0.0..=MAX_ROOM_M).contains(&m)))
    {
        bail!("--room must be a distance from 0 to {MAX_ROOM_M} m");
    }
    if a.clutter > MAX_CLUTTER {
        bail!(
            "--clutter {}: at most {MAX_CLUTTER} items (a site holds far fewer; \
             each item is tried at hundreds of places)",
            a.clutter
        );
    }
    Ok(())
}

pub fn run(a: Args) -> Result<Outcome> {
    check_args(&a)?;
    let stem = a.tasks.as_deref().map_or("seed-site".into(), stem);
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(stem).join("eval"));
    // A bad task file is reported before anything is written.
    let mkdir = |d: &PathBuf| {
        std::fs::create_dir_all(d)
            .with_context(|| format!("creating output directory {}", d.display()))
    };
    let project = match &a.tasks {
        Some(t) => Project::load(t)?,
        None => {
            mkdir(&out)?;
            Project::load(materialize_example(&out)?)?
        }
    };
    mkdir(&out)?;
    let runs = a.runs;
    let total = (runs * project.tasks.len()) as u64;
    let bar = progress_bar(
        total,
        a.quiet || a.json,
        "{bar:30} {pos}/{len} stations ({elapsed}) {msg}",
    );
    let n = project.tasks.len().max(1);
    let defaults = EvalParams::new(&project, runs, a.seed);
    let params = EvalParams {
        clutter: a.clutter,
        room_m: a.room,
        max_offset_m: a.offset_mm.map_or(defaults.max_offset_m, |mm| mm / 1000.0),
        max_heading_rad: a
            .heading_deg
            .map_or(defaults.max_heading_rad, f64::to_radians),
        ..defaults
    };
    let report = evaluate(&project, &params, |done| {
        bar.set_position(done as u64);
        bar.set_message(format!("run {}/{runs}", (done - 1) / n + 1));
    })?;
    bar.finish_and_clear();
    let files = write_eval(&out, &report)?;
    if a.json {
        print_json(&report)?;
    } else {
        print_text(&render_table(&report))?;
        let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
        say!("wrote {}", names.join(", "))?;
    }
    Ok(Outcome::Ok)
}
