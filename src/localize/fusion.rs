//! Fusing the reflector fix and the wall registration.
//!
//! - [`fuse_information`] (plansight's `fused`): information-weighted fusion
//!   with a chi-square consistency gate. Two estimates that contradict each other
//!   beyond their combined uncertainty are never averaged into a confident pose.
//! - [`Malobal`] (the paper's MALOBAL, §3.2.2, Algorithm 1, eqs. 22–25): adaptive
//!   weights from the spread of the reflector points and the mean ICP matching
//!   distance, with a fading-memory (forgetting factor b) lidar weight.

use crate::geom::{Pose, pose, wrap_angle};
use nalgebra::{Matrix3, Vector3};

/// A pose with its covariance over (x, y, θ): metres², radians².
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEstimate {
    /// `world_from_robot`.
    pub pose: Pose,
    /// Covariance of (x, y, θ).
    pub covariance: Matrix3<f64>,
}

impl PoseEstimate {
    fn vector(&self) -> Vector3<f64> {
        Vector3::new(
            self.pose.translation.x,
            self.pose.translation.y,
            self.pose.rotation.angle(),
        )
    }
}

/// (x, y, θ) difference a − b with θ wrapped.
pub fn pose_difference(a: &Pose, b: &Pose) -> Vector3<f64> {
    Vector3::new(
        a.translation.x - b.translation.x,
        a.translation.y - b.translation.y,
        wrap_angle(a.rotation.angle() - b.rotation.angle()),
    )
}

/// Chi-square quantile, 3 degrees of freedom, 99.9 %: the default consistency gate.
pub const CHI2_3DOF_999: f64 = 16.266;

/// The outcome of fusing two estimates.
#[derive(Clone, Debug, PartialEq)]
pub enum Fusion {
    /// The two agree: the fused estimate and the squared Mahalanobis distance.
    Consistent {
        /// Information-weighted estimate.
        estimate: PoseEstimate,
        /// d² = Δᵀ (Σa + Σb)⁻¹ Δ.
        d2: f64,
    },
    /// They contradict each other: d² beyond the gate. Nothing is fused.
    Inconsistent {
        /// d² = Δᵀ (Σa + Σb)⁻¹ Δ.
        d2: f64,
    },
}

/// Information-weighted fusion with a chi-square gate on the difference.
/// Works when one covariance is huge along a direction (a degenerate wall
/// registration): that direction then comes from the other source.
pub fn fuse_information(a: &PoseEstimate, b: &PoseEstimate, gate: f64) -> Fusion {
    let diff = pose_difference(&a.pose, &b.pose);
    let s = a.covariance + b.covariance;
    let d2 = match s.try_inverse() {
        Some(si) => (diff.transpose() * si * diff)[(0, 0)],
        None => f64::INFINITY,
    };
    if !(d2.is_finite() && d2 <= gate) {
        return Fusion::Inconsistent { d2 };
    }
    let (Some(ia), Some(ib)) = (a.covariance.try_inverse(), b.covariance.try_inverse()) else {
        return Fusion::Inconsistent { d2: f64::INFINITY };
    };
    let Some(cov) = (ia + ib).try_inverse() else {
        return Fusion::Inconsistent { d2: f64::INFINITY };
    };
    // Fuse in a frame centred on `a` so the heading difference is already wrapped.
    let va = a.vector();
    let delta = cov * (ib * (-diff));
    let v = va + delta;
    Fusion::Consistent {
        estimate: PoseEstimate {
            pose: pose(v.x, v.y, wrap_angle(v.z)),
            covariance: (cov + cov.transpose()) * 0.5,
        },
        d2,
    }
}

/// The paper's MALOBAL weights (Algorithm 1, eqs. 22–25), stateful over the
/// stations of a run.
///
/// Where the paper is ambiguous, the choices are:
/// - **Eq. 25, V_s,l** is written as the x–y cross-covariance of the reflector
///   points, which can be negative; its absolute value is used, averaged over the
///   reflectors seen (points are taken in each reflector's own cluster, so the
///   spread of the reflectors across the site does not enter).
/// - **Eq. 22's constraint** W_fs (W_fl + W_fm) = 1 with W_fl + W_fm = 1 (eq. 23)
///   forces W_fs = 1 at every station, contradicting eq. 24. W_fs is read as the
///   fading-memory weight d_k b^{i−1} (eq. 24, b = 0.98) applied to the noise
///   indicators V_s,l and V_s,m over the stations so far (the lidar noise "changes
///   slowly with the working location"), and the fused pose is
///   Γ = W_fl P_l + W_fm P_m, so that eq. 22's constraint holds.
/// - V_s,l is in m², V_s,m in m, as written; the weights are therefore not
///   scale-free. This is the paper's method; plansight's default is
///   [`fuse_information`].
#[derive(Clone, Debug)]
pub struct Malobal {
    /// Forgetting factor b of eq. 24 (applied at each station as it comes).
    pub forgetting: f64,
    /// Eq. 24's sums over the stations so far, for V_s,l and V_s,m:
    /// Σ b^{i−1} V_i and Σ b^{i−1} over the stations where V was measured.
    /// Carried (each station multiplies them by b), not summed again: a
    /// run of n stations costs O(n), not O(n²).
    memory: [(f64, f64); 2],
}

/// The weights MALOBAL used at one station.
#[derive(Clone, Debug, PartialEq)]
pub struct MalobalWeights {
    /// W_f,l: weight of the reflector fix.
    pub w_reflectors: f64,
    /// W_f,m: weight of the building match.
    pub w_buildings: f64,
    /// Fading-memory V_s,l used.
    pub v_reflectors: f64,
    /// Fading-memory V_s,m used.
    pub v_buildings: f64,
}

impl MalobalWeights {
    /// MALOBAL's status: `ok`, with the weights it gave as the note.
    pub fn status(&self) -> super::MethodStatus {
        super::MethodStatus::Ok(Some(format!(
            "W_fl = {:.3}, W_fm = {:.3}",
            self.w_reflectors, self.w_buildings
        )))
    }
}

impl Default for Malobal {
    fn default() -> Self {
        Malobal {
            forgetting: 0.98,
            memory: [(0.0, 0.0); 2],
        }
    }
}

impl Malobal {
    /// Eq. 25, V_s,l: |cov(x, y)| of each reflector's points, averaged.
    pub fn reflector_spread(clusters: &[Vec<crate::geom::Point>]) -> Option<f64> {
        let vals: Vec<f64> = clusters
            .iter()
            .filter(|c| c.len() >= 2)
            .map(|c| {
                let n = c.len() as f64;
                let (mx, my) = (
                    c.iter().map(|p| p.x).sum::<f64>() / n,
                    c.iter().map(|p| p.y).sum::<f64>() / n,
                );
                (c.iter().map(|p| (p.x - mx) * (p.y - my)).sum::<f64>() / (n - 1.0)).abs()
            })
            .collect();
        (!vals.is_empty()).then(|| vals.iter().sum::<f64>() / vals.len() as f64)
    }

    /// Fuses the reflector fix `p_l` (with its V_s,l) and the building match `p_m`
    /// (with its V_s,m = mean matching distance) at the next station. Either may be
    /// missing (condition 1 or 3): the other is then taken alone.
    pub fn fuse(
        &mut self,
        p_l: Option<(&Pose, f64)>,
        p_m: Option<(&Pose, f64)>,
    ) -> Option<(Pose, MalobalWeights)> {
        // Eq. 24: d_k b^{i−1}, i = 1 the current station, normalised over the available values.
        let b = self.forgetting;
        let fade = |(num, den): &mut (f64, f64), v: Option<f64>| {
            (*num, *den) = (b * *num, b * *den);
            if let Some(v) = v.filter(|v| v.is_finite()) {
                (*num, *den) = (*num + v, *den + 1.0);
            }
            (*den > 0.0).then(|| *num / *den)
        };
        let v_l = fade(&mut self.memory[0], p_l.map(|x| x.1));
        let v_m = fade(&mut self.memory[1], p_m.map(|x| x.1));
        match (p_l, p_m) {
            (Some((pl, _)), Some((pm, _))) => {
                let (v_l, v_m) = (v_l.unwrap_or(0.0), v_m.unwrap_or(0.0));
                let total = v_l + v_m;
                // Eq. 23: each source is weighted by the other's noise indicator.
                let (wl, wm) = if total > 0.0 {
                    (v_m / total, v_l / total)
                } else {
                    (0.5, 0.5)
                };
                let d = pose_difference(pm, pl);
                let fused = pose(
                    pl.translation.x + wm * d.x,
                    pl.translation.y + wm * d.y,
                    wrap_angle(pl.rotation.angle() + wm * d.z),
                );
                Some((
                    fused,
                    MalobalWeights {
                        w_reflectors: wl,
                        w_buildings: wm,
                        v_reflectors: v_l,
                        v_buildings: v_m,
                    },
                ))
            }
            (Some((pl, _)), None) => Some((
                *pl,
                MalobalWeights {
                    w_reflectors: 1.0,
                    w_buildings: 0.0,
                    v_reflectors: v_l.unwrap_or(f64::NAN),
                    v_buildings: f64::NAN,
                },
            )),
            (None, Some((pm, _))) => Some((
                *pm,
                MalobalWeights {
                    w_reflectors: 0.0,
                    w_buildings: 1.0,
                    v_reflectors: f64::NAN,
                    v_buildings: v_m.unwrap_or(f64::NAN),
                },
            )),
            (None, None) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn est(x: f64, y: f64, th: f64, sx: f64, sy: f64, st: f64) -> PoseEstimate {
        PoseEstimate {
            pose: pose(x, y, th),
            covariance: Matrix3::from_diagonal(&Vector3::new(sx * sx, sy * sy, st * st)),
        }
    }

    #[test]
    fn equal_information_averages_and_halves_variance() {
        let a = est(1.0, 2.0, 0.1, 0.01, 0.01, 0.001);
        let b = est(1.01, 2.0, 0.101, 0.01, 0.01, 0.001);
        let Fusion::Consistent { estimate, d2 } = fuse_information(&a, &b, CHI2_3DOF_999) else {
            panic!()
        };
        assert_relative_eq!(estimate.pose.translation.x, 1.005, epsilon = 1e-12);
        assert_relative_eq!(estimate.pose.rotation.angle(), 0.1005, epsilon = 1e-12);
        assert_relative_eq!(estimate.covariance[(0, 0)], 0.5e-4, epsilon = 1e-12);
        assert_relative_eq!(d2, 0.5 + 0.5, epsilon = 1e-9);
    }

    #[test]
    fn a_degenerate_direction_comes_from_the_other_source() {
        // Walls fix y and θ well but not x; reflectors fix everything loosely.
        let walls = est(5.0, 2.000, 0.0, 1e3, 0.001, 1e-4);
        let refl = est(5.02, 2.004, 0.001, 0.005, 0.005, 0.002);
        let Fusion::Consistent { estimate, .. } = fuse_information(&walls, &refl, CHI2_3DOF_999)
        else {
            panic!()
        };
        assert_relative_eq!(estimate.pose.translation.x, 5.02, epsilon = 1e-6);
        assert!((estimate.pose.translation.y - 2.0).abs() < 0.0002);
    }

    #[test]
    fn contradicting_sources_are_not_fused() {
        let a = est(1.0, 2.0, 0.0, 0.002, 0.002, 0.001);
        let b = est(1.05, 2.0, 0.0, 0.002, 0.002, 0.001);
        assert!(
            matches!(fuse_information(&a, &b, CHI2_3DOF_999), Fusion::Inconsistent { d2 } if d2 > 100.0)
        );
    }

    #[test]
    fn heading_difference_wraps_across_pi() {
        let a = est(0.0, 0.0, std::f64::consts::PI - 0.001, 0.01, 0.01, 0.01);
        let b = est(0.0, 0.0, -std::f64::consts::PI + 0.001, 0.01, 0.01, 0.01);
        let Fusion::Consistent { estimate, .. } = fuse_information(&a, &b, CHI2_3DOF_999) else {
            panic!()
        };
        assert!((estimate.pose.rotation.angle().abs() - std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn malobal_weights_each_source_by_the_others_noise() {
        let mut m = Malobal::default();
        let pl = pose(1.0, 0.0, 0.0);
        let pm = pose(1.1, 0.0, 0.0);
        // V_sl = 1, V_sm = 3: the reflectors are three times quieter, so W_fl = 3/4.
        let (p, w) = m.fuse(Some((&pl, 1.0)), Some((&pm, 3.0))).unwrap();
        assert_relative_eq!(w.w_reflectors, 0.75);
        assert_relative_eq!(p.translation.x, 1.025, epsilon = 1e-12);
        // Condition 3: no reflectors, the match alone.
        let (p, w) = m.fuse(None, Some((&pm, 3.0))).unwrap();
        assert_eq!(w.w_buildings, 1.0);
        assert_eq!(p, pm);
        assert!(m.fuse(None, None).is_none());
    }

    #[test]
    fn malobal_memory_fades_with_b() {
        let mut m = Malobal {
            forgetting: 0.5,
            ..Malobal::default()
        };
        let p = pose(0.0, 0.0, 0.0);
        m.fuse(Some((&p, 1.0)), Some((&p, 1.0)));
        let (_, w) = m.fuse(Some((&p, 4.0)), Some((&p, 1.0))).unwrap();
        // V_sl = (4·1 + 1·0.5)/1.5 = 3.
        assert_relative_eq!(w.v_reflectors, 3.0, epsilon = 1e-12);
    }

    /// The carried sums are eq. 24's sum over every station so far, with
    /// stations where a source was missing or not finite skipped.
    #[test]
    fn malobal_memory_is_the_fading_sum_over_every_station() {
        let mut m = Malobal::default();
        let p = pose(0.0, 0.0, 0.0);
        let mut seen: Vec<f64> = Vec::new();
        for i in 0..400 {
            let v = match i % 7 {
                3 => f64::NAN,
                5 => f64::INFINITY,
                _ => 1.0 + (i as f64 * 0.37).sin().abs(),
            };
            seen.push(v);
            let l = (i % 11 != 4).then_some((&p, v));
            if l.is_none() {
                *seen.last_mut().unwrap() = f64::NAN;
            }
            let (_, w) = m.fuse(l, Some((&p, 2.0))).unwrap();
            if l.is_none() {
                // Condition 3 reports no V_s,l; the memory still fades.
                assert!(w.v_reflectors.is_nan());
                continue;
            }
            let (mut num, mut den) = (0.0, 0.0);
            for (k, v) in seen.iter().rev().enumerate() {
                if v.is_finite() {
                    num += 0.98f64.powi(k as i32) * v;
                    den += 0.98f64.powi(k as i32);
                }
            }
            assert_relative_eq!(w.v_reflectors, num / den, max_relative = 1e-12);
        }
    }

    #[test]
    fn reflector_spread_is_the_abs_cross_covariance() {
        use crate::geom::Point;
        let c = vec![
            Point::new(0.0, 0.0),
            Point::new(1.0, 1.0),
            Point::new(2.0, 2.0),
        ];
        assert_relative_eq!(Malobal::reflector_spread(&[c]).unwrap(), 1.0);
        assert!(Malobal::reflector_spread(&[vec![Point::new(0.0, 0.0)]]).is_none());
    }
}
