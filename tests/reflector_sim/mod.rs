//! TEST-ONLY analytic lidar: beams cast against circles (reflectors, bright) and
//! segments (walls, dull), Gaussian range noise. Not the project's simulator.

use plansight::geom::{Point, Pose, Segment, Vec2, pose};
use plansight::lidar::{LidarModel, Scan};
use plansight::plan::{Reflector, Source};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Intensity of reflector film and of walls.
pub const BRIGHT: f64 = 1000.0;
pub const DULL: f64 = 50.0;

/// Circles (centre, radius, intensity) and segments (segment, intensity).
#[derive(Clone, Debug, Default)]
pub struct World {
    pub circles: Vec<(Point, f64, f64)>,
    pub segments: Vec<(Segment, f64)>,
}

impl World {
    /// Range and intensity of the first hit along a world ray.
    fn cast(&self, o: Vec2, d: Vec2, max: f64) -> Option<(f64, f64)> {
        let mut best: Option<(f64, f64)> = None;
        let mut take = |t: f64, i: f64| {
            if t > 1e-9 && t <= max && best.is_none_or(|b| t < b.0) {
                best = Some((t, i));
            }
        };
        for (c, r, i) in &self.circles {
            let m = c.coords - o;
            let along = d.dot(&m);
            let lat = d.x * m.y - d.y * m.x;
            if lat.abs() < *r && along > 0.0 {
                take(along - (r * r - lat * lat).sqrt(), *i);
            }
        }
        for (s, i) in &self.segments {
            let e = s.b - s.a;
            let den = d.x * e.y - d.y * e.x;
            if den.abs() < 1e-15 {
                continue;
            }
            let w = s.a.coords - o;
            let t = (w.x * e.y - w.y * e.x) / den;
            let u = (w.x * d.y - w.y * d.x) / den;
            if (0.0..=1.0).contains(&u) {
                take(t, *i);
            }
        }
        best
    }

    /// A scan from `world_from_robot` with range noise `sigma` (0 = exact).
    pub fn scan(
        &self,
        world_from_robot: &Pose,
        lidar: &LidarModel,
        sigma: f64,
        rng: &mut impl Rng,
    ) -> Scan {
        let angles = lidar.beam_angles();
        let noise = Normal::new(0.0, sigma.max(0.0)).unwrap();
        let o = world_from_robot.translation.vector;
        let (mut ranges, mut intens) = (Vec::new(), Vec::new());
        for a in &angles {
            let d = world_from_robot.rotation * Vec2::new(a.cos(), a.sin());
            match self.cast(o, d, lidar.max_range_m) {
                Some((t, i)) => {
                    let n = if sigma > 0.0 { noise.sample(rng) } else { 0.0 };
                    ranges.push(t + n);
                    intens.push(i);
                }
                None => {
                    ranges.push(f64::NAN);
                    intens.push(0.0);
                }
            }
        }
        Scan::new(angles, ranges, intens).unwrap()
    }
}

/// A map reflector.
pub fn reflector(id: &str, x: f64, y: f64, diameter: f64) -> Reflector {
    Reflector {
        id: id.into(),
        source: Source {
            layer: "REFLECTORS".into(),
            handle: id.into(),
        },
        center: Point::new(x, y),
        diameter,
        sigma_m: None,
    }
}

/// The seed site: R1 (0,0), R2 (2.24,0), R3 (2.24,1.97), R4 (0,1.97), Ø 60 mm.
pub fn seed_map() -> Vec<Reflector> {
    vec![
        reflector("R1", 0.0, 0.0, 0.06),
        reflector("R2", 2.24, 0.0, 0.06),
        reflector("R3", 2.24, 1.97, 0.06),
        reflector("R4", 0.0, 1.97, 0.06),
    ]
}

/// Station b of the paper's Table 1.
pub fn station_b() -> Pose {
    pose(0.886, 0.985, 2.41)
}

/// The paper's lidar: 0.17°, 360°, σ = 10 mm.
pub fn paper_lidar() -> LidarModel {
    LidarModel {
        angular_resolution_deg: 0.17,
        range_sigma_m: 0.010,
        ..Default::default()
    }
}

/// The map's reflectors as bright circles inside a dull room 1 m around them.
pub fn world_of(map: &[Reflector]) -> World {
    let mut w = World::default();
    for r in map {
        w.circles.push((r.center, r.diameter / 2.0, BRIGHT));
    }
    let (x0, y0, x1, y1) = (-1.0, -1.0, 3.24, 2.97);
    let c = [
        Point::new(x0, y0),
        Point::new(x1, y0),
        Point::new(x1, y1),
        Point::new(x0, y1),
    ];
    for k in 0..4 {
        w.segments.push((Segment::new(c[k], c[(k + 1) % 4]), DULL));
    }
    w
}
