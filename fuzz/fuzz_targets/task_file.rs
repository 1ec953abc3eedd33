//! Task-file parsing and validation against a fixed drawing (the seed site),
//! then the scenes of the first and last task. The drawing is read once per
//! set of import options, not once per input, so the fuzzer spends its time
//! in the task-file code.
#![no_main]

use libfuzzer_sys::fuzz_target;
use plansight::plan::{ImportOptions, SitePlan};
use plansight::sequence::{Project, SequenceErrorKind};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;

const PLAN: &[u8] = include_bytes!("../../plans/seed-site.dxf");

/// Drawings already read, by `format!("{opts:?}")`; cleared when it grows.
static PLANS: Mutex<Option<HashMap<String, SitePlan>>> = Mutex::new(None);

fn plan_for(path: &Path, opts: &ImportOptions) -> Result<SitePlan, SequenceErrorKind> {
    let key = format!("{opts:?}");
    let mut cache = PLANS.lock().unwrap();
    let cache = cache.get_or_insert_with(HashMap::new);
    if let Some(p) = cache.get(&key) {
        return Ok(p.clone());
    }
    if cache.len() >= 64 {
        cache.clear();
    }
    let plan = SitePlan::from_bytes(path, PLAN, opts).map_err(SequenceErrorKind::Plan)?;
    cache.insert(key, plan.clone());
    Ok(plan)
}

fuzz_target!(|data: &[u8]| {
    // `Project::load` refuses non-UTF-8 files before parsing.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("/fuzz/tasks/site.toml");
    if let Ok(p) = Project::from_toml_with_plan(path, text, plan_for) {
        let _ = p.scene_at(0);
        let _ = p.scene_at(p.tasks.len());
    }
});
