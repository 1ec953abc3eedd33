//! Scenes built in code, for the visibility tests.

use plansight::geom::Point;
use plansight::lidar::LidarModel;
use plansight::plan::{Fixed, Geometry, Reflector, Source, Wall};
use plansight::sequence::Scene;
use plansight::visibility::{Prediction, ReflectorState, TargetKind};

pub fn source(handle: &str) -> Source {
    Source {
        layer: "TEST".into(),
        handle: handle.into(),
    }
}

pub fn wall(id: &str, points: &[(f64, f64)], closed: bool) -> Wall {
    Wall {
        id: id.into(),
        source: source(id),
        geometry: Geometry::Polyline {
            points: points.iter().map(|&(x, y)| Point::new(x, y)).collect(),
            closed,
        },
    }
}

/// A closed rectangle from (x0, y0) to (x1, y1), vertices counter-clockwise
/// from the lower left: segment 0 is the bottom face, 2 the top face.
pub fn rect(id: &str, x0: f64, y0: f64, x1: f64, y1: f64) -> Wall {
    wall(id, &[(x0, y0), (x1, y0), (x1, y1), (x0, y1)], true)
}

pub fn reflector(id: &str, x: f64, y: f64, diameter: f64) -> Reflector {
    Reflector {
        id: id.into(),
        source: source(id),
        center: Point::new(x, y),
        diameter,
        sigma_m: None,
    }
}

pub fn scene(walls: Vec<Wall>, reflectors: Vec<Reflector>, fixed: Vec<Fixed>) -> Scene {
    Scene {
        task_index: 0,
        fixed,
        reflectors,
        walls,
    }
}

pub fn lidar(res_deg: f64) -> LidarModel {
    LidarModel {
        angular_resolution_deg: res_deg,
        ..Default::default()
    }
}

pub fn state_of(p: &Prediction, id: &str) -> ReflectorState {
    p.reflectors
        .iter()
        .find(|r| r.id == id)
        .unwrap()
        .state
        .clone()
}

pub fn occluder(p: &Prediction, id: &str) -> Option<(TargetKind, String)> {
    match state_of(p, id) {
        ReflectorState::Occluded { by } => by.map(|b| (b.kind, b.id)),
        s => panic!("{id} is {s:?}, expected occluded"),
    }
}
