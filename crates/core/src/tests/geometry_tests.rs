//! Geometry: round trips, a one-pixel shift, identity warp, chaining, batching.

use burn::tensor::Tensor;

use super::common::{flex, intrinsics, intrinsics_host, t64, Rng};
use crate::geometry::*;

fn max_abs_diff(a: Vec<f64>, b: Vec<f64>) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(&b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

#[test]
fn project_backproject_round_trip_is_the_pixel_grid() {
    let d = flex();
    let (b, h, w) = (2, 5, 7);
    let mut rng = Rng(1);
    let depth = t64(rng.vec(b * h * w, 0.5, 20.0), [b, 1, h, w], &d);
    let k = intrinsics(b, h, w, &d);
    let points = backproject(depth, invert_intrinsics(k.clone()), None);
    let (pixels, _) = project(points, k);
    let grid = pixel_grid(h, w, &d, burn::tensor::DType::F64).narrow(1, 0, 2);
    let grid = grid.repeat_dim(0, b);
    let err = max_abs_diff(to_f64_vec(pixels), to_f64_vec(grid));
    assert!(err < 1e-9, "round trip error {err}");
}

#[test]
fn known_translation_at_known_depth_moves_the_image_by_one_pixel() {
    let d = flex();
    let (b, h, w) = (1, 6, 10);
    let k = intrinsics(b, h, w, &d);
    let fx = intrinsics_host(h, w)[0];
    let z = 4.0;
    // source_from_target translates by +Z/fx in x: u_source = u_target + 1 exactly.
    let t = z / fx;
    let pose = t64(vec![t, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6], &d);
    let source_from_target = pose_vector_to_transform(pose);
    let mut rng = Rng(2);
    let src = rng.vec(3 * h * w, 0.0, 1.0);
    let source = t64(src.clone(), [1, 3, h, w], &d);
    let depth = t64(vec![z; h * w], [1, 1, h, w], &d);
    let warp = inverse_warp(
        source,
        depth,
        source_from_target,
        k.clone(),
        invert_intrinsics(k),
        None,
    );
    let out = to_f64_vec(warp.warped);
    let valid = to_f64_vec(warp.valid);
    let mut err: f64 = 0.0;
    for c in 0..3 {
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                if u + 1 < w {
                    assert_eq!(valid[i], 1.0, "pixel ({u},{v}) should be valid");
                    err = err.max((out[c * h * w + i] - src[c * h * w + i + 1]).abs());
                } else {
                    assert_eq!(valid[i], 0.0, "last column projects outside");
                }
            }
        }
    }
    assert!(err < 1e-9, "one-pixel shift error {err}");
}

#[test]
fn identity_pose_warps_an_image_onto_itself() {
    let d = flex();
    let (h, w) = (5, 9);
    for b in [1, 2, 5] {
        let mut rng = Rng(3 + b as u64);
        let img = rng.vec(b * 3 * h * w, 0.0, 1.0);
        let depth = t64(rng.vec(b * h * w, 1.0, 30.0), [b, 1, h, w], &d);
        let k = intrinsics(b, h, w, &d);
        let pose = t64(vec![0.0; b * 6], [b, 6], &d);
        let warp = inverse_warp(
            t64(img.clone(), [b, 3, h, w], &d),
            depth,
            pose_vector_to_transform(pose),
            k.clone(),
            invert_intrinsics(k),
            None,
        );
        let err = max_abs_diff(to_f64_vec(warp.warped), img);
        let valid: f64 = to_f64_vec(warp.valid).iter().sum();
        assert!(err < 1e-9, "identity warp error {err} at batch {b}");
        assert_eq!(valid, (b * h * w) as f64, "all pixels valid at batch {b}");
    }
}

#[test]
fn one_pixel_grid_shift_pins_align_corners_false() {
    // Sampling at pixel centres u + 1 through pixels_to_grid returns the image shifted left by
    // exactly one pixel; at u itself the image is returned unchanged.
    let d = flex();
    let (h, w) = (4, 6);
    let mut rng = Rng(9);
    let img = rng.vec(h * w, 0.0, 1.0);
    let mut px = vec![0.0; 2 * h * w];
    for v in 0..h {
        for u in 0..w {
            px[v * w + u] = u as f64 + 1.0;
            px[h * w + v * w + u] = v as f64;
        }
    }
    let grid = pixels_to_grid(t64(px, [1, 2, h * w], &d), h, w, h, w);
    let out = to_f64_vec(sample_bilinear(t64(img.clone(), [1, 1, h, w], &d), grid));
    for v in 0..h {
        for u in 0..w - 1 {
            let (a, b) = (out[v * w + u], img[v * w + u + 1]);
            assert!((a - b).abs() < 1e-12, "({u},{v}): {a} vs {b}");
        }
        // The last column samples u = w, half outside: zeros padding blends to half.
        let last = out[v * w + w - 1];
        assert!(
            (last - 0.0).abs() < 1e-12,
            "beyond the border is zero padding: {last}"
        );
    }
}

#[test]
fn rodrigues_rotates_a_quarter_turn_about_z() {
    let d = flex();
    let r = axis_angle_to_rotation(t64(vec![0.0, 0.0, std::f64::consts::FRAC_PI_2], [1, 3], &d));
    let expected = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    let err = max_abs_diff(to_f64_vec(r.clone()), expected.to_vec());
    assert!(err < 1e-9, "R(z, 90°) error {err}");
    // Zero rotation is the identity, and random rotations are orthonormal.
    let mut rng = Rng(4);
    let rs = axis_angle_to_rotation(t64(rng.vec(15, -1.0, 1.0), [5, 3], &d));
    let rtr = rs.clone().swap_dims(1, 2).matmul(rs);
    let eye: Vec<f64> = (0..5)
        .flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
        .collect();
    let err = max_abs_diff(to_f64_vec(rtr), eye);
    assert!(err < 1e-12, "RᵀR − I = {err}");
}

fn host_matmul4(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut c = vec![0.0; 16];
    for i in 0..4 {
        for j in 0..4 {
            c[i * 4 + j] = (0..4).map(|k| a[i * 4 + k] * b[k * 4 + j]).sum();
        }
    }
    c
}

#[test]
fn chained_poses_equal_the_matrix_product_and_invert() {
    let d = flex();
    let mut rng = Rng(5);
    let b = 2;
    let poses: Vec<Tensor<3>> = (0..3)
        .map(|_| pose_vector_to_transform(t64(rng.vec(b * 6, -0.3, 0.3), [b, 6], &d)))
        .collect();
    let host: Vec<Vec<f64>> = poses.iter().map(|p| to_f64_vec(p.clone())).collect();
    let chained = to_f64_vec(chain_transforms(&poses, 0, 3));
    for item in 0..b {
        let m = |k: usize| host[k][item * 16..(item + 1) * 16].to_vec();
        let expected = host_matmul4(&m(2), &host_matmul4(&m(1), &m(0)));
        let err = max_abs_diff(chained[item * 16..(item + 1) * 16].to_vec(), expected);
        assert!(err < 1e-12, "chain 0→3 error {err}");
    }
    // T(0 ← 2) · T(2 ← 0) = I, and T(1 ← 1) = I.
    let round = compose(
        chain_transforms(&poses, 2, 0),
        chain_transforms(&poses, 0, 2),
    );
    let eye: Vec<f64> = (0..b)
        .flat_map(|_| {
            [
                1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ]
        })
        .collect();
    assert!(max_abs_diff(to_f64_vec(round), eye.clone()) < 1e-12);
    assert!(max_abs_diff(to_f64_vec(chain_transforms(&poses, 1, 1)), eye) < 1e-15);
}

#[test]
fn batches_of_1_2_5_and_broadcast_intrinsics_agree_with_per_item_results() {
    let d = flex();
    let (h, w) = (4, 5);
    for b in [1, 2, 5] {
        let mut rng = Rng(10 + b as u64);
        let depth_v = rng.vec(b * h * w, 1.0, 10.0);
        let pose_v = rng.vec(b * 6, -0.1, 0.1);
        let k1 = intrinsics(1, h, w, &d);
        let kb = intrinsics(b, h, w, &d);
        // Broadcast [1,3,3] inverse intrinsics vs. per-item [B,3,3].
        let p1 = backproject(
            t64(depth_v.clone(), [b, 1, h, w], &d),
            invert_intrinsics(k1),
            Some(pixel_grid(h, w, &d, burn::tensor::DType::F64)),
        );
        let pb = backproject(
            t64(depth_v.clone(), [b, 1, h, w], &d),
            invert_intrinsics(kb.clone()),
            None,
        );
        assert_eq!(p1.dims(), [b, 3, h * w]);
        let all = to_f64_vec(pb.clone());
        assert!(max_abs_diff(to_f64_vec(p1), all.clone()) < 1e-12);
        // Each item alone equals its row of the batch.
        let moved = transform_points(
            pose_vector_to_transform(t64(pose_v.clone(), [b, 6], &d)),
            pb,
        );
        let (px, _) = project(moved, kb);
        let px = to_f64_vec(px);
        for i in 0..b {
            let pi = backproject(
                t64(
                    depth_v[i * h * w..(i + 1) * h * w].to_vec(),
                    [1, 1, h, w],
                    &d,
                ),
                invert_intrinsics(intrinsics(1, h, w, &d)),
                None,
            );
            let mi = transform_points(
                pose_vector_to_transform(t64(pose_v[i * 6..(i + 1) * 6].to_vec(), [1, 6], &d)),
                pi,
            );
            let (pxi, _) = project(mi, intrinsics(1, h, w, &d));
            let n = 2 * h * w;
            let err = max_abs_diff(to_f64_vec(pxi), px[i * n..(i + 1) * n].to_vec());
            assert!(err < 1e-12, "item {i} of batch {b}: {err}");
        }
    }
}

#[test]
fn scaled_intrinsics_follow_the_pixel_centre_convention() {
    let d = flex();
    let k = t64(
        vec![100.0, 0.0, 40.0, 0.0, 90.0, 20.0, 0.0, 0.0, 1.0],
        [1, 3, 3],
        &d,
    );
    let k2 = to_f64_vec(scale_intrinsics(k.clone(), 2.0, 0.5));
    // cx' = 2 (40 + .5) − .5 = 80.5; cy' = .5 (20 + .5) − .5 = 9.75.
    let expected = [200.0, 0.0, 80.5, 0.0, 45.0, 9.75, 0.0, 0.0, 1.0];
    assert!(max_abs_diff(k2, expected.to_vec()) < 1e-12);
    let prod = to_f64_vec(k.clone().matmul(invert_intrinsics(k)));
    assert!(max_abs_diff(prod, vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]) < 1e-12);
}

#[test]
fn points_behind_the_camera_are_invalid() {
    let d = flex();
    let (h, w) = (3, 4);
    let k = intrinsics(1, h, w, &d);
    let depth = t64(vec![1.0; h * w], [1, 1, h, w], &d);
    // Move the camera 2 units forward: every point ends at z = −1.
    let pose = t64(vec![0.0, 0.0, -2.0, 0.0, 0.0, 0.0], [1, 6], &d);
    let warp = inverse_warp(
        t64(vec![1.0; 3 * h * w], [1, 3, h, w], &d),
        depth,
        pose_vector_to_transform(pose),
        k.clone(),
        invert_intrinsics(k),
        None,
    );
    let valid: f64 = to_f64_vec(warp.valid).iter().sum();
    assert_eq!(valid, 0.0);
}
