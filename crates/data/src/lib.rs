//! Training data for monoba: N-frame snippets at the training resolution, and tree checks.
//!
//! - [`sources`]: the sequences of a KITTI raw tree (each drive × colour camera; the synthetic
//!   world is one) or of any folder of video frames with an intrinsics file.
//! - [`prepare`]: static frames removed, test scenes excluded, frames resized with intrinsics
//!   scaled to match, snippets and train/val lists written. Dataset items stay plain data
//!   ([`prepare::Snippet`]); only a batcher (in the training crate) makes tensors.
//! - [`check`]: every missing frame, calibration file or scan of a tree, before long work.
//! - [`video`]: the frames of a video file, decoded by the `ffmpeg` program.

pub mod calibration;
pub mod check;
pub mod error;
pub mod image_file;
pub mod prepare;
pub mod sources;
pub mod video;

pub use error::DataError;

/// Result type of this crate.
pub type Result<T, E = DataError> = std::result::Result<T, E>;
