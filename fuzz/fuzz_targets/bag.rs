//! rosbag2 input: the bytes as one MCAP file (streamed, as `read_bag` reads a
//! `.mcap`) and as one CDR `LaserScan` and one CDR `Odometry` message. Errors
//! are fine; panics, hangs and large allocations are not.
#![no_main]

use libfuzzer_sys::fuzz_target;
use plansight::lidar::bag::{
    OdomSample, decode_laser_scan, decode_odometry, read_mcap_reader, scan_from_msg,
};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = read_mcap_reader(Path::new("fuzz.mcap"), data, None);
    if let Ok(msg) = decode_laser_scan(data) {
        let _ = scan_from_msg(&msg, 0.0);
    }
    if let Ok(msg) = decode_odometry(data) {
        let _ = OdomSample::from_msg(&msg, 0.0);
    }
});
