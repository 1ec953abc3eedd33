//! As-built check: how far each standing wall's scanned faces sit from the drawing.

use crate::geom::{Point, Pose};
use crate::localize::icp::{ModelOwner, WallModel};
use serde::{Deserialize, Serialize};

/// As-built deviation of one standing wall against the drawing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WallDeviation {
    /// Wall id.
    pub wall: String,
    /// Scan points on its faces.
    pub points: usize,
    /// Signed offset of the scanned face along its outward normal, metres
    /// (positive: the wall stands proud of the drawing, toward the sensor).
    pub offset_m: f64,
    /// Rotation of the scanned face against the drawing, radians.
    pub angle_rad: f64,
    /// Outside the as-built tolerance: left out of the matching from now on.
    pub flagged: bool,
}

/// Scan points closer than this to a face are taken as lying on it, metres.
const FACE_GATE_M: f64 = 0.08;
/// Fewest points for a face's offset and angle to be reported.
const MIN_POINTS: usize = 8;

/// Deviations of the walls of `model` seen in `points` (robot frame) from `pose`.
/// Offsets are along each face's outward normal (positive: the built face
/// stands proud of the drawn one); the angle is the least-squares slope of the
/// residuals along the face with the most points.
pub fn wall_deviations(
    model: &WallModel,
    points: &[Point],
    pose: &Pose,
    tolerance_m: f64,
) -> Vec<WallDeviation> {
    let sensor = Point::from(pose.translation.vector);
    let grid = model.grid();
    let enclosing = grid.enclosing(&sensor);
    // Per face: (along-face coordinate, outward residual).
    let mut per_face: std::collections::BTreeMap<usize, Vec<(f64, f64)>> = Default::default();
    for p in points {
        let w = pose * p;
        let accept = |s: &crate::localize::icp::ModelSegment| s.seen_from(&sensor, &enclosing);
        let Some((k, d)) = grid.nearest_where(&w, accept) else {
            continue;
        };
        if d > FACE_GATE_M {
            continue;
        }
        let s = &grid.segments()[k];
        let out = s.front(&enclosing).unwrap_or_else(|| {
            // A thin face: outward is the side the sensor is on.
            if s.normal.dot(&(sensor - s.segment.a)) >= 0.0 {
                s.normal
            } else {
                -s.normal
            }
        });
        let dir = (s.segment.b - s.segment.a).normalize();
        per_face
            .entry(k)
            .or_default()
            .push(((w - s.segment.a).dot(&dir), out.dot(&(w - s.segment.a))));
    }
    // Group faces by wall.
    let mut per_wall: std::collections::BTreeMap<usize, Vec<Vec<(f64, f64)>>> = Default::default();
    for (k, v) in per_face {
        per_wall
            .entry(grid.segments()[k].owner)
            .or_default()
            .push(v);
    }
    per_wall
        .into_iter()
        .filter_map(|(owner, faces)| {
            let ModelOwner::Wall(_, id) = model.owner(owner) else {
                return None;
            };
            let n: usize = faces.iter().map(Vec::len).sum();
            if n < MIN_POINTS {
                return None;
            }
            let offset = faces.iter().flatten().map(|(_, r)| r).sum::<f64>() / n as f64;
            let best = faces.iter().max_by_key(|f| f.len())?;
            let angle = slope(best).atan();
            let flagged = offset.abs() > tolerance_m;
            Some(WallDeviation {
                wall: id.clone(),
                points: n,
                offset_m: offset,
                angle_rad: angle,
                flagged,
            })
        })
        .collect()
}

/// Least-squares slope of r against s.
fn slope(v: &[(f64, f64)]) -> f64 {
    let n = v.len() as f64;
    let (ms, mr) = (
        v.iter().map(|x| x.0).sum::<f64>() / n,
        v.iter().map(|x| x.1).sum::<f64>() / n,
    );
    let sxx: f64 = v.iter().map(|x| (x.0 - ms).powi(2)).sum();
    let sxr: f64 = v.iter().map(|x| (x.0 - ms) * (x.1 - mr)).sum();
    if sxx > 1e-12 { sxr / sxx } else { 0.0 }
}
