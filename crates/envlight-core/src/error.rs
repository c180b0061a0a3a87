//! Typed errors. Every variant that concerns a file names it.

use std::path::PathBuf;

/// Errors from reading, writing and validating maps.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused (missing file, permissions, full disk…).
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// A compression no decoder here implements (HTJ2K, ZSTD and newer: neither the `exr` crate nor
    /// envlight's own DWAA/DWAB decoder).
    #[error("{path}: EXR compression {compression} is not supported by envlight's EXR decoders (the Rust `exr` crate reads uncompressed, RLE, ZIP, PIZ, PXR24 and B44; envlight's own decoder DWAA and DWAB). Re-encode losslessly, e.g. `oiiotool {path} --compression zip -o out.exr`, or with Python: `pip install openexr` then see scripts/make_fixtures.py")]
    UnsupportedCompression {
        /// The file.
        path: PathBuf,
        /// The compression's name.
        compression: String,
    },
    /// The header asks for more pixels than the limits allow (or is absurd).
    #[error("{path}: image of {width}×{height} pixels exceeds the limit ({limit}); refusing to allocate")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Width from the header.
        width: u64,
        /// Height from the header.
        height: u64,
        /// The limit that was hit, in words.
        limit: String,
    },
    /// The file is damaged, truncated or not what its name says.
    #[error("{path}: {message}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The image's layout is unknown or its shape does not fit the layout.
    #[error("{path}: {message}")]
    Layout {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The output exists and overwriting was not allowed.
    #[error("{path}: already exists (pass --force to overwrite)")]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// Encoding failed.
    #[error("{path}: cannot encode: {message}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// Result with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
