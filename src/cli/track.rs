//! `plansight track`: a pose at every scan of a bag, with its odometry,
//! against the scene standing when each scan was taken.

use super::{Outcome, print_json, print_text, progress_bar, say, stem, write_as_built};
use anyhow::{Context, Result, bail};
use plansight::lidar::StationTiming;
use plansight::lidar::StopParams;
use plansight::lidar::bag::read_bag_with_odometry;
use plansight::lidar::stations::{read_stations_csv, select_scan_indices};
use plansight::localize::icp::InitPose;
use plansight::report::write_track_mcap;
use plansight::sequence::Project;
use plansight::track::{
    START_SIGMA, STATION_STILL_S, SceneSchedule, TrackParams, TrackSummary, Tracker,
    odometry_station_times, read_tum, track_scans, track_svg, tum_text,
};
use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// The ROS 2 bag (directory or .mcap) with LaserScan and, optionally, Odometry.
    #[arg(long, value_name = "PATH")]
    bag: PathBuf,
    /// The LaserScan topic (default: the only one).
    #[arg(long, value_name = "TOPIC")]
    scan_topic: Option<String>,
    /// The nav_msgs/Odometry topic (default: the only one; none: constant velocity).
    #[arg(long, value_name = "TOPIC")]
    odom_topic: Option<String>,
    /// A `task_id,time` CSV of when the robot localized at each station
    /// (default: the robot's stops, one per task in order).
    #[arg(long, value_name = "CSV")]
    stations: Option<PathBuf>,
    /// The initial pose X,Y,THETA (metres, radians, drawing frame; default:
    /// the first task's planned pose, refined from the reflectors in view).
    #[arg(long, allow_hyphen_values = true, value_name = "X,Y,THETA")]
    initial: Option<InitPose>,
    /// A TUM trajectory of the truth (as `simulate --drive` writes it): the
    /// summary and the plot then give the error.
    #[arg(long, value_name = "TUM")]
    truth: Option<PathBuf>,
    /// Write the Foxglove MCAP of the drive here (default: track.mcap in the
    /// output directory); open it in Foxglove with docs/foxglove-layout.json.
    #[arg(long, value_name = "FILE")]
    mcap: Option<PathBuf>,
    /// Output directory (default out/<task-file-stem>/track/).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// Tracks the bag; `CheckFailed` when a scan was LOST.
pub fn run(a: Args) -> Result<Outcome> {
    let project = Project::load(&a.tasks)?;
    let out =
        (a.out.clone()).unwrap_or_else(|| PathBuf::from("out").join(stem(&a.tasks)).join("track"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let rec = read_bag_with_odometry(&a.bag, a.scan_topic.as_deref(), a.odom_topic.as_deref())?;
    let scans = rec.scans.scans;
    if scans.is_empty() {
        bail!("{}: the LaserScan topic has no scans", a.bag.display());
    }
    let odometry = rec.odometry.as_ref().map(|o| o.samples.as_slice());
    let schedule = schedule(&a, &project, &scans, odometry)?;
    let truth = match &a.truth {
        Some(p) => Some(read_tum(p).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let initial = a.initial.as_ref().map_or(project.tasks[0].planned, |p| p.0);
    let params = TrackParams::new(&project);
    let mut tracker = Tracker::new(&project, params, &initial, START_SIGMA);
    let bar = progress_bar(
        scans.len() as u64,
        a.quiet || a.json,
        "{bar:30} {pos}/{len} scans {msg}",
    );
    // Opened first: a path that cannot be written fails now, not after the drive.
    let mcap_path = a.mcap.clone().unwrap_or_else(|| out.join("track.mcap"));
    let mcap_file = std::fs::File::create(&mcap_path)
        .with_context(|| format!("creating the MCAP file {}", mcap_path.display()))?;
    let points = track_scans(
        &mut tracker,
        scans.iter().cloned(),
        odometry,
        &schedule,
        |p| {
            bar.inc(1);
            if let Some(t) = &p.task {
                bar.set_message(format!("next station {t}"));
            }
        },
    )
    .with_context(|| format!("tracking {}", a.bag.display()))?;
    bar.finish_and_clear();

    let tum = out.join("track.tum");
    std::fs::write(&tum, tum_text(&points))
        .with_context(|| format!("writing {}", tum.display()))?;
    let jsonl = out.join("track.jsonl");
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&jsonl).with_context(|| format!("creating {}", jsonl.display()))?,
    );
    for p in &points {
        serde_json::to_writer(&mut f, p)?;
        writeln!(f)?;
    }
    f.flush()
        .with_context(|| format!("writing {}", jsonl.display()))?;
    let svg = out.join("track.svg");
    std::fs::write(&svg, track_svg(&points, truth.as_deref()))
        .with_context(|| format!("writing {}", svg.display()))?;

    let (w, _) = write_track_mcap(
        std::io::BufWriter::new(mcap_file),
        &project,
        &points,
        &|i| scans.get(i).map(|s| s.1.clone()),
    )
    .with_context(|| format!("writing {}", mcap_path.display()))?;
    w.into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("writing {}", mcap_path.display()))?;
    let walls = tracker.as_built().walls(&project, &project.tolerance);
    write_as_built(&out, &project, &walls, a.json)?;
    let summary = TrackSummary::of(&points, truth.as_deref());
    if a.json {
        print_json(&summary)?;
    } else {
        print_text(&summary.render_text())?;
        if rec.odometry.is_none() {
            say!("no odometry in the bag: constant velocity between scans")?;
        }
        say!(
            "wrote {}, {}, {}, {}",
            tum.display(),
            jsonl.display(),
            svg.display(),
            mcap_path.display()
        )?;
    }
    Ok(Outcome::passed(summary.lost == 0))
}

/// When each task's station was: the CSV's times, else the robot's stops.
fn schedule(
    a: &Args,
    project: &Project,
    scans: &[(f64, plansight::lidar::Scan)],
    odometry: Option<&[plansight::lidar::OdomSample]>,
) -> Result<SceneSchedule> {
    if let Some(csv) = &a.stations {
        let rows = read_stations_csv(csv)?;
        return SceneSchedule::from_stations(project, &rows)
            .map_err(|m| anyhow::anyhow!("{}: {m}", csv.display()));
    }
    if let Some(o) = odometry {
        let times = odometry_station_times(o);
        if times.len() != project.tasks.len() {
            bail!(
                "{}: the odometry stands still {} time(s) for {STATION_STILL_S} s or more, but there are {} task(s): give --stations",
                a.bag.display(),
                times.len(),
                project.tasks.len()
            );
        }
        return Ok(SceneSchedule::from_times(times));
    }
    let ids: Vec<String> = project.tasks.iter().map(|t| t.id.clone()).collect();
    let at = select_scan_indices(scans, &ids, &StationTiming::Stops(StopParams::default()))
        .with_context(|| {
            format!(
                "finding the robot's stops in {} (or give --stations)",
                a.bag.display()
            )
        })?;
    Ok(SceneSchedule::from_times(
        at.iter().map(|&i| scans[i].0).collect(),
    ))
}
