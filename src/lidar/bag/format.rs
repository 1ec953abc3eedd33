//! What a scan file is, from its first bytes (never from its name), and where a
//! rosbag2 directory keeps its MCAP files.

use super::BagError;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The kinds of scan file a path can hold.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ScanFormat {
    /// rosbag2 MCAP: the `.mcap` files to read, in order (a bag directory may
    /// be split into several).
    Mcap(Vec<PathBuf>),
    /// A CARMEN log, plain text or gzipped.
    Carmen,
}

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const ROS1_MAGIC: &[u8] = b"#ROSBAG V";
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";
const GZIP_MAGIC: &[u8] = &[0x1f, 0x8b];
/// Message names that start a CARMEN line.
const CARMEN_WORDS: [&str; 8] = [
    "FLASER",
    "RLASER",
    "ROBOTLASER1",
    "ROBOTLASER2",
    "ODOM",
    "PARAM",
    "SYNC",
    "TRUEPOS",
];

/// Tells a rosbag2 MCAP bag (its directory or the `.mcap` file) from a CARMEN
/// log, and gives clear errors for ROS 1 bags, sqlite3 bags and anything else.
pub fn detect_format(path: &Path) -> Result<ScanFormat, BagError> {
    let meta = std::fs::metadata(path).map_err(|e| BagError::io(path, e))?;
    if meta.is_dir() {
        return bag_directory(path).map(ScanFormat::Mcap);
    }
    let head = read_head(path, 512)?;
    if head.starts_with(MCAP_MAGIC) {
        return Ok(ScanFormat::Mcap(vec![path.to_path_buf()]));
    }
    if head.starts_with(ROS1_MAGIC) {
        return Err(BagError::Ros1Bag {
            path: path.to_path_buf(),
        });
    }
    if head.starts_with(SQLITE_MAGIC) {
        return Err(BagError::Sqlite {
            path: path.to_path_buf(),
        });
    }
    if head.starts_with(GZIP_MAGIC) || looks_like_carmen(&head) {
        return Ok(ScanFormat::Carmen);
    }
    Err(BagError::UnknownFormat {
        path: path.to_path_buf(),
        what: describe_head(&head),
    })
}

fn read_head(path: &Path, n: u64) -> Result<Vec<u8>, BagError> {
    let mut head = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(n).read_to_end(&mut head))
        .map_err(|e| BagError::io(path, e))?;
    Ok(head)
}

/// A text file whose first non-comment line starts with a CARMEN message name.
fn looks_like_carmen(head: &[u8]) -> bool {
    let text = String::from_utf8_lossy(head);
    text.lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .and_then(|l| l.split_whitespace().next())
        .is_some_and(|w| CARMEN_WORDS.contains(&w))
}

fn describe_head(head: &[u8]) -> String {
    if head.is_empty() {
        return "the file is empty".into();
    }
    let shown: Vec<String> = head.iter().take(8).map(|b| format!("{b:02x}")).collect();
    format!("it starts with bytes {}", shown.join(" "))
}

/// The `.mcap` files of a rosbag2 directory: those listed under
/// `relative_file_paths` in `metadata.yaml`, else every `*.mcap` by name.
fn bag_directory(dir: &Path) -> Result<Vec<PathBuf>, BagError> {
    let meta = dir.join("metadata.yaml");
    let mut listed = Vec::new();
    if let Ok(text) = std::fs::read_to_string(&meta) {
        let storage = yaml_scalar(&text, "storage_identifier");
        if storage.as_deref() == Some("sqlite3") {
            return Err(BagError::Sqlite {
                path: dir.to_path_buf(),
            });
        }
        listed = yaml_list(&text, "relative_file_paths");
    }
    let mut files: Vec<PathBuf> = listed
        .iter()
        .map(|f| dir.join(f))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    if files.is_empty() {
        let entries = std::fs::read_dir(dir).map_err(|e| BagError::io(dir, e))?;
        let mut db3 = false;
        for entry in entries {
            let p = entry.map_err(|e| BagError::io(dir, e))?.path();
            match p.extension().and_then(|e| e.to_str()) {
                Some("mcap") => files.push(p),
                Some("db3") => db3 = true,
                _ => {}
            }
        }
        files.sort();
        if files.is_empty() && db3 {
            return Err(BagError::Sqlite {
                path: dir.to_path_buf(),
            });
        }
    }
    if files.is_empty() {
        return Err(BagError::NoMcapInDirectory {
            path: dir.to_path_buf(),
        });
    }
    Ok(files)
}

/// `key: value` anywhere in the YAML (rosbag2 metadata keys are unique).
fn yaml_scalar(text: &str, key: &str) -> Option<String> {
    text.lines().find_map(|l| {
        let rest = l.trim().strip_prefix(key)?.strip_prefix(':')?;
        Some(rest.trim().trim_matches(['\'', '"']).to_owned())
    })
}

/// The `- item` lines right after `key:`.
fn yaml_list(text: &str, key: &str) -> Vec<String> {
    let mut lines = text.lines();
    if !lines.any(|l| l.trim() == format!("{key}:")) {
        return Vec::new();
    }
    lines
        .map(str::trim)
        .map_while(|l| l.strip_prefix("- "))
        .map(|s| s.trim().trim_matches(['\'', '"']).to_owned())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const META: &str = "rosbag2_bagfile_information:\n  relative_file_paths:\n  - a_0.mcap\n  - 'a_1.mcap'\n  storage_identifier: mcap\n  version: 9\n";

    #[test]
    fn metadata_lists_and_scalars() {
        assert_eq!(
            yaml_list(META, "relative_file_paths"),
            ["a_0.mcap", "a_1.mcap"]
        );
        assert_eq!(
            yaml_scalar(META, "storage_identifier").as_deref(),
            Some("mcap")
        );
        assert_eq!(yaml_scalar(META, "nothing"), None);
    }

    #[test]
    fn first_bytes_decide() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, bytes: &[u8]| {
            let p = dir.path().join(name);
            std::fs::write(&p, bytes).unwrap();
            p
        };
        let ros1 = write("x.mcap", b"#ROSBAG V2.0\nrest");
        assert!(matches!(
            detect_format(&ros1),
            Err(BagError::Ros1Bag { .. })
        ));
        let sql = write("y.db3", b"SQLite format 3\0....");
        assert!(matches!(detect_format(&sql), Err(BagError::Sqlite { .. })));
        let log = write(
            "z.log",
            b"# comment\nPARAM a b c 0\nODOM 0 0 0 0 0 0 1 h 1\n",
        );
        assert_eq!(detect_format(&log).unwrap(), ScanFormat::Carmen);
        let junk = write("j.bin", &[0xde, 0xad, 0xbe, 0xef]);
        let e = detect_format(&junk).unwrap_err().to_string();
        assert!(e.contains("de ad be ef"), "{e}");
        let empty = write("e.bin", b"");
        assert!(
            detect_format(&empty)
                .unwrap_err()
                .to_string()
                .contains("empty")
        );
    }

    #[test]
    fn directories_without_mcap_are_named() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            detect_format(dir.path()),
            Err(BagError::NoMcapInDirectory { .. })
        ));
        std::fs::write(dir.path().join("b.db3"), b"SQLite format 3\0").unwrap();
        assert!(matches!(
            detect_format(dir.path()),
            Err(BagError::Sqlite { .. })
        ));
    }
}
