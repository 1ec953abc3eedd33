//! The visibility prediction at one pose: per reflector, per standing wall and
//! per fixed structure, and the station's working condition (paper §4).
//!
//! # Units
//! Ranges in metres; bearings in radians in the robot frame (0 = forward,
//! counter-clockwise positive, wrapped to (-π, π]); interval parameters in [0, 1].

use super::caster::{Hit, SceneCaster, Target};
use super::reflectors::classify_reflectors;
use super::surfaces::{SurfaceKind, surface_visibility};
use crate::geom::{Point, Pose};
use crate::lidar::LidarModel;
use crate::sequence::{Project, Scene};
use serde::{Serialize, Serializer};

/// Tuning of the prediction that is not a property of the sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct PredictParams {
    /// Beam returns a wall needs to count as visible (for the working
    /// condition): fewer points than this are no usable feature for ICP.
    pub min_wall_hits: usize,
}

impl Default for PredictParams {
    fn default() -> Self {
        PredictParams { min_wall_hits: 3 }
    }
}

/// Why a reflector is or is not seen.
#[derive(Clone, Debug, PartialEq)]
pub enum ReflectorState {
    /// At least `min_reflector_hits` beams hit it first.
    Visible,
    /// In range and field of view, but too few beams hit it first. `by` is the
    /// target that most beams toward it hit instead (ties: the nearest). `None`
    /// means nothing stands in front: it is too narrow at this range for
    /// `min_reflector_hits` beams (or lies between two beams, or straddles the
    /// edge of the field of view or of the max range).
    Occluded {
        /// The blocking wall, reflector or fixed structure, if any.
        by: Option<Blocker>,
    },
    /// Its near surface is beyond `max_range_m` (or closer than `min_range_m`).
    OutOfRange,
    /// Its whole angular extent lies outside the lidar's field of view.
    OutsideFov,
}

impl ReflectorState {
    /// The state as written in reports: `visible`, `occluded`, `out_of_range`, `outside_fov`.
    pub fn name(&self) -> &'static str {
        match self {
            ReflectorState::Visible => "visible",
            ReflectorState::Occluded { .. } => "occluded",
            ReflectorState::OutOfRange => "out_of_range",
            ReflectorState::OutsideFov => "outside_fov",
        }
    }
}

/// The item blocking a reflector.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Blocker {
    /// `reflector`, `wall` or `fixed`.
    pub kind: super::caster::TargetKind,
    /// Its id in the drawing.
    pub id: String,
    /// Its index in the scene (`target` of the beams it stops).
    #[serde(skip)]
    pub target: Target,
    /// Beams toward the reflector that it stops.
    pub beams: usize,
}

/// The prediction for one reflector.
#[derive(Clone, Debug, PartialEq)]
pub struct ReflectorVisibility {
    /// Index in `scene.reflectors`.
    pub index: usize,
    /// Reflector id.
    pub id: String,
    /// Visible, occluded, out of range or outside the field of view.
    pub state: ReflectorState,
    /// Beams that return from it first (range within [min, max]).
    pub hits: usize,
    /// Beams whose direction crosses its disc (inside the field of view):
    /// `hits` plus the blocked ones. About `angular_width / resolution`.
    pub beams_toward: usize,
    /// Distance from the lidar to the reflector's centre, metres: the range the
    /// paper trilaterates with (surface range + D/2).
    pub range: f64,
    /// Bearing of its centre in the robot frame, radians.
    pub bearing: f64,
    /// Angle the disc subtends, 2·asin(r/d), radians (2π when the lidar is inside it).
    pub angular_width: f64,
}

/// One stretch of an outline part that beams reach.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Interval {
    /// Segment index within the outline (`Geometry::segments`); 0 for a circle.
    pub segment: usize,
    /// Start parameter in [0, 1] (segment fraction, or polar angle / 2π on a circle).
    pub t0: f64,
    /// End parameter in [0, 1], `t1 >= t0`.
    pub t1: f64,
    /// World point at `t0`, metres.
    pub from: Point,
    /// World point at `t1`, metres.
    pub to: Point,
}

/// The prediction for one wall or fixed structure.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceVisibility {
    /// Index in `scene.walls` (or `scene.fixed`).
    pub index: usize,
    /// Its id (DXF handle).
    pub id: String,
    /// Beams that return from it first.
    pub hits: usize,
    /// Outline length, metres (perimeter of a closed outline).
    pub length: f64,
    /// Visible part of the outline / its length, in [0, 1].
    pub visible_fraction: f64,
    /// Visible stretches: between consecutive beams that hit the same segment,
    /// merged; a lone hit gives a zero-length interval. Sorted by segment, t0.
    pub intervals: Vec<Interval>,
}

/// The working condition of a station (paper §4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum WorkingCondition {
    /// 0: no visible reflector and no visible built wall: cannot be localized.
    Unlocalizable,
    /// 1: visible reflectors, no built wall visible.
    ReflectorsOnly,
    /// 2: visible reflectors and built walls.
    ReflectorsAndWalls,
    /// 3: built walls only.
    WallsOnly,
}

impl WorkingCondition {
    /// From the counts: "reflectors" means at least one visible reflector (as in
    /// the paper; whether that suffices for a fix is for the localizer to judge
    /// from `reflectors_visible`), "walls" at least one visible built wall.
    /// Fixed structures do not count: the paper's condition is about built walls.
    pub fn from_counts(reflectors_visible: usize, walls_visible: usize) -> Self {
        match (reflectors_visible > 0, walls_visible > 0) {
            (true, false) => WorkingCondition::ReflectorsOnly,
            (true, true) => WorkingCondition::ReflectorsAndWalls,
            (false, true) => WorkingCondition::WallsOnly,
            (false, false) => WorkingCondition::Unlocalizable,
        }
    }

    /// 0, 1, 2 or 3 as in the paper.
    pub fn number(&self) -> u8 {
        match self {
            WorkingCondition::Unlocalizable => 0,
            WorkingCondition::ReflectorsOnly => 1,
            WorkingCondition::ReflectorsAndWalls => 2,
            WorkingCondition::WallsOnly => 3,
        }
    }

    /// A short label for tables.
    pub fn label(&self) -> &'static str {
        match self {
            WorkingCondition::Unlocalizable => "0 UNLOCALIZABLE",
            WorkingCondition::ReflectorsOnly => "1 reflectors",
            WorkingCondition::ReflectorsAndWalls => "2 reflectors+walls",
            WorkingCondition::WallsOnly => "3 walls",
        }
    }
}

impl Serialize for WorkingCondition {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(self.number())
    }
}

/// What the lidar is expected to see at one pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// The pose predicted for (`world_from_robot`).
    pub pose: Pose,
    /// Every reflector of the scene, hidden ones too, in scene order.
    pub reflectors: Vec<ReflectorVisibility>,
    /// Every standing wall, in scene order.
    pub walls: Vec<SurfaceVisibility>,
    /// Every fixed structure, in scene order (not part of the condition).
    pub fixed: Vec<SurfaceVisibility>,
    /// Reflectors in state `Visible`.
    pub reflectors_visible: usize,
    /// Walls with at least `min_wall_hits` hits.
    pub walls_visible: usize,
    /// The working condition.
    pub condition: WorkingCondition,
    /// Beams in the scan.
    pub beams: usize,
    /// Beams that return (range within [min_range_m, max_range_m]).
    pub returns: usize,
}

/// Predicts with default [`PredictParams`]. `caster` must be built from `scene`.
pub fn predict(
    scene: &Scene,
    caster: &SceneCaster,
    world_from_robot: &Pose,
    lidar: &LidarModel,
) -> Prediction {
    predict_with(
        scene,
        caster,
        world_from_robot,
        lidar,
        &PredictParams::default(),
    )
}

/// Casts the scan from the lidar of a robot at `world_from_robot` (its
/// `[lidar] mount`) and predicts from it; the prediction's `pose` is the
/// robot's.
pub fn predict_with(
    scene: &Scene,
    caster: &SceneCaster,
    world_from_robot: &Pose,
    lidar: &LidarModel,
    params: &PredictParams,
) -> Prediction {
    let world_from_lidar = lidar.lidar_pose(world_from_robot);
    let scan = caster.cast_scan(&world_from_lidar, lidar);
    let mut p = predict_from_scan(scene, &scan, &world_from_lidar, lidar, params);
    p.pose = *world_from_robot;
    p
}

/// Predicts from a noise-free scan already cast at `world_from_robot` (one
/// entry per beam of `lidar`, as [`SceneCaster::cast_scan`] returns): the
/// pose the scan was cast from, the lidar's (no mount is applied here).
pub fn predict_from_scan(
    scene: &Scene,
    scan: &[Option<Hit>],
    world_from_robot: &Pose,
    lidar: &LidarModel,
    params: &PredictParams,
) -> Prediction {
    let walls = scene.walls.len();
    predict_standing(scene, walls, None, scan, world_from_robot, lidar, params)
}

/// [`predict_from_scan`] on the scene whose walls are the first `walls` of
/// `scene`'s (a build sequence's scene at an earlier task); `lengths`: the
/// outline lengths of `scene`'s walls and fixed structures, if known.
fn predict_standing(
    scene: &Scene,
    walls: usize,
    lengths: Option<&Lengths>,
    scan: &[Option<Hit>],
    world_from_robot: &Pose,
    lidar: &LidarModel,
    params: &PredictParams,
) -> Prediction {
    let returns = |h: &&Hit| h.range >= lidar.min_range_m;
    let reflectors = classify_reflectors(scene, scan, world_from_robot, lidar);
    let full = (lidar.fov_deg - 360.0).abs() < 1e-9;
    let (min, wall) = (lidar.min_range_m, SurfaceKind::Wall);
    let (wl, fl) = (lengths.map(|l| &l.walls[..]), lengths.map(|l| &l.fixed[..]));
    let fixed = surface_visibility(scene, walls, fl, scan, SurfaceKind::Fixed, min, full);
    let walls = surface_visibility(scene, walls, wl, scan, wall, min, full);
    let reflectors_visible = reflectors
        .iter()
        .filter(|r| r.state == ReflectorState::Visible)
        .count();
    let walls_visible = walls
        .iter()
        .filter(|w| w.hits >= params.min_wall_hits.max(1))
        .count();
    Prediction {
        pose: *world_from_robot,
        condition: WorkingCondition::from_counts(reflectors_visible, walls_visible),
        reflectors,
        walls,
        fixed,
        reflectors_visible,
        walls_visible,
        beams: scan.len(),
        returns: scan.iter().flatten().filter(returns).count(),
    }
}

/// A build sequence prepared once for predicting at any of its tasks: the
/// scene of the last task (every wall the sequence builds) and its caster.
/// Task `k`'s prediction is the prediction on `project.scene_at(k)` with a
/// caster built from it, without building either.
#[derive(Clone, Debug)]
pub struct SequenceScene {
    /// `project.scene_at(project.tasks.len())`.
    pub scene: Scene,
    /// Its caster.
    pub caster: SceneCaster,
    /// Walls standing at each task (`project.standing_count(k)`).
    standing: Vec<usize>,
    /// The outline lengths of the scene's walls and fixed structures.
    lengths: Lengths,
}

/// Outline lengths (`Geometry::length`) of a scene's walls and fixed structures.
#[derive(Clone, Debug)]
struct Lengths {
    walls: Vec<f64>,
    fixed: Vec<f64>,
}

impl SequenceScene {
    /// Prepares `project`'s sequence.
    pub fn new(project: &Project) -> SequenceScene {
        let scene = project.scene_at(project.tasks.len());
        let caster = SceneCaster::new(&scene);
        let mut standing = Vec::with_capacity(project.tasks.len() + 1);
        let mut n = 0;
        for t in &project.tasks {
            standing.push(n);
            n += t.build.len();
        }
        standing.push(n);
        let lengths = Lengths {
            walls: scene.walls.iter().map(|w| w.geometry.length()).collect(),
            fixed: scene.fixed.iter().map(|f| f.geometry.length()).collect(),
        };
        SequenceScene {
            scene,
            caster,
            standing,
            lengths,
        }
    }

    /// Walls standing at task `k` (all of them past the last task).
    pub fn standing_count(&self, k: usize) -> usize {
        self.standing[k.min(self.standing.len() - 1)]
    }

    /// The caster of task `k`'s scene.
    pub fn caster_at(&self, k: usize) -> SceneCaster {
        self.caster.standing(self.standing_count(k))
    }

    /// [`predict_with`] at `world_from_robot` on task `k`'s scene.
    pub fn predict_at(
        &self,
        k: usize,
        world_from_robot: &Pose,
        lidar: &LidarModel,
        params: &PredictParams,
    ) -> Prediction {
        let walls = self.standing_count(k);
        let world_from_lidar = lidar.lidar_pose(world_from_robot);
        let scan = self.caster_at(k).cast_scan(&world_from_lidar, lidar);
        let lengths = Some(&self.lengths);
        let mut p = predict_standing(
            &self.scene,
            walls,
            lengths,
            &scan,
            &world_from_lidar,
            lidar,
            params,
        );
        p.pose = *world_from_robot;
        p
    }
}

/// Predicts at many poses in parallel (rayon); same results as calling
/// [`predict_with`] for each.
pub fn predict_many(
    scene: &Scene,
    caster: &SceneCaster,
    poses: &[Pose],
    lidar: &LidarModel,
    params: &PredictParams,
) -> Vec<Prediction> {
    use rayon::prelude::*;
    poses
        .par_iter()
        .map(|p| predict_with(scene, caster, p, lidar, params))
        .collect()
}

impl Prediction {
    /// Where the reflectors `used` differ from this prediction (the table's
    /// "used/predicted"): one used that the prediction had hidden, or one
    /// predicted that was neither used nor `reported_missing`. Both happen
    /// at the edge of visibility, a few beams either way at a pose off the plan.
    pub fn differences(
        &self,
        used: &[String],
        reported_missing: impl Fn(&str) -> bool,
        min_hits: usize,
    ) -> Vec<String> {
        let mut notes = Vec::new();
        for r in &self.reflectors {
            let is_used = used.contains(&r.id);
            // Why the prediction had it hidden; `None`: it had it visible.
            let hidden = match &r.state {
                ReflectorState::Visible => None,
                ReflectorState::Occluded { by: Some(b) } => Some(format!(
                    "hidden by {} {} (only {} beams reach it)",
                    b.kind.name(),
                    b.id,
                    r.hits
                )),
                ReflectorState::Occluded { by: None } => Some(format!(
                    "too few beams on it ({} of the {min_hits} a detection needs)",
                    r.hits
                )),
                ReflectorState::OutOfRange => Some("out of range".into()),
                ReflectorState::OutsideFov => Some("outside the field of view".into()),
            };
            match hidden {
            Some(why) if is_used => notes.push(format!(
                "reflector {} used, though the prediction at the planned pose had it {why}: at the edge of visibility",
                r.id
            )),
            None if !is_used && !reported_missing(&r.id) => notes.push(format!(
                "reflector {} predicted visible at the planned pose ({} beams) but not detected: at the edge of visibility",
                r.id, r.hits
            )),
            _ => {}
        }
        }
        notes
    }
}
