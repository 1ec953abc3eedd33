//! The `plansight` command line: parses arguments, calls the library, prints.
//! Exit codes: 0 success, 1 a check failed (verification, unlocalizable
//! station), 2 an error (bad input, I/O).

// Binary-only glue lives in src/cli/ (the library never sees it).
#[path = "cli/run.rs"]
mod run;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use plansight::plan::{self, ImportOptions, Units};
use plansight::sequence::Project;
use plansight::visibility::{self, PredictionReport, PredictionTable, SceneCaster, TaskPrediction};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// plansight — keeps a construction robot localized against the site drawing
/// while the building grows around it.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Opts {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Summarize a DXF drawing: version, units, extents, entities, roles, ids.
    Inspect {
        /// The DXF drawing.
        plan: PathBuf,
        /// Read coordinates in these units instead of $INSUNITS (mm, cm, m, in, ft).
        #[arg(long)]
        units: Option<Units>,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Print the build sequence of a task file: stations, planned poses, walls.
    Plan {
        /// The task file (TOML).
        tasks: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Predict, for every task, which reflectors and wall faces the lidar will see
    /// at the planned station, and the working condition (exit 1 when a station
    /// has condition 0: nothing to localize on).
    Predict {
        /// The task file (TOML).
        tasks: PathBuf,
        /// Only this task.
        #[arg(long)]
        task: Option<String>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Step through the build sequence: localize at every station, verify the
    /// placement against the drawing, check the walls as built, and write
    /// report.json, report.html and one SVG per station. Without a task file it
    /// runs the shipped seed-site example.
    Run {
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
        /// Also run the paper's all-points scan-to-scan ICP (all-icp is slow).
        #[arg(long)]
        all_methods: bool,
        /// Print report.json to stdout instead of the table.
        #[arg(long)]
        json: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Localize one scan at one task: the pose, its covariance, the reflectors
    /// used and their residuals, and the placement verdict against the plan
    /// (exit 1 when LOST).
    Locate {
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
        method: plansight::pipeline::Method,
        /// The previous task's scan, for the scan-to-scan methods (all-icp,
        /// all-kdt-icp, gb-kdt-icp, malobal).
        #[arg(long, value_name = "CSV")]
        previous: Option<PathBuf>,
        /// Prior pose X,Y,THETA (metres, radians, drawing frame) instead of the
        /// planned pose: e.g. where the robot believes it is.
        #[arg(long, allow_hyphen_values = true)]
        prior: Option<plansight::localize::icp::InitPose>,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// The paper's §5 experiment (Figs. 9–11) by Monte Carlo: N seeded simulated
    /// runs through the sequence with every method (all-icp, all-kdt-icp,
    /// gb-kdt-icp, arti-ref-m, malobal, gb-model, fused); per station and method
    /// the position and heading error against the truth (mean, median, p95), the
    /// runs that gave a pose and the median time. Writes eval.csv, eval.json and
    /// three SVG plots. Without a task file it evaluates the seed-site example.
    Eval {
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
    },
    /// Simulate one scan per task (CSV) from true poses drawn off the plan, plus truth.json.
    Simulate {
        /// The task file (TOML).
        tasks: PathBuf,
        /// Output directory for <task-id>.csv and truth.json.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Seed of the simulator (the same seed as `run` gives the same scans).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// True poses lie up to this far off the plan, mm (default: half the tolerance).
        #[arg(long, value_name = "MM")]
        offset_mm: Option<f64>,
        /// ... and up to this heading error, degrees (default: half the tolerance).
        #[arg(long, value_name = "DEG")]
        heading_deg: Option<f64>,
    },
    /// Before work starts: predict the localization accuracy at every station
    /// (σx, σy, σθ, weakest direction, reflector DOP) against the tolerance, and
    /// the task at which each reflector is lost (exit 1 when a station is
    /// UNLOCALIZABLE).
    Check {
        /// The task file (TOML).
        tasks: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Advise where to add reflectors so that every station becomes OK.
    Advise {
        /// The task file (TOML).
        tasks: PathBuf,
        /// Reflectors to add, at most.
        #[arg(long, default_value_t = 1)]
        add: usize,
        /// Candidate positions: `grid` over the drawing, `fixed` along fixed
        /// structures, or `all`.
        #[arg(long, default_value = "grid")]
        candidates: plansight::check::CandidateSource,
        /// Grid spacing, metres (default: adapted to the site size).
        #[arg(long)]
        spacing: Option<f64>,
        /// Write the advised reflectors into a copy of the drawing.
        #[arg(long)]
        write: Option<PathBuf>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// List what a ROS 2 bag (MCAP) or CARMEN log holds: topics, message counts,
    /// rate, beam layout, range limits, intensity range.
    Scans {
        /// The rosbag2 directory, its `.mcap` file, or a CARMEN log (plain or .gz).
        path: PathBuf,
        /// Only decode this LaserScan topic.
        #[arg(long)]
        topic: Option<String>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Register two point clouds (`x,y` CSV), or a scan against model segments
    /// (`x0,y0,x1,y1` CSV), and time it: the pose maps SOURCE into TARGET's frame.
    Icp {
        /// The source cloud (e.g. the scan, sensor frame).
        source: PathBuf,
        /// The target cloud (the point-to-point methods).
        target: Option<PathBuf>,
        /// Initial guess X,Y,THETA (metres, radians).
        #[arg(long, allow_hyphen_values = true)]
        init: plansight::localize::icp::InitPose,
        /// Model segments for gb-model / point-to-line (two-sided faces).
        #[arg(long)]
        segments: Option<PathBuf>,
        /// gb-model (= point-to-line), all-icp or all-kdt-icp [default: gb-model
        /// with --segments, else all-kdt-icp].
        #[arg(long)]
        method: Option<plansight::localize::icp::CloudMethod>,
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
    },
}

/// What a command wants the process to exit with.
enum Outcome {
    Ok,
    CheckFailed,
}

fn main() -> ExitCode {
    // The dxf crate panics on ambiguous local times in some zones (ixmilia/dxf-rs#93);
    // set before any thread starts.
    // SAFETY: single-threaded at this point.
    unsafe { std::env::set_var("TZ", "UTC") };
    let opts = Opts::parse();
    match run(opts) {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::CheckFailed) => ExitCode::from(1),
        Err(e) => {
            if is_broken_pipe(&e) {
                return ExitCode::SUCCESS;
            }
            eprintln!("plansight: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .map(|io| io.kind())
            .or_else(|| {
                c.downcast_ref::<serde_json::Error>()
                    .and_then(|j| j.io_error_kind())
            })
            == Some(std::io::ErrorKind::BrokenPipe)
    })
}

fn run(opts: Opts) -> Result<Outcome> {
    match opts.command {
        Command::Inspect {
            plan: path,
            units,
            json,
        } => {
            let opts = ImportOptions {
                units_override: units,
                ..ImportOptions::default()
            };
            let report = plan::inspect(&path, &opts)?;
            if json {
                print_json(&report)?;
            } else {
                print_text(&report.render_text())?;
            }
            Ok(Outcome::Ok)
        }
        Command::Plan { tasks, json } => {
            let project = Project::load(&tasks)?;
            let summary = project.summary();
            if json {
                print_json(&summary)?;
            } else {
                print_text(&summary.render_table())?;
            }
            Ok(Outcome::Ok)
        }
        Command::Predict { tasks, task, json } => predict(&tasks, task.as_deref(), json),
        Command::Run {
            tasks,
            scans,
            bag,
            stations,
            topic,
            out,
            seed,
            resume,
            offset_mm,
            heading_deg,
            all_methods,
            json,
            quiet,
        } => {
            let offsets = (offset_mm, heading_deg);
            let args = run::RunArgs {
                tasks,
                scans,
                bag: bag.map(|b| (b, stations, topic)),
                out,
                seed,
                resume,
                offsets,
                all_methods,
                json,
                quiet,
            };
            Ok(if run::run(args)? {
                Outcome::Ok
            } else {
                Outcome::CheckFailed
            })
        }
        Command::Locate {
            tasks,
            task,
            scan,
            method,
            previous,
            prior,
            json,
        } => locate(
            &tasks,
            &task,
            &scan,
            method,
            previous.as_deref(),
            prior,
            json,
        ),
        Command::Eval {
            tasks,
            runs,
            seed,
            out,
            json,
            quiet,
            clutter,
            room,
            offset_mm,
            heading_deg,
        } => {
            eval(
                tasks,
                runs,
                seed,
                out,
                (json, quiet),
                (clutter, room),
                (offset_mm, heading_deg),
            )?;
            Ok(Outcome::Ok)
        }
        Command::Simulate {
            tasks,
            out,
            seed,
            offset_mm,
            heading_deg,
        } => {
            run::simulate(&tasks, &out, seed, (offset_mm, heading_deg))?;
            Ok(Outcome::Ok)
        }
        Command::Check { tasks, json } => {
            let project = Project::load(&tasks)?;
            let report = plansight::check::check_project(&project);
            if json {
                print_json(&report)?;
            } else {
                print_text(&report.render_table())?;
            }
            Ok(if report.any_unlocalizable() {
                Outcome::CheckFailed
            } else {
                Outcome::Ok
            })
        }
        Command::Advise {
            tasks,
            add,
            candidates,
            spacing,
            write,
            json,
        } => {
            let project = Project::load(&tasks)?;
            let params = plansight::check::AdviseParams {
                add,
                candidates,
                spacing_m: spacing,
                ..Default::default()
            };
            let advice = plansight::check::advise(&project, &params)?;
            if let Some(out) = &write {
                plansight::check::write_advice_dxf(&project, &advice, out)?;
            }
            if json {
                print_json(&advice)?;
            } else {
                print_text(&advice.render_text())?;
            }
            Ok(Outcome::Ok)
        }
        Command::Icp {
            source,
            target,
            init,
            segments,
            method,
            repeat,
            max_corr,
            max_iter,
            no_accelerate,
            no_downsample,
            json,
        } => {
            let report = plansight::localize::icp::register_cloud_files(
                &plansight::localize::icp::CloudRegistration {
                    source,
                    target,
                    segments,
                    init: init.0,
                    method,
                    repeat,
                    max_correspondence_m: max_corr,
                    max_iterations: max_iter,
                    accelerate: !no_accelerate,
                    downsample: !no_downsample,
                },
            )?;
            if json {
                print_json(&report)?;
            } else {
                print_text(&report.render_text())?;
            }
            Ok(Outcome::Ok)
        }
        Command::Scans { path, topic, json } => {
            let report = plansight::lidar::bag::describe_scans(&path, topic.as_deref())?;
            if json {
                print_json(&report)?;
            } else {
                print_text(&report.render_text())?;
            }
            Ok(Outcome::Ok)
        }
    }
}

/// The index of task `id`, or an error listing the tasks there are.
fn task_index(project: &Project, tasks: &std::path::Path, id: &str) -> Result<usize> {
    project.task_index(id).with_context(|| {
        let ids: Vec<&str> = project.tasks.iter().map(|t| t.id.as_str()).collect();
        format!(
            "no task `{id}` in {} (tasks: {})",
            tasks.display(),
            ids.join(", ")
        )
    })
}

fn predict(tasks: &std::path::Path, only: Option<&str>, json: bool) -> Result<Outcome> {
    let project = Project::load(tasks)?;
    let indices: Vec<usize> = match only {
        Some(id) => vec![task_index(&project, tasks, id)?],
        None => (0..project.tasks.len()).collect(),
    };
    let predict_task = |k: usize| {
        let task = &project.tasks[k];
        let scene = project.scene_at(k);
        let caster = SceneCaster::new(&scene);
        let p = visibility::predict(&scene, &caster, &task.planned, &project.lidar);
        TaskPrediction::new(&task.id, task.station.as_deref(), &task.planned, &p)
    };
    let unlocalizable = if json {
        let report = PredictionReport {
            tasks: indices.into_iter().map(predict_task).collect(),
        };
        print_json(&report)?;
        report
            .tasks
            .iter()
            .filter(|t| t.condition.number() == 0)
            .count()
    } else {
        // Row by row: the table needs none of the tasks' surfaces afterwards.
        let mut table = PredictionTable::default();
        for k in indices {
            table.push(&predict_task(k));
        }
        print_text(&table.render())?;
        table.unlocalizable()
    };
    if unlocalizable > 0 {
        eprintln!("plansight: {unlocalizable} station(s) in condition 0: nothing to localize on");
        return Ok(Outcome::CheckFailed);
    }
    Ok(Outcome::Ok)
}

fn locate(
    tasks: &std::path::Path,
    task: &str,
    scan: &std::path::Path,
    method: plansight::pipeline::Method,
    previous: Option<&std::path::Path>,
    prior: Option<plansight::localize::icp::InitPose>,
    json: bool,
) -> Result<Outcome> {
    let project = Project::load(tasks)?;
    let k = task_index(&project, tasks, task)?;
    let scan = plansight::lidar::read_scan_csv(scan)?;
    let previous = previous.map(plansight::lidar::read_scan_csv).transpose()?;
    let located = plansight::pipeline::locate(
        &project,
        &plansight::pipeline::LocateRequest {
            task: k,
            scan: &scan,
            previous_scan: previous.as_ref(),
            prior: prior.map(|p| p.0),
            method,
        },
    )?;
    if json {
        print_json(&located)?;
    } else {
        print_text(&located.render_text())?;
    }
    Ok(
        if located.status == plansight::pipeline::LocateStatus::Lost {
            Outcome::CheckFailed
        } else {
            Outcome::Ok
        },
    )
}

/// Largest `--room`, metres: beyond the lidar's range a room adds nothing.
const MAX_ROOM_M: f64 = 100.0;

/// Largest `--clutter`: placement tries each item hundreds of times.
const MAX_CLUTTER: usize = 1000;

/// `plansight eval`: the library's `eval::evaluate` with a progress bar, and its files.
fn eval(
    tasks: Option<PathBuf>,
    runs: usize,
    seed: u64,
    out: Option<PathBuf>,
    (json, quiet): (bool, bool),
    (clutter, room): (usize, Option<f64>),
    (offset_mm, heading_deg): (Option<f64>, Option<f64>),
) -> Result<()> {
    use plansight::eval::{EvalParams, evaluate, render_table, write_eval};
    if runs == 0 {
        anyhow::bail!("--runs must be at least 1");
    }
    if !(offset_mm.is_none_or(|v| v.is_finite() && v >= 0.0)
        && heading_deg.is_none_or(|v| v.is_finite() && v >= 0.0))
    {
        anyhow::bail!("--offset-mm and --heading-deg must be non-negative numbers");
    }
    if room.is_some_and(|m| !(m.is_finite() && (0.0..=MAX_ROOM_M).contains(&m))) {
        anyhow::bail!("--room must be a distance from 0 to {MAX_ROOM_M} m");
    }
    if clutter > MAX_CLUTTER {
        anyhow::bail!(
            "--clutter {clutter}: at most {MAX_CLUTTER} items (a site holds far fewer; \
             each item is tried at hundreds of places)"
        );
    }
    let stem = tasks.as_ref().map_or("seed-site".into(), |t| {
        t.file_stem()
            .map_or("run".into(), |s| s.to_string_lossy().into_owned())
    });
    let out = out.unwrap_or_else(|| PathBuf::from("out").join(stem).join("eval"));
    // A bad task file is reported before anything is written.
    let mkdir = |d: &PathBuf| {
        std::fs::create_dir_all(d)
            .with_context(|| format!("creating output directory {}", d.display()))
    };
    let project = match tasks {
        Some(t) => Project::load(&t)?,
        None => {
            mkdir(&out)?;
            Project::load(run::materialize_example(&out)?)?
        }
    };
    mkdir(&out)?;
    let total = (runs * project.tasks.len()) as u64;
    let bar = indicatif::ProgressBar::new(total);
    if quiet || json || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} stations ({elapsed}) {msg}")
            .unwrap_or(indicatif::ProgressStyle::default_bar()),
    );
    let n = project.tasks.len().max(1);
    let defaults = EvalParams::new(&project, runs, seed);
    let params = EvalParams {
        clutter,
        room_m: room,
        max_offset_m: offset_mm.map_or(defaults.max_offset_m, |mm| mm / 1000.0),
        max_heading_rad: heading_deg.map_or(defaults.max_heading_rad, f64::to_radians),
        ..defaults
    };
    let report = evaluate(&project, &params, |done| {
        bar.set_position(done as u64);
        bar.set_message(format!("run {}/{runs}", (done - 1) / n + 1));
    })?;
    bar.finish_and_clear();
    let files = write_eval(&out, &report)?;
    if json {
        print_json(&report)?;
    } else {
        print_text(&render_table(&report))?;
        let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
        println!("wrote {}", names.join(", "));
    }
    Ok(())
}

fn print_json(v: &impl serde::Serialize) -> Result<()> {
    let mut out = std::io::stdout().lock();
    serde_json::to_writer_pretty(&mut out, v).context("writing JSON to stdout")?;
    writeln!(out)?;
    Ok(())
}

fn print_text(s: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(s.as_bytes())?;
    out.flush()?;
    Ok(())
}
