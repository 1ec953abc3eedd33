//! rosbag2 MCAP → `LaserScan` messages → [`Scan`]s, streamed from the file.

use super::BagError;
use super::cdr::{LaserScanMsg, decode_laser_scan};
use super::format::{ScanFormat, detect_format};
use super::info::{TopicAcc, TopicInfo};
use super::odom::{ODOMETRY_TYPE, OdomSample, decode_odometry};
use crate::lidar::Scan;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::{BTreeMap, HashMap};
use std::io::{BufReader, Read};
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
    let files = mcap_files(path)?;
    let mut topics: BTreeMap<String, TopicAcc> = BTreeMap::new();
    for f in &files {
        read_mcap_file(f, Decode::scans(topic), &mut topics)?;
    }
    choose_topic(path, topic, topics)
}

/// The MCAP files of a bag path (a rosbag2 directory or one `.mcap`).
pub(super) fn mcap_files(path: &Path) -> Result<Vec<std::path::PathBuf>, BagError> {
    match detect_format(path)? {
        ScanFormat::Mcap(files) => Ok(files),
        ScanFormat::Carmen => Err(BagError::UnknownFormat {
            path: path.to_path_buf(),
            what: "it is a CARMEN log, not a bag".into(),
        }),
    }
}

/// [`read_bag`] on one MCAP file's bytes from `reader` (streamed, never held
/// whole); `path` only names the file in errors.
pub fn read_mcap_reader(
    path: &Path,
    reader: impl Read,
    topic: Option<&str>,
) -> Result<BagScans, BagError> {
    let mut topics: BTreeMap<String, TopicAcc> = BTreeMap::new();
    read_mcap_stream(path, reader, Decode::scans(topic), &mut topics)?;
    choose_topic(path, topic, topics)
}

/// The scans of the requested (or only) LaserScan topic.
pub(super) fn choose_topic(
    path: &Path,
    topic: Option<&str>,
    topics: BTreeMap<String, TopicAcc>,
) -> Result<BagScans, BagError> {
    let mut topics = topics;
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

/// Which topics of a kind one pass decodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Want<'a> {
    /// None: the messages are only counted.
    Nothing,
    /// Every topic of the kind.
    All,
    /// This topic only.
    Only(&'a str),
}

impl Want<'_> {
    fn wants(&self, topic: &str) -> bool {
        match self {
            Want::Nothing => false,
            Want::All => true,
            Want::Only(t) => *t == topic,
        }
    }

    /// `Some(t)` → that topic, `None` → every topic of the kind.
    pub(super) fn from_option(topic: Option<&str>) -> Want<'_> {
        topic.map_or(Want::All, Want::Only)
    }
}

/// What one pass over a bag decodes: LaserScan and Odometry topics; every
/// other message is only counted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Decode<'a> {
    pub scans: Want<'a>,
    pub odometry: Want<'a>,
}

impl<'a> Decode<'a> {
    /// The scans of `topic` (or of every LaserScan topic), no odometry.
    pub(super) fn scans(topic: Option<&'a str>) -> Decode<'a> {
        Decode {
            scans: Want::from_option(topic),
            odometry: Want::Nothing,
        }
    }
}

/// Streams one `.mcap` file into the per-topic accumulators, decoding what
/// `decode` asks for and counting the rest.
pub(super) fn read_mcap_file(
    path: &Path,
    decode: Decode,
    topics: &mut BTreeMap<String, TopicAcc>,
) -> Result<(), BagError> {
    let file = std::fs::File::open(path).map_err(|e| BagError::io(path, e))?;
    read_mcap_stream(path, BufReader::new(file), decode, topics)
}

/// [`read_mcap_file`] on any byte stream; `path` names it in errors.
///
/// The `mcap` crate frames records (magic, record lengths against
/// [`MAX_RECORD_BYTES`], chunk CRCs and decompression), but the schema,
/// channel and message records are decoded here: the crate's record parser
/// reserves whatever a string or byte-array length claims before checking it
/// against the record (a 401-byte file asked for 4 GB, fuzz target `bag`).
fn read_mcap_stream(
    path: &Path,
    mut reader: impl Read,
    decode: Decode,
    topics: &mut BTreeMap<String, TopicAcc>,
) -> Result<(), BagError> {
    let opts = LinearReaderOptions::default()
        .with_record_length_limit(MAX_RECORD_BYTES)
        .with_prevalidate_chunk_crcs(true)
        .with_emit_chunks(false);
    let mut linear = LinearReader::new_with_options(opts);
    let mut ids = Channels::default();
    let mut messages = 0usize;
    let mcap_err = |messages, source| BagError::Mcap {
        path: path.to_path_buf(),
        messages,
        source,
    };
    loop {
        // The crate's chunk framing can panic (an inner record longer than
        // its chunk underflows a subtraction, mcap 0.26 linear_reader.rs:745,
        // fuzz target `bag`); the event is copied out of the guard.
        let event = crate::plan::catch_reader_panic(|| match linear.next_event() {
            None => Ok(None),
            Some(Err(e)) => Err(e),
            Some(Ok(LinearReadEvent::ReadRequest(need))) => Ok(Some(Event::Read(need))),
            Some(Ok(LinearReadEvent::Record { opcode, data })) => {
                Ok(Some(Event::Record(opcode, data.to_vec())))
            }
        })
        .map_err(|message| BagError::ReaderPanicked {
            path: path.to_path_buf(),
            messages,
            message,
        })?;
        let Some(event) = event.map_err(|e| mcap_err(messages, e))? else {
            break;
        };
        let need = match event {
            Event::Read(need) => need,
            Event::Record(opcode, data) => {
                let m = ids
                    .record(opcode, &data)
                    .map_err(|what| BagError::BadRecord {
                        path: path.to_path_buf(),
                        messages,
                        what,
                    })?;
                if let Some((ch, log_time, payload)) = m {
                    on_message(path, ch, log_time, payload, decode, topics)?;
                    messages += 1;
                }
                continue;
            }
        };
        let buf = linear.insert(need);
        let n = loop {
            match reader.read(buf) {
                Ok(n) => break n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(mcap_err(messages, e.into())),
            }
        };
        linear.notify_read(n);
    }
    Ok(())
}

/// One message of the bag: counted, and decoded when it is a LaserScan or an
/// Odometry of a topic asked for.
fn on_message(
    path: &Path,
    ch: &ChannelInfo,
    log_time_ns: u64,
    data: &[u8],
    decode: Decode,
    topics: &mut BTreeMap<String, TopicAcc>,
) -> Result<(), BagError> {
    let type_name = ch.schema_name.as_deref().unwrap_or("(no schema)");
    let cdr = ch.message_encoding == "cdr";
    let is_scan = is_laser_scan_type(type_name) && cdr;
    let is_odom = is_odometry_type(type_name) && cdr;
    let acc = topics.entry(ch.topic.clone()).or_insert_with(|| {
        if is_odom {
            TopicAcc::new_odometry(type_name)
        } else {
            TopicAcc::new(type_name, is_scan)
        }
    });
    let log_time = log_time_ns as f64 * 1e-9;
    let index = acc.count();
    if is_odom && decode.odometry.wants(&ch.topic) {
        let msg = decode_odometry(data).map_err(|source| BagError::BadMessage {
            path: path.to_path_buf(),
            topic: ch.topic.clone(),
            index,
            source,
        })?;
        let sample =
            OdomSample::from_msg(&msg, log_time).map_err(|reason| BagError::BadOdometry {
                path: path.to_path_buf(),
                topic: ch.topic.clone(),
                index,
                reason,
            })?;
        acc.add_odom(&msg, sample);
        return Ok(());
    }
    if !is_scan || !decode.scans.wants(&ch.topic) {
        acc.count_other(log_time);
        return Ok(());
    }
    let msg = decode_laser_scan(data).map_err(|source| BagError::BadMessage {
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
    Ok(())
}

/// What a message needs from its channel.
#[derive(PartialEq)]
struct ChannelInfo {
    topic: String,
    schema_id: u16,
    schema_name: Option<String>,
    message_encoding: String,
}

/// Schemas and channels by id, as the records define them. The summary
/// section repeats them; a repeat must match.
#[derive(Default)]
struct Channels {
    /// Schema id → (name, encoding).
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, ChannelInfo>,
}

/// One step of the linear reader, owned so it can leave the panic guard.
enum Event {
    Read(usize),
    Record(u8, Vec<u8>),
}

/// A message record: its channel, log time (ns) and payload.
type RecordMessage<'c, 'a> = (&'c ChannelInfo, u64, &'a [u8]);

const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;

impl Channels {
    /// Takes in one record; a message comes back with its channel, log time
    /// (ns) and payload. Records plansight does not use are skipped unparsed.
    fn record<'a>(
        &mut self,
        opcode: u8,
        data: &'a [u8],
    ) -> Result<Option<RecordMessage<'_, 'a>>, String> {
        let mut f = Fields { data, pos: 0 };
        match opcode {
            OP_SCHEMA => {
                let what = "schema record";
                let id = f.u16(what)?;
                let name = f.string(what)?;
                let encoding = f.string(what)?;
                let n = f.u32(what)?;
                f.bytes(n as usize, what)?;
                if id == 0 {
                    return Err(format!("{what} `{name}` has the reserved id 0"));
                }
                let new = (name.to_owned(), encoding.to_owned());
                match self.schemas.get(&id) {
                    Some(old) if *old != new => {
                        Err(format!("schema {id} is defined twice, differently"))
                    }
                    Some(_) => Ok(None),
                    None => {
                        self.schemas.insert(id, new);
                        Ok(None)
                    }
                }
            }
            OP_CHANNEL => {
                let what = "channel record";
                let id = f.u16(what)?;
                let schema_id = f.u16(what)?;
                let topic = f.string(what)?;
                let message_encoding = f.string(what)?;
                let n = f.u32(what)?;
                f.bytes(n as usize, what)?; // metadata map: not used
                let schema_name = match schema_id {
                    0 => None,
                    s => Some(
                        self.schemas
                            .get(&s)
                            .ok_or_else(|| {
                                format!("channel `{topic}` refers to unknown schema {s}")
                            })?
                            .0
                            .clone(),
                    ),
                };
                let new = ChannelInfo {
                    topic: topic.to_owned(),
                    schema_id,
                    schema_name,
                    message_encoding: message_encoding.to_owned(),
                };
                match self.channels.get(&id) {
                    Some(old) if *old != new => Err(format!(
                        "channel {id} (`{topic}`) is defined twice, differently"
                    )),
                    Some(_) => Ok(None),
                    None => {
                        self.channels.insert(id, new);
                        Ok(None)
                    }
                }
            }
            OP_MESSAGE => {
                let what = "message record";
                let channel = f.u16(what)?;
                let sequence = f.u32(what)?;
                let log_time = f.u64(what)?;
                let _publish_time = f.u64(what)?;
                let ch = self.channels.get(&channel).ok_or_else(|| {
                    format!("message {sequence} refers to unknown channel {channel}")
                })?;
                Ok(Some((ch, log_time, &data[f.pos..])))
            }
            // Reserved by the spec: zeros (a sparse or wiped file) would
            // otherwise stream by as empty unknown records, 9 bytes at a time.
            0x00 => Err("record with the reserved opcode 0x00: not MCAP data".into()),
            _ => Ok(None),
        }
    }
}

/// Little-endian MCAP record fields, every length checked against the record.
struct Fields<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Fields<'a> {
    fn bytes(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return Err(format!(
                "{what} of {} bytes has a field of {n} bytes at offset {}",
                self.data.len(),
                self.pos
            ));
        };
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let b = self.bytes(N, what)?;
        Ok(b.try_into().expect("N bytes"))
    }

    fn u16(&mut self, what: &str) -> Result<u16, String> {
        self.array(what).map(u16::from_le_bytes)
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        self.array(what).map(u32::from_le_bytes)
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        self.array(what).map(u64::from_le_bytes)
    }

    fn string(&mut self, what: &str) -> Result<&'a str, String> {
        let n = self.u32(what)?;
        let b = self.bytes(n as usize, what)?;
        std::str::from_utf8(b).map_err(|_| format!("{what} has a string that is not UTF-8"))
    }
}

/// rosbag2 writes `sensor_msgs/msg/LaserScan`; some converters drop the `msg/`.
fn is_laser_scan_type(name: &str) -> bool {
    name == LASER_SCAN_TYPE || name == "sensor_msgs/LaserScan"
}

/// As [`is_laser_scan_type`], for `nav_msgs/msg/Odometry`.
fn is_odometry_type(name: &str) -> bool {
    name == ODOMETRY_TYPE || name == "nav_msgs/Odometry"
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
