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
/// equal to `avg_pool2d(3, 1)` up to rounding and cheaper on Flex forward and backward
/// (docs/benchmarks.md).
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
///
/// On Flex one pass of monoba's kernel (`kernels::photometric`), one autodiff node; elsewhere
/// [`photometric_cost_reference`], burn's ops, which the kernel equals in value and gradients.
pub fn photometric_cost(
    reconstruction: Tensor<4>,
    target: Tensor<4>,
    ssim_weight: f64,
) -> Tensor<4> {
    crate::kernels::loss_ops::photometric_cost(
        reconstruction,
        target,
        ssim_weight,
        photometric_cost_reference,
    )
}

/// [`photometric_cost`] as burn's ops: [`ssim_dissimilarity`] and the L1 difference, each
/// averaged over channels.
pub fn photometric_cost_reference(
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

/// The valid costs of a cost set, on the host: `cost [B,1,H,W]` where `valid` (0/1) is set,
/// in memory order (detached values; what the clip percentile is taken over).
pub fn valid_values(cost: Tensor<4>, valid: Tensor<4>) -> Vec<f64> {
    let c = to_f64_vec(cost.detach());
    let v = to_f64_vec(valid.detach());
    c.iter()
        .zip(&v)
        .filter(|(_, m)| **m > 0.5)
        .map(|(c, _)| *c)
        .collect()
}

/// The clip loss (paper Sec. 3.4) at threshold `tau`: the cost becomes `m·c + (1 − m)·τ` with
/// the detached mask `m = [c ≤ τ]`, so clipped costs are set to `τ` and get exactly zero
/// gradient.
pub fn clip_above(cost: Tensor<4>, tau: f64) -> Tensor<4> {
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

/// `Σ valid · cost` (shape `[1]`).
pub fn masked_sum(cost: Tensor<4>, valid: Tensor<4>) -> Tensor<1> {
    (cost * valid).sum()
}

/// ρ of the paper over one whole cost set: the clip loss then the masked mean.
///
/// `cost [B,1,H,W]` and `valid [B,1,H,W]` (0/1). With `clip_percentile = Some(q)`, the `q`-th
/// percentile `τ` of the valid costs (host, detached values) clips the cost ([`clip_above`]).
/// Returns `Σ valid · cost' / max(n, 1)` (shape `[1]`), `n` the number of valid pixels, and
/// `τ` (if clipped). The objective computes the same over a batch split into shares.
pub fn clipped_masked_mean(
    cost: Tensor<4>,
    valid: Tensor<4>,
    clip_percentile: Option<f64>,
) -> (Tensor<1>, Option<f64>) {
    let valid = valid.detach();
    let count = to_f64_vec(valid.clone().sum())[0];
    let mut threshold = None;
    let cost = match clip_percentile {
        Some(q) if count > 0.0 => {
            let tau = percentile(&mut valid_values(cost.clone(), valid.clone()), q);
            threshold = Some(tau);
            clip_above(cost, tau)
        }
        _ => cost,
    };
    // `mul_scalar` by the reciprocal: burn-autodiff 0.22.1's `div_scalar` backward is f32.
    (
        masked_sum(cost, valid).mul_scalar(1.0 / count.max(1.0)),
        threshold,
    )
}
