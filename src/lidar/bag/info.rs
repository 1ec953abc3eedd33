//! What a bag or log holds, per topic: counts, rate, beam layout, limits and
//! intensity range (`plansight scans`).

use super::cdr::LaserScanMsg;
use super::format::{ScanFormat, detect_format};
use super::mcap_read::Decode;
use super::mcap_read::read_mcap_file;
use super::odom::{OdomSample, OdometryMsg};
use super::{BagError, CarmenOptions, read_carmen};
use crate::lidar::Scan;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

/// The beam layout of a laser topic (taken from its first message).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BeamLayout {
    /// Beams per scan.
    pub beams: usize,
    /// First beam angle, degrees (robot frame, counter-clockwise).
    pub angle_min_deg: f64,
    /// Last beam angle as the sensor declares it (`angle_max`), degrees.
    pub angle_max_deg: f64,
    /// Angle of the last beam as used (`angle_min + (n − 1)·increment`), degrees.
    pub last_beam_deg: f64,
    /// Angle between beams, degrees.
    pub increment_deg: f64,
    /// Shortest valid range the sensor declares, metres.
    pub range_min_m: f64,
    /// Longest valid range the sensor declares, metres.
    pub range_max_m: f64,
    /// Shortest and longest return seen over all scans, metres.
    pub returns_m: Option<[f64; 2]>,
    /// Smallest and largest intensity over all scans (`None`: no intensities).
    pub intensity: Option<[f64; 2]>,
    /// Frame id of the first message.
    pub frame_id: String,
    /// Times the layout (beams, first angle, increment) changed between messages.
    pub layout_changes: usize,
}

/// One topic (or CARMEN message type) of a bag or log.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopicInfo {
    /// Topic name (a CARMEN message type for logs).
    pub topic: String,
    /// Message type (schema name).
    pub message_type: String,
    /// Messages on the topic.
    pub count: usize,
    /// First and last stamp, seconds.
    pub stamps: Option<[f64; 2]>,
    /// Mean message rate, Hz (`(count − 1) / span`).
    pub rate_hz: Option<f64>,
    /// Beam layout, for laser topics.
    pub layout: Option<BeamLayout>,
}

/// A file's summary for `plansight scans`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScansReport {
    /// The path given.
    pub path: String,
    /// `rosbag2-mcap` or `carmen`.
    pub format: String,
    /// Topics by name.
    pub topics: Vec<TopicInfo>,
    /// Remarks (skipped CARMEN messages, the max range used).
    pub notes: Vec<String>,
}

/// The layout of one message, before it is folded into a [`BeamLayout`].
pub(crate) struct RawLayout<'a> {
    pub beams: usize,
    pub angle_min: f64,
    pub angle_max: f64,
    pub increment: f64,
    pub range_min: f64,
    pub range_max: f64,
    pub frame_id: &'a str,
}

impl<'a> From<&'a LaserScanMsg> for RawLayout<'a> {
    fn from(m: &'a LaserScanMsg) -> Self {
        RawLayout {
            beams: m.ranges.len(),
            angle_min: f64::from(m.angle_min),
            angle_max: f64::from(m.angle_max),
            increment: f64::from(m.angle_increment),
            range_min: f64::from(m.range_min),
            range_max: f64::from(m.range_max),
            frame_id: &m.frame_id,
        }
    }
}

/// Accumulates one topic while streaming.
pub(crate) struct TopicAcc {
    pub type_name: String,
    laser: bool,
    odometry: bool,
    count: usize,
    stamps: Option<[f64; 2]>,
    scans: Vec<(f64, Scan)>,
    odom: Vec<OdomSample>,
    /// `(frame_id, child_frame_id)` of the first odometry message.
    odom_frames: Option<(String, String)>,
    layout: Option<BeamLayout>,
    last_key: Option<(usize, u64, u64)>,
}

fn widen(span: &mut Option<[f64; 2]>, v: f64) {
    if !v.is_finite() {
        return;
    }
    *span = Some(match *span {
        None => [v, v],
        Some([lo, hi]) => [lo.min(v), hi.max(v)],
    });
}

impl TopicAcc {
    pub fn new(type_name: &str, laser: bool) -> TopicAcc {
        TopicAcc {
            type_name: type_name.to_owned(),
            laser,
            odometry: false,
            count: 0,
            stamps: None,
            scans: Vec::new(),
            odom: Vec::new(),
            odom_frames: None,
            layout: None,
            last_key: None,
        }
    }

    /// An accumulator for a `nav_msgs/msg/Odometry` topic.
    pub fn new_odometry(type_name: &str) -> TopicAcc {
        TopicAcc {
            odometry: true,
            ..TopicAcc::new(type_name, false)
        }
    }

    pub fn is_laser_scan(&self) -> bool {
        self.laser
    }

    pub fn is_odometry(&self) -> bool {
        self.odometry
    }

    pub fn add_odom(&mut self, msg: &OdometryMsg, sample: OdomSample) {
        self.count_other(sample.stamp);
        self.odom_frames
            .get_or_insert_with(|| (msg.frame_id.clone(), msg.child_frame_id.clone()));
        self.odom.push(sample);
    }

    /// The odometry samples and the first message's frames.
    pub fn into_odometry(self) -> (Vec<OdomSample>, Option<(String, String)>) {
        (self.odom, self.odom_frames)
    }

    pub fn count(&self) -> usize {
        self.count
    }

    pub fn count_other(&mut self, stamp: f64) {
        self.count += 1;
        widen(&mut self.stamps, stamp);
    }

    pub fn add_scan<'a>(&mut self, raw: impl Into<RawLayout<'a>>, stamp: f64, scan: Scan) {
        let raw = raw.into();
        self.count_other(stamp);
        let key = (raw.beams, raw.angle_min.to_bits(), raw.increment.to_bits());
        let layout = self.layout.get_or_insert_with(|| BeamLayout {
            beams: raw.beams,
            angle_min_deg: raw.angle_min.to_degrees(),
            angle_max_deg: raw.angle_max.to_degrees(),
            last_beam_deg: (raw.angle_min + raw.beams.saturating_sub(1) as f64 * raw.increment)
                .to_degrees(),
            increment_deg: raw.increment.to_degrees(),
            range_min_m: raw.range_min,
            range_max_m: raw.range_max,
            returns_m: None,
            intensity: None,
            frame_id: raw.frame_id.to_owned(),
            layout_changes: 0,
        });
        if self.last_key.is_some_and(|k| k != key) {
            layout.layout_changes += 1;
        }
        self.last_key = Some(key);
        for &r in scan.ranges.iter().filter(|r| r.is_finite()) {
            widen(&mut layout.returns_m, r);
        }
        for &v in &scan.intensities {
            widen(&mut layout.intensity, v);
        }
        self.scans.push((stamp, scan));
    }

    pub fn info(&self, topic: &str) -> TopicInfo {
        let rate_hz = match self.stamps {
            Some([a, b]) if self.count >= 2 && b > a => Some((self.count - 1) as f64 / (b - a)),
            _ => None,
        };
        TopicInfo {
            topic: topic.to_owned(),
            message_type: self.type_name.clone(),
            count: self.count,
            stamps: self.stamps,
            rate_hz,
            layout: self.layout.clone(),
        }
    }

    pub fn into_scans(self) -> Vec<(f64, Scan)> {
        self.scans
    }
}

/// Summarises a rosbag2 MCAP bag or a CARMEN log: every topic with its count
/// and rate, and for laser topics the beam layout, limits and intensity range.
/// `topic` restricts decoding to one LaserScan topic (the others are counted).
pub fn describe_scans(path: &Path, topic: Option<&str>) -> Result<ScansReport, BagError> {
    let shown = path.display().to_string();
    match detect_format(path)? {
        ScanFormat::Mcap(files) => {
            let mut topics: BTreeMap<String, TopicAcc> = BTreeMap::new();
            for f in &files {
                read_mcap_file(f, Decode::scans(topic), &mut topics)?;
            }
            if let Some(t) = topic
                && !topics.get(t).is_some_and(TopicAcc::is_laser_scan)
            {
                return Err(BagError::UnknownTopic {
                    path: path.to_path_buf(),
                    topic: t.to_owned(),
                    available: topics
                        .iter()
                        .filter(|(_, a)| a.is_laser_scan())
                        .map(|(n, _)| n.clone())
                        .collect(),
                });
            }
            let notes = files
                .iter()
                .map(|f| format!("read {}", f.display()))
                .collect();
            Ok(ScansReport {
                path: shown,
                format: "rosbag2-mcap".into(),
                topics: topics.iter().map(|(n, t)| t.info(n)).collect(),
                notes,
            })
        }
        ScanFormat::Carmen => {
            let log = read_carmen(path, &CarmenOptions::default())?;
            Ok(ScansReport {
                path: shown,
                format: "carmen".into(),
                topics: log.topic_infos(),
                notes: log.notes(),
            })
        }
    }
}

impl ScansReport {
    /// A human-readable table.
    pub fn render_text(&self) -> String {
        let mut s = format!("{} ({})\n", self.path, self.format);
        for t in &self.topics {
            let rate = t.rate_hz.map_or("-".into(), |r| format!("{r:.2} Hz"));
            let span = t
                .stamps
                .map_or(String::new(), |[a, b]| format!(", {a:.3} .. {b:.3} s"));
            let _ = writeln!(
                s,
                "  {}  [{}]  {} message(s), {rate}{span}",
                t.topic, t.message_type, t.count
            );
            if let Some(l) = &t.layout {
                let _ = writeln!(
                    s,
                    "    {} beams, {:.3}° .. {:.3}° step {:.4}° (last beam at {:.3}°), frame `{}`",
                    l.beams,
                    l.angle_min_deg,
                    l.angle_max_deg,
                    l.increment_deg,
                    l.last_beam_deg,
                    l.frame_id
                );
                let seen = l.returns_m.map_or("no returns".into(), |[a, b]| {
                    format!("returns {a:.3} .. {b:.3} m")
                });
                let _ = writeln!(
                    s,
                    "    range limits {:.3} .. {:.3} m, {seen}",
                    l.range_min_m, l.range_max_m
                );
                let inten = l.intensity.map_or("no intensities".into(), |[a, b]| {
                    format!("intensity {a} .. {b}")
                });
                let _ = writeln!(s, "    {inten}, layout changes: {}", l.layout_changes);
            }
        }
        for n in &self.notes {
            let _ = writeln!(s, "  note: {n}");
        }
        s
    }
}
