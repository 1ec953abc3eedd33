//! CSV point clouds and model segments for `plansight icp`, in the formats of
//! `../shared/peers/make_clouds.py`, so the same files feed plansight and the peers.
//!
//! - A cloud: one point `x,y` a line, metres (`source.csv`, `target.csv`, `model.csv`).
//! - Segments: `x0,y0,x1,y1` a line, metres (`segments.csv`).
//!
//! Fields are separated by commas or whitespace. A first line that is not numeric
//! is a header; blank lines and lines starting with `#` are skipped.

use crate::geom::{Point, Segment};
use std::path::{Path, PathBuf};

/// Why a cloud or segment file could not be read.
///
/// A cause (the OS error) is the variant's `source()`, not part of
/// its message: print the chain (anyhow's `{:#}`) to see it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CloudFileError {
    /// The file could not be read.
    #[error("cannot read {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A line has the wrong number of fields or a field that is not a finite number.
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// Line number, from 1.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The file holds no data line.
    #[error("{}: no {what} in the file", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
        /// "points" or "segments".
        what: &'static str,
    },
}

/// Reads a cloud file (`x,y` per line).
pub fn read_cloud_csv(path: &Path) -> Result<Vec<Point>, CloudFileError> {
    parse_cloud_csv(path, &read(path)?)
}

/// Parses cloud text; `path` is only used in error messages.
pub fn parse_cloud_csv(path: &Path, text: &str) -> Result<Vec<Point>, CloudFileError> {
    let rows = parse_rows::<2>(path, text)?;
    if rows.is_empty() {
        return Err(CloudFileError::Empty {
            path: path.to_path_buf(),
            what: "points",
        });
    }
    Ok(rows.into_iter().map(|[x, y]| Point::new(x, y)).collect())
}

/// Reads a segment file (`x0,y0,x1,y1` per line).
pub fn read_segments_csv(path: &Path) -> Result<Vec<Segment>, CloudFileError> {
    parse_segments_csv(path, &read(path)?)
}

/// Parses segment text; `path` is only used in error messages.
pub fn parse_segments_csv(path: &Path, text: &str) -> Result<Vec<Segment>, CloudFileError> {
    let rows = parse_rows::<4>(path, text)?;
    if rows.is_empty() {
        return Err(CloudFileError::Empty {
            path: path.to_path_buf(),
            what: "segments",
        });
    }
    Ok(rows
        .into_iter()
        .map(|[x0, y0, x1, y1]| Segment::new(Point::new(x0, y0), Point::new(x1, y1)))
        .collect())
}

fn read(path: &Path) -> Result<String, CloudFileError> {
    std::fs::read_to_string(path).map_err(|source| CloudFileError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Rows of exactly `N` finite numbers.
fn parse_rows<const N: usize>(path: &Path, text: &str) -> Result<Vec<[f64; N]>, CloudFileError> {
    let err = |line: usize, message: String| CloudFileError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut rows = Vec::new();
    let mut first_data = true;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        let is_header =
            std::mem::take(&mut first_data) && fields.iter().any(|f| f.parse::<f64>().is_err());
        if is_header {
            continue;
        }
        if fields.len() != N {
            return Err(err(
                i + 1,
                format!("expected {N} numbers, found {} fields", fields.len()),
            ));
        }
        let mut row = [0.0; N];
        for (k, f) in fields.iter().enumerate() {
            row[k] = match f.parse::<f64>() {
                Ok(v) if v.is_finite() => v,
                _ => {
                    return Err(err(
                        i + 1,
                        format!("field {} `{f}` is not a finite number", k + 1),
                    ));
                }
            };
        }
        rows.push(row);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_peer_format_with_and_without_header() {
        let p = Path::new("c.csv");
        let with = parse_cloud_csv(p, "x,y\n1.5,-2.0\n\n# note\n3,4\n").unwrap();
        let without = parse_cloud_csv(p, "1.5 -2.0\n3, 4\n").unwrap();
        assert_eq!(with, without);
        assert_eq!(with, vec![Point::new(1.5, -2.0), Point::new(3.0, 4.0)]);
        let s = parse_segments_csv(p, "x0,y0,x1,y1\n0,0,20,0\n").unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].b, Point::new(20.0, 0.0));
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let p = Path::new("scan.csv");
        let e = parse_cloud_csv(p, "x,y\n1,2\n3,abc\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "scan.csv:3: field 2 `abc` is not a finite number"
        );
        let e = parse_cloud_csv(p, "1,2\n1,2,3\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "scan.csv:2: expected 2 numbers, found 3 fields"
        );
        let e = parse_cloud_csv(p, "1,NaN\n").unwrap_err();
        assert!(matches!(e, CloudFileError::Parse { line: 1, .. }), "{e}");
        let e = parse_segments_csv(p, "x0,y0,x1,y1\n").unwrap_err();
        assert_eq!(e.to_string(), "scan.csv: no segments in the file");
        // A header is only allowed on the first data line.
        assert!(parse_cloud_csv(p, "1,2\nx,y\n").is_err());
        let e = read_cloud_csv(Path::new("/nonexistent/cloud.csv")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("cannot read /nonexistent/cloud.csv"),
            "{e}"
        );
    }
}
