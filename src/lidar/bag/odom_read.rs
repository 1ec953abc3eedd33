//! A bag's odometry topic → time-sorted [`OdomSample`]s, alone or in the same
//! pass as its scans.
//!
//! # Memory
//! The MCAP files are streamed (never held whole). What is kept: the decoded
//! scans of the LaserScan topic asked for (of every LaserScan topic when none
//! is named, as [`read_bag`](super::read_bag) does) and, for odometry, one
//! [`OdomSample`] (about 130 bytes) per message of the odometry topic(s)
//! decoded. A one-pass read ([`read_bag_with_odometry`]) therefore costs the
//! scans plus the samples; two passes ([`read_bag`](super::read_bag) then
//! [`read_bag_odometry`]) cost the same memory and read the files twice.

use super::BagError;
use super::info::TopicAcc;
use super::mcap_read::{BagScans, Decode, Want, choose_topic, mcap_files, read_mcap_file};
use super::odom::{ODOMETRY_TYPE, OdomSample};
use std::collections::BTreeMap;
use std::path::Path;

/// The odometry of one topic of a bag.
#[derive(Clone, Debug, PartialEq)]
pub struct BagOdometry {
    /// The topic.
    pub topic: String,
    /// `header.frame_id` of its first message (the odometry frame, e.g. `odom`).
    pub frame_id: String,
    /// `child_frame_id` of its first message (the robot, e.g. `base_link`).
    pub child_frame_id: String,
    /// The samples, sorted by stamp (stable for equal stamps).
    pub samples: Vec<OdomSample>,
}

/// A bag's scans and odometry, read in one pass.
#[derive(Clone, Debug)]
pub struct BagRecording {
    /// The scans of the LaserScan topic (see [`read_bag`](super::read_bag)).
    pub scans: BagScans,
    /// The odometry, `None` when no topic was named and the bag has no
    /// `nav_msgs/msg/Odometry` topic.
    pub odometry: Option<BagOdometry>,
}

/// Reads the odometry of a rosbag2 MCAP bag (directory or `.mcap`).
///
/// `topic` names the odometry topic; a topic that is absent, or is not a
/// `nav_msgs/msg/Odometry`, is [`BagError::NoOdometryTopic`] listing the
/// topics the bag has. `None` takes the bag's only Odometry topic, gives
/// `Ok(None)` when there is none (odometry is optional) and
/// [`BagError::AmbiguousOdometryTopic`] when there are several.
pub fn read_bag_odometry(
    path: &Path,
    topic: Option<&str>,
) -> Result<Option<BagOdometry>, BagError> {
    let decode = Decode {
        scans: Want::Nothing,
        odometry: Want::from_option(topic),
    };
    let mut topics = BTreeMap::new();
    for f in &mcap_files(path)? {
        read_mcap_file(f, decode, &mut topics)?;
    }
    choose_odometry(path, topic, &mut topics)
}

/// Reads a bag's scans and odometry in one pass: the scans as
/// [`read_bag`](super::read_bag) with `scan_topic`, the odometry as
/// [`read_bag_odometry`] with `odom_topic`.
pub fn read_bag_with_odometry(
    path: &Path,
    scan_topic: Option<&str>,
    odom_topic: Option<&str>,
) -> Result<BagRecording, BagError> {
    let decode = Decode {
        scans: Want::from_option(scan_topic),
        odometry: Want::from_option(odom_topic),
    };
    let mut topics = BTreeMap::new();
    for f in &mcap_files(path)? {
        read_mcap_file(f, decode, &mut topics)?;
    }
    let odometry = choose_odometry(path, odom_topic, &mut topics)?;
    let scans = choose_topic(path, scan_topic, topics)?;
    Ok(BagRecording { scans, odometry })
}

/// Takes the requested (or only) odometry topic's samples out of `topics`.
fn choose_odometry(
    path: &Path,
    topic: Option<&str>,
    topics: &mut BTreeMap<String, TopicAcc>,
) -> Result<Option<BagOdometry>, BagError> {
    let odom: Vec<String> = topics
        .iter()
        .filter(|(_, t)| t.is_odometry())
        .map(|(n, _)| n.clone())
        .collect();
    let chosen = match topic {
        Some(t) if odom.iter().any(|o| o == t) => t.to_owned(),
        Some(t) => {
            return Err(BagError::NoOdometryTopic {
                path: path.to_path_buf(),
                topic: t.to_owned(),
                topics: topics
                    .iter()
                    .map(|(n, t)| format!("{n} ({})", t.type_name))
                    .collect(),
            });
        }
        None => match odom.as_slice() {
            [] => return Ok(None),
            [one] => one.clone(),
            _ => {
                return Err(BagError::AmbiguousOdometryTopic {
                    path: path.to_path_buf(),
                    topics: odom,
                });
            }
        },
    };
    // The accumulator stays in the map (emptied) so the topic list is whole.
    let acc = topics
        .get_mut(&chosen)
        .map(|a| std::mem::replace(a, TopicAcc::new_odometry(ODOMETRY_TYPE)));
    let (mut samples, frames) = acc.map(TopicAcc::into_odometry).unwrap_or_default();
    samples.sort_by(|a, b| a.stamp.total_cmp(&b.stamp));
    let (frame_id, child_frame_id) = frames.unwrap_or_default();
    Ok(Some(BagOdometry {
        topic: chosen,
        frame_id,
        child_frame_id,
        samples,
    }))
}
