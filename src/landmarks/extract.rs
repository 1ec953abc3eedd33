//! Reflector extraction (paper §3.1.1): median filter → polar to Cartesian →
//! adaptive breakpoint clustering → intensity gating → known-radius centre fit.
//!
//! # Units
//! Scan in the robot frame (radians, metres); detections in the robot frame.
//!
//! Choices where the paper is silent:
//! - The median filter is only used to decide cluster breaks; the centre is
//!   fitted on the RAW ranges, because the median of a curved surface biases the
//!   arc and correlates neighbouring beams (the fit's covariance assumes
//!   independent beams).
//! - Inside a cluster, each contiguous run of beams at or above the intensity
//!   threshold is one candidate (a reflector column taped on a wall sits in the
//!   wall's cluster; only its bright beams belong to the circle).

use super::circle_fit::fit_circle_known_radius;
use super::cluster::{cluster_beams, is_full_circle, median_filter};
use crate::geom::Point;
use crate::lidar::{LidarModel, Scan};
use nalgebra::Matrix2;
use std::ops::Range;

/// Parameters of reflector extraction; build them with [`ExtractParams::from_lidar`].
#[derive(Clone, Debug, PartialEq)]
pub struct ExtractParams {
    /// Median filter window in beams (odd; even values are rounded up; 0 or 1 = off).
    pub median_window: usize,
    /// Angular resolution Δφ, radians.
    pub resolution_rad: f64,
    /// Breakpoint constant λ, radians (paper: 10°).
    pub lambda_rad: f64,
    /// Breakpoint range error σ_ρ, metres (paper: 10 mm).
    pub breakpoint_sigma_m: f64,
    /// Range noise σ used for the fit weights and covariance, metres.
    pub range_sigma_m: f64,
    /// Intensity at or above which a beam hit reflector film.
    pub intensity_threshold: f64,
    /// Known reflector diameter, metres.
    pub diameter_m: f64,
    /// Fewest bright beams for a candidate (one beam cannot fix a centre).
    pub min_points: usize,
    /// A candidate's chord (first to last bright point) may exceed the
    /// diameter by this much, metres.
    pub size_margin_m: f64,
    /// Largest RMS fit residual, metres.
    pub max_rms_m: f64,
    /// Lower cap of cos(incidence) in the fit weights (see `circle_fit`).
    pub min_cos_incidence: f64,
    /// Adjacent bright runs, or runs separated by at most this many
    /// no-returns, are one candidate when their joined chord fits.
    pub max_dropout_beams: usize,
}

impl ExtractParams {
    /// Defaults from the lidar model and the site's reflector diameter:
    /// window 3, λ = 10°, σ_ρ = 10 mm, chord margin 4σ + 5 mm, RMS ≤ 3σ.
    pub fn from_lidar(lidar: &LidarModel, diameter_m: f64) -> Self {
        let sigma = lidar.range_sigma_m.max(1e-3);
        ExtractParams {
            median_window: 3,
            resolution_rad: lidar.resolution_rad(),
            lambda_rad: 10f64.to_radians(),
            breakpoint_sigma_m: 0.010,
            range_sigma_m: lidar.range_sigma_m,
            intensity_threshold: lidar.intensity_threshold,
            diameter_m,
            min_points: 2,
            size_margin_m: 4.0 * sigma + 0.005,
            max_rms_m: 3.0 * sigma,
            min_cos_incidence: 0.3,
            max_dropout_beams: 2,
        }
    }
}

/// A reflector found in a scan, in the robot frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// Fitted centre, robot frame, metres.
    pub center: Point,
    /// Distance from the sensor to the centre, metres.
    pub range: f64,
    /// Bearing of the centre, radians, robot frame.
    pub bearing: f64,
    /// Number of bright beams fitted.
    pub points: usize,
    /// RMS geometric fit residual, metres.
    pub rms_residual: f64,
    /// Covariance of the centre, m², robot frame.
    pub covariance: Matrix2<f64>,
    /// Beam indices; for a run across the 360° seam `end` exceeds the scan
    /// length and indices are taken modulo it.
    pub beams: Range<usize>,
}

/// Finds the reflectors in a scan (paper §3.1.1). Never panics: an empty,
/// all-NaN or mismatched scan yields no detections.
pub fn extract_reflectors(scan: &Scan, params: &ExtractParams) -> Vec<Detection> {
    let n = scan
        .ranges
        .len()
        .min(scan.angles.len())
        .min(scan.intensities.len());
    let (angles, raw) = (&scan.angles[..n], &scan.ranges[..n]);
    let wrap = is_full_circle(angles, params.resolution_rad);
    let filtered = median_filter(raw, params.median_window | 1, wrap);
    let clusters = cluster_beams(
        angles,
        &filtered,
        params.lambda_rad,
        params.breakpoint_sigma_m,
        wrap,
    );
    let bright = |i: usize| raw[i].is_finite() && scan.intensities[i] >= params.intensity_threshold;
    // Bright runs inside clusters, in scan order from the first cluster.
    let mut runs: Vec<Range<usize>> = Vec::new();
    for c in &clusters {
        let mut k = 0;
        while k < c.len {
            if !bright((c.start + k) % n) {
                k += 1;
                continue;
            }
            let s = k;
            while k < c.len && bright((c.start + k) % n) {
                k += 1;
            }
            runs.push(c.start + s..c.start + k);
        }
    }
    let point = |i: usize| {
        let i = i % n;
        Point::new(raw[i] * angles[i].cos(), raw[i] * angles[i].sin())
    };
    merge_dropouts(&mut runs, n, wrap, params, |i| raw[i % n].is_nan(), point);
    let mut out = Vec::with_capacity(runs.len());
    let mut pts: Vec<Point> = Vec::new();
    for beams in runs {
        pts.clear();
        pts.extend(beams.clone().filter(|&i| raw[i % n].is_finite()).map(point));
        out.extend(fit_candidate(&pts, beams, params));
    }
    out
}

/// Joins consecutive bright runs separated by nothing or only by up to
/// `max_dropout_beams` no-returns when the joined chord still fits a
/// reflector. The clustering stays faithful to the paper, but a dropout inside
/// a column, or a noisy grazing edge beam that exceeds the breakpoint
/// threshold, must not split one reflector into two partial ones.
fn merge_dropouts(
    runs: &mut Vec<Range<usize>>,
    n: usize,
    wrap: bool,
    params: &ExtractParams,
    no_return: impl Fn(usize) -> bool,
    point: impl Fn(usize) -> Point,
) {
    let max_chord = params.diameter_m + params.size_margin_m;
    let joinable = |a: &Range<usize>, b: &Range<usize>| {
        b.start >= a.end
            && b.start - a.end <= params.max_dropout_beams
            && (a.end..b.start).all(&no_return)
            && (point(b.end - 1) - point(a.start)).norm() <= max_chord
    };
    let mut merged: Vec<Range<usize>> = Vec::with_capacity(runs.len());
    for r in runs.drain(..) {
        match merged.last_mut() {
            Some(last) if joinable(last, &r) => last.end = r.end,
            _ => merged.push(r),
        }
    }
    // Across the seam: the last run may continue into the first.
    if wrap && merged.len() >= 2 {
        let first = merged[0].start + n..merged[0].end + n;
        let last = merged.len() - 1;
        if joinable(&merged[last], &first) {
            merged[last].end = first.end;
            merged.remove(0);
        }
    }
    *runs = merged;
}

/// Fits one bright run and applies the size and residual checks.
fn fit_candidate(pts: &[Point], beams: Range<usize>, params: &ExtractParams) -> Option<Detection> {
    if pts.len() < params.min_points.max(2) {
        return None;
    }
    let chord = (pts[pts.len() - 1] - pts[0]).norm();
    if chord > params.diameter_m + params.size_margin_m {
        return None;
    }
    let radius = params.diameter_m / 2.0;
    let fit = fit_circle_known_radius(pts, radius, params.range_sigma_m, params.min_cos_incidence)?;
    let range = fit.center.coords.norm();
    if fit.rms_residual > params.max_rms_m || range <= radius {
        return None;
    }
    Some(Detection {
        center: fit.center,
        range,
        bearing: fit.center.y.atan2(fit.center.x),
        points: pts.len(),
        rms_residual: fit.rms_residual,
        covariance: fit.covariance,
        beams,
    })
}
