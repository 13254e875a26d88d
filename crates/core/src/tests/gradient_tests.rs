//! Central finite differences in f64 against burn's autodiff (Flex backend).
//!
//! Each check reports `max |analytic − fd| / max |fd|` over the checked entries; the inputs
//! are random and away from the kinks (integer sample positions, |0|, the SSIM clamp).

use burn::tensor::{Device, Tensor};

use super::common::{grad_check, intrinsics, t64, Rng};
use crate::geometry::*;
use crate::losses::*;

/// FD step; f64 central differences have O(h²) truncation and O(ε/h) rounding error.
const H: f64 = 1e-6;
/// Tolerance on the relative gradient error.
const TOL: f64 = 1e-6;

const B: usize = 2;
const HH: usize = 5;
const WW: usize = 7;

fn weights(device: &Device, seed: u64, shape: [usize; 4]) -> Tensor<4> {
    let n = shape.iter().product();
    t64(Rng(seed).vec(n, -1.0, 1.0), shape, device)
}

/// `Σ W ⊙ warp(source, depth, pose)`: a random projection of the warp's Jacobian.
fn warp_objective(device: &Device, depth: Tensor<4>, pose: Tensor<2>) -> Tensor<1> {
    let source = t64(
        Rng(21).vec(B * 3 * HH * WW, 0.0, 1.0),
        [B, 3, HH, WW],
        device,
    );
    let k = intrinsics(B, HH, WW, device);
    let warp = inverse_warp(
        source,
        depth,
        pose_vector_to_transform(pose),
        k.clone(),
        invert_intrinsics(k),
        None,
    );
    (warp.warped * weights(device, 22, [B, 3, HH, WW])).sum()
}

fn depth0() -> Vec<f64> {
    Rng(23).vec(B * HH * WW, 2.0, 6.0)
}

fn pose0() -> Vec<f64> {
    vec![
        0.13, -0.05, 0.08, 0.02, -0.03, 0.015, -0.1, 0.04, -0.06, -0.01, 0.02, 0.03,
    ]
}

#[test]
fn warp_gradient_wrt_depth_matches_finite_differences() {
    let pose = pose0();
    let r = grad_check(&depth0(), [B, 1, HH, WW], H, None, |d, depth| {
        warp_objective(d, depth, t64(pose.clone(), [B, 6], d))
    });
    println!("warp d/d depth: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < TOL, "{r:?}");
}

#[test]
fn warp_gradient_wrt_pose_matches_finite_differences() {
    let depth = depth0();
    let r = grad_check(&pose0(), [B, 6], H, None, |d, pose| {
        warp_objective(d, t64(depth.clone(), [B, 1, HH, WW], d), pose)
    });
    println!("warp d/d pose: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < TOL, "{r:?}");
}

#[test]
fn rotation_gradient_at_zero_rotation_is_finite_and_matches() {
    let r = grad_check(&[0.0, 0.0, 0.0], [1, 3], H, None, |d, aa| {
        let m = axis_angle_to_rotation(aa);
        (m * t64(Rng(30).vec(9, -1.0, 1.0), [1, 3, 3], d)).sum()
    });
    println!("rotation at 0: {r:?}");
    assert!(r.max_rel_err < TOL, "{r:?}");
}

#[test]
fn photometric_gradient_including_ssim_matches_finite_differences() {
    let target = Rng(31).vec(B * 3 * HH * WW, 0.0, 1.0);
    let x0 = Rng(32).vec(B * 3 * HH * WW, 0.0, 1.0);
    let r = grad_check(&x0, [B, 3, HH, WW], H, None, |d, x| {
        let t = t64(target.clone(), [B, 3, HH, WW], d);
        (photometric_cost(x, t, 0.85) * weights(d, 33, [B, 1, HH, WW])).sum()
    });
    println!("photometric: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < TOL, "{r:?}");
    let r = grad_check(&x0, [B, 3, HH, WW], H, None, |d, x| {
        let t = t64(target.clone(), [B, 3, HH, WW], d);
        (ssim_dissimilarity(x, t) * weights(d, 34, [B, 3, HH, WW])).sum()
    });
    println!("ssim alone: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < TOL, "{r:?}");
}

#[test]
fn depth_consistency_gradient_matches_finite_differences() {
    // Through the full path: D_t back-projected, moved, projected, D_other sampled there.
    let other = Rng(40).vec(B * HH * WW, 2.0, 6.0);
    let pose = pose0();
    let r = grad_check(&depth0(), [B, 1, HH, WW], H, None, |d, depth| {
        let k = intrinsics(B, HH, WW, d);
        let pts = backproject(depth, invert_intrinsics(k.clone()), None);
        let pts = transform_points(pose_vector_to_transform(t64(pose.clone(), [B, 6], d)), pts);
        let (px, z) = project(pts, k);
        let grid = pixels_to_grid(px.clone(), HH, WW, HH, WW);
        let sampled = sample_bilinear(t64(other.clone(), [B, 1, HH, WW], d), grid);
        let valid = valid_mask(px, z.clone(), HH, WW, HH, WW);
        let cost = depth_consistency_cost(z.reshape([B, 1, HH, WW]), sampled);
        clipped_masked_mean(cost, valid, None).0
    });
    println!("depth consistency: {r:?}");
    assert!(r.scale > 1e-4 && r.max_rel_err < TOL, "{r:?}");
}

#[test]
fn smoothness_gradient_matches_finite_differences() {
    let image = Rng(50).vec(B * 3 * HH * WW, 0.0, 1.0);
    let r = grad_check(
        &Rng(51).vec(B * HH * WW, 0.1, 2.0),
        [B, 1, HH, WW],
        H,
        None,
        |d, disp| smoothness_loss(disp, t64(image.clone(), [B, 3, HH, WW], d)),
    );
    println!("smoothness: {r:?}");
    assert!(r.scale > 1e-4 && r.max_rel_err < TOL, "{r:?}");
}

#[test]
fn clip_loss_gradient_matches_finite_differences_with_the_threshold_held() {
    // The percentile is computed detached, so the analytic gradient treats it as a constant;
    // FD agrees everywhere except at the two order statistics that define it (excluded).
    let n = 40;
    let x0 = Rng(60).vec(n, 0.0, 1.0);
    let mut sorted: Vec<(usize, f64)> = x0.iter().copied().enumerate().collect();
    sorted.sort_by(|a, b| a.1.total_cmp(&b.1));
    let pos = 0.95 * (n - 1) as f64;
    let defining = [
        sorted[pos.floor() as usize].0,
        sorted[pos.ceil() as usize].0,
    ];
    let idx: Vec<usize> = (0..n).filter(|i| !defining.contains(i)).collect();
    let r = grad_check(&x0, [1, 1, 4, 10], H, Some(&idx), |d, c| {
        let valid = t64(vec![1.0; n], [1, 1, 4, 10], d);
        clipped_masked_mean(c.square(), valid, Some(95.0)).0
    });
    println!("clip loss: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < TOL, "{r:?}");
}

#[test]
fn sample_bilinear_matches_burn_grid_sample_in_value_and_both_gradients() {
    // monoba's sampler (native forward, analytic coordinate gradient) against burn's own
    // grid_sample under autodiff and against central finite differences; coordinates spill
    // over every border to exercise the zeros padding.
    let n = 30;
    let mut rng = Rng(80);
    let mut px = rng.vec(n, -1.5, WW as f64 + 0.5);
    px.extend(rng.vec(n, -1.5, HH as f64 + 0.5));
    let px2: Vec<f64> = px.iter().chain(px.iter()).copied().collect();
    let shape = [B, 2, n];
    let img = Rng(81).vec(B * 3 * HH * WW, 0.0, 1.0);
    let w = Rng(82).vec(B * 3 * n, -1.0, 1.0);
    let grid_of = |p: Tensor<3>| pixels_to_grid(p, HH, WW, 1, n);
    let r = grad_check(&px2, shape, H, None, |d, p| {
        let image = t64(img.clone(), [B, 3, HH, WW], d);
        (sample_bilinear(image, grid_of(p)).reshape([B, 3, n]) * t64(w.clone(), [B, 3, n], d)).sum()
    });
    println!("sample_bilinear d/d pixels: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < TOL, "{r:?}");
    let r = grad_check(&img, [B, 3, HH, WW], H, None, |d, image| {
        let g = grid_of(t64(px2.clone(), shape, d));
        (sample_bilinear(image, g).reshape([B, 3, n]) * t64(w.clone(), [B, 3, n], d)).sum()
    });
    println!("sample_bilinear d/d image: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < TOL, "{r:?}");

    // Both inputs tracked at once: value and both gradients equal burn's grid_sample's.
    let ad = Device::flex().autodiff();
    let run = |sampler: fn(Tensor<4>, Tensor<4>) -> Tensor<4>| {
        let image = t64(img.clone(), [B, 3, HH, WW], &ad).require_grad();
        let p = t64(px2.clone(), shape, &ad).require_grad();
        let out = sampler(image.clone(), grid_of(p.clone())).reshape([B, 3, n]);
        let value = to_f64_vec(out.clone().detach());
        let grads = (out * t64(w.clone(), [B, 3, n], &ad)).sum().backward();
        (
            value,
            to_f64_vec(image.grad(&grads).expect("image gradient")),
            to_f64_vec(p.grad(&grads).expect("pixel gradient")),
        )
    };
    let ours = run(sample_bilinear);
    let burns = run(sample_bilinear_reference);
    let max_diff = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
    };
    assert!(max_diff(&ours.0, &burns.0) < 1e-12, "values differ");
    assert!(
        max_diff(&ours.1, &burns.1) < 1e-12,
        "image gradients differ"
    );
    assert!(
        max_diff(&ours.2, &burns.2) < 1e-9,
        "pixel gradients differ: {}",
        max_diff(&ours.2, &burns.2)
    );
    // Without autodiff: the same values.
    let d = Device::flex();
    let g = grid_of(t64(px2.clone(), shape, &d));
    let plain = to_f64_vec(sample_bilinear(t64(img.clone(), [B, 3, HH, WW], &d), g));
    assert!(max_diff(&plain, &ours.0) < 1e-12);
}
