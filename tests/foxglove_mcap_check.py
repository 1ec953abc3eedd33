#!/usr/bin/env python3
"""Reads a `plansight run` MCAP back with readers plansight does not use: the
Python `mcap` package and Foxglove's own protobuf classes
(`foxglove-schemas-protobuf`), and checks it against the run's report.json.

usage: foxglove_mcap_check.py RUN.mcap REPORT.json

Exit 0 and a JSON line of {topic: [schema, count]} (and "station_times_s",
the log time of each station's messages) when every check holds;
exit 77 when a package is missing; exit 1 with the failed check otherwise.
"""

import json
import math
import sys

try:
    from mcap.reader import make_reader
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
except ImportError as e:  # the Rust test skips (fails under PLANSIGHT_STRICT=1)
    print(f"missing Python package: {e}", file=sys.stderr)
    sys.exit(77)

SCHEMAS = {
    "/drawing": ("foxglove.SceneUpdate", SceneUpdate),
    "/scan": ("foxglove.LaserScan", LaserScan),
    "/tf": ("foxglove.FrameTransforms", FrameTransforms),
    "/pose": ("foxglove.PoseInFrame", PoseInFrame),
    "/pose_covariance": ("foxglove.SceneUpdate", SceneUpdate),
    "/verdict": ("foxglove.Log", Log),
    "/plan": ("foxglove.PoseInFrame", PoseInFrame),
}
LEVELS = {"PASS": Log.INFO, "DEGRADED": Log.WARNING, "FAIL": Log.WARNING, "LOST": Log.ERROR}


def check(cond, what):
    if not cond:
        print(f"FAILED: {what}", file=sys.stderr)
        sys.exit(1)


def wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def pose_xyt(p):
    q = p.orientation
    check(abs(q.x) < 1e-12 and abs(q.y) < 1e-12, f"rotation not about z: {q}")
    return p.position.x, p.position.y, 2.0 * math.atan2(q.z, q.w)


def same_pose(got, want, what):
    x, y, t = got
    check(
        abs(x - want["x"]) <= 1e-9
        and abs(y - want["y"]) <= 1e-9
        and abs(wrap(t - want["theta"])) <= 1e-9,
        f"{what}: {got} != {want}",
    )


def meta(entity, key):
    return next((m.value for m in entity.metadata if m.key == key), None)


def check_drawing(updates, stations):
    """/drawing carries changes by entity id: replays them in order, as a
    viewer does, and checks the state after each message against the run."""
    n = len(stations)
    view = {}
    states = []  # per message, {wall id: state}
    for k, (t, up) in enumerate(updates):
        kinds = [d.type for d in up.deletions]
        if k == 0 or k == n:
            check(kinds[:1] == [SceneEntityDeletion.ALL], f"/drawing message {k} is not a snapshot")
        for d in up.deletions:
            if d.type == SceneEntityDeletion.ALL:
                view.clear()
            else:
                view.pop(d.id, None)
        for e in up.entities:
            view[e.id] = e
        walls = {i[len("wall/"):]: meta(e, "state") for i, e in view.items() if i.startswith("wall/")}
        check(all(v in ("standing", "being-built", "not-yet-built", "off-plan") for v in walls.values()),
              f"/drawing {k}: wall states {set(walls.values())}")
        check(not states or set(walls) == set(states[0]), f"/drawing {k}: the walls drawn change")
        states.append(walls)
        check(len(view["stations"].arrows) == n, "one arrow per station")
        check("fixed" in view, "no fixed structures entity")
        if k < n:
            s = stations[k]
            current = view.get("stations/current")
            check(current is not None and meta(current, "task") == s["task"], f"/drawing {k}: current station")
            for w in s["walls_excluded"]:
                check(walls.get(w["id"]) == "off-plan", f"{s['task']}: wall {w['id']} not drawn off-plan")
            check(("walls/measured" in view) == bool(s.get("walls_measured")), f"{s['task']}: walls/measured")
            for i, e in view.items():
                if i.startswith("reflector/"):
                    rid = i[len("reflector/"):]
                    want = ("used" if rid in s["reflectors_used"] else
                            "predicted" if rid in s["reflectors_predicted"] else "hidden")
                    check(meta(e, "look") == want, f"{s['task']}: reflector {rid} {meta(e, 'look')}, want {want}")
        else:
            check("stations/current" not in view, "a current station after the last")
            check("being-built" not in walls.values(), "a wall still being built at the end")
    built = [sum(v in ("standing", "off-plan") for v in w.values()) for w in states]
    check(all(a <= b for a, b in zip(built, built[1:])), f"a built wall is unbuilt: {built}")
    check(built[-1] > built[0], f"no wall gets built: {built}")


def main(mcap_path, report_path):
    with open(report_path) as f:
        report = json.load(f)
    stations = report["stations"]
    n = len(stations)
    msgs = {t: [] for t in SCHEMAS}
    times = []
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        check(summary is not None, "the MCAP has no summary section")
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            want = SCHEMAS.get(ch.topic)
            check(want is not None, f"unexpected channel {ch.topic}")
            check(schema.name == want[0], f"{ch.topic}: schema {schema.name}, want {want[0]}")
            check(schema.encoding == "protobuf", f"{ch.topic}: schema encoding {schema.encoding}")
            check(ch.message_encoding == "protobuf", f"{ch.topic}: encoding {ch.message_encoding}")
        topics = {ch.topic for ch in summary.channels.values()}
        # File order: the order a player sees them in.
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            cls = SCHEMAS[channel.topic][1]
            m = cls()
            m.ParseFromString(message.data)
            msgs[channel.topic].append((message.log_time, m))
            times.append(message.log_time)
    check(all(a <= b for a, b in zip(times, times[1:])), "log times decrease")

    with_estimate = [s for s in stations if s["estimate"] is not None]
    want_counts = {
        "/drawing": n + 1,  # the build state at each station, and the finished site
        "/scan": n,
        "/tf": n,
        "/pose": len(with_estimate),
        "/pose_covariance": n,
        "/verdict": n,
        "/plan": n,
    }
    # A channel appears with its first message: /pose is absent when every
    # station is LOST.
    want_topics = {t for t, c in want_counts.items() if c > 0}
    check(want_topics <= topics <= set(SCHEMAS), f"channels {sorted(topics)}, want {sorted(want_topics)}")
    for topic, count in want_counts.items():
        check(len(msgs[topic]) == count, f"{topic}: {len(msgs[topic])} messages, want {count}")

    # Simulated run: a clock of 1 s per station from 0; every message's own
    # stamp is its log time.
    station_times = [t for t, _ in msgs["/verdict"]]
    if all(s["scan_source"] == "simulated" for s in stations):
        check(station_times == [k * 1_000_000_000 for k in range(n)], f"station times {station_times}")
    for topic in ("/scan", "/pose", "/verdict", "/plan"):
        for t, m in msgs[topic]:
            stamp = m.timestamp.seconds * 1_000_000_000 + m.timestamp.nanos
            check(stamp == t, f"{topic}: stamp {stamp} != log time {t}")

    for s, (t, log) in zip(stations, msgs["/verdict"]):
        check(log.level == LEVELS[s["verdict"]], f"{s['task']}: level {log.level} for {s['verdict']}")
        check(s["verdict"] in log.message and s["task"] in log.message, f"verdict text {log.message!r}")
        for reason in s["reasons"]:
            check(reason in log.message, f"{s['task']}: reason {reason!r} not in {log.message!r}")
    for s, (t, p) in zip(stations, msgs["/plan"]):
        check(p.frame_id == "map", f"/plan frame {p.frame_id}")
        same_pose(pose_xyt(p.pose), s["planned"], f"{s['task']} /plan")
    time_of = dict(zip((s["index"] for s in stations), station_times))
    for s, (t, p) in zip(with_estimate, msgs["/pose"]):
        check(t == time_of[s["index"]], f"{s['task']}: /pose at {t}")
        check(p.frame_id == "map", f"/pose frame {p.frame_id}")
        same_pose(pose_xyt(p.pose), s["estimate"], f"{s['task']} /pose")
    for s, (t, tf) in zip(stations, msgs["/tf"]):
        pairs = {(x.parent_frame_id, x.child_frame_id): x for x in tf.transforms}
        check(set(pairs) == {("map", "base_link"), ("base_link", "laser")}, f"/tf frames {set(pairs)}")
        base = pairs[("map", "base_link")]
        q = base.rotation
        xyt = (base.translation.x, base.translation.y, 2.0 * math.atan2(q.z, q.w))
        same_pose(xyt, s["estimate"] or s["planned"], f"{s['task']} map->base_link")
        mount = pairs[("base_link", "laser")]
        check(
            (mount.translation.x, mount.translation.y, mount.translation.z) == (0, 0, 0)
            and mount.rotation.w == 1.0,
            "base_link->laser is not the identity",
        )
    for t, scan in msgs["/scan"]:
        check(scan.frame_id == "laser", f"/scan frame {scan.frame_id}")
        check(len(scan.ranges) > 0 and scan.start_angle < scan.end_angle, "empty /scan")
    for s, (t, cov) in zip(stations, msgs["/pose_covariance"]):
        if s["estimate"] is not None and s["covariance"] is not None:
            check(len(cov.entities) == 1 and len(cov.entities[0].lines[0].points) > 8, "no ellipse")
            pts = cov.entities[0].lines[0].points
            cx = sum(p.x for p in pts) / len(pts)
            cy = sum(p.y for p in pts) / len(pts)
            e = s["estimate"]
            check(abs(cx - e["x"]) < 1e-6 and abs(cy - e["y"]) < 1e-6, "ellipse not around the estimate")
        else:
            check(len(cov.deletions) == 1, "no deletion of the ellipse")
    check_drawing(msgs["/drawing"], stations)

    counts = {t: [SCHEMAS[t][0], len(msgs[t])] for t in SCHEMAS}
    counts["station_times_s"] = [t / 1e9 for t in station_times]
    print(json.dumps(counts))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    main(sys.argv[1], sys.argv[2])
