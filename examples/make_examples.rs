//! Regenerates the shipped example sites: `plans/seed-site.dxf`,
//! `plans/demo-floor.dxf`, `plans/hidden-corner.dxf` and their
//! `tasks/*.toml` (the hidden corner is built to fail `plansight check`).
//!
//! ```text
//! cargo run --example make_examples
//! ```
//!
//! The output is deterministic (fixed DXF time stamps and GUIDs, handles in
//! write order); `tests/examples_files.rs` checks the committed files equal it.

mod sites;

use std::path::Path;
use std::process::ExitCode;

fn main() -> ExitCode {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    match sites::generate(root) {
        Ok(files) => {
            for f in files {
                println!("wrote {}", f.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("make_examples: {e}");
            ExitCode::from(2)
        }
    }
}
