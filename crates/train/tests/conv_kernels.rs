//! The training step on monoba's kernels (the convolutions, and the loss ops: sampling, the
//! warp's coordinates, the photometric cost) against the same step on burn's ops (the path
//! before monoba had its own): 20 steps of the cpu-demo network and objective from the same
//! weights and batch, every loss term within 1e-4 relative at every step.

use burn::tensor::{Device, Tensor, TensorData};
use monoba_core::kernels::{set_conv_path, set_loss_path, KernelPath};
use monoba_core::{objective_gradients, Batch, LossBreakdown, MonobaModel};
use monoba_testkit::SplitMix64;
use monoba_train::config::TrainConfig;
use monoba_train::trainer::adam;

/// A batch of smooth random frames (a random gradient plus texture), so the photometric
/// terms have something to fit.
fn batch(config: &TrainConfig, device: &Device) -> Batch {
    let input = &config.model.input;
    let (b, n, h, w) = (
        config.batch_size,
        input.snippet_frames,
        input.height,
        input.width,
    );
    let mut rng = SplitMix64(5);
    let mut frames = Vec::with_capacity(b * n * 3 * h * w);
    for _ in 0..b * n * 3 {
        let (a, c, d) = (rng.next_f64(), rng.next_f64(), rng.next_f64());
        for y in 0..h {
            for x in 0..w {
                let texture = ((x as f64 * 0.7 + c * 6.0).sin() * (y as f64 * 0.9 + d).cos()) * 0.2;
                frames.push((0.3 + 0.4 * a * x as f64 / w as f64 + texture) as f32);
            }
        }
    }
    let f = w as f32 / 2.0;
    let k: Vec<f32> = (0..b)
        .flat_map(|_| {
            [
                f,
                0.0,
                (w as f32 - 1.0) / 2.0,
                0.0,
                f,
                (h as f32 - 1.0) / 2.0,
                0.0,
                0.0,
                1.0,
            ]
        })
        .collect();
    Batch::new(
        Tensor::from_data(TensorData::new(frames, [b, n, 3, h, w]), device),
        Tensor::from_data(TensorData::new(k, [b, 3, 3]), device),
    )
}

fn terms(bd: &LossBreakdown) -> [(&'static str, f64); 7] {
    [
        ("loss", bd.total),
        ("photometric_forward", bd.photometric_forward),
        ("photometric_backward", bd.photometric_backward),
        ("depth_consistency_forward", bd.depth_consistency_forward),
        ("depth_consistency_backward", bd.depth_consistency_backward),
        ("smoothness", bd.smoothness),
        ("scale_limit", bd.scale_limit),
    ]
}

#[test]
fn twenty_cpu_demo_steps_on_monobas_kernels_match_burns_ops() {
    // The paper's learning rate: at the demo's 1e-3 Adam amplifies rounding so fast that burn's
    // own ops on 1 and on 2 threads differ by 1e-5..5e-4 after 20 steps (measured in
    // experiments/2026-12-17-conv-kernels.md), so no tolerance there tells kernels apart.
    let mut config = TrainConfig::cpu_demo();
    config.schedule.learning_rate = 1e-4;
    let device = Device::flex().autodiff();
    let threads = config.resolved_step_threads(&device);
    let start = MonobaModel::new(&config.model, &device);
    let batch = batch(&config, &device);
    let run = |path: KernelPath| -> Vec<LossBreakdown> {
        set_conv_path(path);
        set_loss_path(path);
        let mut model = start.clone();
        let mut optim = adam(&config);
        let mut out = Vec::new();
        for _ in 0..20 {
            let (grads, bd) = objective_gradients(&model, &batch, threads, &config.objective);
            model = optim.step(config.schedule.learning_rate, model, grads);
            out.push(bd);
        }
        out
    };
    let reference = run(KernelPath::Burn);
    let ours = run(KernelPath::Own);
    set_conv_path(KernelPath::Own);
    set_loss_path(KernelPath::Own);
    assert!(
        (reference[19].total - reference[0].total).abs() > 1e-6,
        "the steps do not change the model: {:?}",
        reference.iter().map(|b| b.total).collect::<Vec<_>>()
    );
    for (step, (a, b)) in ours.iter().zip(&reference).enumerate() {
        for ((name, x), (_, y)) in terms(a).iter().zip(terms(b)) {
            let rel = (x - y).abs() / y.abs().max(1e-12);
            assert!(
                rel <= 1e-4 || (x - y).abs() <= 1e-9,
                "step {step}: {name} = {x} on monoba's kernels, {y} on burn's ({rel:e} relative)"
            );
        }
    }
}
