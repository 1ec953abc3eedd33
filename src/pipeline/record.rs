//! What the run records for each station: the JSON the log, `report.json` and
//! the pictures are made from. Everything is metres and radians in the drawing
//! frame unless a field name says otherwise.

use crate::geom::PoseXYT;
pub use crate::localize::Excluded;
use crate::localize::MethodStatus;
pub use crate::localize::walls::WallDeviation;
use crate::verify::{Correction, Verdict};
use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// One localization method's result at a station.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    /// Method name (`arti-ref-m`, `gb-model`, `fused`, ...).
    pub method: String,
    /// `ok`, `weak: …`, `degraded: …`, or `failed: …` (its text in JSON).
    pub status: MethodStatus,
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

impl MethodResult {
    /// A method's record with its status and time, and nothing else yet.
    pub fn new(method: &str, status: MethodStatus, time_ms: f64) -> MethodResult {
        MethodResult {
            method: method.into(),
            status,
            pose: None,
            covariance: None,
            iterations: None,
            passes: None,
            residual_m: None,
            used: None,
            time_ms,
            error_to_truth: None,
        }
    }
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
    /// As-built deviations of the walls in view: their scanned faces against
    /// the drawing at the final estimate.
    pub as_built: Vec<WallDeviation>,
    /// The walls in view as estimated with the pose (`[tolerance] wall_mm` >
    /// 0): each one's offset here, the earlier stations' included.
    #[serde(default)]
    pub walls_measured: Vec<crate::localize::walls::joint::MeasuredWall>,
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

/// A localization method, by the name reports and the CLI use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Reflector extraction, association and trilateration (paper §3.1).
    ArtiRefM,
    /// Point-to-point ICP of all points, scan-to-scan, brute-force neighbours.
    AllIcp,
    /// The same with a kd-tree.
    AllKdtIcp,
    /// The same on the generated-building points only (paper §3.2.1).
    GbKdtIcp,
    /// The paper's adaptive weighting of Arti-Ref-M and Gb-Kdt-ICP (§3.2.2).
    Malobal,
    /// Point-to-line registration against the drawing's standing walls.
    GbModel,
    /// Information fusion of reflectors and `gb-model` with the integrity check.
    Fused,
}

impl Method {
    /// Every method, in report order.
    pub const ALL: [Method; 7] = [
        Method::ArtiRefM,
        Method::AllIcp,
        Method::AllKdtIcp,
        Method::GbKdtIcp,
        Method::Malobal,
        Method::GbModel,
        Method::Fused,
    ];

    /// The name in reports (`arti-ref-m`, `gb-model`, ...).
    pub const fn name(self) -> &'static str {
        match self {
            Method::ArtiRefM => "arti-ref-m",
            Method::AllIcp => "all-icp",
            Method::AllKdtIcp => "all-kdt-icp",
            Method::GbKdtIcp => "gb-kdt-icp",
            Method::Malobal => "malobal",
            Method::GbModel => "gb-model",
            Method::Fused => "fused",
        }
    }

    /// Needs the previous station's scan (the paper's scan-to-scan family).
    pub fn scan_to_scan(self) -> bool {
        matches!(
            self,
            Method::AllIcp | Method::AllKdtIcp | Method::GbKdtIcp | Method::Malobal
        )
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let k = s.trim().to_ascii_lowercase();
        if k == "reflectors" {
            return Ok(Method::ArtiRefM);
        }
        Method::ALL
            .into_iter()
            .find(|m| m.name() == k)
            .ok_or_else(|| {
                let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                format!(
                    "unknown method `{s}` (methods: reflectors, {})",
                    names.join(", ")
                )
            })
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
