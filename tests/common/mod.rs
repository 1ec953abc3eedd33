//! What the tests need from outside the crate — the real data in
//! `../shared/realdata/` and a headless browser — and what they do without it.
//!
//! Without `PLANSIGHT_STRICT=1` a test that lacks either skips, printing the
//! reason. With it (`.ci/run` sets it) the lack is a failure that names what is
//! missing: CI must not pass a test it never ran.
//!
//! `PLANSIGHT_REALDATA=DIR` points the tests at another copy of the real data
//! (the default is `../shared/realdata` beside the crate).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// Whether `PLANSIGHT_STRICT=1` is set.
pub fn strict() -> bool {
    std::env::var("PLANSIGHT_STRICT").is_ok_and(|v| v == "1")
}

/// A test cannot run: under strict mode a failure, else a printed skip.
pub fn skip(reason: &str) {
    assert!(
        !strict(),
        "PLANSIGHT_STRICT=1 and {reason}: the test cannot run"
    );
    eprintln!("skipped: {reason}");
}

/// The real-data folder.
pub fn realdata_root() -> PathBuf {
    match std::env::var_os("PLANSIGHT_REALDATA") {
        Some(dir) => PathBuf::from(dir),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata"),
    }
}

/// `<realdata>/<rel>` when it exists, else [`skip`] (a failure under strict mode).
pub fn realdata(rel: &str) -> Option<PathBuf> {
    let p = realdata_root().join(rel);
    if p.exists() {
        Some(p)
    } else {
        skip(&format!("{} is absent", p.display()));
        None
    }
}

/// A headless Chromium that answers `--version`, else [`skip`] (a failure under
/// strict mode).
pub fn chromium() -> Option<&'static str> {
    let found = ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|c| {
            Command::new(c)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        });
    if found.is_none() {
        skip("no chromium on this machine (.ci/run installs Debian's chromium)");
    }
    found
}
