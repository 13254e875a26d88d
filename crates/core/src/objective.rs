//! The paper's training objective over a snippet batch.
//!
//! `Σ_{s=1..4} L_s / 2^(s−1)`,
//! `L_s = ρ(L_re^f) + ρ(L_re^b) + α (ρ(L_dc^f) + ρ(L_dc^b)) + β L_ds`, ρ = clip loss then mean.
//!
//! - `L_re^f`: photometric cost of every consecutive pair `(i, i+1)` of the snippet, target
//!   `i`, source `i+1`, with `D_i` and `T(i+1 ← i)`; `L_re^b` the same on the reversed snippet
//!   (target `i+1`, source `i`, `D_{i+1}`, `T(i ← i+1)` = the inverse).
//! - `L_dc^f`: depth consistency of every `(t, t+n)`, `n ≥ 1`: `D_t`'s points moved by the
//!   chained `T(t+n ← t)` against `D_{t+n}` sampled at their projections; `L_dc^b` from `t+n`
//!   to `t`.
//! - `L_ds`: edge-aware smoothness of every frame's disparity, averaged over frames.
//! - A term's cost set at one scale is the union of the valid pixels of all its pairs and of
//!   the whole batch; its clip percentile and mean are taken over that set.
//!
//! Scales: the depth network's 4 outputs (see `nets::DispOutput`). At scale factor `f` the
//! images are resized to `f·H x f·W` (2x: bilinear up-sampling, `align_corners = false`;
//! 1/2^k: repeated 2x2 average pooling) and the intrinsics scaled by
//! `geometry::scale_intrinsics` (pixel-centre convention).
//! Depth is `1 / (disp / m)` (DDVO normalisation), `m` the mean inverse depth of the snippet's
//! frames at the finest scale, one factor for all scales (`nets::snippet_inverse_depth_mean`),
//! or with `normalize_over_snippet = false` each map's own mean.

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::prelude::Config;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::Tensor;

use crate::geometry::{
    backproject, chain_transforms, invert_intrinsics, invert_rigid, pixel_grid, pixels_to_grid,
    pose_vector_to_transform, project, sample_bilinear, scale_intrinsics, to_f64_vec,
    transform_points, valid_mask,
};
use crate::losses::{
    clipped_masked_mean_of_share, depth_consistency_cost, photometric_cost, smoothness_loss,
    ShareExchange,
};
use crate::nets::{
    downsample2, normalize_inverse_depth, snippet_inverse_depth_mean, snippet_means, DispNet,
    DispNetConfig, PoseNet, PoseNetConfig,
};

/// Every setting of the model and objective; the defaults are the paper's (128x416).
#[derive(Config, Debug)]
pub struct MonobaConfig {
    /// Input height (paper: 128, as SfMLearner).
    #[config(default = 128)]
    pub height: usize,
    /// Input width (paper: 416).
    #[config(default = 416)]
    pub width: usize,
    /// Frames per snippet (paper and SfMLearner: 3).
    #[config(default = 3)]
    pub snippet_frames: usize,
    /// Super-resolution layer (paper Sec. 3.3): depth at 2x the input resolution.
    #[config(default = true)]
    pub super_resolution: bool,
    /// Backward sequence (paper Sec. 3.1): the terms also on the reversed snippet.
    #[config(default = true)]
    pub backward_sequence: bool,
    /// Cross-sequence depth consistency (paper Sec. 3.2, "bundle adjustment").
    #[config(default = true)]
    pub depth_consistency: bool,
    /// Clip loss (paper Sec. 3.4) on the photometric and depth-consistency terms.
    #[config(default = true)]
    pub clip_loss: bool,
    /// ρ's mean divides by all pixels of a cost set (invalid ones count as zero cost) instead
    /// of by its valid pixels only. Dividing by the valid count rewards any pixel whose cost is
    /// below the mean for staying inside the other image, so near pixels that should leave the
    /// view are pushed far (where they stay in view); see experiments/README.md.
    #[config(default = false)]
    pub mean_over_all_pixels: bool,
    /// DDVO normalisation by one mean per snippet (all its frames, finest scale), as DDVO's
    /// code does; `false`: each frame's map at each scale by its own mean, which gives the
    /// frames of a snippet different depth scales and so makes the true depth inconsistent
    /// under the depth-consistency term (see `objective_at_truth` in experiments/README.md).
    #[config(default = true)]
    pub normalize_over_snippet: bool,
    /// Weight of a limit on the raw disparity scale: `w · mean over snippets of
    /// max(0, ln(m / scale_limit))²`, `m` a snippet's mean raw inverse depth (finest scale,
    /// before the DDVO normalisation). 0: none (the paper).
    ///
    /// Why: the normalisation makes the other terms blind to `m`, so nothing holds it, and on
    /// the CPU demo it drifts from ~1 at initialisation to 4-6. The heads' sigmoid caps raw
    /// inverse depth at `DISP_SCALING + MIN_DISP` = 10.01, so no pixel can then be nearer than
    /// 10.01 / m = 1.7-2.5x the mean inverse depth, while the synthetic world's 99th percentile
    /// is 3.3x (2.1-5.7x): near things are pushed far and saturated pixels get no gradient
    /// (experiments/README.md). Below the limit the term is zero and changes nothing.
    #[config(default = 0.0)]
    pub scale_limit_weight: f64,
    /// The `m` above which the scale limit acts: 2 leaves 5x headroom to the sigmoid's cap.
    #[config(default = 2.0)]
    pub scale_limit: f64,
    /// monodepth2's auto-masking (Godard et al. 2019, Sec. 3.3), not in the paper: a pixel's
    /// photometric cost is the lower of the warped and the unwarped source's, so a pixel
    /// learns only where the warp beats no motion at all. It silences what moves with the
    /// camera and textureless regions, whose cost no depth can lower (the flat black car that
    /// drifts to "far" in experiments/README.md).
    #[config(default = false)]
    pub auto_mask: bool,
    /// Percentile of the clip loss (paper: 95).
    #[config(default = 95.0)]
    pub clip_percentile: f64,
    /// α of the objective, weight of depth consistency (paper: 1).
    #[config(default = 1.0)]
    pub depth_consistency_weight: f64,
    /// β of the objective, weight of smoothness (paper: 0.01).
    #[config(default = 0.01)]
    pub smoothness_weight: f64,
    /// SSIM weight of the photometric cost (paper and monodepth2: 0.85).
    #[config(default = 0.85)]
    pub ssim_weight: f64,
    /// SfMLearner's pose output scale (0.01).
    #[config(default = 0.01)]
    pub pose_output_scale: f64,
    /// The pose network's initial forward translation per frame, in DDVO-normalised depth
    /// units (`PoseNetConfig::initial_forward_translation`); 0: none (SfMLearner).
    #[config(default = 0.0)]
    pub pose_initial_forward: f64,
    /// Adam learning rate (paper: 1e-4, β = (0.9, 0.999), as SfMLearner).
    #[config(default = 1e-4)]
    pub learning_rate: f64,
    /// Channels of both networks divided by this (1: the paper's networks; the CPU demo
    /// preset narrows them, see `nets::narrowed`).
    #[config(default = 1)]
    pub channel_divisor: usize,
    /// The fewest channels a narrowed layer keeps (`nets::narrowed`; 4 unless set). With the
    /// CPU demo's divisor 4, 16 keeps the paper's 16 channels at the finest decoder level and
    /// the first layers of both networks (see experiments/README.md, mc16*).
    #[config(default = 4)]
    pub min_channels: usize,
    /// He initialisation (He et al. 2015) of both networks' hidden ReLU layers instead of
    /// burn's default, which is PyTorch's and leaves almost nothing of the image in the
    /// DispNet's deep features at the start (`nets::HiddenInit`). SfMLearner's TensorFlow code
    /// uses Xavier's. Off: burn's default, as every run before this switch.
    #[config(default = false)]
    pub he_init: bool,
}

impl MonobaConfig {
    /// The paper's main setting: 128x416 input (256x832 depth), every component on.
    pub fn paper_128x416() -> Self {
        Self::new()
    }

    /// The paper's high-resolution setting: 192x640 input (384x1280 depth).
    pub fn paper_192x640() -> Self {
        Self::new().with_height(192).with_width(640)
    }

    /// The depth network's configuration.
    pub fn depth_net(&self) -> DispNetConfig {
        DispNetConfig::new()
            .with_super_resolution(self.super_resolution)
            .with_channel_divisor(self.channel_divisor)
            .with_min_channels(self.min_channels)
            .with_he_init(self.he_init)
    }

    /// The pose network's configuration.
    pub fn pose_net(&self) -> PoseNetConfig {
        PoseNetConfig::new()
            .with_pose_output_scale(self.pose_output_scale)
            .with_initial_forward_translation(self.pose_initial_forward)
            .with_channel_divisor(self.channel_divisor)
            .with_min_channels(self.min_channels)
            .with_he_init(self.he_init)
    }
}

/// Depth and pose networks trained together.
#[derive(Module, Debug)]
pub struct MonobaModel {
    /// Depth network.
    pub depth: DispNet,
    /// Pose network.
    pub pose: PoseNet,
}

impl MonobaModel {
    /// Builds both networks from `config`.
    pub fn new(config: &MonobaConfig, device: &burn::tensor::Device) -> Self {
        Self {
            depth: config.depth_net().init(device),
            pose: config.pose_net().init(device),
        }
    }
}

/// A batch of snippets.
#[derive(Debug, Clone)]
pub struct Batch {
    /// `[B, N, 3, H, W]`, RGB in `[0, 1]`, frames in time order.
    pub frames: Tensor<5>,
    /// `[B, 3, 3]` intrinsics at the input resolution (pixel-centre convention).
    pub intrinsics: Tensor<3>,
    /// The same snippets at a higher resolution, `[B, N, 3, H', W']` (typically `2H x 2W`):
    /// the images the loss terms compare at every scale, resized from these (2x2 average
    /// pooling down, bilinear up). With super-resolution on, the depth at `2H x 2W` is then
    /// checked against real detail instead of up-sampled input pixels (paper Sec. 3.3: a
    /// high-resolution depth learned from a low-resolution image). `None`: the input frames
    /// serve, up-sampled where a scale is finer than the input.
    pub loss_frames: Option<Tensor<5>>,
}

impl Batch {
    /// A batch whose loss images are the input frames themselves.
    pub fn new(frames: Tensor<5>, intrinsics: Tensor<3>) -> Self {
        Self {
            frames,
            intrinsics,
            loss_frames: None,
        }
    }

    /// Snippets in the batch.
    pub fn len(&self) -> usize {
        self.frames.dims()[0]
    }

    /// Whether the batch holds no snippet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Splits the batch into at most `parts` consecutive shares of whole snippets, as even as
    /// possible (the first ones one snippet larger), none empty.
    pub fn split(&self, parts: usize) -> Vec<Batch> {
        let b = self.len();
        let parts = parts.clamp(1, b.max(1));
        let (base, extra) = (b / parts, b % parts);
        let mut start = 0;
        (0..parts)
            .map(|i| {
                let n = base + usize::from(i < extra);
                let share = Batch {
                    frames: self.frames.clone().narrow(0, start, n),
                    intrinsics: self.intrinsics.clone().narrow(0, start, n),
                    loss_frames: self.loss_frames.clone().map(|f| f.narrow(0, start, n)),
                };
                start += n;
                share
            })
            .collect()
    }
}

/// The objective's gradients over `batch` and its term values, computed on `threads`
/// threads, each on its share of the batch (whole snippets) with its own copy of the model and
/// its own autodiff graph (`Module::fork`); `threads <= 1` is the plain
/// `objective(..).backward()`.
///
/// The result is the whole batch's objective, not an average of the shares' own: the shares
/// exchange each cost set's pixel count and clip percentile ([`ShareExchange`]), and each
/// share's plain means are weighted by its fraction of the snippets, so the shares' losses
/// and gradients sum to those of one thread (equal up to float rounding; tested).
///
/// Why: on a CPU backend many of the step's kernels run on one core (Flex multi-threads a
/// kernel only above a size threshold; monoba's sampler is a host loop), so a step on one
/// thread leaves the other cores idle.
pub fn objective_gradients(
    model: &MonobaModel,
    batch: &Batch,
    threads: usize,
    config: &MonobaConfig,
) -> (GradientsParams, LossBreakdown) {
    let b = batch.len();
    if threads <= 1 || b <= 1 {
        let (loss, bd) = objective(&model.depth, &model.pose, batch, config);
        return (GradientsParams::from_grads(loss.backward(), model), bd);
    }
    let device = batch.frames.device();
    let shares = batch.split(threads);
    let exchanges = ShareExchange::for_parts(shares.len());
    let results: Vec<(GradientsParams, LossBreakdown)> = std::thread::scope(|scope| {
        let handles: Vec<_> = shares
            .into_iter()
            .zip(exchanges)
            .map(|(share, exchange)| {
                let replica = model.clone().fork(&device);
                let fraction = share.len() as f64 / b as f64;
                scope.spawn(move || {
                    let (loss, bd) = objective_in(
                        &replica.depth,
                        &replica.pose,
                        &share,
                        config,
                        Some(Share {
                            exchange: &exchange,
                            fraction,
                        }),
                    );
                    (GradientsParams::from_grads(loss.backward(), &replica), bd)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("a training step thread panicked"))
            .collect()
    });
    let mut accumulator = GradientsAccumulator::new();
    let mut total = LossBreakdown::default();
    for (grads, bd) in results {
        accumulator.accumulate(model, grads);
        total += &bd;
    }
    (accumulator.grads(), total)
}

/// Threads for [`objective_gradients`] on `device` when the user asks for "automatic" (0):
/// the CPU's cores on Flex, 1 on any other backend (a GPU or LibTorch runs its own threads).
pub fn automatic_step_threads(device: &burn::tensor::Device) -> usize {
    if device.clone().without_autodiff() == burn::tensor::Device::flex() {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        1
    }
}

/// The objective's term values (after clipping and averaging), each summed over the scales
/// with the scale weights `1 / 2^(s−1)` (unweighted by α, β).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LossBreakdown {
    /// Σ_s ρ(L_re^f) / 2^(s−1).
    pub photometric_forward: f64,
    /// Σ_s ρ(L_re^b) / 2^(s−1) (0 when `backward_sequence` is off).
    pub photometric_backward: f64,
    /// Σ_s ρ(L_dc^f) / 2^(s−1) (0 when `depth_consistency` is off).
    pub depth_consistency_forward: f64,
    /// Σ_s ρ(L_dc^b) / 2^(s−1).
    pub depth_consistency_backward: f64,
    /// Σ_s L_ds / 2^(s−1).
    pub smoothness: f64,
    /// The disparity scale limit's term (0 when `scale_limit_weight` is 0).
    pub scale_limit: f64,
    /// The objective's value.
    pub total: f64,
}

/// Term by term: the breakdown of a sum of objectives (the shares of a batch, or snippets
/// scored one batch at a time).
impl std::ops::AddAssign<&LossBreakdown> for LossBreakdown {
    fn add_assign(&mut self, other: &LossBreakdown) {
        self.photometric_forward += other.photometric_forward;
        self.photometric_backward += other.photometric_backward;
        self.depth_consistency_forward += other.depth_consistency_forward;
        self.depth_consistency_backward += other.depth_consistency_backward;
        self.smoothness += other.smoothness;
        self.scale_limit += other.scale_limit;
        self.total += other.total;
    }
}

/// Per-scale inputs shared by the loss terms.
struct ScaleData {
    /// Images `[N]` of `[B,3,h,w]`.
    images: Vec<Tensor<4>>,
    /// Depths `[N]` of `[B,1,h,w]`.
    depths: Vec<Tensor<4>>,
    /// Disparities (normalised) `[N]` of `[B,1,h,w]`.
    disps: Vec<Tensor<4>>,
    intrinsics: Tensor<3>,
    inv_intrinsics: Tensor<3>,
}

/// Resizes `image [B,C,H,W]` (no gradient) to `height x width`.
///
/// Convention: `align_corners = false` throughout. Exact halvings use 2x2 average pooling
/// (equal to bilinear down-sampling by 2 for even sizes); anything else, the 2x up-sampling of
/// super-resolution included, is bilinear interpolation.
fn resize_image(image: Tensor<4>, height: usize, width: usize) -> Tensor<4> {
    let [_, _, h, w] = image.dims();
    if (h, w) == (height, width) {
        return image;
    }
    if h % 2 == 0 && w % 2 == 0 && h / 2 >= height && w / 2 >= width {
        return resize_image(downsample2(image), height, width);
    }
    interpolate(
        image,
        InterpolateOptions::new(InterpolateMode::Bilinear)
            .with_align_corners(false)
            .with_output_size([height, width]),
    )
}

/// How [`pair_costs`] scores the photometric term: its SSIM weight and, when it auto-masks,
/// the unwarped source's cost against the target.
struct PhotometricOptions {
    ssim_weight: f64,
    identity: Option<Tensor<4>>,
}

/// Costs of one warp of `source` into `target`, each `(cost [B,1,h,w], valid [B,1,h,w])`.
struct PairCosts {
    photometric: Option<(Tensor<4>, Tensor<4>)>,
    depth_consistency: Option<(Tensor<4>, Tensor<4>)>,
}

/// Warps frame `source` into frame `target` with `D_target` and `source_from_target`, and
/// returns the photometric cost (if `photometric`) and the depth-consistency cost of
/// `D_target` against `D_source` (if `depth_consistency`). When both are asked, one
/// back-projection, transform, projection and grid serve both terms.
fn pair_costs(
    data: &ScaleData,
    target: usize,
    source: usize,
    source_from_target: Tensor<3>,
    grid: &Tensor<3>,
    photometric: Option<PhotometricOptions>,
    depth_consistency: bool,
) -> PairCosts {
    let [b, _, h, w] = data.depths[target].dims();
    let points = backproject(
        data.depths[target].clone(),
        data.inv_intrinsics.clone(),
        Some(grid.clone()),
    );
    let points = transform_points(source_from_target, points);
    let (pixels, z) = project(points, data.intrinsics.clone());
    let sgrid = pixels_to_grid(pixels.clone(), h, w, h, w);
    let valid = valid_mask(pixels, z.clone(), h, w, h, w);
    // The image and the depth map are sampled separately on the shared grid: the image is a
    // constant, so its sampling needs no scatter in the backward pass (cheaper on Flex than
    // one sampling of the concatenated, tracked channels).
    let photo = photometric.map(
        |PhotometricOptions {
             ssim_weight,
             identity,
         }| {
            let warped = sample_bilinear(data.images[source].clone(), sgrid.clone());
            let cost = photometric_cost(warped, data.images[target].clone(), ssim_weight);
            // Auto-masking, monodepth2's form: the per-pixel minimum with the unwarped source's
            // cost. That cost is a constant, so a pixel where no warp is better gives no
            // gradient, yet still counts in the mean: masking cannot lower the term.
            let cost = match identity {
                Some(identity) => cost.min_pair(identity),
                None => cost,
            };
            (cost, valid.clone())
        },
    );
    let depth = depth_consistency.then(|| {
        let sampled_depth = sample_bilinear(data.depths[source].clone(), sgrid.clone());
        let z = z.reshape([b, 1, h, w]).clamp_min(1e-3);
        (depth_consistency_cost(z, sampled_depth), valid.clone())
    });
    PairCosts {
        photometric: photo,
        depth_consistency: depth,
    }
}

/// Adds `term_weight · scale_weight · t` to `total`; returns `scale_weight · t` (host value).
fn add_term(
    total: &mut Option<Tensor<1>>,
    t: Tensor<1>,
    scale_weight: f64,
    term_weight: f64,
) -> f64 {
    let value = to_f64_vec(t.clone().detach())[0] * scale_weight;
    let t = t.mul_scalar(scale_weight * term_weight);
    *total = Some(match total.take() {
        Some(acc) => acc + t,
        None => t,
    });
    value
}

fn rho(
    costs: Vec<(Tensor<4>, Tensor<4>)>,
    clip: Option<f64>,
    over_all_pixels: bool,
    share: Option<&ShareExchange>,
) -> Tensor<1> {
    let (c, m): (Vec<_>, Vec<_>) = costs.into_iter().unzip();
    clipped_masked_mean_of_share(
        Tensor::cat(c, 0),
        Tensor::cat(m, 0),
        clip,
        over_all_pixels,
        share,
    )
    .0
}

/// Runs the full forward of a snippet batch and returns the objective and its breakdown.
///
/// `depth_net` sees every frame (batched as `[B·N,3,H,W]`), `pose_net` every consecutive pair
/// `(i, i+1)`, giving `T(i+1 ← i)`.
pub fn objective(
    depth_net: &DispNet,
    pose_net: &PoseNet,
    batch: &Batch,
    config: &MonobaConfig,
) -> (Tensor<1>, LossBreakdown) {
    objective_in(depth_net, pose_net, batch, config, None)
}

/// [`objective`], or with `share` that share's part of its whole batch's objective (see
/// [`objective_of_share`]).
fn objective_in(
    depth_net: &DispNet,
    pose_net: &PoseNet,
    batch: &Batch,
    config: &MonobaConfig,
    share: Option<Share<'_>>,
) -> (Tensor<1>, LossBreakdown) {
    let n = batch.frames.dims()[1];
    assert_eq!(
        n, config.snippet_frames,
        "objective: snippet of {n} frames, config says {}",
        config.snippet_frames
    );
    let (disparities, next_from_current) = network_outputs(depth_net, pose_net, batch);
    objective_of_share(&disparities, &next_from_current, batch, config, share)
}

/// The networks' outputs on a snippet batch: the depth network's 4 disparity scales of every
/// frame (finest first, each `[N·B,1,h,w]`, frame-major: frame `i` is rows `[i·B, (i+1)·B)`)
/// and `T(i+1 ← i)` `[B,4,4]` of every consecutive pair from the pose network.
pub fn network_outputs(
    depth_net: &DispNet,
    pose_net: &PoseNet,
    batch: &Batch,
) -> (Vec<Tensor<4>>, Vec<Tensor<3>>) {
    let [b, n, c, h, w] = batch.frames.dims();
    assert_eq!(
        c,
        3,
        "objective: frames must be [B,N,3,H,W], got {:?}",
        batch.frames.dims()
    );
    assert!(n >= 2, "objective: a snippet needs at least 2 frames");
    let frames = batch.frames.clone();
    let images = frames.clone().swap_dims(0, 1).reshape([n * b, 3, h, w]);
    let out = depth_net.forward(images);
    let pairs = |first: usize| {
        frames
            .clone()
            .narrow(1, first, n - 1)
            .swap_dims(0, 1)
            .reshape([(n - 1) * b, 3, h, w])
    };
    let pose = pose_vector_to_transform(pose_net.forward(pairs(0), pairs(1))); // [(N-1)B,4,4]
    let next_from_current = (0..n - 1)
        .map(|i| pose.clone().narrow(0, i * b, b))
        .collect();
    (out.disparities, next_from_current)
}

/// The objective of given network outputs: `disparities`, the 4 scales (finest first, each
/// `[N·B,1,h,w]`, frame-major as `DispNet::forward` gives them for the snippet's frames) and
/// `next_from_current[i]`, `T(i+1 ← i)` `[B,4,4]` for each consecutive pair.
///
/// `objective` is this on [`network_outputs`]; it also scores given depth and poses (the
/// ground truth of the synthetic world, in the `objective_at_truth` example).
pub fn objective_of_outputs(
    disparities: &[Tensor<4>],
    next_from_current: &[Tensor<3>],
    batch: &Batch,
    config: &MonobaConfig,
) -> (Tensor<1>, LossBreakdown) {
    objective_of_share(disparities, next_from_current, batch, config, None)
}

/// One share of a batch split over threads (see [`objective_gradients`]): how it meets the
/// other shares, and its fraction of the batch's snippets.
struct Share<'a> {
    exchange: &'a ShareExchange,
    fraction: f64,
}

/// [`objective_of_outputs`] of `batch`, or, with `share`, its part of the objective of the
/// whole batch `batch` is a share of: the masked means divide by the whole batch's pixel
/// counts and clip at its percentile, and the plain means (smoothness) are weighted by the
/// share's fraction, so the shares' objectives sum to the batch's.
fn objective_of_share(
    disparities: &[Tensor<4>],
    next_from_current: &[Tensor<3>],
    batch: &Batch,
    config: &MonobaConfig,
    share: Option<Share<'_>>,
) -> (Tensor<1>, LossBreakdown) {
    let exchange = share.as_ref().map(|s| s.exchange);
    let fraction = share.as_ref().map_or(1.0, |s| s.fraction);
    let [b, n, _, h, w] = batch.frames.dims();
    assert_eq!(
        next_from_current.len(),
        n - 1,
        "objective: {} poses for a snippet of {n} frames",
        next_from_current.len()
    );
    let loss_frames = batch
        .loss_frames
        .clone()
        .unwrap_or_else(|| batch.frames.clone());
    {
        let [lb, ln, lc, _, _] = loss_frames.dims();
        assert_eq!(
            [lb, ln, lc],
            [b, n, 3],
            "objective: loss frames {:?} do not match frames {:?}",
            loss_frames.dims(),
            batch.frames.dims()
        );
    }
    let clip = config.clip_loss.then_some(config.clip_percentile);
    let all = config.mean_over_all_pixels;
    let mut total: Option<Tensor<1>> = None;
    let mut bd = LossBreakdown::default();
    let snippet_mean = config
        .normalize_over_snippet
        .then(|| snippet_inverse_depth_mean(disparities[0].clone(), n));
    for (s, disp) in disparities.iter().enumerate() {
        let scale_weight = 1.0 / f64::powi(2.0, s as i32);
        let [_, _, hs, ws] = disp.dims();
        let disp_norm = match &snippet_mean {
            Some(mean) => disp.clone() / mean.clone(),
            None => normalize_inverse_depth(disp.clone()),
        };
        let depth_all = disp_norm.clone().recip();
        let k = scale_intrinsics(
            batch.intrinsics.clone(),
            ws as f64 / w as f64,
            hs as f64 / h as f64,
        );
        let data = ScaleData {
            images: (0..n)
                .map(|i| {
                    let frame = loss_frames.clone().narrow(1, i, 1);
                    let [_, _, _, lh, lw] = frame.dims();
                    resize_image(frame.reshape([b, 3, lh, lw]), hs, ws).detach()
                })
                .collect(),
            depths: (0..n)
                .map(|i| depth_all.clone().narrow(0, i * b, b))
                .collect(),
            disps: (0..n)
                .map(|i| disp_norm.clone().narrow(0, i * b, b))
                .collect(),
            inv_intrinsics: invert_intrinsics(k.clone()),
            intrinsics: k,
        };
        let grid = pixel_grid(hs, ws, &disp.device(), disp.dtype());

        // Consecutive pairs: photometric (and depth consistency, from the same warp),
        // forward (target i, source i+1) and backward (target i+1, source i).
        let dc = config.depth_consistency;
        let (mut photo_f, mut photo_b, mut dc_f, mut dc_b) = (vec![], vec![], vec![], vec![]);
        let push = |costs: PairCosts, photo: &mut Vec<_>, depth: &mut Vec<_>| {
            photo.extend(costs.photometric);
            depth.extend(costs.depth_consistency);
        };
        for (i, next_from_i) in next_from_current.iter().enumerate() {
            // The unwarped cost is symmetric in its two images (SSIM and L1 are): one serves
            // the forward and the backward warp of the pair.
            let identity = config.auto_mask.then(|| {
                photometric_cost(
                    data.images[i + 1].clone(),
                    data.images[i].clone(),
                    config.ssim_weight,
                )
            });
            let photo_options = || PhotometricOptions {
                ssim_weight: config.ssim_weight,
                identity: identity.clone(),
            };
            let forward = pair_costs(
                &data,
                i,
                i + 1,
                next_from_i.clone(),
                &grid,
                Some(photo_options()),
                dc,
            );
            push(forward, &mut photo_f, &mut dc_f);
            if config.backward_sequence {
                let backward = pair_costs(
                    &data,
                    i + 1,
                    i,
                    invert_rigid(next_from_i.clone()),
                    &grid,
                    Some(photo_options()),
                    dc,
                );
                push(backward, &mut photo_b, &mut dc_b);
            }
        }
        // Depth consistency of the non-consecutive pairs (t, t+n), n >= 2.
        if dc {
            for t in 0..n {
                for t2 in t + 2..n {
                    let t2_from_t = chain_transforms(next_from_current, t, t2);
                    if config.backward_sequence {
                        let backward = pair_costs(
                            &data,
                            t2,
                            t,
                            invert_rigid(t2_from_t.clone()),
                            &grid,
                            None,
                            true,
                        );
                        push(backward, &mut vec![], &mut dc_b);
                    }
                    let forward = pair_costs(&data, t, t2, t2_from_t, &grid, None, true);
                    push(forward, &mut vec![], &mut dc_f);
                }
            }
        }
        bd.photometric_forward += add_term(
            &mut total,
            rho(photo_f, clip, all, exchange),
            scale_weight,
            1.0,
        );
        if !photo_b.is_empty() {
            bd.photometric_backward += add_term(
                &mut total,
                rho(photo_b, clip, all, exchange),
                scale_weight,
                1.0,
            );
        }
        let alpha = config.depth_consistency_weight;
        if !dc_f.is_empty() {
            bd.depth_consistency_forward += add_term(
                &mut total,
                rho(dc_f, clip, all, exchange),
                scale_weight,
                alpha,
            );
        }
        if !dc_b.is_empty() {
            bd.depth_consistency_backward += add_term(
                &mut total,
                rho(dc_b, clip, all, exchange),
                scale_weight,
                alpha,
            );
        }

        // Smoothness, averaged over frames.
        let mut smooth: Option<Tensor<1>> = None;
        for i in 0..n {
            let l = smoothness_loss(data.disps[i].clone(), data.images[i].clone());
            smooth = Some(match smooth {
                Some(acc) => acc + l,
                None => l,
            });
        }
        let smooth = smooth.expect("n >= 2").mul_scalar(fraction / n as f64);
        bd.smoothness += add_term(&mut total, smooth, scale_weight, config.smoothness_weight);
    }
    if config.scale_limit_weight > 0.0 {
        // Mean over the share's snippets of max(0, ln(m / limit))², weighted by the share's
        // fraction as smoothness is.
        let m = snippet_means(disparities[0].clone(), n);
        let over = m.div_scalar(config.scale_limit).log().clamp_min(0.0);
        let term = (over.clone() * over).mean().mul_scalar(fraction);
        bd.scale_limit += add_term(&mut total, term, 1.0, config.scale_limit_weight);
    }
    let total = total.expect("at least one scale");
    bd.total = to_f64_vec(total.clone().detach())[0];
    (total, bd)
}
