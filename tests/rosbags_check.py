"""Independent rosbag2 reader/writer for tests/bag_odometry.rs (Python `rosbags`).

    python3 tests/rosbags_check.py read BAG_DIR    -> JSON of every message on stdout
    python3 tests/rosbags_check.py write BAG_DIR   -> writes a bag of known messages
    python3 tests/rosbags_check.py msgdef BAG_DIR  -> checks the schema texts parse

The known messages (write) follow the formulas in tests/bag_odometry.rs.
"""

import json
import math
import sys
from pathlib import Path

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg

TS = get_typestore(Stores.ROS2_JAZZY)


def read(bag):
    out = []
    with Reader(bag) as r:
        conns = {c.id: c for c in r.connections}
        for c, t, raw in r.messages():
            msg = TS.deserialize_cdr(raw, c.msgtype)
            row = {"topic": c.topic, "type": c.msgtype, "log_time": t}
            if hasattr(msg, "header"):
                h = msg.header
                row.update(sec=h.stamp.sec, nanosec=h.stamp.nanosec, frame_id=h.frame_id)
            if c.msgtype == "sensor_msgs/msg/LaserScan":
                row.update(angle_min=float(msg.angle_min), angle_increment=float(msg.angle_increment),
                           range_min=float(msg.range_min), range_max=float(msg.range_max),
                           ranges=[None if not math.isfinite(v) else float(v) for v in msg.ranges],
                           intensities=[float(v) for v in msg.intensities])
            elif c.msgtype == "nav_msgs/msg/Odometry":
                p, o = msg.pose.pose.position, msg.pose.pose.orientation
                row.update(child_frame_id=msg.child_frame_id, position=[p.x, p.y, p.z],
                           orientation=[o.x, o.y, o.z, o.w],
                           pose_covariance=[float(v) for v in msg.pose.covariance],
                           linear=[msg.twist.twist.linear.x, msg.twist.twist.linear.y],
                           angular_z=msg.twist.twist.angular.z)
            out.append(row)
        meta = {"message_count": r.message_count, "topics": sorted(c.topic for c in conns.values())}
    json.dump({"meta": meta, "messages": out}, sys.stdout)


def write(bag):
    Scan = TS.types["sensor_msgs/msg/LaserScan"]
    Odom = TS.types["nav_msgs/msg/Odometry"]
    Header = TS.types["std_msgs/msg/Header"]
    Time = TS.types["builtin_interfaces/msg/Time"]
    P = TS.types["geometry_msgs/msg/Point"]
    Q = TS.types["geometry_msgs/msg/Quaternion"]
    Pose = TS.types["geometry_msgs/msg/Pose"]
    PwC = TS.types["geometry_msgs/msg/PoseWithCovariance"]
    V3 = TS.types["geometry_msgs/msg/Vector3"]
    Tw = TS.types["geometry_msgs/msg/Twist"]
    TwC = TS.types["geometry_msgs/msg/TwistWithCovariance"]
    import numpy as np
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cs = w.add_connection("/front/scan", Scan.__msgtype__, typestore=TS)
        co = w.add_connection("/wheel/odom", Odom.__msgtype__, typestore=TS)
        for i in range(5):
            # Scans at 100 + 0.1 i s: ranges 1 + 0.5 j + i/100, 8 beams from -90 deg at 1 deg.
            sec, ns = 100, i * 100_000_000
            ranges = np.array([1.0 + 0.5 * j + i / 100 for j in range(8)], dtype=np.float32)
            m = Scan(header=Header(stamp=Time(sec=sec, nanosec=ns), frame_id="laser"),
                     angle_min=math.radians(-90), angle_max=math.radians(-83),
                     angle_increment=math.radians(1), time_increment=0.0, scan_time=0.1,
                     range_min=0.05, range_max=20.0, ranges=ranges,
                     intensities=np.array([], dtype=np.float32))
            w.write(cs, sec * 10**9 + ns, TS.serialize_cdr(m, Scan.__msgtype__))
        for i in range(10):
            # Odometry at 100 + 0.05 i s: x = 0.025 i, y = -0.01 i, yaw = 0.02 i.
            sec, ns = 100, i * 50_000_000
            yaw = 0.02 * i
            cov = np.zeros(36)
            cov[0] = cov[7] = 1e-4
            cov[35] = 1e-3
            m = Odom(header=Header(stamp=Time(sec=sec, nanosec=ns), frame_id="odom"),
                     child_frame_id="base_link",
                     pose=PwC(pose=Pose(position=P(x=0.025 * i, y=-0.01 * i, z=0.0),
                                        orientation=Q(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
                              covariance=cov),
                     twist=TwC(twist=Tw(linear=V3(x=0.5, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.4)),
                               covariance=np.zeros(36)))
            w.write(co, sec * 10**9 + ns, TS.serialize_cdr(m, Odom.__msgtype__))


def msgdef(bag):
    """The ros2msg schema texts of our bag parse, and give the typestore's fields."""
    with Reader(bag) as r:
        for c in r.connections:
            types = get_types_from_msg(c.msgdef.data, c.msgtype)
            ours = types[c.msgtype][1]
            known = TS.fielddefs[c.msgtype][1]
            assert [f[0] for f in ours] == [f[0] for f in known], (c.msgtype, ours, known)
    print("ok")


if __name__ == "__main__":
    {"read": read, "write": write, "msgdef": msgdef}[sys.argv[1]](Path(sys.argv[2]))
