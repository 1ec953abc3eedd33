//! Unit tests of the CARMEN reader on hand-written lines.

use super::*;
use approx::assert_relative_eq;
use std::io::Write;

const LOG: &str = "\
# message formats defined: PARAM SYNC ODOM FLASER
PARAM robot_frontlaser_offset 0.0 nohost 0
ODOM 1 2 0.5 0.3 0.1 0 10.5 host 10.5
FLASER 3 1.0 50.0 2.5 1.0 2.0 0.1 1.1 2.1 0.2 11.0 host 11.0
NEFF 12.3 host 11.0
FLASER 4 1.0 2.0 3.0 4.0 0 0 0 0 0 0 12.0 host 12.0
ROBOTLASER1 0 -1.5 3.0 1.5 8.0 0.01 0 3 1.0 8.0 2.0 3 10 20 30 0.1 0.2 0.3 0.4 0.5 0.6 0 0 0 0 0 13.0 host 13.0
";

fn parse(text: &str, opts: &CarmenOptions) -> Result<CarmenLog, BagError> {
    parse_carmen(
        Box::new(std::io::Cursor::new(text.as_bytes().to_vec())),
        Path::new("t.log"),
        opts,
    )
}

#[test]
fn flaser_robotlaser_odom_and_skips() {
    let log = parse(LOG, &CarmenOptions::default()).unwrap();
    assert_eq!(log.scans.len(), 3);
    assert_eq!(log.odometry.len(), 1);
    assert_eq!(log.skipped.get("NEFF"), Some(&1));
    assert_eq!(log.params.len(), 1);
    // No PARAM max: the largest FLASER reading (50) is the no-return value.
    assert_eq!(log.flaser_max_range_m, Some(50.0));
    let f = &log.scans[0];
    assert_eq!((f.kind, f.line, f.stamp), ("FLASER", 4, 11.0));
    assert!(f.scan.ranges[1].is_nan());
    assert_eq!(f.scan.ranges[0], 1.0);
    // Odd count: both ends included, step 90°.
    assert_relative_eq!(f.scan.angles[0], -std::f64::consts::FRAC_PI_2);
    assert_relative_eq!(f.scan.angles[2], std::f64::consts::FRAC_PI_2);
    assert_relative_eq!(f.world_from_laser.translation.x, 1.0);
    assert_relative_eq!(f.world_from_laser.rotation.angle(), 0.1, epsilon = 1e-12);
    assert_relative_eq!(f.world_from_robot.translation.y, 2.1);
    // Even count: step 180/n.
    assert_relative_eq!(log.scans[1].scan.angles[3], 45f64.to_radians());
    // ROBOTLASER1: own layout, own max range, remissions as intensities.
    let r = &log.scans[2];
    assert_eq!(r.kind, "ROBOTLASER1");
    assert_relative_eq!(r.scan.angles[2], 1.5);
    assert!(r.scan.ranges[1].is_nan());
    assert_eq!(r.scan.intensities, vec![10.0, 20.0, 30.0]);
    assert_relative_eq!(r.world_from_robot.translation.x, 0.4);
    assert_eq!(r.stamp, 13.0);
    let o = log.odometry[0];
    assert_eq!((o.stamp, o.tv, o.rv), (10.5, 0.3, 0.1));
}

#[test]
fn param_and_option_override_the_max_range() {
    let with_param = format!("PARAM robot_front_laser_max 2.0 h 0\n{LOG}");
    let log = parse(&with_param, &CarmenOptions::default()).unwrap();
    assert_eq!(log.flaser_max_range_m, Some(2.0));
    assert!(log.scans[0].scan.ranges[2].is_nan()); // 2.5 >= 2
    let log = parse(
        LOG,
        &CarmenOptions {
            max_range_m: Some(100.0),
        },
    )
    .unwrap();
    assert_eq!(log.scans[0].scan.ranges[1], 50.0);
    assert_eq!(log.scans[2].scan.ranges[1], 8.0);
}

#[test]
fn malformed_lines_name_file_and_line() {
    let cases = [
        ("FLASER 3 1 2\n", "needs 14 fields"),
        ("ODOM 1 2\n", "ODOM needs 10"),
        (
            "FLASER 1 x 0 0 0 0 0 0 1 h 1\n",
            "`reading 0` is not a number",
        ),
        ("FLASER -1 0\n", "`num_readings` is not a count"),
        (
            "ROBOTLASER1 0 0 3 1 8 0 0 2 1 2 1 5 0 0 0 0 0 0 0 0 0 0 0 1 h 1\n",
            "2 readings but 1 remissions",
        ),
        (
            "ROBOTLASER1 0 0 3 1 8 0 0 99999999999 1\n",
            "declares 99999999999 values",
        ),
    ];
    for (text, want) in cases {
        let e = parse(&format!("# c\n{text}"), &CarmenOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("t.log:2: "), "{e}");
        assert!(e.contains(want), "{e} should contain {want}");
    }
    let e = parse("FLASER 1 \u{0}\u{ff}", &CarmenOptions::default()).unwrap_err();
    assert!(e.to_string().contains("t.log:1"));
}

#[test]
fn gzipped_and_plain_files_read_alike() {
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("a.log");
    std::fs::write(&plain, LOG).unwrap();
    let gz = dir.path().join("a.log.gz");
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(LOG.as_bytes()).unwrap();
    std::fs::write(&gz, enc.finish().unwrap()).unwrap();
    let a = read_carmen(&plain, &CarmenOptions::default()).unwrap();
    let b = read_carmen(&gz, &CarmenOptions::default()).unwrap();
    assert_eq!(a.scans.len(), 3);
    // NaN != NaN: compare the printed scans.
    assert_eq!(
        format!("{:?}", a.timed_scans()),
        format!("{:?}", b.timed_scans())
    );
    // A gzip stream cut short is an I/O error, not a panic.
    let bytes = std::fs::read(&gz).unwrap();
    std::fs::write(&gz, &bytes[..bytes.len() / 2]).unwrap();
    assert!(matches!(
        read_carmen(&gz, &CarmenOptions::default()),
        Err(BagError::Io { .. })
    ));
}
