//! Losses: clip loss zero gradient, percentile, SSIM values, a synthetic pair.

use burn::tensor::{Device, Tensor};

use super::common::{flex, intrinsics_host, t64, Rng};
use crate::geometry::*;
use crate::losses::*;

#[test]
fn percentile_matches_numpy_linear_interpolation() {
    // numpy.percentile([1, 2, 3, 4, 5], 95) = 4.8; ([3, 1, 2], 50) = 2.
    assert!((percentile(&mut [5.0, 1.0, 4.0, 2.0, 3.0], 95.0) - 4.8).abs() < 1e-12);
    assert_eq!(percentile(&mut [3.0, 1.0, 2.0], 50.0), 2.0);
    assert_eq!(percentile(&mut [7.0], 95.0), 7.0);
}

#[test]
fn clip_loss_gives_exactly_zero_gradient_to_the_clipped_costs() {
    // 20 costs 1..=20 (all valid except the 3rd): the 95th percentile of the 19 valid ones is
    // 19.1 (numpy: 1,2,4..20 → 0.95·18 = 17.1 → 19 + 0.1·(20 − 19)). Only 20 is clipped.
    let ad = Device::flex().autodiff();
    let v: Vec<f64> = (1..=20).map(|i| i as f64).collect();
    let cost = t64(v.clone(), [1, 1, 4, 5], &ad).require_grad();
    let mut m = vec![1.0; 20];
    m[2] = 0.0;
    let valid = t64(m, [1, 1, 4, 5], &ad);
    let (loss, tau) = clipped_masked_mean(cost.clone(), valid, Some(95.0));
    let tau = tau.expect("clipped");
    assert!((tau - 19.1).abs() < 1e-12, "tau {tau}");
    let value = to_f64_vec(loss.clone())[0];
    let expected = (v.iter().sum::<f64>() - 3.0 - 20.0 + 19.1) / 19.0;
    assert!(
        (value - expected).abs() < 1e-12,
        "value {value} vs {expected}"
    );
    let g = to_f64_vec(cost.grad(&loss.backward()).expect("grad"));
    assert_eq!(g[19], 0.0, "clipped cost must get exactly zero gradient");
    assert_eq!(g[2], 0.0, "invalid cost must get zero gradient");
    for (i, gi) in g.iter().enumerate() {
        if i != 19 && i != 2 {
            assert!((gi - 1.0 / 19.0).abs() < 1e-15, "kept cost {i}: {gi}");
        }
    }
}

#[test]
fn ssim_of_an_image_with_itself_is_zero_and_bounded_otherwise() {
    let d = flex();
    let x = t64(Rng(1).vec(2 * 3 * 6 * 8, 0.0, 1.0), [2, 3, 6, 8], &d);
    let same = to_f64_vec(ssim_dissimilarity(x.clone(), x.clone()));
    assert!(same.iter().all(|v| v.abs() < 1e-9));
    let y = t64(Rng(2).vec(2 * 3 * 6 * 8, 0.0, 1.0), [2, 3, 6, 8], &d);
    let diff = to_f64_vec(ssim_dissimilarity(x, y));
    assert!(diff.iter().all(|v| (0.0..=1.0).contains(v)));
    assert!(diff.iter().sum::<f64>() / diff.len() as f64 > 0.2);
}

/// A procedural RGB texture on the plane, smooth at the pixel scale (wavelengths ≥ ~6 px).
fn texture(x: f64, y: f64) -> [f64; 3] {
    let a = (1.7 * x + 0.4 * y).sin();
    let b = (0.9 * y - 1.3 * x).cos();
    let c = (2.3 * x * 0.5 + 1.1 * y).sin() * (0.7 * y).cos();
    [
        0.5 + 0.25 * a + 0.2 * c,
        0.5 + 0.3 * b,
        0.5 + 0.2 * a * b + 0.2 * c,
    ]
}

/// Renders the textured fronto-parallel plane `z = plane_z` (target frame) seen by a camera
/// with `camera_from_target = [I | t]`: pixel (u,v) ↦ ray K⁻¹(u,v,1) at depth plane_z + t_z,
/// moved back to the target frame, texture looked up at its (x, y).
fn render(h: usize, w: usize, plane_z: f64, t: [f64; 3]) -> (Vec<f64>, f64) {
    let k = intrinsics_host(h, w);
    let (fx, cx, fy, cy) = (k[0], k[2], k[4], k[5]);
    let z = plane_z + t[2];
    let mut img = vec![0.0; 3 * h * w];
    for v in 0..h {
        for u in 0..w {
            let xc = (u as f64 - cx) / fx * z;
            let yc = (v as f64 - cy) / fy * z;
            let rgb = texture(xc - t[0], yc - t[1]);
            for c in 0..3 {
                img[c * h * w + v * w + u] = rgb[c];
            }
        }
    }
    (img, z)
}

struct PairLosses {
    photometric: f64,
    depth_consistency: f64,
}

/// A rendered pair: target and source images `[1,3,h,w]` (host values).
struct Pair {
    h: usize,
    w: usize,
    target: Vec<f64>,
    source: Vec<f64>,
}

/// Photometric and depth-consistency losses of `pair` under a hypothesis: constant target depth
/// `depth_t`, constant source depth `depth_s`, `source_from_target` pose vector `pose`.
fn pair_losses(d: &Device, pair: &Pair, depth_t: f64, depth_s: f64, pose: [f64; 6]) -> PairLosses {
    let (h, w) = (pair.h, pair.w);
    let (tgt, src) = (&pair.target, &pair.source);
    let k = t64(intrinsics_host(h, w).to_vec(), [1, 3, 3], d);
    let inv_k = invert_intrinsics(k.clone());
    let target = t64(tgt.to_vec(), [1, 3, h, w], d);
    let source = t64(src.to_vec(), [1, 3, h, w], d);
    let dt = t64(vec![depth_t; h * w], [1, 1, h, w], d);
    let ds = t64(vec![depth_s; h * w], [1, 1, h, w], d);
    let source_from_target = pose_vector_to_transform(t64(pose.to_vec(), [1, 6], d));
    let warp = inverse_warp(source, dt, source_from_target, k, inv_k, None);
    let photo = photometric_cost(warp.warped, target, 0.85);
    let (photometric, _) = clipped_masked_mean(photo, warp.valid.clone(), None);
    let sampled = sample_bilinear(ds, warp.grid);
    let z: Tensor<4> = warp.source_z.reshape([1, 1, h, w]);
    let dc = depth_consistency_cost(z, sampled);
    let (depth_consistency, _) = clipped_masked_mean(dc, warp.valid, None);
    PairLosses {
        photometric: to_f64_vec(photometric)[0],
        depth_consistency: to_f64_vec(depth_consistency)[0],
    }
}

#[test]
fn true_depth_and_pose_of_a_synthetic_pair_give_near_zero_losses() {
    let d = flex();
    let (h, w) = (32, 96);
    let plane_z = 10.0;
    // source_from_target: the source camera sits at −t in the target frame.
    let t = [0.4, 0.05, 0.5];
    let (tgt, _) = render(h, w, plane_z, [0.0; 3]);
    let (src, depth_s) = render(h, w, plane_z, t);
    let pose = [t[0], t[1], t[2], 0.0, 0.0, 0.0];
    let pair = Pair {
        h,
        w,
        target: tgt,
        source: src,
    };
    let truth = pair_losses(&d, &pair, plane_z, depth_s, pose);
    let bad = [t[0] + 0.3, t[1], t[2] + 0.4, 0.0, 0.01, 0.0];
    let bad_pose = pair_losses(&d, &pair, plane_z, depth_s, bad);
    let bad_depth = pair_losses(&d, &pair, plane_z * 1.25, depth_s, pose);
    let msg = format!(
        "photometric: truth {:.5}, perturbed pose {:.5}, perturbed depth {:.5}; \
         depth consistency: truth {:.2e}, perturbed pose {:.5}, perturbed depth {:.5}",
        truth.photometric,
        bad_pose.photometric,
        bad_depth.photometric,
        truth.depth_consistency,
        bad_pose.depth_consistency,
        bad_depth.depth_consistency
    );
    println!("{msg}");
    assert!(truth.photometric < 0.01, "{msg}");
    assert!(truth.depth_consistency < 1e-9, "{msg}");
    assert!(bad_pose.photometric > 5.0 * truth.photometric, "{msg}");
    assert!(bad_depth.photometric > 5.0 * truth.photometric, "{msg}");
    assert!(bad_pose.depth_consistency > 1e-3, "{msg}");
    assert!(bad_depth.depth_consistency > 1e-3, "{msg}");
}

#[test]
fn box3_equals_avg_pool2d() {
    let d = flex();
    let x = t64(Rng(3).vec(2 * 3 * 7 * 9, 0.0, 1.0), [2, 3, 7, 9], &d);
    let a = to_f64_vec(box3(x.clone()));
    let b = to_f64_vec(avg_pool3(x));
    assert_eq!(a.len(), 2 * 3 * 5 * 7);
    let err = a
        .iter()
        .zip(&b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    assert!(err < 1e-12, "box3 vs avg_pool2d: {err}");
}

#[test]
fn photometric_cost_is_exactly_symmetric() {
    // The auto-mask's unwarped cost of a pair serves its forward and backward warp.
    let d = flex();
    let shape = [2, 3, 8, 12];
    let a = t64(Rng(3).vec(2 * 3 * 8 * 12, 0.0, 1.0), shape, &d);
    let b = t64(Rng(4).vec(2 * 3 * 8 * 12, 0.0, 1.0), shape, &d);
    let ab = to_f64_vec(photometric_cost(a.clone(), b.clone(), 0.85));
    let ba = to_f64_vec(photometric_cost(b, a, 0.85));
    assert!(ab.iter().any(|v| *v > 0.05));
    assert_eq!(ab, ba);
}
