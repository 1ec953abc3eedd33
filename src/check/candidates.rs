//! Where a new reflector may stand: a grid over the drawing and/or points
//! along the fixed structures, minus the footprint of every wall of the
//! drawing (built or not yet) with a clearance, the fixed structures, the
//! existing reflectors and the stations.
//!
//! # Units
//! Metres, drawing frame.

use super::advise::{AdviseError, AdviseParams};
use super::reflector_info::one_reflector_information;
use super::station::StationModel;
use crate::geom::{Point, Segment, Vec2, wrap_angle};
use crate::lidar::LidarModel;
use crate::plan::{Geometry, SitePlan};
use nalgebra::Matrix3;
use std::f64::consts::TAU;
use std::str::FromStr;

/// More candidates than this is a spacing mistake (and minutes of work).
pub const MAX_CANDIDATES: usize = 40_000;

/// Which candidate positions `advise` considers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CandidateSource {
    /// A square grid over the drawing extents.
    #[default]
    Grid,
    /// Along the fixed structures (columns, existing building), offset by the
    /// reflector radius and `fixed_gap_m`: where a reflector can be mounted.
    Fixed,
    /// Both.
    All,
}

impl FromStr for CandidateSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "grid" => Ok(CandidateSource::Grid),
            "fixed" => Ok(CandidateSource::Fixed),
            "all" | "both" => Ok(CandidateSource::All),
            other => Err(format!(
                "unknown candidate source `{other}` (use grid, fixed or all)"
            )),
        }
    }
}

/// The default grid spacing for a site: 1/40 of its larger side, 0.05–1 m.
pub fn default_spacing(plan: &SitePlan) -> f64 {
    let s = plan.extents.size();
    (s.x.max(s.y) / 40.0).clamp(0.05, 1.0)
}

/// Candidate centres for a reflector of `radius`, best-effort deduplicated,
/// in a deterministic order. `stations` are the planned positions.
pub fn candidate_positions(
    plan: &SitePlan,
    stations: &[Point],
    radius: f64,
    spacing: f64,
    params: &AdviseParams,
) -> Result<Vec<Point>, AdviseError> {
    let e = &plan.extents;
    let size = e.size();
    let (nx, ny) = (
        (size.x / spacing).floor() as usize + 1,
        (size.y / spacing).floor() as usize + 1,
    );
    let mut raw = Vec::new();
    if matches!(
        params.candidates,
        CandidateSource::Grid | CandidateSource::All
    ) {
        if nx.saturating_mul(ny) > MAX_CANDIDATES {
            return Err(AdviseError::TooManyCandidates {
                count: nx.saturating_mul(ny),
                spacing,
            });
        }
        // Centred in the extents, so the margins are equal.
        let x0 = e.min.x + (size.x - (nx - 1) as f64 * spacing) / 2.0;
        let y0 = e.min.y + (size.y - (ny - 1) as f64 * spacing) / 2.0;
        for j in 0..ny {
            for i in 0..nx {
                raw.push(Point::new(x0 + i as f64 * spacing, y0 + j as f64 * spacing));
            }
        }
    }
    if matches!(
        params.candidates,
        CandidateSource::Fixed | CandidateSource::All
    ) {
        let offset = radius + params.fixed_gap_m;
        for f in &plan.fixed {
            along(&f.geometry, offset, spacing, &mut raw);
            if raw.len() > MAX_CANDIDATES {
                return Err(AdviseError::TooManyCandidates {
                    count: raw.len(),
                    spacing,
                });
            }
        }
    }
    let keep = |p: &Point| e.contains(p, 1e-9) && is_clear(plan, stations, p, radius, params);
    let mut out: Vec<Point> = Vec::with_capacity(raw.len());
    for p in raw.into_iter().filter(keep) {
        if !out.iter().any(|q| (q - p).norm() < 1e-6) {
            out.push(p);
        }
    }
    Ok(out)
}

/// Points beside an outline, `offset` off it on both sides, every `spacing`.
fn along(g: &Geometry, offset: f64, spacing: f64, out: &mut Vec<Point>) {
    match g {
        Geometry::Circle { center, radius } => {
            let r = radius + offset;
            let n = ((std::f64::consts::TAU * r / spacing).ceil() as usize).clamp(4, 720);
            for i in 0..n {
                let a = i as f64 * std::f64::consts::TAU / n as f64;
                out.push(center + Vec2::new(a.cos(), a.sin()) * r);
            }
        }
        Geometry::Polyline { .. } => {
            for s in g.segments() {
                let len = s.length();
                if len.is_nan() || len <= 0.0 {
                    continue;
                }
                let d = (s.b - s.a) / len;
                let n = Vec2::new(-d.y, d.x);
                let k = (len / spacing).ceil().max(1.0) as usize;
                for i in 0..k {
                    // Midpoints of k equal pieces: never on a corner.
                    let p = s.at((i as f64 + 0.5) / k as f64);
                    out.push(p + n * offset);
                    out.push(p - n * offset);
                }
            }
        }
    }
}

/// True when a reflector of `radius` at `p` clears every wall (by
/// `wall_clearance_m`), fixed structure (by `fixed_gap_m`, slightly less so
/// points placed along them stay), existing reflector and station.
pub fn is_clear(
    plan: &SitePlan,
    stations: &[Point],
    p: &Point,
    radius: f64,
    params: &AdviseParams,
) -> bool {
    let walls = plan
        .walls
        .iter()
        .all(|w| clears(&w.geometry, p, radius + params.wall_clearance_m));
    let fixed = plan
        .fixed
        .iter()
        .all(|f| clears(&f.geometry, p, radius + params.fixed_gap_m * 0.99));
    let reflectors = plan
        .reflectors
        .iter()
        .all(|r| (r.center - p).norm() >= r.diameter / 2.0 + radius + params.wall_clearance_m);
    let stations = stations
        .iter()
        .all(|s| (s - p).norm() >= params.station_clearance_m + radius);
    walls && fixed && reflectors && stations
}

/// True when `p` is outside `g` (if closed) and at least `d` from its outline.
fn clears(g: &Geometry, p: &Point, d: f64) -> bool {
    match g {
        Geometry::Circle { center, radius } => (p - center).norm() >= radius + d,
        Geometry::Polyline { points, closed } => {
            let segs = g.segments();
            let near = segs.iter().any(|s: &Segment| s.distance(p) < d);
            let inside = *closed && points.len() > 2 && crate::geom::polygon_contains(points, p);
            !(near || inside)
        }
    }
}

/// The pose information a reflector of `radius` at `c` adds at station `s`,
/// or `None` when fewer than `min_reflector_hits` beams reach it. Only the
/// beams toward it are cast, each up to the candidate's surface.
pub(crate) fn candidate_information(
    s: &StationModel,
    c: &Point,
    radius: f64,
    lidar: &LidarModel,
    min_cos: f64,
) -> Option<Matrix3<f64>> {
    // The beams start at the lidar (`[lidar] mount`).
    let at = &s.lidar_pose;
    let m = at.inverse_transform_point(c);
    let d = m.coords.norm();
    if d <= radius || d - radius > lidar.max_range_m || d - radius < lidar.min_range_m {
        return None;
    }
    let bearing = m.y.atan2(m.x);
    let half = (radius / d).asin();
    let origin = Point::from(at.translation.vector);
    let heading = at.rotation.angle();
    let mut points = Vec::new();
    for i in beams_toward(lidar, bearing, half) {
        let a = lidar.beam_angle(i);
        let v = Vec2::new(a.cos(), a.sin());
        let along = v.dot(&m.coords);
        let lat = v.x * m.y - v.y * m.x;
        if lat.abs() >= radius || along <= 0.0 {
            continue;
        }
        let r = along - (radius * radius - lat * lat).sqrt();
        if r < lidar.min_range_m || r > lidar.max_range_m {
            continue;
        }
        let w = Vec2::new((heading + a).cos(), (heading + a).sin());
        if s.caster.cast_ray(&origin, &w, r).is_some() {
            continue; // something stands in front of it
        }
        points.push(Point::from(v * r));
    }
    (points.len() >= lidar.min_reflector_hits)
        .then(|| one_reflector_information(&points, c, radius, at, lidar, min_cos))
        .map(|i| lidar.mount.robot_information(at, &i))
}

/// Indices of the beams within `half` of `bearing` (lidar frame).
fn beams_toward(lidar: &LidarModel, bearing: f64, half: f64) -> Vec<usize> {
    let n = lidar.beam_count();
    let res = lidar.resolution_rad();
    if n == 0 || res.is_nan() || res <= 0.0 {
        return Vec::new();
    }
    let full = (lidar.fov_deg - 360.0).abs() < 1e-9;
    let rel = (bearing - lidar.first_beam_deg.to_radians()).rem_euclid(TAU);
    let centre = (rel / res).round() as i64;
    let k = (half / res).ceil() as i64 + 1;
    (centre - k..=centre + k)
        .filter_map(|j| {
            if full {
                Some(j.rem_euclid(n as i64) as usize)
            } else {
                (0..n as i64).contains(&j).then_some(j as usize)
            }
        })
        .filter(|&i| wrap_angle(lidar.beam_angle(i) - bearing).abs() <= half)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x0: f64, y0: f64, s: f64) -> Geometry {
        Geometry::Polyline {
            points: vec![
                Point::new(x0, y0),
                Point::new(x0 + s, y0),
                Point::new(x0 + s, y0 + s),
                Point::new(x0, y0 + s),
            ],
            closed: true,
        }
    }

    #[test]
    fn clearance_excludes_inside_and_near_an_outline() {
        let g = square(0.0, 0.0, 1.0);
        assert!(!clears(&g, &Point::new(0.5, 0.5), 0.3), "inside");
        assert!(!clears(&g, &Point::new(1.2, 0.5), 0.3), "0.2 m off");
        assert!(clears(&g, &Point::new(1.31, 0.5), 0.3), "0.31 m off");
        let c = Geometry::Circle {
            center: Point::new(0.0, 0.0),
            radius: 0.2,
        };
        assert!(!clears(&c, &Point::new(0.45, 0.0), 0.3));
        assert!(clears(&c, &Point::new(0.55, 0.0), 0.3));
    }

    #[test]
    fn points_along_a_column_sit_at_the_offset_on_both_sides() {
        let mut out = Vec::new();
        along(&square(0.0, 0.0, 1.0), 0.1, 0.5, &mut out);
        // 4 sides × 2 pieces × 2 sides.
        assert_eq!(out.len(), 16);
        let g = square(0.0, 0.0, 1.0);
        let outside = out.iter().filter(|p| clears(&g, p, 0.099)).count();
        assert_eq!(outside, 8, "half lie outside, 0.1 m off the outline");
    }

    #[test]
    fn candidate_source_parses() {
        assert_eq!("GRID".parse::<CandidateSource>(), Ok(CandidateSource::Grid));
        assert_eq!(
            "fixed".parse::<CandidateSource>(),
            Ok(CandidateSource::Fixed)
        );
        assert!("trees".parse::<CandidateSource>().is_err());
    }
}
