//! Getting a [`dxf::Drawing`] out of a file without trusting the file: size
//! limit, structural checks on the raw bytes, and a panic guard around the reader.

use super::super::PlanError;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

/// Largest drawing plansight reads (256 MiB); real site plans are a few MiB.
pub(super) const MAX_BYTES: u64 = 256 << 20;
const BINARY_SENTINEL: &[u8] = b"AutoCAD Binary DXF\r\n\x1a\0";
/// Sub-entities that belong to the entity before them, not counted on their own.
const SUB_ENTITIES: [&str; 3] = ["VERTEX", "SEQEND", "ATTRIB"];

/// What a look at the raw bytes tells before the reader runs.
#[derive(Debug, Default)]
pub(super) struct RawFacts {
    /// `$ACADVER` is present (there is a header with a version).
    pub has_version: bool,
    /// Modelspace entity counts by type from a scan of the ASCII ENTITIES
    /// section (`None` for binary files).
    pub counts: Option<BTreeMap<String, usize>>,
}

/// Reads the file, enforcing [`MAX_BYTES`].
pub(super) fn read_limited(path: &Path) -> Result<Vec<u8>, PlanError> {
    let io = |source| PlanError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    if size > MAX_BYTES {
        return Err(PlanError::TooLarge {
            path: path.to_path_buf(),
            size,
            limit: MAX_BYTES,
        });
    }
    let mut bytes = Vec::with_capacity(size as usize);
    // `take` guards against a file that grows while being read.
    file.take(MAX_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_BYTES {
        return Err(PlanError::TooLarge {
            path: path.to_path_buf(),
            size: bytes.len() as u64,
            limit: MAX_BYTES,
        });
    }
    Ok(bytes)
}

/// Rejects bytes that are not a complete drawing: empty, no ENTITIES section,
/// or no `0/EOF` (a truncated file: the reader would return the sections it
/// got and silently drop the rest).
pub(super) fn check_structure(path: &Path, bytes: &[u8]) -> Result<RawFacts, PlanError> {
    let empty = |reason: &str| PlanError::Empty {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    };
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Err(empty("the file is empty"));
    }
    let has_version = contains(bytes, b"$ACADVER");
    if let Some(body) = bytes.strip_prefix(BINARY_SENTINEL) {
        // Binary DXF: strings are NUL-terminated after a 1- or 2-byte group code.
        if !contains(body, b"ENTITIES\0") {
            return Err(empty("the binary DXF has no ENTITIES section"));
        }
        if !contains(body, b"\0EOF\0") {
            return Err(empty(
                "the binary DXF has no EOF marker: the file is truncated",
            ));
        }
        return Ok(RawFacts {
            has_version,
            counts: None,
        });
    }
    let scan = scan_ascii(bytes);
    if !scan.has_entities {
        return Err(empty("there is no ENTITIES section"));
    }
    if !scan.has_eof {
        return Err(empty("there is no 0/EOF at the end: the file is truncated"));
    }
    Ok(RawFacts {
        has_version,
        counts: Some(scan.counts),
    })
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

struct AsciiScan {
    has_entities: bool,
    has_eof: bool,
    counts: BTreeMap<String, usize>,
}

/// One pass over the code/value line pairs. Stops at `0/EOF`, like the reader.
fn scan_ascii(bytes: &[u8]) -> AsciiScan {
    let text = String::from_utf8_lossy(bytes);
    let mut lines = text.lines().map(str::trim);
    let mut scan = AsciiScan {
        has_entities: false,
        has_eof: false,
        counts: BTreeMap::new(),
    };
    let (mut in_entities, mut after_section) = (false, false);
    // The entity being read: its type and whether it is in paper space (67/1).
    let mut current: Option<(String, bool)> = None;
    let flush = |cur: &mut Option<(String, bool)>, counts: &mut BTreeMap<String, usize>| {
        if let Some((name, paper)) = cur.take()
            && !paper
        {
            *counts.entry(name).or_default() += 1;
        }
    };
    while let (Some(code), Some(value)) = (lines.next(), lines.next()) {
        match code {
            "0" => {
                flush(&mut current, &mut scan.counts);
                match value {
                    "EOF" => {
                        scan.has_eof = true;
                        break;
                    }
                    "SECTION" => after_section = true,
                    "ENDSEC" => in_entities = false,
                    name if in_entities && !SUB_ENTITIES.contains(&name) => {
                        current = Some((name.to_string(), false));
                    }
                    _ => {}
                }
            }
            "2" if after_section => {
                after_section = false;
                if value == "ENTITIES" {
                    in_entities = true;
                    scan.has_entities = true;
                }
            }
            "67" => {
                if let Some((_, paper)) = current.as_mut() {
                    *paper = value == "1";
                }
            }
            _ => after_section = false,
        }
    }
    scan
}

/// Runs the `dxf` reader on the bytes, turning its errors and panics into
/// [`PlanError`]s. The crate panics on some header date values (`$TDCREATE`
/// 40 `1e20`) and, under some time zones, on any date.
pub(super) fn parse(path: &Path, bytes: &[u8]) -> Result<dxf::Drawing, PlanError> {
    quiet::install();
    let result = std::panic::catch_unwind(|| {
        let _guard = quiet::Silence::new();
        let mut reader = bytes;
        dxf::Drawing::load(&mut reader)
    });
    match result {
        Ok(Ok(d)) => Ok(d),
        Ok(Err(e)) => Err(PlanError::Dxf {
            path: path.to_path_buf(),
            message: e.to_string(),
        }),
        Err(payload) => {
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(PlanError::ReaderPanicked {
                path: path.to_path_buf(),
                message,
            })
        }
    }
}

/// Keeps the default panic message off stderr while the reader runs on this
/// thread. The hook is installed once and chains to the previous one, and the
/// switch is thread-local, so panics elsewhere still print and nothing races.
mod quiet {
    use std::cell::Cell;
    use std::sync::Once;

    thread_local! {
        static SILENT: Cell<bool> = const { Cell::new(false) };
    }

    pub fn install() {
        static ONCE: Once = Once::new();
        ONCE.call_once(|| {
            let previous = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                if !SILENT.with(Cell::get) {
                    previous(info);
                }
            }));
        });
    }

    /// Silences this thread until dropped (also when unwinding).
    pub struct Silence(bool);

    impl Silence {
        pub fn new() -> Silence {
            Silence(SILENT.with(|s| s.replace(true)))
        }
    }

    impl Drop for Silence {
        fn drop(&mut self) {
            SILENT.with(|s| s.set(self.0));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_counts_modelspace_and_skips_sub_entities() {
        let text = "0\nSECTION\n2\nENTITIES\n0\nLINE\n8\n0\n0\nPOLYLINE\n0\nVERTEX\n0\nSEQEND\n\
                    0\nHATCH\n67\n1\n0\nHATCH\n0\nENDSEC\n0\nEOF\ntrash\n0\nLINE\n";
        let s = scan_ascii(text.as_bytes());
        assert!(s.has_entities && s.has_eof);
        assert_eq!(s.counts.get("LINE"), Some(&1));
        assert_eq!(s.counts.get("POLYLINE"), Some(&1));
        assert_eq!(s.counts.get("HATCH"), Some(&1));
        assert!(!s.counts.contains_key("VERTEX"));
    }
}
