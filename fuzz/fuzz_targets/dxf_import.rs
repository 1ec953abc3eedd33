//! DXF import from bytes: any input is a `SitePlan` or a `PlanError`, never a
//! panic, hang or runaway allocation.
#![no_main]

use libfuzzer_sys::fuzz_target;
use plansight::plan::{ImportOptions, SitePlan};

fuzz_target!(|data: &[u8]| {
    let _ = SitePlan::from_bytes("fuzz.dxf", data, &ImportOptions::default());
});
