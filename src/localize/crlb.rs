//! Cramér–Rao bound of the reflector pose fix (notes "accuracy-and-speed-limits"
//! §3b), from the beams of the lidar layout that hit each reflector.
//!
//! # Units
//! Metres and radians; the bound is the 3×3 covariance of (x, y, θ) in m², rad².
//!
//! Per beam j hitting a circle of known radius at outward normal nⱼ with beam
//! direction vⱼ: ∂rⱼ/∂c = nⱼ/(nⱼ·vⱼ), so the centre information is
//! I_c = Σ nⱼnⱼᵀ / (σ²(nⱼ·vⱼ)²). The pose information is Σ JₖᵀI_cₖJₖ with
//! Jₖ = [−Rᵀ | −S mₖ] (mₖ the centre in the robot frame) — the same as
//! stacking all raw reflector ranges. No occlusion: the caller passes only the
//! reflectors it expects to see.

use crate::geom::{Point, Pose, Vec2};
use crate::lidar::LidarModel;
use crate::plan::Reflector;
use nalgebra::{Matrix2, Matrix2x3, Matrix3};

/// Fisher information (1/m²) of the centre of one reflector (radius in metres,
/// centre in the robot frame) and the number of beams that hit it.
pub fn reflector_centre_information(
    center_robot: &Point,
    radius: f64,
    lidar: &LidarModel,
) -> (Matrix2<f64>, usize) {
    let sigma2 = lidar.range_sigma_m.powi(2);
    let m = center_robot.coords;
    let mut info = Matrix2::zeros();
    let mut hits = 0;
    for i in 0..lidar.beam_count() {
        let a = lidar.beam_angle(i);
        let v = Vec2::new(a.cos(), a.sin());
        let along = v.dot(&m);
        let lateral = v.x * m.y - v.y * m.x;
        if lateral.abs() >= radius || along <= 0.0 {
            continue;
        }
        let s = (radius * radius - lateral * lateral).sqrt();
        let r = along - s;
        if r < lidar.min_range_m || r > lidar.max_range_m {
            continue;
        }
        let n = (v * r - m) / radius;
        let nv = -s / radius;
        info += n * n.transpose() / (sigma2 * nv * nv);
        hits += 1;
    }
    (info, hits)
}

/// Cramér–Rao bound (3×3 covariance of x, y, θ) of a pose fix from the given
/// reflectors seen from `world_from_robot` with `lidar`. `None` when the
/// information is singular (fewer than two usable reflectors, or σ = 0).
pub fn reflector_pose_crlb(
    reflectors: &[Reflector],
    world_from_robot: &Pose,
    lidar: &LidarModel,
) -> Option<Matrix3<f64>> {
    if lidar.range_sigma_m.is_nan() || lidar.range_sigma_m <= 0.0 {
        return None;
    }
    let mut fim = Matrix3::zeros();
    for r in reflectors {
        let m = world_from_robot.inverse_transform_point(&r.center);
        let (ic, hits) = reflector_centre_information(&m, r.diameter / 2.0, lidar);
        if hits == 0 {
            continue;
        }
        fim += centre_to_pose_information(&ic, &m, world_from_robot);
    }
    let bound = fim.try_inverse()?;
    (bound.diagonal().iter().all(|v| v.is_finite() && *v > 0.0)).then_some(bound)
}

/// The pose information of a reflector centre `center_robot` (robot frame) with
/// centre information `ic` (robot frame): Jᵀ I_c J, J = [−Rᵀ | −S m] (notes §3b).
pub fn centre_to_pose_information(
    ic: &Matrix2<f64>,
    center_robot: &Point,
    world_from_robot: &Pose,
) -> Matrix3<f64> {
    let rt = world_from_robot.rotation.inverse().to_rotation_matrix();
    let rt = rt.matrix();
    let m = center_robot;
    let j = Matrix2x3::new(
        -rt[(0, 0)],
        -rt[(0, 1)],
        m.y,
        -rt[(1, 0)],
        -rt[(1, 1)],
        -m.x,
    );
    j.transpose() * ic * j
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radial_bound_is_sigma_over_root_n() {
        // 40 mm radius at 2 m, 0.25° beams, σ = 10 mm: notes §3b give n ≈ 9.2,
        // radial ≈ 3.3 mm.
        let lidar = LidarModel::default();
        let (info, hits) = reflector_centre_information(&Point::new(2.0, 0.0), 0.04, &lidar);
        assert!((8..=10).contains(&hits), "{hits} hits");
        let cov = info.try_inverse().unwrap();
        let radial = cov[(0, 0)].sqrt();
        assert!(
            (radial - 0.01 / (hits as f64).sqrt()).abs() < 0.4e-3,
            "{radial}"
        );
        // The lateral bound depends on how close the edge beams graze.
        let lateral = cov[(1, 1)].sqrt();
        assert!(
            lateral > 0.3 * radial && lateral < 2.0 * radial,
            "{lateral}"
        );
    }

    #[test]
    fn centre_information_matches_finite_differences_of_ranges() {
        let lidar = LidarModel::default();
        let (c, r) = (Vec2::new(1.2, 0.7), 0.03);
        let range = |c: Vec2, a: f64| {
            let v = Vec2::new(a.cos(), a.sin());
            let lat = v.x * c.y - v.y * c.x;
            (lat.abs() < r && v.dot(&c) > 0.0).then(|| v.dot(&c) - (r * r - lat * lat).sqrt())
        };
        let mut fd = Matrix2::zeros();
        let h = 1e-7;
        for i in 0..lidar.beam_count() {
            let a = lidar.beam_angle(i);
            let (Some(r0), Some(rx), Some(ry)) = (
                range(c, a),
                range(c + Vec2::new(h, 0.0), a),
                range(c + Vec2::new(0.0, h), a),
            ) else {
                continue;
            };
            let g = Vec2::new(rx - r0, ry - r0) / h;
            fd += g * g.transpose() / lidar.range_sigma_m.powi(2);
        }
        let (info, _) = reflector_centre_information(&Point::from(c), r, &lidar);
        approx::assert_relative_eq!(info, fd, max_relative = 1e-4);
    }

    #[test]
    fn one_reflector_cannot_fix_a_pose() {
        let lidar = LidarModel::default();
        let one = Reflector {
            id: "R1".into(),
            source: crate::plan::Source {
                layer: "R".into(),
                handle: "1".into(),
            },
            center: Point::new(2.0, 0.0),
            diameter: 0.08,
            sigma_m: None,
        };
        let p = crate::geom::pose(0.0, 0.0, 0.0);
        assert!(reflector_pose_crlb(std::slice::from_ref(&one), &p, &lidar).is_none());
        let mut two = one.clone();
        two.center = Point::new(0.0, 2.0);
        assert!(reflector_pose_crlb(&[one, two], &p, &lidar).is_some());
    }
}
