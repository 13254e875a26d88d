//! `--device`: which burn backend runs the networks.

use anyhow::{bail, Result};
use burn::tensor::Device;

#[derive(Clone, Copy, clap::ValueEnum, Debug, PartialEq, Eq)]
pub enum DeviceArg {
    /// The GPU this binary was built for when one answers, else the CPU.
    Auto,
    /// burn's Flex backend (pure Rust, CPU, monoba's own kernels): always available.
    Cpu,
    /// The default GPU through Vulkan (build with `--features vulkan`).
    Vulkan,
    /// The default GPU through wgpu's choice of graphics API (build with `--features wgpu`).
    Wgpu,
    /// CUDA GPU 0 (build with `--features cuda`).
    Cuda,
    /// LibTorch on the CPU (build with `--features tch`).
    Tch,
}

/// GPU backends of this build, in the order `auto` tries them.
fn built_gpus() -> Vec<DeviceArg> {
    [
        (DeviceArg::Cuda, cfg!(feature = "cuda")),
        (DeviceArg::Vulkan, cfg!(feature = "vulkan")),
        (DeviceArg::Wgpu, cfg!(feature = "wgpu")),
    ]
    .into_iter()
    .filter_map(|(gpu, built)| built.then_some(gpu))
    .collect()
}

/// The device, without autodiff, checked to run (a GPU backend without a GPU, driver or
/// Vulkan loader is an error here, not a panic in the first step).
pub fn device(arg: DeviceArg) -> Result<Device> {
    if arg == DeviceArg::Auto {
        for gpu in built_gpus() {
            if let Ok(d) = device(gpu) {
                return Ok(d);
            }
        }
        return Ok(Device::flex());
    }
    if matches!(arg, DeviceArg::Vulkan | DeviceArg::Wgpu) {
        return hardware_adapter(arg);
    }
    let d = construct(arg, None)?;
    if arg != DeviceArg::Cpu {
        if let Err(why) = monoba_core::device::answers(&d) {
            bail!(
                "--device {}: no usable device ({why}); use --device cpu",
                name(arg)
            );
        }
    }
    Ok(d)
}

/// The first GPU adapter of the Vulkan or wgpu backend that answers: discrete, then
/// integrated, then virtual. Never the CPU adapter that wgpu's default falls back to (Mesa's
/// lavapipe): it crashes in monoba's kernels, and the CPU runs faster on Flex anyway.
fn hardware_adapter(arg: DeviceArg) -> Result<Device> {
    use burn::tensor::DeviceKind;
    let mut reasons = Vec::new();
    for kind in [
        DeviceKind::DiscreteGpu(0),
        DeviceKind::IntegratedGpu(0),
        DeviceKind::VirtualGpu(0),
    ] {
        let d = construct(arg, Some(kind.clone()))?;
        match monoba_core::device::answers(&d) {
            Ok(()) => return Ok(d),
            Err(why) => reasons.push(format!("{kind:?}: {why}")),
        }
    }
    bail!(
        "--device {}: no GPU adapter answers ({}); a CPU Vulkan implementation is not used: \
         use --device cpu",
        name(arg),
        reasons.join("; ")
    )
}

fn name(arg: DeviceArg) -> String {
    format!("{arg:?}").to_lowercase()
}

/// The device of `arg`; `kind` picks the adapter of the Vulkan and wgpu backends.
fn construct(arg: DeviceArg, kind: Option<burn::tensor::DeviceKind>) -> Result<Device> {
    #[cfg(any(feature = "vulkan", feature = "wgpu"))]
    let kind = kind.unwrap_or(burn::tensor::DeviceKind::DiscreteGpu(0));
    #[cfg(not(any(feature = "vulkan", feature = "wgpu")))]
    let _ = kind;
    match arg {
        DeviceArg::Cpu | DeviceArg::Auto => Ok(Device::flex()),
        #[cfg(feature = "vulkan")]
        DeviceArg::Vulkan => Ok(Device::vulkan(kind)),
        #[cfg(feature = "wgpu")]
        DeviceArg::Wgpu => Ok(Device::wgpu(kind)),
        #[cfg(feature = "cuda")]
        DeviceArg::Cuda => Ok(Device::cuda(0)),
        // burn 0.22 marks burn-tch deprecated (kept optional here); `Device::cpu` is CubeCL's.
        #[cfg(feature = "tch")]
        #[allow(deprecated)]
        DeviceArg::Tch => Ok(Device::libtorch()),
        #[allow(unreachable_patterns)]
        other => bail!(
            "--device {}: this binary was built without that backend (rebuild with \
             `cargo build --release -p monoba-cli --features {}`)",
            name(other),
            name(other)
        ),
    }
}

fn whose(path: monoba_core::kernels::KernelPath) -> &'static str {
    match path {
        monoba_core::kernels::KernelPath::Own => "monoba's kernels",
        monoba_core::kernels::KernelPath::Burn => "burn's ops",
    }
}

/// One line naming the device and backend, for the start of `train` and `predict`.
pub fn describe(device: &Device) -> String {
    let plain = device.clone().without_autodiff();
    if plain == Device::flex() {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        format!(
            "device: cpu (burn Flex; convolutions: {}, loss ops: {}; {} GEMMs; {threads} \
             threads)",
            whose(monoba_core::kernels::conv_path()),
            whose(monoba_core::kernels::loss_path()),
            monoba_core::kernels::simd_level()
        )
    } else {
        format!("device: {plain:?}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_backend_left_out_of_the_build_is_a_clear_error_and_auto_falls_back_to_the_cpu() {
        for arg in [
            DeviceArg::Vulkan,
            DeviceArg::Wgpu,
            DeviceArg::Cuda,
            DeviceArg::Tch,
        ] {
            if built_gpus().contains(&arg) || (arg == DeviceArg::Tch && cfg!(feature = "tch")) {
                continue;
            }
            let e = device(arg).unwrap_err().to_string();
            assert!(
                e.contains("built without that backend") && e.contains(&name(arg)),
                "{e}"
            );
        }
        if built_gpus().is_empty() {
            assert_eq!(device(DeviceArg::Auto).unwrap(), Device::flex());
        }
        assert!(describe(&Device::flex().autodiff()).starts_with("device: cpu"));
    }
}
