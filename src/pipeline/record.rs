//! What the run records for each station: the JSON the log, `report.json` and
//! the pictures are made from. Everything is metres and radians in the drawing
//! frame unless a field name says otherwise.

use crate::geom::PoseXYT;
pub use crate::localize::Excluded;
pub use crate::localize::walls::WallDeviation;
use crate::verify::{Correction, Verdict};
use serde::{Deserialize, Serialize};

/// One localization method's result at a station.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    /// Method name (`arti-ref-m`, `gb-model`, `fused`, ...).
    pub method: String,
    /// `ok`, `weak: …`, `degraded: …`, or `failed: …`.
    pub status: String,
    /// Its pose, when it gave one.
    pub pose: Option<PoseXYT>,
    /// Its covariance of (x, y, θ), row-major, when it has one.
    pub covariance: Option<[[f64; 3]; 3]>,
    /// Iterations, for iterative methods.
    pub iterations: Option<usize>,
    /// Passes over the points (the per-point work), for the ICPs: for
    /// point-to-point one per iteration, one per accelerated jump taken back
    /// and the final pairing; for gb-model its association passes.
    #[serde(default)]
    pub passes: Option<usize>,
    /// RMS residual (walls, reflectors) or mean pair distance (scan-to-scan), metres.
    pub residual_m: Option<f64>,
    /// Points or reflectors used.
    pub used: Option<usize>,
    /// Wall-clock time, milliseconds; for `malobal` and `fused` the whole
    /// chain (their sources' extraction and matching plus the fusion).
    pub time_ms: f64,
    /// Position and heading error against the simulator's truth (metres, radians).
    pub error_to_truth: Option<[f64; 2]>,
}

/// The simulator's ground truth for a station (simulated runs only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// True pose.
    pub pose: PoseXYT,
    /// Position error of the final estimate, metres.
    pub position_error: Option<f64>,
    /// Heading error of the final estimate, radians.
    pub heading_error: Option<f64>,
}

/// Everything recorded at one station.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StationRecord {
    /// Position in the sequence, 0-based.
    pub index: usize,
    /// Task id.
    pub task: String,
    /// Drawing station id, when the task names one.
    pub station: Option<String>,
    /// Predicted working condition (paper §4): 0 none, 1 reflectors, 2 both, 3 walls.
    pub condition: u8,
    /// The verdict.
    pub verdict: Verdict,
    /// Planned pose.
    pub planned: PoseXYT,
    /// Final (fused) estimate.
    pub estimate: Option<PoseXYT>,
    /// Covariance of the estimate, row-major.
    pub covariance: Option<[[f64; 3]; 3]>,
    /// Estimate − plan: dx, dy (m, drawing frame), dθ (rad).
    pub error_to_plan: Option<[f64; 3]>,
    /// The move that brings the robot onto the plan (robot frame).
    pub correction: Option<Correction>,
    /// Why the verdict is what it is.
    pub reasons: Vec<String>,
    /// Every method's result.
    pub methods: Vec<MethodResult>,
    /// Reflectors predicted visible at the planned pose.
    pub reflectors_predicted: Vec<String>,
    /// Reflectors used by the final estimate.
    pub reflectors_used: Vec<String>,
    /// Reflectors left out, with the reason.
    pub reflectors_excluded: Vec<Excluded>,
    /// Walls used by the final estimate.
    pub walls_used: Vec<String>,
    /// Walls left out (flagged off-plan earlier or now), with the reason.
    pub walls_excluded: Vec<Excluded>,
    /// As-built deviations of the walls in view.
    pub as_built: Vec<WallDeviation>,
    /// What the scan shows that the drawing does not explain, and the other
    /// way round, when it does not change the verdict: many empty beams, an
    /// unplanned obstacle in view (see `pipeline::scan_check`). Absent in
    /// logs written before it existed.
    #[serde(default)]
    pub notes: Vec<String>,
    /// Where the scan came from: `simulated`, a CSV path, or a bag.
    pub scan_source: String,
    /// Ground truth, for simulated scans.
    pub truth: Option<Truth>,
}

/// Converts a nalgebra 3×3 into rows.
pub fn rows(m: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}
