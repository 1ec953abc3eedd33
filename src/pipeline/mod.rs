//! `pipeline`: step through the build sequence, station by station — the only
//! place where the stages meet (like KISS-ICP's pipeline):
//!
//! scene at task k → prediction at the planned pose → scan (file or simulator)
//! → localization (every method, fused) → placement verdict → as-built check
//! → one [`StationRecord`], appended to the run log at once.

mod as_built;
mod clutter;
mod locate;
mod log;
mod record;
mod scan_check;
mod station;

pub use as_built::wall_deviations;
pub use clutter::{ClutterItem, ClutterKind, ClutterParams, SiteClutter, site_clutter};
pub use locate::{
    LocateError, LocateRequest, LocateStatus, Located, LocatedPlacement, Method,
    ReflectorResidualOut, locate,
};
pub use log::{RunHeader, RunLog, read_log};
pub use record::{Excluded, MethodResult, StationRecord, Truth, WallDeviation, rows};
pub use station::{
    ExtraMethods, FACE_SEEN_POINTS, PreviousStation, StationFix, StationParams, localize_station,
};

use crate::geom::{Point, Pose, PoseXYT, pose};
use crate::lidar::{Scan, ScanFileError, SimParams, draw_true_pose, read_scan_csv, simulate_scan};
use crate::localize::fusion::Malobal;
use crate::plan::{Fixed, Geometry, Reflector, Source};
use crate::sequence::{Project, Scene};
use crate::verify::verify_placement;
use crate::visibility::{SceneCaster, predict};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Differences between the drawing and what was really built, for simulated
/// runs: the simulator sees the as-built site, the localizer the drawing.
#[derive(Clone, Debug, Default)]
pub struct SimFaults {
    /// Walls built off-plan: id → (dx, dy metres, dθ radians about the wall's centre).
    pub wall_offsets: BTreeMap<String, (f64, f64, f64)>,
    /// Reflectors that are not on site.
    pub missing_reflectors: Vec<String>,
    /// Reflectors standing elsewhere than drawn: id → (dx, dy) metres.
    pub moved_reflectors: BTreeMap<String, (f64, f64)>,
    /// Bright things that are not reflectors (a hi-vis vest): centre, diameter.
    pub ghost_reflectors: Vec<(Point, f64)>,
    /// Unplanned obstacles (a pallet): closed outlines, metres.
    pub obstacles: Vec<Vec<Point>>,
    /// Walls of the drawing that are not built yet although the sequence says so.
    pub walls_not_built: Vec<String>,
}

/// Where scans come from.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)] // built once per run
pub enum ScanSource {
    /// The lidar simulator, from true poses drawn off the plan.
    Simulate {
        /// Noise model.
        params: SimParams,
        /// True poses lie within this distance of the plan, metres.
        max_offset_m: f64,
        /// ... and this heading error, radians.
        max_heading_rad: f64,
        /// True poses given explicitly for some tasks (task id → pose).
        true_poses: BTreeMap<String, Pose>,
        /// As-built differences from the drawing.
        faults: SimFaults,
    },
    /// `DIR/<task-id>.csv`.
    CsvDir(PathBuf),
    /// Scans already read (e.g. from a bag), one per task in order.
    Given(Vec<Scan>),
}

impl ScanSource {
    /// The simulator, true poses up to `max_offset_m` and `max_heading_rad` off the plan.
    pub fn simulated(max_offset_m: f64, max_heading_rad: f64) -> ScanSource {
        ScanSource::Simulate {
            params: SimParams::default(),
            max_offset_m,
            max_heading_rad,

            true_poses: BTreeMap::new(),
            faults: SimFaults::default(),
        }
    }

    /// This simulator with these as-built faults (e.g. [`SiteClutter::faults`]);
    /// other sources are returned unchanged.
    pub fn with_faults(self, faults: SimFaults) -> ScanSource {
        match self {
            ScanSource::Simulate {
                params,
                max_offset_m,
                max_heading_rad,
                true_poses,
                ..
            } => ScanSource::Simulate {
                params,
                max_offset_m,
                max_heading_rad,
                true_poses,
                faults,
            },
            other => other,
        }
    }

    /// A short description for reports and the log header.
    pub fn describe(&self) -> String {
        match self {
            ScanSource::Simulate { .. } => "simulated".into(),
            ScanSource::CsvDir(d) => format!("csv:{}", d.display()),
            ScanSource::Given(v) => format!("given:{}", v.len()),
        }
    }
}

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// A scan file could not be read.
    #[error(transparent)]
    Scan(#[from] ScanFileError),
    /// Fewer scans were given than there are tasks.
    #[error("no scan for task `{0}`")]
    NoScan(String),
    /// The run log could not be read or written.
    #[error("run log {path}: {message}")]
    Log {
        /// The log file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// The seed of task k's random draws: independent per task, so one station's
/// scan never depends on how many draws another used.
pub fn task_seed(seed: u64, k: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(k as u64 + 1)
        .rotate_left(17)
}

/// Steps through a project's tasks, keeping the state that carries from one
/// station to the next: walls flagged off-plan, MALOBAL's memory, the previous
/// station's scan.
pub struct Runner<'a> {
    project: &'a Project,
    source: ScanSource,
    seed: u64,
    params: StationParams,
    flagged_walls: Vec<String>,
    malobal: Malobal,
    previous: Option<PreviousStation>,
}

impl<'a> Runner<'a> {
    /// A runner at the start of the sequence.
    pub fn new(project: &'a Project, source: ScanSource, seed: u64) -> Runner<'a> {
        let params = StationParams::new(&project.lidar, &project.tolerance);
        Runner {
            project,
            source,
            seed,
            params,
            flagged_walls: Vec::new(),
            malobal: Malobal::default(),
            previous: None,
        }
    }

    /// Also run the paper's all-points scan-to-scan methods (brute force is slow).
    pub fn with_extra(mut self, extra: ExtraMethods) -> Self {
        self.params.extra = extra;
        self
    }

    /// The last station stepped: its estimate and its points, all and
    /// building (what the next station's scan-to-scan methods match).
    pub fn previous(&self) -> Option<&PreviousStation> {
        self.previous.as_ref()
    }

    /// The as-built scene the simulator sees at task k.
    fn as_built_scene(&self, k: usize, faults: &SimFaults) -> Scene {
        let mut scene = self.project.scene_at(k);
        scene
            .walls
            .retain(|w| !faults.walls_not_built.contains(&w.id));
        for w in &mut scene.walls {
            if let Some(&(dx, dy, dth)) = faults.wall_offsets.get(&w.id) {
                let c = w.geometry.aabb();
                let c = Point::new((c.min.x + c.max.x) / 2.0, (c.min.y + c.max.y) / 2.0);
                let t = pose(dx, dy, 0.0)
                    * Pose::translation(c.x, c.y)
                    * pose(0.0, 0.0, dth)
                    * Pose::translation(-c.x, -c.y);
                if let Geometry::Polyline { points, .. } = &mut w.geometry {
                    points.iter_mut().for_each(|p| *p = t * *p);
                }
            }
        }
        scene
            .reflectors
            .retain(|r| !faults.missing_reflectors.contains(&r.id));
        for r in &mut scene.reflectors {
            if let Some(&(dx, dy)) = faults.moved_reflectors.get(&r.id) {
                r.center += crate::geom::Vec2::new(dx, dy);
            }
        }
        for (i, (c, d)) in faults.ghost_reflectors.iter().enumerate() {
            scene.reflectors.push(Reflector {
                id: format!("ghost{}", i + 1),
                source: Source {
                    layer: "(simulated fault)".into(),
                    handle: String::new(),
                },
                center: *c,
                diameter: *d,
            });
        }
        for (i, o) in faults.obstacles.iter().enumerate() {
            scene.fixed.push(Fixed {
                id: format!("obstacle{}", i + 1),
                source: Source {
                    layer: "(simulated fault)".into(),
                    handle: String::new(),
                },
                geometry: Geometry::Polyline {
                    points: o.clone(),
                    closed: true,
                },
            });
        }
        scene
    }

    /// The scan at task k, and the truth when simulated.
    fn scan_for(&self, k: usize) -> Result<(Scan, String, Option<Pose>), PipelineError> {
        let task = &self.project.tasks[k];
        match &self.source {
            ScanSource::Simulate {
                params,
                max_offset_m,
                max_heading_rad,
                true_poses,
                faults,
            } => {
                let s = task_seed(self.seed, k);
                let truth = true_poses.get(&task.id).copied().unwrap_or_else(|| {
                    draw_true_pose(&task.planned, *max_offset_m, *max_heading_rad, s)
                });
                let scene = self.as_built_scene(k, faults);
                let caster = SceneCaster::new(&scene);
                let sim = simulate_scan(&caster, &truth, &self.project.lidar, params, s);
                Ok((sim.scan, "simulated".into(), Some(truth)))
            }
            ScanSource::CsvDir(dir) => {
                let p = dir.join(format!("{}.csv", task.id));
                Ok((read_scan_csv(&p)?, p.display().to_string(), None))
            }
            ScanSource::Given(v) => {
                let s = v
                    .get(k)
                    .cloned()
                    .ok_or_else(|| PipelineError::NoScan(task.id.clone()))?;
                Ok((s, "given".into(), None))
            }
        }
    }

    /// The scan of task k from this runner's source, with the true pose when
    /// simulated (what `plansight simulate` writes).
    pub fn scan_at(&self, k: usize) -> Result<(Scan, Option<Pose>), PipelineError> {
        self.scan_for(k).map(|(s, _, t)| (s, t))
    }

    /// Localizes and verifies at task k (call for k = 0, 1, 2, ... in order).
    pub fn step(&mut self, k: usize) -> Result<StationRecord, PipelineError> {
        let project = self.project;
        let task = &project.tasks[k];
        let lidar = &project.lidar;
        // The localization scene: the drawing, minus walls flagged off-plan earlier.
        let mut scene = project.scene_at(k);
        scene.walls.retain(|w| !self.flagged_walls.contains(&w.id));
        let caster = SceneCaster::new(&scene);
        let prediction = predict(&scene, &caster, &task.planned, lidar);
        let (scan, scan_source, truth) = self.scan_for(k)?;

        let fix = localize_station(
            &scene,
            &task.planned,
            lidar,
            &scan,
            self.previous.as_ref(),
            &mut self.malobal,
            &self.params,
        );
        // The scan against the drawing at the estimate: names what localization
        // quietly survived (a wall not built, a reflector missing, an obstacle)
        // and refuses an estimate at which the scan does not fit the drawing.
        let mut estimate_kept = fix.estimate.clone();
        let mut concerns = fix.concerns.clone();
        if scan.returns() == 0 {
            concerns.insert(
                0,
                format!(
                    "the scan has no returns: all {} beams are empty (sensor blocked, dirty or disconnected?)",
                    scan.len()
                ),
            );
        }
        let skip: Vec<String> = (self.flagged_walls.iter())
            .chain(fix.walls_excluded.iter().map(|e| &e.id))
            .cloned()
            .collect();
        let check = fix
            .estimate
            .as_ref()
            .map(|e| scan_check::check_scan(&project.scene_at(k), &scan, &e.pose, lidar, &skip))
            .unwrap_or_default();
        concerns.extend(check.poor_fit());
        let misfit = check.misfit();
        if let Some(m) = &misfit {
            estimate_kept = None;
            concerns.push(m.clone());
        }
        let placement = verify_placement(
            &task.planned,
            estimate_kept.as_ref(),
            &concerns,
            &project.tolerance,
        );

        // As-built check of the walls in view, at the final estimate, on the
        // station's model (a return off a fixed structure beside a wall then
        // counts for neither).
        let as_built = match &estimate_kept {
            Some(e) => {
                let pts = crate::localize::icp::building_points(&scan, lidar.intensity_threshold);
                wall_deviations(&fix.model, &pts, &e.pose, self.params.as_built_tolerance_m)
            }
            None => Vec::new(),
        };
        let mut walls_excluded = fix.walls_excluded.clone();
        let mut reflectors_excluded = fix.reflectors_excluded.clone();
        if estimate_kept.is_some() {
            walls_excluded.extend(check.walls_not_seen.iter().cloned());
            reflectors_excluded.extend(
                check
                    .reflectors_not_seen
                    .iter()
                    .filter(|r| !reflectors_excluded.iter().any(|e| e.id == r.id))
                    .cloned()
                    .collect::<Vec<_>>(),
            );
        }
        for id in project
            .scene_at(k)
            .walls
            .iter()
            .map(|w| &w.id)
            .filter(|id| self.flagged_walls.contains(id))
        {
            walls_excluded.push(Excluded {
                id: id.clone(),
                reason: "flagged off-plan at an earlier station".into(),
            });
        }
        // Walls out of tolerance — measured now, or left out by the matcher — are
        // left out from now on: the scene keeps its as-built state.
        for d in as_built.iter().filter(|d| d.flagged) {
            if !self.flagged_walls.contains(&d.wall) {
                self.flagged_walls.push(d.wall.clone());
            }
        }
        // A wall the scan looks through is not built: it is matched no more.
        let not_seen = check
            .walls_not_seen
            .iter()
            .filter(|_| estimate_kept.is_some());
        for e in fix.walls_excluded.iter().chain(not_seen) {
            if !self.flagged_walls.contains(&e.id) {
                self.flagged_walls.push(e.id.clone());
            }
        }

        let notes = if estimate_kept.is_some() {
            let mut notes = check.notes.clone();
            notes.extend(prediction_differences(
                &prediction,
                &fix.reflectors_used,
                &reflectors_excluded,
                lidar.min_reflector_hits,
            ));
            notes
        } else {
            Vec::new()
        };
        let mut methods = fix.methods.clone();
        if let (Some(m), Some(fused)) = (&misfit, methods.iter_mut().find(|m| m.method == "fused"))
        {
            fused.status = format!("failed: {m}");
        }
        if let Some(t) = &truth {
            for m in &mut methods {
                m.error_to_truth = m.pose.as_ref().map(|p| station::error_to(t, p));
            }
        }
        let estimate = estimate_kept.as_ref().map(|e| PoseXYT::from(&e.pose));
        let record = StationRecord {
            index: k,
            task: task.id.clone(),
            station: task.station.clone(),
            condition: prediction.condition.number(),
            verdict: placement.verdict,
            planned: PoseXYT::from(&task.planned),
            estimate,
            covariance: estimate_kept.as_ref().map(|e| rows(&e.covariance)),
            error_to_plan: placement.error_to_plan,
            correction: placement.correction,
            reasons: placement.reasons,
            methods,
            reflectors_predicted: prediction
                .reflectors
                .iter()
                .filter(|r| matches!(r.state, crate::visibility::ReflectorState::Visible))
                .map(|r| r.id.clone())
                .collect(),
            reflectors_used: fix.reflectors_used.clone(),
            reflectors_excluded,
            walls_used: fix.walls_used.clone(),
            walls_excluded,
            as_built,
            notes,
            scan_source,
            truth: truth.map(|t| {
                let e = estimate.as_ref().map(|p| station::error_to(&t, p));
                Truth {
                    pose: PoseXYT::from(&t),
                    position_error: e.map(|e| e[0]),
                    heading_error: e.map(|e| e[1]),
                }
            }),
        };
        let mut previous = fix.previous;
        if misfit.is_some() {
            previous.pose = task.planned; // the refused estimate must not seed the next station
        }
        self.previous = Some(previous);
        Ok(record)
    }
}

/// Where the reflectors used differ from the prediction at the planned pose
/// (the table's "used/predicted"): one used that the prediction had hidden,
/// or one predicted that was neither used nor reported missing. Both happen
/// at the edge of visibility, a few beams either way at a pose off the plan.
fn prediction_differences(
    prediction: &crate::visibility::Prediction,
    used: &[String],
    excluded: &[Excluded],
    min_hits: usize,
) -> Vec<String> {
    use crate::visibility::ReflectorState;
    let mut notes = Vec::new();
    for r in &prediction.reflectors {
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
            None if !is_used && !excluded.iter().any(|e| e.id == r.id) => notes.push(format!(
                "reflector {} predicted visible at the planned pose ({} beams) but not detected: at the edge of visibility",
                r.id, r.hits
            )),
            _ => {}
        }
    }
    notes
}
