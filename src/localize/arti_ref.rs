//! The reflector stage of a scan (the paper's Arti-Ref-M, §3.1.2): bright
//! clusters extracted from the scan, associated with the drawing's
//! reflectors, trilaterated — and what it makes of each detection.

use super::fusion::PoseEstimate;
use super::status::{Excluded, MethodStatus};
use super::{
    FixStatus, LocalizeParams, ReflectorFix, RejectReason, WeakReason, locate_with_reflectors,
};
use crate::geom::{Point, Pose};
use crate::landmarks::{Detection, ExtractParams, extract_reflectors, nominal_diameter};
use crate::lidar::{LidarModel, Scan};
use crate::plan::Reflector;
use nalgebra::Matrix2;

/// The diameter assumed when the drawing's reflectors give none, metres.
const DEFAULT_DIAMETER_M: f64 = 0.06;

/// A scan's reflector detections and the fix made from them.
#[derive(Clone, Debug)]
pub struct ReflectorStage {
    /// Bright clusters found in the scan (robot frame).
    pub detections: Vec<Detection>,
    /// The fix: association, trilateration, the detections left out.
    pub fix: ReflectorFix,
    /// Per detection, the covariance its centre gains in the fit beyond the
    /// centre fit's own (a partly hidden column).
    pub centre_extra: Vec<Matrix2<f64>>,
}

/// `var` across the detection's beam (m²), as a covariance.
fn across_beam(d: &Detection, var: f64) -> Matrix2<f64> {
    let r = d.center.coords.norm();
    if !(r > 0.0 && var.is_finite()) {
        return Matrix2::zeros();
    }
    let t = nalgebra::Vector2::new(-d.center.y, d.center.x) / r;
    t * t.transpose() * var
}

/// True when a beam next to the detection's bright run returned from
/// something nearer than the column (a reflector or a wall edge in front of
/// it): the run then ends where the column is hidden, not where its visible
/// arc ends.
fn edge_occluded(scan: &Scan, d: &Detection, diameter: f64, wraps: bool) -> bool {
    let n = scan.ranges.len();
    if n == 0 {
        return false;
    }
    let beam = |i: i64| -> Option<f64> {
        let i = if wraps {
            i.rem_euclid(n as i64)
        } else if (0..n as i64).contains(&i) {
            i
        } else {
            return None;
        };
        Some(scan.ranges[i as usize]).filter(|r| r.is_finite())
    };
    let (first, last) = (d.beams.start as i64, d.beams.end as i64);
    [first - 1, last]
        .into_iter()
        .filter_map(beam)
        .any(|r| r < d.range - diameter)
}

/// A column partly hidden at an edge of its bright run: the known-radius fit
/// puts the centre as if the run spanned the visible arc, but the hidden part
/// may hold any share of it, so across the beam the centre is only known to
/// the column's radius (variance r²). Its range along the beam stays good.
/// Measured: a column behind another, two beams seen, fitted 64 mm across the
/// beam and rejected as inconsistent (χ² = 41) while it stood where drawn.
fn partial_view(d: &Detection, diameter: f64) -> Matrix2<f64> {
    across_beam(d, (0.5 * diameter).powi(2))
}

impl ReflectorStage {
    /// Extracts the reflectors from `scan` and localizes on `reflectors`,
    /// associating around `prior` (the global search when that fails).
    pub fn run(scan: &Scan, reflectors: &[Reflector], prior: &Pose, lidar: &LidarModel) -> Self {
        Self::search(scan, reflectors, Some(prior), lidar)
    }

    /// [`run`](Self::run) with the prior optional: without one, the global
    /// search over the whole layout (a tracker that has lost its pose).
    pub fn search(
        scan: &Scan,
        reflectors: &[Reflector],
        prior: Option<&Pose>,
        lidar: &LidarModel,
    ) -> Self {
        let diameter = nominal_diameter(reflectors).unwrap_or(DEFAULT_DIAMETER_M);
        let detections = extract_reflectors(scan, &ExtractParams::from_lidar(lidar, diameter));
        let wraps = lidar.fov_deg >= 360.0 - 1e-6;
        let centre_extra = (detections.iter())
            .map(|d| {
                if edge_occluded(scan, d, diameter, wraps) {
                    partial_view(d, diameter)
                } else {
                    Matrix2::zeros()
                }
            })
            .collect();
        let params = LocalizeParams {
            centre_extra,
            ..LocalizeParams::default()
        };
        let fix = locate_with_reflectors(&detections, reflectors, prior, &params);
        ReflectorStage {
            detections,
            fix,
            centre_extra: params.centre_extra,
        }
    }

    /// The reflector fit's settings for this scan's detections: the defaults,
    /// with [`ReflectorStage::centre_extra`].
    pub fn params(&self) -> LocalizeParams {
        LocalizeParams {
            centre_extra: self.centre_extra.clone(),
            ..LocalizeParams::default()
        }
    }

    /// The fix as Arti-Ref-M reports it.
    pub fn status(&self) -> MethodStatus {
        let n = self.detections.len();
        match &self.fix.status {
            FixStatus::Ok => MethodStatus::OK,
            FixStatus::Weak(WeakReason::TwoReflectors) => {
                MethodStatus::Weak("only two reflectors".into())
            }
            FixStatus::Weak(WeakReason::Ambiguous { alternatives }) => MethodStatus::Weak(format!(
                "{alternatives} other reflector poses fit as well (symmetric layout)"
            )),
            // With two or more detected, the fit failed because they disagree with
            // the drawing's distances (a moved reflector, a ghost), not for want of them.
            FixStatus::NotEnough if n >= 2 => MethodStatus::Failed(format!(
                "{n} bright objects detected, but no two of them fit the drawing's reflectors (one moved, or a ghost?)"
            )),
            FixStatus::NotEnough => {
                MethodStatus::Failed(format!("{n} reflector(s) detected, need 2"))
            }
        }
    }

    /// The fix as a pose estimate for fusion and verification; `None` also
    /// when only its nearness to the prior chose it among symmetric
    /// alternatives (such a pose cannot verify the plan).
    pub fn estimate(&self) -> Option<PoseEstimate> {
        if matches!(
            self.fix.status,
            FixStatus::Weak(WeakReason::Ambiguous { .. })
        ) {
            return None;
        }
        fix_estimate(&self.fix)
    }

    /// RMS of the used reflectors' centre residuals, metres.
    pub fn rms_residual(&self) -> Option<f64> {
        let r = &self.fix.residuals;
        (!r.is_empty())
            .then(|| (r.iter().map(|r| r.residual_m.powi(2)).sum::<f64>() / r.len() as f64).sqrt())
    }

    /// The associations: map reflector id and detected centre (robot frame).
    pub fn matches(&self) -> Vec<(String, Point)> {
        self.fix
            .residuals
            .iter()
            .filter_map(|r| Some((r.id.clone(), self.detections.get(r.detection)?.center)))
            .collect()
    }

    /// Each detection's returns (robot frame), for MALOBAL's reflector spread.
    pub fn clusters(&self, scan: &Scan) -> Vec<Vec<Point>> {
        self.detections
            .iter()
            .map(|d| {
                d.beams
                    .clone()
                    .filter_map(|i| scan.point(i % scan.len().max(1)))
                    .collect()
            })
            .collect()
    }

    /// The detections the fix left out, each named with why. They do not
    /// degrade a fix that the remaining reflectors make consistent.
    pub fn excluded(&self) -> Vec<Excluded> {
        let fix = &self.fix;
        fix.rejected
            .iter()
            .map(|r| match (&r.reason, fix.pose) {
                (RejectReason::Inconsistent { chi2 }, _) => Excluded {
                    id: r.nearest_id.clone().unwrap_or_else(|| "?".into()),
                    reason: format!("its detection is inconsistent with the other reflectors (χ² = {chi2:.1}): moved or surveyed wrong?"),
                },
                (RejectReason::NoReflectorInGate, Some(p)) => {
                    let w = p * self.detections[r.detection].center;
                    ghost(w)
                }
                (RejectReason::NoReflectorInGate, None) => Excluded {
                    id: format!(
                        "{UNNAMED_PREFIX} {:.1}°",
                        self.detections[r.detection].bearing.to_degrees()
                    ),
                    reason: "not used: too few reflectors for a fix".into(),
                },
            })
            .collect()
    }

    /// Re-describes, in `excluded`, the detections a failed fix left unnamed,
    /// from the final `pose`: each is the nearest drawn reflector within the
    /// association gate (moved when it sits further off than its centre noise
    /// allows), else a ghost.
    pub fn name_detections_at(
        &self,
        excluded: &mut Vec<Excluded>,
        reflectors: &[Reflector],
        pose: &Pose,
    ) {
        let gate = LocalizeParams::default().gate_m;
        excluded.retain(|e| !e.id.starts_with(UNNAMED_PREFIX));
        let unnamed = self
            .fix
            .rejected
            .iter()
            .filter(|r| matches!(r.reason, RejectReason::NoReflectorInGate));
        for r in unnamed {
            let det = &self.detections[r.detection];
            let w = pose * det.center;
            let nearest = reflectors
                .iter()
                .map(|r| (r, (r.center - w).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            // 3σ of the centre noise, and never under 20 mm (the pose's own error).
            let noise = 3.0 * det.covariance.trace().max(0.0).sqrt();
            excluded.push(match nearest {
                Some((r, dist)) if dist <= gate => Excluded {
                    id: r.id.clone(),
                    reason: if dist > noise.max(0.02) {
                        format!(
                            "detected {:.0} mm from its drawn position at the walls' pose: moved or surveyed wrong? (not used: too few reflectors for a fix)",
                            dist * 1000.0
                        )
                    } else {
                        "not used: too few reflectors for a fix (the walls carry the pose)".into()
                    },
                },
                _ => ghost(w),
            });
        }
    }
}

/// How a detection without a pose to place it is named: by its bearing.
const UNNAMED_PREFIX: &str = "bright object at bearing";

/// A bright detection at `w` (drawing frame) that no reflector explains.
fn ghost(w: Point) -> Excluded {
    Excluded {
        id: format!("bright object at ({:.3}, {:.3})", w.x, w.y),
        reason:
            "matches no reflector of the drawing: a ghost (shiny surface, hi-vis vest?), ignored"
                .into(),
    }
}

/// A fix's pose and covariance, when it has both.
pub fn fix_estimate(fix: &ReflectorFix) -> Option<PoseEstimate> {
    Some(PoseEstimate {
        pose: fix.pose?,
        covariance: fix.covariance?,
    })
}
