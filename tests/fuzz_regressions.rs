//! Inputs the fuzz targets (`fuzz/`, README "Fuzzing") found, each fixed in
//! the library and kept here so it stays fixed. Also the seed corpus, replayed
//! through the same entry points with known answers.

use plansight::lidar::bag::{BagError, decode_laser_scan, read_mcap_reader};
use plansight::lidar::parse_scan_csv_bytes;
use plansight::plan::{ImportOptions, SitePlan};
use std::path::Path;

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// An MCAP record: opcode, u64 length, body.
fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut r = vec![op];
    r.extend_from_slice(&(body.len() as u64).to_le_bytes());
    r.extend_from_slice(body);
    r
}

/// An MCAP string: u32 length, bytes.
fn string(s: &str) -> Vec<u8> {
    let mut r = (s.len() as u32).to_le_bytes().to_vec();
    r.extend_from_slice(s.as_bytes());
    r
}

fn schema(id: u16, name: &str) -> Vec<u8> {
    let mut b = id.to_le_bytes().to_vec();
    b.extend(string(name));
    b.extend(string("ros2msg"));
    b.extend(string("# s"));
    record(0x03, &b)
}

fn channel(id: u16, schema_id: u16, topic: &str) -> Vec<u8> {
    let mut b = id.to_le_bytes().to_vec();
    b.extend_from_slice(&schema_id.to_le_bytes());
    b.extend(string(topic));
    b.extend(string("cdr"));
    b.extend_from_slice(&0u32.to_le_bytes());
    record(0x04, &b)
}

fn message(channel_id: u16, t_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut b = channel_id.to_le_bytes().to_vec();
    b.extend_from_slice(&0u32.to_le_bytes());
    b.extend_from_slice(&t_ns.to_le_bytes());
    b.extend_from_slice(&t_ns.to_le_bytes());
    b.extend_from_slice(payload);
    record(0x05, &b)
}

/// A whole unchunked MCAP file of these records.
fn mcap(records: &[Vec<u8>]) -> Vec<u8> {
    let mut f = MAGIC.to_vec();
    f.extend(record(0x01, &[string("ros2"), string("test")].concat()));
    for r in records {
        f.extend_from_slice(r);
    }
    f.extend(record(0x0F, &0u32.to_le_bytes()));
    f.extend(record(0x02, &[0u8; 20]));
    f.extend_from_slice(MAGIC);
    f
}

fn bad_record(bytes: &[u8]) -> (usize, String) {
    match read_mcap_reader(Path::new("t.mcap"), bytes, None) {
        Err(BagError::BadRecord { messages, what, .. }) => (messages, what),
        other => panic!("expected BadRecord, got {other:?}"),
    }
}

const SCAN_LE: &[u8] = include_bytes!("../fuzz/corpus/bag/scan_le.cdr");

// ---- fuzz target `bag` ---------------------------------------------------------

#[test]
fn mcap_schema_string_claiming_4_gb_is_an_error_without_allocating() {
    // Found by `bag` after 312 runs: the encoding string of the schema record
    // claims 0xFFFE0007 bytes in a 49-byte record, and the `mcap` crate's
    // record parser reserved that much before checking (libFuzzer: malloc(4294836231)).
    let found = include_bytes!("fixtures/fuzz/bag-schema-string-4gb.mcap");
    let (messages, what) = bad_record(found);
    assert_eq!(messages, 0);
    assert!(what.contains("schema record"), "{what}");
    // The same fault made by hand, at the edge: one byte more than the record holds.
    let mut body = 1u16.to_le_bytes().to_vec();
    body.extend(string("sensor_msgs/msg/LaserScan"));
    body.extend_from_slice(&4u32.to_le_bytes());
    body.extend_from_slice(b"ros");
    let (_, what) = bad_record(&mcap(&[record(0x03, &body)]));
    assert!(
        what.contains("schema record of 38 bytes has a field of 4 bytes at offset 35"),
        "{what}"
    );
}

#[test]
fn mcap_channel_and_message_records_are_checked_like_schemas() {
    let scan = schema(1, "sensor_msgs/msg/LaserScan");
    // Channel whose metadata map claims 4 GB.
    let mut body = [1u16.to_le_bytes(), 1u16.to_le_bytes()].concat();
    body.extend(string("/scan"));
    body.extend(string("cdr"));
    body.extend_from_slice(&u32::MAX.to_le_bytes());
    let (_, what) = bad_record(&mcap(&[scan.clone(), record(0x04, &body)]));
    assert!(what.starts_with("channel record"), "{what}");
    // Message cut inside its header.
    let (_, what) = bad_record(&mcap(&[
        scan.clone(),
        channel(1, 1, "/scan"),
        record(0x05, &[1, 0, 0]),
    ]));
    assert!(what.starts_with("message record"), "{what}");
    // Unknown channel and schema ids, a redefinition, the reserved schema id 0.
    let (n, what) = bad_record(&mcap(&[
        scan.clone(),
        channel(1, 1, "/scan"),
        message(1, 1, SCAN_LE),
        message(7, 2, SCAN_LE),
    ]));
    assert_eq!(
        (n, what.as_str()),
        (1, "message 0 refers to unknown channel 7")
    );
    let (_, what) = bad_record(&mcap(&[channel(1, 9, "/scan")]));
    assert_eq!(what, "channel `/scan` refers to unknown schema 9");
    let (_, what) = bad_record(&mcap(&[scan.clone(), schema(1, "other")]));
    assert_eq!(what, "schema 1 is defined twice, differently");
    let (_, what) = bad_record(&mcap(&[schema(0, "x")]));
    assert!(what.contains("reserved id 0"), "{what}");
}

#[test]
fn mcap_hand_decoded_records_still_read_a_bag() {
    // Repeated identical definitions (as in the summary section) are fine.
    let scan = schema(1, "sensor_msgs/msg/LaserScan");
    let bytes = mcap(&[
        scan.clone(),
        channel(1, 1, "/scan"),
        schema(2, "std_msgs/msg/String"),
        channel(2, 2, "/chatter"),
        message(1, 2_000_000_000, SCAN_LE),
        message(2, 2_500_000_000, b"\0\x01\0\0"),
        message(1, 3_000_000_000, SCAN_LE),
        scan,
        channel(1, 1, "/scan"),
    ]);
    let bag = read_mcap_reader(Path::new("t.mcap"), bytes.as_slice(), None).unwrap();
    assert_eq!(bag.topic, "/scan");
    assert_eq!(bag.scans.len(), 2);
    // The seed's header stamp is 10 s; its 4 beams keep 2 returns in 0.05..20 m (0.01 and 25 are out).
    assert_eq!(bag.scans[0].0, 10.0);
    assert_eq!(bag.scans[0].1.returns(), 2);
    let chatter = bag.topics.iter().find(|t| t.topic == "/chatter").unwrap();
    assert_eq!(chatter.count, 1);
}

// ---- the seed corpus, replayed -------------------------------------------------

#[test]
fn seed_corpus_gives_known_answers() {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/corpus"));
    let min = std::fs::read(dir.join("dxf_import/min.dxf")).unwrap();
    let plan = SitePlan::from_bytes("min.dxf", &min, &ImportOptions::default()).unwrap();
    assert_eq!((plan.walls.len(), plan.reflectors.len()), (1, 1));

    let csv = std::fs::read(dir.join("scan_csv/basic.csv")).unwrap();
    let scan = parse_scan_csv_bytes(Path::new("basic.csv"), &csv);
    // `0x10` is not a number: the seed exercises the error path on its last row.
    let e = scan.unwrap_err().to_string();
    assert_eq!(e, "basic.csv:8: intensity `0x10` is not a number");

    let m = decode_laser_scan(SCAN_LE).unwrap();
    assert_eq!(
        (m.sec, m.frame_id.as_str(), m.ranges.len()),
        (10, "laser", 4)
    );
    for name in ["unchunked.mcap", "chunked.mcap"] {
        let bytes = std::fs::read(dir.join("bag").join(name)).unwrap();
        let bag = read_mcap_reader(Path::new(name), bytes.as_slice(), None).unwrap();
        assert_eq!(bag.topic, "/scan", "{name}");
        assert!(!bag.scans.is_empty(), "{name}");
    }
}

#[test]
fn mcap_chunk_record_longer_than_its_chunk_is_an_error_not_a_panic() {
    // Found by `bag` after 6,644 runs (once the 4 GB schema was fixed): an
    // uncompressed chunk declares fewer record bytes than its inner record
    // holds, and the `mcap` crate's reader underflows `compressed_remaining`
    // (a panic with overflow checks, as in tests and debug builds; wrapped
    // and mis-framed in release, where the file then fails as truncated).
    let found = include_bytes!("fixtures/fuzz/bag-chunk-record-overruns-chunk.mcap");
    let e = read_mcap_reader(Path::new("t.mcap"), found.as_slice(), None).unwrap_err();
    if cfg!(debug_assertions) {
        assert!(
            matches!(&e, BagError::ReaderPanicked { messages: 0, message, .. } if message.contains("overflow")),
            "{e}"
        );
    }
    assert!(e.to_string().starts_with("t.mcap: "), "{e}");
}
