//! Errors of the bag and log readers and of scan-to-task selection.

use super::cdr::CdrError;
use std::path::PathBuf;

/// Why real scans could not be read or matched to tasks. Every message names
/// the file (and line, topic or message) and what is wrong.
///
/// A cause (an I/O, MCAP or CDR error) is the variant's `source()`, not part of
/// its message: print the chain (anyhow's `{:#}`) to see it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BagError {
    /// The file or directory cannot be read.
    #[error("cannot read {}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A ROS 1 bag (`#ROSBAG V2.0`) where a rosbag2 was expected.
    #[error(
        "{} is a ROS 1 bag (`#ROSBAG V2.0`), not a ROS 2 bag (rosbag2); convert it with \
         `rosbags-convert` or record with ROS 2 (MCAP storage)", path.display()
    )]
    Ros1Bag {
        /// The bag.
        path: PathBuf,
    },
    /// rosbag2 sqlite3 storage.
    #[error(
        "{}: sqlite3 storage is not supported; convert with `ros2 bag convert` to mcap",
        path.display()
    )]
    Sqlite {
        /// The `.db3` file or bag directory.
        path: PathBuf,
    },
    /// Not a format this reader knows.
    #[error(
        "{}: not a rosbag2 MCAP file, bag directory or CARMEN log ({what})", path.display()
    )]
    UnknownFormat {
        /// The path.
        path: PathBuf,
        /// What was found instead.
        what: String,
    },
    /// A directory without any `.mcap` file.
    #[error("{}: no .mcap file in this directory (is it a rosbag2 bag?)", path.display())]
    NoMcapInDirectory {
        /// The directory.
        path: PathBuf,
    },
    /// The MCAP container is corrupt or truncated.
    #[error(
        "{}: corrupt or truncated MCAP after {messages} message(s)", path.display()
    )]
    Mcap {
        /// The `.mcap` file.
        path: PathBuf,
        /// Messages read before the fault.
        messages: usize,
        /// What the MCAP reader found.
        source: mcap::McapError,
    },
    /// A schema, channel or message record is malformed (a length that runs
    /// past the record, invalid UTF-8, an unknown or redefined id).
    #[error("{}: corrupt MCAP after {messages} message(s): {what}", path.display())]
    BadRecord {
        /// The `.mcap` file.
        path: PathBuf,
        /// Messages read before the fault.
        messages: usize,
        /// What is wrong, naming the record.
        what: String,
    },
    /// The `mcap` crate's reader panicked on this file (caught).
    #[error("{}: the MCAP reader failed after {messages} message(s) ({message}); the file is probably corrupt", path.display())]
    ReaderPanicked {
        /// The `.mcap` file.
        path: PathBuf,
        /// Messages read before the fault.
        messages: usize,
        /// The panic message.
        message: String,
    },
    /// No LaserScan topic in the bag.
    #[error(
        "{}: no sensor_msgs/msg/LaserScan topic (topics: {})", path.display(), list(topics)
    )]
    NoLaserScanTopic {
        /// The bag.
        path: PathBuf,
        /// `topic (type)` of every topic seen.
        topics: Vec<String>,
    },
    /// Several LaserScan topics and no `--topic`.
    #[error(
        "{}: several LaserScan topics, pick one with --topic: {}", path.display(), list(topics)
    )]
    AmbiguousTopic {
        /// The bag.
        path: PathBuf,
        /// The LaserScan topics.
        topics: Vec<String>,
    },
    /// `--topic` names no LaserScan topic of the bag.
    #[error(
        "{}: no LaserScan topic `{topic}` (LaserScan topics: {})", path.display(), list(available)
    )]
    UnknownTopic {
        /// The bag.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// The LaserScan topics present.
        available: Vec<String>,
    },
    /// `--odom-topic` names no `nav_msgs/msg/Odometry` topic of the bag.
    #[error(
        "{}: no nav_msgs/msg/Odometry topic `{topic}` (topics: {})", path.display(), list(topics)
    )]
    NoOdometryTopic {
        /// The bag.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// `topic (type)` of every topic seen.
        topics: Vec<String>,
    },
    /// Several Odometry topics and no `--odom-topic`.
    #[error(
        "{}: several nav_msgs/msg/Odometry topics, pick one with --odom-topic: {}",
        path.display(), list(topics)
    )]
    AmbiguousOdometryTopic {
        /// The bag.
        path: PathBuf,
        /// The Odometry topics.
        topics: Vec<String>,
    },
    /// An Odometry message decodes but is not a usable pose.
    #[error("{}: topic {topic}, message {index}: {reason}", path.display())]
    BadOdometry {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message on its topic (0-based).
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// The bag writer could not write (see the source).
    #[error("{}: cannot write the bag: {what}", path.display())]
    Write {
        /// The bag directory or file.
        path: PathBuf,
        /// What was being written.
        what: String,
        /// The I/O or MCAP error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// `--topic` given for a CARMEN log.
    #[error("{}: a CARMEN log has no topics; drop --topic `{topic}`", path.display())]
    TopicOnCarmen {
        /// The log.
        path: PathBuf,
        /// The topic given.
        topic: String,
    },
    /// A LaserScan or Odometry message does not decode.
    #[error("{}: topic {topic}, message {index}", path.display())]
    BadMessage {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message on its topic (0-based).
        index: usize,
        /// The CDR fault.
        source: CdrError,
    },
    /// A LaserScan decodes but cannot be a scan.
    #[error("{}: topic {topic}, message {index}: {reason}", path.display())]
    BadScan {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message on its topic (0-based).
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// A malformed CARMEN line.
    #[error("{}:{line}: {reason}", path.display())]
    Carmen {
        /// The log.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A malformed or inconsistent `stations.csv` row.
    #[error("{}:{line}: {reason}", path.display())]
    Stations {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A task has no row in `stations.csv`.
    #[error("{}: no row for task `{task}` (every task needs a `task_id,time` row)", path.display())]
    StationMissing {
        /// The CSV file.
        path: PathBuf,
        /// The task.
        task: String,
    },
    /// Stop detection found a different number of stops than tasks.
    #[error(
        "found {found} stop(s) (still for at least {min_still_s} s) in the scans but there are \
         {tasks} task(s); give a stations.csv instead"
    )]
    StopCount {
        /// Stops found.
        found: usize,
        /// Tasks.
        tasks: usize,
        /// Shortest stop, seconds.
        min_still_s: f64,
    },
    /// No scans at all.
    #[error("{what}: no laser scans")]
    NoScans {
        /// The source.
        what: String,
    },
}

fn list(v: &[String]) -> String {
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

impl BagError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> BagError {
        BagError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
