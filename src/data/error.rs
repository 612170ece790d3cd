//! The one error type of the data layer. Every variant names the file (or the
//! in-memory input) that was wrong, and where possible the field and line.

use std::path::PathBuf;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum DataError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// The text is not valid JSON.
    #[error("{}:{line}:{column}: invalid JSON: {msg}", path.display())]
    JsonSyntax { path: PathBuf, line: usize, column: usize, msg: String },

    /// Valid JSON, but a field is missing, has the wrong type or a bad value.
    /// `field` is a path like `views[3].K`; `line` is where that value starts
    /// (or where its enclosing object starts when the field is missing).
    #[error("{}:{line}: {field}: {msg}", path.display())]
    Field { path: PathBuf, line: usize, field: String, msg: String },

    /// A malformed PLY file; `at` is "line N" (header / ASCII body) or "byte N".
    #[error("{}: {at}: {msg}", path.display())]
    Ply { path: PathBuf, at: String, msg: String },

    /// A malformed capture file (COLMAP text or binary, LLFF `.npy`); `at` is
    /// "line N", "line N, field F" or "byte N".
    #[error("{}: {at}: {msg}", path.display())]
    Format { path: PathBuf, at: String, msg: String },

    /// An image file could not be decoded or encoded.
    #[error("{}: {source}", path.display())]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },

    /// An image whose header claims more pixels than [`crate::data::MAX_IMAGE_PIXELS`]
    /// or a side over [`crate::data::MAX_IMAGE_SIDE`]; refused before decoding.
    #[error(
        "{}: {width} x {height} pixels is over the image limit ({} px per side, {} Mpx); a decompression bomb or a \
         corrupt header, or downscale the image",
        path.display(),
        crate::data::MAX_IMAGE_SIDE,
        crate::data::MAX_IMAGE_PIXELS / 1_000_000
    )]
    ImageTooLarge { path: PathBuf, width: u32, height: u32 },

    /// An id asked for does not exist in the file that should list it.
    #[error("{}: no {what} {id}", path.display())]
    NotFound { path: PathBuf, what: &'static str, id: u64 },

    /// The geometry layer (rasterizer) refused its input.
    #[error("{what}: {source}")]
    Geometry {
        what: String,
        #[source]
        source: crate::geometry::GeometryError,
    },

    /// In-memory input handed to a writer or a renderer is unusable.
    #[error("invalid {what}: {msg}")]
    Invalid { what: String, msg: String },
}

pub type Result<T> = std::result::Result<T, DataError>;

impl DataError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DataError::Io { path: path.into(), source }
    }

    pub(crate) fn invalid(what: impl Into<String>, msg: impl Into<String>) -> Self {
        DataError::Invalid { what: what.into(), msg: msg.into() }
    }
}

/// Read a whole file as UTF-8 text, naming the file on failure.
pub(crate) fn read_text(path: &std::path::Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))
}

/// Write a file, creating its parent folders, naming the file on failure.
/// Write a file atomically: the bytes go to a temporary file in the same
/// folder, which then replaces `path` by a rename, so a crash leaves the old
/// file or the new one, never a torn one. Missing folders are created.
pub fn write_bytes(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
        }
    }
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut name = std::ffi::OsString::from(".");
    name.push(path.file_name().unwrap_or_default());
    // No process ids on wasm32-unknown-unknown (std panics there).
    #[cfg(not(target_arch = "wasm32"))]
    let pid = std::process::id();
    #[cfg(target_arch = "wasm32")]
    let pid = 0;
    name.push(format!(".tmp-{pid}-{n}"));
    let tmp = path.with_file_name(name);
    std::fs::write(&tmp, bytes).map_err(|e| DataError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}
