//! The ROS 2 messages the node speaks, as serde structs laid out field for
//! field as their `.msg` files: RustDDS serializes them to the same CDR as a
//! ROS 2 node's middleware would.
//!
//! Empty ROS messages (`std_srvs/srv/Trigger`'s request) carry one `uint8`
//! on the wire, as every rosidl type support adds it.

use crate::geom::Pose;
use crate::lidar::bag::{LaserScanMsg, OdometryMsg};
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, `0..1e9`.
    pub nanosec: u32,
}

impl Time {
    /// The time `t` seconds after the epoch, to the nanosecond.
    pub fn from_secs(t: f64) -> Time {
        let (sec, nanosec) = crate::lidar::bag::split_stamp(t);
        Time { sec, nanosec }
    }

    /// Seconds.
    pub fn secs(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was taken.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `sensor_msgs/msg/LaserScan`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    /// Stamp of the first beam, laser frame.
    pub header: Header,
    /// Angle of the first beam, radians.
    pub angle_min: f32,
    /// Angle of the last beam, radians.
    pub angle_max: f32,
    /// Angle between beams, radians.
    pub angle_increment: f32,
    /// Time between beams, s.
    pub time_increment: f32,
    /// Time between scans, s.
    pub scan_time: f32,
    /// Shortest valid range, m.
    pub range_min: f32,
    /// Longest valid range, m.
    pub range_max: f32,
    /// Ranges, m.
    pub ranges: Vec<f32>,
    /// Intensities (device units), often empty.
    pub intensities: Vec<f32>,
}

impl LaserScan {
    /// The crate's decoded form of the same message (what bags give).
    pub fn to_bag_msg(&self) -> LaserScanMsg {
        LaserScanMsg {
            sec: self.header.stamp.sec,
            nanosec: self.header.stamp.nanosec,
            frame_id: self.header.frame_id.clone(),
            angle_min: self.angle_min,
            angle_max: self.angle_max,
            angle_increment: self.angle_increment,
            time_increment: self.time_increment,
            scan_time: self.scan_time,
            range_min: self.range_min,
            range_max: self.range_max,
            ranges: self.ranges.clone(),
            intensities: self.intensities.clone(),
        }
    }
}

/// A 6×6 row-major covariance (x, y, z, roll, pitch, yaw), `float64[36]`.
///
/// serde derives arrays up to 32 only; a fixed array is a tuple in CDR (no
/// length prefix), so it (de)serializes as one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Covariance([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut a: A,
            ) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, v) in c.iter_mut().enumerate() {
                    *v = a
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// `geometry_msgs/msg/Point` (also `Vector3`: the same three float64).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::yaw(0.0)
    }
}

impl Quaternion {
    /// A rotation of `theta` radians about z.
    pub fn yaw(theta: f64) -> Quaternion {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: (theta / 2.0).sin(),
            w: (theta / 2.0).cos(),
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseMsg {
    /// Position, m.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: PoseMsg,
    /// Its covariance.
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Its covariance.
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the odometry frame (`odom`).
    pub header: Header,
    /// The robot frame (`base_link`).
    pub child_frame_id: String,
    /// `odom → base_link`.
    pub pose: PoseWithCovariance,
    /// Velocity in the child frame.
    pub twist: TwistWithCovariance,
}

impl Odometry {
    /// The crate's decoded form of the same message (what bags give).
    pub fn to_bag_msg(&self) -> OdometryMsg {
        let p = &self.pose.pose;
        let t = &self.twist.twist;
        OdometryMsg {
            sec: self.header.stamp.sec,
            nanosec: self.header.stamp.nanosec,
            frame_id: self.header.frame_id.clone(),
            child_frame_id: self.child_frame_id.clone(),
            position: [p.position.x, p.position.y, p.position.z],
            orientation: [
                p.orientation.x,
                p.orientation.y,
                p.orientation.z,
                p.orientation.w,
            ],
            pose_covariance: self.pose.covariance.0,
            linear: [t.linear.x, t.linear.y, t.linear.z],
            angular: [t.angular.x, t.angular.y, t.angular.z],
            twist_covariance: self.twist.covariance.0,
        }
    }
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovarianceStamped {
    /// Stamp and frame (`map`).
    pub header: Header,
    /// The pose and its covariance.
    pub pose: PoseWithCovariance,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// m.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: `header.frame_id → child_frame_id`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Parent from child.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// OK 0, WARN 1, ERROR 2, STALE 3.
    pub level: u8,
    /// What is diagnosed.
    pub name: String,
    /// The state in words.
    pub message: String,
    /// The device.
    pub hardware_id: String,
    /// Figures.
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp.
    pub header: Header,
    /// One status per component.
    pub status: Vec<DiagnosticStatus>,
}

/// `std_msgs/msg/String`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// `std_srvs/srv/Trigger` request: empty, one placeholder byte on the wire.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    /// rosidl's placeholder member of an empty message.
    pub structure_needs_at_least_one_member: u8,
}

/// `std_srvs/srv/Trigger` response.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether it worked (for `~/verify`: the placement PASSed).
    pub success: bool,
    /// What happened (for `~/verify`: the station record as JSON).
    pub message: String,
}

macro_rules! messages {
    ($($t:ty),*) => { $(impl ros2_client::Message for $t {})* };
}
messages!(
    LaserScan,
    Odometry,
    PoseWithCovarianceStamped,
    TfMessage,
    DiagnosticArray,
    StringMsg,
    TriggerRequest,
    TriggerResponse
);

/// The (x, y, yaw) indices of a 6×6 ROS covariance.
const PLANAR: [usize; 3] = [0, 1, 5];

/// A planar pose and its (x, y, θ) covariance as a ROS `PoseWithCovariance`:
/// z, roll and pitch get the variance 1e6, "unknown" by the convention planar
/// drivers use.
pub fn pose_with_covariance(p: &Pose, cov: &[[f64; 3]; 3]) -> PoseWithCovariance {
    let mut m = [0.0; 36];
    for i in [2, 3, 4] {
        m[i * 6 + i] = 1e6;
    }
    for (r, &i) in PLANAR.iter().enumerate() {
        for (s, &j) in PLANAR.iter().enumerate() {
            m[i * 6 + j] = cov[r][s];
        }
    }
    PoseWithCovariance {
        pose: PoseMsg {
            position: Vector3 {
                x: p.translation.x,
                y: p.translation.y,
                z: 0.0,
            },
            orientation: Quaternion::yaw(p.rotation.angle()),
        },
        covariance: Covariance(m),
    }
}

/// A planar pose as a ROS transform.
pub fn transform(p: &Pose) -> Transform {
    Transform {
        translation: Vector3 {
            x: p.translation.x,
            y: p.translation.y,
            z: 0.0,
        },
        rotation: Quaternion::yaw(p.rotation.angle()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::pose;

    #[test]
    fn the_planar_covariance_lands_at_x_y_yaw_of_the_6x6() {
        let c = [[1.0, 2.0, 3.0], [2.0, 4.0, 5.0], [3.0, 5.0, 6.0]];
        let m = pose_with_covariance(&pose(1.0, 2.0, 0.5), &c);
        let k = m.covariance.0;
        assert_eq!((k[0], k[1], k[5]), (1.0, 2.0, 3.0));
        assert_eq!((k[6], k[7], k[11]), (2.0, 4.0, 5.0));
        assert_eq!((k[30], k[31], k[35]), (3.0, 5.0, 6.0));
        assert_eq!((k[14], k[21], k[28]), (1e6, 1e6, 1e6));
        let q = m.pose.orientation;
        assert!((2.0 * q.z.atan2(q.w) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_stamp_splits_to_the_nanosecond() {
        let t = Time::from_secs(12.25);
        assert_eq!((t.sec, t.nanosec), (12, 250_000_000));
        assert_eq!(t.secs(), 12.25);
    }
}
