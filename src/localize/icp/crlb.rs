//! Cramér–Rao bound of a pose from range beams on known walls (Censi, ICRA 2007;
//! the notes' §3a): for beam i with world direction vᵢ meeting a line of normal
//! nᵢ at range rᵢ, gᵢ = −(1/(nᵢ·vᵢ))·[nᵢ ; rᵢ (nᵢ·vᵢ⊥)] and FIM = Σ gᵢgᵢᵀ/σ².

use crate::geom::{Pose, Vec2};
use crate::lidar::LidarModel;
use crate::sequence::Scene;
use crate::visibility::{SceneCaster, Target};
use nalgebra::{Matrix3, Vector3};

/// The Fisher information of the wall (and, with `include_fixed`, fixed-structure)
/// beams of a noise-free scan from `truth`; reflector beams are left out.
pub fn wall_fisher_information(
    scene: &Scene,
    caster: &SceneCaster,
    truth: &Pose,
    lidar: &LidarModel,
    include_fixed: bool,
) -> Matrix3<f64> {
    let sigma2 = lidar.range_sigma_m.powi(2).max(f64::MIN_POSITIVE);
    let heading = truth.rotation.angle();
    let mut fim = Matrix3::zeros();
    for (i, hit) in caster.cast_scan(truth, lidar).iter().enumerate() {
        let Some(h) = hit else { continue };
        if h.range < lidar.min_range_m {
            continue;
        }
        let geometry = match h.target {
            Target::Wall(w) => &scene.walls[w].geometry,
            Target::Fixed(f) if include_fixed => &scene.fixed[f].geometry,
            _ => continue,
        };
        let a = heading + lidar.beam_angle(i);
        let v = Vec2::new(a.cos(), a.sin());
        let v_perp = Vec2::new(-a.sin(), a.cos());
        let n = match geometry {
            crate::plan::Geometry::Circle { center, .. } => (h.point - center).normalize(),
            _ => {
                let s = geometry.segments()[h.part];
                let d = (s.b - s.a).normalize();
                Vec2::new(-d.y, d.x)
            }
        };
        let nv = n.dot(&v);
        if nv.abs() < 1e-6 {
            continue; // a grazing beam carries no usable information
        }
        let g = -Vector3::new(n.x, n.y, h.range * n.dot(&v_perp)) / nv;
        fim += g * g.transpose() / sigma2;
    }
    fim
}

/// The bound itself: the inverse of the information, `None` when singular
/// (the walls leave a direction unconstrained).
pub fn wall_crlb(fim: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let eig = fim.symmetric_eigen();
    if eig.eigenvalues.min() <= eig.eigenvalues.max() * 1e-12 {
        return None;
    }
    fim.try_inverse()
}
