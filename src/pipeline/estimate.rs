//! The per-scan estimator: one scan, the scene standing when it was taken and
//! a prior pose in; the pose, its covariance, how far to trust it and what it
//! rests on out. `run`, `locate` and `eval` (through [`super::localize_station`])
//! all localize through [`estimate_scan`].
//!
//! reflector stage (Arti-Ref-M) → the drawing's model around the station →
//! gb-model from the reflector fix (else the prior) → information fusion with
//! the integrity check → the scan against the drawing at the estimate.
//!
//! # Robot and lidar frames (`[lidar] mount`)
//! A scan is polar about the lidar, so everything inside the estimator
//! localizes the *lidar* (`world_from_lidar`): the reflector stage, the wall
//! model's reach, gb-model, the fusion, the scan check. This module is the one
//! boundary: the prior (a robot pose) becomes the lidar's on the way in
//! ([`Mount::lidar_pose`](crate::lidar::Mount::lidar_pose)), and
//! [`ScanEstimate::estimate`] is converted back to the robot's reference point
//! (pose and covariance) on the way out. Every other pose in a
//! [`ScanEstimate`] (`lidar_estimate`, `fused`, `reflectors`,
//! `reflector_estimate`, `walls`, `wall_estimate`, `start`, `check`) stays in
//! the lidar's frame, because later code pairs it with the scan's points
//! (labelling the Gb points, the as-built wall deviations, the scan-to-scan
//! methods); convert one for a report with [`ScanEstimate::robot_estimate`] or
//! [`ScanEstimate::robot_pose`]. With a zero mount the two frames coincide and
//! nothing is converted.

use super::station::{OFF_PLAN_SIGMAS, StationParams};
use crate::geom::{Pose, Segment};
use crate::lidar::{LidarModel, Mount, Scan};
use crate::localize::fusion::PoseEstimate;
use crate::localize::icp::{Registration, WallModel, building_points};
use crate::localize::integrity::Evidence;
use crate::localize::walls::joint::{MeasuredWall, fit_jointly};
use crate::localize::walls::map::JointBelief;
use crate::localize::walls::{
    GB_MODEL_GATE_M, WallEstimate, WallFitError, fit_walls_robust, lidar_reach, walls_matched,
};
use crate::localize::{Excluded, Integrity, MethodStatus, ReflectorStage, fuse_with_integrity};
use crate::sequence::Scene;
use crate::verify::{ScanCheck, check_scan_with};
use crate::visibility::SceneCaster;
use serde::Serialize;
use std::borrow::Cow;
use std::sync::Arc;
use std::time::Instant;

/// Trust in a scan's pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum ScanStatus {
    /// A pose its sources agree on.
    Ok,
    /// A pose with a reason to distrust it (two reflectors, a weak direction,
    /// no convergence).
    Weak,
    /// A pose after excluding a source that contradicted the rest, or one the
    /// scan fits only in part: it cannot verify a placement.
    Degraded,
    /// No trustworthy pose.
    Lost,
}

impl ScanStatus {
    /// The upper-case name used in text and JSON.
    pub fn name(self) -> &'static str {
        match self {
            ScanStatus::Ok => "OK",
            ScanStatus::Weak => "WEAK",
            ScanStatus::Degraded => "DEGRADED",
            ScanStatus::Lost => "LOST",
        }
    }
}

/// Milliseconds each stage of [`estimate_scan`] took (wall clock).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Reflector extraction, association and trilateration.
    pub reflectors_ms: f64,
    /// The drawing's lookup grid around the station.
    pub model_ms: f64,
    /// gb-model, with its robust exclusions (not counting the grid).
    pub walls_ms: f64,
    /// The fusion and its integrity check.
    pub fusion_ms: f64,
    /// The scan against the drawing at the estimate.
    pub check_ms: f64,
}

impl StageTimes {
    /// gb-model's time: its grid and its registrations.
    pub fn gb_model_ms(&self) -> f64 {
        self.walls_ms + self.model_ms
    }

    /// The whole chain up to the fused pose.
    pub fn fused_ms(&self) -> f64 {
        self.reflectors_ms + self.gb_model_ms() + self.fusion_ms
    }
}

/// What [`estimate_scan`] makes of one scan.
#[derive(Debug)]
pub struct ScanEstimate {
    /// The robot's pose (its reference point, drawing frame) and covariance,
    /// when it can be trusted (`None`: LOST). The estimator's output; every
    /// other pose here is the lidar's.
    pub estimate: Option<PoseEstimate>,
    /// [`estimate`](Self::estimate) as the lidar's pose: what goes with the
    /// scan's points (the as-built check).
    pub lidar_estimate: Option<PoseEstimate>,
    /// The lidar's mount on the robot, for converting the lidar-frame fields.
    pub mount: Mount,
    /// OK, DEGRADED (with `concerns`) or LOST.
    pub status: ScanStatus,
    /// Why the pose is weaker than it should be, or why there is none.
    pub concerns: Vec<String>,
    /// The fused estimate before the scan check (lidar frame), and what the
    /// fusion left out.
    pub fused: Integrity,
    /// The fused method's own status (`failed` when the scan check refused it).
    pub fused_status: MethodStatus,
    /// Why the scan check refused the fused estimate, if it did.
    pub misfit: Option<String>,
    /// The scan against the drawing at the fused estimate (the lidar's pose).
    pub check: ScanCheck,
    /// The reflector stage (lidar frame: its fix is the lidar's pose, its
    /// detections are in the scan's frame).
    pub reflectors: ReflectorStage,
    /// The reflector fix as an estimate of the lidar's pose (`None` when there
    /// is none, or it is ambiguous).
    pub reflector_estimate: Option<PoseEstimate>,
    /// gb-model's registration (the lidar's pose), after the walls it left out.
    pub walls: Result<Registration, WallFitError>,
    /// gb-model's registration judged (lidar frame).
    pub wall_estimate: WallEstimate,
    /// The drawing's model of the scene around the station (its walls, and
    /// its fixed structures when matched), shared with the prepared scene.
    pub model: Arc<WallModel>,
    /// Reflectors in the estimate.
    pub reflectors_used: Vec<String>,
    /// Reflectors left out, and why.
    pub reflectors_excluded: Vec<Excluded>,
    /// Walls in the estimate.
    pub walls_used: Vec<String>,
    /// Walls left out at this scan, and why.
    pub walls_excluded: Vec<Excluded>,
    /// What the scan measured of the walls (and fixed structures) in view,
    /// at the final estimate, when the walls are estimated with the pose
    /// (`[tolerance] wall_mm` > 0).
    pub walls_measured: Vec<MeasuredWall>,
    /// Their joint posterior (the walls kept in the pose), for the map.
    pub walls_joint: Option<JointBelief>,
    /// The lidar pose the paper's methods start from: the reflector fix, else
    /// the prior.
    pub start: Pose,
    /// Time per stage.
    pub times: StageTimes,
}

fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let v = f();
    (v, t.elapsed().as_secs_f64() * 1000.0)
}

/// Localizes `scan` against `drawing` (the scene standing when it was taken),
/// leaving out the walls `off_plan` (found off the drawing earlier), from
/// `prior` (where the robot should be: the planned pose at a station; the
/// robot's reference point, as is the returned `estimate`).
///
/// The drawing's model is built around the prior (and the reflector fix) for
/// this one scan; many scans of one scene state go through [`PreparedScene`].
pub fn estimate_scan(
    drawing: &Scene,
    off_plan: &[String],
    scan: &Scan,
    prior: &Pose,
    lidar: &LidarModel,
    params: &StationParams,
) -> ScanEstimate {
    let caster = SceneCaster::new(drawing);
    estimate_scan_with(drawing, &caster, off_plan, scan, prior, lidar, params)
}

/// [`estimate_scan`] with the drawing's ray caster given (`caster` must be
/// `drawing`'s: the stations of one build state share it).
pub(super) fn estimate_scan_with(
    drawing: &Scene,
    caster: &SceneCaster,
    off_plan: &[String],
    scan: &Scan,
    prior: &Pose,
    lidar: &LidarModel,
    params: &StationParams,
) -> ScanEstimate {
    // The boundary: from here on, the lidar's pose.
    let prior = &lidar.lidar_pose(prior);
    let scene = standing(drawing, off_plan);
    let mut times = StageTimes::default();
    let (reflectors, t) = timed(|| ReflectorStage::run(scan, &scene.reflectors, prior, lidar));
    times.reflectors_ms = t;
    let fix = reflectors.estimate();

    // The drawing's model of this scene state, built once: it is gb-model's
    // first target and labels the paper's Gb points. Around the prior, and
    // around the reflector fix where it puts the robot elsewhere.
    let (model, t) = timed(|| {
        let mut reach = lidar_reach(prior, lidar);
        if let Some(e) = &fix {
            reach.merge(&lidar_reach(&e.pose, lidar));
        }
        let (fixed, gate) = (params.use_fixed, GB_MODEL_GATE_M);
        match &params.model_cells {
            Some(c) => WallModel::within_cached(&scene, fixed, &[], gate, Some(&reach), c),
            None => WallModel::within(&scene, fixed, &[], gate, Some(&reach)),
        }
    });
    times.model_ms = t;
    let state = SceneRef {
        drawing,
        off_plan,
        unjudged: &[],
        scene: &scene,
        model: Arc::new(model),
        caster,
    };
    state.estimate(scan, prior, lidar, params, reflectors, times)
}

/// The scene standing at one moment of the build, prepared once for the many
/// scans taken while it stands (a drive between stations): the drawing's
/// model over the whole scene and the scan check's ray caster. Its
/// [`estimate`](PreparedScene::estimate) is [`estimate_scan`] without the
/// per-scan build of either.
#[derive(Clone, Debug)]
pub struct PreparedScene {
    drawing: Scene,
    off_plan: Vec<String>,
    unjudged: Vec<String>,
    scene: Scene,
    model: Arc<WallModel>,
    caster: Arc<SceneCaster>,
}

impl PreparedScene {
    /// Prepares `drawing` (the scene standing) less the walls `off_plan`.
    pub fn new(drawing: &Scene, off_plan: &[String], params: &StationParams) -> PreparedScene {
        let scene = standing(drawing, off_plan).into_owned();
        let model = WallModel::new(&scene, params.use_fixed, &[], GB_MODEL_GATE_M);
        PreparedScene {
            drawing: drawing.clone(),
            off_plan: off_plan.to_vec(),
            unjudged: Vec::new(),
            scene,
            model: Arc::new(model),
            caster: Arc::new(SceneCaster::new(drawing)),
        }
    }

    /// Walls `ids` are matched but not judged by the scan check: walls just
    /// built, which may not stand yet (replaces the previous list).
    pub fn set_unjudged(&mut self, ids: Vec<String>) {
        self.unjudged = ids;
    }

    /// The scene standing, as drawn (off-plan walls included).
    pub fn drawing(&self) -> &Scene {
        &self.drawing
    }

    /// The walls left out as off the drawing.
    pub fn off_plan(&self) -> &[String] {
        &self.off_plan
    }

    /// Localizes `scan` from `prior` (a robot pose), as [`estimate_scan`] does.
    pub fn estimate(
        &self,
        scan: &Scan,
        prior: &Pose,
        lidar: &LidarModel,
        params: &StationParams,
    ) -> ScanEstimate {
        self.estimate_from(scan, prior, true, lidar, params)
    }

    /// [`estimate`](Self::estimate), with the reflectors associated around
    /// `prior` only when `gated`; else by the global search over the whole
    /// layout (re-localizing a lost robot). gb-model starts from the reflector
    /// fix, else from `prior`.
    pub fn estimate_from(
        &self,
        scan: &Scan,
        prior: &Pose,
        gated: bool,
        lidar: &LidarModel,
        params: &StationParams,
    ) -> ScanEstimate {
        // The boundary: from here on, the lidar's pose.
        let prior = &lidar.lidar_pose(prior);
        let mut times = StageTimes::default();
        let around = gated.then_some(prior);
        let (reflectors, t) =
            timed(|| ReflectorStage::search(scan, &self.scene.reflectors, around, lidar));
        times.reflectors_ms = t;
        let state = SceneRef {
            drawing: &self.drawing,
            off_plan: &self.off_plan,
            unjudged: &self.unjudged,
            scene: &self.scene,
            model: Arc::clone(&self.model),
            caster: &self.caster,
        };
        state.estimate(scan, prior, lidar, params, reflectors, times)
    }
}

/// Walls left out of one pose as off-plan, at most.
const MAX_OFF_PLAN: usize = 3;

/// A wall left out of the pose because its offset is beyond its tolerance.
fn off_plan_wall(
    id: &str,
    b: &crate::localize::walls::joint::OffsetBelief,
    z: f64,
    gross: (f64, f64),
) -> Excluded {
    let why = if z.is_finite() {
        format!("{z:.2}σ off for a wall within its tolerance (the limit is {OFF_PLAN_SIGMAS}σ)")
    } else {
        format!(
            "beyond the gross limit ({:.0} mm, {:.1}°)",
            gross.0 * 1000.0,
            gross.1.to_degrees()
        )
    };
    Excluded {
        id: id.to_string(),
        reason: format!(
            "it stands {:.1} mm and {:.2}° off the drawing, {why}: built off-plan? (its offset is measured, but it does not place the robot)",
            b.mean[0] * 1000.0,
            b.mean[2].to_degrees(),
        ),
    }
}

/// `drawing` without the walls `off_plan`: `drawing` itself when it has
/// none of them (most stations; a copy of a large site's scene per station
/// cost 5-10 % of a 10,000-task run).
pub(super) fn standing<'d>(drawing: &'d Scene, off_plan: &[String]) -> Cow<'d, Scene> {
    if !(drawing.walls.iter()).any(|w| off_plan.contains(&w.id)) {
        return Cow::Borrowed(drawing);
    }
    let mut scene = drawing.clone();
    scene.walls.retain(|w| !off_plan.contains(&w.id));
    Cow::Owned(scene)
}

/// What one estimate works against.
struct SceneRef<'a> {
    drawing: &'a Scene,
    off_plan: &'a [String],
    unjudged: &'a [String],
    scene: &'a Scene,
    model: Arc<WallModel>,
    caster: &'a SceneCaster,
}

impl SceneRef<'_> {
    /// gb-model from the reflector fix (else the prior), the fusion and the
    /// scan check.
    fn estimate(
        self,
        scan: &Scan,
        prior: &Pose,
        lidar: &LidarModel,
        params: &StationParams,
        reflectors: ReflectorStage,
        mut times: StageTimes,
    ) -> ScanEstimate {
        let scene = self.scene;
        let reflector_estimate = reflectors.estimate();
        let start = reflector_estimate.as_ref().map_or(*prior, |e| e.pose);
        let wall_points = building_points(scan, lidar.intensity_threshold);
        let walls_params = params.walls();
        let ((fit, walls_left_out), t) = timed(|| {
            fit_walls_robust(
                scene,
                Some(&self.model),
                &wall_points,
                &start,
                lidar,
                &walls_params,
            )
        });
        let walls_used = fit
            .as_ref()
            .map(|(reg, m)| walls_matched(reg, m))
            .unwrap_or_default();
        // The walls as uncertain references: the pose and their offsets together,
        // from gb-model's pose, on its model (gross errors already left out).
        let (walls, fit_model) = match fit {
            Ok((reg, m)) => (Ok(reg), Some(m)),
            Err(e) => (Err(e), None),
        };
        // The walls left out still stand: their joints with the walls in the
        // fit bare end faces as any other.
        let left_out =
            |id: &String| self.off_plan.contains(id) || walls_left_out.iter().any(|e| &e.id == id);
        let aside: Vec<Segment> = match params.references {
            Some(_) => (self.drawing.walls.iter())
                .filter(|w| left_out(&w.id))
                .flat_map(|w| w.geometry.segments())
                .collect(),
            None => Vec::new(),
        };
        let joint_fit = |start: &Pose, free: &[String]| match (&params.references, &fit_model) {
            (Some(sigmas), Some(m)) => fit_jointly(
                m,
                scene,
                &wall_points,
                start,
                lidar.range_sigma_m,
                sigmas,
                &params.beliefs,
                free,
                &aside,
            ),
            _ => None,
        };
        let (mut joint, t_joint) = timed(|| {
            walls
                .as_ref()
                .ok()
                .and_then(|reg| joint_fit(&reg.pose, &[]))
        });
        times.walls_ms = t + t_joint;
        let mut wall_estimate = WallEstimate::judge(walls.as_ref(), lidar);
        if let Some(j) = &joint {
            wall_estimate.rest_on(j);
        }
        let mut walls_left_out = walls_left_out;

        let evidence = Evidence {
            reflectors: &reflectors,
            scene,
            model: &self.model,
            wall_points: &wall_points,
            lidar,
            params: &walls_params,
        };
        let fuse = |w: &WallEstimate| {
            fuse_with_integrity(
                reflector_estimate.as_ref(),
                (w.estimate.as_ref()).map(|e| (e, w.unconstrained)),
                &evidence,
            )
        };
        let (mut fused, t) = timed(|| fuse(&wall_estimate));
        times.fusion_ms = t;
        if let Some(sigmas) = &params.references {
            // Walls off beyond their tolerance, measured at the fused pose (the
            // control's, where reflectors are in view), leave the pose one by one.
            let mut free: Vec<String> = Vec::new();
            while free.len() < MAX_OFF_PLAN {
                let (Some(j), Some(f)) = (&joint, &fused.estimate) else {
                    break;
                };
                let gross = (params.wall_outlier_m, params.gross_wall_rad);
                let Some((id, b, z)) =
                    j.most_off_plan(&f.pose, &f.covariance, sigmas, OFF_PLAN_SIGMAS, gross)
                else {
                    break;
                };
                walls_left_out.push(off_plan_wall(&id, &b, z, gross));
                free.push(id);
                let Some(again) = joint_fit(&j.pose, &free) else {
                    break;
                };
                wall_estimate.rest_on(&again);
                joint = Some(again);
                fused = fuse(&wall_estimate);
            }
        }

        let mut out = ScanEstimate {
            estimate: None,
            lidar_estimate: None,
            mount: lidar.mount,
            status: ScanStatus::Lost,
            concerns: Vec::new(),
            fused,
            fused_status: MethodStatus::OK,
            misfit: None,
            check: ScanCheck::default(),
            reflectors,
            reflector_estimate,
            walls,
            wall_estimate,
            model: Arc::clone(&self.model),
            reflectors_used: Vec::new(),
            reflectors_excluded: Vec::new(),
            walls_used,
            walls_excluded: walls_left_out,
            walls_measured: Vec::new(),
            walls_joint: None,
            start,
            times,
        };
        out.account_for_fusion(scene);
        let t = Instant::now();
        let skip: Vec<String> = self.off_plan.iter().chain(self.unjudged).cloned().collect();
        out.check_against(self.drawing, self.caster, &skip, scan, lidar);
        out.times.check_ms = t.elapsed().as_secs_f64() * 1000.0;
        if let (Some(j), Some(e)) = (&joint, &out.lidar_estimate) {
            out.walls_measured = j.measured(&e.pose, &e.covariance);
            out.walls_joint = Some(j.joint_at(&e.pose, &e.covariance));
        }
        // The boundary, on the way out: the robot's reference point.
        out.estimate = out.lidar_estimate.as_ref().map(|e| out.robot_estimate(e));
        out
    }
}

impl ScanEstimate {
    /// The robot's pose at the lidar pose `world_from_lidar`.
    pub fn robot_pose(&self, world_from_lidar: &Pose) -> Pose {
        self.mount.robot_pose(world_from_lidar)
    }

    /// A lidar-frame estimate (pose and covariance) as the robot's.
    pub fn robot_estimate(&self, e: &PoseEstimate) -> PoseEstimate {
        PoseEstimate {
            pose: self.mount.robot_pose(&e.pose),
            covariance: self.mount.robot_covariance(&e.pose, &e.covariance),
        }
    }

    /// What the fused estimate uses and leaves out, and its status.
    fn account_for_fusion(&mut self, scene: &Scene) {
        let fused = &self.fused;
        self.concerns = (self.walls_excluded.iter())
            .map(|w| format!("wall {} left out: {}", w.id, w.reason))
            .chain(fused.concerns.iter().cloned())
            .collect();
        if fused.use_reflectors {
            self.reflectors_used = self.reflectors.fix.used.clone();
        }
        (self.reflectors_used).retain(|id| !fused.reflectors_excluded.iter().any(|e| &e.id == id));
        self.reflectors_excluded = self.reflectors.excluded();
        (self.reflectors_excluded).extend(fused.reflectors_excluded.iter().cloned());
        (self.walls_excluded).extend(fused.walls_excluded.iter().cloned());
        if !fused.use_walls {
            self.walls_used.clear();
        }
        let joined = self.concerns.join("; ");
        self.fused_status = match (&fused.estimate, self.concerns.is_empty()) {
            (Some(_), true) => MethodStatus::OK,
            (Some(_), false) => MethodStatus::Degraded(joined),
            (None, _) => MethodStatus::Failed(joined),
        };
        // Without a reflector fix the detections could not be named; the
        // walls' pose names them now: a drawn reflector off its position, or a ghost.
        if let (None, Some(e)) = (self.reflectors.fix.pose, &fused.estimate) {
            let pose = e.pose;
            (self.reflectors).name_detections_at(
                &mut self.reflectors_excluded,
                &scene.reflectors,
                &pose,
            );
        }
    }

    /// The scan against the drawing at the fused estimate: names what
    /// localization quietly survived (a wall not built, a reflector missing,
    /// an obstacle) and refuses an estimate at which the scan does not fit.
    fn check_against(
        &mut self,
        drawing: &Scene,
        caster: &SceneCaster,
        off_plan: &[String],
        scan: &Scan,
        lidar: &LidarModel,
    ) {
        if scan.returns() == 0 {
            self.concerns.insert(
                0,
                format!(
                    "the scan has no returns: all {} beams are empty (sensor blocked, dirty or disconnected?)",
                    scan.len()
                ),
            );
        }
        let skip: Vec<String> = (off_plan.iter())
            .chain(self.walls_excluded.iter().map(|e| &e.id))
            .cloned()
            .collect();
        if let Some(e) = &self.fused.estimate {
            self.check = check_scan_with(caster, drawing, scan, &e.pose, lidar, &skip);
        }
        self.concerns.extend(self.check.poor_fit());
        self.misfit = self.check.misfit();
        self.lidar_estimate = self.fused.estimate.clone();
        if let Some(m) = &self.misfit {
            self.lidar_estimate = None;
            self.concerns.push(m.clone());
            self.fused_status = MethodStatus::Failed(m.clone());
        }
        if self.lidar_estimate.is_some() {
            (self.walls_excluded).extend(self.check.walls_not_seen.iter().cloned());
            let not_seen: Vec<Excluded> = (self.check.reflectors_not_seen.iter())
                .filter(|r| !self.reflectors_excluded.iter().any(|e| e.id == r.id))
                .cloned()
                .collect();
            self.reflectors_excluded.extend(not_seen);
        }
        self.status = match (&self.lidar_estimate, self.concerns.is_empty()) {
            (None, _) => ScanStatus::Lost,
            (Some(_), false) => ScanStatus::Degraded,
            (Some(_), true) => ScanStatus::Ok,
        };
    }
}
