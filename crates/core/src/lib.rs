//! monoba-core: the tensor core of monoba (Zhou, Ye, Abello, Wang & Kaess 2018, "Unsupervised
//! Learning of Monocular Depth Estimation with Bundle Adjustment, Super-Resolution and Clip
//! Loss"), written once against burn 0.22.1's backend-free tensor API.
//!
//! - [`geometry`]: back-projection, rigid transforms (axis-angle), projection, bilinear
//!   sampling, validity masks, pose chaining.
//! - [`nets`]: SfMLearner's DispNet with the super-resolution layer, the pose CNN, DDVO
//!   normalisation.
//! - [`losses`]: photometric (SSIM + L1), depth consistency, edge-aware smoothness, clip loss.
//! - [`config`]: the model's and the objective's settings ([`ModelConfig`],
//!   [`ObjectiveConfig`] with its [`Extensions`] beyond the paper), each validating itself.
//! - [`model`], [`batch`]: the two networks together, and a snippet batch.
//! - [`objective`]: the paper's objective over a batch (per scale, per pair, ρ).
//! - [`step`]: its gradients on one or more threads (the batch split into shares).
//! - [`onnx`]: the two networks as ONNX models (opset 13), for deployment.
//!
//! Backend: the run-time [`burn::tensor::Device`] picks it; CPU code and tests use
//! `Device::flex()` (pure Rust). Features `cuda` and `tch` forward to burn's.
//!
//! # burn 0.22.1 facts this crate relies on (checked in its sources and pinned by tests)
//!
//! - Autodiff: `Device::flex().autodiff()`; leaves `.require_grad()`; `loss.backward()` gives
//!   `Gradients`, `x.grad(&grads)`; `detach()` cuts the graph but keeps autodiff.
//! - f64 on Flex: `Tensor::from_data(TensorData::new(Vec<f64>, shape), (&device, DType::F64))`;
//!   ops keep the dtype, but `Tensor<_, Bool>::float()` and `zeros(shape, &device)` give the
//!   device's default float (f32), and Flex panics on mixed dtypes ("binary_op: dtype
//!   mismatch"): constants here are made with the input's dtype (`.cast(dtype)`,
//!   `zeros_like`). `Device::configure` sets the defaults once per device for the whole
//!   process, so the tests do not use it.
//! - `grid_sample_2d` defaults to bilinear, zeros padding, `align_corners = false`;
//!   `interpolate`'s `InterpolateOptions::new` to `align_corners = true`. Both are set
//!   explicitly everywhere.
//! - The autodiff backend has no grid-sample backward of its own: it runs burn-backend's
//!   reference decomposition (`float_grid_sample_2d_ref`, bilinear only), differentiable in
//!   the image and, through the fractional weights, in the grid. Flex has bilinear
//!   `interpolate` backward kernels (f32/f64/f16).
//! - burn-autodiff's `div_scalar` backward uses `1.0 / rhs.elem::<f32>()`, losing f64
//!   precision: this crate multiplies by reciprocals instead.

pub mod batch;
pub mod config;
pub mod device;
pub mod error;
pub mod geometry;
pub mod kernels;
pub mod losses;
pub mod model;
pub mod nets;
pub mod objective;
pub mod onnx;
pub mod step;

pub use batch::Batch;
pub use config::{Extensions, InputConfig, ModelConfig, ObjectiveConfig, ScaleLimitConfig};
pub use error::ConfigError;
pub use model::MonobaModel;
pub use objective::{objective, LossBreakdown};
pub use step::{
    automatic_step_threads, objective_gradients, objective_gradients_of_part, OneProcess,
    ProcessShare,
};

#[cfg(test)]
mod tests;
