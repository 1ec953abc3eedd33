//! Classifies every reflector of a scene from one noise-free scan: geometry
//! first (field of view, range), then the beams that point at it.

use super::caster::{Hit, Target};
use super::predict::{Blocker, ReflectorState, ReflectorVisibility};
use crate::geom::{Point, Pose, wrap_angle};
use crate::lidar::LidarModel;
use crate::sequence::Scene;
use std::collections::BTreeMap;
use std::f64::consts::{PI, TAU};

/// One [`ReflectorVisibility`] per `scene.reflectors`, in order.
pub(crate) fn classify_reflectors(
    scene: &Scene,
    scan: &[Option<Hit>],
    world_from_robot: &Pose,
    lidar: &LidarModel,
) -> Vec<ReflectorVisibility> {
    let mut hits = vec![0usize; scene.reflectors.len()];
    for h in scan.iter().flatten() {
        if let (Target::Reflector(i), true) = (h.target, h.range >= lidar.min_range_m)
            && let Some(n) = hits.get_mut(i)
        {
            *n += 1;
        }
    }
    let robot_from_world = world_from_robot.inverse();
    scene
        .reflectors
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let local: Point = robot_from_world * r.center;
            let d = local.coords.norm();
            let radius = (r.diameter / 2.0).max(0.0);
            let bearing = wrap_angle(local.y.atan2(local.x));
            // Half the angle the disc subtends; from inside it, everything.
            let half = if d > radius { (radius / d).asin() } else { PI };
            let toward = beams_toward(lidar, bearing, half);
            let beams_toward = toward.iter().filter(|&&b| b < scan.len()).count();
            let state = if hits[i] >= lidar.min_reflector_hits {
                ReflectorState::Visible
            } else if !fov_overlaps(lidar, bearing, half) {
                ReflectorState::OutsideFov
            } else if d - radius > lidar.max_range_m || d - radius < lidar.min_range_m {
                ReflectorState::OutOfRange
            } else {
                ReflectorState::Occluded {
                    by: blocker(scene, scan, &toward, i),
                }
            };
            ReflectorVisibility {
                index: i,
                id: r.id.clone(),
                state,
                hits: hits[i],
                beams_toward,
                range: d,
                bearing,
                angular_width: 2.0 * half,
            }
        })
        .collect()
}

/// True when some direction within `half` of `bearing` lies in the field of view.
fn fov_overlaps(lidar: &LidarModel, bearing: f64, half: f64) -> bool {
    let fov = lidar.fov_deg.to_radians();
    if fov >= TAU - 1e-9 || half >= PI {
        return true;
    }
    // Start of the reflector's extent, measured counter-clockwise from the first beam.
    let x = (bearing - half - lidar.first_beam_deg.to_radians()).rem_euclid(TAU);
    x <= fov || x + 2.0 * half >= TAU
}

/// Indices of the beams whose direction lies within `half` of `bearing`.
fn beams_toward(lidar: &LidarModel, bearing: f64, half: f64) -> Vec<usize> {
    let n = lidar.beam_count();
    let res = lidar.resolution_rad();
    if n == 0 || res.is_nan() || res <= 0.0 {
        return Vec::new();
    }
    let within = |i: usize| wrap_angle(lidar.beam_angle(i) - bearing).abs() <= half;
    let k = (half / res).ceil() as i64 + 1;
    if 2 * k + 1 >= n as i64 {
        return (0..n).filter(|&i| within(i)).collect();
    }
    let full = (lidar.fov_deg - 360.0).abs() < 1e-9;
    let rel = (bearing - lidar.first_beam_deg.to_radians()).rem_euclid(TAU);
    let centre = (rel / res).round() as i64;
    (centre - k..=centre + k)
        .filter_map(|j| {
            if full {
                Some(j.rem_euclid(n as i64) as usize)
            } else {
                (0..n as i64).contains(&j).then_some(j as usize)
            }
        })
        .filter(|&i| within(i))
        .collect()
}

/// The target most beams toward reflector `me` hit first instead of it (ties:
/// the nearest hit). `None` when no such beam hit anything else.
fn blocker(scene: &Scene, scan: &[Option<Hit>], toward: &[usize], me: usize) -> Option<Blocker> {
    let mut by: BTreeMap<Target, (usize, f64)> = BTreeMap::new();
    for h in toward
        .iter()
        .filter_map(|&b| scan.get(b).copied().flatten())
    {
        if h.target != Target::Reflector(me) {
            let e = by.entry(h.target).or_insert((0, f64::INFINITY));
            e.0 += 1;
            e.1 = e.1.min(h.range);
        }
    }
    let (target, (beams, _)) = by
        .into_iter()
        .max_by(|a, b| a.1.0.cmp(&b.1.0).then(b.1.1.total_cmp(&a.1.1)))?;
    Some(Blocker {
        kind: target.kind(),
        id: target.id(scene).unwrap_or("?").to_string(),
        target,
        beams,
    })
}
