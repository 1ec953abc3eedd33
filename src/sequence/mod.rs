//! `sequence`: the build sequence / task file (TOML) → [`Project`], and the
//! [`Scene`] standing at each task.
//!
//! # Units
//! Poses in the task file are in drawing units and degrees; a [`Project`] holds
//! metres and radians.

mod scene;

pub use scene::Scene;
