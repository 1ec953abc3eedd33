//! Scan files: CSV with the header `angle,range,intensity`.
//!
//! One row per beam: angle in radians in the robot frame (0 = forward, CCW
//! positive), range in metres (`nan`, empty, negative, zero or infinite = no
//! return), intensity on any scale (empty = unknown). `#` starts a comment
//! line. The format is three numeric columns, so a small strict reader gives
//! better errors (file and line) than a general CSV crate would.

use super::Scan;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Scan files larger than this are refused (a 360° scan at 0.1° is ~100 kB;
/// 16 MiB is a 500,000-beam scan, and parsing holds about 4 times the file).
const MAX_SCAN_FILE_BYTES: u64 = 16 << 20;

/// Why a scan file could not be read or written.
///
/// A cause (the OS error) is the variant's `source()`, not part of
/// its message: print the chain (anyhow's `{:#}`) to see it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScanFileError {
    /// The file could not be opened, read or written.
    #[error("{path}")]
    Io {
        /// The scan file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A row or the header is malformed.
    #[error("{path}:{line}: {reason}")]
    Malformed {
        /// The scan file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The file has no beams.
    #[error("{path}: the scan has no beams")]
    Empty {
        /// The scan file.
        path: PathBuf,
    },
    /// The file is too large to be one scan.
    #[error("{path}: {size} bytes is too large for one scan (limit {limit})")]
    TooLarge {
        /// The scan file.
        path: PathBuf,
        /// Its size.
        size: u64,
        /// The limit.
        limit: u64,
    },
}

/// Reads a scan from a CSV file.
pub fn read_scan_csv(path: &Path) -> Result<Scan, ScanFileError> {
    let io = |source| ScanFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let size = std::fs::metadata(path).map_err(io)?.len();
    if size > MAX_SCAN_FILE_BYTES {
        return Err(ScanFileError::TooLarge {
            path: path.to_path_buf(),
            size,
            limit: MAX_SCAN_FILE_BYTES,
        });
    }
    let bytes = std::fs::read(path).map_err(io)?;
    parse_scan_csv_bytes(path, &bytes)
}

/// Parses the bytes of a scan file (invalid UTF-8 is replaced, then fails as
/// a malformed number); `path` is only used in error messages.
pub fn parse_scan_csv_bytes(path: &Path, bytes: &[u8]) -> Result<Scan, ScanFileError> {
    parse_scan_csv(path, &String::from_utf8_lossy(bytes))
}

/// Parses CSV scan text; `path` is only used in error messages.
pub fn parse_scan_csv(path: &Path, text: &str) -> Result<Scan, ScanFileError> {
    let bad = |line: usize, reason: String| ScanFileError::Malformed {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let mut header_seen = false;
    let (mut angles, mut ranges, mut intensities) = (Vec::new(), Vec::new(), Vec::new());
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let row = raw.trim().trim_start_matches('\u{feff}');
        if row.is_empty() || row.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = row.split(',').map(str::trim).collect();
        if !header_seen {
            let names: Vec<String> = cols.iter().map(|c| c.to_ascii_lowercase()).collect();
            if names != ["angle", "range", "intensity"] {
                return Err(bad(
                    line,
                    format!("expected the header `angle,range,intensity`, found `{row}`"),
                ));
            }
            header_seen = true;
            continue;
        }
        if cols.len() != 3 {
            return Err(bad(
                line,
                format!(
                    "expected 3 columns (angle,range,intensity), found {}",
                    cols.len()
                ),
            ));
        }
        let angle: f64 = cols[0]
            .parse()
            .map_err(|_| bad(line, format!("angle `{}` is not a number", cols[0])))?;
        if !angle.is_finite() {
            return Err(bad(line, format!("angle `{}` must be finite", cols[0])));
        }
        let range = parse_optional(cols[1])
            .map_err(|_| bad(line, format!("range `{}` is not a number", cols[1])))?;
        let intensity = parse_optional(cols[2])
            .map_err(|_| bad(line, format!("intensity `{}` is not a number", cols[2])))?;
        angles.push(angle);
        ranges.push(range);
        intensities.push(intensity);
    }
    if !header_seen || angles.is_empty() {
        return Err(ScanFileError::Empty {
            path: path.to_path_buf(),
        });
    }
    // Lengths match by construction and angles are finite, so this cannot fail.
    Scan::new(angles, ranges, intensities).map_err(|e| bad(0, e.to_string()))
}

/// An empty field or `nan` is "no value".
fn parse_optional(s: &str) -> Result<f64, std::num::ParseFloatError> {
    if s.is_empty() {
        Ok(f64::NAN)
    } else {
        s.parse()
    }
}

/// Writes a scan as CSV (no-returns as `nan`). Full precision, so a write →
/// read round trip is exact.
pub fn write_scan_csv(path: &Path, scan: &Scan) -> Result<(), ScanFileError> {
    let io = |source| ScanFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    let mut text = String::with_capacity(scan.len() * 40 + 32);
    text.push_str("angle,range,intensity\n");
    for i in 0..scan.len() {
        use std::fmt::Write as _;
        let _ = writeln!(
            text,
            "{},{},{}",
            scan.angles[i],
            fmt_opt(scan.ranges[i]),
            fmt_opt(scan.intensities[i])
        );
    }
    out.write_all(text.as_bytes()).map_err(io)?;
    out.flush().map_err(io)
}

fn fmt_opt(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        "nan".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scan, ScanFileError> {
        parse_scan_csv(Path::new("s.csv"), text)
    }

    #[test]
    fn reads_rows_and_no_returns() {
        let s = parse("# comment\nangle,range,intensity\n0.0,1.5,300\n0.1,nan,\n0.2,,10\n0.3,-1,5\n0.4,inf,5\n").unwrap();
        assert_eq!(s.len(), 5);
        assert_eq!(s.returns(), 1);
        assert!(s.intensities[1].is_nan());
        assert_eq!(s.intensities[2], 10.0);
    }

    #[test]
    fn malformed_rows_name_the_line() {
        let e = parse("angle,range,intensity\n0.0,1.0,1\n0.1,abc,1\n").unwrap_err();
        assert_eq!(e.to_string(), "s.csv:3: range `abc` is not a number");
        let e = parse("angle,range,intensity\n0.0,1.0\n").unwrap_err();
        assert!(
            e.to_string().starts_with("s.csv:2: expected 3 columns"),
            "{e}"
        );
        let e = parse("a,b,c\n").unwrap_err();
        assert!(e.to_string().contains("header"), "{e}");
        let e = parse("angle,range,intensity\nnan,1,1\n").unwrap_err();
        assert!(e.to_string().contains("finite"), "{e}");
        assert!(matches!(
            parse("angle,range,intensity\n"),
            Err(ScanFileError::Empty { .. })
        ));
        assert!(matches!(parse(""), Err(ScanFileError::Empty { .. })));
    }

    #[test]
    fn write_then_read_round_trips_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        let s = Scan::new(
            vec![-3.0, 0.1234567890123, 1.0],
            vec![1.0 / 3.0, f64::NAN, 29.999],
            vec![255.0, f64::NAN, 0.5],
        )
        .unwrap();
        write_scan_csv(&p, &s).unwrap();
        let r = read_scan_csv(&p).unwrap();
        assert_eq!(r.angles, s.angles);
        assert_eq!(r.ranges[0], s.ranges[0]);
        assert!(r.ranges[1].is_nan() && r.intensities[1].is_nan());
        assert_eq!(r.intensities[2], 0.5);
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = read_scan_csv(Path::new("/no/such/scan.csv")).unwrap_err();
        assert!(e.to_string().contains("/no/such/scan.csv"));
    }
}
