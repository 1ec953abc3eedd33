//! # plansight
//!
//! Keeps a construction robot localized while the building it is making grows
//! around it. The data flows one way:
//!
//! ```text
//! plan (DXF → SitePlan) → sequence (tasks → Scene at task k) → visibility (prediction)
//!   → lidar (scans) → landmarks (reflectors) → localize (trilateration, ICP, fusion)
//!   → verify (placement) → report
//! ```
//!
//! Units inside are metres and radians (f64); DXF units are converted on import.
#![warn(missing_docs)]

pub mod check;
pub mod eval;
pub mod geom;
pub mod landmarks;
pub mod lidar;
pub mod localize;
pub mod locate;
pub mod pipeline;
pub mod plan;
pub mod report;
pub mod sequence;
pub mod verify;
pub mod visibility;
