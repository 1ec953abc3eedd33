//! Walls drawn as pairs of LINEs (the two faces of each wall, as architects
//! draw them): from inside the room only the near face of each wall is seen,
//! and a prior off in heading must not hand the near face's far returns to the
//! face behind it (issue 19: a real drawing's wall reported 50 mm off).

use plansight::geom::{Point, pose};
use plansight::lidar::{LidarModel, SimParams, simulate_scan};
use plansight::pipeline::{ScanStatus, StationParams, estimate_scan};
use plansight::plan::{Geometry, Source, Wall};
use plansight::sequence::Scene;
use plansight::verify::Tolerance;
use plansight::visibility::SceneCaster;

fn line(id: &str, a: (f64, f64), b: (f64, f64)) -> Wall {
    Wall {
        id: id.into(),
        source: Source {
            layer: "A-WALL".into(),
            handle: id.into(),
        },
        geometry: Geometry::Polyline {
            points: vec![Point::new(a.0, a.1), Point::new(b.0, b.1)],
            closed: false,
        },
    }
}

/// The corner of a hall inside 160 mm walls, each wall its inner and its
/// outer face as separate LINEs (the outer faces run on to the outer corner):
/// a 21 m west wall, a 4 m north wall, a 7 m south wall, open to the east.
fn hall() -> Scene {
    let (t, h) = (0.16, 21.16);
    let walls = vec![
        line("west-in", (t, t), (t, h)),
        line("west-out", (0.0, 0.0), (0.0, h + t)),
        line("north-in", (4.11, h), (t, h)),
        line("north-out", (4.21, h + t), (0.0, h + t)),
        line("south-in", (t, t), (7.16, t)),
        line("south-out", (0.0, 0.0), (7.16, 0.0)),
    ];
    Scene {
        task_index: 1,
        fixed: Vec::new(),
        reflectors: Vec::new(),
        walls,
    }
}

/// Stops near the hall's north end, the robot 20 mm and ±0.5° off its mark:
/// the west wall's returns 10 m down the hall land 87 mm nearer the outer
/// face at the planned heading. Every stop is localized OK on the inner
/// faces, no wall left out, within 2 mm.
#[test]
fn the_face_behind_a_thin_face_takes_none_of_its_returns() {
    let scene = hall();
    let caster = SceneCaster::new(&scene);
    let lidar = LidarModel {
        angular_resolution_deg: 0.25,
        ..LidarModel::default()
    };
    let params = StationParams::new(&lidar, &Tolerance::default());
    let mut failures = Vec::new();
    for (k, (x, y, heading, turn)) in [
        (3.236, 19.195, -148.94, 0.5),
        (3.236, 19.195, -148.94, -0.5),
        (2.5, 18.0, -120.0, 0.5),
        (3.0, 17.0, 170.0, -0.5),
    ]
    .into_iter()
    .enumerate()
    {
        let planned = pose(x, y, f64::to_radians(heading));
        let truth = pose(x + 0.017, y + 0.011, f64::to_radians(heading + turn));
        let scan = simulate_scan(&caster, &truth, &lidar, &SimParams::default(), k as u64).scan;
        let fix = estimate_scan(&scene, &[], &scan, &planned, &lidar, &params);
        let err = fix
            .estimate
            .as_ref()
            .map(|e| (e.pose.translation.vector - truth.translation.vector).norm() * 1e3);
        if fix.status != ScanStatus::Ok || err.is_none_or(|e| e > 2.0) {
            failures.push((k, fix.status, fix.concerns, err));
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}
