//! Why generation failed: errors that name the bad value or the path.

use std::path::{Path, PathBuf};

use crate::output::MARKER_FILE;

/// Why generation failed. Messages name the bad value or the path.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("invalid {field} = {value}: {reason}")]
    InvalidConfig {
        field: &'static str,
        value: String,
        reason: String,
    },
    #[error("output directory {} is not empty (pass --force to replace a previous `monoba synth` output)", .path.display())]
    OutputNotEmpty { path: PathBuf },
    #[error("refusing to overwrite {}: {} has no {MARKER_FILE}, so it is not a monoba-synth output", .path.display(), .dir.display())]
    NotSynthOutput { path: PathBuf, dir: PathBuf },
    #[error("output path {} exists and is not a directory", .path.display())]
    NotADirectory { path: PathBuf },
    #[error("cannot {action} {}", .path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot encode PNG {}", .path.display())]
    Png {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
}

impl SynthError {
    pub(crate) fn io(action: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.to_path_buf();
        move |source| Self::Io {
            action,
            path,
            source,
        }
    }
}
