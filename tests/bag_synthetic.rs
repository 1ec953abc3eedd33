//! rosbag2 MCAP reading on bags written here: topics, endianness, hostile
//! payloads and containers, and scan-to-task selection.

mod bags;

use bags::{Channel, laser, write_mcap};
use plansight::lidar::bag::{BagError, CdrError, encode_laser_scan, read_bag, read_timed_scans};
use plansight::lidar::stations::{StationTiming, StopParams, detect_stops, select_scan_indices};
use plansight::lidar::{Scan, scans_for_tasks};

fn ids(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// Peak resident memory of this test process, bytes (Linux).
fn peak_rss() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let l = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = l.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[test]
fn topics_are_chosen_listed_and_decoded_in_both_endiannesses() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("two.mcap");
    let front: Vec<_> = (0..5)
        .map(|k| laser(100 + k, vec![1.0, 2.0, 3.0], vec![]))
        .collect();
    let rear: Vec<_> = (0..3)
        .map(|k| laser(200 + k, vec![4.0; 2], vec![9.0; 2]))
        .collect();
    write_mcap(
        &path,
        &[
            Channel::scans("/front/scan", &front, true),
            Channel::scans("/rear/scan", &rear, false),
            Channel {
                topic: "/odom",
                schema: "nav_msgs/msg/Odometry",
                messages: vec![(1, vec![0, 1, 0, 0])],
            },
        ],
    );
    let e = read_bag(&path, None).unwrap_err();
    assert!(matches!(e, BagError::AmbiguousTopic { .. }));
    let msg = e.to_string();
    assert!(
        msg.contains("/front/scan, /rear/scan") && msg.contains("--topic"),
        "{msg}"
    );

    let rear_scans = read_bag(&path, Some("/rear/scan")).unwrap();
    assert_eq!(rear_scans.scans.len(), 3);
    assert_eq!(rear_scans.scans[0].0, 200.0);
    assert_eq!(rear_scans.scans[2].1.ranges, vec![4.0, 4.0]);
    assert_eq!(rear_scans.scans[2].1.intensities, vec![9.0, 9.0]);
    assert_eq!(rear_scans.topics.len(), 3);
    let odom = rear_scans
        .topics
        .iter()
        .find(|t| t.topic == "/odom")
        .unwrap();
    assert_eq!((odom.count, odom.layout.is_none()), (1, true));

    let front_scans = read_bag(&path, Some("/front/scan")).unwrap();
    assert_eq!(front_scans.scans.len(), 5);
    let info = front_scans
        .topics
        .iter()
        .find(|t| t.topic == "/front/scan")
        .unwrap();
    assert!((info.rate_hz.unwrap() - 1.0).abs() < 1e-9);
    let l = info.layout.as_ref().unwrap();
    assert_eq!(l.beams, 3);
    assert!((l.angle_min_deg + 90.0).abs() < 1e-4 && (l.angle_max_deg + 88.0).abs() < 1e-4);
    assert_eq!(l.intensity, None);

    let e = read_bag(&path, Some("/odom")).unwrap_err().to_string();
    assert!(
        e.contains("no LaserScan topic `/odom`") && e.contains("/front/scan"),
        "{e}"
    );
}

#[test]
fn a_bag_without_laser_scans_lists_its_topics() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("odom.mcap");
    write_mcap(
        &path,
        &[Channel {
            topic: "/odom",
            schema: "nav_msgs/msg/Odometry",
            messages: vec![(1, vec![0, 1, 0, 0])],
        }],
    );
    let e = read_timed_scans(&path, None).unwrap_err().to_string();
    assert!(
        e.contains("no sensor_msgs/msg/LaserScan topic (topics: /odom (nav_msgs/msg/Odometry))"),
        "{e}"
    );
}

#[test]
fn hostile_payloads_and_containers_fail_cleanly_in_bounded_memory() {
    let dir = tempfile::tempdir().unwrap();
    // A LaserScan claiming 2^32 − 1 ranges (16 GB) in a 60-byte message.
    let mut m = laser(1, vec![], vec![]);
    m.frame_id = "x".into();
    let mut bytes = encode_laser_scan(&m, true);
    let at = bytes.len() - 8;
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    let hostile = dir.path().join("hostile.mcap");
    let good = encode_laser_scan(&laser(0, vec![1.0], vec![]), true);
    write_mcap(
        &hostile,
        &[Channel {
            topic: "/scan",
            schema: plansight::lidar::bag::LASER_SCAN_TYPE,
            messages: vec![(0, good), (1, bytes)],
        }],
    );
    match read_bag(&hostile, None) {
        Err(BagError::BadMessage {
            index: 1,
            source: CdrError::Truncated {
                field: "ranges", ..
            },
            ..
        }) => {}
        other => panic!("{other:?}"),
    }

    // Garbage after the MCAP magic, and garbage without it.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut noise = |n: usize| -> Vec<u8> {
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state as u8
            })
            .collect()
    };
    for k in 0..50 {
        let mut g = b"\x89MCAP0\r\n".to_vec();
        g.extend(noise(64 + 97 * k));
        let p = dir.path().join(format!("g{k}.mcap"));
        std::fs::write(&p, &g).unwrap();
        assert!(
            matches!(read_bag(&p, None), Err(BagError::Mcap { .. })),
            "garbage {k}"
        );
    }
    let p = dir.path().join("noise.bin");
    std::fs::write(&p, noise(4096)).unwrap();
    assert!(matches!(
        read_bag(&p, None),
        Err(BagError::UnknownFormat { .. })
    ));

    // A record header claiming an exabyte.
    let mut g = b"\x89MCAP0\r\n".to_vec();
    g.push(0x01);
    g.extend_from_slice(&(u64::MAX / 2).to_le_bytes());
    let p = dir.path().join("huge.mcap");
    std::fs::write(&p, &g).unwrap();
    assert!(matches!(read_bag(&p, None), Err(BagError::Mcap { .. })));

    if let Some(peak) = peak_rss() {
        assert!(peak < 512 << 20, "peak RSS {} MB", peak >> 20);
    }
}

/// `n` scans of a room whose ranges change by `step` metres between scans
/// while `moving(k)`, with ±1 mm deterministic jitter.
fn sequence(n: usize, dt: f64, moving: impl Fn(usize) -> bool) -> Vec<(f64, Scan)> {
    let mut offset = 0.0;
    (0..n)
        .map(|k| {
            if moving(k) {
                offset += 0.05;
            }
            let ranges: Vec<f64> = (0..90)
                .map(|i| {
                    2.0 + (i as f64 * 0.1).sin()
                        + offset
                        + 0.001 * (((k * 7 + i * 5) % 3) as f64 - 1.0)
                })
                .collect();
            let angles = (0..90).map(|i| (i as f64).to_radians()).collect();
            let mut s = Scan::new(angles, ranges, vec![f64::NAN; 90]).unwrap();
            s.stamp = Some(k as f64 * dt);
            (k as f64 * dt, s)
        })
        .collect()
}

#[test]
fn stops_are_found_and_given_to_tasks_in_order() {
    // 10 Hz: still 0..20 (2 s), moving 20..30, still 29..45 (1.5 s),
    // moving 45..50, still 50..55 (0.5 s: too short), moving 55..60.
    let moving = |k: usize| (20..30).contains(&k) || (45..50).contains(&k) || (55..60).contains(&k);
    let scans = sequence(60, 0.1, moving);
    let stops = detect_stops(&scans, &StopParams::default());
    assert_eq!(stops.len(), 2, "{stops:?}");
    assert_eq!((stops[0].first, stops[0].last), (0, 19));
    // Scan 29 is the first at the new place: the stop starts there.
    assert_eq!((stops[1].first, stops[1].last), (29, 44));
    let by = StationTiming::Stops(StopParams::default());
    let picked = select_scan_indices(&scans, &ids(&["a", "b"]), &by).unwrap();
    assert_eq!(picked, vec![9, 36]);
    let got = scans_for_tasks(&scans, &ids(&["a", "b"]), &by).unwrap();
    assert_eq!(
        (got[1].stamp, &got[1].ranges),
        (Some(3.6), &scans[36].1.ranges)
    );
    let e = select_scan_indices(&scans, &ids(&["a", "b", "c"]), &by)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("found 2 stop(s)") && e.contains("3 task(s)"),
        "{e}"
    );
}

#[test]
fn stations_csv_picks_the_last_scan_before_each_time() {
    let scans = sequence(30, 0.5, |_| false); // stamps 0, 0.5, ..., 14.5
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("stations.csv");
    std::fs::write(&csv, "task_id,time\n# comment\n\nb, 3.0\na,7.26\n").unwrap();
    let by = StationTiming::Csv(csv.clone());
    assert_eq!(
        select_scan_indices(&scans, &ids(&["a", "b"]), &by).unwrap(),
        vec![14, 6]
    );

    let bad = |text: &str, tasks: &[&str], want: &str| {
        std::fs::write(&csv, text).unwrap();
        let e = select_scan_indices(&scans, &ids(tasks), &by)
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{e} should contain {want}");
    };
    let name = csv.display().to_string();
    bad(
        "a,1\nb,x\n",
        &["a", "b"],
        &format!("{name}:2: time `x` is not a finite"),
    );
    bad(
        "a,1\nzz,2\n",
        &["a"],
        &format!("{name}:2: unknown task `zz`"),
    );
    bad(
        "a,1\na,2\n",
        &["a"],
        &format!("{name}:2: task `a` already has a time on line 1"),
    );
    bad(
        "a,1,2\n",
        &["a"],
        &format!("{name}:1: expected `task_id,time`"),
    );
    bad(
        "a,-1\n",
        &["a"],
        &format!("{name}:1: no scan at or before time -1 s"),
    );
    bad("a,1\n", &["a", "b"], "no row for task `b`");
    bad("a,inf\n", &["a"], "not a finite");
}
