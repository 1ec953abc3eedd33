//! The whole visibility map of a generated large site, single thread:
//! 2,000 wall segments, 60 reflectors, 300 stations, 0.17° over 360° (2,117 beams).
//! Also walls ×4 (same site, each wall cut in four: only the caster grows) and
//! stations ×4. Run with `taskset -c 0 cargo bench --bench visibility`.
//!
//! Times are the bench thread's on-CPU time (`CLOCK_THREAD_CPUTIME_ID`), so
//! that other jobs sharing the core do not inflate them; where that clock fails,
//! wall time.

use criterion::{Criterion, criterion_group, criterion_main};
use plansight::geom::{Point, Pose, pose};
use plansight::lidar::LidarModel;
use plansight::plan::{Geometry, Reflector, Source, Wall};
use plansight::sequence::Scene;
use plansight::visibility::{SceneCaster, predict};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

#[path = "support/cpu_time.rs"]
mod cpu_time;

use cpu_time::CpuTime;

const CELL: f64 = 5.0;
const CELLS: usize = 20; // a 100 m x 100 m site

fn source(h: &str) -> Source {
    Source {
        layer: "BENCH".into(),
        handle: h.into(),
    }
}

fn rect(id: String, x0: f64, y0: f64, x1: f64, y1: f64) -> Wall {
    let points = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        .iter()
        .map(|&(x, y)| Point::new(x, y))
        .collect();
    Wall {
        source: source(&id),
        id,
        geometry: Geometry::Polyline {
            points,
            closed: true,
        },
    }
}

/// `walls` closed 4 m x 0.2 m wall outlines on the edges of a 5 m grid (1 m door
/// gaps), each cut into `pieces` collinear outlines; 60 reflectors; `stations` poses.
fn site(walls: usize, pieces: usize, stations: usize) -> (Scene, Vec<Pose>) {
    let mut rng = ChaCha8Rng::seed_from_u64(2020);
    let mut edges: Vec<(usize, usize, bool)> = Vec::new();
    for i in 0..=CELLS {
        for j in 0..CELLS {
            edges.push((i, j, true));
            edges.push((i, j, false));
        }
    }
    // Fisher-Yates with the seeded generator: a fixed choice of edges.
    for k in (1..edges.len()).rev() {
        edges.swap(k, rng.random_range(0..=k));
    }
    let mut out = Vec::new();
    for (n, &(i, j, horizontal)) in edges.iter().take(walls).enumerate() {
        let (line, start) = (i as f64 * CELL, j as f64 * CELL + 0.5);
        let step = 4.0 / pieces as f64;
        for p in 0..pieces {
            let (a, b) = (start + p as f64 * step, start + (p + 1) as f64 * step);
            let id = format!("W{n}.{p}");
            out.push(if horizontal {
                rect(id, a, line - 0.1, b, line + 0.1)
            } else {
                rect(id, line - 0.1, a, line + 0.1, b)
            });
        }
    }
    // Reflectors and stations inside cells, clear of the walls.
    let in_cell = |rng: &mut ChaCha8Rng| {
        let (ci, cj) = (rng.random_range(0..CELLS), rng.random_range(0..CELLS));
        Point::new(
            (ci as f64 + 0.5) * CELL + rng.random_range(-1.5..1.5),
            (cj as f64 + 0.5) * CELL + rng.random_range(-1.5..1.5),
        )
    };
    let reflectors = (0..60)
        .map(|k| Reflector {
            id: format!("R{k}"),
            source: source(&format!("R{k}")),
            center: in_cell(&mut rng),
            diameter: 0.1,
            sigma_m: None,
        })
        .collect();
    let poses = (0..stations)
        .map(|_| {
            let p = in_cell(&mut rng);
            pose(p.x, p.y, rng.random_range(-3.1..3.1))
        })
        .collect();
    let scene = Scene {
        task_index: 0,
        fixed: vec![],
        reflectors,
        walls: out,
    };
    (scene, poses)
}

fn visibility_map(scene: &Scene, caster: &SceneCaster, poses: &[Pose], l: &LidarModel) -> usize {
    poses
        .iter()
        .map(|p| predict(scene, caster, p, l).condition.number() as usize)
        .sum()
}

fn bench(c: &mut Criterion<CpuTime>) {
    let lidar = LidarModel {
        angular_resolution_deg: 0.17,
        ..Default::default()
    };
    let mut g = c.benchmark_group("visibility_map");
    g.sample_size(10);
    for (name, walls, pieces, stations) in [
        ("2000seg_300st", 500, 1, 300),
        ("8000seg_300st", 500, 4, 300),
        ("2000seg_1200st", 500, 1, 1200),
    ] {
        let (scene, poses) = site(walls, pieces, stations);
        let caster = SceneCaster::new(&scene);
        assert_eq!(caster.primitive_count(), walls * pieces * 4 + 60);
        g.bench_function(name, |b| {
            b.iter(|| visibility_map(&scene, &caster, black_box(&poses), &lidar))
        });
    }
    // The ray casting alone (what the lidar simulator will pay per scan).
    let (scene, poses) = site(500, 1, 300);
    let caster = SceneCaster::new(&scene);
    g.bench_function("cast_only_2000seg_300st", |b| {
        b.iter(|| {
            poses
                .iter()
                .map(|p| {
                    caster
                        .cast_scan(black_box(p), &lidar)
                        .iter()
                        .flatten()
                        .count()
                })
                .sum::<usize>()
        })
    });
    let (scene, _) = site(500, 4, 0);
    g.bench_function("build_caster_8000seg", |b| {
        b.iter(|| SceneCaster::new(black_box(&scene)))
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().with_measurement(CpuTime);
    targets = bench
}
criterion_main!(benches);
