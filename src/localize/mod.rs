//! `localize`: the robot pose in the drawing frame. This module holds the
//! reflector fix (the paper's Arti-Ref-M, §3.1.2) and its Cramér–Rao bound.
//!
//! Detections (robot frame, from `landmarks`) + map reflectors →
//! [`locate_with_reflectors`] → [`ReflectorFix`].
//!
//! # Units
//! Metres and radians; poses are `world_from_robot`; covariances in m², rad².

mod crlb;
mod reflectors;
mod trilaterate;

pub use crlb::{reflector_centre_information, reflector_pose_crlb};
pub use reflectors::{
    FixStatus, LocalizeParams, ReflectorFix, ReflectorResidual, RejectReason, RejectedDetection,
    WeakReason, locate_with_reflectors,
};
pub use trilaterate::{Observation, PoseFit, multilaterate, refine_pose};
