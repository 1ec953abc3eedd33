//! `plansight run`: files in, files out, around `plansight::pipeline::Runner`.

use super::example::{BuiltOff, materialize_example, simulator};
use super::{Outcome, print_text, progress_bar, say, stem, write_as_built};
use anyhow::{Context, Result, bail};
use plansight::geom::Pose;
use plansight::lidar::bag::{ScanFormat, detect_format, read_bag_with_odometry};
use plansight::lidar::stations::select_scan_indices;
use plansight::lidar::{StationTiming, StopParams, read_timed_scans, scans_for_tasks};
use plansight::pipeline::{Runner, ScanSource, StationRecord};
use plansight::report::{
    INLINE_PICTURES_MAX_BYTES, RunMcap, RunReport, Summary, summary_table, write_html_with,
};
use plansight::report::{RunHeader, RunLog, read_log};
use plansight::sequence::Project;
use plansight::track::{
    START_SIGMA, SceneSchedule, TrackParams, TrackSummary, Tracker, odometry_station_times,
    track_scans,
};
use plansight::verify::Verdict;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML); default: the built-in seed-site example.
    tasks: Option<PathBuf>,
    /// Read scans from DIR/<task-id>.csv instead of simulating them.
    #[arg(long, value_name = "DIR")]
    scans: Option<PathBuf>,
    /// Take the scans from a ROS 2 bag (directory or .mcap) or a CARMEN log.
    #[arg(long, value_name = "PATH", conflicts_with = "scans")]
    bag: Option<PathBuf>,
    /// With --bag: a `task_id,time` CSV naming when the robot stood at each
    /// station (default: detect the robot's stops and take them in order).
    #[arg(long, value_name = "CSV", requires = "bag")]
    stations: Option<PathBuf>,
    /// With --bag: the LaserScan topic (default: the only one).
    #[arg(long, requires = "bag")]
    topic: Option<String>,
    /// Output directory (default out/<task-file-stem>/).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write the Foxglove MCAP of the run here (default: run.mcap in the
    /// output directory); open it in Foxglove with docs/foxglove-layout.json.
    #[arg(long, value_name = "FILE")]
    mcap: Option<PathBuf>,
    /// Seed of the simulator.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue after the last complete station of an interrupted run.
    #[arg(long)]
    resume: bool,
    /// Simulated true poses lie up to this far off the plan, mm (default: half the tolerance).
    #[arg(long, value_name = "MM")]
    offset_mm: Option<f64>,
    /// ... and up to this heading error, degrees (default: half the tolerance).
    #[arg(long, value_name = "DEG")]
    heading_deg: Option<f64>,
    #[command(flatten)]
    built: BuiltOff,
    /// Also run the paper's all-points scan-to-scan ICP (all-icp is slow).
    #[arg(long)]
    all_methods: bool,
    /// Print report.json to stdout instead of the table.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Runs the sequence; `CheckFailed` unless every station passed.
pub fn run(a: Args) -> Result<Outcome> {
    let started = Instant::now();
    let out = match (&a.out, &a.tasks) {
        (Some(o), _) => o.clone(),
        (None, Some(t)) => PathBuf::from("out").join(stem(t)),
        (None, None) => PathBuf::from("out/seed-site"),
    };
    std::fs::create_dir_all(&out)
        .with_context(|| format!("creating output directory {}", out.display()))?;
    let tasks = match &a.tasks {
        Some(t) => t.clone(),
        None => materialize_example(&out)?,
    };
    let project = Project::load(&tasks)?;
    super::warn_survey(&project);
    let (source, priors) = scan_source(&a, &project)?;
    // Opened before the run: a path that cannot be written fails now, not
    // after the last station.
    let mcap_path = a.mcap.clone().unwrap_or_else(|| out.join("run.mcap"));
    let mcap_file = File::create(&mcap_path)
        .with_context(|| format!("creating the MCAP file {}", mcap_path.display()))?;
    let header = RunHeader {
        plansight_run: 1,
        task_file: tasks.display().to_string(),
        seed: a.seed,
        source: source.describe(),
        tasks: project.tasks.len(),
    };
    let extra = plansight::pipeline::ExtraMethods {
        all_points: a.all_methods,
    };
    let mut runner = Runner::new(&project, source, a.seed)
        .with_extra(extra)
        .with_priors(priors);
    let log_path = out.join("run.jsonl");
    // The MCAP is written as the run steps: each station's scan is at hand
    // then (fetched again afterwards, a simulated one is simulated twice).
    let mut mcap = Mcap {
        writer: RunMcap::create(BufWriter::new(mcap_file), &project)
            .with_context(|| format!("writing {}", mcap_path.display()))?,
        time: Duration::ZERO,
    };
    let records = step_all(&a, &project, &mut runner, &log_path, &header, &mut mcap)?;

    let report = RunReport {
        plansight: env!("CARGO_PKG_VERSION").into(),
        task_file: tasks.display().to_string(),
        plan: project.plan.path.display().to_string(),
        seed: a.seed,
        source: header.source.clone(),
        tolerance: [project.tolerance.position_mm, project.tolerance.heading_deg],
        summary: Summary::of(&records),
        stations: records,
        as_built: runner.as_built().walls(&project, &project.tolerance),
    };
    let mcap_started = Instant::now();
    let (w, _) = (mcap.writer)
        .finish(&project, &report.as_built)
        .with_context(|| format!("writing {}", mcap_path.display()))?;
    let _file: File = w
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("writing {}", mcap_path.display()))?;
    let mcap_time = mcap.time + mcap_started.elapsed();
    write_reports(&a, &out, &project, &runner, &report)?;
    write_as_built(&out, &project, &report.as_built, a.json)?;
    if !a.json {
        // What the MCAP costs, so that anyone can check it on their machine.
        let total = started.elapsed();
        let mb = std::fs::metadata(&mcap_path).map_or(0.0, |m| m.len() as f64 / 1e6);
        say!(
            "foxglove: {} ({mb:.1} MB, written in {:.0} ms: {:.0} % of the run)",
            mcap_path.display(),
            mcap_time.as_secs_f64() * 1000.0,
            100.0 * mcap_time.as_secs_f64() / total.as_secs_f64().max(1e-9)
        )?;
    }
    Ok(Outcome::passed(
        report.stations.iter().all(|r| r.verdict == Verdict::Pass),
    ))
}

/// Where the scans come from: a CSV directory, a bag or log, or the simulator;
/// with a bag that has odometry, also the tracked pose at each stop.
fn scan_source(a: &Args, project: &Project) -> Result<(ScanSource, Vec<Option<Pose>>)> {
    Ok(match (&a.scans, &a.bag) {
        (Some(dir), _) => {
            if !dir.is_dir() {
                bail!("--scans {}: not a directory", dir.display());
            }
            (ScanSource::CsvDir(dir.clone()), Vec::new())
        }
        (None, Some(bag)) => {
            let by = match &a.stations {
                Some(csv) => StationTiming::Csv(csv.clone()),
                None => StationTiming::Stops(StopParams::default()),
            };
            let ids: Vec<String> = project.tasks.iter().map(|t| t.id.clone()).collect();
            if detect_format(bag)? == ScanFormat::Carmen {
                let timed = read_timed_scans(bag, a.topic.as_deref())?;
                return Ok((
                    ScanSource::Given(scans_for_tasks(&timed, &ids, &by)?),
                    Vec::new(),
                ));
            }
            let rec = read_bag_with_odometry(bag, a.topic.as_deref(), None)?;
            let scans = rec.scans.scans;
            // A robot's wheels know when it stands still; a scan's ranges do not
            // (driving along a wall changes few of them).
            let by_odometry = match (&a.stations, &rec.odometry) {
                (None, Some(o)) => {
                    stop_scans(&scans, &odometry_station_times(&o.samples), ids.len())
                }
                _ => None,
            };
            let at = match by_odometry {
                Some(at) => at,
                None => select_scan_indices(&scans, &ids, &by)?,
            };
            let given = at.iter().map(|&i| scans[i].1.clone()).collect();
            let priors = match &rec.odometry {
                Some(o) => tracked_at_stops(a, project, scans, &o.samples, &at)?,
                None => Vec::new(),
            };
            (ScanSource::Given(given), priors)
        }
        (None, None) => (
            simulator(project, (a.offset_mm, a.heading_deg), &a.built, a.seed)?,
            Vec::new(),
        ),
    })
}

/// The last scan at or before each station time, when there is one per task.
fn stop_scans(
    scans: &[(f64, plansight::lidar::Scan)],
    times: &[f64],
    tasks: usize,
) -> Option<Vec<usize>> {
    if times.len() != tasks {
        return None;
    }
    (times.iter())
        .map(|&t| scans.partition_point(|(s, _)| *s <= t).checked_sub(1))
        .collect()
}

/// Tracks the whole bag (`plansight track`'s tracker) and gives the tracked
/// pose at each station's scan `at[k]` (`None` where LOST).
fn tracked_at_stops(
    a: &Args,
    project: &Project,
    scans: Vec<(f64, plansight::lidar::Scan)>,
    odometry: &[plansight::lidar::OdomSample],
    at: &[usize],
) -> Result<Vec<Option<Pose>>> {
    let schedule = SceneSchedule::from_times(at.iter().map(|&i| scans[i].0).collect());
    let params = TrackParams::new(project);
    let mut tracker = Tracker::new(project, params, &project.tasks[0].planned, START_SIGMA);
    let n = scans.len();
    let points = track_scans(&mut tracker, scans, Some(odometry), &schedule, |_| {})
        .context("tracking the bag between the stations")?;
    if !(a.quiet || a.json) {
        let s = TrackSummary::of(&points, None);
        say!(
            "tracked {n} scans between the stations: {} OK, {} WEAK, {} DEGRADED, {} LOST",
            s.ok,
            s.weak,
            s.degraded,
            s.lost
        )?;
    }
    Ok((at.iter())
        .map(|&i| {
            let p = points[i].pose.as_ref()?;
            Some(plansight::geom::pose(p.x, p.y, p.theta))
        })
        .collect())
}

/// The run's MCAP being written, and the time spent writing it.
struct Mcap {
    writer: RunMcap<BufWriter<File>>,
    time: Duration,
}

impl Mcap {
    fn station(&mut self, project: &Project, r: &StationRecord, scan: &plansight::lidar::Scan) {
        let t = Instant::now();
        self.writer.station(project, r, Some(scan));
        self.time += t.elapsed();
    }
}

/// Steps through every station, appending each record to the run log and
/// the MCAP; with `--resume`, after replaying the stations the log already
/// holds.
fn step_all(
    a: &Args,
    project: &Project,
    runner: &mut Runner,
    log_path: &Path,
    header: &RunHeader,
    mcap: &mut Mcap,
) -> Result<Vec<StationRecord>> {
    // Resume: replay the finished stations to rebuild the runner's state (walls
    // flagged off-plan, MALOBAL's memory, the previous scan), keep their records.
    let mut records: Vec<StationRecord> = Vec::new();
    let mut log = if a.resume && log_path.is_file() {
        let (old, done, complete) = read_log(log_path)?;
        if old != *header {
            bail!(
                "{} is from another run ({} seed {} {}); remove it or run without --resume",
                log_path.display(),
                old.task_file,
                old.seed,
                old.source
            );
        }
        for (k, r) in done.into_iter().enumerate() {
            let (_, scan) = runner.step_with_scan(k)?;
            mcap.station(project, &r, &scan);
            records.push(r);
        }
        RunLog::reopen(log_path, complete)?
    } else {
        RunLog::create(log_path, header)?
    };

    let bar = progress_bar(
        project.tasks.len() as u64,
        a.quiet || a.json,
        "{bar:30} {pos}/{len} stations {msg}",
    );
    bar.set_position(records.len() as u64);
    for k in records.len()..project.tasks.len() {
        bar.set_message(project.tasks[k].id.clone());
        let (r, scan) = runner.step_with_scan(k)?;
        log.append(&r)?;
        mcap.station(project, &r, &scan);
        records.push(r);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(records)
}

/// Writes report.json and report.html under `out`, and prints the table (or
/// the JSON).
fn write_reports(
    a: &Args,
    out: &Path,
    project: &Project,
    runner: &Runner,
    report: &RunReport,
) -> Result<()> {
    let json_path = out.join("report.json");
    // Straight to the file: a long run's report is tens of MB as a string.
    write_json(&json_path, report).with_context(|| format!("writing {}", json_path.display()))?;
    // Each picture's scan is fetched again from the source (simulated ones
    // are a function of the task and seed): a long run keeps none of them.
    write_html_with(
        out,
        project,
        report,
        &|k| runner.scan_at(k).ok().map(|s| s.0),
        INLINE_PICTURES_MAX_BYTES,
    )
    .with_context(|| format!("writing the HTML report in {}", out.display()))?;
    if a.json {
        let mut stdout = std::io::stdout().lock();
        serde_json::to_writer_pretty(&mut stdout, report)?;
        writeln!(stdout)?;
        stdout.flush()?;
    } else {
        print_text(&summary_table(report))?;
        say!(
            "reports: {}, {}, {}",
            json_path.display(),
            out.join("report.html").display(),
            out.join("run.jsonl").display()
        )?;
    }
    Ok(())
}

/// `value` as pretty JSON and a newline, into a new file at `path`.
fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let mut w = BufWriter::new(File::create(path)?);
    serde_json::to_writer_pretty(&mut w, value)?;
    writeln!(w)?;
    w.flush()?;
    Ok(())
}
