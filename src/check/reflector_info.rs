//! The Fisher information of predicted reflector hits (notes
//! "accuracy-and-speed-limits" §3b): per beam, the known-radius centre
//! information; per reflector, its pose information Jᵀ I_c J.
//!
//! # Units
//! Metres and radians; information in 1/m² and 1/rad².

use crate::geom::{Point, Pose, Vec2};
use crate::lidar::LidarModel;
use crate::plan::Reflector;
use crate::visibility::{Hit, Target};
use nalgebra::{Matrix2, Matrix3};

/// The beams that return from one reflector, robot frame: outward normal at
/// the hit and cos ψ (ψ between the reversed beam and the normal).
#[derive(Clone, Debug, Default)]
struct CentreFit {
    beams: Vec<(Vec2, f64)>,
}

impl CentreFit {
    /// Adds the beam that returns from the circle (centre `m`, radius `rho`,
    /// robot frame) at robot-frame point `p`.
    fn add(&mut self, p: &Point, m: &Point, rho: f64) {
        let r = p.coords.norm();
        if r > 0.0 && rho > 0.0 {
            let n = (p - m) / rho;
            self.beams.push((n, (-n.dot(&(p.coords / r))).abs()));
        }
    }

    fn hits(&self) -> usize {
        self.beams.len()
    }

    /// Centre information Σ nnᵀ/(σ² cos²ψ) (notes §3b) over the beams not
    /// more grazing than `min_cos` (the extractor's cap); the grazing ones count
    /// as hits but add nothing. With σ comparable to the radius their
    /// linearised (tan²ψ-sized) lateral information is not what the
    /// known-radius fit delivers: counted in full, the reflector fix came out
    /// up to 2× worse in heading than predicted at long range (tests/check.rs).
    /// Dropped, the prediction is within ±30 % except heading at short range,
    /// where the fit does up to ~1.5× better than predicted (conservative).
    fn information(&self, sigma2: f64, min_cos: f64) -> Matrix2<f64> {
        let mut info = Matrix2::zeros();
        for (n, cos) in &self.beams {
            if *cos >= min_cos.max(1e-6) {
                info += n * n.transpose() / (sigma2 * cos * cos);
            }
        }
        info
    }
}

pub use crate::localize::centre_to_pose_information;

/// Pose information of the reflectors the scan `hits` (cast from
/// `world_from_robot`) returns from, counting only reflectors with at least
/// `lidar.min_reflector_hits` returns (the prediction's "visible"). Each beam's
/// own hit is used, so a partly hidden reflector counts its unhidden beams only.
/// `min_cos` is the extractor's grazing cap (`ExtractParams::min_cos_incidence`).
pub fn reflector_information(
    reflectors: &[Reflector],
    hits: &[Option<Hit>],
    world_from_robot: &Pose,
    lidar: &LidarModel,
    min_cos: f64,
) -> Matrix3<f64> {
    let mut fim = Matrix3::zeros();
    for (i, ic) in centre_informations(reflectors, hits, world_from_robot, lidar, min_cos) {
        let r = &reflectors[i];
        let m = world_from_robot.inverse_transform_point(&r.center);
        fim += centre_to_pose_information(&with_map_sigma(&ic, r.sigma_m), &m, world_from_robot);
    }
    fim
}

/// A surveyed or mapped reflector's own σ added to its centre's covariance
/// ((I_c⁻¹ + Δσ²I)⁻¹). `check` was validated taking the drawn positions as
/// exact while the fix gives them `LocalizeParams::map_sigma_m` (1 mm), so
/// only what a survey σ adds beyond that is added: a 1 mm survey predicts
/// as the drawing does, as it localizes.
fn with_map_sigma(ic: &Matrix2<f64>, sigma_m: Option<f64>) -> Matrix2<f64> {
    let drawn = crate::localize::LocalizeParams::default().map_sigma_m;
    let extra = sigma_m.map_or(0.0, |s| (s * s - drawn * drawn).max(0.0));
    if extra == 0.0 {
        return *ic;
    }
    (ic.try_inverse())
        .and_then(|c| (c + Matrix2::identity() * extra).try_inverse())
        .unwrap_or(*ic)
}

/// Per reflector with at least `lidar.min_reflector_hits` returns in `hits`:
/// its index and the known-radius information of its centre, robot frame
/// (1/m²). What [`reflector_information`] sums, and what `check` predicts
/// the mapping of each reflector from.
pub(crate) fn centre_informations(
    reflectors: &[Reflector],
    hits: &[Option<Hit>],
    world_from_robot: &Pose,
    lidar: &LidarModel,
    min_cos: f64,
) -> Vec<(usize, Matrix2<f64>)> {
    let sigma2 = lidar.range_sigma_m.powi(2).max(f64::MIN_POSITIVE);
    let mut fits = vec![CentreFit::default(); reflectors.len()];
    for h in hits.iter().flatten() {
        if let Target::Reflector(i) = h.target
            && h.range >= lidar.min_range_m
            && let (Some(fit), Some(r)) = (fits.get_mut(i), reflectors.get(i))
        {
            let p = world_from_robot.inverse_transform_point(&h.point);
            let m = world_from_robot.inverse_transform_point(&r.center);
            fit.add(&p, &m, r.diameter / 2.0);
        }
    }
    (fits.iter().enumerate())
        .filter(|(_, fit)| fit.hits() >= lidar.min_reflector_hits)
        .map(|(i, fit)| (i, fit.information(sigma2, min_cos)))
        .collect()
}

/// Pose information of one reflector seen by the given beams only: `beams` are
/// (robot-frame hit point) of every beam that returns from it.
pub(crate) fn one_reflector_information(
    points: &[Point],
    center_world: &Point,
    radius: f64,
    world_from_robot: &Pose,
    lidar: &LidarModel,
    min_cos: f64,
) -> Matrix3<f64> {
    let sigma2 = lidar.range_sigma_m.powi(2).max(f64::MIN_POSITIVE);
    let m = world_from_robot.inverse_transform_point(center_world);
    let mut fit = CentreFit::default();
    for p in points {
        fit.add(p, &m, radius);
    }
    let ic = fit.information(sigma2, min_cos);
    centre_to_pose_information(&ic, &m, world_from_robot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::pose;
    use crate::localize::reflector_centre_information;
    use approx::assert_relative_eq;

    #[test]
    fn uncapped_beams_match_the_crate_centre_information() {
        // With no grazing cap the information is the crate's known-radius
        // centre information.
        let lidar = LidarModel::default();
        let world_from_robot = pose(0.3, -0.2, 0.4);
        let c = Point::new(2.5, 1.0);
        let m = world_from_robot.inverse_transform_point(&c);
        let (ic, hits) = reflector_centre_information(&m, 0.05, &lidar);
        // The same beams, cast analytically.
        let mut pts = Vec::new();
        for i in 0..lidar.beam_count() {
            let a = lidar.beam_angle(i);
            let v = crate::geom::Vec2::new(a.cos(), a.sin());
            let along = v.dot(&m.coords);
            let lat = v.x * m.y - v.y * m.x;
            if lat.abs() < 0.05 && along > 0.0 {
                pts.push(Point::from(
                    v * (along - (0.05f64.powi(2) - lat * lat).sqrt()),
                ));
            }
        }
        assert_eq!(pts.len(), hits);
        let got = one_reflector_information(&pts, &c, 0.05, &world_from_robot, &lidar, 0.0);
        let want = centre_to_pose_information(&ic, &m, &world_from_robot);
        assert_relative_eq!(got, want, max_relative = 1e-9);
        // Dropping the grazing beams only ever removes information, mostly lateral.
        let capped = one_reflector_information(&pts, &c, 0.05, &world_from_robot, &lidar, 0.3);
        assert!((want - capped).symmetric_eigen().eigenvalues.min() > -1e-6 * want.norm());
        assert!(capped[(2, 2)] < want[(2, 2)]);
    }
}
