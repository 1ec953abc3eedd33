//! Getting a [`dxf::Drawing`] out of a file without trusting the file: size
//! limit, structural checks on the raw bytes, and a panic guard around the reader.

use super::super::PlanError;
use super::raw_scan::{AsciiScan, scan_ascii};
use std::io::Read;
use std::path::Path;

/// Largest drawing plansight reads by default (64 MiB); real site plans are a
/// few MiB. The whole drawing is in memory at once (the `dxf` reader does not
/// stream) at about 35 times its size for a LINE-only file (50 MB: 1.7 GB
/// peak), so this limit is what bounds memory. [`MAX_BYTES_ENV`] raises it.
pub(super) const MAX_BYTES: u64 = 64 << 20;
/// Environment variable that replaces [`MAX_BYTES`], in MiB.
pub(crate) const MAX_BYTES_ENV: &str = "PLANSIGHT_MAX_DXF_MB";
const BINARY_SENTINEL: &[u8] = b"AutoCAD Binary DXF\r\n\x1a\0";

/// What a look at the raw bytes tells before the reader runs.
#[derive(Debug, Default)]
pub(super) struct RawFacts {
    /// `$ACADVER` is present (there is a header with a version).
    pub has_version: bool,
    /// The scan of an ASCII file (`None` for binary files).
    pub ascii: Option<AsciiScan>,
}

/// The size limit in bytes: [`MAX_BYTES`], or [`MAX_BYTES_ENV`] MiB when set
/// to a number.
pub(super) fn max_bytes() -> u64 {
    std::env::var(MAX_BYTES_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .map_or(MAX_BYTES, |mb| mb.saturating_mul(1 << 20))
}

/// Refuses a drawing of `size` bytes above [`max_bytes`].
pub(super) fn check_size(path: &Path, size: u64) -> Result<(), PlanError> {
    let limit = max_bytes();
    if size > limit {
        return Err(PlanError::TooLarge {
            path: path.to_path_buf(),
            size,
            limit,
        });
    }
    Ok(())
}

/// Reads the file, enforcing [`max_bytes`] before anything is allocated.
pub(super) fn read_limited(path: &Path) -> Result<Vec<u8>, PlanError> {
    let io = |source| PlanError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    check_size(path, size)?;
    let mut bytes = Vec::with_capacity(size as usize);
    // `take` guards against a file that grows while being read.
    file.take(max_bytes().saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io)?;
    check_size(path, bytes.len() as u64)?;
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
            ascii: None,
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
        ascii: Some(scan),
    })
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

/// Runs the `dxf` reader on the bytes, turning its errors and panics into
/// [`PlanError`]s. The crate panics on some header date values (`$TDCREATE`
/// 40 `1e20`) and, under some time zones, on any date.
pub(super) fn parse(path: &Path, bytes: &[u8]) -> Result<dxf::Drawing, PlanError> {
    let result = catch_reader_panic(|| {
        let mut reader = bytes;
        dxf::Drawing::load(&mut reader)
    });
    match result {
        Ok(Ok(d)) => Ok(d),
        Ok(Err(e)) => Err(PlanError::Dxf {
            path: path.to_path_buf(),
            message: e.to_string(),
        }),
        Err(message) => Err(PlanError::ReaderPanicked {
            path: path.to_path_buf(),
            message,
        }),
    }
}

/// Runs a third-party reader, turning a panic into its message (and keeping
/// it off stderr): bad input must give an error, whatever the crate does.
pub(crate) fn catch_reader_panic<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    quiet::install();
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let _guard = quiet::Silence::new();
        f()
    }))
    .map_err(|payload| {
        payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".to_string())
    })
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
