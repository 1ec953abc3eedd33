//! An error's cause is printed once: the CLI prints the chain (`{:#}`) and no
//! error's message repeats its source (issue 22).

use std::path::Path;
use std::process::Command;

/// Runs plansight in `dir` and returns its stderr, checking exit code 2.
fn fails(dir: &Path, args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_plansight"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(out.stdout.is_empty(), "{args:?}");
    stderr
}

#[test]
fn a_missing_file_names_the_os_error_once() {
    let dir = tempfile::tempdir().unwrap();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tasks = repo.join("tasks/seed-site.toml");
    let tasks = tasks.to_str().unwrap();
    // The OS's wording, whatever the platform says for ENOENT.
    let enoent = std::io::Error::from_raw_os_error(2).to_string();
    let cases: &[(&[&str], &str)] = &[
        (
            &["inspect", "missing.dxf"],
            "cannot read drawing missing.dxf: ",
        ),
        (
            &["plan", "missing.toml"],
            "missing.toml: cannot read task file: ",
        ),
        (
            &["predict", "missing.toml"],
            "missing.toml: cannot read task file: ",
        ),
        (
            &["check", "missing.toml"],
            "missing.toml: cannot read task file: ",
        ),
        (
            &["run", "missing.toml", "--out", "out"],
            "missing.toml: cannot read task file: ",
        ),
        (
            &["locate", tasks, "--task", "b", "--scan", "missing.csv"],
            "missing.csv: ",
        ),
        (
            &["icp", "missing.csv", "--init", "0,0,0"],
            "cannot read missing.csv: ",
        ),
        (&["scans", "missing.mcap"], "cannot read missing.mcap: "),
        (
            &["run", tasks, "--bag", "missing.mcap", "--out", "out"],
            "cannot read missing.mcap: ",
        ),
    ];
    for (args, context) in cases {
        let stderr = fails(dir.path(), args);
        assert_eq!(stderr.matches(&enoent).count(), 1, "{args:?}: {stderr}");
        assert_eq!(stderr.matches("(os error").count(), 1, "{args:?}: {stderr}");
        assert_eq!(
            stderr,
            format!("plansight: error: {context}{enoent}\n"),
            "{args:?}"
        );
    }
}
