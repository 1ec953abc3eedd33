//! A rosbag2 writer: a bag directory with `metadata.yaml` and one MCAP file
//! (`<dir name>_0.mcap`, profile `ros2`, zstd chunks), `ros2msg` schemas and
//! CDR messages, as `ros2 bag record -s mcap` lays it out. Readable by
//! [`read_bag`](super::read_bag), `ros2 bag`, Foxglove and Python `rosbags`.

use super::BagError;
use super::cdr::{LaserScanMsg, encode_laser_scan};
use super::mcap_read::LASER_SCAN_TYPE;
use super::msgdefs::{laser_scan_definition, odometry_definition};
use super::odom::{ODOMETRY_TYPE, OdometryMsg, encode_odometry};
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// A topic added to a [`BagWriter`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BagTopic(usize);

struct TopicStat {
    name: String,
    type_name: String,
    channel: u16,
    count: u64,
}

/// What [`BagWriter::finish`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct BagWritten {
    /// The bag directory.
    pub dir: PathBuf,
    /// Its MCAP file.
    pub mcap: PathBuf,
    /// Messages written, all topics.
    pub messages: u64,
    /// Size of the MCAP file, bytes.
    pub bytes: u64,
}

/// Writes a rosbag2 bag directory (MCAP storage). Add topics, write
/// CDR-encoded messages (any order of log times), then [`finish`](Self::finish):
/// without it the MCAP has no summary and `metadata.yaml` is not written.
pub struct BagWriter {
    dir: PathBuf,
    mcap_path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<String, u16>,
    topics: Vec<TopicStat>,
    span_ns: Option<(u64, u64)>,
}

/// QoS that `ros2 bag record` stores for a reliable, volatile keep-last-10
/// publisher (rosbag2 metadata version 9 spelling).
const QOS: &str = "- history: keep_last\n  depth: 10\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false";

impl BagWriter {
    /// Starts a bag in `dir`, which must not exist or be empty (as rosbag2:
    /// a bag is never written over another).
    pub fn create(dir: &Path) -> Result<BagWriter, BagError> {
        let werr = |what: &str, e: Box<dyn std::error::Error + Send + Sync>| BagError::Write {
            path: dir.to_path_buf(),
            what: what.to_owned(),
            source: e,
        };
        if dir.exists() {
            let mut entries = std::fs::read_dir(dir).map_err(|e| BagError::io(dir, e))?;
            if entries.next().is_some() {
                return Err(werr(
                    "the directory",
                    "it exists and is not empty; a bag is never written over another".into(),
                ));
            }
        }
        std::fs::create_dir_all(dir).map_err(|e| BagError::io(dir, e))?;
        let name = dir
            .file_name()
            .map_or("bag".into(), |n| n.to_string_lossy().into_owned());
        let mcap_path = dir.join(format!("{name}_0.mcap"));
        let file = File::create(&mcap_path).map_err(|e| BagError::io(&mcap_path, e))?;
        let mcap = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("plansight ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(file))
            .map_err(|e| werr("the MCAP header", e.into()))?;
        Ok(BagWriter {
            dir: dir.to_path_buf(),
            mcap_path,
            mcap,
            schemas: HashMap::new(),
            topics: Vec::new(),
            span_ns: None,
        })
    }

    fn err(&self, what: String, e: mcap::McapError) -> BagError {
        BagError::Write {
            path: self.mcap_path.clone(),
            what,
            source: e.into(),
        }
    }

    /// Adds a topic of ROS 2 type `type_name` (e.g. `nav_msgs/msg/Odometry`)
    /// whose schema is `definition` (`ros2msg` text); messages are CDR.
    pub fn add_topic(
        &mut self,
        topic: &str,
        type_name: &str,
        definition: &str,
    ) -> Result<BagTopic, BagError> {
        let schema = match self.schemas.get(type_name) {
            Some(&id) => id,
            None => {
                let id = self
                    .mcap
                    .add_schema(type_name, "ros2msg", definition.as_bytes())
                    .map_err(|e| self.err(format!("schema {type_name}"), e))?;
                self.schemas.insert(type_name.to_owned(), id);
                id
            }
        };
        let meta = BTreeMap::from([("offered_qos_profiles".to_owned(), QOS.to_owned())]);
        let channel = self
            .mcap
            .add_channel(schema, topic, "cdr", &meta)
            .map_err(|e| self.err(format!("channel {topic}"), e))?;
        self.topics.push(TopicStat {
            name: topic.to_owned(),
            type_name: type_name.to_owned(),
            channel,
            count: 0,
        });
        Ok(BagTopic(self.topics.len() - 1))
    }

    /// Adds a `sensor_msgs/msg/LaserScan` topic.
    pub fn add_laser_scan_topic(&mut self, topic: &str) -> Result<BagTopic, BagError> {
        self.add_topic(topic, LASER_SCAN_TYPE, &laser_scan_definition())
    }

    /// Adds a `nav_msgs/msg/Odometry` topic.
    pub fn add_odometry_topic(&mut self, topic: &str) -> Result<BagTopic, BagError> {
        self.add_topic(topic, ODOMETRY_TYPE, &odometry_definition())
    }

    /// Writes one CDR message (encapsulation header included) logged at
    /// `log_time_ns` (nanoseconds since the epoch, the bag's clock).
    pub fn write_cdr(
        &mut self,
        topic: BagTopic,
        log_time_ns: u64,
        cdr: &[u8],
    ) -> Result<(), BagError> {
        let t = &mut self.topics[topic.0];
        let header = mcap::records::MessageHeader {
            channel_id: t.channel,
            // rosbag2 numbers messages per channel; wrapping after 4 billion is harmless.
            sequence: t.count as u32,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        t.count += 1;
        self.span_ns = Some(match self.span_ns {
            None => (log_time_ns, log_time_ns),
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
        });
        let name = t.name.clone();
        self.mcap
            .write_to_known_channel(&header, cdr)
            .map_err(|e| self.err(format!("a message on {name}"), e))
    }

    /// Writes a LaserScan, logged at its header stamp.
    pub fn write_laser_scan(
        &mut self,
        topic: BagTopic,
        msg: &LaserScanMsg,
    ) -> Result<(), BagError> {
        let t = stamp_ns(msg.sec, msg.nanosec);
        self.write_cdr(topic, t, &encode_laser_scan(msg, true))
    }

    /// Writes an Odometry, logged at its header stamp.
    pub fn write_odometry(&mut self, topic: BagTopic, msg: &OdometryMsg) -> Result<(), BagError> {
        let t = stamp_ns(msg.sec, msg.nanosec);
        self.write_cdr(topic, t, &encode_odometry(msg, true))
    }

    /// Closes the MCAP file (summary, indexes) and writes `metadata.yaml`.
    pub fn finish(mut self) -> Result<BagWritten, BagError> {
        self.mcap
            .finish()
            .map_err(|e| self.err("the MCAP summary".into(), e))?;
        let file_name = self
            .mcap_path
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned());
        let messages: u64 = self.topics.iter().map(|t| t.count).sum();
        let (start, end) = self.span_ns.unwrap_or((0, 0));
        let meta = metadata_yaml(&file_name, &self.topics, start, end - start, messages);
        let meta_path = self.dir.join("metadata.yaml");
        std::fs::write(&meta_path, meta).map_err(|e| BagError::io(&meta_path, e))?;
        let bytes = std::fs::metadata(&self.mcap_path)
            .map_err(|e| BagError::io(&self.mcap_path, e))?
            .len();
        Ok(BagWritten {
            dir: self.dir.clone(),
            mcap: self.mcap_path.clone(),
            messages,
            bytes,
        })
    }
}

/// A stamp in nanoseconds; stamps before the epoch clamp to 0.
fn stamp_ns(sec: i32, nanosec: u32) -> u64 {
    (i64::from(sec) * 1_000_000_000 + i64::from(nanosec)).max(0) as u64
}

/// Quotes a YAML scalar (topic and type names are plain, but be safe).
fn q(s: &str) -> String {
    format!("'{}'", s.replace('\'', "''"))
}

/// rosbag2 `metadata.yaml`, version 9 (Jazzy): what `ros2 bag info` and
/// `rosbags` read.
fn metadata_yaml(file: &str, topics: &[TopicStat], start: u64, dur: u64, count: u64) -> String {
    let mut s = String::from("rosbag2_bagfile_information:\n  version: 9\n");
    let _ = writeln!(s, "  storage_identifier: mcap");
    let _ = writeln!(s, "  duration:\n    nanoseconds: {dur}");
    let _ = writeln!(s, "  starting_time:\n    nanoseconds_since_epoch: {start}");
    let _ = writeln!(s, "  message_count: {count}");
    s.push_str("  topics_with_message_count:\n");
    let qos = QOS.replace('\n', "\\n");
    for t in topics {
        let _ = write!(
            s,
            "    - topic_metadata:\n        name: {}\n        type: {}\n        \
             serialization_format: cdr\n        offered_qos_profiles: \"{qos}\"\n        \
             type_description_hash: ''\n      message_count: {}\n",
            q(&t.name),
            q(&t.type_name),
            t.count
        );
    }
    let _ = writeln!(s, "  compression_format: ''\n  compression_mode: ''");
    let _ = writeln!(s, "  relative_file_paths:\n    - {}", q(file));
    let _ = writeln!(
        s,
        "  files:\n    - path: {}\n      starting_time:\n        nanoseconds_since_epoch: {start}\n      \
         duration:\n        nanoseconds: {dur}\n      message_count: {count}",
        q(file)
    );
    s.push_str("  custom_data: ~\n  ros_distro: jazzy\n");
    s
}
