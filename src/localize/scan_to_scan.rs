//! The paper's scan-to-scan family (§3.2.1): All-ICP, All-Kdt-ICP and
//! Gb-Kdt-ICP match this station's points to the previous station's, placed
//! at the previous estimate — and how each reports its result.

use super::arti_ref::ReflectorStage;
use super::fusion::{Malobal, MalobalWeights, PoseEstimate};
use super::icp::{
    FaceKey, LabelTolerance, NeighbourSearch, PointIcpError, PointRegistration, PointToPointParams,
    WallModel, register_points_to_points,
};
use super::status::MethodStatus;
use crate::geom::{Point, Pose};
use crate::lidar::{LidarModel, Scan};
use std::time::Instant;

/// Registers `source` (robot frame) to `previous` (the previous station's
/// points, its robot frame) placed at `previous_pose`, from `start`, with
/// the paper's point-to-point ICP tuned to the range noise `sigma_m`.
pub fn match_previous(
    source: &[Point],
    previous: &[Point],
    previous_pose: &Pose,
    start: &Pose,
    search: NeighbourSearch,
    sigma_m: f64,
) -> Result<PointRegistration, PointIcpError> {
    let target: Vec<Point> = previous.iter().map(|p| previous_pose * p).collect();
    register_points_to_points(
        source,
        &target,
        start,
        &PointToPointParams {
            search,
            ..PointToPointParams::for_range_noise(sigma_m)
        },
    )
}

impl PointRegistration {
    /// The match as the paper's methods report it: weak when it did not
    /// converge or leaves a direction unconstrained.
    pub fn status(&self) -> MethodStatus {
        if !self.converged {
            MethodStatus::Weak("did not converge".into())
        } else if self.degenerate > 0 {
            MethodStatus::Weak(format!(
                "{} direction(s) not constrained by the matched points",
                self.degenerate
            ))
        } else {
            MethodStatus::OK
        }
    }
}

/// A result farther than `tolerance_m` from the fused estimate `fused`: it
/// converged and is constrained, yet matched the wrong structure (the other
/// face of a wall, a look-alike room). Reported as it is, it would be a
/// confident wrong pose, so an `ok` becomes weak.
pub fn flag_mismatch(
    status: MethodStatus,
    pose: &Pose,
    fused: &Pose,
    tolerance_m: f64,
) -> MethodStatus {
    let MethodStatus::Ok(note) = status else {
        return status;
    };
    let d =
        (fused.translation.x - pose.translation.x).hypot(fused.translation.y - pose.translation.y);
    if d <= tolerance_m {
        return MethodStatus::Ok(note);
    }
    let note = note.map_or(String::new(), |n| format!("{n}; "));
    MethodStatus::Weak(format!(
        "{note}{:.0} mm from the fused estimate, beyond the {:.0} mm placement tolerance",
        d * 1e3,
        tolerance_m * 1e3
    ))
}

/// The previous station, for the paper's scan-to-scan methods.
#[derive(Clone, Debug)]
pub struct PreviousStation {
    /// Its final estimate.
    pub pose: Pose,
    /// All its returned points, robot frame.
    pub all_points: Vec<Point>,
    /// Its building points (labelled as built walls by the prediction), robot frame.
    pub building_points: Vec<Point>,
    /// The wall faces it saw: at least [`FACE_SEEN_POINTS`] of its building
    /// points on each, on the face turned toward it
    /// ([`WallModel::facing_faces`]). The next station's `gb-kdt-icp`
    /// matches its Gb points on these faces ([`WallModel::on_faces_among`]).
    pub faces: Vec<FaceKey>,
    /// Of its building points, how many lay on faces the station before it
    /// saw: what its `gb-kdt-icp` matched (0 at the first station).
    pub matched_building_points: usize,
}

/// Returns on a face for a station to have seen it: fewer are labelling
/// noise where two faces meet (a return at a corner put on the face round it).
pub const FACE_SEEN_POINTS: usize = 5;

/// The label tolerance around a reflector fix: three standard deviations of
/// its position and heading, plus the range noise, and never under 2 cm / 0.1°
/// (a fix's covariance is optimistic when only a few reflectors fit).
pub fn fix_label_tolerance(fix: &PoseEstimate, lidar: &LidarModel) -> LabelTolerance {
    let c = &fix.covariance;
    let pos = (c[(0, 0)] + c[(1, 1)]).max(0.0).sqrt();
    let head = c[(2, 2)].max(0.0).sqrt();
    LabelTolerance {
        base_m: (3.0 * pos + 3.0 * lidar.range_sigma_m).max(0.02),
        per_metre: (3.0 * head).max(0.1f64.to_radians()),
    }
}

fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let v = f();
    (v, t.elapsed().as_secs_f64() * 1000.0)
}

/// One scan's points as the paper's methods see them: all of them, the Gb
/// points (on the drawing's built walls), and of those the ones on faces the
/// previous station saw too.
#[derive(Clone, Debug)]
pub struct GbPoints {
    /// Every return, robot frame.
    pub all: Vec<Point>,
    /// The returns labelled as built walls, robot frame.
    pub building: Vec<Point>,
    /// Per beam, the face turned toward the lidar that its Gb point lies on.
    pub facing: Vec<Option<usize>>,
    /// Gb-Kdt-ICP's source: the Gb points on faces the previous station saw
    /// (a wall built since, one seen from its other side or hidden from
    /// there has no partner in its scan).
    pub matched: Vec<Point>,
    /// Time to pick the faces and the matched points out, ms.
    pub select_ms: f64,
}

impl GbPoints {
    /// Labels `scan` against `model` at `label_pose` (the reflector fix, as
    /// the paper's Algorithm 1 starts from it; else the prior) within
    /// `tolerance`.
    pub fn label(
        model: &WallModel,
        scan: &Scan,
        label_pose: &Pose,
        tolerance: &LabelTolerance,
        intensity_threshold: f64,
        previous: Option<&PreviousStation>,
    ) -> GbPoints {
        let all: Vec<Point> = scan.points().into_iter().map(|(_, p)| p).collect();
        let faces = model.building_faces(scan, label_pose, intensity_threshold, tolerance);
        let building: Vec<Point> = (0..scan.len())
            .filter(|&i| faces[i].is_some())
            .filter_map(|i| scan.point(i))
            .collect();
        let (facing, t_facing) = timed(|| model.facing_faces(scan, label_pose, &faces));
        let (matched, t_overlap) = timed(|| match previous {
            Some(prev) => {
                let old = model.on_faces_among(&prev.faces, &facing);
                (0..scan.len())
                    .filter(|&i| old[i])
                    .filter_map(|i| scan.point(i))
                    .collect()
            }
            None => Vec::new(),
        });
        GbPoints {
            all,
            building,
            facing,
            matched,
            select_ms: t_facing + t_overlap,
        }
    }

    /// What the next station needs of this one, estimated at `pose`.
    pub fn into_previous(self, pose: Pose, model: &WallModel) -> PreviousStation {
        PreviousStation {
            pose,
            faces: model.faces_seen(&self.facing, FACE_SEEN_POINTS),
            matched_building_points: self.matched.len(),
            all_points: self.all,
            building_points: self.building,
        }
    }
}

/// One of the paper's scan-to-scan results.
#[derive(Clone, Debug)]
pub struct PaperMatch {
    /// `all-icp`, `all-kdt-icp` or `gb-kdt-icp`.
    pub method: &'static str,
    /// The registration, or why there is none.
    pub result: Result<PointRegistration, String>,
    /// Its time, ms (Gb-Kdt-ICP's with picking its points out).
    pub time_ms: f64,
}

/// The paper's family on one scan, in its order: All-ICP and All-Kdt-ICP
/// (when `all_points`), then Gb-Kdt-ICP, each from `start` against the
/// previous station's points.
pub fn match_family(
    points: &GbPoints,
    previous: Option<&PreviousStation>,
    start: &Pose,
    sigma_m: f64,
    all_points: bool,
) -> Vec<PaperMatch> {
    let mut runs: Vec<(&'static str, NeighbourSearch, bool)> =
        vec![("gb-kdt-icp", NeighbourSearch::KdTree, true)];
    if all_points {
        runs.insert(0, ("all-kdt-icp", NeighbourSearch::KdTree, false));
        runs.insert(0, ("all-icp", NeighbourSearch::BruteForce, false));
    }
    let run = |(method, search, gb): (&'static str, NeighbourSearch, bool)| {
        let Some(prev) = previous else {
            let result = Err("no previous station to match".to_string());
            return PaperMatch {
                method,
                result,
                time_ms: 0.0,
            };
        };
        let (src, tgt) = if gb {
            (&points.matched, &prev.building_points)
        } else {
            (&points.all, &prev.all_points)
        };
        let (r, t) = timed(|| match_previous(src, tgt, &prev.pose, start, search, sigma_m));
        PaperMatch {
            method,
            result: r.map_err(|e| e.to_string()),
            time_ms: if gb { t + points.select_ms } else { t },
        }
    };
    runs.into_iter().map(run).collect()
}

/// MALOBAL (§3.2.2) at one scan: the reflector fix of `reflectors` and
/// Gb-Kdt-ICP's match with the paper's adaptive weights — but not a match
/// that leaves a direction unconstrained: that direction is a guess (4.4 m
/// off at demo S11, on 6 pairs). The pose, the weights, and the status
/// (noting a match left out when there was a previous station).
pub fn malobal_at(
    malobal: &mut Malobal,
    reflectors: &ReflectorStage,
    scan: &Scan,
    gb_kdt: Option<&PointRegistration>,
    has_previous: bool,
) -> (Option<(Pose, MalobalWeights)>, MethodStatus) {
    let gb_kdt = gb_kdt
        .filter(|r| r.degenerate == 0)
        .map(|r| (r.pose, r.mean_pair_distance));
    let v_sl = Malobal::reflector_spread(&reflectors.clusters(scan));
    let mal = malobal.fuse(
        reflectors.fix.pose.as_ref().zip(v_sl),
        gb_kdt.as_ref().map(|(p, v)| (p, *v)),
    );
    let mut status = match &mal {
        Some((_, w)) => w.status(),
        None => MethodStatus::Failed("neither reflectors nor a building match".into()),
    };
    if gb_kdt.is_none() && has_previous {
        status = status.with_suffix(" (gb-kdt-icp left out: no constrained match)");
    }
    (mal, status)
}
