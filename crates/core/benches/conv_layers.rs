//! Every convolution of DispNet (with the SR layer) and PoseNet at the paper's 128x416, as the
//! training step runs them (DispNet on B·N = 12 images, PoseNet on (N−1)·B = 8 pairs):
//! forward, input gradient and weight gradient, monoba's kernels beside burn-flex's ops and
//! PyTorch eager (`reference/reference_conv_layers.py`, same threads) in one run; then
//! DispNet + SR inference at batch 1 and 8 beside PyTorch, with GFLOP/s against the
//! machine's peak.
//!
//! `cargo bench -p monoba-core --bench conv_layers` (env: `MONOBA_PYTHON`, default `python3`;
//! `MONOBA_BENCH_REPEATS`, default 3 (fastest of); `MONOBA_BENCH_BURN=0` skips burn's column;
//! `MONOBA_BENCH_LAYERS=cnv1b,icnv2` times only the layers whose names end so;
//! `MONOBA_BENCH_IMAGES=1` gives every layer that batch (batch-1 inference's layers);
//! `MONOBA_BENCH_ROUNDS` (default 3) interleaved rounds of the inference timings;
//! `MONOBA_BENCH_PEAK_GFLOPS` the peak to print against, else cores × 2 FMA units × the f32
//! lanes of the CPU's widest vectors (16 with AVX-512, 8 with AVX2) × 2 flops × the clock
//! read from /proc/cpuinfo).
//!
//! The `gemm` column times monoba's forward with the direct (`kernels::direct`) and Winograd
//! (`kernels::winograd`) kernels switched off (im2col + GEMM), and each inference round times
//! the network without Winograd and on im2col + GEMM alone, so the paths compare in one run.

use std::io::Write;
use std::process::Command;
use std::time::Instant;

use burn::backend::flex::FlexTensor;
use burn::backend::ops::ModuleOps;
use burn::backend::Flex;
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::{Device, Tensor, TensorData};
use monoba_core::kernels::{conv as conv_kernels, direct, winograd, ConvKernels};
use monoba_core::nets::{
    DISPNET_DECODER_CHANNELS, DISPNET_ENCODER_CHANNELS, DISPNET_ENCODER_KERNELS, POSENET_CHANNELS,
    POSENET_KERNELS,
};
use monoba_core::ModelConfig;
use monoba_core::MonobaModel;

#[derive(Clone, Debug)]
struct Layer {
    name: String,
    transposed: bool,
    batch: usize,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    pad: usize,
    out_pad: usize,
    h: usize,
    w: usize,
}

impl Layer {
    fn out_size(&self) -> [usize; 2] {
        let f = |n: usize| {
            if self.transposed {
                (n - 1) * self.stride + self.k + self.out_pad - 2 * self.pad
            } else {
                (n + 2 * self.pad - self.k) / self.stride + 1
            }
        };
        [f(self.h), f(self.w)]
    }

    /// Multiply-adds × 2 of the forward pass (each gradient costs the same).
    fn flops(&self) -> f64 {
        let [oh, ow] = self.out_size();
        let pixels = if self.transposed {
            self.h * self.w
        } else {
            oh * ow
        };
        2.0 * (self.batch * self.cin * self.cout * self.k * self.k * pixels) as f64
    }

    fn json(&self) -> String {
        format!(
            "{{\"name\":\"{}\",\"transposed\":{},\"batch\":{},\"cin\":{},\"cout\":{},\"k\":{},\
             \"stride\":{},\"pad\":{},\"out_pad\":{},\"h\":{},\"w\":{}}}",
            self.name,
            self.transposed,
            self.batch,
            self.cin,
            self.cout,
            self.k,
            self.stride,
            self.pad,
            self.out_pad,
            self.h,
            self.w
        )
    }
}

fn conv(
    name: String,
    batch: usize,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    hw: [usize; 2],
) -> Layer {
    Layer {
        name,
        transposed: false,
        batch,
        cin,
        cout,
        k,
        stride,
        pad: k / 2,
        out_pad: 0,
        h: hw[0],
        w: hw[1],
    }
}

fn upconv(name: String, batch: usize, cin: usize, cout: usize, hw: [usize; 2]) -> Layer {
    Layer {
        name,
        transposed: true,
        batch,
        cin,
        cout,
        k: 3,
        stride: 2,
        pad: 1,
        out_pad: 1,
        h: hw[0],
        w: hw[1],
    }
}

/// The layers of `nets.rs` at `h x w`, in the order the forward pass runs them.
fn layers(h: usize, w: usize) -> Vec<Layer> {
    // The training step's batch (4 snippets of 3 frames, 2 pairs each), or
    // `MONOBA_BENCH_IMAGES` images and pairs (1: the layers as batch-1 inference runs them).
    let fixed = std::env::var("MONOBA_BENCH_IMAGES")
        .ok()
        .and_then(|v| v.parse::<usize>().ok());
    let images = fixed.unwrap_or(12);
    let pairs = fixed.unwrap_or(8);
    let half = |s: [usize; 2]| [s[0].div_ceil(2), s[1].div_ceil(2)];
    let mut out = Vec::new();
    let mut sizes = vec![[h, w]];
    let mut cin = 3;
    for (i, (&c, &k)) in DISPNET_ENCODER_CHANNELS
        .iter()
        .zip(&DISPNET_ENCODER_KERNELS)
        .enumerate()
    {
        let s = *sizes.last().unwrap();
        out.push(conv(format!("disp cnv{}", i + 1), images, cin, c, k, 2, s));
        out.push(conv(
            format!("disp cnv{}b", i + 1),
            images,
            c,
            c,
            k,
            1,
            half(s),
        ));
        sizes.push(half(s));
        cin = c;
    }
    let mut prev = cin;
    for (i, &c) in DISPNET_DECODER_CHANNELS.iter().enumerate() {
        let level = 7 - i;
        let coarse = sizes[level];
        let fine = sizes[level - 1];
        out.push(upconv(
            format!("disp upcnv{level}"),
            images,
            prev,
            c,
            coarse,
        ));
        let skip = if level > 1 {
            DISPNET_ENCODER_CHANNELS[level - 2]
        } else {
            0
        };
        let disp_in = usize::from(level <= 3);
        out.push(conv(
            format!("disp icnv{level}"),
            images,
            c + skip + disp_in,
            c,
            3,
            1,
            fine,
        ));
        if (2..=4).contains(&level) {
            out.push(conv(format!("disp head{level}"), images, c, 1, 3, 1, fine));
        }
        prev = c;
    }
    out.push(upconv(
        "disp SR".into(),
        images,
        DISPNET_DECODER_CHANNELS[6] + 3,
        1,
        [h, w],
    ));
    let mut s = [h, w];
    let mut cin = 6;
    for (i, (&c, &k)) in POSENET_CHANNELS.iter().zip(&POSENET_KERNELS).enumerate() {
        out.push(conv(format!("pose cnv{}", i + 1), pairs, cin, c, k, 2, s));
        s = half(s);
        cin = c;
    }
    out.push(conv("pose pred".into(), pairs, cin, 6, 1, 1, s));
    out
}

fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut state = seed;
    (0..n)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        })
        .collect()
}

fn flex(v: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(v, shape))
}

/// Fastest of `repeats` runs of `f`, in seconds (after one warm-up run).
fn fastest(repeats: usize, f: &mut dyn FnMut()) -> f64 {
    f();
    (0..repeats)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// [forward, input gradient, weight gradient] seconds of one layer, monoba's or burn's.
fn time_layer(l: &Layer, own: bool, repeats: usize, forward_only: bool) -> [f64; 3] {
    let [oh, ow] = l.out_size();
    let x_shape = vec![l.batch, l.cin, l.h, l.w];
    let (w_shape, y_shape) = if l.transposed {
        (vec![l.cin, l.cout, l.k, l.k], vec![l.batch, l.cout, oh, ow])
    } else {
        (vec![l.cout, l.cin, l.k, l.k], vec![l.batch, l.cout, oh, ow])
    };
    let x = flex(random(x_shape.iter().product(), 1), x_shape);
    let w = flex(random(w_shape.iter().product(), 2), w_shape);
    let dy = flex(random(y_shape.iter().product(), 3), y_shape);
    let co = ConvOptions::new([l.stride; 2], [l.pad; 2], [1, 1], 1);
    let to = ConvTransposeOptions::new([l.stride; 2], [l.pad; 2], [l.out_pad; 2], [1, 1], 1);
    let (x, w, dy) = (&x, &w, &dy);
    let mut forward = || {
        let y = match (l.transposed, own) {
            (false, true) => Flex::monoba_conv2d(x.clone(), w.clone(), co.clone()),
            (false, false) => Flex::conv2d(x.clone(), w.clone(), None, co.clone()),
            (true, true) => Flex::monoba_conv_transpose2d(x.clone(), w.clone(), to.clone()),
            (true, false) => Flex::conv_transpose2d(x.clone(), w.clone(), None, to.clone()),
        };
        std::hint::black_box(y);
    };
    let mut input_grad = || {
        let g = match (l.transposed, own) {
            (false, true) => {
                Flex::monoba_conv2d_x_backward(x.clone(), w.clone(), dy.clone(), co.clone())
            }
            (false, false) => Flex::conv2d_x_backward(x.clone(), w.clone(), dy.clone(), co.clone()),
            (true, true) => Flex::monoba_conv_transpose2d_x_backward(
                x.clone(),
                w.clone(),
                dy.clone(),
                to.clone(),
            ),
            (true, false) => Flex::conv_transpose2d_x_backward(w.clone(), dy.clone(), to.clone()),
        };
        std::hint::black_box(g);
    };
    let mut weight_grad = || {
        let g = match (l.transposed, own) {
            (false, true) => {
                Flex::monoba_conv2d_weight_backward(x.clone(), w.clone(), dy.clone(), co.clone())
            }
            (false, false) => {
                Flex::conv2d_weight_backward(x.clone(), w.clone(), dy.clone(), co.clone())
            }
            (true, true) => Flex::monoba_conv_transpose2d_weight_backward(
                x.clone(),
                w.clone(),
                dy.clone(),
                to.clone(),
            ),
            (true, false) => {
                Flex::conv_transpose2d_weight_backward(x.clone(), w.clone(), dy.clone(), to.clone())
            }
        };
        std::hint::black_box(g);
    };
    if forward_only {
        return [fastest(repeats, &mut forward), f64::NAN, f64::NAN];
    }
    [
        fastest(repeats, &mut forward),
        fastest(repeats, &mut input_grad),
        fastest(repeats, &mut weight_grad),
    ]
}

/// `f()` with the direct and the Winograd kernels switched off: im2col + GEMM throughout.
fn on_gemm_only<R>(f: impl FnOnce() -> R) -> R {
    let (direct_on, wino_on) = (direct::chosen().is_some(), winograd::enabled());
    direct::set_enabled(false);
    winograd::set_enabled(false);
    let r = f();
    direct::set_enabled(direct_on);
    winograd::set_enabled(wino_on);
    r
}

/// Peak f32 GFLOP/s: `MONOBA_BENCH_PEAK_GFLOPS`, else cores × 2 FMA units × the vector lanes × 2 ×
/// the clock in /proc/cpuinfo's model name ("@ 2.00GHz") or its "cpu MHz".
fn peak_gflops() -> (f64, String) {
    if let Some(p) = std::env::var("MONOBA_BENCH_PEAK_GFLOPS")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        return (p, "MONOBA_BENCH_PEAK_GFLOPS".into());
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let from_name = info
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split('@').nth(1))
        .and_then(|s| s.trim().trim_end_matches("GHz").parse::<f64>().ok());
    let from_mhz = info
        .lines()
        .find(|l| l.starts_with("cpu MHz"))
        .and_then(|l| l.split(':').nth(1))
        .and_then(|s| s.trim().parse::<f64>().ok())
        .map(|m| m / 1000.0);
    let ghz = from_name.or(from_mhz).unwrap_or(2.0);
    // f32 lanes of the widest vectors the GEMMs run on this CPU.
    let (lanes, unit) = match monoba_core::kernels::simd_level() {
        "avx512f" => (16.0, "AVX-512"),
        "avx2+fma" => (8.0, "AVX2"),
        _ => (4.0, "SSE"),
    };
    (
        cores * 2.0 * lanes * 2.0 * ghz,
        format!("{cores} cores x 2 FMA x {lanes} lanes x 2 x {ghz:.2} GHz ({unit})"),
    )
}

fn main() {
    // As the CLI does (MONOBA_KEEP_FREED_MEMORY=0 for the allocator's defaults).
    println!(
        "freed memory kept for reuse: {}",
        monoba_core::kernels::memory::keep_freed_memory()
    );
    let repeats = std::env::var("MONOBA_BENCH_REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let with_burn = std::env::var("MONOBA_BENCH_BURN").as_deref() != Ok("0");
    let (h, w) = (128, 416);
    let only = std::env::var("MONOBA_BENCH_LAYERS").ok();
    let layers: Vec<Layer> = layers(h, w)
        .into_iter()
        .filter(|l| {
            only.as_deref()
                .is_none_or(|o| o.split(',').any(|n| l.name.ends_with(n)))
        })
        .collect();

    // PyTorch's side first (it prints one JSON-free line per layer: name and three times).
    let spec = std::env::temp_dir().join(format!("monoba-conv-layers-{}.json", std::process::id()));
    {
        let mut f = std::fs::File::create(&spec).expect("the layer list is written");
        let items: Vec<String> = layers.iter().map(Layer::json).collect();
        writeln!(f, "[{}]", items.join(",\n")).expect("the layer list is written");
    }
    let python = std::env::var("MONOBA_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../reference/reference_conv_layers.py"
    );
    let torch = Command::new(&python)
        .args([
            script,
            "--layers",
            spec.to_str().unwrap(),
            "--repeats",
            &repeats.to_string(),
        ])
        .args(["--height", &h.to_string(), "--width", &w.to_string()])
        .output();
    let _ = std::fs::remove_file(&spec);
    let torch_text = match &torch {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).to_string(),
        Ok(o) => {
            println!(
                "PyTorch reference failed: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            String::new()
        }
        Err(e) => {
            println!("PyTorch reference not run ({python}: {e})");
            String::new()
        }
    };
    let torch_times = |name: &str| -> Option<[f64; 3]> {
        let line = torch_text
            .lines()
            .find(|l| l.split('\t').next() == Some(name))?;
        let v: Vec<f64> = line
            .split('\t')
            .skip(1)
            .filter_map(|t| t.parse().ok())
            .collect();
        (v.len() == 3).then(|| [v[0], v[1], v[2]])
    };
    if let Some(header) = torch_text.lines().find(|l| l.starts_with("torch ")) {
        println!("{header}");
    }

    println!(
        "\nper layer, ms (fastest of {repeats}); ratio = monoba / PyTorch\n\
         {:<14} {:>24} | {:>8} {:>8} {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8} | {:>5} {:>5} {:>5}",
        "layer", "shape", "fwd", "gemm", "dx", "dw", "col2im", "burn fwd", "dx", "dw", "torch fwd", "dx", "dw", "fwd", "dx", "dw"
    );
    let mut sums = [[0.0f64; 3]; 3];
    let mut gemm_sum = 0.0;
    for l in &layers {
        let ours = time_layer(l, true, repeats, false);
        let gemm = on_gemm_only(|| time_layer(l, true, repeats, true)[0]);
        gemm_sum += gemm;
        // The pass the phase split changes (a transposed layer's forward, a convolution's
        // input gradient) with the split off: im2col's col2im.
        let col2im = if l.stride > 1 {
            conv_kernels::set_phase_split(false);
            // A transposed layer's forward alone; a convolution's input gradient needs all three.
            let t = time_layer(l, true, repeats, l.transposed);
            conv_kernels::set_phase_split(true);
            if l.transposed {
                t[0]
            } else {
                t[1]
            }
        } else {
            f64::NAN
        };
        let burn = if with_burn {
            time_layer(l, false, 1, false)
        } else {
            [f64::NAN; 3]
        };
        let torch = torch_times(&l.name).unwrap_or([f64::NAN; 3]);
        for i in 0..3 {
            sums[0][i] += ours[i];
            sums[1][i] += burn[i];
            sums[2][i] += torch[i];
        }
        let ms = |v: f64| v * 1e3;
        println!(
            "{:<14} {:>24} | {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} | {:>8.2} {:>8.2} {:>8.2} | {:>8.2} {:>8.2} {:>8.2} | {:>5.2} {:>5.2} {:>5.2}",
            l.name,
            format!("{}x{}>{} k{}s{} {}x{}", l.batch, l.cin, l.cout, l.k, l.stride, l.h, l.w),
            ms(ours[0]), ms(gemm), ms(ours[1]), ms(ours[2]), ms(col2im),
            ms(burn[0]), ms(burn[1]), ms(burn[2]),
            ms(torch[0]), ms(torch[1]), ms(torch[2]),
            ours[0] / torch[0], ours[1] / torch[1], ours[2] / torch[2],
        );
    }
    let ms = |v: f64| v * 1e3;
    println!(
        "{:<14} {:>24} | {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8} | {:>8.1} {:>8.1} {:>8.1} | {:>8.1} {:>8.1} {:>8.1} | {:>5.2} {:>5.2} {:>5.2}",
        "total", "",
        ms(sums[0][0]), ms(gemm_sum), ms(sums[0][1]), ms(sums[0][2]), "",
        ms(sums[1][0]), ms(sums[1][1]), ms(sums[1][2]),
        ms(sums[2][0]), ms(sums[2][1]), ms(sums[2][2]),
        sums[0][0] / sums[2][0], sums[0][1] / sums[2][1], sums[0][2] / sums[2][2],
    );
    let total_flops: f64 = layers.iter().map(|l| 3.0 * l.flops()).sum();
    let (peak, how) = peak_gflops();
    let all = sums[0].iter().sum::<f64>();
    println!(
        "all convolutions, forward + both gradients: {:.1} GFLOP in {:.3} s = {:.1} GFLOP/s \
         ({:.0}% of the {:.0} GFLOP/s peak: {how})",
        total_flops / 1e9,
        all,
        total_flops / 1e9 / all,
        100.0 * total_flops / 1e9 / all / peak,
        peak
    );

    // Inference: DispNet + SR, the whole network, batch 1 and 8, in interleaved rounds (one
    // PyTorch run, then monoba's, per round): this machine's speed drifts by more than the
    // difference being measured, so only a ratio within one round means anything.
    let device = Device::flex();
    let model = MonobaModel::new(&ModelConfig::paper_128x416(), &device);
    // Over every layer of the network, whatever MONOBA_BENCH_LAYERS kept for the table.
    let disp_flops: f64 = self::layers(h, w)
        .iter()
        .filter(|l| l.name.starts_with("disp"))
        .map(|l| l.flops() / l.batch as f64)
        .sum();
    let rounds = std::env::var("MONOBA_BENCH_ROUNDS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or(3)
        .max(1);
    let batches = [1usize, 8];
    let mut ratios: Vec<Vec<f64>> = vec![Vec::new(); batches.len()];
    let mut best = [[f64::INFINITY; 2]; 2];
    println!();
    for round in 0..rounds {
        // Round 0 reuses the PyTorch run that timed the layers.
        let torch = if round == 0 {
            torch_text.clone()
        } else {
            torch_inference(&python, script, repeats, h, w)
        };
        for (bi, &batch) in batches.iter().enumerate() {
            let images = Tensor::<4>::from_data(
                TensorData::new(
                    random(batch * 3 * h * w, 4)
                        .iter()
                        .map(|v| v + 0.5)
                        .collect::<Vec<f32>>(),
                    [batch, 3, h, w],
                ),
                &device,
            );
            let mut run = || {
                let out = model.depth.forward(images.clone());
                std::hint::black_box(out.disparities[0].clone().into_data());
            };
            let ours = fastest(repeats, &mut run);
            let wino_on = winograd::enabled();
            winograd::set_enabled(false);
            let direct_only = fastest(repeats, &mut run);
            winograd::set_enabled(wino_on);
            let gemm = on_gemm_only(|| fastest(repeats, &mut run));
            println!(
                "round {} batch {batch}: monoba {:.1} ms with the direct and Winograd kernels, \
                 {:.1} ms without Winograd ({:.2}x), {:.1} ms on im2col + GEMM alone ({:.2}x)",
                round + 1,
                ours * 1e3,
                direct_only * 1e3,
                direct_only / ours,
                gemm * 1e3,
                gemm / ours
            );
            let t = torch
                .lines()
                .find(|l| l.starts_with(&format!("inference{batch}\t")))
                .and_then(|l| l.split('\t').nth(1))
                .and_then(|v| v.parse::<f64>().ok());
            best[bi][0] = best[bi][0].min(ours);
            let gflops = disp_flops * batch as f64 / 1e9;
            match t {
                Some(t) => {
                    best[bi][1] = best[bi][1].min(t);
                    ratios[bi].push(ours / t);
                    println!(
                        "round {} inference DispNet+SR batch {batch} at {h}x{w}: monoba {:.1} ms \
                         ({:.1} GFLOP/s, {:.0}% of peak), PyTorch {:.1} ms ({:.1} GFLOP/s); \
                         ratio {:.2}x",
                        round + 1,
                        ours * 1e3,
                        gflops / ours,
                        100.0 * gflops / ours / peak,
                        t * 1e3,
                        gflops / t,
                        ours / t
                    )
                }
                None => println!(
                    "round {} inference DispNet+SR batch {batch} at {h}x{w}: monoba {:.1} ms \
                     ({:.1} GFLOP/s)",
                    round + 1,
                    ours * 1e3,
                    gflops / ours
                ),
            }
        }
    }
    for (bi, &batch) in batches.iter().enumerate() {
        let mut r = ratios[bi].clone();
        if r.is_empty() {
            continue;
        }
        r.sort_by(f64::total_cmp);
        println!(
            "inference batch {batch}: median ratio of {} rounds {:.2}x (rounds {:.2}x..{:.2}x); \
             fastest monoba {:.1} ms, fastest PyTorch {:.1} ms",
            r.len(),
            r[r.len() / 2],
            r[0],
            r[r.len() - 1],
            best[bi][0] * 1e3,
            best[bi][1] * 1e3
        );
    }
}

/// One PyTorch run of the inference timings alone (an empty layer list).
fn torch_inference(python: &str, script: &str, repeats: usize, h: usize, w: usize) -> String {
    let spec = std::env::temp_dir().join(format!("monoba-inference-{}.json", std::process::id()));
    if std::fs::write(&spec, "[]").is_err() {
        return String::new();
    }
    let out = Command::new(python)
        .args([script, "--layers", spec.to_str().unwrap_or_default()])
        .args(["--repeats", &repeats.to_string()])
        .args(["--height", &h.to_string(), "--width", &w.to_string()])
        .output();
    let _ = std::fs::remove_file(&spec);
    match out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).to_string(),
        _ => String::new(),
    }
}
