//! Real scans nobody here made (`../shared/realdata/lidar/`, MANIFEST §2):
//! the SICK TiM781S rosbag2 MCAP bag, the ROS 1 and sqlite3 Hokuyo bags, and
//! scan-to-scan ICP on the CARMEN "corrected" logs. Skipped when absent.

mod bags;

use bags::realdata;
use plansight::geom::{Point, Pose, wrap_angle};
use plansight::landmarks::{ExtractParams, extract_reflectors};
use plansight::lidar::bag::{BagError, CarmenLog, CarmenOptions, read_bag, read_carmen};
use plansight::lidar::stations::{StopParams, detect_stops, median_range_change};
use plansight::lidar::{LidarModel, Scan};
use plansight::localize::icp::{NeighbourSearch, PointToPointParams, register_points_to_points};

const TIM: &str = "ros2/tim781s_scan_mcap";

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn tim781s_bag_reads_all_140_scans_with_the_manifest_layout() {
    let Some(dir) = realdata(TIM) else { return };
    let bag = read_bag(&dir, None).unwrap();
    assert_eq!(bag.topic, "/scan");
    assert_eq!(bag.scans.len(), 140);
    // The .mcap file itself reads the same.
    let file = read_bag(&dir.join("tim781s_scan_mcap.mcap"), Some("/scan")).unwrap();
    assert_eq!(file.scans.len(), 140);
    assert_eq!(file.scans[70].1, bag.scans[70].1);

    let info = &bag.topics[0];
    let l = info.layout.as_ref().unwrap();
    assert_eq!((info.count, l.beams, l.layout_changes), (140, 811, 0));
    assert!(
        (l.angle_min_deg + 135.0).abs() < 1e-3,
        "{}",
        l.angle_min_deg
    );
    // The bag's increment is rounded (5.817e-3 rad) and its angle_max follows
    // it: beam i sits at angle_min + i·increment, the last 0.027° short of 135°.
    assert!(
        (l.increment_deg - 1.0 / 3.0).abs() < 1e-4,
        "{}",
        l.increment_deg
    );
    assert!(
        (l.angle_max_deg - 134.973).abs() < 1e-3,
        "{}",
        l.angle_max_deg
    );
    assert!(
        (l.last_beam_deg - l.angle_max_deg).abs() < 1e-3,
        "{}",
        l.last_beam_deg
    );
    assert_eq!((l.range_min_m, l.range_max_m), (0.05f32 as f64, 25.0));
    // 140 scans over 9.27 s: 15 Hz.
    assert!(
        (info.rate_hz.unwrap() - 15.0).abs() < 0.1,
        "{:?}",
        info.rate_hz
    );
    let [t0, t1] = info.stamps.unwrap();
    assert!((t1 - t0 - 9.266).abs() < 1e-6 && t0 > 37_595.0, "{t0} {t1}");
    // Raw 16-bit RSSI, the MANIFEST's range over the capture.
    assert_eq!(l.intensity, Some([7501.0, 34807.0]));
    let [lo, hi] = l.returns_m.unwrap();
    assert!(lo >= 0.05 && hi < 3.0, "{lo} {hi}");
    for (t, s) in &bag.scans {
        assert_eq!(s.stamp, Some(*t));
        assert_eq!(s.len(), 811);
    }
}

/// The scene has no reflector film. A principled threshold for this sensor:
/// retro-reflective film returns several times the RSSI of diffuse walls at
/// the same range, while the surfaces here stay near the median (over the
/// capture: minimum 0.58×, 99th percentile 1.25× the median). So a beam counts as "bright" at
/// 2× the scan's median RSSI (median ≈ 13 000 of 65 535). The capture does have
/// a few glints above that (0.1 % of beams reach 2.6×), so the count can be
/// non-zero; candidates must also pass the known-diameter circle fit.
#[test]
fn tim781s_reflector_extraction_on_real_intensities_finds_almost_nothing() {
    let Some(dir) = realdata(TIM) else { return };
    let bag = read_bag(&dir, None).unwrap();
    let lidar = LidarModel {
        angular_resolution_deg: 1.0 / 3.0,
        first_beam_deg: -135.0,
        fov_deg: 270.0,
        max_range_m: 25.0,
        range_sigma_m: 0.02,
        ..LidarModel::default()
    };
    let (mut candidates, mut bright_beams, mut worst) = (0usize, 0usize, 0usize);
    let mut medians = Vec::new();
    for (_, scan) in &bag.scans {
        let rssi: Vec<f64> = (0..scan.len())
            .filter(|&i| scan.ranges[i].is_finite())
            .map(|i| scan.intensities[i])
            .collect();
        let med = median(rssi.clone());
        medians.push(med);
        let mut params = ExtractParams::from_lidar(&lidar, 0.05);
        params.intensity_threshold = 2.0 * med;
        bright_beams += rssi
            .iter()
            .filter(|&&v| v >= params.intensity_threshold)
            .count();
        let found = extract_reflectors(scan, &params).len();
        candidates += found;
        worst = worst.max(found);
    }
    let per_scan = candidates as f64 / bag.scans.len() as f64;
    eprintln!(
        "TiM781S: median RSSI {:.0}; at 2x median: {bright_beams} bright beams, {candidates} \
         reflector candidates in 140 scans ({per_scan:.2}/scan, worst scan {worst})",
        median(medians)
    );
    // The threshold is not vacuous: real beams exceed it.
    assert!(bright_beams > 0);
    assert!(per_scan <= 1.0, "{per_scan} false reflectors per scan");
}

/// The TiM781S stood still for the whole 9.27 s capture (MANIFEST §2.3): one
/// stop spanning it, middle scan ≈ 70.
#[test]
fn tim781s_stationary_capture_is_one_stop() {
    let Some(dir) = realdata(TIM) else { return };
    let bag = read_bag(&dir, None).unwrap();
    let diffs: Vec<f64> = bag
        .scans
        .windows(2)
        .filter_map(|w| median_range_change(&w[0].1, &w[1].1))
        .collect();
    eprintln!(
        "TiM781S: median |Δrange| between consecutive scans {:.1} mm",
        median(diffs) * 1e3
    );
    let stops = detect_stops(&bag.scans, &StopParams::default());
    assert_eq!(stops.len(), 1, "{stops:?}");
    assert_eq!(
        (stops[0].first, stops[0].last, stops[0].middle),
        (0, 139, 69)
    );
}

#[test]
fn hokuyo_ros1_bag_is_a_clear_error() {
    let Some(p) = realdata("ros1/laser_scan_matcher_demo_hokuyo.bag") else {
        return;
    };
    let e = read_bag(&p, None).unwrap_err();
    assert!(matches!(e, BagError::Ros1Bag { .. }));
    assert!(e.to_string().contains("is a ROS 1 bag"), "{e}");
}

#[test]
fn hokuyo_sqlite3_bag_is_a_clear_error() {
    let Some(dir) = realdata("ros2/hokuyo_demo_sqlite3") else {
        return;
    };
    for p in [dir.clone(), dir.join("hokuyo_demo_sqlite3.db3")] {
        let e = read_bag(&p, None).unwrap_err().to_string();
        assert!(
            e.contains("sqlite3 storage is not supported") && e.contains("ros2 bag convert"),
            "{e}"
        );
    }
}

#[test]
fn truncated_copies_of_the_real_bag_fail_cleanly() {
    let Some(dir) = realdata(TIM) else { return };
    let bytes = std::fs::read(dir.join("tim781s_scan_mcap.mcap")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("cut.mcap");
    let mut last = 0;
    for k in 1..40 {
        let cut = bytes.len() * k / 40 + k;
        std::fs::write(&p, &bytes[..cut]).unwrap();
        match read_bag(&p, None) {
            // The error says how many messages came before the cut: the bag's
            // 140 scans are evenly spread over the file, so about 140·k/40
            // (measured within one of it at every cut), more at every cut.
            Err(BagError::Mcap { messages, .. }) => {
                let expected = 140.0 * k as f64 / 40.0;
                assert!(
                    (messages as f64 - expected).abs() <= 1.5 && messages > last,
                    "cut {k}/40: {messages} messages, expected about {expected}"
                );
                last = messages;
            }
            other => panic!("cut at {cut}: {other:?}"),
        }
    }
    // Flipped bytes: an error or (in float data, which no CRC covers when the
    // writer leaves chunk CRCs at 0) a full read, never a panic or abort.
    for k in 1..20 {
        let mut bad = bytes.clone();
        bad[bytes.len() * k / 20] ^= 0x5a;
        std::fs::write(&p, &bad).unwrap();
        if let Ok(b) = read_bag(&p, None) {
            assert_eq!(b.scans.len(), 140);
        }
    }
}

/// Odometry pose at `t`, linearly interpolated between ODOM records.
fn odom_at(log: &CarmenLog, t: f64) -> Option<Pose> {
    let o = &log.odometry;
    let k = o.partition_point(|r| r.stamp <= t);
    let (a, b) = (o.get(k.checked_sub(1)?)?, o.get(k)?);
    let s = ((t - a.stamp) / (b.stamp - a.stamp)).clamp(0.0, 1.0);
    let (pa, pb) = (a.pose, b.pose);
    let d = wrap_angle(pb.rotation.angle() - pa.rotation.angle());
    Some(plansight::geom::pose(
        pa.translation.x + s * (pb.translation.x - pa.translation.x),
        pa.translation.y + s * (pb.translation.y - pa.translation.y),
        pa.rotation.angle() + s * d,
    ))
}

fn points(s: &Scan, max_m: f64) -> Vec<Point> {
    s.points()
        .into_iter()
        .filter(|(i, _)| s.ranges[*i] <= max_m)
        .map(|(_, p)| p)
        .collect()
}

/// Scan-to-scan `all-kdt-icp` between consecutive scans of a corrected log
/// (every pair, no subsampling), compared with the relative motion of the
/// log's corrected poses.
///
/// - Prior: the raw odometry delta (ODOM interpolated at the two stamps). An
///   identity prior cannot work: consecutive scans of these logs are a median
///   0.7 m (intel) / 1.0 m (aces) and 22° / 11° apart (scans were logged after
///   motion), far beyond any pair gate.
/// - Points up to 20 m (1° beams are 35 cm apart there).
/// - Three runs of the same ICP with pair gates 1.0 → 0.3 → 0.1 m: the wide
///   gate absorbs the odometry error (p90: 0.23 m intel, 1 m aces), the narrow
///   one drops wrong pairs at the end.
///
/// Returns (pairs registered, failures, median translation error m, median
/// rotation error deg, median odometry-prior rotation error deg).
fn carmen_icp(name: &str) -> Option<(usize, usize, f64, f64, f64)> {
    let path = realdata(&format!("carmen/{name}"))?;
    let log = read_carmen(&path, &CarmenOptions::default()).unwrap();
    let (mut et, mut er, mut prior_r) = (Vec::new(), Vec::new(), Vec::new());
    let mut failed = 0;
    for w in log.scans.windows(2) {
        let truth = w[0].world_from_laser.inverse() * w[1].world_from_laser;
        let prior = match (odom_at(&log, w[0].stamp), odom_at(&log, w[1].stamp)) {
            (Some(a), Some(b)) => a.inverse() * b,
            _ => Pose::identity(),
        };
        prior_r.push(
            wrap_angle(prior.rotation.angle() - truth.rotation.angle())
                .abs()
                .to_degrees(),
        );
        let (src, dst) = (points(&w[1].scan, 20.0), points(&w[0].scan, 20.0));
        let mut est = Some(prior);
        for gate in [1.0, 0.3, 0.1] {
            let params = PointToPointParams {
                max_pair_distance_m: gate,
                max_iterations: 100,
                search: NeighbourSearch::KdTree,
                ..PointToPointParams::default()
            };
            est = est.and_then(|p| {
                register_points_to_points(&src, &dst, &p, &params)
                    .ok()
                    .map(|r| r.pose)
            });
        }
        match est {
            Some(p) => {
                et.push((p.translation.vector - truth.translation.vector).norm());
                er.push(
                    wrap_angle(p.rotation.angle() - truth.rotation.angle())
                        .abs()
                        .to_degrees(),
                );
            }
            None => failed += 1,
        }
    }
    Some((et.len(), failed, median(et), median(er), median(prior_r)))
}

/// The bound: the corrected poses are a SLAM solution, whose own relative
/// error on the Intel log is about 3 cm (Kümmerle et al. 2009, "On measuring
/// the accuracy of SLAM algorithms", graph mapping: 0.031 m per relation), so a
/// median disagreement of ≤ 4 cm and ≤ 0.5° is what agreement looks like; and
/// ICP must beat the odometry it starts from in rotation at least threefold.
#[test]
fn carmen_intel_and_aces_scan_to_scan_icp_matches_the_corrected_poses() {
    for name in ["intel-corrected.log.gz", "aces-corrected.log.gz"] {
        // A missing log skips that log only (a failure under PLANSIGHT_STRICT=1).
        let Some((n, failed, t, r, odo_r)) = carmen_icp(name) else {
            continue;
        };
        eprintln!(
            "{name}: {n} pairs ({failed} failed): median error {:.1} mm, {r:.3}° (odometry prior {odo_r:.2}°)",
            t * 1e3
        );
        assert!(
            n > 400 && failed * 20 < n,
            "{name}: {n} pairs, {failed} failed"
        );
        assert!(t <= 0.04 && r <= 0.5, "{name}: {t} m, {r}°");
        assert!(r * 3.0 <= odo_r, "{name}: ICP {r}° vs odometry {odo_r}°");
    }
}

#[test]
fn carmen_logs_parse_with_the_manifest_counts() {
    for (name, scans, odom) in [
        ("intel-corrected.log.gz", 910, 14541),
        ("aces-corrected.log.gz", 440, 7814),
    ] {
        let Some(p) = realdata(&format!("carmen/{name}")) else {
            continue;
        };
        let log = read_carmen(&p, &CarmenOptions::default()).unwrap();
        assert_eq!(
            (log.scans.len(), log.odometry.len()),
            (scans, odom),
            "{name}"
        );
        assert_eq!(log.skipped.get("NEFF"), Some(&scans), "{name}");
        assert!(
            log.scans
                .iter()
                .all(|s| s.scan.len() == 180 && s.kind == "FLASER")
        );
        // 180 beams: 1° steps from −90°.
        let a = &log.scans[0].scan.angles;
        assert!(
            (a[0] + 90f64.to_radians()).abs() < 1e-12
                && (a[179] - 89f64.to_radians()).abs() < 1e-12
        );
    }
}

#[test]
fn scans_command_lists_the_tim781s_topic() {
    let Some(dir) = realdata(TIM) else { return };
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plansight"))
        .arg("scans")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("/scan  [sensor_msgs/msg/LaserScan]  140 message(s), 15.0"),
        "{text}"
    );
    assert!(
        text.contains("811 beams, -135.000° .. 134.973° step 0.3333°"),
        "{text}"
    );
    let json = std::process::Command::new(env!("CARGO_BIN_EXE_plansight"))
        .args(["scans", "--json"])
        .arg(&dir)
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["topics"][0]["count"], 140);
    assert_eq!(v["topics"][0]["layout"]["beams"], 811);
}
