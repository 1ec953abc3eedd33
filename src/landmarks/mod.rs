//! `landmarks`: retro-reflective columns found in a scan (paper §3.1.1) and
//! matched to the drawing's reflectors.
//!
//! Scan (robot frame) → [`extract_reflectors`] → [`Detection`]s (robot frame) →
//! [`associate_gated`] / [`global_hypotheses`] → pairs with map reflectors. The
//! pose fit and ghost rejection are in `localize`.
//!
//! # Units
//! Metres and radians; detections in the robot frame, map in the drawing frame.

mod associate;
mod circle_fit;
mod cluster;
mod extract;

pub use associate::{
    GlobalParams, Hypothesis, Match, associate_gated, global_hypotheses, rigid_from_pairs,
};
pub use circle_fit::{CircleFit, fit_circle_known_radius};
pub use cluster::{Cluster, breakpoint_threshold, cluster_beams, is_full_circle, median_filter};
pub use extract::{Detection, ExtractParams, extract_reflectors};

use crate::plan::Reflector;

/// The diameter to fit with: the median of the drawing's reflector diameters
/// (a site uses one reflector type), or `None` for an empty map.
pub fn nominal_diameter(map: &[Reflector]) -> Option<f64> {
    let mut d: Vec<f64> = map
        .iter()
        .map(|r| r.diameter)
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied()
}
