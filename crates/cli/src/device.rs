//! `--device`: which burn backend runs the networks.

use anyhow::{bail, Result};
use burn::tensor::Device;

#[derive(Clone, Copy, clap::ValueEnum, Debug, PartialEq, Eq)]
pub enum DeviceArg {
    /// burn's Flex backend (pure Rust, CPU): always available.
    Cpu,
    /// CUDA GPU 0 (build with `--features cuda`).
    Cuda,
    /// LibTorch on the CPU (build with `--features tch`).
    Tch,
}

/// The device, without autodiff.
pub fn device(arg: DeviceArg) -> Result<Device> {
    match arg {
        DeviceArg::Cpu => Ok(Device::flex()),
        #[cfg(feature = "cuda")]
        DeviceArg::Cuda => Ok(Device::cuda(0)),
        // burn 0.22 marks burn-tch deprecated (kept optional here); `Device::cpu` is CubeCL's.
        #[cfg(feature = "tch")]
        #[allow(deprecated)]
        DeviceArg::Tch => Ok(Device::libtorch()),
        #[allow(unreachable_patterns)]
        other => bail!(
            "--device {other:?}: this binary was built without that backend (rebuild with \
             `cargo build --release -p monoba-cli --features {}`)",
            format!("{other:?}").to_lowercase()
        ),
    }
}
