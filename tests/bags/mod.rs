//! Helpers for the bag tests: locating the real data, building LaserScan
//! messages and writing rosbag2-style MCAP files with `mcap::Writer`.
#![allow(dead_code)]

use plansight::lidar::bag::{LASER_SCAN_TYPE, LaserScanMsg, encode_laser_scan};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[path = "../common/mod.rs"]
mod common;

/// `../shared/realdata/lidar/<rel>`, or `None` (with the reason printed) when
/// absent; a failure under `PLANSIGHT_STRICT=1` (tests/common/mod.rs).
pub fn realdata(rel: &str) -> Option<PathBuf> {
    common::realdata(&format!("lidar/{rel}"))
}

/// A LaserScan of `ranges` from −90° at 1° steps, limits 0.05..20 m.
pub fn laser(sec: i32, ranges: Vec<f32>, intensities: Vec<f32>) -> LaserScanMsg {
    let n = ranges.len().max(1) as f32;
    LaserScanMsg {
        sec,
        nanosec: 0,
        frame_id: "laser".into(),
        angle_min: (-90f32).to_radians(),
        angle_max: (-90f32 + n - 1.0).to_radians(),
        angle_increment: 1f32.to_radians(),
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: 0.05,
        range_max: 20.0,
        ranges,
        intensities,
    }
}

/// One channel of a test bag: topic, schema name, and (log time ns, payload) messages.
pub struct Channel<'a> {
    pub topic: &'a str,
    pub schema: &'a str,
    pub messages: Vec<(u64, Vec<u8>)>,
}

impl<'a> Channel<'a> {
    /// A LaserScan channel of CDR-encoded messages, log time = header stamp.
    pub fn scans(topic: &'a str, msgs: &[LaserScanMsg], little_endian: bool) -> Self {
        Channel {
            topic,
            schema: LASER_SCAN_TYPE,
            messages: msgs
                .iter()
                .map(|m| {
                    (
                        m.sec as u64 * 1_000_000_000,
                        encode_laser_scan(m, little_endian),
                    )
                })
                .collect(),
        }
    }
}

/// Writes an MCAP file with the ros2 profile (zstd chunks, as rosbag2 does).
pub fn write_mcap(path: &Path, channels: &[Channel]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(file)
        .unwrap();
    let mut ids = Vec::new();
    for c in channels {
        let schema = w.add_schema(c.schema, "ros2msg", b"# test schema").unwrap();
        ids.push(
            w.add_channel(schema, c.topic, "cdr", &BTreeMap::new())
                .unwrap(),
        );
    }
    for (c, &id) in channels.iter().zip(&ids) {
        for (seq, (t, data)) in c.messages.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq as u32,
                log_time: *t,
                publish_time: *t,
            };
            w.write_to_known_channel(&header, data).unwrap();
        }
    }
    w.finish().unwrap();
}
