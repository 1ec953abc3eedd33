//! ROS 2 message definitions (`ros2msg` schema text) of the messages the bag
//! writer stores: the main `.msg` then each dependency after a `MSG:` line,
//! as `ros2 bag record` writes them (comments and constants left out).

/// A line between the definitions of a schema.
const SEP: &str =
    "================================================================================\n";

/// `builtin_interfaces/Time` and `std_msgs/Header`, which both messages use.
fn header_deps() -> String {
    format!(
        "{SEP}MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
         {SEP}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    )
}

/// The schema text of `sensor_msgs/msg/LaserScan`.
pub fn laser_scan_definition() -> String {
    "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\n\
     float32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\n\
     float32[] ranges\nfloat32[] intensities\n"
        .to_owned()
        + &header_deps()
}

/// The schema text of `nav_msgs/msg/Odometry`.
pub fn odometry_definition() -> String {
    let xyz = "float64 x\nfloat64 y\nfloat64 z\n";
    format!(
        "std_msgs/Header header\nstring child_frame_id\n\
         geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n\
         {deps}\
         {SEP}MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n\
         {SEP}MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n\
         {SEP}MSG: geometry_msgs/Point\n{xyz}\
         {SEP}MSG: geometry_msgs/Quaternion\n{xyz}float64 w\n\
         {SEP}MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance\n\
         {SEP}MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n\
         {SEP}MSG: geometry_msgs/Vector3\n{xyz}",
        deps = header_deps()
    )
}
