//! `track`: a pose at every scan of a driving robot, against the scene
//! standing when the scan was taken.
//!
//! Each scan: the odometry (or constant velocity) predicts the pose → the
//! per-scan estimator ([`PreparedScene::estimate`], the same as a station's)
//! measures it from the predicted pose → the measurement corrects the
//! prediction in information form ([`motion::MotionFilter`]), where it is
//! consistent with it.
//!
//! # Status per scan
//! - **OK**: the scan's pose, consistent with the track, corrected it.
//! - **WEAK**: the scan fixed only part of the pose (a corridor's length) or
//!   none of it (a blocked view): the rest is dead reckoning, with the
//!   covariance growing as the odometry's error does.
//! - **DEGRADED**: the scan's pose corrected the track, but the estimator
//!   distrusted part of the scan (a wall off the drawing left out).
//! - **LOST**: the scan does not fit the drawing at the track's pose, or its
//!   pose contradicts the track (a kidnapped robot), or the dead reckoning
//!   has grown past [`TrackParams::lost_sigma_m`]. The tracker then searches
//!   the whole reflector layout, and takes a new pose when two successive
//!   scans agree on it.
//!
//! # The walls as built
//! With `[tolerance] wall_mm` > 0 each scan estimates the walls in view with
//! the pose, against what the stations before measured of them
//! ([`AsBuiltMap`]). The map takes in one scan per station: the last OK scan
//! before the station's walls go up (the robot stands there), as `run` takes
//! the station's scan; the drive's other scans use it but do not add to it,
//! so the scans of one stop are not counted as independent stations. Walls
//! found off the drawing leave the later scenes.

pub mod motion;
mod output;
mod schedule;

pub use motion::{Motion, MotionFilter, OdometryModel};
pub use output::{ErrorSummary, TrackSummary, error_to_truth, read_tum, track_svg, tum_text};
pub use schedule::{STATION_STILL_S, SceneSchedule, odometry_station_times, odometry_stops};

use crate::geom::{Pose, PoseXYT};
use crate::lidar::Scan;
use crate::lidar::bag::OdomSample;
use crate::localize::walls::joint::MeasuredWall;
use crate::localize::walls::map::JointBelief;
use crate::pipeline::{PreparedScene, ScanEstimate, ScanStatus, StationParams, rows};
use crate::sequence::Project;
use crate::verify::AsBuiltMap;
use motion::{increment, unmeasured_directions};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The reason of a WEAK scan that fixed part of the pose.
const PARTIAL: &str = "the scan fixes only part of the pose; the rest is odometry";

/// How far off a start pose given by the plan or by hand may be: 1σ of
/// position (m) and heading (rad). The first scans refine it.
pub const START_SIGMA: (f64, f64) = (0.3, 5.0 * std::f64::consts::PI / 180.0);

/// The tracker's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackParams {
    /// The odometry's error model.
    pub odometry: OdometryModel,
    /// χ² gate (3 degrees of freedom) of a measurement against the track:
    /// beyond it the two contradict each other.
    pub gate: f64,
    /// Dead reckoning whose position σ exceeds this is LOST, metres.
    pub lost_sigma_m: f64,
    /// Walls just built are not judged by the scan check until the robot has
    /// moved this far from where they went up (they may not stand yet), metres.
    pub pending_walls_m: f64,
}

impl TrackParams {
    /// Defaults with the project's `[odometry]`.
    pub fn new(project: &Project) -> TrackParams {
        TrackParams {
            odometry: project.odometry,
            // χ²(3) at 1 - 1e-4: a measurement beyond it is not the same pose.
            gate: 21.1,
            lost_sigma_m: 0.5,
            pending_walls_m: 0.5,
        }
    }
}

/// Why a scan could not be tracked at all.
#[derive(Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TrackError {
    /// Scans must come in time order.
    #[error("time goes backwards: a scan at {now:.6} s after one at {previous:.6} s")]
    TimeBackwards {
        /// The previous scan's time, s.
        previous: f64,
        /// This scan's time, s.
        now: f64,
    },
    /// The scan does not match the lidar the task file describes.
    #[error(
        "the scan at {time:.6} s has {got} beams, but the task file's [lidar] gives {expected}: fix [lidar] (angular_resolution_deg, fov_deg, first_beam_deg)"
    )]
    BeamCount {
        /// Scan time, s.
        time: f64,
        /// Beams in the scan.
        got: usize,
        /// Beams of the lidar model.
        expected: usize,
    },
    /// A time that is not a number.
    #[error("the scan time {0} is not a finite number")]
    BadTime(f64),
}

/// One scan's pose, as `track` writes it (one line of `track.jsonl`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackPoint {
    /// Scan time, s.
    pub time: f64,
    /// The build step: the scene is the one standing before this task's
    /// station (its index; the task count once all are done).
    pub step: usize,
    /// The next station's task id (`None` after the last).
    pub task: Option<String>,
    /// The robot's pose, drawing frame (`None` when LOST without a pose).
    pub pose: Option<PoseXYT>,
    /// Covariance of (x, y, θ), row-major.
    pub covariance: Option<[[f64; 3]; 3]>,
    /// OK, WEAK, DEGRADED or LOST.
    pub status: ScanStatus,
    /// Why the status is not OK.
    pub reasons: Vec<String>,
    /// Reflectors the scan's pose used.
    pub reflectors: Vec<String>,
    /// Walls the scan's pose used.
    pub walls: Vec<String>,
    /// Whether odometry predicted the pose (else constant velocity).
    pub odometry: bool,
    /// Time of this scan's step, ms.
    pub time_ms: f64,
}

/// A candidate pose while LOST: one scan's estimate, and the odometry there.
#[derive(Clone, Debug)]
struct Candidate {
    pose: Pose,
    covariance: Matrix3<f64>,
    odom: Option<Pose>,
    time: f64,
}

/// Follows a driving robot scan by scan. Feed it scans in time order with
/// [`Tracker::step`].
pub struct Tracker<'p> {
    project: &'p Project,
    params: TrackParams,
    station: StationParams,
    filter: MotionFilter,
    /// The scene step prepared, and its scene.
    prepared: Option<(usize, PreparedScene)>,
    /// Where the robot stood when the prepared scene's unjudged walls went up.
    pending_at: Option<Pose>,
    lost: bool,
    candidate: Option<Candidate>,
    last: Option<(f64, Option<Pose>)>,
    /// Velocity in the robot frame (per second), for constant velocity.
    velocity: Vector3<f64>,
    /// What the stations passed measured of the walls.
    as_built: AsBuiltMap,
    /// The latest OK scan's measurement of the walls in view, taken into
    /// `as_built` when the build moves on.
    measured: Option<(Vec<MeasuredWall>, Option<JointBelief>)>,
}

/// What one station measured of the walls, as the tracker takes it into its
/// map: a node logs it with each `built`, so that a restart rebuilds the map
/// by taking the same measurements in, in the same order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StationWalls {
    /// The station (or task) it was measured at.
    pub station: String,
    /// Each wall in view.
    pub measured: Vec<MeasuredWall>,
    /// Their joint posterior.
    pub joint: Option<JointBelief>,
}

impl<'p> Tracker<'p> {
    /// A tracker starting at `initial` (σ `initial_sigma` (m, rad)); the
    /// first scan refines it, from the whole reflector layout when in view.
    pub fn new(
        project: &'p Project,
        params: TrackParams,
        initial: &Pose,
        initial_sigma: (f64, f64),
    ) -> Tracker<'p> {
        let (sp, sth) = initial_sigma;
        let cov = Matrix3::from_diagonal(&Vector3::new(sp * sp, sp * sp, sth * sth));
        Tracker {
            project,
            station: StationParams::new(&project.lidar, &project.tolerance),
            filter: MotionFilter::new(initial, &cov, &params.odometry),
            params,
            prepared: None,
            pending_at: None,
            lost: true,
            candidate: None,
            last: None,
            velocity: Vector3::zeros(),
            as_built: AsBuiltMap::default(),
            measured: None,
        }
    }

    /// Starts the track afresh at `initial` (σ `initial_sigma`), as
    /// [`Tracker::new`] does, keeping what the stations measured of the walls:
    /// an operator's initial pose moves the robot, not the building.
    pub fn restart(&mut self, initial: &Pose, initial_sigma: (f64, f64)) {
        let (sp, sth) = initial_sigma;
        let cov = Matrix3::from_diagonal(&Vector3::new(sp * sp, sp * sp, sth * sth));
        self.filter = MotionFilter::new(initial, &cov, &self.params.odometry);
        self.pending_at = None;
        self.lost = true;
        self.candidate = None;
        self.last = None;
        self.velocity = Vector3::zeros();
    }

    /// What the stations passed so far measured of the walls (empty when the
    /// walls are taken as drawn).
    pub fn as_built(&self) -> &AsBuiltMap {
        &self.as_built
    }

    /// Takes the last station's measurement of the walls into the map (at
    /// the end of a drive; a later build step does it by itself).
    pub fn finish(&mut self) {
        let current = self.prepared.as_ref().map(|(s, _)| *s);
        if let Some(c) = current {
            self.take_in_measured(c);
        }
    }

    /// The latest OK scan's wall measurement, made at the station of build
    /// step `step`, into the map; the next scans localize with it.
    fn take_in_measured(&mut self, step: usize) -> Option<StationWalls> {
        let (measured, joint) = self.measured.take()?;
        let w = StationWalls {
            station: self.station_name(step),
            measured,
            joint,
        };
        self.restore_station(&w);
        Some(w)
    }

    /// The measurement the tracker will take into its map when the build
    /// moves on from the current step (the last OK scan's), without taking
    /// it in.
    pub fn pending_station(&self) -> Option<StationWalls> {
        let step = self.prepared.as_ref()?.0;
        let (measured, joint) = self.measured.as_ref()?;
        Some(StationWalls {
            station: self.station_name(step),
            measured: measured.clone(),
            joint: joint.clone(),
        })
    }

    /// Takes the pending measurement into the map now (a node's `built`);
    /// returns it.
    pub fn take_in_station(&mut self) -> Option<StationWalls> {
        let step = self.prepared.as_ref()?.0;
        self.take_in_measured(step)
    }

    /// Takes a station's measurement (a logged one, on a restart) into the map.
    pub fn restore_station(&mut self, w: &StationWalls) {
        let tol = &self.project.tolerance;
        self.as_built
            .update(&w.station, &w.measured, w.joint.as_ref(), tol);
        self.station.beliefs = std::sync::Arc::clone(self.as_built.map());
    }

    /// The name the map records a measurement at build step `step` under.
    fn station_name(&self, step: usize) -> String {
        (self.project.tasks.get(step))
            .map(|t| t.station.clone().unwrap_or_else(|| t.id.clone()))
            .unwrap_or_else(|| "end".into())
    }

    /// The filter: the pose (the last one kept while LOST) and the
    /// odometry's biases.
    pub fn filter(&self) -> &MotionFilter {
        &self.filter
    }

    /// Tracks one scan taken at `time` (s) with the scene of build `step`
    /// standing (see [`SceneSchedule`]), `odom` the odometry pose then (its
    /// own frame; `None` without odometry).
    pub fn step(
        &mut self,
        time: f64,
        scan: &Scan,
        odom: Option<&Pose>,
        step: usize,
    ) -> Result<TrackPoint, TrackError> {
        let t0 = Instant::now();
        self.validate(time, scan)?;
        self.prepare(step);
        let used_odometry = self.predict(time, odom);
        let (_, scene) = self.prepared.as_ref().expect("prepared above");
        let lidar = &self.project.lidar;
        let prior = self.filter.pose();
        // Around the prediction first (its reflector association falls back
        // to the global search itself when the gated one explains too little);
        // lost and without a pose there, the whole reflector layout.
        let mut est = scene.estimate(scan, &prior, lidar, &self.station);
        if self.lost && est.estimate.is_none() {
            est = scene.estimate_from(scan, &prior, false, lidar, &self.station);
        }
        let (status, reasons) = self.correct(&est, time, odom);
        self.update_pending();
        let mut point = self.point(time, step, status, reasons, &est, used_odometry);
        // Moved, not copied: the point is made and the estimate is done with.
        if status == ScanStatus::Ok && !est.walls_measured.is_empty() {
            self.measured = Some((
                std::mem::take(&mut est.walls_measured),
                est.walls_joint.take(),
            ));
        }
        point.time_ms = t0.elapsed().as_secs_f64() * 1000.0;
        Ok(point)
    }

    fn validate(&self, time: f64, scan: &Scan) -> Result<(), TrackError> {
        if !time.is_finite() {
            return Err(TrackError::BadTime(time));
        }
        if let Some((previous, _)) = self.last
            && time < previous
        {
            return Err(TrackError::TimeBackwards {
                previous,
                now: time,
            });
        }
        let expected = self.project.lidar.beam_count();
        if scan.len() != expected {
            return Err(TrackError::BeamCount {
                time,
                got: scan.len(),
                expected,
            });
        }
        Ok(())
    }

    /// The scene of `step` prepared, with the walls built since the last
    /// step unjudged (they may not stand yet).
    fn prepare(&mut self, step: usize) {
        let current = self.prepared.as_ref().map(|(s, _)| *s);
        if current == Some(step) {
            return;
        }
        if let Some(c) = current {
            self.take_in_measured(c);
        }
        let mut scene = PreparedScene::new(
            &self.project.scene_at(step.min(self.project.tasks.len())),
            &self.as_built.left_out(),
            &self.station,
        );
        // Entering a later step: the walls of the tasks in between went up here.
        if let Some(c) = current.filter(|&c| step > c) {
            let ids: Vec<String> = (c..step)
                .flat_map(|k| self.project.tasks[k].build.iter())
                .map(|&w| self.project.plan.walls[w].id.clone())
                .collect();
            scene.set_unjudged(ids);
            self.pending_at = Some(self.filter.pose());
        }
        self.prepared = Some((step, scene));
    }

    /// Judges the walls just built once the robot has moved away from where
    /// they went up.
    fn update_pending(&mut self) {
        if let (Some(at), Some((_, scene))) = (&self.pending_at, &mut self.prepared)
            && (self.filter.pose().translation.vector - at.translation.vector).norm()
                > self.params.pending_walls_m
        {
            scene.set_unjudged(Vec::new());
            self.pending_at = None;
        }
    }

    /// The prediction to `time`; true when odometry drove it.
    fn predict(&mut self, time: f64, odom: Option<&Pose>) -> bool {
        let Some((t_prev, odom_prev)) = self.last.replace((time, odom.copied())) else {
            return odom.is_some();
        };
        let dt = time - t_prev;
        let motion = match (odom_prev, odom) {
            (Some(a), Some(b)) => Motion::Odometry(increment(&a, b)),
            _ => Motion::ConstantVelocity(self.velocity),
        };
        let model = self.params.odometry;
        self.filter.predict(&motion, dt, &model);
        if let Motion::Odometry(u) = motion
            && dt > 0.0
        {
            self.velocity = u / dt;
        }
        matches!(motion, Motion::Odometry(_))
    }

    /// Folds the scan's estimate into the track; the status and its reasons.
    fn correct(
        &mut self,
        est: &ScanEstimate,
        time: f64,
        odom: Option<&Pose>,
    ) -> (ScanStatus, Vec<String>) {
        let mut reasons = est.concerns.clone();
        let Some(z) = &est.estimate else {
            return self.no_fix(est, reasons);
        };
        let d2 = self.filter.distance2(&z.pose, &z.covariance);
        if d2 > self.params.gate && self.contradicts(&z.pose) {
            return self.relocalize(z, d2, time, odom, reasons);
        }
        // Outside the gate by less than the placement tolerance: the scan's
        // covariance was too small (innovations have heavier tails than χ²);
        // down-weight it to the gate rather than trust or drop it.
        let inflate = (d2 / self.params.gate).max(1.0);
        self.filter.update(&z.pose, &(z.covariance * inflate));
        self.lost = false;
        self.candidate = None;
        let partial = unmeasured_directions(&z.covariance) > 0;
        let status = match est.status {
            ScanStatus::Ok if partial => ScanStatus::Weak,
            ScanStatus::Ok => ScanStatus::Ok,
            // The odometry carries what the walls leave unconstrained.
            ScanStatus::Degraded if partial && only_unconstrained(&reasons) => {
                reasons = vec![PARTIAL.into()];
                ScanStatus::Weak
            }
            other => other,
        };
        if status == ScanStatus::Weak && reasons.is_empty() {
            reasons.push(PARTIAL.into());
        }
        (status, reasons)
    }

    /// Whether a scan's pose outside the gate is also far from the track in
    /// absolute terms: beyond the placement tolerance in position or heading.
    fn contradicts(&self, z: &Pose) -> bool {
        let tol = &self.project.tolerance;
        let p = self.filter.pose();
        let dp = (z.translation.vector - p.translation.vector).norm();
        let dth = crate::geom::wrap_angle(z.rotation.angle() - p.rotation.angle()).abs();
        self.lost || dp > tol.position_mm / 1000.0 || dth > tol.heading_deg.to_radians()
    }

    /// No pose from the scan: dead reckoning, WEAK until it is too uncertain.
    fn no_fix(
        &mut self,
        est: &ScanEstimate,
        mut reasons: Vec<String>,
    ) -> (ScanStatus, Vec<String>) {
        if est.misfit.is_some() {
            // The scan does not fit the drawing at the track's pose.
            self.lost = true;
        }
        let c = self.filter.pose_covariance();
        let sigma = (c[(0, 0)] + c[(1, 1)]).sqrt();
        if sigma > self.params.lost_sigma_m {
            self.lost = true;
            reasons.push(format!(
                "dead reckoning σ {:.0} mm exceeds {:.0} mm",
                sigma * 1000.0,
                self.params.lost_sigma_m * 1000.0
            ));
        }
        if self.lost {
            (ScanStatus::Lost, reasons)
        } else {
            reasons.insert(0, "no pose from this scan: dead reckoning".into());
            (ScanStatus::Weak, reasons)
        }
    }

    /// A scan's pose that the track cannot take as it is: LOST, and a new
    /// pose once two successive scans agree on one.
    fn relocalize(
        &mut self,
        z: &crate::localize::fusion::PoseEstimate,
        d2: f64,
        time: f64,
        odom: Option<&Pose>,
        mut reasons: Vec<String>,
    ) -> (ScanStatus, Vec<String>) {
        let agrees = self.candidate.as_ref().is_some_and(|c| {
            let mut f = MotionFilter::new(&c.pose, &c.covariance, &self.params.odometry);
            let motion = match (&c.odom, odom) {
                (Some(a), Some(b)) => Motion::Odometry(increment(a, b)),
                _ => Motion::ConstantVelocity(Vector3::zeros()),
            };
            f.predict(&motion, time - c.time, &self.params.odometry);
            f.distance2(&z.pose, &z.covariance) <= self.params.gate
        });
        // A new pose only from a scan that fixes all of it.
        let whole = unmeasured_directions(&z.covariance) == 0;
        if agrees && whole {
            self.filter = MotionFilter::new(&z.pose, &z.covariance, &self.params.odometry);
            self.lost = false;
            self.candidate = None;
            return (ScanStatus::Ok, reasons);
        }
        if !self.lost {
            reasons.insert(
                0,
                format!("the scan's pose contradicts the track (χ² {d2:.0}): kidnapped, or a wrong match?"),
            );
        } else {
            reasons.insert(
                0,
                "re-localizing: waiting for a second scan to agree".into(),
            );
        }
        self.lost = true;
        self.candidate = Some(Candidate {
            pose: z.pose,
            covariance: z.covariance,
            odom: odom.copied(),
            time,
        });
        (ScanStatus::Lost, reasons)
    }

    fn point(
        &self,
        time: f64,
        step: usize,
        status: ScanStatus,
        reasons: Vec<String>,
        est: &ScanEstimate,
        odometry: bool,
    ) -> TrackPoint {
        let tasks = &self.project.tasks;
        let filter = (status != ScanStatus::Lost).then_some(&self.filter);
        TrackPoint {
            time,
            step,
            task: tasks.get(step).map(|t| t.id.clone()),
            pose: filter.map(|f| PoseXYT::from(&f.pose())),
            covariance: filter.map(|f| rows(&f.pose_covariance())),
            status,
            reasons,
            reflectors: est.reflectors_used.clone(),
            walls: est.walls_used.clone(),
            odometry,
            time_ms: 0.0,
        }
    }
}

/// True when every concern is about a direction the walls leave open.
fn only_unconstrained(reasons: &[String]) -> bool {
    !reasons.is_empty() && reasons.iter().all(|r| r.contains("unconstrained"))
}

/// The odometry pose at `time`, interpolated between the two samples around
/// it (`samples` sorted by stamp); `None` outside them (beyond 0.5 s of
/// either end, or across a gap longer than 1 s: no odometry then).
pub fn odometry_at(samples: &[OdomSample], time: f64) -> Option<Pose> {
    const EDGE_S: f64 = 0.5;
    const GAP_S: f64 = 1.0;
    let i = samples.partition_point(|s| s.stamp < time);
    let (a, b) = match (i.checked_sub(1).map(|j| &samples[j]), samples.get(i)) {
        (Some(a), Some(b)) => (a, b),
        (Some(a), None) => return (time - a.stamp <= EDGE_S).then_some(a.pose),
        (None, Some(b)) => return (b.stamp - time <= EDGE_S).then_some(b.pose),
        (None, None) => return None,
    };
    let span = b.stamp - a.stamp;
    if span > GAP_S {
        return None;
    }
    let f = if span > 0.0 {
        (time - a.stamp) / span
    } else {
        1.0
    };
    let u = increment(&a.pose, &b.pose) * f;
    Some(a.pose * crate::geom::pose(u.x, u.y, u.z))
}

/// Tracks `scans` (time order) with `odometry` (when there is any) through
/// the build `schedule`, calling `each` with every point as it is made.
pub fn track_scans(
    tracker: &mut Tracker,
    scans: impl IntoIterator<Item = (f64, Scan)>,
    odometry: Option<&[OdomSample]>,
    schedule: &SceneSchedule,
    mut each: impl FnMut(&TrackPoint),
) -> Result<Vec<TrackPoint>, TrackError> {
    let mut out = Vec::new();
    for (t, scan) in scans {
        let odom = odometry.and_then(|o| odometry_at(o, t));
        let p = tracker.step(t, &scan, odom.as_ref(), schedule.step_at(t))?;
        each(&p);
        out.push(p);
    }
    tracker.finish();
    Ok(out)
}
