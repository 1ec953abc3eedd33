//! `visibility`: from the scene at task k, predict what the lidar sees at a pose.
//!
//! ```text
//! Scene ──SceneCaster::new──▶ SceneCaster ──cast_scan(pose, lidar)──▶ [Option<Hit>] per beam
//!                                   └──predict(scene, caster, pose, lidar)──▶ Prediction
//! Prediction(s) ──TaskPrediction::new──▶ PredictionReport (JSON, table)
//!               ──PredictionWriter::push──▶ `predict --json` (streamed, visible items only)
//! Project ──SequenceScene::new──▶ one scene + caster for every task (walls masked by build step)
//! ```
//!
//! # Definitions
//! - A reflector is *visible* when at least `min_reflector_hits` beams return
//!   from it first. Otherwise it is *outside_fov* (its whole angular extent is
//!   outside the field of view), *out_of_range* (its near surface is beyond
//!   `max_range_m`, or closer than `min_range_m`), else *occluded*: by the item
//!   most beams toward it hit instead, or by nothing when it is too narrow for
//!   enough beams at that range ("too few beams").
//! - A reflector's *range* is the distance to its centre (surface range + D/2,
//!   as the paper trilaterates); its *bearing* is that of its centre.
//! - A wall is *visible* (for the working condition) with at least
//!   [`PredictParams::min_wall_hits`] returns (default 3).
//! - Working condition (paper §4): 1 reflectors only, 2 reflectors and built
//!   walls, 3 built walls only, 0 neither. "Reflectors" means ≥ 1 visible, as
//!   in the paper; `reflectors_visible` tells later stages whether that is
//!   enough for trilateration. Fixed structures are reported but not counted.
//!
//! # Units
//! Metres and radians; poses are `world_from_robot` in the drawing frame;
//! bearings are in the robot frame.

mod caster;
mod predict;
mod ray_shapes;
mod reflectors;
mod report;
mod stream;
mod surfaces;

pub use caster::{Hit, SceneCaster, Target, TargetKind};
pub use predict::{
    Blocker, Interval, PredictParams, Prediction, ReflectorState, ReflectorVisibility,
    SequenceScene, SurfaceVisibility, WorkingCondition, predict, predict_from_scan, predict_many,
    predict_with,
};
pub use report::{
    PredictionReport, PredictionTable, ReflectorReport, SurfaceReport, TaskPrediction,
};
pub use stream::PredictionWriter;
