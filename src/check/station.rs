//! One station of the sequence, predicted once: the scene at its task, the
//! caster, the noise-free scan from the planned pose, and the information of
//! its reflector and wall hits. Both `check` and `advise` start from these.

use super::accuracy::Accuracy;
use super::reflector_info::{centre_informations, reflector_information};
use crate::geom::Pose;
use crate::landmarks::{ExtractParams, nominal_diameter};
use crate::localize::icp::wall_fisher_information;
use crate::sequence::{Project, Scene};
use crate::visibility::{self, PredictParams, Prediction, SceneCaster};
use nalgebra::{Matrix2, Matrix3};

/// A station with everything predicted at its planned pose.
pub struct StationModel {
    /// Task index.
    pub task: usize,
    /// The scene standing while the robot localizes there.
    pub scene: Scene,
    /// Its ray caster.
    pub caster: SceneCaster,
    /// The planned pose (the robot's).
    pub planned: Pose,
    /// The lidar's pose there (`[lidar] mount`): where the beams start.
    pub lidar_pose: Pose,
    /// The visibility prediction at the planned pose.
    pub prediction: Prediction,
    /// Information of the visible reflectors' hits, about the robot's pose.
    pub reflector_info: Matrix3<f64>,
    /// Per visible reflector (index into the scene's reflectors): the
    /// information of its centre, in the lidar's frame at `lidar_pose` (what
    /// `reflector_info` sums).
    pub reflector_centres: Vec<(usize, Matrix2<f64>)>,
    /// Information of the wall and fixed-structure hits about the lidar's
    /// pose (the reflector mapping prediction works in the lidar's frame).
    pub wall_info_at_lidar: Matrix3<f64>,
    /// Information of the wall and fixed-structure hits (gb-model uses
    /// both), about the robot's pose.
    pub wall_info: Matrix3<f64>,
}

impl StationModel {
    /// Predicts task `k` of `project`.
    pub fn new(project: &Project, k: usize) -> StationModel {
        StationModel::with_caster(project, k, &SceneCaster::for_sequence(project))
    }

    /// Predicts task `k` of `project` with the sequence's caster
    /// ([`SceneCaster::for_sequence`]), shared by every station.
    pub fn with_caster(project: &Project, k: usize, sequence: &SceneCaster) -> StationModel {
        let scene = project.scene_at(k);
        let caster = sequence.standing(project.standing_count(k));
        let planned = project.tasks[k].planned;
        let lidar = &project.lidar;
        // The beams start at the lidar; the information about its pose is
        // carried over to the robot's, which the tolerance is about.
        let at = lidar.lidar_pose(&planned);
        let hits = caster.cast_scan(&at, lidar);
        // `visibility::predict` from the scan already cast at the lidar's pose.
        let mut prediction =
            visibility::predict_from_scan(&scene, &hits, &at, lidar, &PredictParams::default());
        prediction.pose = planned;
        let min_cos = grazing_cap(project);
        let reflector_centres = centre_informations(&scene.reflectors, &hits, &at, lidar, min_cos);
        let to_robot = |i: Matrix3<f64>| lidar.mount.robot_information(&at, &i);
        let reflector_info = to_robot(reflector_information(
            &scene.reflectors,
            &hits,
            &at,
            lidar,
            min_cos,
        ));
        let wall_info_at_lidar = wall_fisher_information(&scene, &caster, &at, lidar, true);
        let wall_info = to_robot(wall_info_at_lidar);
        StationModel {
            task: k,
            scene,
            caster,
            planned,
            lidar_pose: at,
            prediction,
            reflector_info,
            reflector_centres,
            wall_info_at_lidar,
            wall_info,
        }
    }

    /// Predicted accuracy of the reflector fix alone.
    pub fn reflectors(&self) -> Accuracy {
        Accuracy::from_information(&self.reflector_info)
    }

    /// Predicted accuracy of the wall registration alone.
    pub fn walls(&self) -> Accuracy {
        Accuracy::from_information(&self.wall_info)
    }

    /// Predicted accuracy of the fusion: the information sum.
    pub fn fused(&self) -> Accuracy {
        Accuracy::from_information(&(self.reflector_info + self.wall_info))
    }
}

/// The reflector extractor's grazing-beam cap for this project's sensor.
pub(crate) fn grazing_cap(project: &Project) -> f64 {
    let d = nominal_diameter(&project.plan.reflectors).unwrap_or(0.1);
    ExtractParams::from_lidar(&project.lidar, d).min_cos_incidence
}
