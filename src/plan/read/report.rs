//! The summary `plansight inspect` prints, as JSON or text.

use super::role_key;
use crate::geom::Aabb;
use crate::plan::{LayerInfo, Role, SitePlan};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write;

/// What `plansight inspect` prints: version, units, extents, counts, layers and
/// the ids a task file can reference.
#[derive(Clone, Debug, Serialize)]
pub struct InspectReport {
    /// The drawing.
    pub path: std::path::PathBuf,
    /// DXF version name, e.g. `R2018 (AC1032)`; `unknown` without a header.
    pub version: String,
    /// Units the coordinates were read in (`mm`, `m`, ...).
    pub units: String,
    /// True when the units came from the caller, not `$INSUNITS`.
    pub units_overridden: bool,
    /// Metres per drawing unit.
    pub scale_to_m: f64,
    /// Extents in metres; `null` when nothing was read.
    pub extents: Option<Aabb>,
    /// Modelspace entities by DXF type name (INSERT counted once).
    pub entities: BTreeMap<String, usize>,
    /// Items by role: `wall`, `reflector`, `station`, `fixed` (always all four).
    pub roles: BTreeMap<String, usize>,
    /// Layers used in modelspace.
    pub layers: Vec<LayerInfo>,
    /// Ids a task file can reference.
    pub ids: InspectIds,
    /// What the import skipped, one sentence each.
    pub warnings: Vec<String>,
    /// Surveyed reflectors and their offsets from the drawing (`--survey`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub survey: Vec<crate::plan::SurveyedReflector>,
}

/// Ids of the plan's items, in drawing order.
#[derive(Clone, Debug, Default, Serialize)]
pub struct InspectIds {
    /// Wall ids (handles).
    pub walls: Vec<String>,
    /// Reflector ids.
    pub reflectors: Vec<String>,
    /// Station ids.
    pub stations: Vec<String>,
    /// Fixed-structure ids.
    pub fixed: Vec<String>,
}

impl InspectReport {
    /// Summarises a loaded plan.
    pub fn from_plan(plan: &SitePlan) -> InspectReport {
        let roles = [
            (Role::Wall, plan.walls.len()),
            (Role::Reflector, plan.reflectors.len()),
            (Role::Station, plan.stations.len()),
            (Role::Fixed, plan.fixed.len()),
        ]
        .into_iter()
        .map(|(r, n)| (role_key(r).to_string(), n))
        .collect();
        InspectReport {
            path: plan.path.clone(),
            version: plan.version.clone(),
            units: plan.units.name().to_string(),
            units_overridden: plan.units_overridden,
            scale_to_m: plan.scale_to_m,
            extents: (!plan.extents.is_empty()).then_some(plan.extents),
            entities: plan.entity_counts.clone(),
            roles,
            layers: plan.layers.clone(),
            ids: InspectIds {
                walls: plan.walls.iter().map(|w| w.id.clone()).collect(),
                reflectors: plan.reflectors.iter().map(|r| r.id.clone()).collect(),
                stations: plan.stations.iter().map(|s| s.id.clone()).collect(),
                fixed: plan.fixed.iter().map(|f| f.id.clone()).collect(),
            },
            warnings: plan.warnings.clone(),
            survey: plan.survey.clone(),
        }
    }

    /// A readable multi-line summary (the non-JSON output of `inspect`).
    pub fn render_text(&self) -> String {
        let mut s = String::new();
        let over = if self.units_overridden {
            ", overridden"
        } else {
            ""
        };
        let _ = writeln!(s, "{}", self.path.display());
        let _ = writeln!(s, "  version   {}", self.version);
        let _ = writeln!(
            s,
            "  units     {} ({} m per unit{over})",
            self.units, self.scale_to_m
        );
        match &self.extents {
            Some(e) => {
                let size = e.size();
                let _ = writeln!(
                    s,
                    "  extents   ({:.3}, {:.3}) .. ({:.3}, {:.3}) m, {:.2} m x {:.2} m",
                    e.min.x, e.min.y, e.max.x, e.max.y, size.x, size.y
                );
            }
            None => s.push_str("  extents   none (no geometry in modelspace)\n"),
        }
        let list = |m: &BTreeMap<String, usize>| {
            m.iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let total: usize = self.entities.values().sum();
        let _ = writeln!(s, "  entities  {total}: {}", list(&self.entities));
        let _ = writeln!(s, "  roles     {}", list(&self.roles));
        let _ = writeln!(s, "  layers    {}", self.layers.len());
        for l in &self.layers {
            let role = l.role.map_or("-", role_key);
            let _ = writeln!(s, "    {:<40} {:>6}  {role}", l.name, l.entities);
        }
        for (label, ids) in [
            ("walls", &self.ids.walls),
            ("reflectors", &self.ids.reflectors),
            ("stations", &self.ids.stations),
            ("fixed", &self.ids.fixed),
        ] {
            if !ids.is_empty() {
                let _ = writeln!(s, "  {label:<10}{}", abbreviate(ids, 12));
            }
        }
        if !self.survey.is_empty() {
            let _ = writeln!(s, "  surveyed  {} reflectors", self.survey.len());
            for l in crate::plan::survey_table(&self.survey).lines() {
                let _ = writeln!(s, "    {l}");
            }
        }
        if !self.warnings.is_empty() {
            let _ = writeln!(s, "  warnings  {}", self.warnings.len());
            for w in &self.warnings {
                let _ = writeln!(s, "    - {w}");
            }
        }
        s
    }
}

/// The first `n` ids, then how many more.
fn abbreviate(ids: &[String], n: usize) -> String {
    let shown = ids.iter().take(n).cloned().collect::<Vec<_>>().join(", ");
    match ids.len().saturating_sub(n) {
        0 => shown,
        more => format!("{shown}, … ({more} more)"),
    }
}
