//! Scan segmentation of §3.1.1: the NaN-aware median filter and the adaptive
//! breakpoint clustering (eqs. 2–3).
//!
//! # Units
//! Beam angles in radians (robot frame), ranges in metres (`NaN` = no return).
//!
//! Δφ in the breakpoint threshold is the actual angle between the two beams,
//! which equals the lidar resolution except across the 360° seam.

use std::f64::consts::TAU;

/// A cluster of consecutive returned beams: `len` beams from `start`, indices
/// modulo the scan length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cluster {
    /// First beam.
    pub start: usize,
    /// Number of beams.
    pub len: usize,
}

/// Breakpoint threshold of the adaptive clustering, eq. (3):
/// t = ρ_{i−1}·sin Δφ / sin(λ − Δφ) + σ_ρ.
pub fn breakpoint_threshold(rho_prev: f64, dphi: f64, lambda: f64, sigma: f64) -> f64 {
    rho_prev * dphi.sin() / (lambda - dphi).sin() + sigma
}

/// True when the scan closes on itself: the step from the last beam back to the
/// first is at most 2.5 resolutions (a 360° scanner).
pub fn is_full_circle(angles: &[f64], resolution_rad: f64) -> bool {
    angles.len() >= 3 && {
        let gap = (angles[0] - angles[angles.len() - 1]).rem_euclid(TAU);
        gap > 0.0 && gap <= 2.5 * resolution_rad
    }
}

/// NaN-aware median filter. A no-return stays a no-return (never invented);
/// a return is replaced by the median of the returns in its window. With an
/// even count the middle value closer to the beam's own range is taken, so a
/// depth edge is never averaged into a point in mid-air. `wrap` closes the window
/// across the 360° seam.
pub fn median_filter(ranges: &[f64], window: usize, wrap: bool) -> Vec<f64> {
    let n = ranges.len();
    let half = window / 2;
    if half == 0 || n == 0 {
        return ranges.to_vec();
    }
    if half == 1 {
        return median3(ranges, wrap);
    }
    median_sorted(ranges, half, wrap)
}

/// Any window, by sorting each window's returns.
fn median_sorted(ranges: &[f64], half: usize, wrap: bool) -> Vec<f64> {
    let n = ranges.len();
    let mut buf: Vec<f64> = Vec::with_capacity(2 * half + 1);
    let mut out = Vec::with_capacity(n);
    for (i, &own) in ranges.iter().enumerate() {
        if !own.is_finite() {
            out.push(f64::NAN);
            continue;
        }
        buf.clear();
        for k in 0..=2 * half {
            let j = i as isize + k as isize - half as isize;
            let j = if wrap {
                j.rem_euclid(n as isize) as usize
            } else if j < 0 || j >= n as isize {
                continue;
            } else {
                j as usize
            };
            if ranges[j].is_finite() {
                buf.push(ranges[j]);
            }
        }
        buf.sort_unstable_by(f64::total_cmp);
        let m = buf.len();
        out.push(if m % 2 == 1 {
            buf[m / 2]
        } else {
            let (a, b) = (buf[m / 2 - 1], buf[m / 2]);
            if (a - own).abs() <= (b - own).abs() {
                a
            } else {
                b
            }
        });
    }
    out
}

/// The window-3 case of [`median_filter`] without sorting (the default, on
/// every beam of every scan).
fn median3(r: &[f64], wrap: bool) -> Vec<f64> {
    let n = r.len();
    (0..n)
        .map(|i| {
            let own = r[i];
            if !own.is_finite() {
                return f64::NAN;
            }
            let prev = if i > 0 {
                r[i - 1]
            } else if wrap {
                r[n - 1]
            } else {
                f64::NAN
            };
            let next = if i + 1 < n {
                r[i + 1]
            } else if wrap {
                r[0]
            } else {
                f64::NAN
            };
            match (prev.is_finite(), next.is_finite()) {
                (true, true) => prev.max(next).min(own.max(prev.min(next))),
                // Two values: the middle ones are both, take the beam's own.
                _ => own,
            }
        })
        .collect()
}

/// Adaptive breakpoint clustering of `ranges` (usually median-filtered) at
/// `angles`. A no-return breaks a cluster and belongs to none. With `wrap` the
/// last and first beam may join one cluster.
pub fn cluster_beams(
    angles: &[f64],
    ranges: &[f64],
    lambda_rad: f64,
    sigma_m: f64,
    wrap: bool,
) -> Vec<Cluster> {
    let n = ranges.len().min(angles.len());
    // joined[i]: beam i continues the cluster of beam i−1 (mod n). The
    // distance of eq. (2) is taken in polar form, d² = ρ₁² + ρ₂² − 2ρ₁ρ₂cos Δφ,
    // so a uniform layout needs its trigonometry once, not per beam.
    let (mut cached_dphi, mut cos_dphi, mut factor) = (f64::NAN, 0.0, 0.0);
    let joined: Vec<bool> = (0..n)
        .map(|i| {
            let p = if i == 0 { n - 1 } else { i - 1 };
            let (rp, ri) = (ranges[p], ranges[i]);
            if (i == 0 && !wrap) || !rp.is_finite() || !ri.is_finite() {
                return false;
            }
            let mut dphi = angles[i] - angles[p];
            if dphi < 0.0 {
                dphi = dphi.rem_euclid(TAU);
            }
            if cached_dphi.is_nan() || (dphi - cached_dphi).abs() > 1e-12 {
                cached_dphi = dphi;
                cos_dphi = dphi.cos();
                factor = breakpoint_threshold(1.0, dphi, lambda_rad, 0.0);
            }
            let t = rp * factor + sigma_m;
            let d2 = rp * rp + ri * ri - 2.0 * rp * ri * cos_dphi;
            d2 <= t * t
        })
        .collect();
    let joined = |i: usize| joined[i];
    let mut clusters = Vec::new();
    if n == 0 {
        return clusters;
    }
    // Start scanning at a beam that begins a cluster, so a cluster spanning the
    // seam is found whole; if none does, every beam returned and all join.
    let Some(first) = (0..n).find(|&i| ranges[i].is_finite() && !joined(i)) else {
        if ranges.iter().take(n).all(|r| r.is_finite()) {
            clusters.push(Cluster { start: 0, len: n });
        }
        return clusters;
    };
    let mut current: Option<Cluster> = None;
    for k in 0..n {
        let i = (first + k) % n;
        if !ranges[i].is_finite() {
            clusters.extend(current.take());
            continue;
        }
        match current.as_mut() {
            Some(c) if joined(i) => c.len += 1,
            _ => {
                clusters.extend(current.take());
                current = Some(Cluster { start: i, len: 1 });
            }
        }
    }
    clusters.extend(current);
    clusters
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::LidarModel;
    use approx::assert_relative_eq;

    #[test]
    fn threshold_matches_eq_3() {
        // ρ = 2 m, Δφ = 0.25°, λ = 10°, σ = 10 mm.
        let t = breakpoint_threshold(2.0, 0.25f64.to_radians(), 10f64.to_radians(), 0.01);
        let expect = 2.0 * 0.25f64.to_radians().sin() / 9.75f64.to_radians().sin() + 0.01;
        assert_relative_eq!(t, expect);
        assert!(t > 0.0615 && t < 0.0616, "{t}");
    }

    #[test]
    fn median_keeps_no_returns_and_removes_spikes() {
        let nan = f64::NAN;
        let f = median_filter(&[1.0, 1.0, 5.0, 1.0, nan, 2.0, 2.1], 3, false);
        assert_eq!(f[2], 1.0);
        assert!(f[4].is_nan());
        // Beam 3 sees {1.0, 1.0} → 1.0 (never a mid-air mean of 1 and 2).
        assert_eq!(f[3], 1.0);
        // Beam 5: {2.0, 2.1} → the one closer to its own range.
        assert_eq!(f[5], 2.0);
        let w = median_filter(&[9.0, 1.0, 1.0, 1.0], 3, true);
        assert_eq!(w[0], 1.0);
        assert_eq!(median_filter(&[1.0, 9.0], 1, false), vec![1.0, 9.0]);
    }

    #[test]
    fn median3_fast_path_equals_the_sorting_one() {
        let r: Vec<f64> = (0..200)
            .map(|i| match (i * 7919) % 13 {
                0 => f64::NAN,
                k => 1.0 + (k as f64 * 0.37).sin(),
            })
            .collect();
        for wrap in [false, true] {
            let a = median3(&r, wrap);
            let b = median_sorted(&r, 1, wrap);
            for (x, y) in a.iter().zip(&b) {
                assert!(x == y || (x.is_nan() && y.is_nan()), "{x} {y}");
            }
        }
    }

    #[test]
    fn full_circle_detection() {
        let lidar = LidarModel {
            angular_resolution_deg: 0.17,
            ..Default::default()
        };
        assert!(is_full_circle(&lidar.beam_angles(), lidar.resolution_rad()));
        let sick = LidarModel {
            angular_resolution_deg: 0.5,
            first_beam_deg: -135.0,
            fov_deg: 270.0,
            ..Default::default()
        };
        assert!(!is_full_circle(&sick.beam_angles(), sick.resolution_rad()));
    }

    #[test]
    fn clusters_break_at_nan_and_jumps_and_join_the_seam() {
        // 36 beams, 10° apart; λ = 60° → t = 0.227ρ + σ, so equal ranges
        // (0.174ρ apart) join and a 1 m → 3 m jump breaks.
        let angles: Vec<f64> = (0..36).map(|i| (i as f64 * 10.0).to_radians()).collect();
        let mut r = vec![1.0; 36];
        r[10] = f64::NAN;
        r[20] = 3.0;
        let lambda = 60f64.to_radians();
        let c = cluster_beams(&angles, &r, lambda, 0.01, true);
        assert_eq!(
            c,
            vec![
                Cluster { start: 11, len: 9 },
                Cluster { start: 20, len: 1 },
                Cluster { start: 21, len: 25 },
            ]
        );
        let open = cluster_beams(&angles, &r, lambda, 0.01, false);
        assert_eq!(open.len(), 4);
        assert_eq!(open[0], Cluster { start: 0, len: 10 });
        assert_eq!(open[3], Cluster { start: 21, len: 15 });
        assert!(cluster_beams(&angles, &[f64::NAN; 36], lambda, 0.01, true).is_empty());
        let ring = cluster_beams(&angles, &[1.0; 36], lambda, 0.01, true);
        assert_eq!(ring, vec![Cluster { start: 0, len: 36 }]);
    }
}
