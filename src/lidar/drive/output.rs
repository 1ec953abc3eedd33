//! A drive on disk: the rosbag2 (scans and odometry), `stations.csv` and the
//! truth as a TUM trajectory.

use super::super::bag::{BagError, BagWriter, BagWritten, LaserScanMsg, OdometryMsg, split_stamp};
use super::super::stations::StationTime;
use super::Drive;
use crate::geom::Pose;
use std::io::Write;
use std::path::Path;

/// Topic names and frames of a drive's bag. Defaults: `/scan` in `laser`,
/// `/odom` in `odom` with child `base_link`.
#[derive(Clone, Debug, PartialEq)]
pub struct DriveBagTopics {
    /// LaserScan topic.
    pub scan: String,
    /// LaserScan `header.frame_id`.
    pub laser_frame: String,
    /// Odometry topic.
    pub odom: String,
    /// Odometry `header.frame_id`.
    pub odom_frame: String,
    /// Odometry `child_frame_id`.
    pub base_frame: String,
}

impl Default for DriveBagTopics {
    fn default() -> Self {
        DriveBagTopics {
            scan: "/scan".into(),
            laser_frame: "laser".into(),
            odom: "/odom".into(),
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
        }
    }
}

/// Scans simulated per batch while writing: bounds memory (about 86 kB per
/// 3,600-beam scan) and keeps both cores busy.
const BATCH: usize = 64;

impl Drive {
    /// Writes the drive as a rosbag2 directory `dir` (which must not exist
    /// or be empty): every scan and odometry sample in stamp order. Scans are
    /// simulated in batches, never all held.
    pub fn write_bag(&self, dir: &Path, topics: &DriveBagTopics) -> Result<BagWritten, BagError> {
        let mut w = BagWriter::create(dir)?;
        let scan_topic = w.add_laser_scan_topic(&topics.scan)?;
        let odom_topic = w.add_odometry_topic(&topics.odom)?;
        let mut odom = self.odometry.iter().peekable();
        let batch_at = |start: usize| self.scans_in(start..(start + BATCH).min(self.len()));
        let mut next = Some(batch_at(0));
        let mut start = 0;
        while let Some(batch) = next.take() {
            start += batch.len();
            // Simulate the next batch while this one is encoded and compressed.
            let (following, written) = rayon::join(
                || (start < self.len()).then(|| batch_at(start)),
                || -> Result<(), BagError> {
                    for (t, scan) in batch {
                        while let Some(o) = odom.next_if(|o| o.stamp <= t) {
                            w.write_odometry(odom_topic, &self.odom_msg(o, topics))?;
                        }
                        let msg = self.scan_msg(t, &scan, topics);
                        w.write_laser_scan(scan_topic, &msg)?;
                    }
                    Ok(())
                },
            );
            written?;
            next = following;
        }
        for o in odom {
            w.write_odometry(odom_topic, &self.odom_msg(o, topics))?;
        }
        w.finish()
    }

    fn scan_msg(&self, t: f64, scan: &crate::lidar::Scan, topics: &DriveBagTopics) -> LaserScanMsg {
        let lidar = &self.lidar;
        let (sec, nanosec) = split_stamp(t);
        LaserScanMsg {
            sec,
            nanosec,
            frame_id: topics.laser_frame.clone(),
            angle_min: lidar.beam_angle(0) as f32,
            angle_max: lidar.beam_angle(lidar.beam_count().saturating_sub(1)) as f32,
            angle_increment: lidar.resolution_rad() as f32,
            // All beams of a simulated scan are taken at one instant.
            time_increment: 0.0,
            scan_time: (1.0 / self.rate_hz()) as f32,
            range_min: lidar.min_range_m as f32,
            range_max: lidar.max_range_m as f32,
            // REP 117: +inf is "no return within range".
            ranges: scan
                .ranges
                .iter()
                .map(|&r| {
                    if r.is_finite() {
                        r as f32
                    } else {
                        f32::INFINITY
                    }
                })
                .collect(),
            intensities: scan
                .intensities
                .iter()
                .map(|&v| if v.is_finite() { v as f32 } else { 0.0 })
                .collect(),
        }
    }

    fn odom_msg(&self, o: &super::OdomSample, topics: &DriveBagTopics) -> OdometryMsg {
        // A small floor on the twist variance: drivers never report zero.
        let tw = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]];
        OdometryMsg::planar(
            o.stamp,
            &topics.odom_frame,
            &topics.base_frame,
            &o.pose,
            o.velocity,
            o.pose_covariance,
            tw,
        )
    }

    /// The `(stamp, true pose)` of every scan as a TUM trajectory (see [`write_tum`]).
    pub fn write_truth_tum(&self, path: &Path) -> std::io::Result<()> {
        write_tum(path, &self.truth)
    }
}

/// A TUM trajectory: one line `time x y z qx qy qz qw` per pose (z = 0, a
/// rotation about z), what `evo_ape tum` reads.
pub fn write_tum(path: &Path, poses: &[(f64, Pose)]) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(f, "# time x y z qx qy qz qw")?;
    for (t, p) in poses {
        let th = p.rotation.angle();
        writeln!(
            f,
            "{t:.6} {:.6} {:.6} 0 0 0 {:.9} {:.9}",
            p.translation.x,
            p.translation.y,
            (th / 2.0).sin(),
            (th / 2.0).cos()
        )?;
    }
    f.flush()
}

/// A `stations.csv` (`task_id,time`, header row first) as `run --bag
/// --stations` reads it.
pub fn write_stations_csv(path: &Path, rows: &[StationTime]) -> std::io::Result<()> {
    let mut s = String::from("task_id,time\n");
    for r in rows {
        s.push_str(&format!("{},{:.6}\n", r.task_id, r.time));
    }
    std::fs::write(path, s)
}
