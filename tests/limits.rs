//! Input-size limits of the readers (issue #9, part 2): a large valid drawing
//! loads in bounded time, a 1 GB garbage file is refused quickly by every
//! reader without being read (the files are sparse: no disk cost), and a
//! 10,000-task sequence loads, summarises and predicts in bounded time.

use plansight::lidar::bag::{BagError, read_bag};
use plansight::lidar::{ScanFileError, read_scan_csv};
use plansight::plan::{ImportOptions, PlanError, SitePlan};
use plansight::sequence::Project;
use plansight::visibility::{self, SceneCaster};
use std::fmt::Write as _;
use std::fs::File;
use std::io::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};

const GIB: u64 = 1 << 30;

/// A sparse file of `len` bytes starting with `head`.
fn sparse(path: &Path, head: &[u8], len: u64) {
    let mut f = File::create(path).unwrap();
    f.write_all(head).unwrap();
    f.set_len(len).unwrap();
}

/// Asserts `f` returns within `limit` (the readers must refuse before reading).
fn quickly<T>(limit: Duration, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let out = f();
    assert!(t.elapsed() < limit, "took {:?}", t.elapsed());
    out
}

/// An R12-style drawing: `walls` half-metre LINEs on a grid on layer WALLS
/// (handles [`wall_handle`]) and four reflector CIRCLEs (A1..A4) at the
/// corners of a 100 m square.
fn drawing(walls: usize) -> String {
    let mut s = String::with_capacity(walls * 80 + 1024);
    s.push_str("0\nSECTION\n2\nHEADER\n9\n$INSUNITS\n70\n6\n0\nENDSEC\n0\nSECTION\n2\nENTITIES\n");
    for (i, (x, y)) in [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)]
        .into_iter()
        .enumerate()
    {
        let _ = write!(
            s,
            "0\nCIRCLE\n5\nA{}\n8\nREFLECTORS\n10\n{x}\n20\n{y}\n30\n0\n40\n0.05\n",
            i + 1
        );
    }
    for i in 0..walls {
        let (x, y) = (1.0 + (i % 98) as f64, 1.0 + (i / 98 % 98) as f64);
        let _ = write!(
            s,
            "0\nLINE\n5\n{}\n8\nWALLS\n10\n{x}\n20\n{y}\n11\n{x}\n21\n{}\n",
            wall_handle(i),
            y + 0.5
        );
    }
    s.push_str("0\nENDSEC\n0\nEOF\n");
    s
}

/// DXF handles are hex: wall `i` is `1000 + i` in hex.
fn wall_handle(i: usize) -> String {
    format!("{:X}", 0x1000 + i)
}

// ---- DXF ---------------------------------------------------------------------

#[test]
fn dxf_of_100k_lines_loads_in_bounded_time() {
    // 100k LINEs is a 5 MB file; the default limit (64 MiB) allows ten times
    // this. The 50 MB case (930k LINEs) is measured by hand: see README.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.dxf");
    let text = drawing(100_000);
    assert!(text.len() > 4_500_000, "{}", text.len());
    std::fs::write(&path, &text).unwrap();
    let plan = quickly(Duration::from_secs(20), || {
        SitePlan::load(&path, &ImportOptions::default()).unwrap()
    });
    assert_eq!(plan.walls.len(), 100_000);
    assert_eq!(plan.reflectors.len(), 4);
}

#[test]
fn dxf_of_1_gb_is_refused_before_reading_with_the_limit_and_override_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.dxf");
    sparse(&path, b"0\nSECTION\n2\nENTITIES\n", GIB);
    let e = quickly(Duration::from_secs(1), || {
        SitePlan::load(&path, &ImportOptions::default()).unwrap_err()
    });
    match &e {
        PlanError::TooLarge { size, limit, .. } => {
            assert_eq!(*size, GIB);
            assert_eq!(*limit, 64 << 20);
        }
        other => panic!("expected TooLarge, got {other}"),
    }
    let msg = e.to_string();
    assert!(msg.contains("huge.dxf"), "{msg}");
    assert!(msg.contains("67108864-byte limit"), "{msg}");
    assert!(msg.contains("PLANSIGHT_MAX_DXF_MB"), "{msg}");
}

#[test]
fn dxf_size_limit_is_exact_and_in_memory_import_applies_it_too() {
    let limit = 64usize << 20;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("edge.dxf");
    // One byte over: refused. At the limit: read, then refused for what it is.
    sparse(&path, b"", limit as u64 + 1);
    let e = SitePlan::load(&path, &ImportOptions::default()).unwrap_err();
    assert!(matches!(e, PlanError::TooLarge { .. }), "{e}");
    sparse(&path, b"", limit as u64);
    let e = SitePlan::load(&path, &ImportOptions::default()).unwrap_err();
    assert!(matches!(e, PlanError::Empty { .. }), "{e}");
    let bytes = vec![b' '; limit + 1];
    let e = SitePlan::from_bytes("mem.dxf", &bytes, &ImportOptions::default()).unwrap_err();
    assert!(matches!(e, PlanError::TooLarge { .. }), "{e}");
}

#[test]
fn dxf_limit_override_is_read_from_the_environment() {
    // Through the binary, so the variable is set for that process only.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plan.dxf");
    let text = drawing(30_000); // ~1.7 MB
    assert!(text.len() > 1 << 20);
    std::fs::write(&path, &text).unwrap();
    let inspect = |limit_mb: Option<&str>| {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_plansight"));
        cmd.arg("inspect").arg(&path);
        match limit_mb {
            Some(v) => cmd.env("PLANSIGHT_MAX_DXF_MB", v),
            None => cmd.env_remove("PLANSIGHT_MAX_DXF_MB"),
        };
        cmd.output().unwrap()
    };
    let refused = inspect(Some("1"));
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("1048576-byte limit"), "{err}");
    assert!(inspect(None).status.success());
    assert!(inspect(Some("2")).status.success());
}

// ---- task file -----------------------------------------------------------------

#[test]
fn task_file_of_1_gb_is_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.toml");
    sparse(&path, b"[plan]\nfile = \"x.dxf\"\n", GIB);
    let e = quickly(Duration::from_secs(1), || Project::load(&path).unwrap_err());
    let msg = e.to_string();
    assert!(msg.contains("huge.toml"), "{msg}");
    assert!(msg.contains("16777216 bytes are refused"), "{msg}");
}

/// A task file of `n` tasks over `drawing(walls)`: task k stands at a pose on
/// the grid between the walls and builds wall k / (n / walls) when that is new.
fn task_file(n: usize, walls: usize) -> String {
    let mut s = String::with_capacity(n * 96 + 256);
    s.push_str("[plan]\nfile = \"site.dxf\"\n\n[layers]\nwalls = [\"WALLS\"]\nreflectors = [\"REFLECTORS\"]\n\n");
    let per_wall = n / walls;
    for k in 0..n {
        let (x, y) = (1.5 + (k % 97) as f64, 1.25 + (k / 97 % 97) as f64);
        let _ = write!(
            s,
            "[[task]]\nid = \"T{k}\"\npose = {{ x = {x}, y = {y}, heading_deg = {} }}\n",
            k % 360
        );
        if k % per_wall == 0 && k / per_wall < walls {
            let _ = writeln!(s, "build = [\"{}\"]", wall_handle(k / per_wall));
        }
        s.push('\n');
    }
    s
}

#[test]
fn ten_thousand_tasks_load_summarise_and_predict_in_bounded_time() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("site.dxf"), drawing(2_000)).unwrap();
    let path = dir.path().join("tasks.toml");
    std::fs::write(&path, task_file(10_000, 2_000)).unwrap();

    let project = quickly(Duration::from_secs(10), || Project::load(&path).unwrap());
    assert_eq!(project.tasks.len(), 10_000);
    assert_eq!(project.task_index("T9999"), Some(9_999));
    assert_eq!(project.standing_at(10_000).len(), 2_000);

    let summary = quickly(Duration::from_secs(10), || project.summary());
    assert_eq!(summary.tasks.len(), 10_000);
    assert!(summary.never_built.is_empty());
    assert_eq!(summary.tasks[9_999].standing, 2_000);

    // Prediction for every 100th task (the full `plansight predict` run over
    // all 10,000 is measured by hand: see README).
    let t = Instant::now();
    for k in (0..10_000).step_by(100) {
        let scene = project.scene_at(k);
        let caster = SceneCaster::new(&scene);
        let p = visibility::predict(&scene, &caster, &project.tasks[k].planned, &project.lidar);
        // Every reflector is accounted for (seen or why not), every beam cast.
        assert_eq!(p.reflectors.len(), 4);
        assert_eq!(p.beams, project.lidar.beam_count());
    }
    assert!(t.elapsed() < Duration::from_secs(15), "{:?}", t.elapsed());
}

// ---- CSV scans -----------------------------------------------------------------

#[test]
fn scan_csv_of_1_gb_is_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.csv");
    sparse(&path, b"angle,range,intensity\n0,1,1\n", GIB);
    let e = quickly(Duration::from_secs(1), || read_scan_csv(&path).unwrap_err());
    assert!(
        matches!(e, ScanFileError::TooLarge { size: GIB, limit, .. } if limit == 16 << 20),
        "{e}"
    );
    assert!(e.to_string().contains("huge.csv"), "{e}");
    assert!(e.to_string().contains("limit 16777216"), "{e}");
}

// ---- MCAP bags -------------------------------------------------------------------

#[test]
fn bag_of_1_gb_zeros_is_an_unknown_format_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.mcap");
    sparse(&path, b"", GIB);
    let e = quickly(Duration::from_secs(1), || {
        read_bag(&path, None).unwrap_err()
    });
    assert!(matches!(e, BagError::UnknownFormat { .. }), "{e}");
    assert!(e.to_string().contains("huge.mcap"), "{e}");
}

#[test]
fn bag_of_1_gb_garbage_after_the_mcap_magic_fails_at_the_first_record() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.mcap");
    // The magic, then a record claiming 2^60 bytes, then (sparse) zeros.
    let mut head = b"\x89MCAP0\r\n".to_vec();
    head.push(0x01);
    head.extend_from_slice(&(1u64 << 60).to_le_bytes());
    sparse(&path, &head, GIB);
    let e = quickly(Duration::from_secs(2), || {
        read_bag(&path, None).unwrap_err()
    });
    assert!(matches!(e, BagError::Mcap { messages: 0, .. }), "{e}");
    assert!(e.to_string().contains("huge.mcap"), "{e}");
}

#[test]
fn bag_of_1_gb_zeros_after_the_mcap_magic_fails_fast() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("zeros.mcap");
    sparse(&path, b"\x89MCAP0\r\n", GIB);
    let e = quickly(Duration::from_secs(2), || {
        read_bag(&path, None).unwrap_err()
    });
    assert!(
        matches!(&e, BagError::BadRecord { messages: 0, what, .. } if what.contains("opcode 0x00")),
        "{e}"
    );
    assert!(e.to_string().contains("zeros.mcap"), "{e}");
}
