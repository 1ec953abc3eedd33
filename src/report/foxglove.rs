//! `run.mcap`: a run as Foxglove opens it — the drawing in its build state,
//! each station's scan, pose, covariance ellipse, plan and verdict — written
//! with the official Foxglove SDK (its well-known protobuf schemas and its
//! MCAP writer; issue 21).
//!
//! Channels (all protobuf):
//!
//! | topic | schema | messages |
//! |---|---|---|
//! | `/drawing` | `foxglove.SceneUpdate` | one per station (what changed of the build state while the robot localizes there, and the walls it measured at their measured pose: `walls/measured`) and one after the last (a snapshot: everything built, and every wall as built: `walls/as-built` within tolerance, `walls/as-built-beyond` beyond); entities by id, the first message a snapshot ([`drawing`]) |
//! | `/scan` | `foxglove.LaserScan` (frame `laser`) | one per station whose scan the source gives again |
//! | `/tf` | `foxglove.FrameTransforms` | one per station: `map → base_link` (the estimate; the planned pose when LOST) and `base_link → laser` (`[lidar] mount`) |
//! | `/pose` | `foxglove.PoseInFrame` (frame `map`) | one per station with an estimate |
//! | `/pose_covariance` | `foxglove.SceneUpdate` | one per station: the 3σ ellipse of the x–y covariance, or its deletion when there is none |
//! | `/verdict` | `foxglove.Log` | one per station: INFO for PASS, WARNING for DEGRADED and FAIL, ERROR for LOST, with the reasons |
//! | `/plan` | `foxglove.PoseInFrame` (frame `map`) | one per station: the planned pose |
//!
//! Time: a scan's own stamp when it has one (bags), else a clock that starts
//! at 0 and advances 1 s per station (simulated runs, CSV scans); never
//! decreasing.

use super::RunReport;
use crate::geom::PoseXYT;
use crate::lidar::{Mount, Scan};
use crate::pipeline::{ScanStatus, StationRecord};
use crate::plan::Geometry;
use crate::sequence::Project;
use crate::track::TrackPoint;
use crate::verify::Verdict;
use foxglove::messages::{
    Color, FrameTransform, FrameTransforms, LaserScan, LinePrimitive, Log, Point3, Pose,
    PoseInFrame, Quaternion, SceneEntity, SceneEntityDeletion, SceneUpdate, Timestamp, Vector3,
    line_primitive, log, scene_entity_deletion,
};
use foxglove::{Channel, Context, McapWriter};
use std::collections::BTreeSet;
use std::io::{Seek, Write};
use std::sync::Arc;

mod drawing;
pub(crate) use drawing::{DrawingAt, DrawingStream};

/// The drawing frame.
pub const MAP_FRAME: &str = "map";
/// The robot.
pub const BASE_FRAME: &str = "base_link";
/// The lidar (mounted at the robot's origin).
pub const LASER_FRAME: &str = "laser";

/// Seconds between stations when the scans carry no stamps.
const STATION_PERIOD_S: f64 = 1.0;
/// Height the walls and reflectors are drawn with, metres.
const REFLECTOR_HEIGHT_M: f64 = 1.0;
/// The covariance ellipse is drawn at this many standard deviations.
const ELLIPSE_SIGMA: f64 = 3.0;
/// Points on the ellipse.
const ELLIPSE_POINTS: usize = 72;

const STANDING: Color = rgb(0.84, 0.15, 0.16);
const BUILDING: Color = rgb(0.17, 0.63, 0.17);
const NOT_YET: Color = rgb(0.73, 0.73, 0.73);
const OFF_PLAN: Color = rgb(1.0, 0.5, 0.05);
const FIXED: Color = rgb(0.33, 0.33, 0.33);
/// A wall at its measured pose (within tolerance) ...
const AS_BUILT: Color = rgb(0.1, 0.56, 0.23);
/// ... and beyond it.
const AS_BUILT_BEYOND: Color = rgb(0.84, 0.15, 0.16);
const USED: Color = rgb(0.1, 0.1, 0.1);
const PREDICTED: Color = rgb(0.45, 0.45, 0.9);
const HIDDEN: Color = rgb(0.85, 0.85, 0.95);
const PLANNED: Color = rgb(0.17, 0.63, 0.17);
const STATION: Color = rgb(0.5, 0.5, 0.5);
const ELLIPSE: Color = rgb(0.12, 0.47, 0.71);

const fn rgb(r: f64, g: f64, b: f64) -> Color {
    Color { r, g, b, a: 1.0 }
}

/// Writing the MCAP failed.
#[derive(Debug, thiserror::Error)]
#[error("writing the Foxglove MCAP: {0}")]
pub struct McapError(#[from] foxglove::FoxgloveError);

/// How many messages each channel got.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct McapCounts {
    /// `/drawing`.
    pub drawing: usize,
    /// `/scan`.
    pub scan: usize,
    /// `/tf`.
    pub tf: usize,
    /// `/pose`.
    pub pose: usize,
    /// `/pose_covariance`.
    pub pose_covariance: usize,
    /// `/verdict`.
    pub verdict: usize,
    /// `/plan`.
    pub plan: usize,
}

/// The channels of a run as Foxglove shows it, on one SDK [`Context`]: the
/// MCAP writers' (a context with an [`McapWriter`]) and the node's live view
/// (a context with the WebSocket server, `crate::node::live`) log the same
/// topics with the same schemas.
pub(crate) struct Channels {
    pub(crate) drawing: Channel<SceneUpdate>,
    pub(crate) scan: Channel<LaserScan>,
    pub(crate) tf: Channel<FrameTransforms>,
    pub(crate) pose: Channel<PoseInFrame>,
    pub(crate) covariance: Channel<SceneUpdate>,
    pub(crate) verdict: Channel<Log>,
    pub(crate) plan: Channel<PoseInFrame>,
}

impl Channels {
    pub(crate) fn new(ctx: &Arc<Context>) -> Channels {
        Channels {
            drawing: ctx.channel_builder("/drawing").build(),
            scan: ctx.channel_builder("/scan").build(),
            tf: ctx.channel_builder("/tf").build(),
            pose: ctx.channel_builder("/pose").build(),
            covariance: ctx.channel_builder("/pose_covariance").build(),
            verdict: ctx.channel_builder("/verdict").build(),
            plan: ctx.channel_builder("/plan").build(),
        }
    }
}

/// Writes the MCAP of `report` (a run of `project`) to `writer` and returns
/// it, with the message counts. `scan_at(k)` gives station k's scan again (a
/// run keeps none of them); `None` leaves that station without a `/scan`.
pub fn write_mcap<W: Write + Seek + Send + 'static>(
    writer: W,
    project: &Project,
    report: &RunReport,
    scan_at: &dyn Fn(usize) -> Option<Scan>,
) -> Result<(W, McapCounts), McapError> {
    let mut mcap = RunMcap::create(writer, project)?;
    for r in &report.stations {
        mcap.station(project, r, scan_at(r.index).as_ref());
    }
    mcap.finish(project, &report.as_built)
}

/// A run's MCAP written station by station as the run steps (what
/// [`write_mcap`] writes, without fetching each scan again afterwards).
pub struct RunMcap<W: Write + Seek + Send + 'static> {
    /// The channels hold it weakly: it lives here. A context of its own:
    /// nothing else logged in this process ends up in the file.
    _ctx: Arc<Context>,
    ch: Channels,
    handle: foxglove::McapWriterHandle<W>,
    n: McapCounts,
    clock: Option<f64>,
    flagged: BTreeSet<String>,
    drawing: DrawingStream,
    last: Option<usize>,
}

impl<W: Write + Seek + Send + 'static> RunMcap<W> {
    /// Starts the MCAP of a run of `project` on `writer`.
    pub fn create(writer: W, project: &Project) -> Result<RunMcap<W>, McapError> {
        let ctx = Context::new();
        let ch = Channels::new(&ctx);
        let handle = McapWriter::new().context(&ctx).create(writer)?;
        Ok(RunMcap {
            _ctx: ctx,
            ch,
            handle,
            n: McapCounts::default(),
            clock: None,
            flagged: BTreeSet::new(),
            drawing: DrawingStream::new(project),
            last: None,
        })
    }

    /// Logs station `r` (the next in sequence order) with its scan, when
    /// known.
    pub fn station(&mut self, project: &Project, r: &StationRecord, scan: Option<&Scan>) {
        let (ch, n) = (&self.ch, &mut self.n);
        let t = match (self.clock, scan.and_then(|s| s.stamp)) {
            (prev, Some(s)) if s.is_finite() => prev.map_or(s, |p| s.max(p)),
            (Some(p), _) => p + STATION_PERIOD_S,
            (None, _) => 0.0,
        };
        self.clock = Some(t);
        self.last = Some(r.index);
        let ts = Timestamp::saturating_from_epoch_secs_f64(t);
        (self.flagged).extend(r.walls_excluded.iter().map(|e| e.id.clone()));

        let excluded: BTreeSet<&str> = r.walls_excluded.iter().map(|e| e.id.as_str()).collect();
        let at = DrawingAt {
            k: r.index,
            record: Some(r),
            off_plan: &excluded,
            as_built: &[],
        };
        let update = self.drawing.update(project, &at, false, ts);
        ch.drawing.log_with_time(&update, ts);
        n.drawing += 1;

        if let Some(s) = scan {
            ch.scan.log_with_time(&laser_scan(s, ts), ts);
            n.scan += 1;
        }

        let base = r.estimate.unwrap_or(r.planned);
        ch.tf
            .log_with_time(&robot_frames(&base, &project.lidar.mount, ts), ts);
        n.tf += 1;

        if let Some(e) = &r.estimate {
            ch.pose.log_with_time(&pose_in_map(e, ts), ts);
            n.pose += 1;
        }
        ch.covariance.log_with_time(&covariance(r, ts), ts);
        n.pose_covariance += 1;
        ch.verdict.log_with_time(&verdict(r, ts), ts);
        n.verdict += 1;
        ch.plan.log_with_time(&pose_in_map(&r.planned, ts), ts);
        n.plan += 1;
    }

    /// Logs the site after the last station's walls are built (a snapshot,
    /// with the walls `as_built`), closes the file and returns the writer
    /// with the message counts.
    pub fn finish(
        mut self,
        project: &Project,
        as_built: &[crate::verify::AsBuiltWall],
    ) -> Result<(W, McapCounts), McapError> {
        if let Some(last) = self.last {
            let t = self.clock.unwrap_or(0.0) + STATION_PERIOD_S;
            let ts = Timestamp::saturating_from_epoch_secs_f64(t);
            let excluded: BTreeSet<&str> = self.flagged.iter().map(String::as_str).collect();
            let at = DrawingAt {
                k: last + 1,
                record: None,
                off_plan: &excluded,
                as_built,
            };
            // A snapshot: a viewer that seeks to the end sees the whole site.
            let update = self.drawing.update(project, &at, true, ts);
            self.ch.drawing.log_with_time(&update, ts);
            self.n.drawing += 1;
        }
        let writer = self.handle.close()?;
        Ok((writer, self.n))
    }
}

/// How many messages each channel of a track's MCAP got.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TrackMcapCounts {
    /// `/drawing`: one per build step the drive passes through.
    pub drawing: usize,
    /// `/scan`.
    pub scan: usize,
    /// `/tf`, `/pose` and `/pose_covariance`: one per scan with a pose.
    pub pose: usize,
    /// `/status`: one per change of status.
    pub status: usize,
}

/// Writes the MCAP of a tracked drive: the drawing at each build step, every
/// scan, and per scan with a pose `map → base_link → laser`, the pose and
/// its 3σ ellipse; `/status` (`foxglove.Log`) when the status changes.
/// `scan_at(i)` gives scan i of `points` again (`None`: no `/scan`).
pub fn write_track_mcap<W: Write + Seek + Send + 'static>(
    writer: W,
    project: &Project,
    points: &[TrackPoint],
    scan_at: &dyn Fn(usize) -> Option<Scan>,
) -> Result<(W, TrackMcapCounts), McapError> {
    let ctx = Context::new();
    let ch = Channels::new(&ctx);
    let status: Channel<Log> = ctx.channel_builder("/status").build();
    let handle = McapWriter::new().context(&ctx).create(writer)?;
    let mut n = TrackMcapCounts::default();
    let (mut step, mut last_status) = (None, None);
    let mut stream = DrawingStream::new(project);
    let none = BTreeSet::new();
    for (i, p) in points.iter().enumerate() {
        let ts = Timestamp::saturating_from_epoch_secs_f64(p.time);
        if step != Some(p.step) {
            step = Some(p.step);
            let at = DrawingAt {
                k: p.step,
                record: None,
                off_plan: &none,
                as_built: &[],
            };
            let update = stream.update(project, &at, false, ts);
            ch.drawing.log_with_time(&update, ts);
            n.drawing += 1;
        }
        if let Some(s) = scan_at(i) {
            ch.scan.log_with_time(&laser_scan(&s, ts), ts);
            n.scan += 1;
        }
        if let Some(q) = &p.pose {
            ch.tf
                .log_with_time(&robot_frames(q, &project.lidar.mount, ts), ts);
            ch.pose.log_with_time(&pose_in_map(q, ts), ts);
            ch.covariance
                .log_with_time(&covariance_of(Some(q), p.covariance.as_ref(), ts), ts);
            n.pose += 1;
        }
        if last_status != Some(p.status) {
            last_status = Some(p.status);
            let level = match p.status {
                ScanStatus::Ok => log::Level::Info,
                ScanStatus::Weak | ScanStatus::Degraded => log::Level::Warning,
                ScanStatus::Lost => log::Level::Error,
            };
            let mut message = p.status.name().to_string();
            if !p.reasons.is_empty() {
                message = format!("{message}: {}", p.reasons.join("; "));
            }
            status.log_with_time(
                &Log {
                    timestamp: Some(ts),
                    level: level as i32,
                    message,
                    name: "plansight track".into(),
                    ..Default::default()
                },
                ts,
            );
            n.status += 1;
        }
    }
    let writer = handle.close()?;
    Ok((writer, n))
}

/// `map → base_link` at pose `q` and `base_link → laser` (the lidar's `mount`).
pub(crate) fn robot_frames(q: &PoseXYT, mount: &Mount, ts: Timestamp) -> FrameTransforms {
    FrameTransforms {
        transforms: vec![
            FrameTransform {
                timestamp: Some(ts),
                parent_frame_id: MAP_FRAME.into(),
                child_frame_id: BASE_FRAME.into(),
                translation: Some(v3(q.x, q.y, 0.0)),
                rotation: Some(yaw(q.theta)),
            },
            FrameTransform {
                timestamp: Some(ts),
                parent_frame_id: BASE_FRAME.into(),
                child_frame_id: LASER_FRAME.into(),
                translation: Some(v3(mount.x_m, mount.y_m, 0.0)),
                rotation: Some(yaw(mount.heading_deg.to_radians())),
            },
        ],
    }
}

fn v3(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

fn p3(x: f64, y: f64, z: f64) -> Point3 {
    Point3 { x, y, z }
}

/// The rotation by `theta` about +z.
fn yaw(theta: f64) -> Quaternion {
    let (s, c) = (theta / 2.0).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

fn pose(p: &PoseXYT, z: f64) -> Pose {
    Pose {
        position: Some(v3(p.x, p.y, z)),
        orientation: Some(yaw(p.theta)),
    }
}

pub(crate) fn pose_in_map(p: &PoseXYT, ts: Timestamp) -> PoseInFrame {
    PoseInFrame {
        timestamp: Some(ts),
        frame_id: MAP_FRAME.into(),
        pose: Some(pose(p, 0.0)),
    }
}

fn identity() -> Pose {
    pose(
        &PoseXYT {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        },
        0.0,
    )
}

fn entity(id: &str, ts: Timestamp) -> SceneEntity {
    SceneEntity {
        timestamp: Some(ts),
        frame_id: MAP_FRAME.into(),
        id: id.into(),
        ..Default::default()
    }
}

/// Line segments (pairs of points) of a drawing outline.
fn segments(g: &Geometry, out: &mut Vec<Point3>) {
    match g {
        Geometry::Polyline { points, closed } => {
            for w in points.windows(2) {
                out.push(p3(w[0].x, w[0].y, 0.0));
                out.push(p3(w[1].x, w[1].y, 0.0));
            }
            if *closed && points.len() > 2 {
                let (a, b) = (points[points.len() - 1], points[0]);
                out.push(p3(a.x, a.y, 0.0));
                out.push(p3(b.x, b.y, 0.0));
            }
        }
        Geometry::Circle { center, radius } => {
            let n = 32;
            for i in 0..n {
                for j in [i, i + 1] {
                    let a = std::f64::consts::TAU * j as f64 / n as f64;
                    out.push(p3(
                        center.x + radius * a.cos(),
                        center.y + radius * a.sin(),
                        0.0,
                    ));
                }
            }
        }
    }
}

fn lines_entity(id: &str, points: Vec<Point3>, colour: Color, ts: Timestamp) -> SceneEntity {
    SceneEntity {
        lines: vec![LinePrimitive {
            r#type: line_primitive::Type::LineList as i32,
            pose: Some(identity()),
            thickness: 3.0,
            scale_invariant: true,
            points,
            color: Some(colour),
            ..Default::default()
        }],
        ..entity(id, ts)
    }
}

/// The scan in the `laser` frame. Foxglove spreads the beams evenly from the
/// first angle to the last, as the scans plansight reads are.
pub(crate) fn laser_scan(s: &Scan, ts: Timestamp) -> LaserScan {
    let known = s.intensities.iter().any(|i| i.is_finite());
    LaserScan {
        timestamp: Some(ts),
        frame_id: LASER_FRAME.into(),
        pose: Some(identity()),
        start_angle: s.angles.first().copied().unwrap_or(0.0),
        end_angle: s.angles.last().copied().unwrap_or(0.0),
        ranges: s.ranges.clone(),
        intensities: if known {
            s.intensities.clone()
        } else {
            Vec::new()
        },
    }
}

/// The 3σ ellipse of the estimate's x–y covariance, or the deletion of the
/// previous one when the station has none.
fn covariance(r: &StationRecord, ts: Timestamp) -> SceneUpdate {
    covariance_of(r.estimate.as_ref(), r.covariance.as_ref(), ts)
}

/// The 3σ ellipse of pose `e` with covariance `c`, or the deletion of the
/// previous one.
pub(crate) fn covariance_of(
    e: Option<&PoseXYT>,
    c: Option<&[[f64; 3]; 3]>,
    ts: Timestamp,
) -> SceneUpdate {
    const ID: &str = "pose_covariance";
    let points = match (e, c) {
        (Some(e), Some(c)) => ellipse(e, c),
        _ => None,
    };
    match points {
        Some(points) => SceneUpdate {
            deletions: Vec::new(),
            entities: vec![SceneEntity {
                lines: vec![LinePrimitive {
                    r#type: line_primitive::Type::LineLoop as i32,
                    pose: Some(identity()),
                    thickness: 2.0,
                    scale_invariant: true,
                    points,
                    color: Some(ELLIPSE),
                    ..Default::default()
                }],
                ..entity(ID, ts)
            }],
        },
        None => SceneUpdate {
            deletions: vec![SceneEntityDeletion {
                timestamp: Some(ts),
                r#type: scene_entity_deletion::Type::MatchingId as i32,
                id: ID.into(),
            }],
            entities: Vec::new(),
        },
    }
}

/// Points of the [`ELLIPSE_SIGMA`] ellipse of `c`'s x–y block around `e`;
/// `None` when the block is not a finite covariance.
fn ellipse(e: &PoseXYT, c: &[[f64; 3]; 3]) -> Option<Vec<Point3>> {
    let (a, b, d) = (c[0][0], 0.5 * (c[0][1] + c[1][0]), c[1][1]);
    if ![a, b, d].iter().all(|v| v.is_finite()) {
        return None;
    }
    let mean = 0.5 * (a + d);
    let half = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let (l1, l2) = ((mean + half).max(0.0), (mean - half).max(0.0));
    let phi = 0.5 * (2.0 * b).atan2(a - d);
    let (r1, r2) = (ELLIPSE_SIGMA * l1.sqrt(), ELLIPSE_SIGMA * l2.sqrt());
    let (sp, cp) = phi.sin_cos();
    Some(
        (0..ELLIPSE_POINTS)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / ELLIPSE_POINTS as f64;
                let (u, v) = (r1 * t.cos(), r2 * t.sin());
                p3(e.x + cp * u - sp * v, e.y + sp * u + cp * v, 0.02)
            })
            .collect(),
    )
}

/// The verdict as a log line.
pub(crate) fn verdict(r: &StationRecord, ts: Timestamp) -> Log {
    let level = match r.verdict {
        Verdict::Pass => log::Level::Info,
        Verdict::Degraded | Verdict::Fail => log::Level::Warning,
        Verdict::Lost => log::Level::Error,
    };
    let mut message = format!(
        "task {} station {}: {}",
        r.task,
        r.station.as_deref().unwrap_or("-"),
        r.verdict.name()
    );
    if let Some(e) = r.error_to_plan {
        message.push_str(&format!(
            " ({:.1} mm, {:.3}° from plan)",
            e[0].hypot(e[1]) * 1000.0,
            e[2].to_degrees()
        ));
    }
    let why: Vec<String> = (r.reasons.iter().cloned())
        .chain(r.notes.iter().map(|n| format!("note: {n}")))
        .collect();
    if !why.is_empty() {
        message.push_str(" — ");
        message.push_str(&why.join("; "));
    }
    Log {
        timestamp: Some(ts),
        level: level as i32,
        message,
        name: "plansight".into(),
        file: String::new(),
        line: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_axes_follow_the_covariance() {
        let e = PoseXYT {
            x: 1.0,
            y: 2.0,
            theta: 0.0,
        };
        // σx = 0.02, σy = 0.01, uncorrelated: the 3σ ellipse spans ±0.06 in x.
        let c = [[4e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-6]];
        let pts = ellipse(&e, &c).unwrap();
        let max_x = pts.iter().map(|p| p.x - 1.0).fold(f64::MIN, f64::max);
        let max_y = pts.iter().map(|p| p.y - 2.0).fold(f64::MIN, f64::max);
        assert!((max_x - 0.06).abs() < 1e-9, "{max_x}");
        assert!((max_y - 0.03).abs() < 1e-4, "{max_y}");
        let bad = [[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(ellipse(&e, &bad).is_none());
    }

    #[test]
    fn yaw_is_a_unit_quaternion_about_z() {
        let q = yaw(std::f64::consts::FRAC_PI_2);
        assert!((q.z * q.z + q.w * q.w - 1.0).abs() < 1e-12);
        assert!((2.0 * q.z.atan2(q.w) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
