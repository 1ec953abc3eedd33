//! Closed outlines seen from inside: a room or a hoarding drawn as one closed
//! polyline around the robot, and exterior walls drawn as two closed rings
//! (outer and inner line). Their faces' front is the side the lidar is on;
//! walls-only localization must use them (median ≤ 1 mm).

use plansight::geom::{Point, Pose, pose};
use plansight::lidar::{LidarModel, SimParams, simulate_scan};
use plansight::localize::walls::wall_deviations;
use plansight::pipeline::{ScanStatus, StationParams, estimate_scan};
use plansight::plan::{Geometry, Source, Wall};
use plansight::sequence::Scene;
use plansight::verify::Tolerance;
use plansight::visibility::SceneCaster;

fn ring(id: &str, pts: &[(f64, f64)]) -> Wall {
    Wall {
        id: id.into(),
        source: Source {
            layer: "A-WALL".into(),
            handle: id.into(),
        },
        geometry: Geometry::Polyline {
            points: pts.iter().map(|&(x, y)| Point::new(x, y)).collect(),
            closed: true,
        },
    }
}

fn scene(walls: Vec<Wall>) -> Scene {
    Scene {
        task_index: 1,
        fixed: Vec::new(),
        reflectors: Vec::new(),
        walls,
    }
}

/// An L-shaped room, 12 × 8 m less a 5 × 3 m corner, counter-clockwise.
const ROOM: [(f64, f64); 6] = [
    (0.0, 0.0),
    (12.0, 0.0),
    (12.0, 5.0),
    (7.0, 5.0),
    (7.0, 8.0),
    (0.0, 8.0),
];

/// Position errors (m) of the fused pose over `runs` seeded stops, each 15 mm
/// and 0.4° off the planned pose `plan`; asserts every stop is OK.
fn errors(scene: &Scene, plan: &Pose, runs: u64) -> Vec<f64> {
    let lidar = LidarModel::default();
    let caster = SceneCaster::new(scene);
    // The walls stand exactly where drawn: the matcher against them.
    let exact = Tolerance {
        wall_mm: 0.0,
        ..Tolerance::default()
    };
    let params = StationParams::new(&lidar, &exact);
    let mut out: Vec<f64> = (0..runs)
        .map(|seed| {
            let a = seed as f64 * 2.4;
            let truth = plan * pose(0.015 * a.cos(), 0.015 * a.sin(), 0.4f64.to_radians());
            let scan = simulate_scan(&caster, &truth, &lidar, &SimParams::default(), seed).scan;
            let fix = estimate_scan(scene, &[], &scan, plan, &lidar, &params);
            assert_eq!(
                fix.status,
                ScanStatus::Ok,
                "seed {seed}: {:?}",
                fix.concerns
            );
            let e = fix.estimate.expect("a pose").pose;
            (e.translation.vector - truth.translation.vector).norm()
        })
        .collect();
    out.sort_by(f64::total_cmp);
    out
}

fn median(v: &[f64]) -> f64 {
    v[v.len() / 2]
}

/// Prints the sorted errors `e` of the stops at `plan` (`--nocapture`).
fn print_errors(what: &str, plan: &Pose, e: &[f64]) {
    println!(
        "{what}, at ({:.1}, {:.1}): median {:.2} mm, worst {:.2} mm of {}",
        plan.translation.x,
        plan.translation.y,
        median(e) * 1e3,
        e[e.len() - 1] * 1e3,
        e.len()
    );
}

#[test]
fn a_room_drawn_as_one_closed_outline_localizes_the_robot_inside_it() {
    // Both windings: the front must not depend on how the outline was drawn.
    let ccw = ROOM.to_vec();
    let cw: Vec<(f64, f64)> = ROOM.iter().rev().copied().collect();
    for (name, pts) in [("counter-clockwise", ccw), ("clockwise", cw)] {
        let s = scene(vec![ring("room", &pts)]);
        for plan in [
            pose(3.0, 3.0, 0.3),
            pose(9.5, 2.0, -2.0),
            pose(2.0, 6.5, 1.2),
        ] {
            let e = errors(&s, &plan, 9);
            print_errors(&format!("room, {name}"), &plan, &e);
            // Measured 0.26–0.41 mm median, 0.97 mm worst of 9.
            assert!(median(&e) <= 0.0008, "{name} {plan:?}: median {e:?}");
            assert!(e[e.len() - 1] <= 0.002, "{name} {plan:?}: worst {e:?}");
        }
    }
}

#[test]
fn exterior_walls_drawn_as_two_closed_rings_are_seen_from_inside() {
    // A 240 mm exterior wall: outer line and inner line as two closed rings,
    // with a solid column block (seen from outside) inside the building.
    let outer = [(0.0, 0.0), (20.0, 0.0), (20.0, 12.0), (0.0, 12.0)];
    let inner = [(0.24, 0.24), (19.76, 0.24), (19.76, 11.76), (0.24, 11.76)];
    let block = [(8.0, 5.0), (9.0, 5.0), (9.0, 6.5), (8.0, 6.5)];
    let s = scene(vec![
        ring("outer", &outer),
        ring("inner", &inner),
        ring("block", &block),
    ]);
    for plan in [pose(4.0, 3.0, 0.0), pose(15.0, 9.0, 2.5)] {
        let e = errors(&s, &plan, 9);
        print_errors("two rings", &plan, &e);
        // Measured 0.27–0.30 mm median, 0.59 mm worst of 9.
        assert!(median(&e) <= 0.0006, "{plan:?}: median {e:?}");
        assert!(e[e.len() - 1] <= 0.0012, "{plan:?}: worst {e:?}");
    }
}

#[test]
fn the_as_built_check_measures_a_room_from_inside() {
    // The room built 12 mm larger on every side: seen from inside, every
    // face stands 12 mm further from the lidar than drawn.
    let built = [
        (-0.012, -0.012),
        (12.012, -0.012),
        (12.012, 5.012),
        (7.012, 5.012),
        (7.012, 8.012),
        (-0.012, 8.012),
    ];
    let drawn = scene(vec![ring("room", &ROOM)]);
    let lidar = LidarModel::default();
    let at = pose(4.0, 2.5, 0.2);
    let scan = simulate_scan(
        &SceneCaster::new(&scene(vec![ring("room", &built)])),
        &at,
        &lidar,
        &SimParams::default(),
        3,
    )
    .scan;
    let model = plansight::localize::icp::WallModel::new(&drawn, true, &[], 0.3);
    let pts = plansight::localize::icp::building_points(&scan, lidar.intensity_threshold);
    let dev = wall_deviations(&model, &pts, &at, 0.010);
    let room = dev
        .iter()
        .find(|d| d.wall == "room")
        .expect("the room is measured");
    // Offsets are along the face's front normal (toward the lidar): -12 mm.
    assert!(room.points > 1000, "{room:?}");
    assert!((room.offset_m + 0.012).abs() < 0.003, "{room:?}");
    assert!(room.flagged, "{room:?}");
}
