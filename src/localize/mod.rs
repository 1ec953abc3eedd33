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

mod arti_ref;
mod crlb;
pub mod fusion;
pub mod icp;
pub mod integrity;
mod reflectors;
pub mod scan_to_scan;
mod status;
mod trilaterate;
pub mod walls;

pub use arti_ref::{ReflectorStage, fix_estimate};
pub use crlb::{centre_to_pose_information, reflector_centre_information, reflector_pose_crlb};
pub use integrity::{Integrity, fuse_with_integrity};
pub use reflectors::{
    FixStatus, LocalizeParams, ReflectorFix, ReflectorResidual, RejectReason, RejectedDetection,
    WeakReason, locate_with_reflectors,
};
pub use status::{Excluded, MethodStatus};
pub use trilaterate::{Observation, PoseFit, multilaterate, refine_pose};
