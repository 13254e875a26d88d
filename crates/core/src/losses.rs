//! Loss terms: photometric (SSIM + L1), depth consistency, edge-aware smoothness, clip loss.
//!
//! Per-pixel costs are `[B,1,H,W]`; masks are `[B,1,H,W]` with values 0 or 1 and no gradient.

use burn::tensor::module::avg_pool2d;
use burn::tensor::ops::AvgPoolOptions;
use burn::tensor::Tensor;

use crate::geometry::to_f64_vec;

/// SSIM's `C1 = 0.01²` (monodepth2 `layers.SSIM`, from Wang et al. 2004 with L = 1).
pub const SSIM_C1: f64 = 0.01 * 0.01;
/// SSIM's `C2 = 0.03²` (monodepth2 `layers.SSIM`).
pub const SSIM_C2: f64 = 0.03 * 0.03;

/// Pads `[B,C,H,W]` by one pixel on each side by reflection (PyTorch `ReflectionPad2d(1)`),
/// built from slices so it is differentiable on every backend.
pub fn reflection_pad1(x: Tensor<4>) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    assert!(
        h >= 2 && w >= 2,
        "reflection_pad1 needs H, W >= 2, got {:?}",
        x.dims()
    );
    let x = Tensor::cat(
        vec![x.clone().narrow(3, 1, 1), x.clone(), x.narrow(3, w - 2, 1)],
        3,
    );
    Tensor::cat(
        vec![x.clone().narrow(2, 1, 1), x.clone(), x.narrow(2, h - 2, 1)],
        2,
    )
}

/// 3x3 average pooling, stride 1, no padding: `[B,C,H,W]` → `[B,C,H−2,W−2]`.
///
/// Computed as a separable box filter (3 shifted row sums, then 3 shifted column sums, / 9),
/// equal to `avg_pool2d(3, 1)` up to rounding: on Flex (burn 0.22.1) it is ~5x faster than
/// `avg_pool2d` forward + backward at 256x832 (see `benches/train_step.rs`).
pub fn box3(x: Tensor<4>) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    let rows =
        x.clone().narrow(3, 0, w - 2) + x.clone().narrow(3, 1, w - 2) + x.narrow(3, 2, w - 2);
    (rows.clone().narrow(2, 0, h - 2) + rows.clone().narrow(2, 1, h - 2) + rows.narrow(2, 2, h - 2))
        .mul_scalar(1.0 / 9.0)
}

fn pool3(x: Tensor<4>) -> Tensor<4> {
    box3(x)
}

/// burn's `avg_pool2d(3, stride 1)`, the reference [`box3`] is tested against.
pub fn avg_pool3(x: Tensor<4>) -> Tensor<4> {
    avg_pool2d(x, AvgPoolOptions::new([3, 3]).with_stride([1, 1]))
}

/// monodepth2's SSIM dissimilarity `clamp((1 − SSIM) / 2, 0, 1)` per pixel and channel:
/// `x, y [B,C,H,W]` → `[B,C,H,W]`; 3x3 average pooling over a 1-pixel reflection padding,
/// `C1 = 0.01²`, `C2 = 0.03²`.
pub fn ssim_dissimilarity(x: Tensor<4>, y: Tensor<4>) -> Tensor<4> {
    let x = reflection_pad1(x);
    let y = reflection_pad1(y);
    let mu_x = pool3(x.clone());
    let mu_y = pool3(y.clone());
    let sigma_x = pool3(x.clone().square()) - mu_x.clone().square();
    let sigma_y = pool3(y.clone().square()) - mu_y.clone().square();
    let sigma_xy = pool3(x * y) - mu_x.clone() * mu_y.clone();
    let n = (mu_x.clone() * mu_y.clone())
        .mul_scalar(2.0)
        .add_scalar(SSIM_C1)
        * sigma_xy.mul_scalar(2.0).add_scalar(SSIM_C2);
    let d = (mu_x.square() + mu_y.square()).add_scalar(SSIM_C1)
        * (sigma_x + sigma_y).add_scalar(SSIM_C2);
    (n / d)
        .neg()
        .add_scalar(1.0)
        .mul_scalar(0.5)
        .clamp(0.0, 1.0)
}

/// Photometric cost per pixel `[B,1,H,W]` of a reconstruction against its target
/// (both `[B,C,H,W]`): `α (1 − SSIM)/2 + (1 − α) |x − y|`, each averaged over channels
/// (monodepth2 `compute_reprojection_loss`; α = `ssim_weight`, the paper's 0.85).
pub fn photometric_cost(
    reconstruction: Tensor<4>,
    target: Tensor<4>,
    ssim_weight: f64,
) -> Tensor<4> {
    let l1 = (reconstruction.clone() - target.clone()).abs().mean_dim(1);
    let ssim = ssim_dissimilarity(reconstruction, target).mean_dim(1);
    ssim.mul_scalar(ssim_weight) + l1.mul_scalar(1.0 - ssim_weight)
}

/// Depth-consistency cost per pixel `[B,1,H,W]`:
/// `|z − d| / (z + d)` of `z` (the target points' depth in the other frame) against `d` (the
/// other frame's depth sampled there).
///
/// Choice: the normalised difference rather than plain L1, because the monocular depth scale is
/// arbitrary (DDVO-normalised): it is scale-invariant, bounded in `[0, 1]` so its clip
/// percentile is comparable across scenes, and it cannot be lowered by shrinking all depths.
pub fn depth_consistency_cost(z: Tensor<4>, sampled_depth: Tensor<4>) -> Tensor<4> {
    (z.clone() - sampled_depth.clone()).abs() / (z + sampled_depth).clamp_min(1e-6)
}

/// monodepth2's `get_smooth_loss` on mean-normalised disparity: `disp [B,1,H,W]`,
/// `image [B,3,H,W]` → scalar `mean(|∂x d| e^{−|∂x I|}) + mean(|∂y d| e^{−|∂y I|})`, with
/// `d = disp / (mean(disp) + 1e-7)` per image and `|∂I|` averaged over channels.
pub fn smoothness_loss(disp: Tensor<4>, image: Tensor<4>) -> Tensor<1> {
    let [b, _, h, w] = disp.dims();
    let mean = disp
        .clone()
        .reshape([b as i64, -1])
        .mean_dim(1)
        .reshape([b, 1, 1, 1]);
    let d = disp / mean.add_scalar(1e-7);
    let dx = (d.clone().narrow(3, 0, w - 1) - d.clone().narrow(3, 1, w - 1)).abs();
    let dy = (d.clone().narrow(2, 0, h - 1) - d.narrow(2, 1, h - 1)).abs();
    let ix = (image.clone().narrow(3, 0, w - 1) - image.clone().narrow(3, 1, w - 1))
        .abs()
        .mean_dim(1);
    let iy = (image.clone().narrow(2, 0, h - 1) - image.narrow(2, 1, h - 1))
        .abs()
        .mean_dim(1);
    (dx * ix.neg().exp()).mean() + (dy * iy.neg().exp()).mean()
}

/// The `q`-th percentile (0..=100) of `values`, numpy's default linear interpolation.
///
/// # Panics
/// If `values` is empty.
pub fn percentile(values: &mut [f64], q: f64) -> f64 {
    assert!(!values.is_empty(), "percentile of an empty set");
    let n = values.len();
    let pos = (q / 100.0).clamp(0.0, 1.0) * (n - 1) as f64;
    let lo = pos.floor() as usize;
    let frac = pos - lo as f64;
    let (_, lo_v, upper) = values.select_nth_unstable_by(lo, f64::total_cmp);
    let lo_v = *lo_v;
    if frac == 0.0 || upper.is_empty() {
        return lo_v;
    }
    let hi_v = upper.iter().copied().fold(f64::INFINITY, f64::min);
    lo_v + frac * (hi_v - lo_v)
}

/// ρ of the paper: the clip loss then the masked mean, over one cost set.
///
/// `cost [B,1,H,W]` and `valid [B,1,H,W]` (0/1). With `clip_percentile = Some(q)`, the `q`-th
/// percentile `τ` of the valid costs is computed on the host from detached values, and the
/// cost becomes `m·c + (1 − m)·τ` with the detached mask `m = [c ≤ τ]`: clipped costs are set
/// to `τ` and get exactly zero gradient. Returns `Σ valid · cost' / max(n, 1)` (shape `[1]`)
/// and `τ` (if clipped), where `n` is the number of valid pixels, or with `over_all_pixels`
/// the number of all pixels of the set (see `MonobaConfig::mean_over_all_pixels`).
pub fn clipped_masked_mean(
    cost: Tensor<4>,
    valid: Tensor<4>,
    clip_percentile: Option<f64>,
    over_all_pixels: bool,
) -> (Tensor<1>, Option<f64>) {
    clipped_masked_mean_of_share(cost, valid, clip_percentile, over_all_pixels, None)
}

/// [`clipped_masked_mean`] of one share of a cost set split over threads: the pixel counts
/// and the percentile are those of the whole set (gathered from every share through
/// `share`), so the shares' results sum to the whole set's. `None`: the set is whole.
pub fn clipped_masked_mean_of_share(
    cost: Tensor<4>,
    valid: Tensor<4>,
    clip_percentile: Option<f64>,
    over_all_pixels: bool,
    share: Option<&ShareExchange>,
) -> (Tensor<1>, Option<f64>) {
    let valid = valid.detach();
    let local = [
        to_f64_vec(valid.clone().sum())[0],
        valid.shape().num_elements() as f64,
    ];
    let [count, all] = match share {
        Some(x) => x
            .gather(local.to_vec())
            .chunks_exact(2)
            .fold([0.0, 0.0], |acc, c| [acc[0] + c[0], acc[1] + c[1]]),
        None => local,
    };
    let denominator = if over_all_pixels { all } else { count };
    let mut threshold = None;
    let cost = match clip_percentile {
        // `count` is the whole set's, so every share takes this branch or none does.
        Some(q) if count > 0.0 => {
            let c = to_f64_vec(cost.clone().detach());
            let v = to_f64_vec(valid.clone());
            let kept: Vec<f64> = c
                .iter()
                .zip(&v)
                .filter(|(_, m)| **m > 0.5)
                .map(|(c, _)| *c)
                .collect();
            let mut kept = match share {
                Some(x) => x.gather(kept),
                None => kept,
            };
            let tau = percentile(&mut kept, q);
            threshold = Some(tau);
            let keep = cost
                .clone()
                .detach()
                .lower_equal_elem(tau)
                .float()
                .cast(cost.dtype())
                .detach();
            let clipped = keep.clone().neg().add_scalar(1.0).mul_scalar(tau);
            cost * keep + clipped
        }
        _ => cost,
    };
    // `mul_scalar` by the reciprocal, not `div_scalar`: burn-autodiff 0.22.1 computes the
    // `div_scalar` backward as `1.0 / rhs.elem::<f32>()`, losing f64 precision.
    (
        (cost * valid).sum().mul_scalar(1.0 / denominator.max(1.0)),
        threshold,
    )
}

/// What the shares of one batch, split over threads, exchange so that batch-wide statistics
/// (a cost set's pixel count and clip percentile) are those of the whole batch: each share's
/// thread calls [`ShareExchange::gather`] at the same points in the same order (the shares
/// run the same objective on the same shapes).
#[derive(Clone)]
pub struct ShareExchange {
    shared: std::sync::Arc<ExchangeState>,
    index: usize,
}

struct ExchangeState {
    barrier: std::sync::Barrier,
    slots: std::sync::Mutex<Vec<Vec<f64>>>,
}

impl ShareExchange {
    /// One exchange per share of a batch split into `parts`, in share order.
    pub fn for_parts(parts: usize) -> Vec<ShareExchange> {
        let shared = std::sync::Arc::new(ExchangeState {
            barrier: std::sync::Barrier::new(parts),
            slots: std::sync::Mutex::new(vec![Vec::new(); parts]),
        });
        (0..parts)
            .map(|index| ShareExchange {
                shared: shared.clone(),
                index,
            })
            .collect()
    }

    /// Every share's `values`, concatenated in share order; blocks until all shares called.
    pub fn gather(&self, values: Vec<f64>) -> Vec<f64> {
        let lock = || {
            self.shared
                .slots
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
        };
        lock()[self.index] = values;
        self.shared.barrier.wait();
        let all = lock().concat();
        // No share may overwrite its slot before every share has read them all.
        self.shared.barrier.wait();
        all
    }
}
