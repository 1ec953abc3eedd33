//! `plansight simulate`: one simulated scan per task and the true poses, or
//! with `--drive` a robot driving the whole sequence: a rosbag2 of scans and
//! wheel odometry, `stations.csv` and the truth as TUM.

use super::example::{BuiltOff, simulator};
use super::{Outcome, say};
use anyhow::{Context, Result, bail};
use plansight::lidar::drive::{DriveBagTopics, DriveParams, simulate_drive, write_stations_csv};
use plansight::lidar::write_scan_csv;
use plansight::pipeline::{Runner, ScanSource};
use plansight::sequence::Project;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// Output directory for <task-id>.csv and truth.json (with --drive:
    /// drive/ (rosbag2), stations.csv and truth.tum).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Seed of the simulator (the same seed as `run` gives the same scans,
    /// and with --drive the same stop poses).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// True poses lie up to this far off the plan, mm (default: half the tolerance).
    #[arg(long, value_name = "MM")]
    offset_mm: Option<f64>,
    /// ... and up to this heading error, degrees (default: half the tolerance).
    #[arg(long, value_name = "DEG")]
    heading_deg: Option<f64>,
    /// Drive station to station in task order, scanning all the way, with
    /// wheel odometry: writes a rosbag2 (/scan, /odom) instead of CSV scans.
    #[arg(long)]
    drive: bool,
    /// With --drive: scan rate, Hz.
    #[arg(
        long,
        value_name = "HZ",
        default_value_t = 10.0,
        requires = "drive",
        allow_hyphen_values = true
    )]
    rate_hz: f64,
    /// With --drive: speed on straight legs, m/s.
    #[arg(
        long,
        value_name = "M/S",
        default_value_t = 0.5,
        requires = "drive",
        allow_hyphen_values = true
    )]
    speed_mps: f64,
    /// With --drive: odometry scale error (0.015 = 1.5 % too far).
    #[arg(
        long,
        value_name = "FRACTION",
        default_value_t = 0.015,
        requires = "drive"
    )]
    odom_scale_error: f64,
    /// With --drive: odometry heading drift, degrees per metre.
    #[arg(
        long,
        value_name = "DEG",
        default_value_t = 0.4,
        requires = "drive",
        allow_hyphen_values = true
    )]
    odom_drift_deg_per_m: f64,
    #[command(flatten)]
    built: BuiltOff,
}

/// Writes one simulated scan per task and `truth.json`, or the drive.
pub fn run(a: Args) -> Result<Outcome> {
    let project = Project::load(&a.tasks)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    if a.drive {
        return drive(&a, &project);
    }
    let (tasks, out, seed) = (&a.tasks, &a.out, a.seed);
    let source = simulator(&project, (a.offset_mm, a.heading_deg), &a.built, seed)?;
    let runner = Runner::new(&project, source, seed);

    let mut truth = serde_json::Map::new();
    for (k, t) in project.tasks.iter().enumerate() {
        let (scan, pose) = runner.scan_at(k)?;
        write_scan_csv(&out.join(format!("{}.csv", t.id)), &scan)?;
        if let Some(p) = pose {
            truth.insert(
                t.id.clone(),
                serde_json::to_value(plansight::geom::PoseXYT::from(&p))?,
            );
        }
    }
    let doc = serde_json::json!({ "task_file": tasks.display().to_string(), "seed": seed, "true_poses": truth });
    std::fs::write(
        out.join("truth.json"),
        serde_json::to_string_pretty(&doc)? + "\n",
    )?;
    say!(
        "wrote {} scans and truth.json to {}",
        project.tasks.len(),
        out.display()
    )?;
    Ok(Outcome::Ok)
}

/// `--drive`: DIR/drive/ (rosbag2), DIR/stations.csv, DIR/truth.tum.
fn drive(a: &Args, project: &Project) -> Result<Outcome> {
    let mut params = DriveParams {
        rate_hz: a.rate_hz,
        speed_mps: a.speed_mps,
        ..DriveParams::default()
    };
    params.odometry.scale_error = a.odom_scale_error;
    params.odometry.drift_deg_per_m = a.odom_drift_deg_per_m;
    for (v, k) in [
        (a.offset_mm, "--offset-mm"),
        (a.heading_deg, "--heading-deg"),
    ] {
        if v.is_some_and(|v| !(v.is_finite() && v >= 0.0)) {
            bail!("{k} must be a non-negative number");
        }
    }
    // The same walls built off as without --drive (the same seed).
    if let ScanSource::Simulate { faults, .. } =
        simulator(project, (a.offset_mm, a.heading_deg), &a.built, a.seed)?
    {
        params.faults = faults;
    }
    params.max_offset_m = a.offset_mm.map(|mm| mm / 1000.0);
    params.max_heading_rad = a.heading_deg.map(f64::to_radians);
    let started = Instant::now();
    let drive = simulate_drive(project, &params, a.seed)?;
    for n in &drive.notes {
        eprintln!("warning: {n}");
    }
    let bag = a.out.join("drive");
    clear_old_bag(&bag)?;
    let written = drive.write_bag(&bag, &DriveBagTopics::default())?;
    let stations = a.out.join("stations.csv");
    write_stations_csv(&stations, &drive.stations)
        .with_context(|| format!("writing {}", stations.display()))?;
    let tum = a.out.join("truth.tum");
    drive
        .write_truth_tum(&tum)
        .with_context(|| format!("writing {}", tum.display()))?;
    say!(
        "drove {} stations: {:.0} s, {:.1} m, {} scans, {} odometry samples in {:.1} s\n\
         wrote {} ({:.1} MB), {} and {}",
        project.tasks.len(),
        drive.duration_s(),
        drive.path_length_m(),
        drive.len(),
        drive.odometry.len(),
        started.elapsed().as_secs_f64(),
        bag.display(),
        written.bytes as f64 / 1e6,
        stations.display(),
        tum.display()
    )?;
    Ok(Outcome::Ok)
}

/// A bag from an earlier run is replaced (the writer never writes over one);
/// anything else in the way is an error, not deleted.
fn clear_old_bag(bag: &Path) -> Result<()> {
    if !bag.exists() {
        return Ok(());
    }
    let ours = bag.join("metadata.yaml").is_file()
        && std::fs::read_dir(bag)?.all(|e| {
            e.is_ok_and(|e| {
                let n = e.file_name();
                let n = n.to_string_lossy();
                n == "metadata.yaml" || n.ends_with(".mcap")
            })
        });
    if !ours {
        bail!(
            "{} exists and is not a bag written by plansight; remove it or pick another --out",
            bag.display()
        );
    }
    std::fs::remove_dir_all(bag).with_context(|| format!("removing the old {}", bag.display()))
}
