//! monoba-train: everything between prepared snippets and a trained model.
//!
//! - [`config`]: [`TrainConfig`] (nested parts, each validating itself), the paper's presets
//!   and the CPU demo preset; [`legacy_config`] reads the flat files of earlier versions.
//! - [`dataset`]: snippets of a `monoba prepare` folder as plain data (decoded RGB8 frames).
//! - [`batcher`]: augmentation (contrast, brightness) and the only place that makes tensors.
//! - [`loader`]: a background thread that decodes and augments the next batches.
//! - [`average`]: the moving average of the weights that validation and prediction may use.
//! - [`checkpoint`]: crash-safe checkpoints (temp folder + rename), config beside the weights.
//! - [`validation`]: Eigen-protocol metrics of the depth network on a split with ground truth.
//! - [`trainer`]: a [`trainer::Run`]: new or resumed, its step, validation, checkpoint, and the
//!   loop (Adam, step schedule, NaN stop, periodic validation and checkpoints).
//! - [`log`], [`curves`]: the JSONL log and its PNG curves.
//! - [`infer`], [`visual`]: depth for images, magma PNGs, `.npy` and PLY point clouds.
//!
//! Data flow: `prepare` folder → [`dataset::SnippetDataset`] → [`loader::Loader`] (host
//! batches) → [`batcher::to_batch`] → `monoba_core::objective` → Adam → [`checkpoint`].

pub mod average;
pub mod batcher;
pub mod checkpoint;
pub mod config;
pub mod curves;
pub mod dataset;
pub mod error;
pub mod group;
pub mod infer;
pub mod legacy_config;
pub mod loader;
pub mod log;
pub mod rng;
pub mod tensorboard;
pub mod trainer;
pub mod validation;
pub mod visual;

pub use config::TrainConfig;
pub use error::TrainError;

/// Result type of this crate.
pub type Result<T, E = TrainError> = std::result::Result<T, E>;
