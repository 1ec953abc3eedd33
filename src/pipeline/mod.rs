//! `pipeline`: step through the build sequence, station by station — the only
//! place where the stages meet (like KISS-ICP's pipeline):
//!
//! scene at task k → prediction at the planned pose → scan (file or simulator)
//! → localization (every method, fused) → placement verdict → as-built check
//! → one [`StationRecord`], appended to the run log at once.

mod estimate;
mod locate;
mod log;
mod record;
mod station;

pub use crate::lidar::{
    ClutterItem, ClutterKind, ClutterParams, ScanSource, SimFaults, SiteClutter, site_clutter,
    task_seed,
};
pub use crate::localize::walls::wall_deviations;
/// The status `locate` reports: the per-scan estimator's.
pub use estimate::ScanStatus as LocateStatus;
pub use estimate::{ScanEstimate, ScanStatus, StageTimes, estimate_scan};
pub use locate::{
    LocateError, LocateRequest, Located, LocatedPlacement, Method, ReflectorResidualOut, locate,
};
pub use log::{RunHeader, RunLog, read_log};
pub use record::{Excluded, MethodResult, StationRecord, Truth, WallDeviation, rows};
pub use station::{
    ExtraMethods, FACE_SEEN_POINTS, PreviousStation, StationFix, StationParams, localize_station,
};

use crate::geom::{Pose, PoseXYT};
use crate::lidar::{Scan, SourceError};
use crate::localize::fusion::Malobal;
use crate::localize::icp::building_points;
use crate::sequence::Project;
use crate::verify::verify_placement;
use crate::visibility::{SceneCaster, predict};
use std::path::PathBuf;

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// The scan source has no scan for a task.
    #[error(transparent)]
    Scan(#[from] SourceError),
    /// The run log could not be read or written.
    #[error("run log {path}: {message}")]
    Log {
        /// The log file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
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

    /// The scan of task k from this runner's source, with the true pose when
    /// simulated (what `plansight simulate` writes).
    pub fn scan_at(&self, k: usize) -> Result<(Scan, Option<Pose>), PipelineError> {
        let (scan, _, truth) = self.source.scan_for(self.project, self.seed, k)?;
        Ok((scan, truth))
    }

    /// Localizes and verifies at task k (call for k = 0, 1, 2, ... in order).
    pub fn step(&mut self, k: usize) -> Result<StationRecord, PipelineError> {
        let project = self.project;
        let task = &project.tasks[k];
        let lidar = &project.lidar;
        let drawing = project.scene_at(k);
        // The prediction at the plan, on the scene less the walls found off-plan.
        let mut scene = drawing.clone();
        scene.walls.retain(|w| !self.flagged_walls.contains(&w.id));
        let prediction = predict(&scene, &SceneCaster::new(&scene), &task.planned, lidar);
        let (scan, scan_source, truth) = self.source.scan_for(project, self.seed, k)?;

        let fix = localize_station(
            &drawing,
            &self.flagged_walls,
            &task.planned,
            lidar,
            &scan,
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
        let as_built = match &est.estimate {
            Some(e) => {
                let pts = building_points(&scan, lidar.intensity_threshold);
                wall_deviations(&est.model, &pts, &e.pose, self.params.as_built_tolerance_m)
            }
            None => Vec::new(),
        };
        let mut walls_excluded = est.walls_excluded.clone();
        for id in (drawing.walls.iter().map(|w| &w.id)).filter(|id| self.flagged_walls.contains(id))
        {
            walls_excluded.push(Excluded {
                id: id.clone(),
                reason: "flagged off-plan at an earlier station".into(),
            });
        }
        self.flag_off_plan(&as_built, est);

        let notes = match &est.estimate {
            Some(_) => (est.check.notes.iter().cloned())
                .chain(prediction_differences(
                    &prediction,
                    &est.reflectors_used,
                    &est.reflectors_excluded,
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
            reflectors_predicted: prediction
                .reflectors
                .iter()
                .filter(|r| matches!(r.state, crate::visibility::ReflectorState::Visible))
                .map(|r| r.id.clone())
                .collect(),
            reflectors_used: est.reflectors_used.clone(),
            reflectors_excluded: est.reflectors_excluded.clone(),
            walls_used: est.walls_used.clone(),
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
        self.previous = Some(fix.previous);
        Ok(record)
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
