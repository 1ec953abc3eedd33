//! One caster for a whole build sequence: `SceneCaster::standing(n)` masks the
//! walls not yet built. On random scenes it must give exactly the hits of a
//! caster built afresh over the first `n` walls for a lidar scan (the fan
//! sweep, which every prediction uses) and the same prediction; for
//! non-uniform beam lists and single rays (the BVH search) the same ranges.
//! (Where two surfaces are hit at exactly the same distance, as coincident
//! walls or a beam through a shared corner, the BVH search keeps the one its
//! tree meets first; two trees over different leaves may differ there.)

use super::common::*;
use plansight::geom::{Point, Vec2, pose};
use plansight::plan::{Fixed, Geometry};
use plansight::visibility::{SceneCaster, predict};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Walls (closed rectangles and open polylines, some touching), reflectors and
/// a round column, scattered over a 20 m square.
fn random_scene(rng: &mut ChaCha8Rng, walls: usize) -> plansight::sequence::Scene {
    let mut ws = Vec::new();
    for i in 0..walls {
        let (x, y) = (rng.random_range(0.0..20.0), rng.random_range(0.0..20.0));
        let (w, h) = (rng.random_range(0.1..4.0), rng.random_range(0.1..4.0));
        ws.push(if rng.random_bool(0.6) {
            rect(&format!("W{i}"), x, y, x + w, y + h)
        } else {
            // Axis-aligned, on round coordinates: beams through shared vertices.
            let (x, y) = (x.round(), y.round());
            wall(
                &format!("W{i}"),
                &[(x, y), (x + w.round(), y), (x + w.round(), y + 1.0)],
                false,
            )
        });
    }
    let reflectors = (0..6)
        .map(|k| {
            reflector(
                &format!("R{k}"),
                rng.random_range(0.0..20.0),
                rng.random_range(0.0..20.0),
                0.1,
            )
        })
        .collect();
    let fixed = vec![Fixed {
        id: "C".into(),
        source: source("C"),
        geometry: Geometry::Circle {
            center: Point::new(10.0, 10.0),
            radius: 0.3,
        },
    }];
    scene(ws, reflectors, fixed)
}

#[test]
fn masked_caster_gives_the_hits_of_one_built_afresh() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let l = lidar(0.25);
    for round in 0..12 {
        let all = random_scene(&mut rng, 40);
        let sequence = SceneCaster::new(&all);
        for n in [0, 1, 7, 20, 39, 40, 60] {
            let mut s = all.clone();
            s.walls.truncate(n);
            let fresh = SceneCaster::new(&s);
            let masked = sequence.standing(n);
            assert_eq!(masked.primitive_count(), fresh.primitive_count());
            for _ in 0..4 {
                let (x, y) = (rng.random_range(-2.0..22.0), rng.random_range(-2.0..22.0));
                let at = pose(x, y, rng.random_range(-3.1..3.1));
                assert_eq!(
                    masked.cast_scan(&at, &l),
                    fresh.cast_scan(&at, &l),
                    "round {round}, {n} walls"
                );
                assert_eq!(predict(&s, &masked, &at, &l), predict(&s, &fresh, &at, &l));
                // Non-uniform angles: one BVH search per beam.
                let o = Point::new(x, y);
                let angles: Vec<f64> = (0..200).map(|_| rng.random_range(-3.2..3.2)).collect();
                let ranges = |c: &SceneCaster| -> Vec<Option<f64>> {
                    let hits = c.cast_fan(&o, angles.iter().copied(), 30.0);
                    hits.iter().map(|h| h.map(|h| h.range)).collect()
                };
                assert_eq!(ranges(&masked), ranges(&fresh));
                for a in &angles[..20] {
                    let d = Vec2::new(a.cos(), a.sin());
                    let range = |c: &SceneCaster| c.cast_ray(&o, &d, 30.0).map(|h| h.range);
                    assert_eq!(range(&masked), range(&fresh));
                }
            }
        }
    }
}
