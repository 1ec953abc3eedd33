//! `sequence`: the build sequence / task file (TOML) → [`Project`], and the
//! [`Scene`] standing at each task.
//!
//! # Units
//! Poses in the task file are in drawing units and degrees; a [`Project`] holds
//! metres and radians.

mod error;
mod project;
mod scene;
mod summary;
mod task_file;

pub use error::{Location, SequenceError, SequenceErrorKind};
pub use project::{Project, Task};
pub use scene::Scene;
pub use summary::{SequenceSummary, TaskRow};
