//! rosbag2 MCAP → `LaserScan` messages → [`Scan`]s, streamed from the file.

use super::BagError;
use super::cdr::{LaserScanMsg, decode_laser_scan};
use super::format::{ScanFormat, detect_format};
use super::info::{TopicAcc, TopicInfo};
use crate::lidar::Scan;
use mcap::sans_io::LinearReaderOptions;
use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::Path;

/// The ROS 2 type name of a laser scan.
pub const LASER_SCAN_TYPE: &str = "sensor_msgs/msg/LaserScan";

/// Longest MCAP record (and decompressed chunk) accepted, bytes. rosbag2 writes
/// chunks of about 1 MB; the limit only stops a corrupt length from becoming
/// an allocation (the default streaming reader aborts the process on garbage).
pub const MAX_RECORD_BYTES: usize = 64 << 20;

/// The scans of one LaserScan topic of a bag, and what the bag holds.
#[derive(Clone, Debug)]
pub struct BagScans {
    /// The topic the scans come from.
    pub topic: String,
    /// `(stamp in seconds, scan)`, sorted by stamp (stable for equal stamps).
    pub scans: Vec<(f64, Scan)>,
    /// Every topic of the bag, by name.
    pub topics: Vec<TopicInfo>,
}

/// Reads a rosbag2 MCAP bag: the bag directory (with `metadata.yaml`) or a
/// `.mcap` file. `topic` picks the LaserScan topic; `None` takes the only one,
/// and several are an error listing them. ROS 1 bags, sqlite3 bags, CARMEN logs
/// and corrupt files are clear errors.
pub fn read_bag(path: &Path, topic: Option<&str>) -> Result<BagScans, BagError> {
    let files = match detect_format(path)? {
        ScanFormat::Mcap(files) => files,
        ScanFormat::Carmen => {
            return Err(BagError::UnknownFormat {
                path: path.to_path_buf(),
                what: "it is a CARMEN log, not a bag".into(),
            });
        }
    };
    let mut topics: BTreeMap<String, TopicAcc> = BTreeMap::new();
    for f in &files {
        read_mcap_file(f, topic, &mut topics)?;
    }
    let laser: Vec<String> = topics
        .iter()
        .filter(|(_, t)| t.is_laser_scan())
        .map(|(n, _)| n.clone())
        .collect();
    let chosen = match topic {
        Some(t) if laser.iter().any(|l| l == t) => t.to_owned(),
        Some(t) => {
            return Err(BagError::UnknownTopic {
                path: path.to_path_buf(),
                topic: t.to_owned(),
                available: laser,
            });
        }
        None => match laser.as_slice() {
            [one] => one.clone(),
            [] => {
                return Err(BagError::NoLaserScanTopic {
                    path: path.to_path_buf(),
                    topics: topics
                        .iter()
                        .map(|(n, t)| format!("{n} ({})", t.type_name))
                        .collect(),
                });
            }
            _ => {
                return Err(BagError::AmbiguousTopic {
                    path: path.to_path_buf(),
                    topics: laser,
                });
            }
        },
    };
    let infos = topics.iter().map(|(n, t)| t.info(n)).collect();
    let mut scans = topics
        .remove(&chosen)
        .map(TopicAcc::into_scans)
        .unwrap_or_default();
    scans.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(BagScans {
        topic: chosen,
        scans,
        topics: infos,
    })
}

/// Streams one `.mcap` file into the per-topic accumulators. Only LaserScan
/// topics (all of them, or just `only`) are decoded; the others are counted.
pub(super) fn read_mcap_file(
    path: &Path,
    only: Option<&str>,
    topics: &mut BTreeMap<String, TopicAcc>,
) -> Result<(), BagError> {
    let file = std::fs::File::open(path).map_err(|e| BagError::io(path, e))?;
    let opts = LinearReaderOptions::default()
        .with_record_length_limit(MAX_RECORD_BYTES)
        .with_prevalidate_chunk_crcs(true);
    let reader = mcap::io::MessageReader::new_with_options(BufReader::new(file), opts);
    for (messages, m) in reader.enumerate() {
        let m = m.map_err(|source| BagError::Mcap {
            path: path.to_path_buf(),
            messages,
            source,
        })?;
        let ch = &m.channel;
        let type_name = ch
            .schema
            .as_ref()
            .map_or("(no schema)", |s| s.name.as_str());
        let is_scan = is_laser_scan_type(type_name) && ch.message_encoding == "cdr";
        let acc = topics
            .entry(ch.topic.clone())
            .or_insert_with(|| TopicAcc::new(type_name, is_scan));
        let log_time = m.log_time as f64 * 1e-9;
        if !is_scan || only.is_some_and(|t| t != ch.topic) {
            acc.count_other(log_time);
            continue;
        }
        let index = acc.count();
        let msg = decode_laser_scan(&m.data).map_err(|source| BagError::BadMessage {
            path: path.to_path_buf(),
            topic: ch.topic.clone(),
            index,
            source,
        })?;
        let (stamp, scan) = scan_from_msg(&msg, log_time).map_err(|reason| BagError::BadScan {
            path: path.to_path_buf(),
            topic: ch.topic.clone(),
            index,
            reason,
        })?;
        acc.add_scan(&msg, stamp, scan);
    }
    Ok(())
}

/// rosbag2 writes `sensor_msgs/msg/LaserScan`; some converters drop the `msg/`.
fn is_laser_scan_type(name: &str) -> bool {
    name == LASER_SCAN_TYPE || name == "sensor_msgs/LaserScan"
}

/// Turns a decoded LaserScan into a stamped [`Scan`]: beam `i` at
/// `angle_min + i·angle_increment`; ranges outside `[range_min, range_max]` or
/// non-finite become no-returns (`NaN`); empty intensities become `NaN`. The
/// stamp is `header.stamp`, or `log_time_s` when the header stamp is zero
/// (drivers that never set it).
pub fn scan_from_msg(msg: &LaserScanMsg, log_time_s: f64) -> Result<(f64, Scan), String> {
    let n = msg.ranges.len();
    if !(msg.angle_min.is_finite() && msg.angle_increment.is_finite()) {
        return Err(format!(
            "angle_min {} / angle_increment {} is not finite",
            msg.angle_min, msg.angle_increment
        ));
    }
    let intensities: Vec<f64> = match msg.intensities.len() {
        0 => vec![f64::NAN; n],
        m if m == n => msg.intensities.iter().map(|&v| f64::from(v)).collect(),
        m => return Err(format!("{n} ranges but {m} intensities")),
    };
    let (a0, da) = (f64::from(msg.angle_min), f64::from(msg.angle_increment));
    let angles = (0..n).map(|i| a0 + i as f64 * da).collect();
    let (lo, hi) = (msg.range_min, msg.range_max);
    // A NaN limit (an unset field) rejects nothing.
    let ranges = msg
        .ranges
        .iter()
        .map(|&r| {
            let below = lo.is_finite() && r < lo;
            let above = hi.is_finite() && r > hi;
            if r.is_finite() && !below && !above {
                f64::from(r)
            } else {
                f64::NAN
            }
        })
        .collect();
    let mut scan = Scan::new(angles, ranges, intensities).map_err(|e| e.to_string())?;
    let stamp = if msg.sec == 0 && msg.nanosec == 0 {
        log_time_s
    } else {
        msg.stamp()
    };
    scan.stamp = Some(stamp);
    Ok((stamp, scan))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(ranges: Vec<f32>, intensities: Vec<f32>) -> LaserScanMsg {
        LaserScanMsg {
            sec: 10,
            nanosec: 500_000_000,
            frame_id: "laser".into(),
            angle_min: -1.0,
            angle_max: 1.0,
            angle_increment: 0.5,
            time_increment: 0.0,
            scan_time: 0.1,
            range_min: 0.1,
            range_max: 5.0,
            ranges,
            intensities,
        }
    }

    #[test]
    fn limits_become_no_returns_and_missing_intensities_nan() {
        let m = msg(vec![0.05, 0.1, 2.0, 5.0, 5.01], vec![]);
        let (t, s) = scan_from_msg(&m, 99.0).unwrap();
        assert!((t - 10.5).abs() < 1e-12);
        assert_eq!(s.stamp, Some(t));
        assert!(s.ranges[0].is_nan() && s.ranges[4].is_nan());
        assert_eq!(&s.ranges[1..4], &[0.1f32 as f64, 2.0, 5.0]);
        assert!(s.intensities.iter().all(|v| v.is_nan()));
        assert!((s.angles[4] - 1.0).abs() < 1e-7);
    }

    #[test]
    fn zero_stamp_falls_back_to_log_time_and_mismatch_is_an_error() {
        let mut m = msg(vec![1.0, 2.0], vec![3.0, 4.0]);
        m.sec = 0;
        m.nanosec = 0;
        assert_eq!(scan_from_msg(&m, 99.0).unwrap().0, 99.0);
        let m = msg(vec![1.0, 2.0], vec![3.0]);
        assert!(
            scan_from_msg(&m, 0.0)
                .unwrap_err()
                .contains("2 ranges but 1")
        );
    }
}
