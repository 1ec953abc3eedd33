//! CARMEN logs (`FLASER`, `ROBOTLASER1`, `ODOM` lines; plain or gzipped) →
//! scans with their poses and stamps.
//!
//! Formats, one message per line, whitespace-separated:
//! ```text
//! FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_time host logger_time
//! ROBOTLASER1 laser_type start_angle fov angular_res max_range accuracy remission_mode
//!     n r1..rn m rem1..remm laser_x laser_y laser_theta robot_x robot_y robot_theta
//!     tv rv forward_safety side_safety turn_axis timestamp host logger_timestamp
//! ODOM x y theta tv rv accel timestamp host logger_timestamp
//! ```
//! FLASER beams cover the front 180° from −90° (right) counter-clockwise: with
//! an odd count both ends are included (step 180°/(n−1)), with an even count the
//! step is 180°/n. In the "corrected" logs the FLASER pose is the SLAM-corrected
//! laser pose; ODOM keeps raw odometry. Readings at the maximum range are
//! no-returns (see [`CarmenOptions::max_range_m`]). Other messages (`PARAM`,
//! `NEFF`, `RLASER`, ...) are skipped and counted; `PARAM`s are kept.
//!
//! # Units
//! Metres, radians, seconds (the log's `ipc_time` / `timestamp`).

use super::Scan;
use super::bag::{BagError, RawLayout, TopicAcc, TopicInfo};
use crate::geom::{Pose, pose};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// Longest line accepted, bytes (a 361-beam ROBOTLASER1 line is ~5 kB).
const MAX_LINE_BYTES: u64 = 1 << 20;

/// How to read a CARMEN log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CarmenOptions {
    /// Readings at or above this are no-returns, metres. `None`: ROBOTLASER1
    /// uses its own `max_range`; FLASER uses `PARAM robot_front_laser_max` if
    /// the log has it, else the largest reading in the log (the value a SICK
    /// LMS reports for "no echo", e.g. 81.83 m).
    pub max_range_m: Option<f64>,
}

/// One laser message of a log.
#[derive(Clone, Debug)]
pub struct CarmenScan {
    /// `ipc_time` (FLASER) or `timestamp` (ROBOTLASER1), seconds.
    pub stamp: f64,
    /// `FLASER` or `ROBOTLASER1`.
    pub kind: &'static str,
    /// The scan, laser frame; `stamp` set.
    pub scan: Scan,
    /// Laser pose in the log's world frame (the corrected pose in `*-corrected` logs).
    pub world_from_laser: Pose,
    /// Robot pose (FLASER: its odom fields; ROBOTLASER1: robot_x/y/theta).
    pub world_from_robot: Pose,
    /// 1-based line number.
    pub line: usize,
}

/// One `ODOM` message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdomRecord {
    /// `timestamp`, seconds.
    pub stamp: f64,
    /// Odometry pose.
    pub pose: Pose,
    /// Translational velocity, m/s.
    pub tv: f64,
    /// Rotational velocity, rad/s.
    pub rv: f64,
}

/// A parsed CARMEN log.
#[derive(Clone, Debug)]
pub struct CarmenLog {
    /// The log.
    pub path: PathBuf,
    /// Laser messages in file order.
    pub scans: Vec<CarmenScan>,
    /// ODOM messages in file order.
    pub odometry: Vec<OdomRecord>,
    /// `PARAM name value` pairs.
    pub params: Vec<(String, String)>,
    /// Skipped messages by type (unknown or unused: NEFF, RLASER, ...).
    pub skipped: BTreeMap<String, usize>,
    /// The FLASER no-return threshold used, metres (`None` without FLASER).
    pub flaser_max_range_m: Option<f64>,
}

/// Reads a CARMEN log, plain or gzipped (by its first bytes). Malformed laser
/// or odometry lines are errors naming `file:line`.
pub fn read_carmen(path: &Path, opts: &CarmenOptions) -> Result<CarmenLog, BagError> {
    let file = std::fs::File::open(path).map_err(|e| BagError::io(path, e))?;
    let mut buf = BufReader::new(file);
    let gz = buf
        .fill_buf()
        .map_err(|e| BagError::io(path, e))?
        .starts_with(&[0x1f, 0x8b]);
    let reader: Box<dyn BufRead> = if gz {
        Box::new(BufReader::new(flate2::bufread::MultiGzDecoder::new(buf)))
    } else {
        Box::new(buf)
    };
    parse_carmen(reader, path, opts)
}

/// A laser line before the no-return threshold is known.
struct Pending {
    scan: CarmenScan,
    raw: Vec<f64>,
    max_range: Option<f64>,
}

fn parse_carmen(
    mut reader: Box<dyn BufRead>,
    path: &Path,
    opts: &CarmenOptions,
) -> Result<CarmenLog, BagError> {
    let mut log = CarmenLog {
        path: path.to_path_buf(),
        scans: Vec::new(),
        odometry: Vec::new(),
        params: Vec::new(),
        skipped: BTreeMap::new(),
        flaser_max_range_m: None,
    };
    let mut pending: Vec<Pending> = Vec::new();
    let mut bytes = Vec::new();
    let mut line = 0usize;
    loop {
        bytes.clear();
        line += 1;
        let n = (&mut reader)
            .take(MAX_LINE_BYTES + 1)
            .read_until(b'\n', &mut bytes)
            .map_err(|e| BagError::io(path, e))?;
        if n == 0 {
            break;
        }
        let err = |reason: String| BagError::Carmen {
            path: path.to_path_buf(),
            line,
            reason,
        };
        if n as u64 > MAX_LINE_BYTES {
            return Err(err(format!("line longer than {MAX_LINE_BYTES} bytes")));
        }
        let text = std::str::from_utf8(&bytes).map_err(|_| err("not UTF-8 text".into()))?;
        let t: Vec<&str> = text.split_whitespace().collect();
        match t.first().copied() {
            None => {}
            Some(w) if w.starts_with('#') => {}
            Some("FLASER") => pending.push(flaser(&t, line).map_err(err)?),
            Some("ROBOTLASER1") => pending.push(robotlaser1(&t, line).map_err(err)?),
            Some("ODOM") => log.odometry.push(odom(&t).map_err(err)?),
            Some("PARAM") if t.len() >= 3 => log.params.push((t[1].into(), t[2].into())),
            Some(other) => *log.skipped.entry(other.to_owned()).or_default() += 1,
        }
    }
    let param_max = log
        .params
        .iter()
        .find(|(k, _)| k == "robot_front_laser_max")
        .and_then(|(_, v)| v.parse::<f64>().ok())
        .filter(|v| v.is_finite() && *v > 0.0);
    let log_max = pending
        .iter()
        .filter(|p| p.max_range.is_none())
        .flat_map(|p| p.raw.iter().copied())
        .filter(|r| r.is_finite())
        .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.max(r))));
    let flaser_max = opts.max_range_m.or(param_max).or(log_max);
    log.flaser_max_range_m = flaser_max;
    for p in pending {
        let max = opts.max_range_m.or(p.max_range).or(flaser_max);
        let mut s = p.scan;
        for (dst, &r) in s.scan.ranges.iter_mut().zip(&p.raw) {
            // 1 mm slack: logs print the no-return value rounded.
            *dst = match max {
                Some(m) if r >= m - 1e-3 => f64::NAN,
                _ if r.is_finite() && r > 0.0 => r,
                _ => f64::NAN,
            };
        }
        log.scans.push(s);
    }
    Ok(log)
}

fn num(t: &[&str], i: usize, name: &str) -> Result<f64, String> {
    let s = t
        .get(i)
        .ok_or_else(|| format!("{}: missing field `{name}`", t[0]))?;
    s.parse::<f64>()
        .map_err(|_| format!("{}: field `{name}` is not a number: `{s}`", t[0]))
}

fn count(t: &[&str], i: usize, name: &str) -> Result<usize, String> {
    let s = t
        .get(i)
        .ok_or_else(|| format!("{}: missing field `{name}`", t[0]))?;
    s.parse::<usize>()
        .map_err(|_| format!("{}: `{name}` is not a count: `{s}`", t[0]))
}

fn fields_needed(t: &[&str], need: usize, what: &str) -> Result<(), String> {
    if t.len() == need {
        Ok(())
    } else {
        Err(format!(
            "{} {what} needs {need} fields, the line has {}",
            t[0],
            t.len()
        ))
    }
}

fn readings(t: &[&str], from: usize, n: usize) -> Result<Vec<f64>, String> {
    // Checked before iterating so a corrupt count costs nothing.
    if from.saturating_add(n) > t.len() {
        return Err(format!(
            "{} declares {n} values at field {from} but the line has only {} fields",
            t[0],
            t.len()
        ));
    }
    (from..from + n)
        .map(|i| num(t, i, &format!("reading {}", i - from)))
        .collect()
}

fn make_scan(angles: Vec<f64>, intensities: Vec<f64>, stamp: f64) -> Result<Scan, String> {
    let n = angles.len();
    let mut scan = Scan::new(angles, vec![f64::NAN; n], intensities).map_err(|e| e.to_string())?;
    scan.stamp = Some(stamp);
    Ok(scan)
}

fn flaser(t: &[&str], line: usize) -> Result<Pending, String> {
    let n = count(t, 1, "num_readings")?;
    fields_needed(t, 2 + n + 9, &format!("with {n} readings"))?;
    let raw = readings(t, 2, n)?;
    let p = |k: usize, name: &str| num(t, 2 + n + k, name);
    let laser = pose(p(0, "x")?, p(1, "y")?, p(2, "theta")?);
    let robot = pose(p(3, "odom_x")?, p(4, "odom_y")?, p(5, "odom_theta")?);
    let stamp = p(6, "ipc_time")?;
    let step = if n % 2 == 1 {
        180.0 / (n.max(2) - 1) as f64
    } else {
        180.0 / n.max(1) as f64
    };
    let angles = (0..n)
        .map(|i| (-90.0 + i as f64 * step).to_radians())
        .collect();
    let scan = make_scan(angles, vec![f64::NAN; n], stamp)?;
    Ok(Pending {
        scan: CarmenScan {
            stamp,
            kind: "FLASER",
            scan,
            world_from_laser: laser,
            world_from_robot: robot,
            line,
        },
        raw,
        max_range: None,
    })
}

fn robotlaser1(t: &[&str], line: usize) -> Result<Pending, String> {
    let start = num(t, 2, "start_angle")?;
    let res = num(t, 4, "angular_res")?;
    let max_range = num(t, 5, "max_range")?;
    if !(start.is_finite() && res.is_finite()) {
        return Err("ROBOTLASER1: start_angle / angular_res is not finite".into());
    }
    let n = count(t, 8, "num_readings")?;
    let raw = readings(t, 9, n)?;
    let m = count(t, 9 + n, "num_remissions")?;
    fields_needed(
        t,
        9 + n + 1 + m + 14,
        &format!("with {n} readings and {m} remissions"),
    )?;
    let rem = readings(t, 10 + n, m)?;
    let intensities = match m {
        0 => vec![f64::NAN; n],
        _ if m == n => rem,
        _ => return Err(format!("ROBOTLASER1: {n} readings but {m} remissions")),
    };
    let p = |k: usize, name: &str| num(t, 10 + n + m + k, name);
    let laser = pose(p(0, "laser_x")?, p(1, "laser_y")?, p(2, "laser_theta")?);
    let robot = pose(p(3, "robot_x")?, p(4, "robot_y")?, p(5, "robot_theta")?);
    let stamp = p(11, "timestamp")?;
    let angles = (0..n).map(|i| start + i as f64 * res).collect();
    let scan = make_scan(angles, intensities, stamp)?;
    Ok(Pending {
        scan: CarmenScan {
            stamp,
            kind: "ROBOTLASER1",
            scan,
            world_from_laser: laser,
            world_from_robot: robot,
            line,
        },
        raw,
        max_range: (max_range.is_finite() && max_range > 0.0).then_some(max_range),
    })
}

fn odom(t: &[&str]) -> Result<OdomRecord, String> {
    if t.len() < 10 {
        return Err(format!("ODOM needs 10 fields, the line has {}", t.len()));
    }
    Ok(OdomRecord {
        pose: pose(num(t, 1, "x")?, num(t, 2, "y")?, num(t, 3, "theta")?),
        tv: num(t, 4, "tv")?,
        rv: num(t, 5, "rv")?,
        stamp: num(t, 7, "timestamp")?,
    })
}

impl CarmenLog {
    /// `(stamp, scan)` of every laser message, sorted by stamp (stable).
    pub fn timed_scans(&self) -> Vec<(f64, Scan)> {
        let mut v: Vec<(f64, Scan)> = self
            .scans
            .iter()
            .map(|s| (s.stamp, s.scan.clone()))
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v
    }

    /// Per message type: laser types with their layout, then ODOM and the skipped types.
    pub fn topic_infos(&self) -> Vec<TopicInfo> {
        let mut accs: BTreeMap<&str, TopicAcc> = BTreeMap::new();
        for s in &self.scans {
            let a = &s.scan.angles;
            let inc = if a.len() >= 2 { a[1] - a[0] } else { 0.0 };
            let max = self.flaser_max_range_m.unwrap_or(f64::NAN);
            let raw = RawLayout {
                beams: a.len(),
                angle_min: a.first().copied().unwrap_or(0.0),
                angle_max: a.last().copied().unwrap_or(0.0),
                increment: inc,
                range_min: 0.0,
                range_max: max,
                frame_id: "laser",
            };
            accs.entry(s.kind)
                .or_insert_with(|| TopicAcc::new(s.kind, true))
                .add_scan(raw, s.stamp, s.scan.clone());
        }
        let mut out: Vec<TopicInfo> = accs.iter().map(|(k, a)| a.info(k)).collect();
        if !self.odometry.is_empty() {
            let mut a = TopicAcc::new("ODOM", false);
            for o in &self.odometry {
                a.count_other(o.stamp);
            }
            out.push(a.info("ODOM"));
        }
        for (k, &n) in &self.skipped {
            let mut a = TopicAcc::new("skipped", false);
            for _ in 0..n {
                a.count_other(f64::NAN);
            }
            out.push(a.info(k));
        }
        out
    }

    /// Remarks for a summary: the no-return threshold and skipped messages.
    pub fn notes(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(m) = self.flaser_max_range_m {
            v.push(format!("FLASER readings >= {m} m are no-returns"));
        }
        let skipped: usize = self.skipped.values().sum();
        if skipped > 0 {
            v.push(format!("{skipped} message(s) of other types skipped"));
        }
        v
    }
}

#[cfg(test)]
#[path = "carmen_tests.rs"]
mod tests;
