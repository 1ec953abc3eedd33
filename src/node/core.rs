//! What the node does with each message and service call, without DDS: the
//! tracker, the station pipeline, the run log and the counters. [`super::dds`]
//! only moves messages in and out of it.

use super::log::{NodeEvent, NodeLog};
use super::msg::{
    DiagnosticArray, DiagnosticStatus, Header, KeyValue, LaserScan, Odometry,
    PoseWithCovarianceStamped, TfMessage, TransformStamped, pose_with_covariance, transform,
};
use crate::geom::pose;
use crate::lidar::Scan;
use crate::lidar::bag::{OdomSample, scan_from_msg};
use crate::pipeline::{Runner, ScanSource, ScanStatus, StationRecord};
use crate::report::{LogError, RunHeader};
use crate::sequence::Project;
use crate::track::{START_SIGMA, TrackError, TrackParams, TrackPoint, Tracker, odometry_at};
use crate::verify::Verdict;
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;

/// A scan stamped this far ahead of the node's clock is from the future, s
/// (clocks synced by NTP/PTP agree far better).
pub const FUTURE_S: f64 = 1.0;

/// Latencies kept for the figures in the diagnostics (about a minute at 15 Hz).
const LATENCY_WINDOW: usize = 1000;

/// Odometry kept behind the newest scan, s: more than [`odometry_at`] looks at.
const ODOM_KEEP_S: f64 = 5.0;

/// The frame of the drawing.
pub const MAP_FRAME: &str = "map";

/// How far ahead `map → odom` is stamped by default, s: AMCL's convention
/// (`transform_tolerance`), so that tf listeners asking for "now" between two
/// scans find the transform instead of an extrapolation error; `odom →
/// base_link` still carries the motion since the scan.
pub const TF_TOLERANCE_S: f64 = 0.1;

/// Why a message was not used: counted in the diagnostics under
/// [`BadInput::kind`], never a crash.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BadInput {
    /// `ranges` does not have one range per angle step.
    #[error(
        "{ranges} ranges, but angle_min..angle_max in steps of angle_increment gives {expected}"
    )]
    RangesLength {
        /// Ranges in the message.
        ranges: usize,
        /// Beams its angles give.
        expected: i64,
    },
    /// An angle that is not a number, or a zero step.
    #[error("angle_min {min}, angle_max {max}, angle_increment {inc}: not usable")]
    Angles {
        /// angle_min.
        min: f32,
        /// angle_max.
        max: f32,
        /// angle_increment.
        inc: f32,
    },
    /// A stamp ahead of the node's clock.
    #[error("stamped {ahead_s:.3} s in the future")]
    Future {
        /// How far ahead, s.
        ahead_s: f64,
    },
    /// No frame: the scan cannot be placed on the robot.
    #[error("empty header.frame_id")]
    EmptyFrameId,
    /// Older than a scan already tracked.
    #[error("{0}")]
    OutOfOrder(String),
    /// The scan does not match the task file's lidar.
    #[error("{0}")]
    BeamCount(String),
    /// Anything else wrong in the message (intensities, stamp).
    #[error("{0}")]
    Malformed(String),
    /// A sample the middleware could not decode.
    #[error("undecodable message: {0}")]
    Undecodable(String),
    /// An odometry message that is not a planar pose.
    #[error("odometry: {0}")]
    Odometry(String),
    /// An `/initialpose` not in `map`, or not a planar pose.
    #[error("initial pose: {0}")]
    InitialPose(String),
}

impl BadInput {
    /// The counter it goes under.
    pub fn kind(&self) -> &'static str {
        match self {
            BadInput::RangesLength { .. } => "ranges_length",
            BadInput::Angles { .. } => "angles",
            BadInput::Future { .. } => "future_stamp",
            BadInput::EmptyFrameId => "empty_frame_id",
            BadInput::OutOfOrder(_) => "out_of_order",
            BadInput::BeamCount(_) => "beam_count",
            BadInput::Malformed(_) => "malformed",
            BadInput::Undecodable(_) => "undecodable",
            BadInput::Odometry(_) => "odometry",
            BadInput::InitialPose(_) => "initial_pose",
        }
    }
}

/// Why the node could not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NodeError {
    /// The run log.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The project has no tasks.
    #[error("the task file has no tasks")]
    NoTasks,
    /// DDS: the participant, a topic, a reader or a writer.
    #[error("DDS: {0}")]
    Dds(String),
    /// The Foxglove WebSocket server (`--foxglove`) could not start.
    #[error("the Foxglove WebSocket server on {0}")]
    Foxglove(String),
}

/// What one scan gave, ready to publish.
#[derive(Clone, Debug)]
pub struct ScanOutput {
    /// The tracker's point.
    pub point: TrackPoint,
    /// `~/pose` (none while LOST).
    pub pose: Option<PoseWithCovarianceStamped>,
    /// `/tf` `map → odom` (`map → base_link` without odometry; none while LOST).
    pub tf: Option<TfMessage>,
}

/// A service call's answer: `std_srvs/srv/Trigger`'s success and message,
/// and for a verify the record to publish on `~/verdict`.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    /// success.
    pub success: bool,
    /// message.
    pub message: String,
    /// The verdict's station record, as JSON.
    pub verdict_json: Option<String>,
}

impl Answer {
    fn refused(message: impl Into<String>) -> Answer {
        Answer {
            success: false,
            message: message.into(),
            verdict_json: None,
        }
    }
}

/// The counters the diagnostics report.
#[derive(Clone, Debug, Default)]
pub struct Counters {
    /// Scans handed to the tracker (good or bad).
    pub scans: u64,
    /// Scans tracked.
    pub tracked: u64,
    /// Bad messages per kind.
    pub bad: BTreeMap<&'static str, u64>,
    /// The last bad message's reason.
    pub last_bad: Option<String>,
    /// Verdicts given.
    pub verdicts: u64,
}

impl Counters {
    /// All bad messages.
    pub fn bad_total(&self) -> u64 {
        self.bad.values().sum()
    }
}

/// The node's state: tracker, station pipeline, run log.
pub struct NodeCore<'p> {
    project: &'p Project,
    tracker: Tracker<'p>,
    runner: Runner<'p>,
    log: NodeLog,
    scan_topic: String,
    /// The current task: its walls are not built yet (the build step).
    step: usize,
    odom: VecDeque<OdomSample>,
    /// The odometry's frames (header, child).
    odom_frames: Option<(String, String)>,
    last_scan: Option<(f64, Scan)>,
    last_point: Option<TrackPoint>,
    last_record: Option<StationRecord>,
    last_stamp_age_ms: Option<f64>,
    latencies: VecDeque<f64>,
    tf_tolerance_s: f64,
    /// Counters for the diagnostics.
    pub counters: Counters,
}

/// The run log's header for `project`: a log resumes only the same task
/// file with the same drawing (their bytes' hash).
pub fn node_header(project: &Project) -> RunHeader {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325; // FNV-1a
    for path in [&project.task_file, &project.plan.path] {
        for b in std::fs::read(path).unwrap_or_default() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    RunHeader {
        plansight_run: 1,
        task_file: project.task_file.display().to_string(),
        seed: 0,
        source: format!("ros2 node, scene {h:016x}"),
        tasks: project.tasks.len(),
    }
}

impl<'p> NodeCore<'p> {
    /// The node at the first task, or with `resume` at the task after the
    /// last one `log_path` says is built.
    pub fn new(
        project: &'p Project,
        log_path: &Path,
        resume: bool,
        scan_topic: &str,
    ) -> Result<NodeCore<'p>, NodeError> {
        if project.tasks.is_empty() {
            return Err(NodeError::NoTasks);
        }
        let header = node_header(project);
        let (log, step, walls) = if resume {
            NodeLog::resume(log_path, &header)?
        } else {
            (NodeLog::create(log_path, &header)?, 0, Vec::new())
        };
        let step = step.min(project.tasks.len());
        // The robot is at (or driving to) the current task's station; the
        // first scans refine that from the reflectors.
        let start = project.tasks[step.min(project.tasks.len() - 1)].planned;
        let mut tracker = Tracker::new(project, TrackParams::new(project), &start, START_SIGMA);
        // The wall map as it stood: the same measurements, in the same order.
        for w in &walls {
            tracker.restore_station(w);
        }
        Ok(NodeCore {
            project,
            tracker,
            runner: Runner::new(project, ScanSource::Given(Vec::new()), 0),
            log,
            scan_topic: scan_topic.to_owned(),
            step,
            odom: VecDeque::new(),
            odom_frames: None,
            last_scan: None,
            last_point: None,
            last_record: None,
            last_stamp_age_ms: None,
            latencies: VecDeque::new(),
            tf_tolerance_s: TF_TOLERANCE_S,
            counters: Counters::default(),
        })
    }

    /// Stamps `map → odom` `s` seconds after its scan (default
    /// [`TF_TOLERANCE_S`]).
    pub fn with_tf_tolerance(mut self, s: f64) -> Self {
        self.tf_tolerance_s = s;
        self
    }

    /// The current task's index (the build step: tasks before it are built).
    pub fn step(&self) -> usize {
        self.step
    }

    /// The last scan's point.
    pub fn last_point(&self) -> Option<&TrackPoint> {
        self.last_point.as_ref()
    }

    /// The last scan tracked: its stamp (s) and the scan.
    pub fn last_scan(&self) -> Option<&(f64, Scan)> {
        self.last_scan.as_ref()
    }

    /// The last `~/verify`'s station record.
    pub fn last_record(&self) -> Option<&StationRecord> {
        self.last_record.as_ref()
    }

    /// The project the node runs.
    pub fn project(&self) -> &'p Project {
        self.project
    }

    /// Counts a bad message.
    pub fn count_bad(&mut self, bad: &BadInput) {
        *self.counters.bad.entry(bad.kind()).or_default() += 1;
        self.counters.last_bad = Some(bad.to_string());
    }

    /// Takes an odometry message (`now`: the node's clock, s since the epoch).
    pub fn odometry(&mut self, msg: &Odometry, now: f64) {
        let sample = match OdomSample::from_msg(&msg.to_bag_msg(), now) {
            Ok(s) => s,
            Err(m) => return self.count_bad(&BadInput::Odometry(m)),
        };
        if self.odom.back().is_some_and(|b| sample.stamp < b.stamp) {
            return self.count_bad(&BadInput::Odometry(format!(
                "stamp {:.6} s before the previous sample's",
                sample.stamp
            )));
        }
        if self.odom_frames.is_none() {
            self.odom_frames = Some((msg.header.frame_id.clone(), msg.child_frame_id.clone()));
        }
        self.odom.push_back(sample);
    }

    /// `/initialpose` (RViz's "2D Pose Estimate"): the tracker starts again
    /// from the pose given in `map`, with its σ from the covariance (at least
    /// 1 cm and 0.1°; [`START_SIGMA`] where it gives none).
    pub fn initial_pose(&mut self, msg: &PoseWithCovarianceStamped) -> Result<(), BadInput> {
        let bad = |m: String| Err(BadInput::InitialPose(m));
        if msg.header.frame_id.trim_start_matches('/') != MAP_FRAME {
            return bad(format!("frame {:?}, not map", msg.header.frame_id));
        }
        let p = msg.pose.pose;
        let q = p.orientation;
        let n2 = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w;
        if !(p.position.x.is_finite() && p.position.y.is_finite() && n2.is_finite() && n2 > 1e-12) {
            return bad("not a finite position and rotation".into());
        }
        let yaw =
            (2.0 * (q.w * q.z + q.x * q.y)).atan2(q.w * q.w + q.x * q.x - q.y * q.y - q.z * q.z);
        let c = msg.pose.covariance.0;
        let sigma = |v: f64, min: f64, default: f64| {
            if v.is_finite() && v > 0.0 {
                v.sqrt().max(min)
            } else {
                default
            }
        };
        let s = (
            sigma(c[0].max(c[7]), 0.01, START_SIGMA.0),
            sigma(c[35], 0.1f64.to_radians(), START_SIGMA.1),
        );
        let start = pose(p.position.x, p.position.y, yaw);
        self.tracker.restart(&start, s);
        self.last_point = None;
        Ok(())
    }

    /// Tracks one scan (`now`: the node's clock, s since the epoch).
    pub fn scan(&mut self, msg: &LaserScan, now: f64) -> Result<ScanOutput, BadInput> {
        self.counters.scans += 1;
        let out = self.track(msg, now);
        match &out {
            Ok(o) => {
                self.counters.tracked += 1;
                self.last_point = Some(o.point.clone());
            }
            Err(bad) => self.count_bad(bad),
        }
        out
    }

    fn track(&mut self, msg: &LaserScan, now: f64) -> Result<ScanOutput, BadInput> {
        check_scan(msg, now)?;
        let (t, scan) = scan_from_msg(&msg.to_bag_msg(), now).map_err(BadInput::Malformed)?;
        while self.odom.front().is_some_and(|o| o.stamp < t - ODOM_KEEP_S) {
            self.odom.pop_front();
        }
        let odom = odometry_at(self.odom.make_contiguous(), t);
        let point = (self.tracker)
            .step(t, &scan, odom.as_ref(), self.step)
            .map_err(|e| match e {
                TrackError::TimeBackwards { .. } => BadInput::OutOfOrder(e.to_string()),
                TrackError::BeamCount { .. } => BadInput::BeamCount(e.to_string()),
                other => BadInput::Malformed(other.to_string()),
            })?;
        self.last_stamp_age_ms = Some((now - t) * 1000.0);
        self.last_scan = Some((t, scan));
        let map_from_base = point.pose.as_ref().map(|p| pose(p.x, p.y, p.theta));
        let header = Header {
            stamp: msg.header.stamp,
            frame_id: MAP_FRAME.into(),
        };
        let pose_msg = match (&map_from_base, &point.covariance) {
            (Some(p), Some(c)) => Some(PoseWithCovarianceStamped {
                header: header.clone(),
                pose: pose_with_covariance(p, c),
            }),
            _ => None,
        };
        let tf = map_from_base.map(|m| {
            // REP-105: map → odom, so that odom → base_link stays the
            // odometry's own; without odometry the robot frame hangs off map.
            let (child, parent_from_child) = match (&odom, &self.odom_frames) {
                (Some(o), Some((frame, _))) => (frame.clone(), m * o.inverse()),
                _ => ("base_link".to_owned(), m),
            };
            TfMessage {
                transforms: vec![TransformStamped {
                    header: Header {
                        stamp: super::msg::Time::from_secs(t + self.tf_tolerance_s),
                        frame_id: MAP_FRAME.into(),
                    },
                    child_frame_id: child,
                    transform: transform(&parent_from_child),
                }],
            }
        });
        Ok(ScanOutput {
            point,
            pose: pose_msg,
            tf,
        })
    }

    /// Records one scan's latency, received → pose sent, ms.
    pub fn record_latency(&mut self, ms: f64) {
        if self.latencies.len() == LATENCY_WINDOW {
            self.latencies.pop_front();
        }
        self.latencies.push_back(ms);
    }

    /// Median, 99th percentile and maximum of the recent latencies, ms.
    pub fn latency(&self) -> Option<(f64, f64, f64)> {
        if self.latencies.is_empty() {
            return None;
        }
        let mut v: Vec<f64> = self.latencies.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let p = |q| crate::eval::percentile(&v, q);
        Some((p(50.0), p(99.0), v[v.len() - 1]))
    }

    /// `~/verify`: localizes the last scan at the current task and verifies
    /// the placement; the record goes to the log before the answer.
    pub fn verify(&mut self) -> Answer {
        let Some(task) = self.project.tasks.get(self.step) else {
            return Answer::refused("every task is built: nothing to verify");
        };
        let Some((t, scan)) = self.last_scan.clone() else {
            return Answer::refused(format!("no scan on {} yet", self.scan_topic));
        };
        // The tracked pose is the better prior; LOST, the plan is.
        let prior = (self.last_point.as_ref())
            .and_then(|p| p.pose.as_ref())
            .map(|p| pose(p.x, p.y, p.theta));
        let source = format!("{} at {t:.6}", self.scan_topic);
        let record = self.runner.step_scan(self.step, scan, source, None, prior);
        let json = match serde_json::to_string(&record) {
            Ok(j) => j,
            Err(e) => return Answer::refused(format!("the record is not JSON: {e}")),
        };
        let pass = record.verdict == Verdict::Pass;
        let event = NodeEvent::Verdict(Box::new(record));
        if let Err(e) = self.log.append(&event) {
            return Answer::refused(format!("station {}: {e}", task.id));
        }
        self.counters.verdicts += 1;
        if let NodeEvent::Verdict(r) = event {
            self.last_record = Some(*r);
        }
        Answer {
            success: pass,
            message: json.clone(),
            verdict_json: Some(json),
        }
    }

    /// `~/built`: the current task's walls stand; the next task is current
    /// and the tracker matches its scene from the next scan on.
    pub fn built(&mut self) -> Answer {
        let Some(task) = self.project.tasks.get(self.step) else {
            return Answer::refused("every task is built already");
        };
        // The station's wall measurement goes into the map now, and into the
        // log with the `built`, so that a restart takes it in again.
        let walls = self.tracker.pending_station();
        let event = NodeEvent::Built {
            index: self.step,
            task: task.id.clone(),
            after_scan: self.last_scan.as_ref().map(|s| s.0),
            walls: walls.map(Box::new),
        };
        if let Err(e) = self.log.append(&event) {
            return Answer::refused(e.to_string());
        }
        self.tracker.take_in_station();
        let id = task.id.clone();
        self.step += 1;
        let next = match self.project.tasks.get(self.step) {
            Some(t) => format!("task {} is current", t.id),
            None => "every task is built".into(),
        };
        Answer {
            success: true,
            message: format!("task {id} built; {next}"),
            verdict_json: None,
        }
    }

    /// `/diagnostics` now (`dropped`: scans dropped while busy).
    pub fn diagnostics(&self, now: f64, dropped: u64) -> DiagnosticArray {
        let (level, message) = match &self.last_point {
            None => (1, "waiting for scans".to_owned()),
            Some(p) => {
                let (level, word) = match p.status {
                    ScanStatus::Ok => (0, "OK"),
                    ScanStatus::Weak => (1, "WEAK"),
                    ScanStatus::Degraded => (1, "DEGRADED"),
                    ScanStatus::Lost => (2, "LOST"),
                };
                match p.reasons.first() {
                    Some(r) => (level, format!("{word}: {r}")),
                    None => (level, word.to_owned()),
                }
            }
        };
        let c = &self.counters;
        let mut kv: Vec<(String, String)> = vec![
            (
                "task".into(),
                (self.project.tasks.get(self.step))
                    .map_or("none (all built)".into(), |t| t.id.clone()),
            ),
            ("step".into(), self.step.to_string()),
            (
                "reasons".into(),
                self.last_point
                    .as_ref()
                    .map_or(String::new(), |p| p.reasons.join("; ")),
            ),
            ("scans".into(), c.scans.to_string()),
            ("tracked".into(), c.tracked.to_string()),
            ("dropped".into(), dropped.to_string()),
            ("bad_input".into(), c.bad_total().to_string()),
        ];
        for (k, n) in &c.bad {
            kv.push((format!("bad_input.{k}"), n.to_string()));
        }
        if let Some(b) = &c.last_bad {
            kv.push(("last_bad_input".into(), b.clone()));
        }
        if let Some((med, p99, max)) = self.latency() {
            kv.push(("latency_median_ms".into(), format!("{med:.3}")));
            kv.push(("latency_p99_ms".into(), format!("{p99:.3}")));
            kv.push(("latency_max_ms".into(), format!("{max:.3}")));
        }
        if let Some(age) = self.last_stamp_age_ms {
            kv.push(("stamp_to_pose_ms".into(), format!("{age:.3}")));
        }
        kv.push(("verdicts".into(), c.verdicts.to_string()));
        DiagnosticArray {
            header: Header {
                stamp: super::msg::Time::from_secs(now),
                frame_id: String::new(),
            },
            status: vec![DiagnosticStatus {
                level,
                name: "plansight: localization".into(),
                message,
                hardware_id: "plansight".into(),
                values: kv
                    .into_iter()
                    .map(|(key, value)| KeyValue { key, value })
                    .collect(),
            }],
        }
    }
}

/// The checks a scan must pass before the tracker sees it.
fn check_scan(msg: &LaserScan, now: f64) -> Result<(), BadInput> {
    if msg.header.frame_id.is_empty() {
        return Err(BadInput::EmptyFrameId);
    }
    let (min, max, inc) = (msg.angle_min, msg.angle_max, msg.angle_increment);
    if !(min.is_finite() && max.is_finite() && inc.is_finite()) || inc == 0.0 {
        return Err(BadInput::Angles { min, max, inc });
    }
    let steps = (f64::from(max) - f64::from(min)) / f64::from(inc);
    // Drivers disagree on whether angle_max is the last beam or one past it.
    let expected = steps.round() as i64 + 1;
    let n = msg.ranges.len() as i64;
    if steps < 0.0 || (n != expected && n != expected - 1) {
        return Err(BadInput::RangesLength {
            ranges: msg.ranges.len(),
            expected,
        });
    }
    let t = msg.header.stamp.secs();
    if t > now + FUTURE_S {
        return Err(BadInput::Future { ahead_s: t - now });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::{SimParams, simulate_scan};
    use crate::node::msg::{Covariance, PoseWithCovariance, Time, Twist, TwistWithCovariance};
    use crate::visibility::SceneCaster;

    fn project() -> Project {
        Project::load(concat!(env!("CARGO_MANIFEST_DIR"), "/tasks/seed-site.toml")).unwrap()
    }

    /// The lidar's scan at task k's planned pose, before anything is built
    /// (the node's scene until a `built`), as a driver sends it.
    fn scan_msg(project: &Project, k: usize, stamp: f64) -> LaserScan {
        scan_msg_at(project, k, 0, stamp)
    }

    /// The lidar's scan at task k's planned pose with the walls of the tasks
    /// before `step` standing.
    fn scan_msg_at(project: &Project, k: usize, step: usize, stamp: f64) -> LaserScan {
        let scene = project.scene_at(step);
        let lidar = &project.lidar;
        let at = lidar.lidar_pose(&project.tasks[k].planned);
        let s = simulate_scan(
            &SceneCaster::new(&scene),
            &at,
            lidar,
            &SimParams::default(),
            7,
        )
        .scan;
        let (a0, da) = (s.angles[0] as f32, (s.angles[1] - s.angles[0]) as f32);
        LaserScan {
            header: Header {
                stamp: Time::from_secs(stamp),
                frame_id: "laser".into(),
            },
            angle_min: a0,
            angle_max: a0 + da * (s.len() - 1) as f32,
            angle_increment: da,
            scan_time: 0.1,
            range_min: 0.05,
            range_max: lidar.max_range_m as f32,
            ranges: s.ranges.iter().map(|&r| r as f32).collect(),
            intensities: s.intensities.iter().map(|&v| v as f32).collect(),
            ..LaserScan::default()
        }
    }

    fn odometry(stamp: f64, p: &crate::geom::Pose) -> Odometry {
        Odometry {
            header: Header {
                stamp: Time::from_secs(stamp),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: pose_with_covariance(p, &[[0.0; 3]; 3]).pose,
                covariance: Covariance::default(),
            },
            twist: TwistWithCovariance {
                twist: Twist::default(),
                covariance: Covariance::default(),
            },
        }
    }

    const T0: f64 = 1_700_000_000.0;

    /// An operator's initial pose at `at` (in map, σ 1 cm / 0.6°).
    fn initial_pose(at: &crate::geom::Pose, stamp: f64) -> PoseWithCovarianceStamped {
        PoseWithCovarianceStamped {
            header: Header {
                stamp: Time::from_secs(stamp),
                frame_id: "map".into(),
            },
            pose: pose_with_covariance(at, &[[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]]),
        }
    }

    #[test]
    fn a_scan_gives_the_pose_in_map_and_map_to_odom_that_composes_with_the_odometry() {
        let p = project();
        let dir = tempfile::tempdir().unwrap();
        let mut core = NodeCore::new(&p, &dir.path().join("run.jsonl"), false, "/scan").unwrap();
        let odom_pose = pose(3.0, -1.0, 0.4);
        for t in [T0 - 0.05, T0 + 0.05] {
            core.odometry(&odometry(t, &odom_pose), T0);
        }
        let out = core.scan(&scan_msg(&p, 0, T0), T0 + 0.1).unwrap();
        let pose_msg = out.pose.expect("a pose");
        assert_eq!(pose_msg.header.frame_id, "map");
        assert_eq!(pose_msg.header.stamp, Time::from_secs(T0));
        let planned = p.tasks[0].planned;
        let q = pose_msg.pose.pose;
        let (x, y) = (q.position.x, q.position.y);
        assert!((x - planned.translation.x).hypot(y - planned.translation.y) < 0.01);
        let tf = &out.tf.expect("map → odom").transforms[0];
        assert_eq!(
            (tf.header.frame_id.as_str(), tf.child_frame_id.as_str()),
            ("map", "odom")
        );
        assert!((tf.header.stamp.secs() - (T0 + TF_TOLERANCE_S)).abs() < 1e-6);
        // map → odom → base_link is the pose.
        let r = tf.transform;
        let m_o = pose(
            r.translation.x,
            r.translation.y,
            2.0 * r.rotation.z.atan2(r.rotation.w),
        );
        let m_b = m_o * odom_pose;
        assert!((m_b.translation.x - x).abs() < 1e-9 && (m_b.translation.y - y).abs() < 1e-9);
        let d = core.diagnostics(T0, 0);
        assert_eq!(d.status[0].level, 0, "{:?}", d.status[0]);
    }

    #[test]
    fn an_initial_pose_restarts_the_tracker_there_and_a_wrong_frame_is_counted() {
        let p = project();
        let dir = tempfile::tempdir().unwrap();
        let mut core = NodeCore::new(&p, &dir.path().join("run.jsonl"), false, "/scan").unwrap();
        let k = p.tasks.len() - 1;
        let at = p.tasks[k].planned;
        let mut msg = initial_pose(&at, T0);
        msg.header.frame_id = "odom".into();
        assert_eq!(core.initial_pose(&msg).unwrap_err().kind(), "initial_pose");
        msg.header.frame_id = "map".into();
        core.initial_pose(&msg).unwrap();
        // A scan taken at the last task's station: tracked from there.
        let out = core.scan(&scan_msg(&p, k, T0), T0).unwrap();
        let q = out.pose.expect("a pose").pose.pose.position;
        assert!((q.x - at.translation.x).hypot(q.y - at.translation.y) < 0.01);
    }

    #[test]
    fn without_odometry_base_link_hangs_off_map() {
        let p = project();
        let dir = tempfile::tempdir().unwrap();
        let mut core = NodeCore::new(&p, &dir.path().join("run.jsonl"), false, "/scan").unwrap();
        let out = core.scan(&scan_msg(&p, 0, T0), T0).unwrap();
        assert_eq!(out.tf.unwrap().transforms[0].child_frame_id, "base_link");
    }

    #[test]
    fn bad_scans_are_counted_by_kind_and_the_next_good_one_is_tracked() {
        let p = project();
        let dir = tempfile::tempdir().unwrap();
        let mut core = NodeCore::new(&p, &dir.path().join("run.jsonl"), false, "/scan").unwrap();
        let good = scan_msg(&p, 0, T0);
        let mut short = good.clone();
        short.ranges.truncate(100);
        let mut nan = good.clone();
        nan.angle_increment = f32::NAN;
        let mut future = good.clone();
        future.header.stamp = Time::from_secs(T0 + 60.0);
        let mut frameless = good.clone();
        frameless.header.frame_id.clear();
        let mut intensities = good.clone();
        intensities.intensities.truncate(3);
        for (m, kind) in [
            (short, "ranges_length"),
            (nan, "angles"),
            (future, "future_stamp"),
            (frameless, "empty_frame_id"),
            (intensities, "malformed"),
        ] {
            let e = core.scan(&m, T0).unwrap_err();
            assert_eq!(e.kind(), kind, "{e}");
        }
        assert!(core.scan(&good, T0).is_ok());
        let older = scan_msg(&p, 0, T0 - 1.0);
        assert_eq!(core.scan(&older, T0).unwrap_err().kind(), "out_of_order");
        let c = &core.counters;
        assert_eq!((c.scans, c.tracked, c.bad_total()), (7, 1, 6));
        let d = core.diagnostics(T0, 3);
        let v = |k: &str| {
            (d.status[0].values.iter())
                .find(|kv| kv.key == k)
                .map(|kv| kv.value.clone())
        };
        assert_eq!(v("bad_input.future_stamp").as_deref(), Some("1"));
        assert_eq!(v("bad_input").as_deref(), Some("6"));
        assert_eq!(v("dropped").as_deref(), Some("3"));
    }

    #[test]
    fn verify_and_built_step_through_the_tasks_and_the_log_resumes() {
        let p = project();
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("run.jsonl");
        let mut core = NodeCore::new(&p, &log, false, "/scan").unwrap();
        let refused = core.verify();
        assert!(!refused.success && refused.verdict_json.is_none());
        core.scan(&scan_msg(&p, 0, T0), T0).unwrap();
        let a = core.verify();
        let record: serde_json::Value = serde_json::from_str(&a.message).unwrap();
        assert_eq!(record["task"], p.tasks[0].id.as_str());
        assert_eq!(a.success, record["verdict"] == "PASS");
        assert_eq!(a.verdict_json.as_deref(), Some(a.message.as_str()));
        assert!(core.built().success);
        assert_eq!(core.step(), 1);
        drop(core);

        let mut core = NodeCore::new(&p, &log, true, "/scan").unwrap();
        assert_eq!(core.step(), 1);
        for _ in 1..p.tasks.len() {
            assert!(core.built().success);
        }
        let past = core.built();
        assert!(
            !past.success && past.message.contains("every task"),
            "{past:?}"
        );
        assert!(!core.verify().success);
        let c = super::super::read_node_log(&log).unwrap();
        assert_eq!(c.built(), Ok(p.tasks.len()));
        assert_eq!(c.events.len(), p.tasks.len() + 1);
    }

    #[test]
    fn a_resumed_node_has_the_wall_map_it_had() {
        let mut p = project();
        // Walls as uncertain references, so that each station measures them.
        p.tolerance.wall_mm = 10.0;
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("run.jsonl");
        let mut core = NodeCore::new(&p, &log, false, "/scan").unwrap();
        let mut t = T0;
        for k in 0..p.tasks.len() {
            // Driven there between scans: the operator gives the pose.
            core.initial_pose(&initial_pose(&p.tasks[k].planned, t))
                .unwrap();
            for _ in 0..2 {
                core.scan(&scan_msg_at(&p, k, k, t), t).unwrap();
                t += 0.1;
            }
            assert!(core.built().success);
        }
        let walls = |c: &NodeCore| c.tracker.as_built().walls(&p, &p.tolerance);
        let before = walls(&core);
        assert!(before.len() >= 2, "{} walls measured", before.len());
        drop(core);
        let c = super::super::read_node_log(&log).unwrap();
        let logged = (c.events.iter())
            .filter(|e| matches!(e, NodeEvent::Built { walls: Some(_), .. }))
            .count();
        assert!(logged >= 1);

        let core = NodeCore::new(&p, &log, true, "/scan").unwrap();
        assert_eq!(core.step(), p.tasks.len());
        // The same measurements taken in again, in the same order: the same
        // map, to the bit.
        assert_eq!(walls(&core), before);
        // Without the log's wall measurements the map would start empty.
        let fresh = NodeCore::new(&p, &dir.path().join("other.jsonl"), false, "/scan").unwrap();
        assert!(walls(&fresh).is_empty());
    }
}
