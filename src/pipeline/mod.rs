//! `pipeline`: step through the build sequence, station by station — the only
//! place where the stages meet (like KISS-ICP's pipeline):
//!
//! scene at task k → prediction at the planned pose → scan (file or simulator)
//! → localization (every method, fused) → placement verdict → as-built check
//! → one [`StationRecord`], appended to the run log at once.

mod estimate;
mod record;
mod station;

pub use crate::lidar::{
    ClutterItem, ClutterKind, ClutterParams, ScanSource, SimFaults, SiteClutter, site_clutter,
    task_seed,
};
pub use crate::localize::scan_to_scan::{FACE_SEEN_POINTS, PreviousStation};
pub use crate::localize::walls::wall_deviations;
pub use estimate::{PreparedScene, ScanEstimate, ScanStatus, StageTimes, estimate_scan};
pub use record::{Excluded, Method, MethodResult, StationRecord, Truth, WallDeviation, rows};
pub use station::{ExtraMethods, StationFix, StationParams, localize_station};

use crate::geom::{Pose, PoseXYT};
use crate::lidar::{Scan, SimSceneCache, SourceError};
use crate::localize::fusion::Malobal;
use crate::localize::icp::{ModelCells, building_points};
use crate::sequence::{Project, Scene};
use crate::verify::{AsBuiltMap, verify_placement};
use crate::visibility::{ReflectorState, SceneCaster, predict};
use std::sync::Arc;

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// The scan source has no scan for a task.
    #[error(transparent)]
    Scan(#[from] SourceError),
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
    /// Per task, the pose to localize from instead of the planned one.
    priors: Vec<Option<Pose>>,
    /// What the stations so far measured of the walls.
    as_built: AsBuiltMap,
    /// The scenes of the build state stepped last, and the simulator's.
    scenes: Option<StateScenes>,
    sim_scenes: SimSceneCache,
}

/// The scenes of one build state (walls standing, walls flagged off-plan):
/// the stations between two walls going up share them and their casters.
struct StateScenes {
    /// `Project::standing_count` and how many walls were flagged.
    key: (usize, usize),
    drawing: Arc<Scene>,
    caster: Arc<SceneCaster>,
    /// The caster of the drawing less the flagged walls (the prediction's).
    standing: Arc<SceneCaster>,
}

impl<'a> Runner<'a> {
    /// A runner at the start of the sequence.
    pub fn new(project: &'a Project, source: ScanSource, seed: u64) -> Runner<'a> {
        let mut params = StationParams::new(&project.lidar, &project.tolerance);
        // Every station's scene is part of the last task's.
        let last = project.scene_at(project.tasks.len());
        let cells = ModelCells::new(&last, crate::localize::walls::GB_MODEL_GATE_M);
        params.model_cells = Some(std::sync::Arc::new(cells));
        Runner {
            project,
            source,
            seed,
            params,
            flagged_walls: Vec::new(),
            malobal: Malobal::default(),
            previous: None,
            priors: Vec::new(),
            as_built: AsBuiltMap::default(),
            scenes: None,
            sim_scenes: SimSceneCache::default(),
        }
    }

    /// The scenes at task k, built again only when a wall went up or was
    /// flagged since the last station.
    fn scenes_at(&mut self, k: usize) -> &StateScenes {
        let key = (self.project.standing_count(k), self.flagged_walls.len());
        if self.scenes.as_ref().is_none_or(|s| s.key != key) {
            let drawing = self.project.scene_at(k);
            let caster = Arc::new(SceneCaster::new(&drawing));
            let standing = match estimate::standing(&drawing, &self.flagged_walls) {
                std::borrow::Cow::Borrowed(_) => Arc::clone(&caster),
                std::borrow::Cow::Owned(s) => Arc::new(SceneCaster::new(&s)),
            };
            self.scenes = Some(StateScenes {
                key,
                drawing: Arc::new(drawing),
                caster,
                standing,
            });
        }
        self.scenes.as_ref().expect("set above")
    }

    /// Localize task k from `priors[k]` where given (e.g. the tracked pose of a
    /// driving robot at its stop), else from the planned pose; the verdict is
    /// still against the plan.
    pub fn with_priors(mut self, priors: Vec<Option<Pose>>) -> Self {
        self.priors = priors;
        self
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

    /// The walls measured so far (empty when the walls are taken as drawn).
    pub fn as_built(&self) -> &AsBuiltMap {
        &self.as_built
    }

    /// The scan of task k from this runner's source, with the true pose when
    /// simulated (what `plansight simulate` writes).
    pub fn scan_at(&self, k: usize) -> Result<(Scan, Option<Pose>), PipelineError> {
        let (scan, _, truth) = self.source.scan_for(self.project, self.seed, k)?;
        Ok((scan, truth))
    }

    /// Localizes and verifies at task k (call for k = 0, 1, 2, ... in order).
    pub fn step(&mut self, k: usize) -> Result<StationRecord, PipelineError> {
        self.step_with_scan(k).map(|(record, _)| record)
    }

    /// [`step`](Self::step), also giving the station's scan (e.g. for a
    /// report written as the run steps: fetching it again costs a second
    /// simulation).
    pub fn step_with_scan(&mut self, k: usize) -> Result<(StationRecord, Scan), PipelineError> {
        let (scan, scan_source, truth) =
            (self.source).scan_for_cached(self.project, self.seed, k, &mut self.sim_scenes)?;
        let prior = self.priors.get(k).copied().flatten();
        let record = self.step_on(k, &scan, scan_source, truth, prior);
        Ok((record, scan))
    }

    /// Localizes and verifies at task k from a scan given here (a live
    /// lidar's), from `prior` (default: the planned pose); `scan_source`
    /// names it in the record. The runner's source is not used.
    pub fn step_scan(
        &mut self,
        k: usize,
        scan: Scan,
        scan_source: String,
        truth: Option<Pose>,
        prior: Option<Pose>,
    ) -> StationRecord {
        self.step_on(k, &scan, scan_source, truth, prior)
    }

    /// [`step_scan`](Self::step_scan) on a borrowed scan.
    fn step_on(
        &mut self,
        k: usize,
        scan: &Scan,
        scan_source: String,
        truth: Option<Pose>,
        prior: Option<Pose>,
    ) -> StationRecord {
        let project = self.project;
        let task = &project.tasks[k];
        let lidar = &project.lidar;
        let states = self.scenes_at(k);
        let (drawing, caster, standing) = (
            Arc::clone(&states.drawing),
            Arc::clone(&states.caster),
            Arc::clone(&states.standing),
        );
        let drawing = &*drawing;
        // The prediction at the plan, on the scene less the walls found off-plan.
        let scene = estimate::standing(drawing, &self.flagged_walls);
        let prediction = predict(&scene, &standing, &task.planned, lidar);
        let prior = prior.unwrap_or(task.planned);
        self.params.beliefs = std::sync::Arc::clone(self.as_built.map());
        let fix = station::localize_station_with(
            drawing,
            &caster,
            &self.flagged_walls,
            &prior,
            lidar,
            scan,
            self.previous.as_ref(),
            &mut self.malobal,
            &self.params,
        );
        let est = &fix.scan;
        let placement = verify_placement(
            &task.planned,
            est.estimate.as_ref(),
            &est.concerns,
            &project.tolerance,
        );
        // As-built check of the walls in view, at the final estimate, on the
        // station's model (a return off a fixed structure beside a wall then
        // counts for neither).
        // The scan's points go with the lidar's pose.
        let as_built = match &est.lidar_estimate {
            Some(e) => {
                let pts = building_points(scan, lidar.intensity_threshold);
                wall_deviations(&est.model, &pts, &e.pose, self.params.as_built_tolerance_m)
            }
            None => Vec::new(),
        };
        let walls_excluded = self.walls_excluded(drawing, est);
        self.flag_off_plan(&as_built, est);
        // The map is updated in place once the station's parameters let it go.
        self.params.beliefs = Default::default();
        (self.as_built).update(
            task.station.as_deref().unwrap_or(&task.id),
            &est.walls_measured,
            est.walls_joint.as_ref(),
            &project.tolerance,
        );

        let notes = match &est.estimate {
            Some(_) => (est.check.notes.iter().cloned())
                .chain(prediction.differences(
                    &est.reflectors_used,
                    |id| est.reflectors_excluded.iter().any(|e| e.id == id),
                    lidar.min_reflector_hits,
                ))
                .collect(),
            None => Vec::new(),
        };
        let mut methods = fix.methods.clone();
        if let Some(t) = &truth {
            for m in &mut methods {
                m.error_to_truth = m.pose.as_ref().map(|p| station::error_to(t, p));
            }
        }
        let estimate = est.estimate.as_ref().map(|e| PoseXYT::from(&e.pose));
        let record = StationRecord {
            index: k,
            task: task.id.clone(),
            station: task.station.clone(),
            condition: prediction.condition.number(),
            verdict: placement.verdict,
            planned: PoseXYT::from(&task.planned),
            estimate,
            covariance: est.estimate.as_ref().map(|e| rows(&e.covariance)),
            error_to_plan: placement.error_to_plan,
            correction: placement.correction,
            reasons: placement.reasons,
            methods,
            reflectors_predicted: (prediction.reflectors.iter())
                .filter(|r| matches!(r.state, ReflectorState::Visible))
                .map(|r| r.id.clone())
                .collect(),
            reflectors_used: est.reflectors_used.clone(),
            reflectors_excluded: est.reflectors_excluded.clone(),
            walls_used: est.walls_used.clone(),
            walls_excluded,
            as_built,
            walls_measured: est.walls_measured.clone(),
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
        self.previous = Some(fix.previous);
        record
    }

    /// The walls left out at this station: by the estimator, and those
    /// flagged off-plan at earlier stations.
    fn walls_excluded(&self, drawing: &Scene, est: &ScanEstimate) -> Vec<Excluded> {
        let earlier = (drawing.walls.iter())
            .filter(|w| self.flagged_walls.contains(&w.id))
            .map(|w| Excluded {
                id: w.id.clone(),
                reason: "flagged off-plan at an earlier station".into(),
            });
        est.walls_excluded.iter().cloned().chain(earlier).collect()
    }

    /// Walls out of tolerance — measured now, left out by the matcher, or
    /// looked through by the scan (not built) — are matched no more: the
    /// scene keeps its as-built state.
    fn flag_off_plan(&mut self, as_built: &[WallDeviation], est: &ScanEstimate) {
        let measured = as_built.iter().filter(|d| d.flagged).map(|d| &d.wall);
        // `walls_excluded` holds the walls the scan looked through only when
        // the estimate was kept.
        for id in measured.chain(est.walls_excluded.iter().map(|e| &e.id)) {
            if !self.flagged_walls.contains(id) {
                self.flagged_walls.push(id.clone());
            }
        }
    }
}
