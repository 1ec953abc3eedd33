//! The as-built walls over a run: each station's measurement of the walls in
//! view becomes the prior of the next, so a wall's offset is combined by
//! information station after station (not overwritten), and at the end each
//! wall is judged against its tolerance.

use super::Tolerance;
use crate::localize::walls::joint::{MeasuredWall, OffsetBelief, THICKNESS_SIGMA_M};
use crate::localize::walls::map::{JointBelief, WallMap};
use crate::plan::Geometry;
use crate::sequence::Project;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// A component counts as measured when its σ is below this share of its prior's.
const MEASURED_SHARE: f64 = 0.7;

/// One wall (or fixed structure) as built, for the site engineer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AsBuiltWall {
    /// Wall or fixed-structure id.
    pub id: String,
    /// Its DXF layer.
    pub layer: String,
    /// `wall` or `fixed`.
    pub kind: String,
    /// Shift along `normal`, millimetres (+: the way `normal` points).
    pub offset_mm: f64,
    /// σ of `offset_mm`.
    pub offset_sigma_mm: f64,
    /// Rotation about the wall's centre, degrees (counter-clockwise +).
    pub rotation_deg: f64,
    /// σ of `rotation_deg`.
    pub rotation_sigma_deg: f64,
    /// Shift along the wall, millimetres, where an end was seen.
    pub along_mm: Option<f64>,
    /// σ of `along_mm`.
    pub along_sigma_mm: Option<f64>,
    /// Its thickness as built, millimetres, where both sides were seen.
    pub thickness_mm: Option<f64>,
    /// σ of `thickness_mm`.
    pub thickness_sigma_mm: Option<f64>,
    /// The drawing-frame direction of a positive `offset_mm`: the left normal
    /// of the wall's longest drawn edge.
    pub normal: [f64; 2],
    /// The stations that saw it, in order.
    pub stations: Vec<String>,
    /// Within `[tolerance] wall_mm` (`fixed_mm` for a fixed structure) and
    /// `wall_deg` (a rotation is judged only where the scans resolved it to
    /// half the tolerance).
    pub within_tolerance: bool,
    /// Left out of the pose as built off-plan.
    pub left_out: bool,
    /// The full estimate: mean and covariance of (normal shift m, along shift
    /// m, rotation rad, thickness change m).
    pub estimate: OffsetBelief,
}

/// What is known of each wall so far.
#[derive(Clone, Debug, Default)]
pub struct AsBuiltMap {
    walls: BTreeMap<String, Entry>,
    /// The walls kept in the pose, with their correlations (shared with the
    /// station parameters that localize with it; copied on update only).
    map: Arc<WallMap>,
}

#[derive(Clone, Debug)]
struct Entry {
    latest: MeasuredWall,
    stations: Vec<String>,
    left_out: bool,
    along_seen: bool,
    thickness_seen: bool,
}

impl AsBuiltMap {
    /// Takes in what station `station` measured: the walls' joint posterior
    /// there (`joint`: their priors from the earlier stations included)
    /// replaces their belief, and the walls correlated with them follow.
    pub fn update(
        &mut self,
        station: &str,
        measured: &[MeasuredWall],
        joint: Option<&JointBelief>,
        tol: &Tolerance,
    ) {
        if let Some(j) = joint {
            Arc::make_mut(&mut self.map).update(j);
        }
        for m in measured {
            let e = self.walls.entry(m.id.clone()).or_insert_with(|| Entry {
                latest: m.clone(),
                stations: Vec::new(),
                left_out: false,
                along_seen: false,
                thickness_seen: false,
            });
            if !e.stations.iter().any(|s| s == station) {
                e.stations.push(station.to_string());
            }
            e.left_out |= m.left_out;
            // A wall left out keeps the belief it had while it was trusted,
            // unless it never had one.
            if !m.left_out || e.stations.len() == 1 {
                e.latest = m.clone();
            }
            let s = m.offset.sigma();
            let shift = if m.fixed { tol.fixed_mm } else { tol.wall_mm } / 1000.0;
            e.along_seen |= s[1] < MEASURED_SHARE * shift;
            e.thickness_seen |= s[3] < MEASURED_SHARE * THICKNESS_SIGMA_M.min(shift);
        }
    }

    /// The beliefs to localize the next station with (the walls left out
    /// leave the scene; their belief is the one they had while trusted).
    pub fn map(&self) -> &Arc<WallMap> {
        &self.map
    }

    /// The walls left out of the pose as built off-plan.
    pub fn left_out(&self) -> Vec<String> {
        (self.walls.iter())
            .filter(|(_, e)| e.left_out)
            .map(|(id, _)| id.clone())
            .collect()
    }

    /// True when no wall has been measured.
    pub fn is_empty(&self) -> bool {
        self.walls.is_empty()
    }

    /// Every wall measured, judged against `tol`, with its layer and drawn
    /// thickness from `project`.
    pub fn walls(&self, project: &Project, tol: &Tolerance) -> Vec<AsBuiltWall> {
        (self.walls.iter())
            .map(|(id, e)| {
                let m = &e.latest;
                // The map's belief, later stations' included, where it has one.
                let belief = self.map.belief(id);
                let b = belief.as_ref().unwrap_or(&m.offset);
                let s = b.sigma();
                let drawn = project
                    .plan
                    .walls
                    .iter()
                    .map(|w| (&w.id, &w.source.layer, &w.geometry))
                    .chain(
                        (project.plan.fixed.iter()).map(|f| (&f.id, &f.source.layer, &f.geometry)),
                    )
                    .find(|(wid, _, _)| *wid == id);
                let layer = drawn.map(|d| d.1.clone()).unwrap_or_default();
                let thickness = drawn.and_then(|d| drawn_thickness(d.2, m.normal));
                // A rotation the scans could not resolve (σ over half the
                // tolerance: a column, a short plate) is not judged.
                let turn_tol = tol.wall_deg.to_radians();
                let shift_tol = if m.fixed { tol.fixed_mm } else { tol.wall_mm } / 1000.0;
                let turned = s[2] < 0.5 * turn_tol && b.mean[2].abs() > turn_tol;
                let within = b.mean[0].abs() <= shift_tol && !turned;
                AsBuiltWall {
                    id: id.clone(),
                    layer,
                    kind: if m.fixed { "fixed" } else { "wall" }.into(),
                    offset_mm: b.mean[0] * 1000.0,
                    offset_sigma_mm: s[0] * 1000.0,
                    rotation_deg: b.mean[2].to_degrees(),
                    rotation_sigma_deg: s[2].to_degrees(),
                    along_mm: e.along_seen.then_some(b.mean[1] * 1000.0),
                    along_sigma_mm: e.along_seen.then_some(s[1] * 1000.0),
                    thickness_mm: (e.thickness_seen)
                        .then_some(thickness.map(|t| (t + b.mean[3]) * 1000.0))
                        .flatten(),
                    thickness_sigma_mm: (e.thickness_seen && thickness.is_some())
                        .then_some(s[3] * 1000.0),
                    normal: m.normal,
                    stations: e.stations.clone(),
                    within_tolerance: within && !e.left_out,
                    left_out: e.left_out,
                    estimate: b.clone(),
                }
            })
            .collect()
    }
}

/// A closed outline's extent across `normal`, metres.
fn drawn_thickness(g: &Geometry, normal: [f64; 2]) -> Option<f64> {
    let Geometry::Polyline {
        points,
        closed: true,
    } = g
    else {
        return None;
    };
    let d = |p: &crate::geom::Point| p.x * normal[0] + p.y * normal[1];
    let lo = points.iter().map(d).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(d).fold(f64::NEG_INFINITY, f64::max);
    (hi > lo).then_some(hi - lo)
}
