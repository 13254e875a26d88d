//! Networks: output shapes, parameter counts, pose output, DDVO normalisation.

use burn::module::Module;
use burn::tensor::{Distribution, Tensor};

use super::common::flex;
use crate::geometry::to_f64_vec;
use crate::nets::*;

fn conv_params(k: usize, cin: usize, cout: usize) -> usize {
    k * k * cin * cout + cout
}

/// DispNet's parameters from its layer shapes (k, c_in, c_out), bias included.
fn dispnet_params_by_hand(super_resolution: bool) -> usize {
    // Encoder: (c_in, c_out, k) for cnv1..cnv7, each conv + conv_b.
    let enc = [
        (3, 32, 7),
        (32, 64, 5),
        (64, 128, 3),
        (128, 256, 3),
        (256, 512, 3),
        (512, 512, 3),
        (512, 512, 3),
    ];
    let encoder: usize = enc
        .iter()
        .map(|&(i, o, k)| conv_params(k, i, o) + conv_params(k, o, o))
        .sum();
    // Decoder: (c_prev, c, iconv extra inputs = skip + up-sampled disparity), 3x3 everywhere.
    let dec = [
        (512, 512, 512),
        (512, 512, 512),
        (512, 256, 256),
        (256, 128, 128),
        (128, 64, 64 + 1),
        (64, 32, 32 + 1),
        (32, 16, 1),
    ];
    let decoder: usize = dec
        .iter()
        .map(|&(p, c, e)| conv_params(3, p, c) + conv_params(3, c + e, c))
        .sum();
    // Inverse-depth heads 3x3 → 1 on icnv4..icnv1; with SR, the SR layer (3x3 transposed,
    // 16 + 3 → 1) replaces the icnv1 head.
    let heads: usize = [128, 64, 32].iter().map(|&c| conv_params(3, c, 1)).sum();
    let last = if super_resolution {
        conv_params(3, 16 + 3, 1)
    } else {
        conv_params(3, 16, 1)
    };
    encoder + decoder + heads + last
}

fn posenet_params_by_hand() -> usize {
    let layers = [
        (6, 16, 7),
        (16, 32, 5),
        (32, 64, 3),
        (64, 128, 3),
        (128, 256, 3),
        (256, 256, 3),
        (256, 256, 3),
    ];
    layers
        .iter()
        .map(|&(i, o, k)| conv_params(k, i, o))
        .sum::<usize>()
        + conv_params(1, 256, 6)
}

#[test]
fn parameter_counts_equal_the_hand_computed_counts() {
    let d = flex();
    let sr = DispNetConfig::new().init(&d).num_params();
    let plain = DispNetConfig::new()
        .with_super_resolution(false)
        .init(&d)
        .num_params();
    let pose = PoseNetConfig::new().init(&d).num_params();
    println!("DispNet + SR: {sr} parameters; DispNet: {plain}; PoseNet: {pose}");
    assert_eq!(sr, dispnet_params_by_hand(true));
    assert_eq!(plain, dispnet_params_by_hand(false));
    assert_eq!(pose, posenet_params_by_hand());
    // The hand derivation's totals, for the record.
    assert_eq!(sr, 31_596_927);
    assert_eq!(plain, 31_596_900);
    assert_eq!(pose, 1_586_774);
}

#[test]
fn resize_convolutions_replace_every_transposed_layer_with_as_many_parameters() {
    let d = flex();
    let config = DispNetConfig::new().with_resize_convolution(true);
    let net = config.init(&d);
    assert!(net.upconvs.is_empty() && net.super_resolution.is_none());
    assert_eq!(net.resize_upconvs.len(), 7);
    assert!(net.resize_super_resolution.is_some());
    // A 3x3 convolution holds the weights of a 3x3 transposed one with the same channels.
    assert_eq!(net.num_params(), dispnet_params_by_hand(true));
    check_shapes_of(&config, 64, 192);
    let plain = config.with_super_resolution(false).init(&d);
    assert!(plain.resize_super_resolution.is_none() && plain.super_resolution.is_none());
    assert_eq!(plain.num_params(), dispnet_params_by_hand(false));
}

fn check_shapes(h: usize, w: usize) {
    check_shapes_of(&DispNetConfig::new(), h, w);
}

/// The scales of `config`'s network with and without super-resolution at `h x w`, and the
/// disparity range of the plain one.
fn check_shapes_of(config: &DispNetConfig, h: usize, w: usize) {
    let d = flex();
    let x = Tensor::<4>::ones([1, 3, h, w], &d).mul_scalar(0.5);
    let out = config
        .clone()
        .with_super_resolution(true)
        .init(&d)
        .forward(x.clone());
    let dims: Vec<[usize; 4]> = out.disparities.iter().map(|t| t.dims()).collect();
    assert_eq!(
        dims,
        vec![
            [1, 1, 2 * h, 2 * w],
            [1, 1, h, w],
            [1, 1, h / 2, w / 2],
            [1, 1, h / 4, w / 4]
        ],
        "super-resolution scales at {h}x{w}"
    );
    let out = config
        .clone()
        .with_super_resolution(false)
        .init(&d)
        .forward(x);
    let dims: Vec<[usize; 4]> = out.disparities.iter().map(|t| t.dims()).collect();
    assert_eq!(
        dims,
        vec![
            [1, 1, h, w],
            [1, 1, h / 2, w / 2],
            [1, 1, h / 4, w / 4],
            [1, 1, h / 8, w / 8]
        ],
        "plain DispNet scales at {h}x{w}"
    );
    for t in out.disparities {
        let v = to_f64_vec(t);
        assert!(v
            .iter()
            .all(|d| (MIN_DISP..=MIN_DISP + DISP_SCALING).contains(d)));
    }
}

#[test]
fn dispnet_scales_at_64x192() {
    // 64x192 is not divisible by 128: exercises the decoder's crops.
    check_shapes(64, 192);
}

#[test]
fn dispnet_scales_at_128x416() {
    // Fast enough in debug here (deps are built with opt-level 3), so not ignored.
    // 128x416 → 256x832, 128x416, 64x208, 32x104.
    check_shapes(128, 416);
}

#[test]
fn pose_net_outputs_six_scaled_values_per_pair() {
    let d = flex();
    let net = PoseNetConfig::new().init(&d);
    let a = Tensor::<4>::ones([2, 3, 32, 96], &d).mul_scalar(0.3);
    let b = Tensor::<4>::ones([2, 3, 32, 96], &d).mul_scalar(0.7);
    let p = net.forward(a, b);
    assert_eq!(p.dims(), [2, 6]);
    // With scale 0.01 the initial output is small.
    assert!(to_f64_vec(p).iter().all(|v| v.abs() < 0.1));
}

#[test]
fn ddvo_normalisation_gives_unit_mean_per_image() {
    let d = flex();
    let disp = Tensor::<4>::from_floats([[[[1.0, 3.0]]], [[[10.0, 30.0]]]], &d);
    let n = to_f64_vec(normalize_inverse_depth(disp));
    let expected = [0.5, 1.5, 0.5, 1.5];
    for (a, b) in n.iter().zip(expected) {
        assert!((a - b).abs() < 1e-6, "{n:?}");
    }
}

#[test]
fn narrow_networks_keep_the_topology_and_shapes() {
    let d = flex();
    let wide = DispNetConfig::new().init(&d);
    let narrow = DispNetConfig::new().with_channel_divisor(4).init(&d);
    // Every layer narrows by 4: weights ~1/16 (biases and the 3-channel input shrink less).
    let ratio = narrow.num_params() as f64 / wide.num_params() as f64;
    println!(
        "DispNet + SR /4: {} parameters ({ratio:.4} of the paper's)",
        narrow.num_params()
    );
    assert!((0.05..0.08).contains(&ratio), "ratio {ratio}");
    let x = Tensor::<4>::ones([2, 3, 64, 128], &d).mul_scalar(0.5);
    let dims: Vec<[usize; 4]> = narrow
        .forward(x.clone())
        .disparities
        .iter()
        .map(|t| t.dims())
        .collect();
    assert_eq!(
        dims,
        vec![
            [2, 1, 128, 256],
            [2, 1, 64, 128],
            [2, 1, 32, 64],
            [2, 1, 16, 32]
        ]
    );
    let pose = PoseNetConfig::new().with_channel_divisor(4).init(&d);
    assert_eq!(pose.forward(x.clone(), x).dims(), [2, 6]);
    assert!(pose.num_params() * 10 < PoseNetConfig::new().init(&d).num_params());
}

#[test]
fn min_channels_floor_widens_only_the_narrowest_layers() {
    // Divisor 4: SfMLearner's 16-channel icnv1 would get 4; a floor of 16 keeps the paper's
    // 16, leaves 512 / 4 = 128 alone, and never makes a layer wider than the paper's.
    assert_eq!(narrowed(16, 4, 4), 4);
    assert_eq!(narrowed(16, 4, 16), 16);
    assert_eq!(narrowed(32, 4, 16), 16);
    assert_eq!(narrowed(512, 4, 16), 128);
    assert_eq!(narrowed(16, 1, 64), 16);
    let d = flex();
    let floor4 = DispNetConfig::new().with_channel_divisor(4).init(&d);
    let floor16 = DispNetConfig::new()
        .with_channel_divisor(4)
        .with_min_channels(16)
        .init(&d);
    assert!(floor16.num_params() > floor4.num_params());
    // At divisor 1 the floor changes nothing.
    let paper = DispNetConfig::new().init(&d).num_params();
    let paper16 = DispNetConfig::new()
        .with_min_channels(16)
        .init(&d)
        .num_params();
    assert_eq!(paper, paper16);
    let x = Tensor::<4>::ones([1, 3, 32, 64], &d).mul_scalar(0.5);
    let out = floor16.forward(x.clone());
    assert_eq!(out.disparities[0].dims(), [1, 1, 64, 128]);
    let pose = PoseNetConfig::new()
        .with_channel_divisor(4)
        .with_min_channels(16)
        .init(&d);
    assert_eq!(pose.forward(x.clone(), x).dims(), [1, 6]);
}

#[test]
fn initial_forward_translation_shifts_only_tz() {
    for device in [flex(), flex().autodiff()] {
        let plain = PoseNetConfig::new()
            .with_channel_divisor(8)
            .with_output_scale(0.1)
            .init(&device);
        let forward = plain.clone().with_forward_translation_added(0.05);
        let a = Tensor::<4>::random([2, 3, 32, 64], Distribution::Default, &device);
        let b = Tensor::<4>::random([2, 3, 32, 64], Distribution::Default, &device);
        let p = to_f64_vec(plain.forward(a.clone(), b.clone()));
        let q = to_f64_vec(forward.forward(a, b));
        for (i, (x, y)) in p.iter().zip(&q).enumerate() {
            // Forward motion of the camera brings points nearer: tz < 0 in `b_from_a`.
            let expected = if i % 6 == 2 { x - 0.05 } else { *x };
            assert!(
                (y - expected).abs() < 1e-5,
                "component {i}: {y} against {expected} ({p:?} / {q:?})"
            );
        }
    }
    // Through the config, on a plain device (inference) too.
    let net = PoseNetConfig::new()
        .with_channel_divisor(8)
        .with_initial_forward_translation(0.05)
        .init(&flex());
    let x = Tensor::<4>::ones([1, 3, 32, 64], &flex());
    assert_eq!(net.forward(x.clone(), x).dims(), [1, 6]);
}

/// Every rank-1 (bias) and rank-4 (kernel) parameter of a module: whether each bias is all
/// zero, and each kernel's `(mean square · fan_in, element count)`.
#[derive(Default)]
struct InitStats {
    biases: Vec<bool>,
    kernels: Vec<(f64, usize)>,
}

/// Whether a kernel's `mean square · fan_in` is burn's default's: U(±1/√fan_in) has 1/3.
fn default_like(&(m, _): &(f64, usize)) -> bool {
    (m - 1.0 / 3.0).abs() < 0.15
}

impl burn::module::ModuleVisitor for InitStats {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let t = param.val();
        let dims = t.dims();
        let v = to_f64_vec(t.reshape([-1]));
        match D {
            1 => self.biases.push(v.iter().all(|x| *x == 0.0)),
            4 => {
                // Conv2d [out, in, k, k]: fan-in in·k·k; burn's transposed conv [in, out, k, k]
                // takes out·k·k.
                let fan_in = dims[1] * dims[2] * dims[3];
                let ms = v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64;
                self.kernels.push((ms * fan_in as f64, v.len()));
            }
            _ => {}
        }
    }
}

#[test]
fn both_networks_start_from_burns_default_initialisation() {
    let d = flex();
    let mut depth = InitStats::default();
    DispNetConfig::new()
        .with_channel_divisor(4)
        .init(&d)
        .visit(&mut depth);
    let mut pose = InitStats::default();
    PoseNetConfig::new()
        .with_channel_divisor(4)
        .init(&d)
        .visit(&mut pose);
    // DispNet with super-resolution: 14 encoder, 7 upconv, 7 iconv layers, 3 heads and the SR
    // layer; the pose net 7 convs and its output. burn's default: U(±1/√fan_in), mean square
    // 1/3 of 1/fan_in, biases drawn too.
    assert_eq!((depth.biases.len(), pose.biases.len()), (32, 8));
    assert!(depth.biases.iter().chain(&pose.biases).all(|zero| !zero));
    assert!(
        depth.kernels.iter().chain(&pose.kernels).all(default_like),
        "{:?} {:?}",
        depth.kernels,
        pose.kernels
    );
}

#[test]
fn standardised_images_have_mean_zero_and_unit_spread_and_a_flat_one_stays_finite() {
    let d = flex();
    let x = Tensor::<4>::random([2, 3, 8, 12], Distribution::Uniform(0.2, 0.7), &d);
    let flat = Tensor::<4>::ones([1, 3, 8, 12], &d).mul_scalar(0.4);
    let y = standardized(Tensor::cat(vec![x, flat], 0));
    let v = to_f64_vec(y);
    let n = 3 * 8 * 12;
    for (i, image) in v.chunks(n).enumerate() {
        let mean = image.iter().sum::<f64>() / n as f64;
        let var = image.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 1e-5, "image {i}: mean {mean}");
        if i < 2 {
            assert!(
                (var.sqrt() - 1.0).abs() < 1e-4,
                "image {i}: std {}",
                var.sqrt()
            );
        } else {
            assert!(
                image.iter().all(|a| a.abs() < 1e-5),
                "the flat image: {image:?}"
            );
        }
    }
}

#[test]
fn a_standardising_network_ignores_exposure_and_contrast() {
    let d = flex();
    let image = Tensor::<4>::random([1, 3, 64, 128], Distribution::Uniform(0.1, 0.8), &d);
    // A darker, flatter exposure of the same scene: 0.6 x + 0.1.
    let exposed = image.clone().mul_scalar(0.6).add_scalar(0.1);
    let gap = |config: DispNetConfig| {
        d.seed(5);
        let net = config.init(&d);
        let a = to_f64_vec(net.forward(image.clone()).disparities[0].clone());
        let b = to_f64_vec(net.forward(exposed.clone()).disparities[0].clone());
        a.iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max)
    };
    let config = DispNetConfig::new().with_channel_divisor(8);
    let standardising = gap(config.clone().with_standardize_input(true));
    let plain = gap(config);
    assert!(standardising < 1e-5, "standardising: {standardising}");
    assert!(plain > 1e-3, "plain: {plain}");
}
