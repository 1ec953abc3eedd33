//! `nav_msgs/msg/Odometry`: a bounds-checked CDR codec, and the 2D sample
//! plansight keeps of each message.
//!
//! Layout (XCDR1, doubles aligned to 8 from the payload start):
//!
//! ```text
//! header.stamp  i32 sec, u32 nanosec
//! header.frame_id        string (u32 length including the NUL, bytes)
//! child_frame_id         string
//! pose.pose.position     f64 x, y, z
//! pose.pose.orientation  f64 x, y, z, w
//! pose.covariance        36 × f64 (fixed array: no length)
//! twist.twist.linear     f64 x, y, z
//! twist.twist.angular    f64 x, y, z
//! twist.covariance       36 × f64
//! ```
//!
//! Everything after the two strings has a fixed size, so a hostile message
//! can cost at most its own length.

use super::cdr::{CdrError, Reader, Writer};
use crate::geom::{Pose, pose, wrap_angle};

/// The ROS 2 type name of wheel (or any) odometry.
pub const ODOMETRY_TYPE: &str = "nav_msgs/msg/Odometry";

/// A decoded `nav_msgs/msg/Odometry`, fields as in the message (metres,
/// radians, seconds; row-major 6×6 covariances over x, y, z, roll, pitch, yaw).
#[derive(Clone, Debug, PartialEq)]
pub struct OdometryMsg {
    /// `header.stamp.sec`.
    pub sec: i32,
    /// `header.stamp.nanosec`.
    pub nanosec: u32,
    /// `header.frame_id`: the frame the pose is in (usually `odom`).
    pub frame_id: String,
    /// `child_frame_id`: the frame the twist is in (usually `base_link`).
    pub child_frame_id: String,
    /// `pose.pose.position` x, y, z, metres.
    pub position: [f64; 3],
    /// `pose.pose.orientation` x, y, z, w.
    pub orientation: [f64; 4],
    /// `pose.covariance`.
    pub pose_covariance: [f64; 36],
    /// `twist.twist.linear` x, y, z, m/s (child frame).
    pub linear: [f64; 3],
    /// `twist.twist.angular` x, y, z, rad/s (child frame).
    pub angular: [f64; 3],
    /// `twist.covariance`.
    pub twist_covariance: [f64; 36],
}

impl OdometryMsg {
    /// `header.stamp` in seconds.
    pub fn stamp(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }

    /// The yaw of the orientation, radians. Computed so that the quaternion
    /// need not be unit length (`atan2` of the scaled terms); `None` when the
    /// quaternion is (near) zero or not finite.
    pub fn yaw(&self) -> Option<f64> {
        let [x, y, z, w] = self.orientation;
        let n2 = x * x + y * y + z * z + w * w;
        if !n2.is_finite() || n2 < 1e-12 {
            return None;
        }
        Some((2.0 * (w * z + x * y)).atan2(w * w + x * x - y * y - z * z))
    }

    /// A planar odometry message: pose `(x, y, yaw)` in `frame_id`, velocity
    /// `(vx, vy, wz)` in `child_frame_id`, covariances given as the 3×3 over
    /// (x, y, yaw) and placed in the 6×6 (z, roll, pitch get a large variance,
    /// as planar drivers such as diff_drive_controller do).
    #[allow(clippy::too_many_arguments)]
    pub fn planar(
        stamp: f64,
        frame_id: &str,
        child_frame_id: &str,
        odom_from_base: &Pose,
        velocity: [f64; 3],
        pose_cov: [[f64; 3]; 3],
        twist_cov: [[f64; 3]; 3],
    ) -> OdometryMsg {
        let (sec, nanosec) = split_stamp(stamp);
        let th = odom_from_base.rotation.angle();
        OdometryMsg {
            sec,
            nanosec,
            frame_id: frame_id.to_owned(),
            child_frame_id: child_frame_id.to_owned(),
            position: [
                odom_from_base.translation.x,
                odom_from_base.translation.y,
                0.0,
            ],
            orientation: [0.0, 0.0, (th / 2.0).sin(), (th / 2.0).cos()],
            pose_covariance: embed_planar(pose_cov),
            linear: [velocity[0], velocity[1], 0.0],
            angular: [0.0, 0.0, velocity[2]],
            twist_covariance: embed_planar(twist_cov),
        }
    }
}

/// The (x, y, yaw) indices of a 6×6 ROS covariance.
const PLANAR: [usize; 3] = [0, 1, 5];

/// A 3×3 (x, y, yaw) covariance as the 6×6 of a message; the unused axes get
/// a variance of 1e6, "unknown" by convention.
fn embed_planar(c: [[f64; 3]; 3]) -> [f64; 36] {
    let mut m = [0.0; 36];
    for i in [2, 3, 4] {
        m[i * 6 + i] = 1e6;
    }
    for (r, &i) in PLANAR.iter().enumerate() {
        for (s, &j) in PLANAR.iter().enumerate() {
            m[i * 6 + j] = c[r][s];
        }
    }
    m
}

/// The (x, y, yaw) block of a 6×6 ROS covariance.
fn planar_block(m: &[f64; 36]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for (r, &i) in PLANAR.iter().enumerate() {
        for (s, &j) in PLANAR.iter().enumerate() {
            c[r][s] = m[i * 6 + j];
        }
    }
    c
}

/// Seconds → (sec, nanosec) as `builtin_interfaces/Time` holds them, to the
/// precision the f64 has: the nearest nanosecond for small stamps, the
/// nearest microsecond for epoch stamps (an f64 near 1.7e9 s is only good to
/// about 0.4 µs, so `1_700_000_000.1` gives 100,000,000 ns, not the
/// 99,999,905 of its last bits). nanosec is in `0..1e9`.
pub fn split_stamp(t: f64) -> (i32, u32) {
    let sec = t.floor();
    // The smallest power-of-ten step (ns) at least twice the f64 spacing at t.
    let spacing_ns = 2.0 * t.abs() * f64::EPSILON * 1e9;
    let mut step = 1.0;
    while step < spacing_ns && step < 1e9 {
        step *= 10.0;
    }
    let ns = (((t - sec) * 1e9) / step).round() * step;
    if ns >= 1e9 {
        (sec as i32 + 1, 0)
    } else {
        (sec as i32, ns as u32)
    }
}

/// Decodes a CDR-serialized Odometry (with its 4-byte encapsulation header).
/// Trailing bytes are ignored (CDR pads).
pub fn decode_odometry(data: &[u8]) -> Result<OdometryMsg, CdrError> {
    let mut r = Reader::open(data)?;
    let sec = r.u32("header.stamp.sec")? as i32;
    let nanosec = r.u32("header.stamp.nanosec")?;
    let frame_id = r.string("header.frame_id")?;
    let child_frame_id = r.string("child_frame_id")?;
    let mut position = [0.0; 3];
    for v in &mut position {
        *v = r.f64("pose.pose.position")?;
    }
    let mut orientation = [0.0; 4];
    for v in &mut orientation {
        *v = r.f64("pose.pose.orientation")?;
    }
    let mut pose_covariance = [0.0; 36];
    for v in &mut pose_covariance {
        *v = r.f64("pose.covariance")?;
    }
    let mut linear = [0.0; 3];
    for v in &mut linear {
        *v = r.f64("twist.twist.linear")?;
    }
    let mut angular = [0.0; 3];
    for v in &mut angular {
        *v = r.f64("twist.twist.angular")?;
    }
    let mut twist_covariance = [0.0; 36];
    for v in &mut twist_covariance {
        *v = r.f64("twist.covariance")?;
    }
    Ok(OdometryMsg {
        sec,
        nanosec,
        frame_id,
        child_frame_id,
        position,
        orientation,
        pose_covariance,
        linear,
        angular,
        twist_covariance,
    })
}

/// Encodes an Odometry as CDR (little- or big-endian), header included: the
/// inverse of [`decode_odometry`].
pub fn encode_odometry(msg: &OdometryMsg, little_endian: bool) -> Vec<u8> {
    let mut w = Writer::new(little_endian);
    w.u32(msg.sec as u32);
    w.u32(msg.nanosec);
    w.string(&msg.frame_id);
    w.string(&msg.child_frame_id);
    let doubles = msg
        .position
        .iter()
        .chain(&msg.orientation)
        .chain(&msg.pose_covariance)
        .chain(&msg.linear)
        .chain(&msg.angular)
        .chain(&msg.twist_covariance);
    for &v in doubles {
        w.f64(v);
    }
    w.finish()
}

/// One odometry reading in the plane, as the tracker uses it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdomSample {
    /// Stamp, seconds (`header.stamp`; the log time when the stamp is zero).
    pub stamp: f64,
    /// `odom_from_base`: x, y and yaw of the message's pose (z, roll and
    /// pitch dropped), in the odometry frame.
    pub pose: Pose,
    /// Velocity `(vx, vy, wz)` in the child (robot) frame, m/s and rad/s.
    pub velocity: [f64; 3],
    /// The (x, y, yaw) block of `pose.covariance`.
    pub pose_covariance: [[f64; 3]; 3],
}

impl OdomSample {
    /// The planar sample of a message; `Err` names what makes it unusable
    /// (a non-finite position, a zero or non-finite quaternion).
    pub fn from_msg(msg: &OdometryMsg, log_time_s: f64) -> Result<OdomSample, String> {
        let [x, y, _] = msg.position;
        if !(x.is_finite() && y.is_finite()) {
            return Err(format!("position ({x}, {y}) is not finite"));
        }
        let yaw = msg.yaw().ok_or_else(|| {
            format!(
                "orientation {:?} is not a rotation (zero or not finite)",
                msg.orientation
            )
        })?;
        let stamp = if msg.sec == 0 && msg.nanosec == 0 {
            log_time_s
        } else {
            msg.stamp()
        };
        Ok(OdomSample {
            stamp,
            pose: pose(x, y, wrap_angle(yaw)),
            velocity: [msg.linear[0], msg.linear[1], msg.angular[2]],
            pose_covariance: planar_block(&msg.pose_covariance),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(frame: &str, child: &str) -> OdometryMsg {
        let mut m = OdometryMsg::planar(
            12.25,
            frame,
            child,
            &pose(1.5, -2.0, 0.7),
            [0.5, 0.0, 0.1],
            [[1e-4, 0.0, 0.0], [0.0, 2e-4, 0.0], [0.0, 0.0, 3e-5]],
            [[1e-3, 0.0, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 1e-3]],
        );
        m.position[2] = 0.125;
        m
    }

    #[test]
    fn round_trips_both_endiannesses_and_all_paddings() {
        // String lengths 0..8 move the first double through every alignment.
        for (f, c) in [("", ""), ("o", "b"), ("od", "bas"), ("odom", "base_link")] {
            for little in [true, false] {
                let m = sample(f, c);
                let bytes = encode_odometry(&m, little);
                assert_eq!(decode_odometry(&bytes).unwrap(), m, "{f} {c} {little}");
            }
        }
    }

    #[test]
    fn known_layout_little_endian() {
        // Stamp 0..8; "odom" (len 5) at 8..17; "base_link" (len 10) at
        // 20..34; the first double is padded to 40, the last ends at 40 + 85·8.
        let b = encode_odometry(&sample("odom", "base_link"), true);
        assert_eq!(b.len(), 4 + 40 + 85 * 8);
        assert_eq!(&b[4 + 40..4 + 48], &1.5f64.to_le_bytes());
    }

    #[test]
    fn yaw_sample_and_planar_covariance() {
        let m = sample("odom", "base_link");
        let s = OdomSample::from_msg(&m, 0.0).unwrap();
        assert!((s.pose.rotation.angle() - 0.7).abs() < 1e-12);
        assert_eq!(s.stamp, 12.25);
        assert_eq!(s.pose_covariance[1][1], 2e-4);
        assert_eq!(s.velocity, [0.5, 0.0, 0.1]);
        // A non-unit quaternion gives the same yaw.
        let mut m2 = m.clone();
        m2.orientation.iter_mut().for_each(|q| *q *= 3.0);
        assert!((m2.yaw().unwrap() - 0.7).abs() < 1e-12);
        m2.orientation = [0.0; 4];
        assert!(
            OdomSample::from_msg(&m2, 0.0)
                .unwrap_err()
                .contains("orientation")
        );
        m2 = m.clone();
        m2.position[0] = f64::NAN;
        assert!(
            OdomSample::from_msg(&m2, 0.0)
                .unwrap_err()
                .contains("position")
        );
    }

    #[test]
    fn split_stamp_keeps_nanoseconds_in_range() {
        assert_eq!(split_stamp(12.25), (12, 250_000_000));
        assert_eq!(split_stamp(1_700_000_000.1), (1_700_000_000, 100_000_000));
        assert_eq!(split_stamp(-0.5), (-1, 500_000_000));
        assert_eq!(split_stamp(100.000_000_001), (100, 1));
        assert_eq!(split_stamp(1_700_000_000.999_999_9), (1_700_000_001, 0));
        // The seconds it gives back are the f64 it was given.
        let t = 1_700_000_000.0 + 37.0 / 10.0;
        let (s, n) = split_stamp(t);
        assert_eq!(f64::from(s) + f64::from(n) * 1e-9, t);
    }

    #[test]
    fn every_prefix_is_an_error_and_hostile_lengths_cost_nothing() {
        let b = encode_odometry(&sample("odom", "base_link"), false);
        for cut in 0..b.len() {
            assert!(decode_odometry(&b[..cut]).is_err(), "cut at {cut}");
        }
        let mut h = b.clone();
        h[12..16].copy_from_slice(&u32::MAX.to_be_bytes()); // frame_id length
        assert!(matches!(
            decode_odometry(&h),
            Err(CdrError::Truncated {
                field: "header.frame_id",
                ..
            })
        ));
    }
}
