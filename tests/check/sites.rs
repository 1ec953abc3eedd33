//! A small site generated from a seed (drawing + task file in a folder), for
//! checks beyond the shipped examples.

use plansight::geom::Point;
use plansight::plan::{PlanWriter, Units};
use plansight::sequence::Project;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write;
use std::path::Path;

fn rect(x0: f64, x1: f64, y0: f64, y1: f64) -> Vec<Point> {
    vec![
        Point::new(x0, y0),
        Point::new(x1, y0),
        Point::new(x1, y1),
        Point::new(x0, y1),
    ]
}

/// An 8 × 6 m room in three walls around (4, 3), five 80 mm reflectors on a
/// ring 3.5–4.5 m out, four tasks at jittered poses near the centre; the walls
/// go up one per task. Millimetre drawing.
pub fn generated_site(dir: &Path, seed: u64) -> Project {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut w = PlanWriter::new(Units::Mm);
    let walls = [
        ("WALL-1", rect(1.5, 6.5, 0.85, 1.0)),
        ("WALL-2", rect(6.8, 6.95, 1.2, 5.0)),
        ("WALL-3", rect(2.0, 6.0, 5.2, 5.35)),
    ];
    for (layer, pts) in &walls {
        w.closed_outline(layer, pts);
    }
    let base: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    for i in 0..5 {
        let a = base + i as f64 * std::f64::consts::TAU / 5.0 + rng.random_range(-0.4..0.4);
        let r = rng.random_range(3.5..4.5);
        let c = Point::new(4.0 + r * a.cos(), 3.0 + r * a.sin());
        w.circle("REFLECTORS", c, 0.04);
    }
    let dxf = dir.join(format!("generated-{seed}.dxf"));
    w.save(&dxf).unwrap();

    let mut toml = format!(
        "[plan]\nfile = \"generated-{seed}.dxf\"\n\n[lidar]\nangular_resolution_deg = 0.25\nrange_sigma_m = 0.01\n\n[tolerance]\nposition_mm = 10.0\nheading_deg = 0.5\n"
    );
    for k in 0..4 {
        let (x, y) = (
            4000.0 + rng.random_range(-800.0..800.0),
            3000.0 + rng.random_range(-800.0..800.0),
        );
        let h: f64 = rng.random_range(-180.0..180.0);
        let build = walls
            .get(k)
            .map(|(l, _)| format!("\"{l}\""))
            .unwrap_or_default();
        let _ = write!(
            toml,
            "\n[[task]]\nid = \"T{k}\"\npose = {{ x = {x:.1}, y = {y:.1}, heading_deg = {h:.2} }}\nbuild = [{build}]\n"
        );
    }
    let path = dir.join(format!("generated-{seed}.toml"));
    std::fs::write(&path, toml).unwrap();
    Project::load(&path).unwrap()
}
