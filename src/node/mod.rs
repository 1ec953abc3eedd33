//! `node`: plansight as a ROS 2 node on a robot (pure Rust: `ros2-client` on
//! RustDDS, no ROS installation).
//!
//! In: `sensor_msgs/msg/LaserScan` (sensor-data QoS) and, optionally,
//! `nav_msgs/msg/Odometry`. Out, every scan: the tracked pose on `~/pose`
//! (frame `map`, the drawing's), `map → odom` on `/tf`; at 1 Hz and on every
//! change of status, `/diagnostics`. Services `~/verify` and `~/built` step
//! through the build; each verdict also goes to `~/verdict` (latched). The
//! run log makes a restart (`--resume`) lose nothing.
//!
//! With `--foxglove PORT` the same view goes live to Foxglove over the SDK's
//! WebSocket server ([`LiveView`]).
//!
//! [`NodeCore`] is the node without the middleware (what every message and
//! call does); [`run_node`] puts it on the wire.

mod core;
mod dds;
mod live;
mod log;
pub mod msg;

pub use core::{
    Answer, BadInput, Counters, FUTURE_S, MAP_FRAME, NodeCore, NodeError, ScanOutput,
    TF_TOLERANCE_S, node_header,
};
pub use dds::{
    NODE_NAME, NodeConfig, NodeNames, NodeSummary, SERVICE_MAPPING, resolve, run_node, service_qos,
    trigger_type, unix_now,
};
pub use live::LiveView;
pub use log::{NodeEvent, NodeLog, NodeLogContents, read_node_log};
