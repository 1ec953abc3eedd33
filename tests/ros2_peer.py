"""A ROS 2 peer for `plansight node` on Eclipse Cyclone DDS (PyPI `cyclonedds`),
one of ROS 2's tier-1 middlewares, with no ROS installed.

    python3 tests/ros2_peer.py BAG [--start S] [--duration S] [--bad] [--out FILE]
        [--scan-topic /scan] [--odom-topic /odom] [--node /plansight]

Replays a rosbag2 (read with `rosbags`) as a robot's drivers would publish it:
`/odom` at each sample's stamp and `/scan` one scan period after its stamp (a
LaserScan is stamped at its first beam and sent after its last). It
subscribes to `/plansight/pose` and `/diagnostics`; with --out it writes what
came back as JSON: every pose (stamp, x, y, yaw, covariance), the scan
published → pose received time of each, and the last diagnostics.

With --bad it first sends four broken scans (ranges that disagree with the
angles, a NaN angle step, a stamp an hour ahead, an empty frame id), which the
node must count and survive. Topics are DDS names as ROS 2 puts them on the
wire (`rt/scan`, type `sensor_msgs::msg::dds_::LaserScan_`), in XCDR1 as
rmw_cyclonedds writes them. `ROS_DOMAIN_ID` picks the domain.
"""

import argparse
import json
import math
import os
import threading
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos, ReadCondition, SampleState, ViewState, InstanceState
from cyclonedds.core import WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    header: Header
    angle_min: float32
    angle_max: float32
    angle_increment: float32
    time_increment: float32
    scan_time: float32
    range_min: float32
    range_max: float32
    ranges: sequence[float32]
    intensities: sequence[float32]


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass
class PoseWithCovarianceStamped(
    IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"
):
    header: Header
    pose: PoseWithCovariance


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


TS = get_typestore(Stores.ROS2_JAZZY)
# rmw_cyclonedds writes plain CDR (XCDR1); so does every ROS 2 middleware.
XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)
SENSOR = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), XCDR1)
RELIABLE = Qos(
    Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(1000), XCDR1
)


def to_scan(m):
    return LaserScan(
        Header(Time(m.header.stamp.sec, m.header.stamp.nanosec), m.header.frame_id),
        float(m.angle_min), float(m.angle_max), float(m.angle_increment),
        float(m.time_increment), float(m.scan_time), float(m.range_min), float(m.range_max),
        [float(r) for r in m.ranges], [float(v) for v in m.intensities],
    )


def to_odom(m):
    p, t = m.pose, m.twist
    return Odometry(
        Header(Time(m.header.stamp.sec, m.header.stamp.nanosec), m.header.frame_id),
        m.child_frame_id,
        PoseWithCovariance(
            Pose(
                Point(p.pose.position.x, p.pose.position.y, p.pose.position.z),
                Quaternion(p.pose.orientation.x, p.pose.orientation.y,
                           p.pose.orientation.z, p.pose.orientation.w),
            ),
            [float(v) for v in p.covariance],
        ),
        TwistWithCovariance(
            Twist(Vector3(t.twist.linear.x, t.twist.linear.y, t.twist.linear.z),
                  Vector3(t.twist.angular.x, t.twist.angular.y, t.twist.angular.z)),
            [float(v) for v in t.covariance],
        ),
    )


def stamp_of(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def read_bag(path, start, length):
    """(publish offset s, kind, message) in publish order, the window
    [first scan + start, + length) of the bag."""
    scans, odoms = [], []
    with Reader(path) as r:
        for c, _, raw in r.messages():
            m = TS.deserialize_cdr(raw, c.msgtype)
            if c.msgtype == "sensor_msgs/msg/LaserScan":
                scans.append(to_scan(m))
            elif c.msgtype == "nav_msgs/msg/Odometry":
                odoms.append(to_odom(m))
    t0 = stamp_of(scans[0].header) + start
    t1 = t0 + length
    events = []
    for s in scans:
        t = stamp_of(s.header)
        if t0 <= t < t1:
            # Sent when its last beam is in.
            events.append((t - t0 + s.scan_time, 1, "scan", s))
    for o in odoms:
        t = stamp_of(o.header)
        if t0 - 1.0 <= t < t1 + 1.0:
            events.append((t - t0, 0, "odom", o))
    events.sort(key=lambda e: (e[0], e[1]))
    return events


class Collector(threading.Thread):
    """Takes poses and diagnostics as they come, noting when each arrived."""

    def __init__(self, dp, readers):
        super().__init__(daemon=True)
        self.readers = readers
        self.ws = WaitSet(dp)
        for r in readers.values():
            self.ws.attach(ReadCondition(r, SampleState.Any | ViewState.Any | InstanceState.Any))
        self.poses, self.diagnostics = [], None
        self.lock = threading.Lock()
        self.stop = False

    def run(self):
        while not self.stop:
            self.ws.wait(duration(milliseconds=100))
            now = time.monotonic()
            with self.lock:
                for s in self.readers["pose"].take(N=1000):
                    # A writer going away shows up as an invalid sample.
                    if isinstance(s, PoseWithCovarianceStamped):
                        self.poses.append((now, s))
                for s in self.readers["diagnostics"].take(N=100):
                    if isinstance(s, DiagnosticArray):
                        self.diagnostics = s


def bad_scans(good):
    """The four broken scans, each a copy of `good`."""
    def copy(**kw):
        d = dict(good.__dict__)
        d.update(kw)
        return LaserScan(**d)
    now = time.time()
    ahead = Time(int(now) + 3600, 0)
    return [
        copy(ranges=good.ranges[:-10]),
        copy(angle_increment=float("nan")),
        copy(header=Header(ahead, good.header.frame_id)),
        copy(header=Header(good.header.stamp, "")),
    ]


def wait_matched(what, check, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if check():
            return
        time.sleep(0.05)
    raise SystemExit(f"ros2_peer: no match for {what} within {timeout} s")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bag")
    ap.add_argument("--start", type=float, default=0.0, help="s after the first scan")
    ap.add_argument("--duration", type=float, default=1e9, help="s of the bag to replay")
    ap.add_argument("--bad", action="store_true", help="first send four broken scans")
    ap.add_argument("--node", default="/plansight", help="the node's private namespace")
    ap.add_argument("--scan-topic", default="/scan")
    ap.add_argument("--odom-topic", default="/odom")
    ap.add_argument("--out", help="write what came back here (JSON)")
    ap.add_argument("--match-timeout", type=float, default=30.0)
    a = ap.parse_args()

    events = read_bag(a.bag, a.start, a.duration)
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    scan_t, odom_t = "rt/" + a.scan_topic.strip("/"), "rt/" + a.odom_topic.strip("/")
    scan_w = DataWriter(dp, Topic(dp, scan_t, LaserScan, qos=SENSOR), qos=SENSOR)
    odom_w = DataWriter(dp, Topic(dp, odom_t, Odometry, qos=SENSOR), qos=SENSOR)
    node = a.node.strip("/")
    readers = {
        "pose": DataReader(dp, Topic(dp, f"rt/{node}/pose", PoseWithCovarianceStamped), qos=RELIABLE),
        "diagnostics": DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=RELIABLE),
    }
    wait_matched(scan_t, lambda: len(scan_w.get_matched_subscriptions()) > 0, a.match_timeout)
    wait_matched(f"rt/{node}/pose",
                 lambda: len(readers["pose"].get_matched_publications()) > 0, a.match_timeout)
    col = Collector(dp, readers)
    col.start()
    # Discovery has matched; give the node's reader a moment to take the
    # writer's announcements before data flows.
    time.sleep(0.5)

    if a.bad:
        first = next(e[3] for e in events if e[2] == "scan")
        for s in bad_scans(first):
            scan_w.write(s)
            time.sleep(0.2)

    sent = {}
    print("ros2_peer: replaying", flush=True)
    t0 = time.monotonic()
    for offset, _, kind, msg in events:
        delay = t0 + offset - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if kind == "scan":
            scan_w.write(msg)
            sent[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = time.monotonic()
        else:
            odom_w.write(msg)
    # The last poses, and a diagnostics message (1 Hz) after them.
    time.sleep(2.5)
    col.stop = True
    col.join()

    poses = []
    for received, p in col.poses:
        st = p.header.stamp
        q = p.pose.pose.orientation
        poses.append({
            "sec": st.sec,
            "nanosec": st.nanosec,
            "frame_id": p.header.frame_id,
            "x": p.pose.pose.position.x,
            "y": p.pose.pose.position.y,
            "yaw": 2.0 * math.atan2(q.z, q.w),
            "covariance": list(p.pose.covariance),
            "round_trip_ms": (received - sent[(st.sec, st.nanosec)]) * 1000.0
            if (st.sec, st.nanosec) in sent else None,
        })
    diag = None
    if col.diagnostics is not None and col.diagnostics.status:
        s = col.diagnostics.status[0]
        diag = {"level": s.level, "message": s.message,
                "values": {kv.key: kv.value for kv in s.values}}
    result = {"scans_sent": len(sent), "sent": [list(k) for k in sent], "poses": poses,
              "diagnostics": diag}
    print(f"ros2_peer: sent {len(sent)} scans, received {len(poses)} poses")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(result, f)


if __name__ == "__main__":
    main()
