"""Re-writes a rosbag2 bag with the Python `rosbags` package, for tests/track_cli.rs.

    python3 tests/rosbags_copy.py IN_BAG OUT_BAG

Every message is deserialized and serialized again by rosbags' own CDR code
and written by its MCAP writer under new topic names (/lidar, /wheels), so
the copy shares no bytes of framing with plansight's writer.
"""

import sys

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
NAMES = {"sensor_msgs/msg/LaserScan": "/lidar", "nav_msgs/msg/Odometry": "/wheels"}


def main(src, dst):
    with Reader(src) as r, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        out = {}
        for c in r.connections:
            out[c.id] = w.add_connection(NAMES.get(c.msgtype, c.topic), c.msgtype, typestore=TS)
        for c, t, raw in r.messages():
            msg = TS.deserialize_cdr(raw, c.msgtype)
            w.write(out[c.id], t, TS.serialize_cdr(msg, c.msgtype))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
