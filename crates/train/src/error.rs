//! Errors of the training crate: each names the file or value at fault.

use std::path::{Path, PathBuf};

/// Everything that can go wrong while training, validating or predicting.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("cannot {action} {path}: {source}")]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("bad {name} `{value}`: {reason}")]
    BadConfig {
        name: &'static str,
        value: String,
        reason: String,
    },
    #[error("{path}: {message}")]
    BadInput { path: PathBuf, message: String },
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
    #[error(
        "the loss became {value} at step {step} (epoch {epoch}); training stopped. \
         Terms: {terms}. The last good checkpoint is kept{last}"
    )]
    NonFinite {
        step: usize,
        epoch: usize,
        value: f64,
        terms: String,
        last: String,
    },
    #[error(
        "{source}; training stopped before step {next}, and the model of step {step} is saved in \
         {checkpoint}: fix or replace the frame, then `--resume` continues from it"
    )]
    DataStopped {
        source: Box<TrainError>,
        step: usize,
        next: usize,
        checkpoint: PathBuf,
    },
    #[error(transparent)]
    Group(#[from] crate::group::GroupError),
    #[error(transparent)]
    Data(#[from] monoba_data::DataError),
    #[error(transparent)]
    Eval(#[from] monoba_eval::EvalError),
    #[error(transparent)]
    Kitti(#[from] monoba_kitti::KittiError),
}

impl TrainError {
    pub(crate) fn io(action: &'static str, path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            action,
            path: path.to_path_buf(),
            source,
        }
    }
    pub(crate) fn bad_input(path: &Path, message: impl Into<String>) -> Self {
        Self::BadInput {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
    pub(crate) fn checkpoint(path: &Path, message: impl Into<String>) -> Self {
        Self::Checkpoint {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}
