//! The full objective on a tiny snippet batch: finite, gradients reach both networks, and each
//! ablation switch removes its term.

use burn::tensor::{Device, Tensor, TensorData};

use super::common::{intrinsics_host, Rng};
use crate::config::{ModelConfig, ObjectiveConfig, ScaleLimitConfig};
use crate::geometry::to_f64_vec;
use crate::objective::*;
use crate::{
    objective_gradients, objective_gradients_of_part, Batch, LossBreakdown, MonobaModel,
    ProcessShare,
};
use burn::module::Module;

fn tiny_batch(device: &Device, b: usize, n: usize, h: usize, w: usize) -> Batch {
    let frames = Rng(7).vec(b * n * 3 * h * w, 0.0, 1.0);
    let frames: Vec<f32> = frames.into_iter().map(|v| v as f32).collect();
    let k: Vec<f32> = intrinsics_host(h, w)
        .repeat(b)
        .into_iter()
        .map(|v| v as f32)
        .collect();
    Batch::new(
        Tensor::from_data(TensorData::new(frames, [b, n, 3, h, w]), device),
        Tensor::from_data(TensorData::new(k, [b, 3, 3]), device),
    )
}

/// Inverse depth maps `[frames, 1, hs, ws]` at the objective's four scales of an `h x w`
/// input (the super-resolved 2x first, then 1, 1/2 and 1/4), each from `values(hs, ws)`,
/// row-major and frame-major.
fn maps_at_scales(
    d: &Device,
    (h, w): (usize, usize),
    frames: usize,
    values: impl Fn(usize, usize) -> Vec<f32>,
) -> Vec<Tensor<4>> {
    [(2 * h, 2 * w), (h, w), (h / 2, w / 2), (h / 4, w / 4)]
        .iter()
        .map(|&(hs, ws)| Tensor::from_data(TensorData::new(values(hs, ws), [frames, 1, hs, ws]), d))
        .collect()
}

fn tiny_model() -> ModelConfig {
    ModelConfig::paper_128x416().at_size(32, 96)
}

/// The paper's objective.
fn paper() -> ObjectiveConfig {
    ObjectiveConfig::new()
}

#[test]
fn presets_hold_the_papers_values() {
    let m = ModelConfig::paper_128x416();
    let i = &m.input;
    assert_eq!((i.height, i.width, i.snippet_frames), (128, 416, 3));
    assert!(m.depth_net.super_resolution);
    assert_eq!(m.pose_net.output_scale, 0.01);
    let c = paper();
    assert!(c.backward_sequence && c.depth_consistency && c.clip_loss);
    assert_eq!(
        (
            c.clip_percentile,
            c.depth_consistency_weight,
            c.smoothness_weight,
            c.ssim_weight
        ),
        (95.0, 1.0, 0.01, 0.85)
    );
    assert!(!c.extensions.auto_mask && c.extensions.scale_limit.is_none());
    let m = ModelConfig::paper_192x640();
    assert_eq!((m.input.height, m.input.width), (192, 640));
}

#[test]
fn objective_is_finite_and_reaches_both_networks() {
    let ad = Device::flex().autodiff();
    let config = paper();
    let model = MonobaModel::new(&tiny_model(), &ad);
    let batch = tiny_batch(&ad, 2, 3, 32, 96);
    let (loss, bd) = objective(&model, &batch, &config);
    println!("{bd:?}");
    assert!(bd.total.is_finite() && bd.total > 0.0);
    assert!(bd.photometric_forward > 0.0 && bd.photometric_backward > 0.0);
    assert!(bd.depth_consistency_forward > 0.0 && bd.depth_consistency_backward > 0.0);
    assert!(bd.smoothness >= 0.0);
    let recomposed = bd.photometric_forward
        + bd.photometric_backward
        + config.depth_consistency_weight
            * (bd.depth_consistency_forward + bd.depth_consistency_backward)
        + config.smoothness_weight * bd.smoothness;
    assert!(
        (recomposed - bd.total).abs() < 1e-4 * bd.total,
        "{recomposed} vs {}",
        bd.total
    );
    let grads = loss.backward();
    let grads = burn::optim::GradientsParams::from_grads(grads, &model);
    // Every parameter tensor gets a gradient: DispNet+SR has 14 encoder convs, 7 up-convs,
    // 7 iconvs, 3 heads and the SR layer (32 layers), PoseNet 8, each weight + bias.
    assert_eq!(grads.len(), 2 * (32 + 8), "gradients reach every parameter");
}

#[test]
fn ablation_switches_remove_their_terms() {
    let ad = Device::flex();
    let config = paper()
        .with_backward_sequence(false)
        .with_depth_consistency(false)
        .with_clip_loss(false);
    let mut model_config = tiny_model().at_size(40, 100);
    model_config.input.snippet_frames = 2;
    model_config.depth_net.super_resolution = false;
    let model = MonobaModel::new(&model_config, &ad);
    // 40x100 is not a multiple of 2^7: decoder crops and odd-sized scales (5x13 at 1/8).
    let batch = tiny_batch(&ad, 1, 2, 40, 100);
    let (loss, bd) = objective(&model, &batch, &config);
    assert_eq!(bd.photometric_backward, 0.0);
    assert_eq!(bd.depth_consistency_forward, 0.0);
    assert_eq!(bd.depth_consistency_backward, 0.0);
    assert!(bd.photometric_forward > 0.0);
    assert!((to_f64_vec(loss)[0] - bd.total).abs() < 1e-9);
}

#[test]
fn clip_loss_lowers_the_objective_and_empty_masks_are_safe() {
    let d = Device::flex();
    let config = paper();
    let model = MonobaModel::new(&tiny_model(), &d);
    let batch = tiny_batch(&d, 1, 3, 32, 96);
    let (_, clipped) = objective(&model, &batch, &config);
    let (_, plain) = objective(&model, &batch, &config.clone().with_clip_loss(false));
    println!("clip on {:.6}, off {:.6}", clipped.total, plain.total);
    assert!(clipped.photometric_forward < plain.photometric_forward);
    assert!(clipped.total < plain.total);
    // A cost set with no valid pixel contributes 0 (no percentile, no division by zero).
    let cost = Tensor::<4>::ones([1, 1, 2, 2], &d);
    let (v, tau) = crate::losses::clipped_masked_mean(cost.clone(), cost.zeros_like(), Some(95.0));
    assert_eq!((to_f64_vec(v)[0], tau), (0.0, None));
}

#[test]
fn loss_frames_feed_every_scale_and_default_to_the_input_frames() {
    // Loss frames that are the input frames give the objective without loss frames; sharper
    // 2x frames (whose 2x2 means are the input frames) change the super-resolved scale's
    // photometric terms; without super-resolution, whose finest scale is the input's, those
    // 2x2 means are all the objective sees, so it is the plain one again.
    let d = Device::flex();
    let config = paper();
    let model = MonobaModel::new(&tiny_model(), &d);
    let (b, n, h, w) = (1, 3, 32, 96);
    let batch = tiny_batch(&d, b, n, h, w);
    let itself = Batch {
        loss_frames: Some(batch.frames.clone()),
        ..batch.clone()
    };
    let (_, plain) = objective(&model, &batch, &config);
    let (_, same) = objective(&model, &itself, &config);
    assert_eq!(plain, same);
    // Detail whose 2x2 means are the input frames: a checkerboard of ±0.05 on top of them.
    let base = batch.frames.clone().reshape([b * n, 3, h, 1, w, 1]);
    let base = base.expand([b * n, 3, h, 2, w, 2]);
    let checker: Vec<f32> = (0..4)
        .map(|i| if i == 0 || i == 3 { 0.05 } else { -0.05 })
        .collect();
    let checker = Tensor::<6>::from_data(TensorData::new(checker, [1, 1, 1, 2, 1, 2]), &d);
    let sharp = (base + checker).reshape([b, n, 3, 2 * h, 2 * w]);
    let with_sharp = Batch {
        loss_frames: Some(sharp),
        ..batch.clone()
    };
    let (_, sharp_bd) = objective(&model, &with_sharp, &config);
    println!("plain {plain:?}\nsharp {sharp_bd:?}");
    assert!(
        (sharp_bd.photometric_forward - plain.photometric_forward).abs()
            > 1e-3 * plain.photometric_forward,
        "the 2x frames are compared at the super-resolved scale"
    );
    // Without super-resolution the finest scale is the input's: the 2x2 means are the input
    // frames again, so the objective is the plain one.
    let mut no_sr = tiny_model();
    no_sr.depth_net.super_resolution = false;
    let model = MonobaModel::new(&no_sr, &d);
    let (_, a) = objective(&model, &batch, &config);
    let (_, c) = objective(&model, &with_sharp, &config);
    assert!((a.total - c.total).abs() < 1e-5 * a.total, "{a:?} vs {c:?}");
}

#[test]
fn snippet_mean_is_one_factor_per_snippet_over_all_its_frames() {
    let d = super::common::flex();
    // N = 2 frames, B = 2 snippets, frame-major: rows (f0 s0), (f0 s1), (f1 s0), (f1 s1).
    let maps: Vec<f64> = [1.0, 10.0, 3.0, 30.0]
        .iter()
        .flat_map(|v| [*v, *v + 2.0]) // 1x2 maps with means v + 1
        .collect();
    let finest = super::common::t64(maps, [4, 1, 1, 2], &d);
    let mean = to_f64_vec(crate::nets::snippet_inverse_depth_mean(finest, 2));
    // Snippet 0: frames with means 2 and 4 → 3; snippet 1: 11 and 31 → 21.
    assert_eq!(mean, vec![3.0, 21.0, 3.0, 21.0]);
}

/// The true depth and pose of a camera moving 1 m towards a wall at 10 m: depth consistency is
/// zero when the snippet shares one normaliser (DDVO's code) and not when each frame is
/// normalised by its own mean (the frames then disagree on the depth scale).
#[test]
fn true_depth_is_depth_consistent_only_under_one_normaliser_per_snippet() {
    let d = super::common::flex();
    let (h, w) = (16, 48);
    let (z0, z1) = (10.0, 9.0);
    let batch = tiny_batch(&d, 1, 2, h, w);
    let disparities = maps_at_scales(&d, (h, w), 2, |hs, ws| {
        let mut v = vec![(1.0 / z0) as f32; hs * ws];
        v.extend(vec![(1.0 / z1) as f32; hs * ws]);
        v
    });
    // Depth is measured in units of 1 / (c · snippet mean disparity), c the normalised mean:
    // the translation too.
    let config = paper().with_clip_loss(false);
    let m = (1.0 / z0 + 1.0 / z1) / 2.0 / config.normalized_inverse_depth_mean;
    let pose = crate::geometry::pose_vector_to_transform(Tensor::from_data(
        TensorData::new(vec![0.0f32, 0.0, (-m) as f32, 0.0, 0.0, 0.0], [1, 6]),
        &d,
    ));
    let dc = |c: &ObjectiveConfig| {
        let (_, bd) = objective_of_outputs(&disparities, std::slice::from_ref(&pose), &batch, c);
        (bd.depth_consistency_forward, bd.depth_consistency_backward)
    };
    let (snippet_f, snippet_b) = dc(&config);
    let (frame_f, frame_b) = dc(&config.clone().with_normalize_over_snippet(false));
    assert!(
        snippet_f < 1e-5 && snippet_b < 1e-5,
        "{snippet_f} {snippet_b}"
    );
    // Per frame both maps become depth 1 / c: z' = (1 − c·m) / c against 1 / c,
    // |Δ|/(z'+d) ≈ 0.055 per scale, Σ_s 1/2^s ≈ 1.875 of it.
    assert!(frame_f > 0.05 && frame_b > 0.05, "{frame_f} {frame_b}");
}

#[test]
fn occlusion_aware_consistency_drops_only_the_points_hidden_in_the_source() {
    let d = super::common::flex();
    let (h, w) = (16, 48);
    let batch = tiny_batch(&d, 1, 2, h, w);
    // A still camera; frame 0 sees a wall at 10, frame 1 the same wall with a surface at
    // 5 in front of its right half (as a car that drove into view).
    let disparities = maps_at_scales(&d, (h, w), 2, |hs, ws| {
        // Frame 0 all at 0.1; frame 1 row-major, the left half of each row 0.1, the right 0.2.
        let mut v = vec![0.1f32; hs * ws];
        for _ in 0..hs {
            v.extend(std::iter::repeat_n(0.1f32, ws / 2));
            v.extend(std::iter::repeat_n(0.2f32, ws - ws / 2));
        }
        v
    });
    let still = crate::geometry::pose_vector_to_transform(Tensor::zeros([1, 6], &d));
    let plain = paper().with_clip_loss(false);
    let mut aware = plain.clone();
    aware.extensions.occlusion_aware_consistency = true;
    let terms = |c: &ObjectiveConfig| {
        let (_, bd) = objective_of_outputs(&disparities, std::slice::from_ref(&still), &batch, c);
        bd
    };
    let (plain_terms, aware_terms) = (terms(&plain), terms(&aware));
    let (plain_f, plain_b) = (
        plain_terms.depth_consistency_forward,
        plain_terms.depth_consistency_backward,
    );
    let (aware_f, aware_b) = (
        aware_terms.depth_consistency_forward,
        aware_terms.depth_consistency_backward,
    );
    // Plain: half the pixels disagree (10 against 5) in either direction.
    assert!(
        plain_f > 0.1 && (plain_f - plain_b).abs() < 1e-6,
        "{plain_f} {plain_b}"
    );
    // Forward (target 0, source 1): the wall's right half lies behind frame 1's surface,
    // hidden there, and leaves the term, so only agreeing pixels stay (the edge column's
    // bilinear blend aside).
    assert!(aware_f < 0.02 * plain_f, "{aware_f} against {plain_f}");
    // Backward (target 1, source 0): the surface at 5 lies in front of the wall at 10, which
    // frame 0 would have seen if it were there: that disagreement stays, as in the plain term.
    assert!(
        (aware_b - plain_b).abs() < 1e-6,
        "{aware_b} against {plain_b}"
    );
    // Photometric terms are untouched.
    assert_eq!(
        (
            plain_terms.photometric_forward,
            plain_terms.photometric_backward
        ),
        (
            aware_terms.photometric_forward,
            aware_terms.photometric_backward
        )
    );
}

/// A still 3-frame snippet (16x48) whose frames 0 and 1 are one image and frame 2 another,
/// with flat disparities at the 4 scales and identity poses: every warp is the identity.
fn still_snippet_with_an_odd_last_frame(d: &Device) -> (Vec<Tensor<4>>, Vec<Tensor<3>>, Batch) {
    let (b, n, h, w) = (1, 3, 16, 48);
    let disparities = maps_at_scales(d, (h, w), n * b, |hs, ws| vec![1.0; n * b * hs * ws]);
    let still = crate::geometry::pose_vector_to_transform(Tensor::zeros([1, 6], d));
    let poses = vec![still; n - 1];
    let a = tiny_batch(d, b, 1, h, w);
    let other = Batch::new(
        tiny_batch(d, b, 2, h, w).frames.narrow(1, 1, 1),
        a.intrinsics.clone(),
    );
    let batch = Batch::new(
        Tensor::cat(vec![a.frames.clone(), a.frames, other.frames], 1),
        a.intrinsics,
    );
    (disparities, poses, batch)
}

#[test]
fn min_reprojection_scores_each_pixel_by_the_source_that_matches_it() {
    let d = super::common::flex();
    let n = 3;
    let (disparities, poses, batch) = still_snippet_with_an_odd_last_frame(&d);
    let config = paper().with_clip_loss(false);
    let mut min = config.clone();
    min.extensions.min_reprojection = true;
    let (_, plain) = objective_of_outputs(&disparities, &poses, &batch, &config);
    let (_, kept) = objective_of_outputs(&disparities, &poses, &batch, &min);
    // Plain: the pairs (0<-1) and (1<-0) cost 0, (1<-2) and (2<-1) cost c: each direction c/2.
    // Minimum: targets 0 and 1 find a source that matches (0), target 2 none: c/3 in all.
    assert!(plain.photometric_forward > 0.05, "{plain:?}");
    assert!(
        (plain.photometric_forward - plain.photometric_backward).abs() < 1e-6,
        "{plain:?}"
    );
    assert!(
        (kept.photometric_forward - plain.photometric_forward * 2.0 / 3.0).abs() < 1e-5,
        "{kept:?} {plain:?}"
    );
    assert_eq!(kept.photometric_backward, 0.0);
    // Depth consistency is not a photometric term: unchanged.
    assert_eq!(
        (
            kept.depth_consistency_forward,
            kept.depth_consistency_backward
        ),
        (
            plain.depth_consistency_forward,
            plain.depth_consistency_backward
        )
    );
    // A source that does not see a pixel cannot win it: shift the depth so that the warps
    // leave the image (a large forward motion) and the pixels they lose stay out of the term.
    let far = crate::geometry::pose_vector_to_transform(Tensor::from_data(
        TensorData::new(vec![0.5f32, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]),
        &d,
    ));
    let (total, moved) = objective_of_outputs(&disparities, &vec![far; n - 1], &batch, &min);
    assert!(to_f64_vec(total)[0].is_finite());
    assert!(moved.photometric_forward < 1.0, "{moved:?}");
}

#[test]
fn all_pairs_photometric_adds_the_chained_pairs_to_both_directions() {
    let d = super::common::flex();
    let (disparities, poses, batch) = still_snippet_with_an_odd_last_frame(&d);
    let config = paper().with_clip_loss(false);
    let mut all = config.clone();
    all.extensions.all_pairs_photometric = true;
    let (_, plain) = objective_of_outputs(&disparities, &poses, &batch, &config);
    let (_, pooled) = objective_of_outputs(&disparities, &poses, &batch, &all);
    // Plain, each direction: pairs (0,1) cost 0 and (1,2) cost c, c/2. All pairs: (0,2)
    // costs c as well, 2c/3 = 4/3 of plain, in each direction.
    assert!(plain.photometric_forward > 0.05, "{plain:?}");
    for (p, q) in [
        (plain.photometric_forward, pooled.photometric_forward),
        (plain.photometric_backward, pooled.photometric_backward),
    ] {
        assert!((q - p * 4.0 / 3.0).abs() < 1e-5, "{pooled:?} {plain:?}");
    }
    assert_eq!(
        (
            pooled.depth_consistency_forward,
            pooled.depth_consistency_backward,
            pooled.smoothness
        ),
        (
            plain.depth_consistency_forward,
            plain.depth_consistency_backward,
            plain.smoothness
        )
    );
    // With the minimum over sources the pairs are there already: the flag changes nothing.
    let mut min = config.clone();
    min.extensions.min_reprojection = true;
    let mut both = min.clone();
    both.extensions.all_pairs_photometric = true;
    let (_, m) = objective_of_outputs(&disparities, &poses, &batch, &min);
    let (_, mb) = objective_of_outputs(&disparities, &poses, &batch, &both);
    assert_eq!(m.photometric_forward, mb.photometric_forward);
}

#[test]
fn full_resolution_scales_score_the_coarse_scales_at_the_loss_frames_size() {
    let d = super::common::flex();
    let (disparities, poses, batch) = still_snippet_with_an_odd_last_frame(&d);
    let config = paper().with_clip_loss(false);
    let mut full = config.clone();
    full.extensions.full_resolution_scales = true;
    let photo = |scales: usize, c: &ObjectiveConfig| {
        objective_of_outputs(&disparities[..scales], &poses, &batch, c).1
    };
    // Scales 0 (twice the frames) and 1 (the frames' size) are scored as they are...
    let (p0, p01) = (photo(1, &config), photo(2, &config));
    assert_eq!(photo(2, &full).photometric_forward, p01.photometric_forward);
    // ...and with the flag scales 2 and 3, constant like scale 1, cost what scale 1 costs:
    // scale 1's cost c1 times their weights 1/4 and 1/8.
    let c1 = (p01.photometric_forward - p0.photometric_forward) / 0.5;
    let (plain, with) = (photo(4, &config), photo(4, &full));
    let want = p01.photometric_forward + c1 * (0.25 + 0.125);
    assert!(c1 > 0.05, "{p01:?} {p0:?}");
    assert!(
        (with.photometric_forward - want).abs() < 1e-5,
        "{with:?}: want {want}"
    );
    assert!(
        (plain.photometric_forward - want).abs() > 1e-3,
        "down-sampled frames cost the same: the test shows nothing ({plain:?})"
    );
    assert_eq!(with.smoothness, plain.smoothness);
}

#[test]
fn full_resolution_scales_pass_gradients_to_the_coarsest_scale() {
    let d = super::common::flex().autodiff();
    let (b, n, h, w) = (1, 3, 16, 48);
    let coarsest: Tensor<4> = Tensor::from_data(
        TensorData::new(
            (0..n * b * (h / 4) * (w / 4))
                .map(|p| 0.5 + (p % (w / 4)) as f32 / w as f32)
                .collect::<Vec<f32>>(),
            [n * b, 1, h / 4, w / 4],
        ),
        &d,
    )
    .require_grad();
    let disparities = vec![
        Tensor::ones([n * b, 1, 2 * h, 2 * w], &d),
        Tensor::ones([n * b, 1, h, w], &d),
        Tensor::ones([n * b, 1, h / 2, w / 2], &d),
        coarsest.clone(),
    ];
    let pose = crate::geometry::pose_vector_to_transform(Tensor::from_data(
        TensorData::new(vec![0.02f32, 0.0, -0.1, 0.0, 0.01, 0.0], [1, 6]),
        &d,
    ));
    let mut config = paper().with_clip_loss(false);
    config.extensions.full_resolution_scales = true;
    let batch = tiny_batch(&d, b, n, h, w);
    let (total, _) = objective_of_outputs(&disparities, &vec![pose; n - 1], &batch, &config);
    let grads = total.backward();
    let g = to_f64_vec(
        coarsest
            .grad(&grads)
            .expect("a gradient reaches the coarsest scale"),
    );
    assert!(g.iter().all(|v| v.is_finite()));
    assert!(g.iter().any(|v| v.abs() > 1e-9), "all zero");
}

#[test]
fn auto_mask_drops_what_moves_with_the_camera_and_only_from_the_photometric_terms() {
    let d = super::common::flex();
    let (b, n, h, w) = (1, 3, 16, 48);
    let disparities = maps_at_scales(&d, (h, w), n * b, |hs, ws| {
        (0..n * b * hs * ws)
            .map(|p| 0.5 + (p % ws) as f32 / ws as f32)
            .collect()
    });
    let pose = crate::geometry::pose_vector_to_transform(Tensor::from_data(
        TensorData::new(vec![0.02f32, 0.0, -0.1, 0.0, 0.01, 0.0], [1, 6]),
        &d,
    ));
    let poses = vec![pose; n - 1];
    let config = paper().with_clip_loss(false);
    let mut masked = config.clone();
    masked.extensions.auto_mask = true;
    // Every frame the same image: a scene that moves with the camera. No warp beats the
    // unwarped source (cost 0), so auto-masking silences every pixel.
    let still = tiny_batch(&d, b, 1, h, w);
    let still = Batch::new(
        Tensor::cat(vec![still.frames; n], 1),
        still.intrinsics.clone(),
    );
    let (_, plain) = objective_of_outputs(&disparities, &poses, &still, &config);
    let (_, dropped) = objective_of_outputs(&disparities, &poses, &still, &masked);
    assert!(plain.photometric_forward > 0.01, "{plain:?}");
    assert!(plain.photometric_backward > 0.01, "{plain:?}");
    assert!(dropped.photometric_forward < 1e-6, "{dropped:?}");
    assert!(dropped.photometric_backward < 1e-6, "{dropped:?}");
    // Independent frames: the warp beats the unwarped source on part of the pixels, which keep
    // their cost; depth consistency is never masked.
    let moving = tiny_batch(&d, b, n, h, w);
    let (_, plain) = objective_of_outputs(&disparities, &poses, &moving, &config);
    let (_, kept) = objective_of_outputs(&disparities, &poses, &moving, &masked);
    assert!(kept.photometric_forward > 0.0 && kept.photometric_backward > 0.0);
    assert!(
        kept.photometric_forward < plain.photometric_forward,
        "{kept:?} {plain:?}"
    );
    assert!(
        kept.photometric_backward < plain.photometric_backward,
        "{kept:?} {plain:?}"
    );
    assert_eq!(
        (
            kept.depth_consistency_forward,
            kept.depth_consistency_backward
        ),
        (
            plain.depth_consistency_forward,
            plain.depth_consistency_backward
        )
    );
}

#[test]
fn scale_limit_acts_only_above_the_limit_and_only_on_the_raw_scale() {
    let d = super::common::flex();
    let (b, n, h, w) = (2, 3, 16, 48);
    let batch = tiny_batch(&d, b, n, h, w);
    // Snippet j's maps: a ramp around a level c_j, the same at every scale; frame-major rows.
    let levels = [0.5f64, 3.0];
    let maps = |factor: f64| -> Vec<Tensor<4>> {
        maps_at_scales(&d, (h, w), n * b, |hs, ws| {
            let mut v: Vec<f32> = Vec::new();
            for _frame in 0..n {
                for c in levels {
                    v.extend(
                        (0..hs * ws)
                            .map(|p| (factor * c * (0.5 + (p % ws) as f64 / ws as f64)) as f32),
                    );
                }
            }
            v
        })
    };
    let pose = crate::geometry::pose_vector_to_transform(Tensor::from_data(
        TensorData::new([0.0f32, 0.0, -0.05, 0.0, 0.01, 0.0].repeat(b), [b, 6]),
        &d,
    ));
    let poses = vec![pose; n - 1];
    let mut config = paper();
    config.extensions.scale_limit = Some(ScaleLimitConfig::new(1.0));
    assert_eq!(config.extensions.scale_limit.as_ref().unwrap().limit, 2.0);
    let (_, one) = objective_of_outputs(&maps(1.0), &poses, &batch, &config);
    let (_, twice) = objective_of_outputs(&maps(2.0), &poses, &batch, &config);
    let (_, off) = objective_of_outputs(&maps(1.0), &poses, &batch, &paper());
    // A ramp's mean is c·(0.5 + (ws−1)/(2 ws)); the term: max(0, ln(m / 2))² over snippets.
    // The finest scale's width: the super-resolved 2x.
    let ws = (2 * w) as f64;
    let expected = |f: f64| {
        levels
            .iter()
            .map(|&c| {
                (c * f * (0.5 + (ws - 1.0) / (2.0 * ws)) / 2.0)
                    .ln()
                    .max(0.0)
                    .powi(2)
            })
            .sum::<f64>()
            / b as f64
    };
    let close = |a: f64, e: f64| (a - e).abs() <= 1e-4 * e.abs().max(1e-3);
    // Snippet 0 (m ≈ 0.5, then 1) is under the limit and adds nothing.
    assert!(expected(1.0) > 0.0 && expected(2.0) > expected(1.0));
    assert!(close(one.scale_limit, expected(1.0)), "{one:?}");
    assert!(close(twice.scale_limit, expected(2.0)), "{twice:?}");
    assert_eq!(off.scale_limit, 0.0);
    assert!(
        close(one.total - off.total, one.scale_limit),
        "{one:?}\n{off:?}"
    );
    // Every other term sees only the normalised depth: scaling the raw maps changes nothing.
    for (a, e) in [
        (twice.photometric_forward, one.photometric_forward),
        (twice.photometric_backward, one.photometric_backward),
        (
            twice.depth_consistency_forward,
            one.depth_consistency_forward,
        ),
        (
            twice.depth_consistency_backward,
            one.depth_consistency_backward,
        ),
        (twice.smoothness, one.smoothness),
    ] {
        assert!(close(a, e), "{one:?}\n{twice:?}");
    }
}

#[test]
fn split_batch_keeps_whole_snippets_in_order() {
    let d = Device::flex();
    let batch = tiny_batch(&d, 5, 3, 16, 24);
    let parts = batch.split(2);
    assert_eq!(parts.iter().map(Batch::len).collect::<Vec<_>>(), [3, 2]);
    let joined = Tensor::cat(parts.iter().map(|p| p.frames.clone()).collect(), 0);
    assert_eq!(to_f64_vec(joined), to_f64_vec(batch.frames.clone()));
    let k = Tensor::cat(parts.iter().map(|p| p.intrinsics.clone()).collect(), 0);
    assert_eq!(to_f64_vec(k), to_f64_vec(batch.intrinsics.clone()));
    assert_eq!(batch.split(9).len(), 5);
    assert_eq!(batch.split(1)[0].len(), 5);
}

/// The paper's objective (clip loss at the batch's 95th percentile, masked means over the
/// batch's valid pixels) computed on 2 threads, each on a share of the batch, and on two
/// "processes" (parts of 2 and 1 snippets, the first on 2 threads, meeting through a
/// [`ProcessShare`]), equals the single-threaded one: the terms, and the gradients, checked
/// through one SGD step from each, which must give the same network (and move it far more
/// than they differ).
#[test]
fn gradients_on_two_threads_and_two_processes_equal_one_thread() {
    use burn::optim::SgdConfig;
    let ad = Device::flex().autodiff();
    // A scale limit below the initial raw scale, so that its term is in the objective.
    let mut config = paper();
    config.extensions.scale_limit = Some(ScaleLimitConfig::new(1.0).with_limit(0.5));
    assert!(config.clip_loss);
    let model = MonobaModel::new(&tiny_model(), &ad);
    // 3 snippets: shares of 2 and 1, so the weighting matters.
    let batch = tiny_batch(&ad, 3, 3, 32, 96);
    let (g1, bd1) = objective_gradients(&model, &batch, 1, &config);
    let (g2, bd2) = objective_gradients(&model, &batch, 2, &config);
    let (gp, bdp) = on_two_processes(&model, &batch, &config);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * a.abs().max(1e-3);
    for bd2 in [&bd2, &bdp] {
        for (a, b) in [
            (bd1.total, bd2.total),
            (bd1.photometric_forward, bd2.photometric_forward),
            (bd1.photometric_backward, bd2.photometric_backward),
            (bd1.depth_consistency_forward, bd2.depth_consistency_forward),
            (
                bd1.depth_consistency_backward,
                bd2.depth_consistency_backward,
            ),
            (bd1.smoothness, bd2.smoothness),
            (bd1.scale_limit, bd2.scale_limit),
        ] {
            assert!(close(a, b), "{bd1:?}\n{bd2:?}");
        }
    }
    assert!(
        bd1.scale_limit > 0.0,
        "the scale limit is not in the objective: {bd1:?}"
    );
    let step = |grads| {
        let mut sgd = SgdConfig::new().init();
        sgd.step(1.0, model.clone(), grads)
    };
    let (m1, m2, mp) = (step(g1), step(g2), step(gp));
    let probe = batch.frames.clone().narrow(1, 0, 1).squeeze_dim::<4>(1);
    let out = |m: &MonobaModel| to_f64_vec(m.depth.forward(probe.clone()).disparities[0].clone());
    let (before, o1, o2, op) = (out(&model), out(&m1), out(&m2), out(&mp));
    let max_diff = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    let moved = max_diff(&before, &o1);
    let differ = max_diff(&o1, &o2);
    let differ_p = max_diff(&o1, &op);
    println!(
        "SGD step moved the disparity by {moved:.3e}; 1 thread differs from 2 threads by \
         {differ:.3e}, from 2 processes by {differ_p:.3e}"
    );
    assert!(moved > 1e-3, "the step did not move the network: {moved}");
    assert!(differ < 1e-3 * moved, "{differ} against {moved}");
    assert!(differ_p < 1e-3 * moved, "{differ_p} against {moved}");
}

/// Two "processes" (threads here) meeting at a barrier, as a process group's all-gather does.
struct TwoProcesses {
    barrier: std::sync::Barrier,
    slots: std::sync::Mutex<Vec<Vec<f64>>>,
}

struct ProcessOf<'a>(&'a TwoProcesses, usize);

impl ProcessShare for ProcessOf<'_> {
    fn gather(&self, values: Vec<f64>) -> Vec<f64> {
        self.0.slots.lock().unwrap()[self.1] = values;
        self.0.barrier.wait();
        let all = self.0.slots.lock().unwrap().concat();
        self.0.barrier.wait();
        all
    }
}

/// The batch's gradients as two processes compute them: parts of 2 snippets (on 2 threads)
/// and 1, their gradients and terms summed as the all-reduce sums them.
fn on_two_processes(
    model: &MonobaModel,
    batch: &Batch,
    config: &ObjectiveConfig,
) -> (burn::optim::GradientsParams, LossBreakdown) {
    let group = TwoProcesses {
        barrier: std::sync::Barrier::new(2),
        slots: std::sync::Mutex::new(vec![Vec::new(); 2]),
    };
    let parts = batch.split(2);
    let device = batch.frames.device();
    let results: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = parts
            .iter()
            .enumerate()
            .map(|(rank, part)| {
                let replica = model.clone().fork(&device);
                let group = &group;
                s.spawn(move || {
                    let threads = 2 - rank;
                    let share = ProcessOf(group, rank);
                    let (g, bd) = objective_gradients_of_part(
                        &replica,
                        part,
                        threads,
                        config,
                        &share,
                        batch.len(),
                    );
                    (g, bd, replica)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut accumulator = burn::optim::GradientsAccumulator::new();
    let mut total = LossBreakdown::default();
    for (g, bd, replica) in results {
        accumulator.accumulate(&replica, g);
        total += &bd;
    }
    (accumulator.grads(), total)
}
