//! The task file as written (TOML), before it is checked against the drawing.

use crate::lidar::LidarModel;
use crate::plan::LayerRoles;
use crate::verify::Tolerance;
use serde::Deserialize;
use toml::Spanned;

/// The whole task file. Unknown keys are errors, so a typo never silently
/// falls back to a default.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TaskFile {
    pub plan: PlanSection,
    #[serde(default)]
    pub layers: LayerRoles,
    #[serde(default)]
    pub lidar: LidarModel,
    #[serde(default)]
    pub tolerance: Tolerance,
    #[serde(default)]
    pub odometry: crate::track::OdometryModel,
    #[serde(default, rename = "task")]
    pub tasks: Vec<Spanned<TaskEntry>>,
}

/// `[plan]`: the drawing and how to read it.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct PlanSection {
    /// Path of the DXF, relative to the task file.
    pub file: Spanned<String>,
    /// Units override (`mm`, `m`, `in`, ...).
    pub units: Option<Spanned<String>>,
    /// Surveyed reflector positions (CSV), relative to the task file.
    pub survey: Option<Spanned<String>>,
}

/// One `[[task]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TaskEntry {
    pub id: Spanned<String>,
    pub station: Option<Spanned<String>>,
    pub pose: Option<Spanned<PoseEntry>>,
    /// Heading for a POINT station, or to override the drawing's.
    pub heading_deg: Option<Spanned<f64>>,
    #[serde(default)]
    pub build: Vec<Spanned<String>>,
}

/// An explicit planned pose, in drawing units and degrees.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct PoseEntry {
    pub x: f64,
    pub y: f64,
    pub heading_deg: f64,
}
