//! DXF → [`SitePlan`](super::SitePlan). (Being written: see issue 2.)

use super::{LayerRoles, PlanError, SitePlan, Units};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How to read a drawing.
#[derive(Clone, Debug, Default)]
pub struct ImportOptions {
    /// Units to use instead of `$INSUNITS` (several real drawings lie about theirs).
    pub units_override: Option<Units>,
    /// Layer → role patterns.
    pub roles: LayerRoles,
}

/// What `plansight inspect` prints.
#[derive(Clone, Debug, Serialize)]
pub struct InspectReport {
    /// DXF version name.
    pub version: String,
    /// Units and scale.
    pub units: String,
    /// Metres per drawing unit.
    pub scale_to_m: f64,
    /// Extents in metres.
    pub extents: crate::geom::Aabb,
    /// Modelspace entities by DXF type name.
    pub entities: BTreeMap<String, usize>,
    /// Counts by role.
    pub roles: BTreeMap<String, usize>,
}

/// Reads a drawing for `plansight inspect`.
pub fn inspect(path: &Path, opts: &ImportOptions) -> Result<InspectReport, PlanError> {
    let _ = (path, opts);
    todo!("issue 2: DXF import")
}

pub(super) fn load(path: PathBuf, opts: &ImportOptions) -> Result<SitePlan, PlanError> {
    let _ = (path, opts);
    todo!("issue 2: DXF import")
}
