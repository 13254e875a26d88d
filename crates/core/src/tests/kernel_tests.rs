//! monoba's convolution kernels against burn's ops (values and both gradients, f32, on every
//! kernel/stride/padding the networks use plus odd sizes), against central finite
//! differences in f64, and across thread counts.

use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::{Device, Tensor, TensorData};

use super::common::{grad_check, t64, Rng};
use crate::geometry::to_f64_vec;
use crate::kernels::{conv2d, conv_transpose2d};

/// One convolution to test: `[batch, C_in, H, W]` with a `k x k` kernel to `C_out` channels.
#[derive(Clone, Copy, Debug)]
struct Case {
    batch: usize,
    channels: [usize; 2],
    kernel: usize,
    stride: usize,
    /// `(begin, end)` padding of both spatial dimensions.
    padding: (usize, usize),
    size: [usize; 2],
}

impl Case {
    fn conv(
        batch: usize,
        channels: [usize; 2],
        kernel: usize,
        stride: usize,
        size: [usize; 2],
    ) -> Case {
        let p = kernel / 2;
        Case {
            batch,
            channels,
            kernel,
            stride,
            padding: (p, p),
            size,
        }
    }

    fn options(&self) -> ConvOptions<2> {
        ConvOptions::new_with_padding([self.stride; 2], [self.padding, self.padding], [1, 1], 1)
    }
}

/// Every convolution shape family of DispNet, the SR head and PoseNet (kernel, stride,
/// `SAME` padding), at small sizes, plus odd sizes, asymmetric padding, a 1x1 head and a
/// layer large enough to be cut into several bands.
fn conv_cases() -> Vec<Case> {
    vec![
        Case::conv(2, [3, 4], 7, 2, [13, 17]),
        Case::conv(2, [4, 4], 7, 1, [7, 9]),
        Case::conv(1, [4, 5], 5, 2, [9, 12]),
        Case::conv(3, [5, 5], 5, 1, [6, 7]),
        Case::conv(2, [5, 6], 3, 2, [5, 8]),
        Case::conv(2, [6, 6], 3, 1, [5, 5]),
        Case::conv(2, [7, 1], 3, 1, [8, 10]),
        Case::conv(2, [6, 3], 1, 1, [3, 5]),
        Case::conv(1, [3, 2], 3, 2, [1, 1]),
        Case::conv(5, [2, 3], 3, 1, [4, 3]),
        Case::conv(5, [3, 4], 3, 1, [12, 12]),
        Case {
            batch: 2,
            channels: [3, 4],
            kernel: 3,
            stride: 2,
            padding: (0, 1),
            size: [8, 9],
        },
        Case {
            batch: 1,
            channels: [2, 3],
            kernel: 4,
            stride: 3,
            padding: (2, 0),
            size: [11, 10],
        },
        Case::conv(2, [16, 4], 7, 1, [20, 64]),
        Case::conv(1, [16, 4], 7, 1, [20, 64]),
        // Rows wide enough for the direct kernel, with partial channel and pixel tiles.
        Case::conv(2, [5, 13], 5, 1, [9, 40]),
        Case::conv(1, [3, 8], 7, 2, [20, 60]),
        // Strided, with enough channels and pixels for the input gradient's phase split.
        Case::conv(2, [8, 5], 3, 2, [34, 33]),
        Case::conv(1, [9, 4], 5, 2, [36, 40]),
        // 3x3 stride-1 layers with enough channels and outputs for Winograd (forward and
        // input gradient), planes not a multiple of its 4x4 tiles, channels not of its lanes.
        Case::conv(2, [32, 32], 3, 1, [20, 24]),
        Case::conv(1, [33, 40], 3, 1, [16, 30]),
        Case {
            batch: 2,
            channels: [32, 35],
            kernel: 3,
            stride: 1,
            padding: (0, 2),
            size: [19, 23],
        },
        // A 5x5 stride-1 layer for Winograd's F(2x2, 5x5), an odd plane.
        Case::conv(1, [32, 33], 5, 1, [13, 17]),
        // A 5x5 kernel over a one-pixel input: every tap but the centre reads padding.
        Case::conv(2, [2, 3], 5, 1, [1, 1]),
    ]
}

/// Convolutions the direct kernel takes (rows of at least `direct::MIN_WIDTH` outputs): every
/// stride and kernel of the networks, partial tiles of channels (1, 5, 13 outputs against
/// blocks of 8 and 6) and of pixels, asymmetric padding and a stride of 3.
fn direct_cases() -> Vec<Case> {
    vec![
        Case::conv(2, [3, 8], 7, 2, [20, 60]),
        Case::conv(1, [4, 13], 7, 1, [9, 37]),
        Case::conv(2, [5, 5], 5, 2, [11, 81]),
        Case::conv(1, [6, 16], 5, 1, [6, 64]),
        Case::conv(2, [7, 9], 3, 2, [7, 57]),
        Case::conv(1, [16, 1], 3, 1, [5, 33]),
        Case::conv(3, [2, 7], 3, 1, [4, 24]),
        Case {
            batch: 2,
            channels: [3, 4],
            kernel: 3,
            stride: 2,
            padding: (0, 1),
            size: [8, 70],
        },
        Case {
            batch: 1,
            channels: [2, 3],
            kernel: 4,
            stride: 3,
            padding: (2, 0),
            size: [11, 100],
        },
    ]
}

/// A transposed convolution to test: stride 2, 3x3, padding 1, output padding 1 as the
/// decoder and the SR layer use it, and other combinations.
#[derive(Clone, Copy, Debug)]
struct TransposedCase {
    batch: usize,
    channels: [usize; 2],
    kernel: usize,
    stride: usize,
    padding: usize,
    padding_out: usize,
    size: [usize; 2],
}

impl TransposedCase {
    fn options(&self) -> ConvTransposeOptions<2> {
        ConvTransposeOptions::new(
            [self.stride; 2],
            [self.padding; 2],
            [self.padding_out; 2],
            [1, 1],
            1,
        )
    }
}

fn transposed_cases() -> Vec<TransposedCase> {
    let decoder = |batch, channels, size| TransposedCase {
        batch,
        channels,
        kernel: 3,
        stride: 2,
        padding: 1,
        padding_out: 1,
        size,
    };
    vec![
        decoder(2, [6, 4], [3, 5]),
        decoder(1, [5, 3], [1, 1]),
        decoder(3, [19, 1], [4, 7]),
        decoder(2, [16, 8], [24, 40]),
        // Enough output channels and input pixels for the phase split.
        decoder(1, [6, 9], [17, 20]),
        // Stride 1 with enough channels and pixels that its forward pass runs on Winograd.
        TransposedCase {
            batch: 2,
            channels: [32, 33],
            kernel: 3,
            stride: 1,
            padding: 1,
            padding_out: 0,
            size: [17, 20],
        },
        TransposedCase {
            batch: 2,
            channels: [3, 4],
            kernel: 3,
            stride: 1,
            padding: 1,
            padding_out: 0,
            size: [5, 6],
        },
        TransposedCase {
            batch: 1,
            channels: [4, 2],
            kernel: 2,
            stride: 2,
            padding: 0,
            padding_out: 0,
            size: [3, 4],
        },
        TransposedCase {
            batch: 2,
            channels: [2, 3],
            kernel: 5,
            stride: 3,
            padding: 2,
            padding_out: 2,
            size: [4, 3],
        },
    ]
}

fn random(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.next_f64() as f32 * 2.0 - 1.0).collect()
}

fn t32<const D: usize>(v: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn host(t: Tensor<4>) -> Vec<f64> {
    to_f64_vec(t)
}

/// max |a − b| / max |b| (0 when both are zero).
fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let diff = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    if scale == 0.0 {
        diff
    } else {
        diff / scale
    }
}

/// Output, input gradient, weight gradient and bias gradient of `sum(op(x, w, b) · upstream)`.
type Results = [Vec<f64>; 4];

fn run(
    x: &[f32],
    x_shape: [usize; 4],
    w: &[f32],
    w_shape: [usize; 4],
    b: &[f32],
    upstream_seed: u64,
    op: impl Fn(Tensor<4>, Tensor<4>, Option<Tensor<1>>) -> Tensor<4>,
) -> Results {
    let device = Device::flex().autodiff();
    let xt = t32(x.to_vec(), x_shape, &device).require_grad();
    let wt = t32(w.to_vec(), w_shape, &device).require_grad();
    let bt = t32(b.to_vec(), [b.len()], &device).require_grad();
    let y = op(xt.clone(), wt.clone(), Some(bt.clone()));
    let mut rng = Rng(upstream_seed);
    let up = t32(
        random(&mut rng, y.dims().iter().product()),
        y.dims(),
        &device,
    );
    let grads = (y.clone() * up).sum().backward();
    [
        host(y),
        host(xt.grad(&grads).expect("input gradient")),
        host(wt.grad(&grads).expect("weight gradient")),
        to_f64_vec(bt.grad(&grads).expect("bias gradient")),
    ]
}

fn assert_close(case: &str, ours: &Results, reference: &Results) {
    for (name, (a, b)) in [
        "output",
        "input gradient",
        "weight gradient",
        "bias gradient",
    ]
    .iter()
    .zip(ours.iter().zip(reference))
    {
        let e = rel_err(a, b);
        assert!(
            e <= 1e-4,
            "{case}: {name} differs from burn's by {e:e} (relative)"
        );
    }
}

#[test]
fn conv2d_matches_burn_in_value_and_both_gradients() {
    for (i, case) in conv_cases().into_iter().enumerate() {
        let mut rng = Rng(100 + i as u64);
        let [cin, cout] = case.channels;
        let x_shape = [case.batch, cin, case.size[0], case.size[1]];
        let w_shape = [cout, cin, case.kernel, case.kernel];
        let x = random(&mut rng, x_shape.iter().product());
        let w = random(&mut rng, w_shape.iter().product());
        let b = random(&mut rng, cout);
        let o = case.options();
        let ours = run(&x, x_shape, &w, w_shape, &b, 7, |x, w, b| {
            conv2d(x, w, b, o.clone())
        });
        let reference = run(&x, x_shape, &w, w_shape, &b, 7, |x, w, b| {
            burn::tensor::module::conv2d(x, w, b, o.clone())
        });
        assert_eq!(ours[0].len(), reference[0].len(), "{case:?}: output size");
        assert_close(&format!("{case:?}"), &ours, &reference);
    }
}

/// The cases above meant for Winograd take it, so the comparison with burn covers it.
#[test]
fn the_winograd_cases_run_on_winograd() {
    use crate::kernels::{conv::ConvGeometry, winograd};
    let geometry = |c: &Case| {
        ConvGeometry::convolution(
            c.channels,
            [c.kernel; 2],
            [c.stride; 2],
            [c.padding; 2],
            c.size,
        )
    };
    let taking: Vec<Case> = conv_cases()
        .into_iter()
        .filter(|c| winograd::suits(&geometry(c), c.batch))
        .collect();
    assert_eq!(taking.len(), 4, "Winograd cases: {taking:?}");
    // The input gradient's convolution (channels swapped) takes it as well.
    for c in &taking {
        let [cin, cout] = c.channels;
        let turned = Case {
            channels: [cout, cin],
            padding: (c.kernel - 1 - c.padding.0, c.kernel - 1 - c.padding.1),
            size: geometry(c).output,
            ..*c
        };
        assert!(winograd::suits(&geometry(&turned), c.batch), "{turned:?}");
    }
}

#[test]
fn direct_kernel_matches_burn_on_every_vector_unit_of_this_cpu() {
    use crate::kernels::conv::ConvGeometry;
    use crate::kernels::direct::{self, Isa};
    let isas: Vec<Isa> = match Isa::detect() {
        Some(Isa::Avx512) => vec![Isa::Avx512, Isa::Avx2Fma],
        Some(Isa::Avx2Fma) => vec![Isa::Avx2Fma],
        None => {
            println!("skipped: this CPU has neither AVX-512 nor AVX2+FMA");
            return;
        }
    };
    let device = Device::flex();
    for (i, case) in direct_cases().into_iter().enumerate() {
        let mut rng = Rng(500 + i as u64);
        let [cin, cout] = case.channels;
        let x_shape = [case.batch, cin, case.size[0], case.size[1]];
        let w_shape = [cout, cin, case.kernel, case.kernel];
        let x = random(&mut rng, x_shape.iter().product());
        let w = random(&mut rng, w_shape.iter().product());
        let b = random(&mut rng, cout);
        let reference = host(burn::tensor::module::conv2d(
            t32(x.clone(), x_shape, &device),
            t32(w.clone(), w_shape, &device),
            Some(t32(b.clone(), [cout], &device)),
            case.options(),
        ));
        let g = ConvGeometry::convolution(
            case.channels,
            [case.kernel; 2],
            [case.stride; 2],
            [case.padding; 2],
            case.size,
        );
        assert!(direct::fits(&g), "{case:?} is not a direct-kernel case");
        for &isa in &isas {
            let mut y = vec![f32::NAN; reference.len()];
            direct::conv2d(isa, &g, case.batch, &x, &w, Some(&b), &mut y);
            let ours: Vec<f64> = y.iter().map(|v| *v as f64).collect();
            let e = rel_err(&ours, &reference);
            assert!(
                e <= 1e-5,
                "{case:?} on {isa:?}: differs from burn's by {e:e}"
            );
        }
    }
}

#[test]
fn conv_transpose2d_matches_burn_in_value_and_both_gradients() {
    for (i, case) in transposed_cases().into_iter().enumerate() {
        let mut rng = Rng(200 + i as u64);
        let [cin, cout] = case.channels;
        let x_shape = [case.batch, cin, case.size[0], case.size[1]];
        let w_shape = [cin, cout, case.kernel, case.kernel];
        let x = random(&mut rng, x_shape.iter().product());
        let w = random(&mut rng, w_shape.iter().product());
        let b = random(&mut rng, cout);
        let o = case.options();
        let ours = run(&x, x_shape, &w, w_shape, &b, 9, |x, w, b| {
            conv_transpose2d(x, w, b, o.clone())
        });
        let reference = run(&x, x_shape, &w, w_shape, &b, 9, |x, w, b| {
            burn::tensor::module::conv_transpose2d(x, w, b, o.clone())
        });
        assert_eq!(ours[0].len(), reference[0].len(), "{case:?}: output size");
        assert_close(&format!("{case:?}"), &ours, &reference);
    }
}

/// `sum(op(x, w) · upstream)` in f64 as a function of `x` (`wrt_input`) or of `w`, checked
/// against central finite differences.
fn check_f64(
    name: &str,
    x_shape: [usize; 4],
    w_shape: [usize; 4],
    op: impl Fn(Tensor<4>, Tensor<4>) -> Tensor<4>,
) {
    let mut rng = Rng(300);
    let x0: Vec<f64> = (0..x_shape.iter().product())
        .map(|_| rng.next_f64() - 0.5)
        .collect();
    let w0: Vec<f64> = (0..w_shape.iter().product())
        .map(|_| rng.next_f64() - 0.5)
        .collect();
    let plain = Device::flex();
    let out_dims = op(
        t64(x0.clone(), x_shape, &plain),
        t64(w0.clone(), w_shape, &plain),
    )
    .dims();
    let up: Vec<f64> = (0..out_dims.iter().product())
        .map(|_| rng.next_f64() - 0.5)
        .collect();
    let objective = |device: &Device, y: Tensor<4>| (y * t64(up.clone(), out_dims, device)).sum();
    let by_input = grad_check(&x0, x_shape, 1e-6, None, |d, x| {
        objective(d, op(x, t64(w0.clone(), w_shape, d)))
    });
    assert!(
        by_input.max_rel_err < 1e-7,
        "{name}: input gradient {by_input:?}"
    );
    let by_weight = grad_check(&w0, w_shape, 1e-6, None, |d, w| {
        objective(d, op(t64(x0.clone(), x_shape, d), w))
    });
    assert!(
        by_weight.max_rel_err < 1e-7,
        "{name}: weight gradient {by_weight:?}"
    );
}

#[test]
fn conv_gradients_match_finite_differences_in_f64() {
    for (k, s) in [(7, 2), (5, 1), (3, 2), (3, 1), (1, 1)] {
        let o = ConvOptions::new([s, s], [k / 2, k / 2], [1, 1], 1);
        check_f64(
            &format!("conv2d k{k} s{s}"),
            [2, 2, 6, 5],
            [3, 2, k, k],
            move |x, w| conv2d(x, w, None, o.clone()),
        );
    }
    let o = ConvTransposeOptions::new([2, 2], [1, 1], [1, 1], [1, 1], 1);
    check_f64(
        "conv_transpose2d k3 s2",
        [2, 3, 3, 4],
        [3, 2, 3, 3],
        move |x, w| conv_transpose2d(x, w, None, o.clone()),
    );
}

#[test]
fn the_thread_count_changes_no_result_beyond_rounding() {
    // im2col + GEMM (strided), and Winograd (many blocks of tiles).
    for case in [
        Case::conv(5, [6, 7], 3, 2, [15, 22]),
        Case::conv(3, [32, 36], 3, 1, [40, 52]),
    ] {
        results_on_any_thread_count_agree(case);
    }
}

fn results_on_any_thread_count_agree(case: Case) {
    let [cin, cout] = case.channels;
    let x_shape = [case.batch, cin, case.size[0], case.size[1]];
    let w_shape = [cout, cin, 3, 3];
    let mut rng = Rng(400);
    let x = random(&mut rng, x_shape.iter().product());
    let w = random(&mut rng, w_shape.iter().product());
    let b = random(&mut rng, cout);
    let o = case.options();
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool")
            .install(|| {
                run(&x, x_shape, &w, w_shape, &b, 11, |x, w, b| {
                    conv2d(x, w, b, o.clone())
                })
            })
    };
    let one = on(1);
    for threads in [2, 3, 8] {
        let many = on(threads);
        for (a, b) in many.iter().zip(&one) {
            let e = rel_err(a, b);
            assert!(
                e <= 1e-6,
                "{case:?}: {threads} threads differ from 1 by {e:e}"
            );
        }
    }
}

/// `MONOBA_EXPECT_SIMD` (set by `scripts/kernels_without_avx512.sh`, which runs these tests
/// under valgrind, whose CPU has no AVX-512) pins the SIMD level the kernels ran on, so the
/// tests above are known to have exercised the fallback.
#[test]
fn the_kernels_run_on_the_expected_simd_level() {
    let level = crate::kernels::simd_level();
    if let Ok(expected) = std::env::var("MONOBA_EXPECT_SIMD") {
        assert_eq!(
            level, expected,
            "the kernels ran on {level}, expected {expected}"
        );
    } else {
        assert!(
            ["avx512f", "avx2+fma", "baseline"].contains(&level),
            "{level}"
        );
    }
}
