//! `plansight run` and `plansight simulate`: files in, files out, around
//! `plansight::pipeline::Runner`.

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use plansight::lidar::{
    StationTiming, StopParams, read_timed_scans, scans_for_tasks, write_scan_csv,
};
use plansight::pipeline::{RunHeader, RunLog, Runner, ScanSource, StationRecord, read_log};
use plansight::report::{
    INLINE_PICTURES_MAX_BYTES, RunReport, Summary, summary_table, write_html_with,
};
use plansight::sequence::Project;
use plansight::verify::Verdict;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// The shipped seed-site example, built into the binary so a fresh install
/// runs with no arguments.
const SEED_TASKS: &str = include_str!("../../tasks/seed-site.toml");
const SEED_PLAN: &[u8] = include_bytes!("../../plans/seed-site.dxf");

/// Arguments of `plansight run`.
pub struct RunArgs {
    pub tasks: Option<PathBuf>,
    pub scans: Option<PathBuf>,
    /// A bag or log, with the optional stations CSV and topic.
    pub bag: Option<(PathBuf, Option<PathBuf>, Option<String>)>,
    pub out: Option<PathBuf>,
    pub seed: u64,
    pub resume: bool,
    /// Largest simulated offset (mm) and heading error (°); `None` = half the tolerance.
    pub offsets: (Option<f64>, Option<f64>),
    pub all_methods: bool,
    pub json: bool,
    pub quiet: bool,
}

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

/// The simulator, with true poses off the plan by at most the given amounts.
fn simulator(project: &Project, (mm, deg): (Option<f64>, Option<f64>)) -> Result<ScanSource> {
    let mm = mm.unwrap_or(project.tolerance.position_mm / 2.0);
    let deg = deg.unwrap_or(project.tolerance.heading_deg / 2.0);
    if !(mm.is_finite() && mm >= 0.0 && deg.is_finite() && deg >= 0.0) {
        bail!("--offset-mm and --heading-deg must be non-negative numbers");
    }
    Ok(ScanSource::simulated(mm / 1000.0, deg.to_radians()))
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map_or("run".into(), |s| s.to_string_lossy().into_owned())
}

/// Runs the sequence. Returns true when every station passed.
pub fn run(a: RunArgs) -> Result<bool> {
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
    let source = match (&a.scans, &a.bag) {
        (Some(dir), _) => {
            if !dir.is_dir() {
                bail!("--scans {}: not a directory", dir.display());
            }
            ScanSource::CsvDir(dir.clone())
        }
        (None, Some((bag, stations, topic))) => {
            let timed = read_timed_scans(bag, topic.as_deref())?;
            let ids: Vec<String> = project.tasks.iter().map(|t| t.id.clone()).collect();
            let by = match stations {
                Some(csv) => StationTiming::Csv(csv.clone()),
                None => StationTiming::Stops(StopParams::default()),
            };
            ScanSource::Given(scans_for_tasks(&timed, &ids, &by)?)
        }
        (None, None) => simulator(&project, a.offsets)?,
    };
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
    let mut runner = Runner::new(&project, source, a.seed).with_extra(extra);
    let log_path = out.join("run.jsonl");

    // Resume: replay the finished stations to rebuild the runner's state (walls
    // flagged off-plan, MALOBAL's memory, the previous scan), keep their records.
    let mut records: Vec<StationRecord> = Vec::new();
    let mut log = if a.resume && log_path.is_file() {
        let (old, done, complete) = read_log(&log_path)?;
        if old != header {
            bail!(
                "{} is from another run ({} seed {} {}); remove it or run without --resume",
                log_path.display(),
                old.task_file,
                old.seed,
                old.source
            );
        }
        for (k, r) in done.into_iter().enumerate() {
            runner.step(k)?;
            records.push(r);
        }
        RunLog::reopen(&log_path, complete)?
    } else {
        RunLog::create(&log_path, &header)?
    };

    let bar = ProgressBar::new(project.tasks.len() as u64);
    if a.quiet || a.json || !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} stations {msg}")
            .unwrap_or(ProgressStyle::default_bar()),
    );
    bar.set_position(records.len() as u64);
    for k in records.len()..project.tasks.len() {
        bar.set_message(project.tasks[k].id.clone());
        let r = runner.step(k)?;
        log.append(&r)?;
        records.push(r);
        bar.inc(1);
    }
    bar.finish_and_clear();

    let report = RunReport {
        plansight: env!("CARGO_PKG_VERSION").into(),
        task_file: tasks.display().to_string(),
        plan: project.plan.path.display().to_string(),
        seed: a.seed,
        source: header.source.clone(),
        tolerance: [project.tolerance.position_mm, project.tolerance.heading_deg],
        summary: Summary::of(&records),
        stations: records,
    };
    let json_path = out.join("report.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    // Each picture's scan is fetched again from the source (simulated ones
    // are a function of the task and seed): a long run keeps none of them.
    write_html_with(
        &out,
        &project,
        &report,
        &|k| runner.scan_at(k).ok().map(|s| s.0),
        INLINE_PICTURES_MAX_BYTES,
    )
    .with_context(|| format!("writing the HTML report in {}", out.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", summary_table(&report));
        println!(
            "reports: {}, {}, {}",
            json_path.display(),
            out.join("report.html").display(),
            log_path.display()
        );
    }
    Ok(report.stations.iter().all(|r| r.verdict == Verdict::Pass))
}

/// Writes one simulated scan per task and `truth.json`.
pub fn simulate(
    tasks: &Path,
    out: &Path,
    seed: u64,
    offsets: (Option<f64>, Option<f64>),
) -> Result<()> {
    let project = Project::load(tasks)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let runner = Runner::new(&project, simulator(&project, offsets)?, seed);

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
    println!(
        "wrote {} scans and truth.json to {}",
        project.tasks.len(),
        out.display()
    );
    Ok(())
}
