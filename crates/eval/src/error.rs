//! Errors of the evaluation protocols, naming the file or value at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Kitti(#[from] monoba_kitti::KittiError),
    #[error("cannot read {}: {message}", path.display())]
    Read { path: PathBuf, message: String },
    #[error("cannot write {}: {message}", path.display())]
    Write { path: PathBuf, message: String },
    /// An array of the wrong rank, shape or type.
    #[error("{}: {message}", path.display())]
    BadArray { path: PathBuf, message: String },
    /// Predictions and ground truth do not pair up.
    #[error("{0}")]
    Mismatch(String),
    /// A bad option value.
    #[error("invalid {name} = {value}: {reason}")]
    BadOption {
        name: &'static str,
        value: String,
        reason: String,
    },
    /// A prediction that cannot be evaluated.
    #[error("prediction for image {index}: {message}")]
    BadPrediction { index: usize, message: String },
    /// An image with no valid ground-truth pixel after masking and cropping.
    #[error("image {index}: no ground-truth pixel left after the mask and crop")]
    EmptyMask { index: usize },
}
