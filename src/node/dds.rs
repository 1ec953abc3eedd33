//! The node on the wire: a ROS 2 participant (`ros2-client` on RustDDS) whose
//! reader loop hands messages to a worker thread that owns the
//! [`NodeCore`] and the publishers.
//!
//! Two threads so that a slow scan never stalls discovery or service
//! traffic: the reader loop only forwards. A scan that arrives while the
//! worker is busy is dropped and counted (one may wait behind a service call:
//! the queue never grows beyond that).

use super::core::{Answer, BadInput, Counters, NodeCore, NodeError};
use super::live::LiveView;
use super::msg::{
    DiagnosticArray, LaserScan, Odometry, PoseWithCovarianceStamped, StringMsg, TfMessage,
    TriggerRequest, TriggerResponse,
};
use crate::sequence::Project;
use futures::stream::{FuturesUnordered, StreamExt};
use futures::{FutureExt, pin_mut};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, ServiceMapping, ServiceTypeName,
    qos::{Durability, History, WhenFull},
};
use std::future::Future;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The node's name: its private topics are `<namespace>/plansight/…`.
pub const NODE_NAME: &str = "plansight";

/// How often `/diagnostics` is published (diagnostic_updater's 1 Hz), and at
/// once when the status changes.
const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);

/// How the node is wired.
#[derive(Clone, Debug)]
pub struct NodeConfig {
    /// The `sensor_msgs/msg/LaserScan` topic (relative names are in the namespace).
    pub scan_topic: String,
    /// The `nav_msgs/msg/Odometry` topic.
    pub odom_topic: String,
    /// The DDS domain (`ROS_DOMAIN_ID`).
    pub domain: u16,
    /// The node's namespace (`/` for none).
    pub namespace: String,
    /// The run log.
    pub log_path: PathBuf,
    /// Continue after the last task the log says is built.
    pub resume: bool,
    /// `map → odom` is stamped this long after its scan, s.
    pub tf_tolerance_s: f64,
    /// The Foxglove live view's address and port (0: a free one); none: no
    /// server.
    pub foxglove: Option<(IpAddr, u16)>,
}

/// What the node did, when it stops.
#[derive(Clone, Debug)]
pub struct NodeSummary {
    /// The counters.
    pub counters: Counters,
    /// Scans dropped while the worker was busy.
    pub dropped: u64,
    /// Median, p99 and maximum latency (scan received → pose sent), ms.
    pub latency: Option<(f64, f64, f64)>,
    /// The current task's index at the end.
    pub step: usize,
}

/// The names the node uses, resolved: for the banner and for clients.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeNames {
    /// The node's namespace, e.g. `/` or `/robot1`.
    pub namespace: String,
    /// The namespace of the private names, e.g. `/plansight`.
    pub private: String,
    /// Where the Foxglove live view listens (`--foxglove`).
    pub foxglove: Option<SocketAddr>,
}

impl NodeNames {
    /// The names for `namespace` (`/` or `/robot1`).
    pub fn new(namespace: &str) -> NodeNames {
        let ns = namespace.trim_end_matches('/');
        NodeNames {
            namespace: namespace.to_owned(),
            private: format!("{ns}/{NODE_NAME}"),
            foxglove: None,
        }
    }

    /// A private name, e.g. `pose` → `/plansight/pose`.
    pub fn private(&self, base: &str) -> String {
        format!("{}/{base}", self.private)
    }
}

/// `name` resolved in `namespace`: absolute names stay, relative ones go
/// under the namespace (ROS 2's rule; done here because ros2-client joins a
/// relative name to the root namespace as `rt//name`).
pub fn resolve(namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        name.to_owned()
    } else {
        format!("{}/{name}", namespace.trim_end_matches('/'))
    }
}

/// Sensor-data QoS (rclcpp's `SensorDataQoS`): best effort, keep last 5.
fn sensor_qos(depth: usize) -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

/// Reliable, volatile, keep last `depth` (rclcpp's default).
fn reliable_qos(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

/// The service QoS (rmw's services default).
pub fn service_qos() -> QosProfile {
    reliable_qos(10)
}

/// The service type of `~/verify` and `~/built`.
pub fn trigger_type() -> ServiceTypeName {
    ServiceTypeName::new("std_srvs", "Trigger")
}

/// The request/reply mapping of the services: Fast DDS's (ROS 2's default
/// middleware), which RustDDS calls Enhanced.
pub const SERVICE_MAPPING: ServiceMapping = ServiceMapping::Enhanced;

fn dds<E: std::fmt::Debug>(what: &str) -> impl Fn(E) -> NodeError + '_ {
    move |e| NodeError::Dds(format!("{what}: {e:?}"))
}

/// Seconds since the epoch on this machine's clock.
pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The drop policy: one scan in the worker at a time; a scan offered while
/// one is in is dropped and counted.
#[derive(Debug, Default)]
struct ScanGate {
    busy: AtomicBool,
    dropped: AtomicU64,
}

impl ScanGate {
    /// Whether the scan may go to the worker (else it is counted as dropped).
    fn offer(&self) -> bool {
        let free = (self.busy)
            .compare_exchange(false, true, Ordering::AcqRel, Ordering::Acquire)
            .is_ok();
        if !free {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        free
    }

    /// The worker is done with its scan.
    fn done(&self) {
        self.busy.store(false, Ordering::Release);
    }

    fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

enum Cmd {
    Scan(Box<LaserScan>, Instant),
    Odom(Box<Odometry>),
    InitialPose(Box<PoseWithCovarianceStamped>),
    Bad(BadInput),
    Verify(futures::channel::oneshot::Sender<Answer>),
    Built(futures::channel::oneshot::Sender<Answer>),
}

struct Publishers {
    pose: Publisher<PoseWithCovarianceStamped>,
    tf: Publisher<TfMessage>,
    diagnostics: Publisher<DiagnosticArray>,
    verdict: Publisher<StringMsg>,
}

fn topic_name(full: &str) -> Result<Name, NodeError> {
    Name::parse(full).map_err(|e| NodeError::Dds(format!("topic name {full:?}: {e:?}")))
}

/// Runs the node until `stop` resolves (Ctrl-C, SIGTERM); `ready` is called
/// once every topic and service is up.
pub fn run_node(
    project: &Project,
    cfg: &NodeConfig,
    ready: impl FnOnce(&NodeNames),
    stop: impl Future<Output = ()>,
) -> Result<NodeSummary, NodeError> {
    // First: a port in use stops the node before it logs or joins DDS.
    let live = match cfg.foxglove {
        Some((ip, port)) => Some(LiveView::start(ip, port)?),
        None => None,
    };
    let core = NodeCore::new(project, &cfg.log_path, cfg.resume, &cfg.scan_topic)?
        .with_tf_tolerance(cfg.tf_tolerance_s);
    let ns = if cfg.namespace.starts_with('/') {
        cfg.namespace.clone()
    } else {
        format!("/{}", cfg.namespace)
    };
    let mut names = NodeNames::new(&ns);
    names.foxglove = live.as_ref().map(LiveView::addr);
    let ctx = Context::with_options(ContextOptions::new().domain_id(cfg.domain))
        .map_err(dds("participant"))?;
    let mut node = ctx
        .new_node(
            NodeName::new(&ns, NODE_NAME).map_err(dds("node name"))?,
            NodeOptions::new()
                .enable_rosout(false)
                .start_parameter_services(false),
        )
        .map_err(dds("node"))?;

    let scan_sub = {
        let t = node
            .create_topic(
                &topic_name(&resolve(&ns, &cfg.scan_topic))?,
                MessageTypeName::new("sensor_msgs", "LaserScan"),
                &sensor_qos(5),
            )
            .map_err(dds("scan topic"))?;
        node.create_subscription::<LaserScan>(&t, None)
            .map_err(dds("scan subscription"))?
    };
    let odom_sub = {
        let t = node
            .create_topic(
                &topic_name(&resolve(&ns, &cfg.odom_topic))?,
                MessageTypeName::new("nav_msgs", "Odometry"),
                &sensor_qos(50),
            )
            .map_err(dds("odometry topic"))?;
        node.create_subscription::<Odometry>(&t, None)
            .map_err(dds("odometry subscription"))?
    };
    // RViz's "2D Pose Estimate" and nav2's initial pose: reliable, as they send it.
    let initial_sub = {
        let t = node
            .create_topic(
                &topic_name(&resolve(&ns, "initialpose"))?,
                MessageTypeName::new("geometry_msgs", "PoseWithCovarianceStamped"),
                &reliable_qos(1),
            )
            .map_err(dds("initialpose topic"))?;
        node.create_subscription::<PoseWithCovarianceStamped>(&t, None)
            .map_err(dds("initialpose subscription"))?
    };
    let pubs = publishers(&mut node, &names)?;
    let server = |node: &mut Node, base: &str| {
        node.create_server::<TriggerRequest, TriggerResponse>(
            SERVICE_MAPPING,
            &topic_name(&names.private(base))?,
            &trigger_type(),
            service_qos(),
            service_qos(),
        )
        .map_err(dds("service"))
    };
    let verify = server(&mut node, "verify")?;
    let built = server(&mut node, "built")?;
    let spinner = node.spinner().map_err(dds("spinner"))?;

    let gate = ScanGate::default();
    let (tx, rx) = mpsc::channel::<Cmd>();
    std::thread::scope(|s| {
        let worker = s.spawn(|| work(core, pubs, live, rx, &gate));
        let ex = smol::LocalExecutor::new();
        ex.spawn(spinner.spin()).detach();
        ready(&names);
        let io = async {
            let scans = scan_sub.async_stream();
            let odoms = odom_sub.async_stream();
            let initials = initial_sub.async_stream();
            pin_mut!(scans, odoms, initials);
            let mut verifies = verify.receive_request_stream();
            let mut builts = built.receive_request_stream();
            let mut pending = FuturesUnordered::new();
            let stop = stop.fuse();
            pin_mut!(stop);
            loop {
                // A send fails only when the worker has gone (it panicked):
                // then stop too.
                let sent = futures::select! {
                    r = scans.select_next_some() => match r {
                        Ok((m, _)) => {
                            let received = Instant::now();
                            // Refused by the gate: dropped (and counted) here.
                            !gate.offer() || tx.send(Cmd::Scan(Box::new(m), received)).is_ok()
                        }
                        Err(e) => tx.send(Cmd::Bad(BadInput::Undecodable(format!("{e:?}")))).is_ok(),
                    },
                    r = odoms.select_next_some() => match r {
                        Ok((m, _)) => tx.send(Cmd::Odom(Box::new(m))).is_ok(),
                        Err(e) => tx.send(Cmd::Bad(BadInput::Undecodable(format!("{e:?}")))).is_ok(),
                    },
                    r = initials.select_next_some() => match r {
                        Ok((m, _)) => tx.send(Cmd::InitialPose(Box::new(m))).is_ok(),
                        Err(e) => tx.send(Cmd::Bad(BadInput::Undecodable(format!("{e:?}")))).is_ok(),
                    },
                    r = verifies.select_next_some() => match r {
                        Ok((id, _)) => {
                            let (atx, arx) = futures::channel::oneshot::channel();
                            pending.push(answer(true, id, arx));
                            tx.send(Cmd::Verify(atx)).is_ok()
                        }
                        Err(_) => true,
                    },
                    r = builts.select_next_some() => match r {
                        Ok((id, _)) => {
                            let (atx, arx) = futures::channel::oneshot::channel();
                            pending.push(answer(false, id, arx));
                            tx.send(Cmd::Built(atx)).is_ok()
                        }
                        Err(_) => true,
                    },
                    (is_verify, id, a) = pending.select_next_some() => {
                        let server = if is_verify { &verify } else { &built };
                        let response = TriggerResponse { success: a.success, message: a.message };
                        // The client may be gone; nothing to do then.
                        let _ = server.async_send_response(id, response).await;
                        true
                    },
                    () = stop => false,
                };
                if !sent {
                    break;
                }
            }
            drop(tx);
        };
        smol::block_on(ex.run(io));
        worker
            .join()
            .map_err(|_| NodeError::Dds("the worker thread panicked".into()))
    })
}

/// A service call's answer once the worker gives it.
async fn answer(
    is_verify: bool,
    id: ros2_client::service::RmwRequestId,
    rx: futures::channel::oneshot::Receiver<Answer>,
) -> (bool, ros2_client::service::RmwRequestId, Answer) {
    let a = rx.await.unwrap_or(Answer {
        success: false,
        message: "the node is stopping".into(),
        verdict_json: None,
    });
    (is_verify, id, a)
}

fn publishers(node: &mut Node, names: &NodeNames) -> Result<Publishers, NodeError> {
    fn make<M: serde::Serialize>(
        node: &mut Node,
        name: &str,
        ty: (&str, &str),
        qos: QosProfile,
    ) -> Result<Publisher<M>, NodeError> {
        let t = node
            .create_topic(&topic_name(name)?, MessageTypeName::new(ty.0, ty.1), &qos)
            .map_err(dds("topic"))?;
        node.create_publisher(&t, None).map_err(dds("publisher"))
    }
    Ok(Publishers {
        pose: make(
            node,
            &names.private("pose"),
            ("geometry_msgs", "PoseWithCovarianceStamped"),
            reliable_qos(10),
        )?,
        // tf2's broadcaster QoS: reliable, keep last 100.
        tf: make(node, "/tf", ("tf2_msgs", "TFMessage"), reliable_qos(100))?,
        diagnostics: make(
            node,
            "/diagnostics",
            ("diagnostic_msgs", "DiagnosticArray"),
            reliable_qos(10),
        )?,
        // Latched: a client that starts later still gets the last verdict.
        verdict: make(
            node,
            &names.private("verdict"),
            ("std_msgs", "String"),
            reliable_qos(1).durability(Durability::TransientLocal),
        )?,
    })
}

/// The worker: every message through the core, every output published.
fn work(
    mut core: NodeCore,
    pubs: Publishers,
    mut live: Option<LiveView>,
    rx: mpsc::Receiver<Cmd>,
    gate: &ScanGate,
) -> NodeSummary {
    let mut next_diagnostics = Instant::now();
    let mut level = None;
    let mut publish_failed = false;
    let mut failed = |what: &str, e: String| {
        if !publish_failed {
            eprintln!("plansight node: publishing {what} failed: {e}");
            publish_failed = true;
        }
    };
    loop {
        let wait = next_diagnostics.saturating_duration_since(Instant::now());
        let mut status_changed = false;
        match rx.recv_timeout(wait) {
            Ok(Cmd::Scan(m, received)) => {
                let mut tracked = None;
                if let Ok(out) = core.scan(&m, unix_now()) {
                    if let Some(p) = out.pose
                        && let Err(e) = pubs.pose.publish(p)
                    {
                        failed("the pose", format!("{e:?}"));
                    }
                    if let Some(t) = out.tf
                        && let Err(e) = pubs.tf.publish(t)
                    {
                        failed("tf", format!("{e:?}"));
                    }
                    core.record_latency(received.elapsed().as_secs_f64() * 1000.0);
                    let now = Some(out.point.status);
                    status_changed = level != now;
                    level = now;
                    tracked = Some(out.point);
                }
                gate.done();
                // The live view once the pose is out and the gate open: a
                // scan that comes meanwhile waits, and its latency says so.
                if let (Some(l), Some(p)) = (live.as_mut(), &tracked) {
                    l.scan(&core, p, m.header.stamp);
                }
            }
            Ok(Cmd::Odom(m)) => core.odometry(&m, unix_now()),
            Ok(Cmd::Bad(b)) => core.count_bad(&b),
            Ok(Cmd::InitialPose(m)) => {
                if let Err(b) = core.initial_pose(&m) {
                    core.count_bad(&b);
                }
                status_changed = true;
            }
            Ok(Cmd::Verify(reply)) => {
                let a = core.verify();
                if let Some(j) = &a.verdict_json
                    && let Err(e) = pubs.verdict.publish(StringMsg { data: j.clone() })
                {
                    failed("the verdict", format!("{e:?}"));
                }
                let verified = a.verdict_json.is_some();
                let _ = reply.send(a);
                if verified && let Some(l) = live.as_mut() {
                    l.verified(&core);
                }
            }
            Ok(Cmd::Built(reply)) => {
                let _ = reply.send(core.built());
                status_changed = true;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if let Some(l) = live.as_mut() {
            l.refresh(&core);
        }
        if status_changed || Instant::now() >= next_diagnostics {
            let d = core.diagnostics(unix_now(), gate.dropped());
            if let Err(e) = pubs.diagnostics.publish(d) {
                failed("diagnostics", format!("{e:?}"));
            }
            next_diagnostics = Instant::now() + DIAGNOSTICS_PERIOD;
        }
    }
    NodeSummary {
        counters: core.counters.clone(),
        dropped: gate.dropped(),
        latency: core.latency(),
        step: core.step(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scan_offered_while_one_is_in_the_worker_is_dropped_and_counted() {
        let g = ScanGate::default();
        assert!(g.offer());
        assert!(!g.offer());
        assert!(!g.offer());
        assert_eq!(g.dropped(), 2);
        g.done();
        assert!(g.offer());
        assert_eq!(g.dropped(), 2);
    }

    #[test]
    fn relative_topics_resolve_in_the_namespace() {
        assert_eq!(resolve("/", "scan"), "/scan");
        assert_eq!(resolve("/robot1", "scan"), "/robot1/scan");
        assert_eq!(resolve("/robot1", "/scan"), "/scan");
    }

    #[test]
    fn private_names_sit_under_the_node_in_its_namespace() {
        assert_eq!(NodeNames::new("/").private("pose"), "/plansight/pose");
        assert_eq!(
            NodeNames::new("/robot1/").private("verify"),
            "/robot1/plansight/verify"
        );
    }
}
