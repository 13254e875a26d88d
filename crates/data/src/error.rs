//! Errors naming the file or value at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error(transparent)]
    Kitti(#[from] monoba_kitti::KittiError),
    #[error("cannot {action} {}: {source}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot decode image: {message}", path.display())]
    Image { path: PathBuf, message: String },
    #[error("cannot write {}: {message}", path.display())]
    Write { path: PathBuf, message: String },
    #[error("invalid {name} = {value}: {reason}")]
    BadOption {
        name: &'static str,
        value: String,
        reason: String,
    },
    #[error("{}: {message}", path.display())]
    BadInput { path: PathBuf, message: String },
    #[error("{}: the output folder is not empty; pass --force to replace an earlier `monoba prepare` output", path.display())]
    OutputNotEmpty { path: PathBuf },
    #[error("{}: the output folder is not empty and holds no prepare.json, so it is not an earlier `monoba prepare` output: --force never clears it; choose another folder", path.display())]
    NotPrepareOutput { path: PathBuf },
    #[error("no training snippets: {0}")]
    NoSnippets(String),
}

impl DataError {
    pub(crate) fn io(
        action: &'static str,
        path: impl Into<PathBuf>,
        source: std::io::Error,
    ) -> Self {
        Self::Io {
            action,
            path: path.into(),
            source,
        }
    }
}
