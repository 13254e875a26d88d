//! Typed errors that name the file, line and key at fault.

use std::path::PathBuf;

/// Every failure of this crate names the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum KittiError {
    /// The file could not be opened or read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A calibration key that the format requires is absent.
    #[error("{}: missing key `{key}`", path.display())]
    MissingKey { path: PathBuf, key: String },
    /// A value that should be a number is not one.
    #[error("{}:{line}: key `{key}`: `{value}` is not a number", path.display())]
    BadNumber {
        path: PathBuf,
        line: usize,
        key: String,
        value: String,
    },
    /// A number that parses but is NaN or infinite.
    #[error("{}:{line}: key `{key}`: `{value}` is not a finite number", path.display())]
    NonFinite {
        path: PathBuf,
        line: usize,
        key: String,
        value: String,
    },
    /// A velodyne point with a NaN or infinite coordinate or reflectance.
    #[error(
        "{}: point {index} (byte {}) has {field} = {value}: a scan holds finite numbers only",
        path.display(), index * 16
    )]
    NonFinitePoint {
        path: PathBuf,
        index: usize,
        field: &'static str,
        value: f32,
    },
    /// A key holds the wrong number of values.
    #[error("{}:{line}: key `{key}` has {found} values, expected {expected}", path.display())]
    WrongCount {
        path: PathBuf,
        line: usize,
        key: String,
        found: usize,
        expected: usize,
    },
    /// A line that does not follow the file's grammar.
    #[error("{}:{line}: {message}", path.display())]
    BadLine {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A velodyne scan whose size is not a whole number of points.
    #[error(
        "{}: {len} bytes is not a multiple of 16 (a point is x, y, z, reflectance as float32): truncated or not a velodyne scan",
        path.display()
    )]
    TruncatedScan { path: PathBuf, len: u64 },
    /// A file that a split line or a drive layout refers to does not exist.
    #[error("{}: missing file{}", path.display(), context.as_deref().map(|c| format!(" ({c})")).unwrap_or_default())]
    MissingFile {
        path: PathBuf,
        context: Option<String>,
    },
    /// Something other than a readable file where one belongs: a folder, or a link to nothing.
    #[error("{}: {message}", path.display())]
    NotAFile { path: PathBuf, message: String },
    /// An image that cannot be decoded or has the wrong pixel format.
    #[error("{}: {message}", path.display())]
    BadImage { path: PathBuf, message: String },
}

impl KittiError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        let path = path.into();
        if let Some(e) = Self::not_a_file(&path) {
            return e;
        }
        if source.kind() == std::io::ErrorKind::NotFound {
            KittiError::MissingFile {
                path,
                context: None,
            }
        } else {
            KittiError::Io { path, source }
        }
    }

    /// The error for `path` when it is a folder or a link that points nowhere, else `None`.
    pub fn not_a_file(path: &std::path::Path) -> Option<Self> {
        let link = std::fs::symlink_metadata(path).ok()?;
        let message = match std::fs::metadata(path) {
            Ok(m) if m.is_dir() => "a folder where a file belongs".to_string(),
            Ok(_) => return None,
            Err(_) if link.file_type().is_symlink() => {
                let target = std::fs::read_link(path).unwrap_or_default();
                format!("a link to {} that points nowhere", target.display())
            }
            Err(_) => return None,
        };
        Some(KittiError::NotAFile {
            path: path.to_path_buf(),
            message,
        })
    }
}
