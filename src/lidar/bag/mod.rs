//! `lidar::bag`: real scans in. ROS 2 bags (rosbag2, MCAP storage) of
//! `sensor_msgs/msg/LaserScan` and CARMEN logs become time-stamped [`Scan`]s;
//! a bag's `nav_msgs/msg/Odometry` becomes [`OdomSample`]s
//! ([`read_bag_odometry`], or [`read_bag_with_odometry`] in one pass).
//! [`BagWriter`] writes rosbag2 bags (the simulated drive, tests).
//!
//! Path → [`detect_format`] → [`read_bag`] (MCAP) or [`read_carmen`] (CARMEN) →
//! `Vec<(stamp, Scan)>`; [`read_timed_scans`] does either, [`describe_scans`]
//! summarises a file for `plansight scans`.
//!
//! # Units
//! Stamps in seconds (the bag's `header.stamp`, or the log's own clock);
//! angles in radians in the laser frame, which is taken as the robot frame
//! (LaserScan follows REP-103: 0 = forward, counter-clockwise); ranges in
//! metres, `NaN` = no return (outside `[range_min, range_max]`, non-finite, or a
//! CARMEN reading at the maximum); intensities in device units, `NaN` if absent.
//!
//! # Robustness
//! MCAP is streamed with a record-length limit and chunk CRCs checked before
//! decompression ([`MAX_RECORD_BYTES`]); CDR is decoded by a bounds-checked
//! decoder ([`decode_laser_scan`]). Garbage, truncated and hostile inputs give a
//! [`BagError`], in bounded memory.
//!
//! [`Scan`]: crate::lidar::Scan

mod cdr;
mod error;
mod format;
mod info;
mod mcap_read;
mod msgdefs;
mod odom;
mod odom_read;
mod write;

pub use cdr::{CdrError, LaserScanMsg, decode_laser_scan, encode_laser_scan};
pub use error::BagError;
pub use format::{ScanFormat, detect_format};
pub use info::{BeamLayout, ScansReport, TopicInfo, describe_scans};
pub(crate) use info::{RawLayout, TopicAcc};
pub use mcap_read::{
    BagScans, LASER_SCAN_TYPE, MAX_RECORD_BYTES, read_bag, read_mcap_reader, scan_from_msg,
};
pub use msgdefs::{laser_scan_definition, odometry_definition};
pub use odom::{
    ODOMETRY_TYPE, OdomSample, OdometryMsg, decode_odometry, encode_odometry, split_stamp,
};
pub use odom_read::{BagOdometry, BagRecording, read_bag_odometry, read_bag_with_odometry};
pub use write::{BagTopic, BagWriter, BagWritten};

pub use super::carmen::{CarmenLog, CarmenOptions, CarmenScan, OdomRecord, read_carmen};

use super::Scan;
use std::path::Path;

/// Reads the time-stamped scans of a rosbag2 MCAP bag (directory or `.mcap`)
/// or a CARMEN log (plain or gzipped), sorted by stamp. `topic` picks the
/// LaserScan topic of a bag (see [`read_bag`]); it must be `None` for a CARMEN
/// log, whose laser messages are all used.
pub fn read_timed_scans(path: &Path, topic: Option<&str>) -> Result<Vec<(f64, Scan)>, BagError> {
    match detect_format(path)? {
        ScanFormat::Carmen => {
            if let Some(t) = topic {
                return Err(BagError::TopicOnCarmen {
                    path: path.to_path_buf(),
                    topic: t.to_owned(),
                });
            }
            let log = read_carmen(path, &CarmenOptions::default())?;
            Ok(log.timed_scans())
        }
        _ => Ok(read_bag(path, topic)?.scans),
    }
}
