//! The paper's objective summed over the depth network's 4 scales and the snippet's pairs
//! (module docs of [`super`]).

use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::Tensor;

use super::pairs::{pair_costs, ConsistencyOptions, PairCosts, PhotometricOptions, ScaleData};
use super::rho::rho;
use super::{BatchShare, LossBreakdown};
use crate::batch::Batch;
use crate::config::ObjectiveConfig;
use crate::geometry::{
    chain_transforms, invert_intrinsics, invert_rigid, pixel_grid, scale_intrinsics, to_f64_vec,
};
use crate::losses::{photometric_cost, smoothness_loss};
use crate::nets::{
    downsample2, normalize_inverse_depth, snippet_inverse_depth_mean, snippet_means,
};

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

/// Added to a cost where its source does not see the pixel, so that the per-pixel minimum
/// takes a source that does; far above any photometric cost (SSIM and L1 terms lie in [0, 1]).
const UNSEEN_COST: f64 = 1e3;

/// The per-pixel minimum of one target's `(cost, valid)` over its sources, over the pixels
/// some source sees: valid where any is. `None` for a target with no sources.
fn min_over_sources(costs: Vec<(Tensor<4>, Tensor<4>)>) -> Option<(Tensor<4>, Tensor<4>)> {
    costs
        .into_iter()
        .map(|(cost, valid)| {
            let unseen = valid.clone().neg().add_scalar(1.0).mul_scalar(UNSEEN_COST);
            (cost + unseen, valid)
        })
        .reduce(|(c1, v1), (c2, v2)| (c1.min_pair(c2), v1.max_pair(v2)))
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

/// The objective of `disparities` and `next_from_current` (see [`super::objective_of_outputs`])
/// on `batch`, as one share of its whole batch: the masked means divide by the whole batch's
/// pixel counts and clip at its percentile, and the plain means (smoothness, scale limit) are
/// weighted by the share's fraction, so the shares' objectives sum to the batch's.
pub(super) fn objective_of_outputs(
    disparities: &[Tensor<4>],
    next_from_current: &[Tensor<3>],
    batch: &Batch,
    config: &ObjectiveConfig,
    share: &dyn BatchShare,
) -> (Tensor<1>, LossBreakdown) {
    let fraction = share.fraction();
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
    let [_, _, _, loss_h, loss_w] = loss_frames.dims();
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
        }
        .mul_scalar(config.normalized_inverse_depth_mean);
        // The size the pairs are scored at: the scale's own, or with full-resolution scales
        // the loss frames' where the scale is coarser.
        let (hp, wp) = match config.extensions.full_resolution_scales && hs * ws < loss_h * loss_w {
            true => (loss_h, loss_w),
            false => (hs, ws),
        };
        let depth_all = match (hp, wp) == (hs, ws) {
            true => disp_norm.clone(),
            false => interpolate(
                disp_norm.clone(),
                InterpolateOptions::new(InterpolateMode::Bilinear)
                    .with_align_corners(false)
                    .with_output_size([hp, wp]),
            ),
        }
        .recip();
        let k = scale_intrinsics(
            batch.intrinsics.clone(),
            wp as f64 / w as f64,
            hp as f64 / h as f64,
        );
        let frames_at = |height: usize, width: usize| -> Vec<Tensor<4>> {
            (0..n)
                .map(|i| {
                    let frame = loss_frames.clone().narrow(1, i, 1);
                    resize_image(frame.reshape([b, 3, loss_h, loss_w]), height, width).detach()
                })
                .collect()
        };
        let data = ScaleData {
            images: frames_at(hp, wp),
            depths: (0..n)
                .map(|i| depth_all.clone().narrow(0, i * b, b))
                .collect(),
            disps: (0..n)
                .map(|i| disp_norm.clone().narrow(0, i * b, b))
                .collect(),
            inv_intrinsics: invert_intrinsics(k.clone()),
            intrinsics: k,
        };
        let grid = pixel_grid(hp, wp, &disp.device(), disp.dtype());

        // Consecutive pairs: photometric (and depth consistency, from the same warp),
        // forward (target i, source i+1) and backward (target i+1, source i).
        let dc = config.depth_consistency.then_some(ConsistencyOptions {
            occlusion_aware: config.extensions.occlusion_aware_consistency,
        });
        let min_reprojection = config.extensions.min_reprojection;
        let all_pairs = min_reprojection || config.extensions.all_pairs_photometric;
        let (mut photo_f, mut photo_b, mut dc_f, mut dc_b) = (vec![], vec![], vec![], vec![]);
        // With min_reprojection, each target's photometric costs over its sources.
        let mut photo_of_target: Vec<Vec<(Tensor<4>, Tensor<4>)>> = vec![vec![]; n];
        let push = |costs: PairCosts, photo: &mut Vec<_>, depth: &mut Vec<_>| {
            photo.extend(costs.photometric);
            depth.extend(costs.depth_consistency);
        };
        // The unwarped cost is symmetric in its two images (SSIM and L1 are): one serves the
        // forward and the backward warp of a pair.
        let photo_options = |a: usize, b: usize| PhotometricOptions {
            ssim_weight: config.ssim_weight,
            identity: config.extensions.auto_mask.then(|| {
                photometric_cost(
                    data.images[b].clone(),
                    data.images[a].clone(),
                    config.ssim_weight,
                )
            }),
        };
        for (i, next_from_i) in next_from_current.iter().enumerate() {
            let options = photo_options(i, i + 1);
            let forward = pair_costs(
                &data,
                i,
                i + 1,
                next_from_i.clone(),
                &grid,
                Some(options.clone()),
                dc,
            );
            match min_reprojection {
                true => push(forward, &mut photo_of_target[i], &mut dc_f),
                false => push(forward, &mut photo_f, &mut dc_f),
            }
            if config.backward_sequence {
                let backward = pair_costs(
                    &data,
                    i + 1,
                    i,
                    invert_rigid(next_from_i.clone()),
                    &grid,
                    Some(options),
                    dc,
                );
                match min_reprojection {
                    true => push(backward, &mut photo_of_target[i + 1], &mut dc_b),
                    false => push(backward, &mut photo_b, &mut dc_b),
                }
            }
        }
        // The non-consecutive pairs (t, t+n), n >= 2: depth consistency, and with
        // min_reprojection or all_pairs_photometric the photometric cost too.
        if dc.is_some() || all_pairs {
            for t in 0..n {
                for t2 in t + 2..n {
                    // One unwarped cost serves both directions of the pair.
                    let photo = all_pairs.then(|| photo_options(t, t2));
                    let t2_from_t = chain_transforms(next_from_current, t, t2);
                    if config.backward_sequence {
                        let backward = pair_costs(
                            &data,
                            t2,
                            t,
                            invert_rigid(t2_from_t.clone()),
                            &grid,
                            photo.clone(),
                            dc,
                        );
                        match min_reprojection {
                            true => push(backward, &mut photo_of_target[t2], &mut dc_b),
                            false => push(backward, &mut photo_b, &mut dc_b),
                        }
                    }
                    let forward = pair_costs(&data, t, t2, t2_from_t, &grid, photo, dc);
                    match min_reprojection {
                        true => push(forward, &mut photo_of_target[t], &mut dc_f),
                        false => push(forward, &mut photo_f, &mut dc_f),
                    }
                }
            }
        }
        if min_reprojection {
            photo_f = photo_of_target
                .into_iter()
                .filter_map(min_over_sources)
                .collect();
        }
        bd.photometric_forward +=
            add_term(&mut total, rho(photo_f, clip, share), scale_weight, 1.0);
        if !photo_b.is_empty() {
            bd.photometric_backward +=
                add_term(&mut total, rho(photo_b, clip, share), scale_weight, 1.0);
        }
        let alpha = config.depth_consistency_weight;
        if !dc_f.is_empty() {
            bd.depth_consistency_forward +=
                add_term(&mut total, rho(dc_f, clip, share), scale_weight, alpha);
        }
        if !dc_b.is_empty() {
            bd.depth_consistency_backward +=
                add_term(&mut total, rho(dc_b, clip, share), scale_weight, alpha);
        }

        // Smoothness, averaged over frames, at the scale's own size.
        let own_images = match (hp, wp) == (hs, ws) {
            true => data.images.clone(),
            false => frames_at(hs, ws),
        };
        let mut smooth: Option<Tensor<1>> = None;
        for (disp, image) in data.disps.iter().zip(own_images) {
            let l = smoothness_loss(disp.clone(), image);
            smooth = Some(match smooth {
                Some(acc) => acc + l,
                None => l,
            });
        }
        let smooth = smooth.expect("n >= 2").mul_scalar(fraction / n as f64);
        bd.smoothness += add_term(&mut total, smooth, scale_weight, config.smoothness_weight);
    }
    if let Some(limit) = config
        .extensions
        .scale_limit
        .as_ref()
        .filter(|l| l.weight > 0.0)
    {
        // Mean over the share's snippets of max(0, ln(m / limit))², weighted by the share's
        // fraction as smoothness is.
        let m = snippet_means(disparities[0].clone(), n);
        let over = m.div_scalar(limit.limit).log().clamp_min(0.0);
        let term = (over.clone() * over).mean().mul_scalar(fraction);
        bd.scale_limit += add_term(&mut total, term, 1.0, limit.weight);
    }
    let total = total.expect("at least one scale");
    bd.total = to_f64_vec(total.clone().detach())[0];
    (total, bd)
}
