//! The GPU backends against the CPU: the paper's objective and its gradients on one snippet
//! batch, with the same weights, on Flex and on the GPU. Built only with `--features vulkan`
//! or `wgpu`; on a machine where no GPU answers it prints why and checks nothing else.
#![cfg(any(feature = "vulkan", feature = "wgpu"))]

use burn::module::Module;
use burn::tensor::{Device, DeviceKind, Tensor, TensorData};
use monoba_core::{objective, Batch, ModelConfig, MonobaModel, ObjectiveConfig};

/// The first discrete GPU: wgpu's default would fall back to a CPU Vulkan implementation
/// (Mesa's lavapipe), which is no GPU and crashes in these kernels.
fn gpu() -> Device {
    #[cfg(feature = "vulkan")]
    return Device::vulkan(DeviceKind::DiscreteGpu(0));
    #[cfg(not(feature = "vulkan"))]
    return Device::wgpu(DeviceKind::DiscreteGpu(0));
}

/// A deterministic snippet batch (2 snippets of 3 frames at 32x96), and its frames as a leaf
/// whose gradient passes through both networks and every loss.
fn batch(device: &Device) -> (Batch, Tensor<5>) {
    let (b, n, h, w) = (2, 3, 32, 96);
    let frames: Vec<f32> = (0..b * n * 3 * h * w)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
        .collect();
    let frames = Tensor::from_data(TensorData::new(frames, [b, n, 3, h, w]), device).require_grad();
    let k = [48.0f32, 0.0, 47.5, 0.0, 48.0, 15.5, 0.0, 0.0, 1.0].repeat(b);
    let batch = Batch::new(
        frames.clone(),
        Tensor::from_data(TensorData::new(k, [b, 3, 3]), device),
    );
    (batch, frames)
}

#[test]
fn the_objective_and_its_gradients_on_the_gpu_equal_the_cpus() {
    let gpu = gpu();
    if let Err(why) = monoba_core::device::answers(&gpu) {
        println!("skipped: no GPU answers on this machine ({why})");
        return;
    }
    let config = ModelConfig::paper_128x416().at_size(32, 96);
    let cpu = Device::flex().autodiff();
    let gpu = gpu.autodiff();
    cpu.seed(3);
    let on_cpu = MonobaModel::new(&config, &cpu);
    let on_gpu = on_cpu.clone().to_device(&gpu);
    let objective_config = ObjectiveConfig::new();
    let run = |model: &MonobaModel, device: &Device| {
        let (batch, frames) = batch(device);
        let (loss, terms) = objective(model, &batch, &objective_config);
        let grads = loss.backward();
        let grad = frames.grad(&grads).expect("the frames reach the objective");
        (terms, grad.into_data().try_to_vec::<f32>().unwrap())
    };
    let (terms_cpu, grad_cpu) = run(&on_cpu, &cpu);
    let (terms_gpu, grad_gpu) = run(&on_gpu, &gpu);
    let rel = (terms_cpu.total - terms_gpu.total).abs() / terms_cpu.total.abs();
    assert!(rel < 1e-4, "objective {terms_cpu:?} vs {terms_gpu:?}");
    let norm = grad_cpu.iter().map(|v| v.abs()).fold(0.0f32, f32::max);
    let err = grad_cpu
        .iter()
        .zip(&grad_gpu)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(
        err <= 1e-3 * norm,
        "max frame-gradient difference {err} of {norm}"
    );
}
