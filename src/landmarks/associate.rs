//! Association of detections (robot frame) to the drawing's reflectors (world
//! frame): gated by a prior pose, or global by pairwise distances when the prior
//! is unknown or wrong.
//!
//! # Units
//! Metres and radians; poses are `world_from_robot`.
//!
//! Ghost rejection needs the full pose fit and lives with it in
//! `localize::reflectors`; here the gates only decide who may pair with whom.

use super::extract::Detection;
use crate::geom::{Point, Pose, Vec2};
use crate::plan::Reflector;

/// One detection paired with one map reflector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// Index into the detections.
    pub detection: usize,
    /// Index into the map reflectors.
    pub reflector: usize,
    /// World-frame distance between the transformed detection and the map
    /// reflector under the pose used for gating, metres.
    pub distance: f64,
}

/// Pairs detections with map reflectors under `world_from_robot`: each
/// detection is moved to the world and may pair with a reflector closer than
/// `gate_m`; pairs are taken nearest first, one-to-one.
pub fn associate_gated(
    detections: &[Detection],
    map: &[Reflector],
    world_from_robot: &Pose,
    gate_m: f64,
) -> Vec<Match> {
    let mut cands: Vec<Match> = Vec::new();
    for (d, det) in detections.iter().enumerate() {
        let w = world_from_robot * det.center;
        for (r, refl) in map.iter().enumerate() {
            let distance = (refl.center - w).norm();
            if distance <= gate_m {
                cands.push(Match {
                    detection: d,
                    reflector: r,
                    distance,
                });
            }
        }
    }
    cands.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    let mut det_used = vec![false; detections.len()];
    let mut map_used = vec![false; map.len()];
    cands.retain(|m| {
        let free = !det_used[m.detection] && !map_used[m.reflector];
        if free {
            det_used[m.detection] = true;
            map_used[m.reflector] = true;
        }
        free
    });
    cands
}

/// Tuning of the global (prior-free) association.
#[derive(Clone, Debug, PartialEq)]
pub struct GlobalParams {
    /// A detected and a mapped pairwise distance agree when they differ by at
    /// most `tolerance_floor_m + sigma_factor·σ_pair` (σ_pair from the two
    /// detections' covariances and `map_sigma_m`), metres.
    pub tolerance_floor_m: f64,
    /// Multiple of σ_pair in the tolerance.
    pub sigma_factor: f64,
    /// Uncertainty of the drawn reflector positions, metres.
    pub map_sigma_m: f64,
    /// Triangles smaller than this (m²) give unstable headings and are skipped.
    pub min_triangle_area_m2: f64,
    /// Stop after this many distinct hypotheses.
    pub max_hypotheses: usize,
}

impl Default for GlobalParams {
    fn default() -> Self {
        GlobalParams {
            tolerance_floor_m: 0.01,
            sigma_factor: 4.0,
            map_sigma_m: 0.002,
            min_triangle_area_m2: 0.02,
            max_hypotheses: 256,
        }
    }
}

/// A pose hypothesis from three detections matched to three map reflectors
/// whose pairwise distances agree (an interpretation-tree leaf).
#[derive(Clone, Debug, PartialEq)]
pub struct Hypothesis {
    /// Rigid fit of the three pairs.
    pub world_from_robot: Pose,
    /// The three pairs.
    pub matches: [Match; 3],
}

/// Enumerates pose hypotheses from triplets of detections whose pairwise
/// distances match a triplet of map reflectors with the same orientation
/// (a mirror image is not a rigid motion). Distinct poses only (5 cm / 1°).
/// Needs ≥ 3 detections and ≥ 3 map reflectors, else it is empty.
pub fn global_hypotheses(
    detections: &[Detection],
    map: &[Reflector],
    params: &GlobalParams,
) -> Vec<Hypothesis> {
    let (nd, nm) = (detections.len(), map.len());
    let mut out: Vec<Hypothesis> = Vec::new();
    if nd < 3 || nm < 3 {
        return out;
    }
    let map_d = |a: usize, b: usize| (map[a].center - map[b].center).norm();
    // Map pairs sorted by distance, for a binary-searched first edge.
    let mut pairs: Vec<(f64, usize, usize)> = Vec::with_capacity(nm * (nm - 1) / 2);
    for a in 0..nm {
        for b in a + 1..nm {
            pairs.push((map_d(a, b), a, b));
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let tol = |i: usize, j: usize| {
        let var = detections[i].covariance.trace()
            + detections[j].covariance.trace()
            + 4.0 * params.map_sigma_m.powi(2);
        params.tolerance_floor_m + params.sigma_factor * var.max(0.0).sqrt()
    };
    let det_p = |i: usize| detections[i].center;
    for i in 0..nd {
        for j in i + 1..nd {
            for k in j + 1..nd {
                let area = cross(det_p(j) - det_p(i), det_p(k) - det_p(i)) / 2.0;
                if area.abs() < params.min_triangle_area_m2 {
                    continue;
                }
                let (dij, dik, djk) = (
                    (det_p(j) - det_p(i)).norm(),
                    (det_p(k) - det_p(i)).norm(),
                    (det_p(k) - det_p(j)).norm(),
                );
                let (tij, tik, tjk) = (tol(i, j), tol(i, k), tol(j, k));
                let lo = pairs.partition_point(|p| p.0 < dij - tij);
                for &(dab, a0, b0) in pairs[lo..].iter().take_while(|p| p.0 <= dij + tij) {
                    debug_assert!((dab - dij).abs() <= tij);
                    for (a, b) in [(a0, b0), (b0, a0)] {
                        for c in 0..nm {
                            if c == a || c == b {
                                continue;
                            }
                            if (map_d(a, c) - dik).abs() > tik || (map_d(b, c) - djk).abs() > tjk {
                                continue;
                            }
                            let map_area =
                                cross(map[b].center - map[a].center, map[c].center - map[a].center);
                            if map_area.signum() != area.signum() {
                                continue;
                            }
                            let obs = [
                                (det_p(i), map[a].center),
                                (det_p(j), map[b].center),
                                (det_p(k), map[c].center),
                            ];
                            let Some(pose) = rigid_from_pairs(&obs) else {
                                continue;
                            };
                            if out.iter().any(|h| same_pose(&h.world_from_robot, &pose)) {
                                continue;
                            }
                            let m = |d, r| Match {
                                detection: d,
                                reflector: r,
                                distance: (map[r].center - pose * det_p(d)).norm(),
                            };
                            out.push(Hypothesis {
                                world_from_robot: pose,
                                matches: [m(i, a), m(j, b), m(k, c)],
                            });
                            if out.len() >= params.max_hypotheses {
                                return out;
                            }
                        }
                    }
                }
            }
        }
    }
    out
}

/// Least-squares rigid motion taking robot-frame points onto world points
/// (2D Kabsch, closed form: θ = atan2(Σ a×b, Σ a·b) on centred points).
/// Needs ≥ 2 pairs that are not all at one point.
pub fn rigid_from_pairs(pairs: &[(Point, Point)]) -> Option<Pose> {
    if pairs.len() < 2 {
        return None;
    }
    let n = pairs.len() as f64;
    let rc = pairs.iter().fold(Vec2::zeros(), |s, p| s + p.0.coords) / n;
    let wc = pairs.iter().fold(Vec2::zeros(), |s, p| s + p.1.coords) / n;
    let (mut sc, mut ss) = (0.0, 0.0);
    for (r, w) in pairs {
        let (a, b) = (r.coords - rc, w.coords - wc);
        sc += a.dot(&b);
        ss += cross(a, b);
    }
    if sc.hypot(ss) < 1e-12 {
        return None;
    }
    let theta = ss.atan2(sc);
    let rot = nalgebra::Rotation2::new(theta);
    Some(Pose::new(wc - rot * rc, theta))
}

fn cross(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

fn same_pose(a: &Pose, b: &Pose) -> bool {
    (a.translation.vector - b.translation.vector).norm() < 0.05
        && (a.rotation.angle() - b.rotation.angle()).sin().abs() < 1f64.to_radians()
        && (a.rotation.angle() - b.rotation.angle()).cos() > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::pose;
    use approx::assert_relative_eq;

    #[test]
    fn rigid_fit_recovers_a_known_motion() {
        let truth = pose(1.0, -2.0, 0.7);
        let robot = [
            Point::new(0.0, 0.0),
            Point::new(2.0, 0.5),
            Point::new(-1.0, 3.0),
        ];
        let pairs: Vec<_> = robot.iter().map(|p| (*p, truth * p)).collect();
        let got = rigid_from_pairs(&pairs).unwrap();
        assert_relative_eq!(
            got.translation.vector,
            truth.translation.vector,
            epsilon = 1e-12
        );
        assert_relative_eq!(got.rotation.angle(), 0.7, epsilon = 1e-12);
        let same = [(robot[0], robot[0]), (robot[0], robot[0])];
        assert!(rigid_from_pairs(&same).is_none());
    }
}
