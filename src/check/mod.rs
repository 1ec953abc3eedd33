//! `check`: before work starts, predict how well the robot will localize at
//! every station of the sequence, and advise where to add reflectors.
//!
//! ```text
//! Project ──StationModel::new(k)──▶ scene, caster, prediction, reflector + wall information
//!   ──check_project──▶ CheckReport (σ, weakest direction, DOP, verdict per station; reflectors lost)
//!   ──advise──▶ Advice (ranked reflector positions, the stations each rescues) ──write_advice_dxf──▶ DXF copy
//! ```
//!
//! # Model (notes "accuracy-and-speed-limits" §3)
//! - **Reflectors**: for every beam of the noise-free scan from the planned pose
//!   that returns from a visible reflector, the known-radius centre information
//!   nnᵀ/(σ² cos²ψ); beams more grazing than the extractor's cap (cos ψ < 0.3)
//!   add none (their linearised information is not realised by the fit when σ
//!   is comparable to the radius; validated against the Monte Carlo of the
//!   real extractor, conservative in heading at short range). Each centre enters the pose information as
//!   Jᵀ I_c J with J = [−Rᵀ | −S m].
//! - **Walls**: [`wall_fisher_information`](crate::localize::icp::wall_fisher_information)
//!   of the standing walls and the fixed structures (gb-model uses both).
//! - **Fused**: the sum of the two informations. Its inverse is the predicted
//!   covariance; a singular information (one straight wall, a corridor with no
//!   reflector) leaves the free axes `None`, never divides by zero.
//! - The map (drawn reflector positions, walls) is taken as exact (a surveyed
//!   reflector's σ beyond the fix's 1 mm for drawn ones is added to its
//!   centre's covariance), and an advised
//!   reflector's own shadow on walls and other reflectors is neglected.
//!
//! # Verdict
//! With σ_pos the largest eigen-σ of the position covariance and σθ the heading σ:
//! **OK** when 3σ_pos ≤ `tolerance.position_mm` and 3σθ ≤ `tolerance.heading_deg`;
//! **MARGINAL** when that fails but 1σ fits; **UNLOCALIZABLE** when a direction is
//! unconstrained or 1σ alone exceeds the tolerance.
//!
//! # Units
//! Metres and radians inside; reports in millimetres and degrees; positions in
//! the drawing frame.

mod accuracy;
mod advice;
mod advise;
mod candidates;
mod reflector_info;
mod report;
mod station;
mod write;

pub use accuracy::{Accuracy, Verdict, Weakest};
pub use advise::{Advice, AdviseError, AdviseParams, AdvisedPosition, TaskVerdict, advise};
pub use candidates::{CandidateSource, default_spacing};
pub use reflector_info::{centre_to_pose_information, reflector_information};
pub use report::{CheckReport, MappingCheck, ReflectorLoss, StationCheck, check_project};
pub use station::StationModel;
pub use write::write_advice_dxf;
