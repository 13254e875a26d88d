//! One full training step of the paper's objective on Flex, beside PyTorch eager.
//!
//! 3-frame snippets, batch 4, 128x416 (the paper's setting), forward + backward + Adam
//! (β = 0.9, 0.999), lr 1e-4. The PyTorch step is `reference/reference_train_step.py`, run in the
//! same process tree with the interpreter named by `MONOBA_PYTHON` (default `python3`); if it
//! cannot run (no torch), only burn's time is printed.
//!
//! `cargo bench -p monoba-core --bench train_step` (env: `MONOBA_BENCH_STEPS`, default 3;
//! `MONOBA_BENCH_BATCH`, `MONOBA_BENCH_HEIGHT`, `MONOBA_BENCH_WIDTH`, `MONOBA_BENCH_DIVISOR`
//! (network channels divided by it) to shrink it;
//! `MONOBA_CONV=burn` times burn's convolutions instead of monoba's, `MONOBA_LOSS_KERNELS=burn`
//! burn's loss ops (sampling, the warp's coordinates, the photometric cost);
//! `MONOBA_BENCH_BASELINE=1` first times the same steps on burn's ops throughout (the code
//! before monoba had its own kernels) and prints the speed-up;
//! `MONOBA_BENCH_PROFILE=1` adds a split of the step: networks alone, one warp, SSIM,
//! `avg_pool2d`, monoba's sampler and burn's `grid_sample_2d`);
//! `MONOBA_BENCH_DEVICE=vulkan` (built with `--features vulkan`) times the step on the GPU and
//! `MONOBA_REFERENCE_DEVICE=cuda` the PyTorch step on CUDA, as `scripts/gpu_check.sh` does).
//!
//! Results, and where the step's time goes: docs/benchmarks.md.

use std::process::Command;
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use monoba_core::kernels::{
    conv_path, loss_path, set_conv_path, set_loss_path, simd_level, KernelPath,
};
use monoba_core::{
    automatic_step_threads, objective, objective_gradients, Batch, ModelConfig, MonobaModel,
    ObjectiveConfig,
};

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// `MONOBA_BENCH_DEVICE`: `flex` (default); built with `--features vulkan`, `vulkan` (the
/// default GPU); built with `--features tch`, `tch` (LibTorch on the CPU).
fn bench_device() -> Device {
    match std::env::var("MONOBA_BENCH_DEVICE").as_deref() {
        Ok("flex") | Err(_) => Device::flex(),
        #[cfg(feature = "vulkan")]
        // The first discrete GPU, never wgpu's fallback to a CPU Vulkan implementation.
        Ok("vulkan") => Device::vulkan(burn::tensor::DeviceKind::DiscreteGpu(0)),
        // burn marks burn-tch deprecated; it is the optional LibTorch comparison here.
        #[cfg(feature = "tch")]
        #[allow(deprecated)]
        Ok("tch") => Device::libtorch(),
        Ok(other) => panic!(
            "MONOBA_BENCH_DEVICE={other}: flex, vulkan with --features vulkan, or tch with \
             --features tch"
        ),
    }
}

fn whose(path: KernelPath) -> &'static str {
    match path {
        KernelPath::Own => "monoba's",
        KernelPath::Burn => "burn's",
    }
}

fn main() {
    // As the CLI does (MONOBA_KEEP_FREED_MEMORY=0 for the allocator's defaults).
    println!(
        "freed memory kept for reuse: {}",
        monoba_core::kernels::memory::keep_freed_memory()
    );
    let steps = env_usize("MONOBA_BENCH_STEPS", 3);
    let b = env_usize("MONOBA_BENCH_BATCH", 4);
    let h = env_usize("MONOBA_BENCH_HEIGHT", 128);
    let w = env_usize("MONOBA_BENCH_WIDTH", 416);
    let n = 3;
    let model_config = ModelConfig::paper_128x416()
        .at_size(h, w)
        .narrowed(env_usize("MONOBA_BENCH_DIVISOR", 1), 4);
    let config = ObjectiveConfig::new();
    let learning_rate = 1e-4; // the paper's
    let device = bench_device().autodiff();
    let mut model = MonobaModel::new(&model_config, &device);
    let mut optim = AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8) // PyTorch's default, as the reference
        .init();

    // Deterministic pseudo-random frames in [0, 1].
    let mut state = 0x1234_5678_u64;
    let frames: Vec<f32> = (0..b * n * 3 * h * w)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect();
    let fx = w as f32 / 2.0;
    let k: Vec<f32> = (0..b)
        .flat_map(|_| {
            [
                fx,
                0.0,
                (w as f32 - 1.0) / 2.0,
                0.0,
                fx,
                (h as f32 - 1.0) / 2.0,
                0.0,
                0.0,
                1.0,
            ]
        })
        .collect();
    let batch = Batch::new(
        Tensor::from_data(TensorData::new(frames, [b, n, 3, h, w]), &device),
        Tensor::from_data(TensorData::new(k, [b, 3, 3]), &device),
    );

    // As `monoba train` runs a step: the batch split over the cores on Flex (0 = automatic).
    let threads = match env_usize("MONOBA_BENCH_THREADS", 0) {
        0 => automatic_step_threads(&device),
        t => t,
    };
    let mut step = |model: MonobaModel| -> (MonobaModel, f64, [f64; 3]) {
        let t0 = Instant::now();
        let (grads, bd, t1) = if threads > 1 {
            // Forward and backward run together on the threads: all of it is "backward".
            let (grads, bd) = objective_gradients(&model, &batch, threads, &config);
            (grads, bd, t0)
        } else {
            let (loss, bd) = objective(&model, &batch, &config);
            let t1 = Instant::now();
            (GradientsParams::from_grads(loss.backward(), &model), bd, t1)
        };
        let t2 = Instant::now();
        let model = optim.step(learning_rate, model, grads);
        let t3 = Instant::now();
        (
            model,
            bd.total,
            [
                (t1 - t0).as_secs_f64(),
                (t2 - t1).as_secs_f64(),
                (t3 - t2).as_secs_f64(),
            ],
        )
    };

    // One timed run of `steps` steps (after a warm-up step) with the convolutions on `paths.0`
    // and the loss ops on `paths.1`.
    let mut timed = |mut model: MonobaModel, paths: (KernelPath, KernelPath)| {
        set_conv_path(paths.0);
        set_loss_path(paths.1);
        let (m, loss0, _) = step(model); // warm-up
        model = m;
        let start = Instant::now();
        let mut parts = [0.0; 3];
        let mut loss = loss0;
        let mut burn_min = f64::INFINITY;
        for _ in 0..steps {
            let t0 = Instant::now();
            let (m, l, p) = step(model);
            burn_min = burn_min.min(t0.elapsed().as_secs_f64());
            model = m;
            loss = l;
            for i in 0..3 {
                parts[i] += p[i] / steps as f64;
            }
        }
        let burn_s = start.elapsed().as_secs_f64() / steps as f64;
        println!(
            "burn 0.22.1 {} ({threads} step threads, {} convolutions, {} loss ops): {burn_s:.3} \
             s/step, min {burn_min:.3} (forward {:.3}, backward {:.3}, adam {:.3}); B={b} N={n} \
             {h}x{w}; loss {loss0:.4} -> {loss:.4}",
            std::env::var("MONOBA_BENCH_DEVICE").unwrap_or_else(|_| "flex".into()),
            whose(paths.0),
            whose(paths.1),
            parts[0],
            parts[1],
            parts[2]
        );
        (model, burn_s, burn_min)
    };
    // The paths `MONOBA_CONV` and `MONOBA_LOSS_KERNELS` name (monoba's unless `=burn`), read
    // before the baseline sets its own.
    let main_paths = (conv_path(), loss_path());
    // burn's ops throughout first (the code before monoba's kernels), from the same initial
    // weights, when asked for.
    let baseline = if std::env::var("MONOBA_BENCH_BASELINE").as_deref() == Ok("1") {
        let (_, mean, min) = timed(model.clone(), (KernelPath::Burn, KernelPath::Burn));
        Some((mean, min))
    } else {
        None
    };
    println!("SIMD level of the GEMM kernels: {}", simd_level());
    let (m, burn_s, burn_min) = timed(model, main_paths);
    model = m;
    if let Some((mean, min)) = baseline {
        println!(
            "this step against burn's ops throughout: {:.2}x faster (means), {:.2}x (fastest steps)",
            mean / burn_s,
            min / burn_min
        );
    }

    if std::env::var("MONOBA_BENCH_PROFILE").is_ok() {
        profile(&model, &batch);
    }

    let python = std::env::var("MONOBA_PYTHON").unwrap_or_else(|_| "python3".into());
    let built_at = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../reference/reference_train_step.py"
    );
    // A bench binary carried to another machine finds the script from the working directory.
    let script = match std::path::Path::new(built_at).is_file() {
        true => built_at,
        false => "reference/reference_train_step.py",
    };
    let reference_device =
        std::env::var("MONOBA_REFERENCE_DEVICE").unwrap_or_else(|_| "cpu".into());
    let out = Command::new(&python)
        .args([
            script,
            "--batch",
            &b.to_string(),
            "--height",
            &h.to_string(),
        ])
        .args(["--width", &w.to_string(), "--steps", &steps.to_string()])
        .args(["--device", &reference_device])
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let field = |name: &str| {
                text.split_whitespace()
                    .find_map(|t| t.strip_prefix(name))
                    .and_then(|v| v.parse::<f64>().ok())
            };
            match (field("seconds_per_step="), field("min=")) {
                (Some(t), Some(t_min)) => println!(
                    "PyTorch eager:    {t:.3} s/step, min {t_min:.3} ({})\n\
                     ratio burn/PyTorch: {:.2}x (means), {:.2}x (fastest steps; the shared \
                     machine's other load inflates means)",
                    text.trim(),
                    burn_s / t,
                    burn_min / t_min
                ),
                _ => println!("PyTorch reference printed no time: {text}"),
            }
        }
        Ok(o) => println!(
            "PyTorch reference failed ({python}): {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ),
        Err(e) => println!("PyTorch reference not run ({python}: {e})"),
    }
}

/// Splits the step: the networks alone (forward, forward + backward of a plain sum) against
/// the whole objective, so the loss terms' share is the difference.
fn profile(model: &MonobaModel, batch: &Batch) {
    let [b, n, _, h, w] = batch.frames.dims();
    let images = batch.frames.clone().reshape([b * n, 3, h, w]);
    let time = |label: &str, f: &dyn Fn() -> f64| {
        let t0 = Instant::now();
        let v = f();
        println!(
            "  {label:<40} {:.3} s  ({v:.3e})",
            t0.elapsed().as_secs_f64()
        );
    };
    time("depth net forward (B*N images)", &|| {
        let out = model.depth.forward(images.clone());
        out.disparities[0].clone().sum().into_scalar::<f64>()
    });
    time("depth net forward + backward of sum", &|| {
        let out = model.depth.forward(images.clone());
        let s = out.disparities[0].clone().sum();
        let _ = s.backward();
        0.0
    });
    let a = images.clone().narrow(0, 0, b * (n - 1));
    let c = images.clone().narrow(0, b, b * (n - 1));
    time("pose net forward + backward of sum", &|| {
        let s = model.pose.forward(a.clone(), c.clone()).sum();
        let _ = s.backward();
        0.0
    });
    // One photometric warp at the super-resolution scale (2H x 2W), as the objective runs it
    // (4 per scale with the backward sequence, plus 6 depth-consistency warps).
    let (h2, w2) = (2 * h, 2 * w);
    let device = images.device();
    let src = monoba_core::nets::downsample2(Tensor::<4>::ones([b, 3, 2 * h2, 2 * w2], &device));
    let depth = Tensor::<4>::ones([b, 1, h2, w2], &device)
        .mul_scalar(5.0)
        .require_grad();
    let k = monoba_core::geometry::scale_intrinsics(batch.intrinsics.clone(), 2.0, 2.0);
    let pose =
        Tensor::<2>::from_floats([[0.1, 0.0, 0.2, 0.0, 0.01, 0.0]], &device).repeat_dim(0, b);
    time("one warp + photometric at 2H x 2W, fwd+bwd", &|| {
        let warp = monoba_core::geometry::inverse_warp(
            src.clone(),
            depth.clone(),
            monoba_core::geometry::pose_vector_to_transform(pose.clone()),
            k.clone(),
            monoba_core::geometry::invert_intrinsics(k.clone()),
            None,
        );
        let cost = monoba_core::losses::photometric_cost(warp.warped, src.clone(), 0.85);
        let _ = cost.sum().backward();
        0.0
    });
    time("one warp (sampling only) at 2H x 2W, fwd+bwd", &|| {
        let warp = monoba_core::geometry::inverse_warp(
            src.clone(),
            depth.clone(),
            monoba_core::geometry::pose_vector_to_transform(pose.clone()),
            k.clone(),
            monoba_core::geometry::invert_intrinsics(k.clone()),
            None,
        );
        let _ = warp.warped.sum().backward();
        0.0
    });
    let x = Tensor::<4>::random([b, 3, h2, w2], burn::tensor::Distribution::Default, &device)
        .require_grad();
    let y = Tensor::<4>::random([b, 3, h2, w2], burn::tensor::Distribution::Default, &device);
    time("ssim_dissimilarity at 2H x 2W, fwd+bwd", &|| {
        let _ = monoba_core::losses::ssim_dissimilarity(x.clone(), y.clone())
            .sum()
            .backward();
        0.0
    });
    time("avg_pool2d 3x3 s1 at 2H x 2W, fwd+bwd", &|| {
        let p = burn::tensor::module::avg_pool2d(
            x.clone(),
            burn::tensor::ops::AvgPoolOptions::new([3, 3]).with_stride([1, 1]),
        );
        let _ = p.sum().backward();
        0.0
    });
    time("elementwise mul+add at 2H x 2W, fwd+bwd", &|| {
        let _ = (x.clone() * y.clone() + y.clone()).sum().backward();
        0.0
    });
    // A warp-like grid: every pixel moved by up to 3 pixels.
    let moved = monoba_core::geometry::pixel_grid(h2, w2, &device, burn::tensor::DType::F32)
        .narrow(1, 0, 2)
        .repeat_dim(0, b)
        + Tensor::<3>::random(
            [b, 2, h2 * w2],
            burn::tensor::Distribution::Uniform(-3.0, 3.0),
            &device,
        );
    let grid = monoba_core::geometry::pixels_to_grid(moved, h2, w2, h2, w2)
        .detach()
        .require_grad();
    // The constant image is `y`, a fresh tensor: `detach` keeps a leaf's require-grad flag in
    // burn 0.22.1.
    type Sampler = fn(Tensor<4>, Tensor<4>) -> Tensor<4>;
    let ours: Sampler = monoba_core::geometry::sample_bilinear;
    let burns: Sampler = monoba_core::geometry::sample_bilinear_reference;
    for (label, sampler, image) in [
        ("sample_bilinear (monoba), constant image", ours, &y),
        ("burn grid_sample_2d, constant image", burns, &y),
        ("sample_bilinear (monoba), tracked image", ours, &x),
        ("burn grid_sample_2d, tracked image", burns, &x),
    ] {
        time(label, &|| {
            let _ = sampler(image.clone(), grid.clone()).sum().backward();
            0.0
        });
    }
    let img3 = Tensor::<4>::random([b, 3, h2, w2], burn::tensor::Distribution::Default, &device);
    let dep1 = Tensor::<4>::random([b, 1, h2, w2], burn::tensor::Distribution::Default, &device)
        .require_grad();
    time("grid_sample cat(image, depth) 4ch, fwd+bwd", &|| {
        let x = Tensor::cat(vec![img3.clone(), dep1.clone()], 1);
        let _ = monoba_core::geometry::sample_bilinear(x, grid.clone())
            .sum()
            .backward();
        0.0
    });
    time("grid_sample image 3ch + depth 1ch, fwd+bwd", &|| {
        let a = monoba_core::geometry::sample_bilinear(img3.clone(), grid.clone());
        let d = monoba_core::geometry::sample_bilinear(dep1.clone(), grid.clone());
        let _ = (a.sum() + d.sum()).backward();
        0.0
    });
    // Single layers of the DispNet at B*N = 12: forward alone, then forward + backward.
    let bn = b * n;
    for (label, cin, cout, k, stride, size) in [
        ("conv 7x7 s2 3->32 at HxW", 3, 32, 7, 2, (h, w)),
        ("conv 7x7 s1 32->32 at H/2", 32, 32, 7, 1, (h / 2, w / 2)),
        (
            "conv 3x3 s1 128->128 at H/8",
            128,
            128,
            3,
            1,
            (h / 8, w / 8),
        ),
    ] {
        let conv = burn::nn::conv::Conv2dConfig::new([cin, cout], [k, k])
            .with_stride([stride, stride])
            .with_padding(burn::nn::PaddingConfig2d::Explicit(
                k / 2,
                k / 2,
                k / 2,
                k / 2,
            ))
            .init(&device);
        let x = Tensor::<4>::random(
            [bn, cin, size.0, size.1],
            burn::tensor::Distribution::Default,
            &device,
        )
        .require_grad();
        time(&format!("{label} fwd"), &|| {
            conv.forward(x.clone()).sum().into_scalar::<f64>()
        });
        time(&format!("{label} fwd+bwd"), &|| {
            let _ = conv.forward(x.clone()).sum().backward();
            0.0
        });
    }
}
