//! `plansight node` on the wire, against another DDS: the Cyclone DDS peer
//! (tests/ros2_peer.py) replays the demo floor's simulated drive as ROS 2
//! drivers would, and a `ros2-client` client in this test calls the services.
//!
//! Every DDS participant runs in a private network namespace: each test below
//! re-runs this binary under `unshare -n` (loopback up, multicast on, a
//! 224.0.0.0/4 route on `lo`) for its `inner_*` half, so no packet leaves the
//! namespace; where the namespace cannot be made the test skips and says why
//! (a failure under PLANSIGHT_STRICT=1, as in CI).

use plansight::node::msg::{StringMsg, TriggerRequest, TriggerResponse};
use plansight::node::{SERVICE_MAPPING, service_qos, trigger_type};
use plansight::sequence::Project;
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions};
use serde_json::Value;
use std::collections::HashSet;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

#[path = "common/mod.rs"]
mod common;

/// Set in the namespace for the inner half.
const INNER: &str = "PLANSIGHT_NODE_TEST_NETNS";
/// The DDS domain the tests use (no other participant is in the namespace).
const DOMAIN: &str = "42";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The node tests stream scans in real time: two at once on a 2-core machine
/// starve each other's node (scans dropped behind a 0.2–1.1 s stall), so
/// they take turns.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs the `inner` test of this binary inside a private network namespace,
/// one node test at a time.
fn in_namespace(inner: &str) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let py = Command::new("python3")
        .args(["-c", "import cyclonedds, rosbags"])
        .output();
    if !py.is_ok_and(|o| o.status.success()) {
        return common::skip(
            "python3 with cyclonedds and rosbags is absent (pip install cyclonedds==11.0.1 rosbags==0.11.9; .ci/run does)",
        );
    }
    let probe = Command::new("unshare")
        .args(["-n", "sh", "-c", "ip link set lo up"])
        .output();
    match probe {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            return common::skip(&format!(
                "cannot make a private network namespace (unshare -n … ip link set lo up: {})",
                String::from_utf8_lossy(&o.stderr).trim()
            ));
        }
        Err(e) => return common::skip(&format!("cannot run unshare: {e}")),
    }
    let script = "ip link set lo up && ip link set lo multicast on && \
                  ip route add 224.0.0.0/4 dev lo && \
                  exec \"$0\" --exact \"$1\" --ignored --nocapture --test-threads=1";
    let exe = std::env::current_exe().unwrap();
    let status = Command::new("unshare")
        .args(["-n", "sh", "-c", script, s(&exe), inner])
        .env(INNER, "1")
        .env("ROS_DOMAIN_ID", DOMAIN)
        .status()
        .unwrap();
    assert!(status.success(), "{inner} failed in its namespace");
}

/// Panics unless this process is in the namespace [`in_namespace`] made:
/// only `lo`, so no DDS packet can leave the machine.
fn assert_private_namespace() {
    assert!(
        std::env::var_os(INNER).is_some(),
        "run by its outer test only: it starts DDS participants"
    );
    // /proc/self/net is this process's namespace (/sys/class/net is the
    // one sysfs was mounted in).
    let dev = std::fs::read_to_string("/proc/self/net/dev").unwrap();
    let ifaces: Vec<&str> = (dev.lines().skip(2))
        .filter_map(|l| l.split(':').next())
        .map(str::trim)
        .collect();
    assert_eq!(ifaces, ["lo"], "not a private network namespace");
}

fn plansight(args: &[&str]) -> String {
    plansight_exits(args, &[0])
}

/// Runs plansight, which must exit with one of `codes`; its stdout.
fn plansight_exits(args: &[&str], codes: &[i32]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(args)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.code().is_some_and(|c| codes.contains(&c)),
        "plansight {args:?}: {text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// The demo floor driven at 15 Hz into `dir` (bag `dir/drive`, `stations.csv`).
fn drive(dir: &Path) -> PathBuf {
    let tasks = root().join("tasks/demo-floor.toml");
    plansight(&[
        "simulate",
        s(&tasks),
        "--drive",
        "--rate-hz",
        "15",
        "--out",
        s(dir),
    ]);
    tasks
}

/// A running `plansight node`, stopped (SIGKILL) when dropped.
struct NodeProcess {
    child: Child,
    lines: std::sync::mpsc::Receiver<String>,
    /// The ready line.
    ready: String,
}

impl NodeProcess {
    fn start(tasks: &Path, out: &Path, extra: &[&str]) -> NodeProcess {
        let mut child = Command::new(env!("CARGO_BIN_EXE_plansight"))
            .args(["node", s(tasks), "--out", s(out)])
            .args(extra)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(stdout).lines().map_while(Result::ok) {
                eprintln!("node: {l}");
                let _ = tx.send(l);
            }
        });
        let ready = lines.recv_timeout(Duration::from_secs(30)).unwrap();
        assert!(ready.contains("ready"), "{ready}");
        NodeProcess {
            child,
            lines,
            ready,
        }
    }

    /// SIGTERM, then the exit status and the last line.
    fn terminate(mut self) -> (std::process::ExitStatus, String) {
        let pid = self.child.id().to_string();
        Command::new("kill").args(["-TERM", &pid]).status().unwrap();
        let status = self.child.wait().unwrap();
        let last = self.lines.iter().last().unwrap_or_default();
        (status, last)
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The Cyclone DDS peer replaying `[start, start + duration)` s of the bag.
struct Peer {
    child: Child,
    lines: std::sync::mpsc::Receiver<String>,
    out: PathBuf,
}

impl Peer {
    fn start(bag: &Path, start: f64, duration: f64, bad: bool, out: &Path) -> Peer {
        let mut cmd = Command::new("python3");
        cmd.arg(root().join("tests/ros2_peer.py")).args([
            s(bag),
            "--start",
            &start.to_string(),
            "--duration",
            &duration.to_string(),
            "--out",
            s(out),
        ]);
        if bad {
            cmd.arg("--bad");
        }
        let mut child = cmd.stdout(Stdio::piped()).spawn().unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(stdout).lines().map_while(Result::ok) {
                eprintln!("peer: {l}");
                let _ = tx.send(l);
            }
        });
        Peer {
            child,
            lines,
            out: out.to_path_buf(),
        }
    }

    /// Waits until the replay starts (the bag read, the node matched).
    fn replaying(&self) {
        let l = self.lines.recv_timeout(Duration::from_secs(120)).unwrap();
        assert!(l.contains("replaying"), "{l}");
    }

    /// What came back, once the replay is over.
    fn finish(mut self) -> Value {
        let status = self.child.wait().unwrap();
        assert!(status.success(), "ros2_peer.py: {status}");
        serde_json::from_str(&std::fs::read_to_string(&self.out).unwrap()).unwrap()
    }
}

/// Replays `[start, start + duration)` s of the bag with the Cyclone DDS
/// peer; what came back.
fn peer(bag: &Path, start: f64, duration: f64, bad: bool, out: &Path) -> Value {
    Peer::start(bag, start, duration, bad, out).finish()
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn the_pose_stream_over_cyclone_dds_is_tracks_and_bad_input_is_counted() {
    in_namespace("inner_interop");
}

#[test]
#[ignore = "run inside a private network namespace by the_pose_stream_over_cyclone_dds_is_tracks_and_bad_input_is_counted"]
fn inner_interop() {
    assert_private_namespace();
    let dir = tempfile::tempdir().unwrap();
    let tasks = drive(dir.path());
    let bag = dir.path().join("drive");
    let project = Project::load(&tasks).unwrap();
    let track = dir.path().join("track");
    let out = dir.path().join("node");
    let node = NodeProcess::start(&tasks, &out, &[]);
    let client = ServiceClient::new();
    // The first 40 s: the stop at S1 and the drive to S2; S1's walls built
    // 6 s in, while the robot drives off.
    let peer = Peer::start(&bag, 0.0, 40.0, true, &dir.path().join("peer.json"));
    peer.replaying();
    std::thread::sleep(Duration::from_secs(6));
    assert!(client.call(false).success);
    let got = peer.finish();
    let (status, last) = node.terminate();
    assert!(status.success(), "{status}");
    assert!(last.contains("stopped"), "{last}");

    // `track` with the scene switched where the node switched it: after the
    // scan the log names (a later one sees the new walls).
    let log = plansight::node::read_node_log(&out.join("run.jsonl")).unwrap();
    let mut after: Vec<f64> = (log.events.iter())
        .filter_map(|e| match e {
            plansight::node::NodeEvent::Built { after_scan, .. } => *after_scan,
            _ => None,
        })
        .collect();
    assert_eq!(after.len(), 1);
    after.resize(project.tasks.len(), 9_999_999_999.0);
    let rows: String = (project.tasks.iter().zip(&after))
        .map(|(t, time)| format!("{},{time}\n", t.id))
        .collect();
    let csv = dir.path().join("stations.csv");
    std::fs::write(&csv, format!("task_id,time\n{rows}")).unwrap();
    // Exit 1: later in the drive, without more walls built, scans are LOST.
    plansight_exits(
        &[
            "track",
            s(&tasks),
            "--bag",
            s(&bag),
            "--stations",
            s(&csv),
            "--out",
            s(&track),
            "--quiet",
        ],
        &[0, 1],
    );
    let expected: Vec<Value> = (std::fs::read_to_string(track.join("track.jsonl")).unwrap())
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let poses = got["poses"].as_array().unwrap();
    let sent: Vec<f64> = (got["sent"].as_array().unwrap().iter())
        .map(|k| k[0].as_f64().unwrap() + k[1].as_f64().unwrap() * 1e-9)
        .collect();
    assert!(sent.len() >= 590, "{} scans sent", sent.len());
    let point = |t: f64| {
        (expected.iter())
            .find(|e| (e["time"].as_f64().unwrap() - t).abs() < 1e-6)
            .unwrap_or_else(|| panic!("no track point at {t}"))
    };
    // A pose for every scan that track does not call LOST.
    let posed = sent
        .iter()
        .filter(|&&t| point(t)["status"] != "LOST")
        .count();
    assert!(posed > 500, "{posed} scans not LOST");
    assert_eq!(
        poses.len(),
        posed,
        "poses received for {} scans",
        sent.len()
    );
    let mut worst = (0.0f64, 0.0f64);
    for p in poses {
        assert_eq!(p["frame_id"], "map");
        let t = p["sec"].as_f64().unwrap() + p["nanosec"].as_f64().unwrap() * 1e-9;
        let e = point(t);
        let (x, y, th) = (
            e["pose"]["x"].as_f64().unwrap(),
            e["pose"]["y"].as_f64().unwrap(),
            e["pose"]["theta"].as_f64().unwrap(),
        );
        let d = (p["x"].as_f64().unwrap() - x).hypot(p["y"].as_f64().unwrap() - y);
        let dth = plansight::geom::wrap_angle(p["yaw"].as_f64().unwrap() - th).abs();
        worst = (worst.0.max(d), worst.1.max(dth));
        // ROS's 6×6 layout: x, y at 0, 7; yaw at 35.
        let c = p["covariance"].as_array().unwrap();
        let cov = &e["covariance"];
        assert!((c[0].as_f64().unwrap() - cov[0][0].as_f64().unwrap()).abs() < 1e-12);
        assert!((c[7].as_f64().unwrap() - cov[1][1].as_f64().unwrap()).abs() < 1e-12);
        assert!((c[35].as_f64().unwrap() - cov[2][2].as_f64().unwrap()).abs() < 1e-12);
    }
    // Both sides of the switch were compared.
    let switched = sent.iter().filter(|&&t| t > after[0]).count();
    assert!(
        switched > 100 && sent.len() - switched > 50,
        "{switched} of {} scans after the switch",
        sent.len()
    );
    assert!(
        worst.0 <= 1e-4,
        "the node's poses differ from track's by up to {} mm",
        worst.0 * 1e3
    );
    assert!(worst.1 <= 1e-6, "heading off by {} rad", worst.1);

    let diag = &got["diagnostics"];
    let v = &diag["values"];
    for kind in ["ranges_length", "angles", "future_stamp", "empty_frame_id"] {
        assert_eq!(v[format!("bad_input.{kind}")], "1", "{diag}");
    }
    assert_eq!(v["bad_input"], "4", "{diag}");
    assert_eq!(v["dropped"], "0", "{diag}");
    assert_eq!(v["task"], "S2");
    let num = |k: &str| v[k].as_str().unwrap().parse::<f64>().unwrap();
    let (median, p99) = (num("latency_median_ms"), num("latency_p99_ms"));
    let mut rt: Vec<f64> = (poses.iter())
        .map(|p| p["round_trip_ms"].as_f64().unwrap())
        .collect();
    let (rt50, rt99) = (percentile(&mut rt, 0.5), percentile(&mut rt, 0.99));
    println!(
        "node latency, scan received → pose sent, {} scans at 15 Hz: median {median:.2} ms, p99 {p99:.2} ms; \
         Cyclone peer's scan sent → pose received: median {rt50:.2} ms, p99 {rt99:.2} ms; \
         largest difference to track {:.2e} mm",
        poses.len(),
        worst.0 * 1e3
    );
    // Loose: the machine may be busy (the targets are 2 and 10 ms).
    assert!(
        median <= 10.0 && p99 <= 50.0,
        "latency median {median} ms, p99 {p99} ms"
    );
}

/// A `ros2-client` participant calling the node's services.
struct ServiceClient {
    node: ros2_client::Node,
    verify: ros2_client::Client<TriggerRequest, TriggerResponse>,
    built: ros2_client::Client<TriggerRequest, TriggerResponse>,
    verdicts: ros2_client::Subscription<StringMsg>,
}

impl ServiceClient {
    fn new() -> ServiceClient {
        let domain = DOMAIN.parse().unwrap();
        let ctx = Context::with_options(ContextOptions::new().domain_id(domain)).unwrap();
        let mut node = ctx
            .new_node(
                NodeName::new("/", "plansight_test_client").unwrap(),
                NodeOptions::new().enable_rosout(false),
            )
            .unwrap();
        let mut client = |base: &str| {
            node.create_client::<TriggerRequest, TriggerResponse>(
                SERVICE_MAPPING,
                &Name::new("/plansight", base).unwrap(),
                &trigger_type(),
                service_qos(),
                service_qos(),
            )
            .unwrap()
        };
        let (verify, built) = (client("verify"), client("built"));
        let qos = ros2_client::QosProfile::subscription_default()
            .reliability_reliable(ros2_client::qos::WhenFull::DEFAULT)
            .durability(ros2_client::qos::Durability::TransientLocal)
            .history(ros2_client::qos::History::KeepLast { depth: 1 });
        let topic = node
            .create_topic(
                &Name::new("/plansight", "verdict").unwrap(),
                MessageTypeName::new("std_msgs", "String"),
                &qos,
            )
            .unwrap();
        let verdicts = node.create_subscription(&topic, Some(qos)).unwrap();
        smol::spawn(node.spinner().unwrap().spin()).detach();
        ServiceClient {
            node,
            verify,
            built,
            verdicts,
        }
    }

    /// Calls `~/verify` (or `~/built`), waiting up to 30 s.
    fn call(&self, verify: bool) -> TriggerResponse {
        let c = if verify { &self.verify } else { &self.built };
        smol::block_on(async {
            let timeout = async {
                smol::Timer::after(Duration::from_secs(30)).await;
                None
            };
            let call = async {
                c.wait_for_service(&self.node).await;
                Some(c.async_call_service(TriggerRequest::default()).await)
            };
            smol::future::or(call, timeout).await
        })
        .expect("no answer within 30 s")
        .expect("the call failed")
    }

    /// The latched verdict, waiting up to 10 s.
    fn verdict(&self) -> String {
        use futures::StreamExt;
        smol::block_on(async {
            let timeout = async {
                smol::Timer::after(Duration::from_secs(10)).await;
                None
            };
            let next = async {
                let stream = self.verdicts.async_stream();
                futures::pin_mut!(stream);
                stream.next().await
            };
            smol::future::or(next, timeout).await
        })
        .expect("no verdict within 10 s")
        .unwrap()
        .0
        .data
    }
}

#[test]
fn a_node_killed_after_two_builts_resumes_at_the_third_task() {
    in_namespace("inner_restart");
}

#[test]
#[ignore = "run inside a private network namespace by a_node_killed_after_two_builts_resumes_at_the_third_task"]
fn inner_restart() {
    assert_private_namespace();
    let dir = tempfile::tempdir().unwrap();
    let tasks = drive(dir.path());
    let out = dir.path().join("node");
    let project = Project::load(&tasks).unwrap();
    let client = ServiceClient::new();

    let node = NodeProcess::start(&tasks, &out, &[]);
    // No scan yet: nothing to verify, and nothing logged.
    let r = client.call(true);
    assert!(!r.success && r.message.contains("no scan"), "{r:?}");
    for (k, next) in [("S1", "S2"), ("S2", "S3")] {
        let r = client.call(false);
        assert!(r.success, "{r:?}");
        assert_eq!(r.message, format!("task {k} built; task {next} is current"));
    }
    drop(node); // SIGKILL

    let node = NodeProcess::start(&tasks, &out, &["--resume"]);
    // The robot standing at S3, before S3's walls go up.
    let csv = std::fs::read_to_string(dir.path().join("stations.csv")).unwrap();
    let time = |id: &str| -> f64 {
        (csv.lines())
            .find_map(|l| l.strip_prefix(&format!("{id},")))
            .unwrap()
            .parse()
            .unwrap()
    };
    // The drive's first scan is at its default start time.
    let start = time("S3") - 1_700_000_000.0 - 1.5;
    peer(
        &dir.path().join("drive"),
        start,
        1.5,
        false,
        &dir.path().join("peer.json"),
    );
    let r = client.call(true);
    let record: Value = serde_json::from_str(&r.message).unwrap_or_else(|e| panic!("{e}: {r:?}"));
    assert_eq!(record["task"], "S3", "{record}");
    assert_eq!(record["index"], 2);
    assert_eq!(r.success, record["verdict"] == "PASS");
    assert_eq!(record["verdict"], "PASS", "{record}");
    // Walls 1–2 stand (tasks S1 and S2's), and no later one.
    let walls = |ks: std::ops::Range<usize>| -> HashSet<String> {
        ks.flat_map(|k| project.tasks[k].build.clone())
            .map(|w| project.plan.walls[w].id.clone())
            .collect()
    };
    let (standing, later) = (walls(0..2), walls(2..project.tasks.len()));
    let used: Vec<&str> = (record["walls_used"].as_array().unwrap().iter())
        .map(|w| w.as_str().unwrap())
        .collect();
    assert!(used.iter().any(|w| standing.contains(*w)), "{used:?}");
    assert!(!used.iter().any(|w| later.contains(*w)), "{used:?}");
    // The same record, latched on ~/verdict.
    assert_eq!(client.verdict(), r.message);

    let (status, last) = node.terminate();
    assert!(status.success(), "{status}");
    assert!(last.contains("current task S3"), "{last}");
    let log = plansight::node::read_node_log(&out.join("run.jsonl")).unwrap();
    assert_eq!(log.built(), Ok(2));
    assert!(matches!(
        log.events.last(),
        Some(plansight::node::NodeEvent::Verdict(r)) if r.task == "S3"
    ));
}

/// The node's figures on its "stopped" line: latency median and p99, ms.
fn stopped_latency(line: &str) -> (f64, f64) {
    let num = |after: &str| -> f64 {
        let rest = &line[line
            .find(after)
            .unwrap_or_else(|| panic!("{after:?}: {line}"))
            + after.len()..];
        rest.split_whitespace().next().unwrap().parse().unwrap()
    };
    (num("latency median "), num(", p99 "))
}

/// A Foxglove WebSocket client as the Foxglove app is one: subprotocol
/// `foxglove.sdk.v1` (inline schemas in `advertise`).
struct FoxgloveClient {
    ws: tungstenite::WebSocket<std::net::TcpStream>,
}

/// One `advertise`d channel.
#[derive(Debug, Clone)]
struct Advertised {
    id: u64,
    encoding: String,
    schema_name: String,
}

impl FoxgloveClient {
    fn connect(addr: &str) -> FoxgloveClient {
        use tungstenite::client::IntoClientRequest;
        let stream = std::net::TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let mut req = format!("ws://{addr}/").into_client_request().unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        let (ws, resp) = tungstenite::client(req, stream).expect("WebSocket handshake");
        assert_eq!(
            resp.headers().get("sec-websocket-protocol").unwrap(),
            "foxglove.sdk.v1"
        );
        FoxgloveClient { ws }
    }

    /// The next message within `timeout`, none when it passes or the
    /// connection ends.
    fn next(&mut self, timeout: Duration) -> Option<tungstenite::Message> {
        let end = std::time::Instant::now() + timeout;
        while std::time::Instant::now() < end {
            match self.ws.read() {
                Ok(m) => return Some(m),
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) => {
                    eprintln!("foxglove client: {e}");
                    return None;
                }
            }
        }
        None
    }

    /// The next JSON (text) message within 10 s.
    fn json(&mut self) -> Value {
        match self.next(Duration::from_secs(10)) {
            Some(tungstenite::Message::Text(t)) => serde_json::from_str(t.as_str()).unwrap(),
            other => panic!("expected a JSON message, got {other:?}"),
        }
    }

    fn send(&mut self, v: Value) {
        self.ws
            .send(tungstenite::Message::Text(v.to_string().into()))
            .unwrap();
    }
}

#[test]
fn the_foxglove_live_view_advertises_run_mcaps_channels_and_streams_them() {
    in_namespace("inner_foxglove");
}

#[test]
#[ignore = "run inside a private network namespace by the_foxglove_live_view_advertises_run_mcaps_channels_and_streams_them"]
fn inner_foxglove() {
    use foxglove::Decode;
    use foxglove::messages::{FrameTransforms, LaserScan, Log, PoseInFrame, SceneUpdate};
    assert_private_namespace();
    let dir = tempfile::tempdir().unwrap();
    let tasks = drive(dir.path());
    let project = Project::load(&tasks).unwrap();
    let out = dir.path().join("node");

    // A port in use and an address that is none: exit 2, said, no panic.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    for (args, says) in [
        (vec!["--foxglove", port.as_str()], "Address already in use"),
        (
            vec!["--foxglove", "0", "--foxglove-bind", "localhost:80"],
            "not an IP address",
        ),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_plansight"))
            .args(["node", s(&tasks), "--out", s(&dir.path().join("refused"))])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says) && !err.contains("panicked"), "{err}");
    }
    drop(taken);

    let node = NodeProcess::start(&tasks, &out, &["--foxglove", "0"]);
    let addr = (node.ready.split_whitespace())
        .find_map(|w| w.strip_prefix("ws://"))
        .unwrap_or_else(|| panic!("no ws:// address: {}", node.ready))
        .to_owned();
    assert!(addr.starts_with("127.0.0.1:"), "{addr}");
    let mut fox = FoxgloveClient::connect(&addr);
    let info = fox.json();
    assert_eq!(info["op"], "serverInfo", "{info}");
    assert_eq!(info["name"], "plansight node", "{info}");
    let mut channels: std::collections::BTreeMap<String, Advertised> = Default::default();
    while channels.len() < 7 {
        let m = fox.json();
        assert_eq!(m["op"], "advertise", "{m}");
        for c in m["channels"].as_array().unwrap() {
            channels.insert(
                c["topic"].as_str().unwrap().to_owned(),
                Advertised {
                    id: c["id"].as_u64().unwrap(),
                    encoding: c["encoding"].as_str().unwrap().to_owned(),
                    schema_name: c["schemaName"].as_str().unwrap().to_owned(),
                },
            );
        }
    }
    let expected = [
        ("/drawing", "foxglove.SceneUpdate"),
        ("/pose", "foxglove.PoseInFrame"),
        ("/pose_covariance", "foxglove.SceneUpdate"),
        ("/plan", "foxglove.PoseInFrame"),
        ("/scan", "foxglove.LaserScan"),
        ("/tf", "foxglove.FrameTransforms"),
        ("/verdict", "foxglove.Log"),
    ];
    let got: Vec<(&str, &str)> = (channels.iter())
        .map(|(t, c)| (t.as_str(), c.schema_name.as_str()))
        .collect();
    let mut want = expected.to_vec();
    want.sort();
    assert_eq!(got, want);
    assert!(
        channels.values().all(|c| c.encoding == "protobuf"),
        "{channels:?}"
    );

    // Subscribe to everything (subscription k + 1 is expected[k]), as a
    // layout with the 3D and log panels does, then drive.
    let subs: Vec<Value> = (expected.iter().enumerate())
        .map(|(k, (t, _))| serde_json::json!({"id": k + 1, "channelId": channels[*t].id}))
        .collect();
    fox.send(serde_json::json!({"op": "subscribe", "subscriptions": subs}));
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reader = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut got: Vec<(usize, u64, Vec<u8>)> = Vec::new();
            while !stop.load(std::sync::atomic::Ordering::Acquire) {
                // Binary: MessageData (opcode 1, subscription, log time, payload).
                if let Some(tungstenite::Message::Binary(b)) = fox.next(Duration::from_millis(300))
                {
                    assert_eq!(b[0], 1, "a MessageData");
                    let sub = u32::from_le_bytes(b[1..5].try_into().unwrap()) as usize;
                    let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                    got.push((sub - 1, t, b[13..].to_vec()));
                }
            }
            got
        })
    };
    let client = ServiceClient::new();
    // As the DDS test drives (its latency figures compare): the first 40 s,
    // S1's walls built 6 s in; then a verify at S2.
    let peer = Peer::start(
        &dir.path().join("drive"),
        0.0,
        40.0,
        false,
        &dir.path().join("peer.json"),
    );
    peer.replaying();
    std::thread::sleep(Duration::from_secs(6));
    assert!(client.call(false).success);
    let peer = peer.finish();
    let verified = client.call(true);
    std::thread::sleep(Duration::from_secs(2));
    stop.store(true, std::sync::atomic::Ordering::Release);
    let msgs = reader.join().unwrap();
    let (status, last) = node.terminate();
    assert!(status.success(), "{status}");
    let on = |topic: &str| -> Vec<(u64, &[u8])> {
        let k = expected.iter().position(|(t, _)| *t == topic).unwrap();
        (msgs.iter())
            .filter(|m| m.0 == k)
            .map(|m| (m.1, m.2.as_slice()))
            .collect()
    };

    // /pose: the poses the Cyclone peer received on DDS, one for one.
    let dds = peer["poses"].as_array().unwrap();
    let live = on("/pose");
    assert!(dds.len() > 500, "{} poses on DDS", dds.len());
    assert_eq!(live.len(), dds.len(), "poses in Foxglove and on DDS");
    for ((t, data), p) in live.iter().zip(dds) {
        let q = PoseInFrame::decode(*data).unwrap();
        assert_eq!(q.frame_id, "map");
        let stamp = q.timestamp.unwrap();
        assert_eq!(
            (u64::from(stamp.sec()), u64::from(stamp.nsec())),
            (p["sec"].as_u64().unwrap(), p["nanosec"].as_u64().unwrap())
        );
        assert_eq!(
            *t,
            u64::from(stamp.sec()) * 1_000_000_000 + u64::from(stamp.nsec())
        );
        let xyz = q.pose.unwrap().position.unwrap();
        assert!(
            (xyz.x - p["x"].as_f64().unwrap()).abs() < 1e-9,
            "{xyz:?} {p}"
        );
        assert!(
            (xyz.y - p["y"].as_f64().unwrap()).abs() < 1e-9,
            "{xyz:?} {p}"
        );
    }
    // /scan, /tf, /pose_covariance: one per scan (with a pose, for /tf).
    let scans = on("/scan");
    assert!(scans.len() >= live.len(), "{} scans", scans.len());
    let beams = LaserScan::decode(scans[0].1).unwrap();
    assert_eq!(beams.frame_id, "laser");
    assert_eq!(beams.ranges.len(), project.lidar.beam_count());
    assert_eq!(on("/pose_covariance").len(), scans.len());
    let tf = on("/tf");
    assert_eq!(tf.len(), live.len());
    let frames = FrameTransforms::decode(tf[0].1).unwrap();
    let pairs: Vec<(&str, &str)> = (frames.transforms.iter())
        .map(|f| (f.parent_frame_id.as_str(), f.child_frame_id.as_str()))
        .collect();
    assert_eq!(pairs, [("map", "base_link"), ("base_link", "laser")]);
    // /verdict: the verify's record.
    let verdicts = on("/verdict");
    assert_eq!(verdicts.len(), 1);
    let log = Log::decode(verdicts[0].1).unwrap();
    let record: Value = serde_json::from_str(&verified.message).unwrap();
    assert!(
        log.message.starts_with(&format!(
            "task S2 station {}: {}",
            record["station"].as_str().unwrap_or("-"),
            record["verdict"].as_str().unwrap()
        )),
        "{}",
        log.message
    );
    // /drawing: on subscribing, after the built, after the verify; /plan on
    // subscribing (S1) and after the built (S2).
    let drawings = on("/drawing");
    assert_eq!(drawings.len(), 3, "drawing updates");
    // The first (the client subscribed) is a snapshot; the others carry what
    // changed, by entity id: replayed in order they give the build state, S1's
    // walls being built at S1 and standing after the built.
    let updates: Vec<SceneUpdate> = (drawings.iter())
        .map(|(_, d)| SceneUpdate::decode(*d).unwrap())
        .collect();
    assert_eq!(
        updates[0].deletions.first().map(|d| d.r#type),
        Some(1),
        "the first /drawing is a snapshot (deletes all)"
    );
    let flagged: Vec<&str> = (record["walls_excluded"].as_array().unwrap().iter())
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    let mut view = std::collections::HashMap::new();
    for (m, (u, step)) in updates.iter().zip([0, 1, 1]).enumerate() {
        for d in &u.deletions {
            if d.r#type == 1 {
                view.clear();
            } else {
                view.remove(&d.id);
            }
        }
        for e in &u.entities {
            view.insert(e.id.clone(), e.clone());
        }
        for id in ["stations", "stations/current", "fixed"] {
            assert!(view.contains_key(id), "{id} at step {step}");
        }
        let standing = project.standing_at(step);
        for (i, w) in project.plan.walls.iter().enumerate() {
            let e = &view[&format!("wall/{}", w.id)];
            let state = (e.metadata.iter().find(|m| m.key == "state")).map(|m| m.value.as_str());
            let want = if m == 2 && flagged.contains(&w.id.as_str()) {
                "off-plan"
            } else if standing.contains(&i) {
                "standing"
            } else if project.tasks[step].build.contains(&i) {
                "being-built"
            } else {
                "not-yet-built"
            };
            assert_eq!(state, Some(want), "wall {} at step {step}", w.id);
        }
        for r in &project.plan.reflectors {
            assert!(view.contains_key(&format!("reflector/{}", r.id)));
        }
    }
    // After the verify: the walls it measured.
    let measured = !record["walls_measured"].as_array().unwrap().is_empty();
    assert_eq!(view.contains_key("walls/measured"), measured);
    assert!(
        updates[1].entities.len() < updates[0].entities.len() / 2,
        "the built sends what changed, not the drawing: {} of {} entities",
        updates[1].entities.len(),
        updates[0].entities.len()
    );
    let plans: Vec<PoseInFrame> = (on("/plan").iter())
        .map(|(_, d)| PoseInFrame::decode(*d).unwrap())
        .collect();
    assert_eq!(plans.len(), 2, "plan updates");
    for (p, k) in plans.iter().zip([0, 1]) {
        let xyz = p.pose.as_ref().unwrap().position.unwrap();
        let planned = project.tasks[k].planned.translation;
        assert!((xyz.x - planned.x).hypot(xyz.y - planned.y) < 1e-9);
    }

    let (median, p99) = stopped_latency(&last);
    // A busy node drops scans and counts them: a machine busy elsewhere (CI
    // installing packages beside it) can stall it for a scan or two; more
    // than 2 % is a node too slow for its lidar.
    let dropped: usize = (last.split(" dropped").next())
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("the dropped count on the stopped line");
    assert!(dropped * 50 <= live.len() + dropped, "{last}");
    println!(
        "node latency with --foxglove and a client subscribed to every channel, {} scans at 15 Hz: \
         median {median:.2} ms, p99 {p99:.2} ms; {} Foxglove messages",
        live.len(),
        msgs.len()
    );
    // As loose as the DDS test's bounds: the machine may be busy.
    assert!(
        median <= 10.0 && p99 <= 50.0,
        "latency median {median} ms, p99 {p99} ms"
    );
}
