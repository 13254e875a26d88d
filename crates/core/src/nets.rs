//! Networks: SfMLearner's DispNet with the paper's super-resolution layer, and the pose CNN.
//!
//! Padding follows TensorFlow's `SAME` of SfMLearner: a `k x k` stride-2 convolution pads
//! `k / 2` on each side, so `H → ceil(H / 2)`; a 3x3 stride-2 transposed convolution pads 1
//! with output padding 1, so `H → 2 H`. The decoder crops each up-sampled feature map to its
//! skip connection's size (top-left crop), so any input size works; sizes divisible by
//! `2^7 = 128` need no crop (the paper's 128x416 and 192x640 are).

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::PaddingConfig2d;
use burn::prelude::Config;
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::module::{avg_pool2d, interpolate};
use burn::tensor::ops::{
    AvgPoolOptions, ConvOptions, ConvTransposeOptions, InterpolateMode, InterpolateOptions,
};
use burn::tensor::{Device, Tensor};

use crate::error::ConfigError;
use crate::kernels;

/// SfMLearner's `DISP_SCALING`: inverse depth = `DISP_SCALING * sigmoid(x) + MIN_DISP`.
pub const DISP_SCALING: f64 = 10.0;
/// SfMLearner's `MIN_DISP`.
pub const MIN_DISP: f64 = 0.01;

/// Encoder channels of SfMLearner's DispNet (`cnv1`..`cnv7`).
pub const DISPNET_ENCODER_CHANNELS: [usize; 7] = [32, 64, 128, 256, 512, 512, 512];
/// Encoder kernel sizes of SfMLearner's DispNet.
pub const DISPNET_ENCODER_KERNELS: [usize; 7] = [7, 5, 3, 3, 3, 3, 3];
/// Decoder channels (`upcnv7`/`icnv7` .. `upcnv1`/`icnv1`).
pub const DISPNET_DECODER_CHANNELS: [usize; 7] = [512, 512, 256, 128, 64, 32, 16];
/// Pose CNN channels (`cnv1`..`cnv7`).
pub const POSENET_CHANNELS: [usize; 7] = [16, 32, 64, 128, 256, 256, 256];
/// Pose CNN kernel sizes.
pub const POSENET_KERNELS: [usize; 7] = [7, 5, 3, 3, 3, 3, 3];

/// `t` as a new trainable leaf: detached from whatever computed it, and asking for its
/// gradient on an autodiff device (a plain device has no gradient to ask for). For a
/// parameter whose initial value is set by hand.
fn new_leaf(t: Tensor<1>) -> Tensor<1> {
    let t = t.detach();
    if t.is_autodiff() {
        t.require_grad()
    } else {
        t
    }
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, device: &Device) -> Conv2d {
    let p = k / 2;
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .init(device)
}

/// Convention: burn's transposed convolution takes `fan_in = cout · 3 · 3` for the
/// initialiser (each output pixel of a stride-2 3x3 transposed conv sums about
/// `cin · 9 / 4` inputs; the decoder's `cin` is about `2 · cout`, so the two agree within 2x).
fn upconv(cin: usize, cout: usize, device: &Device) -> ConvTranspose2d {
    ConvTranspose2dConfig::new([cin, cout], [3, 3])
        .with_stride([2, 2])
        .with_padding([1, 1])
        .with_padding_out([1, 1])
        .init(device)
}

/// `conv` applied to `x` on monoba's kernels ([`crate::kernels::conv2d`]); the same result
/// as `conv.forward(x)`, which any padding other than explicit still takes.
fn apply_conv(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let PaddingConfig2d::Explicit(top, left, bottom, right) = conv.padding else {
        return conv.forward(x);
    };
    let options = ConvOptions::new_with_padding(
        conv.stride,
        [(top, bottom), (left, right)],
        conv.dilation,
        conv.groups,
    );
    kernels::conv2d(
        x,
        conv.weight.val(),
        conv.bias.as_ref().map(|b| b.val()),
        options,
    )
}

/// `upconv` applied to `x` on monoba's kernels ([`crate::kernels::conv_transpose2d`]); the
/// same result as `upconv.forward(x)`.
fn apply_upconv(upconv: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    let options = ConvTransposeOptions::new(
        upconv.stride,
        upconv.padding,
        upconv.padding_out,
        upconv.dilation,
        upconv.groups,
    );
    kernels::conv_transpose2d(
        x,
        upconv.weight.val(),
        upconv.bias.as_ref().map(|b| b.val()),
        options,
    )
}

/// Crops `x [B,C,H,W]` to `[.., height, width]` (top-left); `x` must be at least that large.
fn crop_to(x: Tensor<4>, height: usize, width: usize) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    assert!(
        h >= height && w >= width,
        "crop_to: {:?} smaller than {height}x{width}",
        x.dims()
    );
    if h == height && w == width {
        x
    } else {
        x.narrow(2, 0, height).narrow(3, 0, width)
    }
}

/// 2x bilinear up-sampling of a disparity map, `align_corners = false` (half-pixel centres),
/// cropped to `(height, width)`.
fn upsample2_to(x: Tensor<4>, height: usize, width: usize) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    let up = interpolate(
        x,
        InterpolateOptions::new(InterpolateMode::Bilinear)
            .with_align_corners(false)
            .with_output_size([2 * h, 2 * w]),
    );
    crop_to(up, height, width)
}

/// Nearest-neighbour 2x up-sampling: every pixel becomes a 2x2 block.
///
/// Convention: output pixel `(r, c)` takes input `(⌊r/2⌋, ⌊c/2⌋)` (burn's nearest
/// interpolation at exactly twice the size; ONNX `Resize` nearest, `asymmetric`, `floor`).
fn upsample_nearest2(x: Tensor<4>) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    interpolate(
        x,
        InterpolateOptions::new(InterpolateMode::Nearest).with_output_size([2 * h, 2 * w]),
    )
}

/// A decoder up-sampling layer of a [`DispNet`]: SfMLearner's stride-2 3x3 transposed
/// convolution, or a resize-convolution (nearest 2x, then a 3x3 convolution;
/// [`DispNetConfig::resize_convolution`]).
#[derive(Debug, Clone, Copy)]
pub enum UpLayer<'a> {
    Transposed(&'a ConvTranspose2d),
    Resize(&'a Conv2d),
}

impl UpLayer<'_> {
    /// `x [B,C,H,W]` → `[B,C',2H,2W]`.
    fn forward(self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Self::Transposed(up) => apply_upconv(up, x),
            Self::Resize(c) => apply_conv(c, upsample_nearest2(x)),
        }
    }
}

/// The 4 training scales of a super-resolved inverse depth `finest [B,1,2H,2W]`: itself and
/// its 2x2 average-pooled pyramid (H, H/2, H/4; see [`downsample2`]), finest first.
pub fn super_resolved_scales(finest: Tensor<4>) -> Vec<Tensor<4>> {
    let mut scales = vec![finest];
    for _ in 0..3 {
        let next = downsample2(scales.last().expect("one scale at least").clone());
        scales.push(next);
    }
    scales
}

/// 2x2 average pooling (stride 2): for an even size this equals bilinear down-sampling by 2
/// with `align_corners = false` (each output centre lies midway between 2x2 input centres).
pub fn downsample2(x: Tensor<4>) -> Tensor<4> {
    avg_pool2d(x, AvgPoolOptions::new([2, 2]).with_stride([2, 2]))
}

fn disp_head(x: Tensor<4>) -> Tensor<4> {
    sigmoid(x).mul_scalar(DISP_SCALING).add_scalar(MIN_DISP)
}

/// One encoder block: `k x k` conv stride 2 then `k x k` conv stride 1, both ReLU.
#[derive(Module, Debug)]
pub struct EncoderBlock {
    pub(crate) down: Conv2d,
    pub(crate) same: Conv2d,
}

impl EncoderBlock {
    fn new(cin: usize, cout: usize, k: usize, device: &Device) -> Self {
        Self {
            down: conv(cin, cout, k, 2, device),
            same: conv(cout, cout, k, 1, device),
        }
    }
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu(apply_conv(&self.same, relu(apply_conv(&self.down, x))))
    }
}

/// `channels / divisor`, at least `min_channels` (and never more than `channels`): the narrow
/// networks of the CPU presets.
pub fn narrowed(channels: usize, divisor: usize, min_channels: usize) -> usize {
    (channels / divisor.max(1)).max(min_channels).min(channels)
}

/// Configuration of [`DispNet`].
#[derive(Config, Debug)]
pub struct DispNetConfig {
    /// The paper's super-resolution layer: the finest inverse depth is at 2x the input size
    /// (128x416 → 256x832). Off: SfMLearner's plain DispNet (4 scales at 1, 1/2, 1/4, 1/8).
    #[config(default = true)]
    pub super_resolution: bool,
    /// Every layer's channels divided by this (at least `min_channels` kept): 1 is
    /// SfMLearner's network; larger values give the narrow networks of the CPU presets (same
    /// depth and topology).
    #[config(default = 1)]
    pub channel_divisor: usize,
    /// The fewest channels a narrowed layer keeps (see [`narrowed`]).
    #[config(default = 4)]
    pub min_channels: usize,
    /// Up-sample in the decoder and the super-resolution layer by nearest 2x and a 3x3
    /// convolution instead of a stride-2 transposed convolution, whose uneven overlap leaves
    /// a checkerboard (Odena et al. 2016, "Deconvolution and checkerboard artifacts";
    /// monodepth2's decoder). Beyond the paper.
    #[config(default = false)]
    pub resize_convolution: bool,
    /// Standardise each input image (all its pixels and channels) to one mean and standard
    /// deviation ([`STANDARD_INPUT_MEAN`], [`STANDARD_INPUT_SPREAD`]) before the network sees
    /// it, so exposure and contrast carry no depth cue: much of the gap between a rendered
    /// world and a camera's images is theirs. Beyond the paper; off, the network sees the
    /// image's 0–1 values.
    #[config(default = false)]
    pub standardize_input: bool,
}

/// Rejects a narrowing no network can use, naming the field.
fn validate_narrowing(channel_divisor: usize, min_channels: usize) -> Result<(), ConfigError> {
    if !(1..=32).contains(&channel_divisor) {
        return ConfigError::bad("channel divisor", channel_divisor, "must be in 1..=32");
    }
    if !(1..=512).contains(&min_channels) {
        return ConfigError::bad("min channels", min_channels, "must be in 1..=512");
    }
    Ok(())
}

impl DispNetConfig {
    /// Rejects values no network can use, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        validate_narrowing(self.channel_divisor, self.min_channels)
    }

    /// Builds the network.
    pub fn init(&self, device: &Device) -> DispNet {
        let (d, m) = (self.channel_divisor, self.min_channels);
        let enc = DISPNET_ENCODER_CHANNELS.map(|c| narrowed(c, d, m));
        let dec = DISPNET_DECODER_CHANNELS.map(|c| narrowed(c, d, m));
        let mut encoder = Vec::new();
        let mut cin = 3;
        for (c, k) in enc.iter().zip(DISPNET_ENCODER_KERNELS) {
            encoder.push(EncoderBlock::new(cin, *c, k, device));
            cin = *c;
        }
        // Decoder level l = 7..1 (index 0..6): upconv from the coarser level, then iconv on
        // concat(up, skip, [up-sampled coarser disparity]).
        // Skips: cnv6b..cnv1b, none at level 1.
        let skips = [enc[5], enc[4], enc[3], enc[2], enc[1], enc[0], 0];
        let (mut upconvs, mut resize_upconvs) = (Vec::new(), Vec::new());
        let mut iconvs = Vec::new();
        let mut prev = enc[6];
        for (i, c) in dec.iter().enumerate() {
            if self.resize_convolution {
                resize_upconvs.push(conv(prev, *c, 3, 1, device));
            } else {
                upconvs.push(upconv(prev, *c, device));
            }
            let disp_in = if i >= 4 { 1 } else { 0 }; // levels 3, 2, 1 get the coarser disp
            iconvs.push(conv(c + skips[i] + disp_in, *c, 3, 1, device));
            prev = *c;
        }
        // Heads at levels 4, 3, 2, 1 (icnv4 = 128, icnv3 = 64, icnv2 = 32, icnv1 = 16 channels
        // at divisor 1). With super-resolution the level-1 head (disp1) feeds nothing, so it is
        // not built: the SR layer replaces it.
        let head_channels: &[usize] = if self.super_resolution {
            &dec[3..6]
        } else {
            &dec[3..7]
        };
        let heads = head_channels
            .iter()
            .map(|c| conv(*c, 1, 3, 1, device))
            .collect();
        let sr_in = dec[6] + 3;
        let resize = self.resize_convolution;
        let super_resolution = (self.super_resolution && !resize).then(|| upconv(sr_in, 1, device));
        let resize_super_resolution =
            (self.super_resolution && resize).then(|| conv(sr_in, 1, 3, 1, device));
        DispNet {
            encoder,
            upconvs,
            iconvs,
            heads,
            super_resolution,
            resize_upconvs,
            resize_super_resolution,
            standardize_input: self.standardize_input,
        }
    }
}

/// SfMLearner's DispNet (encoder 7 stride-2 blocks, decoder with skips and 4 inverse-depth
/// heads) plus the optional super-resolution layer.
#[derive(Module, Debug)]
pub struct DispNet {
    pub(crate) encoder: Vec<EncoderBlock>,
    /// The decoder's transposed convolutions (none with `resize_convolution`).
    pub(crate) upconvs: Vec<ConvTranspose2d>,
    pub(crate) iconvs: Vec<Conv2d>,
    pub(crate) heads: Vec<Conv2d>,
    /// Transposed conv (3x3, stride 2) on `concat(image, icnv1)`: 19 → 1 channels.
    pub(crate) super_resolution: Option<ConvTranspose2d>,
    /// With `resize_convolution`, the convolutions after nearest 2x that replace `upconvs`
    /// and `super_resolution` (separate fields, so earlier checkpoints load unchanged).
    pub(crate) resize_upconvs: Vec<Conv2d>,
    pub(crate) resize_super_resolution: Option<Conv2d>,
    /// See [`DispNetConfig::standardize_input`] (a constant of the config, not a weight).
    pub(crate) standardize_input: bool,
}

/// Inverse depths of [`DispNet::forward`], finest first, each `[B,1,h_s,w_s]`.
#[derive(Debug, Clone)]
pub struct DispOutput {
    /// 4 scales, finest first.
    pub disparities: Vec<Tensor<4>>,
    /// Size of scale `s` relative to the input: `[2, 1, 1/2, 1/4]` with super-resolution,
    /// `[1, 1/2, 1/4, 1/8]` without.
    pub scale_factors: Vec<f64>,
}

impl DispNet {
    /// The decoder's up-sampling layer of level `level` (0 = the coarsest).
    pub(crate) fn up_layer(&self, level: usize) -> UpLayer<'_> {
        match self.resize_upconvs.get(level) {
            Some(c) => UpLayer::Resize(c),
            None => UpLayer::Transposed(&self.upconvs[level]),
        }
    }

    /// The decoder's number of levels.
    pub(crate) fn levels(&self) -> usize {
        self.upconvs.len().max(self.resize_upconvs.len())
    }

    /// The super-resolution layer, if the network has one.
    pub(crate) fn super_resolution_layer(&self) -> Option<UpLayer<'_>> {
        match (&self.super_resolution, &self.resize_super_resolution) {
            (Some(up), _) => Some(UpLayer::Transposed(up)),
            (None, Some(c)) => Some(UpLayer::Resize(c)),
            (None, None) => None,
        }
    }

    /// `image [B,3,H,W]` (RGB in `[0, 1]`, as the losses see it) → 4 inverse-depth scales.
    ///
    /// With super-resolution the 4 training scales are the SR output (2H x 2W) and its 2x2
    /// average-pooled pyramid (H, H/2, H/4; see [`downsample2`]); the DispNet's own heads still
    /// run (their up-sampled outputs feed the finer decoder levels) but are not returned, and
    /// the level-1 head is replaced by the SR layer.
    /// Without it they are SfMLearner's 4 heads at H, H/2, H/4, H/8.
    pub fn forward(&self, image: Tensor<4>) -> DispOutput {
        let [_, c, h, w] = image.dims();
        assert_eq!(
            c,
            3,
            "DispNet: image must be [B,3,H,W], got {:?}",
            image.dims()
        );
        let image = if self.standardize_input {
            standardized(image)
                .mul_scalar(STANDARD_INPUT_SPREAD)
                .add_scalar(STANDARD_INPUT_MEAN)
        } else {
            image
        };
        let mut skips = Vec::with_capacity(7);
        let mut x = image.clone();
        for block in &self.encoder {
            x = block.forward(x);
            skips.push(x.clone());
        }
        // skips[0] = cnv1b (H/2) .. skips[6] = cnv7b (H/128)
        let mut heads_out: Vec<Tensor<4>> = Vec::new();
        let mut coarse_disp: Option<Tensor<4>> = None;
        for level in 0..7 {
            let (th, tw) = if level < 6 {
                let d = skips[5 - level].dims();
                (d[2], d[3])
            } else {
                (h, w)
            };
            let up = crop_to(relu(self.up_layer(level).forward(x)), th, tw);
            let mut parts = vec![up];
            if level < 6 {
                parts.push(skips[5 - level].clone());
            }
            if let Some(d) = coarse_disp.take() {
                parts.push(upsample2_to(d, th, tw));
            }
            x = relu(apply_conv(&self.iconvs[level], Tensor::cat(parts, 1)));
            if level >= 3 && level - 3 < self.heads.len() {
                let disp = disp_head(apply_conv(&self.heads[level - 3], x.clone()));
                coarse_disp = Some(disp.clone());
                heads_out.push(disp);
            }
        }
        heads_out.reverse(); // finest first: disp1 (H), disp2, disp3, disp4 (H/8)
        match self.super_resolution_layer() {
            Some(sr) => {
                let finest = disp_head(sr.forward(Tensor::cat(vec![image, x], 1)));
                DispOutput {
                    disparities: super_resolved_scales(finest),
                    scale_factors: vec![2.0, 1.0, 0.5, 0.25],
                }
            }
            None => DispOutput {
                disparities: heads_out,
                scale_factors: vec![1.0, 0.5, 0.25, 0.125],
            },
        }
    }
}

/// Standard deviation below which an image counts as flat: a flat image stays near 0
/// instead of having its rounding noise blown up (a tenth of a [0, 1] image's usual spread).
pub const FLAT_IMAGE_STD: f64 = 0.02;

/// The mean and standard deviation [`DispNetConfig::standardize_input`] gives every image: the
/// demo world's own (0.28 and 0.17–0.25 over its frames, experiments/2026-12-22-world-look-*),
/// so the presets' initialisation and learning rate meet inputs of the scale they were tuned on.
pub const STANDARD_INPUT_MEAN: f64 = 0.3;
pub const STANDARD_INPUT_SPREAD: f64 = 0.2;

/// Each image of `x [B,C,H,W]` shifted and scaled to mean 0 and standard deviation 1 over all
/// its values (a standard deviation under [`FLAT_IMAGE_STD`] counts as that).
pub fn standardized(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let flat = x.reshape([b, c * h * w]);
    let mean = flat.clone().mean_dim(1);
    let centred = flat - mean;
    let std = centred
        .clone()
        .powi_scalar(2)
        .mean_dim(1)
        .sqrt()
        .clamp_min(FLAT_IMAGE_STD);
    (centred / std).reshape([b, c, h, w])
}

/// The DDVO normaliser of a snippet batch's inverse depth: `finest [N·B,1,H,W]` (frame-major,
/// frame `i` of snippet `j` at row `i·B + j`) → `[N·B,1,1,1]`, each row the mean of its
/// snippet's N maps.
///
/// Source: DDVO's code (Wang et al. 2018, `LKVOLearner`/`SfMLearner.py`) divides every scale
/// of a snippet's inverse depth by `inv_depth_pyramid[0].mean()`, the mean over all frames of
/// the snippet at the finest scale. One factor per snippet keeps its frames in one depth scale,
/// which the cross-sequence depth consistency compares.
pub fn snippet_inverse_depth_mean(finest: Tensor<4>, frames: usize) -> Tensor<4> {
    let [nb, _, _, _] = finest.dims();
    let b = nb / frames.max(1);
    snippet_means(finest, frames)
        .reshape([1, b])
        .repeat_dim(0, frames)
        .reshape([nb, 1, 1, 1])
}

/// Each snippet's mean inverse depth over all its frames: `finest [N·B,1,H,W]` (frame-major,
/// as [`snippet_inverse_depth_mean`]) → `[B]`.
pub fn snippet_means(finest: Tensor<4>, frames: usize) -> Tensor<1> {
    let [nb, _, _, _] = finest.dims();
    assert!(
        frames > 0 && nb.is_multiple_of(frames),
        "snippet_means: {nb} maps are not snippets of {frames} frames"
    );
    let b = nb / frames;
    finest
        .reshape([frames as i64, b as i64, -1])
        .mean_dim(2)
        .mean_dim(0) // [1, B, 1]
        .reshape([b])
}

/// DDVO normalisation per image (Wang et al. 2018): each inverse-depth map `[B,1,H,W]`
/// divided by its own mean, removing the monocular scale ambiguity. Training normalises a
/// snippet by one factor instead (see [`snippet_inverse_depth_mean`]).
pub fn normalize_inverse_depth(disp: Tensor<4>) -> Tensor<4> {
    let [b, _, _, _] = disp.dims();
    let mean = disp
        .clone()
        .reshape([b as i64, -1])
        .mean_dim(1)
        .reshape([b, 1, 1, 1]);
    disp / mean
}

/// Configuration of [`PoseNet`].
#[derive(Config, Debug)]
pub struct PoseNetConfig {
    /// SfMLearner's output scale: the 1x1 conv's global average is multiplied by this.
    #[config(default = 0.01)]
    pub output_scale: f64,
    /// Every layer's channels divided by this (at least `min_channels` kept), as
    /// [`DispNetConfig`]'s.
    #[config(default = 1)]
    pub channel_divisor: usize,
    /// The fewest channels a narrowed layer keeps (see [`narrowed`]).
    #[config(default = 4)]
    pub min_channels: usize,
    /// The initial pose's forward translation per frame (in the output's units): the output
    /// layer's `tz` bias starts at `−v / output_scale` (forward motion is `tz < 0` in
    /// `b_from_a`), so the first warps expand the image as a forward-moving camera does.
    /// 0: burn's initialisation only (SfMLearner). Beyond the paper: with auto-masking it
    /// gives the first warps a motion to beat (experiments/2026-12-15-auto-mask-forward-start.md).
    #[config(default = 0.0)]
    pub initial_forward_translation: f64,
}

impl PoseNetConfig {
    /// Rejects values no network can use, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        validate_narrowing(self.channel_divisor, self.min_channels)?;
        if !(self.output_scale.is_finite() && self.output_scale > 0.0) {
            return ConfigError::bad(
                "pose output scale",
                self.output_scale,
                "must be a positive number",
            );
        }
        if !self.initial_forward_translation.is_finite() {
            return ConfigError::bad(
                "pose initial forward",
                self.initial_forward_translation,
                "must be a finite number",
            );
        }
        Ok(())
    }

    /// Builds the network.
    pub fn init(&self, device: &Device) -> PoseNet {
        let mut convs = Vec::new();
        let mut cin = 6;
        for (c, k) in POSENET_CHANNELS.iter().zip(POSENET_KERNELS) {
            let c = narrowed(*c, self.channel_divisor, self.min_channels);
            convs.push(conv(cin, c, k, 2, device));
            cin = c;
        }
        let net = PoseNet {
            convs,
            pose_pred: conv(cin, 6, 1, 1, device),
            pose_output_scale: self.output_scale,
        };
        if self.initial_forward_translation != 0.0 {
            net.with_forward_translation_added(self.initial_forward_translation)
        } else {
            net
        }
    }
}

/// SfMLearner's pose CNN for one pair: 7 stride-2 ReLU convs (16-32-64-128-256-256-256,
/// kernels 7,5,3,3,3,3,3), a 1x1 conv to 6, global average, times `pose_output_scale`.
#[derive(Module, Debug)]
pub struct PoseNet {
    pub(crate) convs: Vec<Conv2d>,
    pub(crate) pose_pred: Conv2d,
    pub(crate) pose_output_scale: f64,
}

impl PoseNet {
    /// The same network with `v` more forward translation per frame in every output: the
    /// output layer's `tz` bias moved by `−v / pose_output_scale` (forward motion of the
    /// camera is `tz < 0` in `b_from_a`). See `PoseNetConfig::initial_forward_translation`.
    pub fn with_forward_translation_added(mut self, v: f64) -> Self {
        let tz = -v / self.pose_output_scale;
        self.pose_pred.bias = self.pose_pred.bias.map(|b| {
            b.map(|bias| {
                let offset = Tensor::<1>::from_data(
                    burn::tensor::TensorData::new(vec![0.0f32, 0.0, tz as f32, 0.0, 0.0, 0.0], [6]),
                    &bias.device(),
                );
                // The addition must not stay in the autodiff graph.
                new_leaf(bias + offset)
            })
        });
        self
    }

    /// `frame_a [B,3,H,W]`, `frame_b [B,3,H,W]` → pose vector `[B,6]`
    /// `(tx, ty, tz, rx, ry, rz)` (see `geometry::pose_vector_to_transform`), read as
    /// `b_from_a`: it maps points of camera `a` into camera `b`.
    pub fn forward(&self, frame_a: Tensor<4>, frame_b: Tensor<4>) -> Tensor<2> {
        let mut x = Tensor::cat(vec![frame_a, frame_b], 1);
        for c in &self.convs {
            x = relu(apply_conv(c, x));
        }
        let x = apply_conv(&self.pose_pred, x);
        let [b, six, _, _] = x.dims();
        x.reshape([b as i64, six as i64, -1])
            .mean_dim(2)
            .reshape([b, six])
            .mul_scalar(self.pose_output_scale)
    }
}
