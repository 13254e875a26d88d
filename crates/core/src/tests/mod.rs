//! Tests of the crate (one test binary: the lib's).

mod common;
mod geometry_tests;
mod gradient_tests;
mod kernel_tests;
mod loss_kernel_tests;
mod loss_tests;
mod net_tests;
mod objective_tests;
mod onnx_tests;
