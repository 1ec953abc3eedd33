//! Odometry in bags (issue 17): the `nav_msgs/msg/Odometry` codec on hostile
//! payloads, the rosbag2 writer read back by our reader and by Python
//! `rosbags` (and a `rosbags` bag read by ours), and the topic errors.
//!
//! The `rosbags` checks skip without python3 + `rosbags` (`.ci/run` installs
//! it), and fail under `PLANSIGHT_STRICT=1`.

use plansight::geom::pose;
use plansight::lidar::bag::{
    BagError, BagWriter, CdrError, LaserScanMsg, OdometryMsg, decode_odometry, encode_odometry,
    read_bag, read_bag_odometry, read_bag_with_odometry,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::process::Command;

#[path = "common/mod.rs"]
mod common;

fn scan(i: u32) -> LaserScanMsg {
    LaserScanMsg {
        sec: 50,
        nanosec: i * 100_000_000,
        frame_id: "laser".into(),
        angle_min: (-90f32).to_radians(),
        angle_max: (-87f32).to_radians(),
        angle_increment: 1f32.to_radians(),
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: 0.05,
        range_max: 20.0,
        ranges: vec![1.0 + i as f32, 2.0, 30.0, 3.25],
        intensities: vec![10.0, 20.0, 0.0, 2000.0],
    }
}

fn odom(i: u32) -> OdometryMsg {
    let t = 50.0 + f64::from(i) * 0.05;
    OdometryMsg::planar(
        t,
        "odom",
        "base_link",
        &pose(0.01 * f64::from(i), 0.5, -0.03 * f64::from(i)),
        [0.2, 0.0, -0.6],
        [[1e-4, 1e-6, 0.0], [1e-6, 2e-4, 0.0], [0.0, 0.0, 3e-4]],
        [[1e-3, 0.0, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 1e-2]],
    )
}

/// A bag with `/scan` (4 scans) and `/odom` (8 samples, written out of order)
/// and a third, unrelated topic.
fn write_test_bag(dir: &Path) {
    let mut w = BagWriter::create(dir).unwrap();
    let s = w.add_laser_scan_topic("/scan").unwrap();
    let o = w.add_odometry_topic("/odom").unwrap();
    let other = w
        .add_topic("/chatter", "std_msgs/msg/String", "string data\n")
        .unwrap();
    for i in 0..4 {
        w.write_laser_scan(s, &scan(i)).unwrap();
    }
    for i in (0..8).rev() {
        w.write_odometry(o, &odom(i)).unwrap();
    }
    w.write_cdr(
        other,
        50_000_000_000,
        &[0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0],
    )
    .unwrap();
    let done = w.finish().unwrap();
    assert_eq!(done.messages, 13);
    assert!(dir.join("metadata.yaml").is_file() && done.mcap.is_file());
}

#[test]
fn odometry_codec_survives_hostile_payloads() {
    let good = encode_odometry(&odom(3), true);
    assert_eq!(decode_odometry(&good).unwrap(), odom(3));
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for _ in 0..20_000 {
        // Random garbage, and the good message with a few bytes flipped.
        let n = rng.random_range(0..900);
        let junk: Vec<u8> = (0..n).map(|_| rng.random()).collect();
        let _ = decode_odometry(&junk);
        let mut m = good.clone();
        for _ in 0..rng.random_range(1..5) {
            let at = rng.random_range(0..m.len());
            m[at] = rng.random();
        }
        let _ = decode_odometry(&m);
    }
    // A frame id claiming 4 GB is refused before any allocation.
    let mut h = good.clone();
    h[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(
        decode_odometry(&h),
        Err(CdrError::Truncated {
            field: "header.frame_id",
            ..
        })
    ));
    assert_eq!(decode_odometry(&[0, 1]), Err(CdrError::NoHeader(2)));
}

#[test]
fn writer_round_trips_scans_and_odometry_through_our_reader() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("rt");
    write_test_bag(&bag);
    let rec = read_bag_with_odometry(&bag, None, None).unwrap();
    assert_eq!(rec.scans.topic, "/scan");
    assert_eq!(rec.scans.scans.len(), 4);
    for (i, (t, s)) in rec.scans.scans.iter().enumerate() {
        assert!((t - (50.0 + i as f64 * 0.1)).abs() < 1e-9);
        let m = scan(i as u32);
        // 30 m is beyond range_max: a no-return, as for any bag.
        assert_eq!(s.ranges[0], f64::from(m.ranges[0]));
        assert!(s.ranges[2].is_nan());
        assert_eq!(s.intensities[3], 2000.0);
    }
    let od = rec.odometry.expect("odometry");
    assert_eq!((od.topic.as_str(), od.frame_id.as_str()), ("/odom", "odom"));
    assert_eq!(od.child_frame_id, "base_link");
    assert_eq!(od.samples.len(), 8);
    for (i, s) in od.samples.iter().enumerate() {
        let m = odom(i as u32);
        assert!((s.stamp - m.stamp()).abs() < 1e-9, "sorted by stamp");
        assert!((s.pose.translation.x - 0.01 * i as f64).abs() < 1e-12);
        assert!((s.pose.rotation.angle() + 0.03 * i as f64).abs() < 1e-12);
        assert_eq!(s.velocity, [0.2, 0.0, -0.6]);
        assert_eq!(s.pose_covariance[0][1], 1e-6);
    }
    // Two passes give the same.
    let od2 = read_bag_odometry(&bag, Some("/odom")).unwrap().unwrap();
    assert_eq!(od2, od);
    assert_eq!(read_bag(&bag, None).unwrap().scans.len(), 4);
    // The writer never writes over a bag.
    assert!(BagWriter::create(&bag).is_err());
}

#[test]
fn named_odometry_topic_absent_is_an_error_naming_bag_topic_and_topics() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("named");
    write_test_bag(&bag);
    for t in ["/wheel/odom", "/scan"] {
        let e = read_bag_odometry(&bag, Some(t)).unwrap_err();
        assert!(matches!(e, BagError::NoOdometryTopic { .. }), "{e:?}");
        let m = e.to_string();
        assert!(m.contains(&bag.display().to_string()), "{m}");
        assert!(m.contains(&format!("`{t}`")), "{m}");
        assert!(m.contains("/odom (nav_msgs/msg/Odometry)"), "{m}");
        assert!(m.contains("/chatter (std_msgs/msg/String)"), "{m}");
    }
    let e = read_bag_with_odometry(&bag, None, Some("/nope")).unwrap_err();
    assert!(e.to_string().contains("`/nope`"), "{e}");
    // A bag without odometry: none is fine unless one is named.
    let bare = tmp.path().join("bare");
    let mut w = BagWriter::create(&bare).unwrap();
    let s = w.add_laser_scan_topic("/scan").unwrap();
    w.write_laser_scan(s, &scan(0)).unwrap();
    w.finish().unwrap();
    assert_eq!(read_bag_odometry(&bare, None).unwrap(), None);
    assert!(
        read_bag_with_odometry(&bare, None, None)
            .unwrap()
            .odometry
            .is_none()
    );
    // Two odometry topics and none named: ambiguous, both listed.
    let two = tmp.path().join("two");
    let mut w = BagWriter::create(&two).unwrap();
    let a = w.add_odometry_topic("/odom").unwrap();
    let b = w.add_odometry_topic("/odom_filtered").unwrap();
    w.write_odometry(a, &odom(0)).unwrap();
    w.write_odometry(b, &odom(1)).unwrap();
    w.finish().unwrap();
    let m = read_bag_odometry(&two, None).unwrap_err().to_string();
    assert!(
        m.contains("--odom-topic") && m.contains("/odom_filtered"),
        "{m}"
    );
    // And no LaserScan topic at all names what the bag has.
    let m = read_bag(&two, None).unwrap_err().to_string();
    assert!(m.contains("no sensor_msgs/msg/LaserScan topic"), "{m}");
    assert!(m.contains("/odom (nav_msgs/msg/Odometry)"), "{m}");
}

/// `python3` with `rosbags`, else the reason.
fn rosbags() -> Result<(), String> {
    match Command::new("python3")
        .args(["-c", "import rosbags"])
        .output()
    {
        Err(e) => Err(format!("no python3 ({e})")),
        Ok(o) if !o.status.success() => {
            Err("python3 lacks rosbags (pip install rosbags==0.11.9; .ci/run does)".into())
        }
        Ok(_) => Ok(()),
    }
}

fn check_py(mode: &str, bag: &Path) -> String {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/rosbags_check.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(mode)
        .arg(bag)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rosbags_check.py {mode}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn rosbags_reads_our_bag() {
    if let Err(reason) = rosbags() {
        return common::skip(&reason);
    }
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("ours");
    write_test_bag(&bag);
    assert_eq!(check_py("msgdef", &bag).trim(), "ok");
    let v: serde_json::Value = serde_json::from_str(&check_py("read", &bag)).unwrap();
    assert_eq!(v["meta"]["message_count"], 13);
    let msgs = v["messages"].as_array().unwrap();
    let scans: Vec<_> = msgs.iter().filter(|m| m["topic"] == "/scan").collect();
    let odoms: Vec<_> = msgs.iter().filter(|m| m["topic"] == "/odom").collect();
    assert_eq!((scans.len(), odoms.len()), (4, 8));
    for (i, m) in scans.iter().enumerate() {
        let want = scan(i as u32);
        assert_eq!(m["nanosec"], want.nanosec);
        assert_eq!(m["frame_id"], "laser");
        let r: Vec<f64> = m["ranges"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let w: Vec<f64> = want.ranges.iter().map(|&x| f64::from(x)).collect();
        assert_eq!(r, w);
    }
    for m in odoms {
        let i = (m["nanosec"].as_u64().unwrap() / 50_000_000) as u32;
        let want = odom(i);
        assert_eq!(m["child_frame_id"], "base_link");
        assert_eq!(m["position"][0].as_f64().unwrap(), want.position[0]);
        assert_eq!(m["orientation"][2].as_f64().unwrap(), want.orientation[2]);
        assert_eq!(m["pose_covariance"][35].as_f64().unwrap(), 3e-4);
        assert_eq!(m["angular_z"].as_f64().unwrap(), -0.6);
    }
}

#[test]
fn our_reader_reads_a_rosbags_bag() {
    if let Err(reason) = rosbags() {
        return common::skip(&reason);
    }
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("theirs");
    check_py("write", &bag);
    // Formulas in tests/rosbags_check.py `write`.
    let rec = read_bag_with_odometry(&bag, None, None).unwrap();
    assert_eq!(rec.scans.topic, "/front/scan");
    assert_eq!(rec.scans.scans.len(), 5);
    for (i, (t, s)) in rec.scans.scans.iter().enumerate() {
        assert!((t - (100.0 + i as f64 * 0.1)).abs() < 1e-9);
        for (j, r) in s.ranges.iter().enumerate() {
            let want = (1.0 + 0.5 * j as f64 + i as f64 / 100.0) as f32;
            assert_eq!(*r, f64::from(want));
        }
        assert!((s.angles[1] - (-89f64).to_radians()).abs() < 1e-6);
    }
    let od = rec.odometry.unwrap();
    assert_eq!(od.topic, "/wheel/odom");
    assert_eq!(
        (od.frame_id.as_str(), od.child_frame_id.as_str()),
        ("odom", "base_link")
    );
    assert_eq!(od.samples.len(), 10);
    for (i, s) in od.samples.iter().enumerate() {
        let i = i as f64;
        assert!((s.stamp - (100.0 + 0.05 * i)).abs() < 1e-9);
        assert!((s.pose.translation.x - 0.025 * i).abs() < 1e-12);
        assert!((s.pose.translation.y + 0.01 * i).abs() < 1e-12);
        assert!((s.pose.rotation.angle() - 0.02 * i).abs() < 1e-12);
        assert_eq!(s.velocity, [0.5, 0.0, 0.4]);
        assert_eq!(s.pose_covariance[2][2], 1e-3);
    }
}
