//! `plansight node`: the ROS 2 node (`plansight::node`) until Ctrl-C or SIGTERM.

use super::{Outcome, say, stem};
use anyhow::{Context, Result, anyhow, bail};
use plansight::node::{NodeConfig, resolve, run_node};
use plansight::sequence::Project;
use std::net::IpAddr;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// The sensor_msgs/msg/LaserScan topic.
    #[arg(long, value_name = "TOPIC", default_value = "/scan")]
    scan_topic: String,
    /// The nav_msgs/msg/Odometry topic (none published: constant velocity).
    #[arg(long, value_name = "TOPIC", default_value = "/odom")]
    odom_topic: String,
    /// The DDS domain (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long, value_name = "N")]
    domain: Option<u16>,
    /// The node's namespace: its topics are NS/plansight/pose, ...
    #[arg(long, value_name = "NS", default_value = "/")]
    namespace: String,
    /// Output directory for run.jsonl (default out/<task-file-stem>/node/).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Start at the task after the last one run.jsonl says is built.
    #[arg(long)]
    resume: bool,
    /// Stamp map → odom this long after its scan, seconds (AMCL's
    /// transform_tolerance: tf lookups of "now" between scans succeed).
    #[arg(long, value_name = "S", default_value_t = plansight::node::TF_TOLERANCE_S)]
    tf_tolerance: f64,
    /// Serve the live view to Foxglove on this WebSocket port (0: a free
    /// one; the ready line says which): ws://127.0.0.1:PORT.
    #[arg(long, value_name = "PORT")]
    foxglove: Option<u16>,
    /// The address the Foxglove server listens on (0.0.0.0: every interface).
    #[arg(
        long,
        value_name = "ADDR",
        default_value = "127.0.0.1",
        requires = "foxglove"
    )]
    foxglove_bind: String,
}

/// ROS 2's convention: the domain comes from `ROS_DOMAIN_ID`.
fn domain(a: &Args) -> Result<u16> {
    if let Some(d) = a.domain {
        return Ok(d);
    }
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(v) if !v.trim().is_empty() => v
            .trim()
            .parse()
            .with_context(|| format!("ROS_DOMAIN_ID={v:?} is not a domain number")),
        _ => Ok(0),
    }
}

/// Runs the node; exits 0 when stopped by a signal.
pub fn run(a: Args) -> Result<Outcome> {
    let domain = domain(&a)?;
    // DDS maps a domain to UDP ports 7400 + 250·d: beyond 232 they overflow.
    if domain > 232 {
        bail!("--domain {domain}: DDS domains go from 0 to 232");
    }
    if !(a.tf_tolerance.is_finite() && (0.0..=10.0).contains(&a.tf_tolerance)) {
        bail!("--tf-tolerance {}: give 0 to 10 seconds", a.tf_tolerance);
    }
    let foxglove = match a.foxglove {
        Some(port) => {
            let ip: IpAddr = a.foxglove_bind.trim().parse().map_err(|_| {
                anyhow!(
                    "--foxglove-bind {:?}: not an IP address (e.g. 127.0.0.1, 0.0.0.0, ::1)",
                    a.foxglove_bind
                )
            })?;
            Some((ip, port))
        }
        None => None,
    };
    let project = Project::load(&a.tasks)?;
    super::warn_survey(&project);
    let out =
        (a.out.clone()).unwrap_or_else(|| PathBuf::from("out").join(stem(&a.tasks)).join("node"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let cfg = NodeConfig {
        scan_topic: a.scan_topic.clone(),
        odom_topic: a.odom_topic.clone(),
        domain,
        namespace: a.namespace.clone(),
        log_path: out.join("run.jsonl"),
        resume: a.resume,
        tf_tolerance_s: a.tf_tolerance,
        foxglove,
    };
    let (stop_tx, stop_rx) = smol::channel::bounded::<()>(1);
    ctrlc::set_handler(move || {
        let _ = stop_tx.try_send(());
    })
    .context("installing the Ctrl-C / SIGTERM handler")?;
    let mut banner = Ok(());
    let summary = run_node(
        &project,
        &cfg,
        |names| {
            let foxglove = names
                .foxglove
                .map_or(String::new(), |a| format!("; foxglove ws://{a}"));
            banner = say!(
                "plansight node ready (domain {domain}): {} {} -> {} /tf /diagnostics {}; services {} {}; log {}{foxglove}",
                resolve(&names.namespace, &cfg.scan_topic),
                resolve(&names.namespace, &cfg.odom_topic),
                names.private("pose"),
                names.private("verdict"),
                names.private("verify"),
                names.private("built"),
                cfg.log_path.display()
            );
        },
        async move {
            let _ = stop_rx.recv().await;
        },
    )?;
    banner?;
    let c = &summary.counters;
    let latency = summary.latency.map_or("none".into(), |(m, p, x)| {
        format!("median {m:.2} ms, p99 {p:.2} ms, max {x:.2} ms")
    });
    say!(
        "plansight node stopped: {} scans, {} tracked, {} dropped, {} bad, {} verdicts; latency {latency}; current task {}",
        c.scans,
        c.tracked,
        summary.dropped,
        c.bad_total(),
        c.verdicts,
        project
            .tasks
            .get(summary.step)
            .map_or("none (all built)", |t| t.id.as_str())
    )?;
    Ok(Outcome::Ok)
}
