//! `localize`: the robot pose in the drawing frame, from reflectors (the paper's
//! Arti-Ref-M, §3.1.2), from walls (the ICP family and model-aided Gb-ICP,
//! §3.2.1), and their fusion (MALOBAL, §3.2.2, and plansight's integrity-checked
//! information fusion).
//!
//! Detections (robot frame, from `landmarks`) + map reflectors →
//! [`locate_with_reflectors`] → [`ReflectorFix`]; scan + standing walls →
//! [`icp::locate_on_walls`] → [`icp::Registration`]; both → [`fusion`].
//!
//! # Units
//! Metres and radians; poses are `world_from_robot`; covariances in m², rad².

mod crlb;
pub mod fusion;
pub mod icp;
mod reflectors;
mod trilaterate;

pub use crlb::{centre_to_pose_information, reflector_centre_information, reflector_pose_crlb};
pub use reflectors::{
    FixStatus, LocalizeParams, ReflectorFix, ReflectorResidual, RejectReason, RejectedDetection,
    WeakReason, locate_with_reflectors,
};
pub use trilaterate::{Observation, PoseFit, multilaterate, refine_pose};
