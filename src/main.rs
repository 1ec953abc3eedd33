//! The `plansight` command line: parses arguments and dispatches to one
//! command of `cli/` each. Exit codes: 0 success, 1 a check failed
//! (verification, unlocalizable station), 2 an error (bad input, I/O).

mod cli;

use clap::{Parser, Subcommand};
use cli::Outcome;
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
    Inspect(cli::inspect::Args),
    /// Print the build sequence of a task file: stations, planned poses, walls.
    Plan(cli::plan::Args),
    /// Predict, for every task, which reflectors and wall faces the lidar will see
    /// at the planned station, and the working condition (exit 1 when a station
    /// has condition 0: nothing to localize on).
    Predict(cli::predict::Args),
    /// Step through the build sequence: localize at every station, verify the
    /// placement against the drawing, check the walls as built, and write
    /// report.json, report.html and one SVG per station. Without a task file it
    /// runs the shipped seed-site example.
    Run(cli::run::Args),
    /// Localize one scan at one task: the pose, its covariance, the reflectors
    /// used and their residuals, and the placement verdict against the plan
    /// (exit 1 when LOST).
    Locate(cli::locate::Args),
    /// The paper's §5 experiment (Figs. 9–11) by Monte Carlo: N seeded simulated
    /// runs through the sequence with every method (all-icp, all-kdt-icp,
    /// gb-kdt-icp, arti-ref-m, malobal, gb-model, fused); per station and method
    /// the position and heading error against the truth (mean, median, p95), the
    /// runs that gave a pose and the median time. Writes eval.csv, eval.json and
    /// three SVG plots. Without a task file it evaluates the seed-site example.
    Eval(cli::eval::Args),
    /// Simulate one scan per task (CSV) from true poses drawn off the plan, plus truth.json;
    /// with --drive, a rosbag2 of the robot driving station to station with wheel odometry.
    Simulate(cli::simulate::Args),
    /// Before work starts: predict the localization accuracy at every station
    /// (σx, σy, σθ, weakest direction, reflector DOP) against the tolerance, and
    /// the task at which each reflector is lost (exit 1 when a station is
    /// UNLOCALIZABLE).
    Check(cli::check::Args),
    /// Measure where the reflectors really stand from one scan per station
    /// (one adjustment of every pose and reflector, anchored on the surveyed
    /// reflectors and the walls), and write it as a survey: reflectors.csv,
    /// a drawing copy with layer REFLECTORS-MAPPED and a table.
    MapReflectors(cli::map_reflectors::Args),
    /// Advise where to add reflectors so that every station becomes OK.
    Advise(cli::advise::Args),
    /// List what a ROS 2 bag (MCAP) or CARMEN log holds: topics, message counts,
    /// rate, beam layout, range limits, intensity range.
    Scans(cli::scans::Args),
    /// Track a driving robot: a pose at every scan of a ROS 2 bag, with its
    /// odometry, against the walls standing then (exit 1 when a scan is LOST).
    Track(cli::track::Args),
    /// Run as a ROS 2 node on the robot: LaserScan (and Odometry) in, the pose,
    /// map → odom and diagnostics out, services ~/verify and ~/built.
    Node(cli::node::Args),
    /// Register two point clouds (`x,y` CSV), or a scan against model segments
    /// (`x0,y0,x1,y1` CSV), and time it: the pose maps SOURCE into TARGET's frame.
    Icp(cli::icp::Args),
}

fn main() -> ExitCode {
    // The dxf crate panics on ambiguous local times in some zones (ixmilia/dxf-rs#93);
    // set before any thread starts.
    // SAFETY: single-threaded at this point.
    unsafe { std::env::set_var("TZ", "UTC") };
    let result = match Opts::parse().command {
        Command::Inspect(a) => cli::inspect::run(a),
        Command::Plan(a) => cli::plan::run(a),
        Command::Predict(a) => cli::predict::run(a),
        Command::Run(a) => cli::run::run(a),
        Command::Locate(a) => cli::locate::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Simulate(a) => cli::simulate::run(a),
        Command::Check(a) => cli::check::run(a),
        Command::Advise(a) => cli::advise::run(a),
        Command::MapReflectors(a) => cli::map_reflectors::run(a),
        Command::Scans(a) => cli::scans::run(a),
        Command::Track(a) => cli::track::run(a),
        Command::Node(a) => cli::node::run(a),
        Command::Icp(a) => cli::icp::run(a),
    };
    match result {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::CheckFailed) => ExitCode::from(1),
        Err(e) if cli::is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("plansight: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
