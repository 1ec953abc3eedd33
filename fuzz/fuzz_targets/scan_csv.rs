//! Scan CSV parsing: any input is a `Scan` or a `ScanFileError`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use plansight::lidar::parse_scan_csv_bytes;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(scan) = parse_scan_csv_bytes(Path::new("fuzz.csv"), data) {
        // What the pipeline does first with a scan read from disk.
        let _ = scan.returns();
    }
});
