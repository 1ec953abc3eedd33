//! Errors of the DXF import and export.

use std::path::PathBuf;

/// Why a drawing could not be read or written. Every variant names the file.
///
/// A cause (the OS error) is the variant's `source()`, not part of
/// its message: print the chain (anyhow's `{:#}`) to see it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The file could not be opened or read.
    #[error("cannot read drawing {path}")]
    Io {
        /// The drawing.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The DXF reader rejected the file.
    #[error("{path} is not a readable DXF drawing: {message}")]
    Dxf {
        /// The drawing.
        path: PathBuf,
        /// What the reader said.
        message: String,
    },
    /// The DXF reader crashed on this input (caught; a bug in the reader, not in plansight).
    #[error("{path}: the DXF reader failed on this file ({message}); the file is probably corrupt")]
    ReaderPanicked {
        /// The drawing.
        path: PathBuf,
        /// The panic message.
        message: String,
    },
    /// The file parsed but holds no drawing: empty, truncated or section-less.
    #[error("{path} holds no usable drawing: {reason}")]
    Empty {
        /// The drawing.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
    /// The file is larger than plansight reads.
    #[error(
        "{path} is {size} bytes, larger than the {limit}-byte limit for a drawing (set PLANSIGHT_MAX_DXF_MB to raise it)"
    )]
    TooLarge {
        /// The drawing.
        path: PathBuf,
        /// File size in bytes.
        size: u64,
        /// The limit in bytes.
        limit: u64,
    },
    /// One entity is unusable for its role.
    #[error("{path}: {entity} {handle} on layer `{layer}`: {reason}")]
    Entity {
        /// The drawing.
        path: PathBuf,
        /// DXF type name, e.g. `CIRCLE`.
        entity: String,
        /// Entity handle.
        handle: String,
        /// Its layer.
        layer: String,
        /// What is wrong.
        reason: String,
    },
    /// Writing a drawing failed.
    #[error("cannot write drawing {path}: {message}")]
    Write {
        /// The drawing.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}
