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
//!
//! `pipeline` is the glue where the stages meet: [`pipeline::estimate_scan`]
//! is the one per-scan estimator (reflectors, walls, fusion, the scan check),
//! [`pipeline::localize_station`] adds the paper's methods, and
//! [`pipeline::Runner`] steps through the build. `check`, `eval`, `locate`
//! and `mapping` (where the reflectors really stand, issue 24) sit on top of it.
//!
//! # Example
//!
//! Load a task file, predict what the lidar sees at one station, and localize
//! one simulated scan taken 4 mm and 0.2° off the plan:
//!
//! ```
//! use plansight::geom::pose;
//! use plansight::lidar::{SimParams, simulate_scan};
//! use plansight::pipeline::{ScanStatus, StationParams, estimate_scan};
//! use plansight::sequence::Project;
//! use plansight::visibility::{SceneCaster, predict};
//!
//! let tasks = concat!(env!("CARGO_MANIFEST_DIR"), "/tasks/seed-site.toml");
//! let project = Project::load(tasks)?;
//! let (k, lidar) = (3, &project.lidar); // task g: two plates stand, reflectors in view
//! let task = &project.tasks[k];
//! let scene = project.scene_at(k);
//! let caster = SceneCaster::new(&scene);
//!
//! let prediction = predict(&scene, &caster, &task.planned, lidar);
//! assert_eq!(prediction.condition.number(), 2); // reflectors and walls
//!
//! let truth = task.planned * pose(0.004, 0.0, 0.2f64.to_radians());
//! // The scan is cast from the lidar (`[lidar] mount` on the robot); the
//! // estimate is the robot's reference point again.
//! let at = lidar.lidar_pose(&truth);
//! let scan = simulate_scan(&caster, &at, lidar, &SimParams::default(), 7).scan;
//! let params = StationParams::new(lidar, &project.tolerance);
//! let fix = estimate_scan(&scene, &[], &scan, &task.planned, lidar, &params);
//! assert_eq!(fix.status, ScanStatus::Ok, "{:?}", fix.concerns);
//! let est = fix.estimate.expect("a pose");
//! let error = (est.pose.translation.vector - truth.translation.vector).norm();
//! assert!(error < 0.005, "{error} m off");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod check;
pub mod eval;
pub mod geom;
pub mod landmarks;
pub mod lidar;
pub mod localize;
pub mod locate;
pub mod mapping;
pub mod node;
pub mod pipeline;
pub mod plan;
pub mod report;
pub mod sequence;
pub mod track;
pub mod verify;
pub mod visibility;
