//! Warping frame t+1 into frame t with the true depth and the true relative
//! pose reproduces frame t on static pixels far better than not warping:
//! the truth is consistent with the images, and textures are anchored on
//! the surfaces.

mod common;

use monoba_kitti::calib::Calibration;
use monoba_synth::{generate, npy, SYNTH_DATE};
use nalgebra::Vector4;

/// Bilinear sample of an RGB8 image at 0-based array coordinates (x, y).
fn bilinear(img: &[u8], w: usize, x: f64, y: f64) -> [f64; 3] {
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize, k: usize| f64::from(img[(yy * w + xx) * 3 + k]);
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let x1 = (x0 + 1).min(w - 1);
        let y1 = y0 + usize::from(fy > 0.0);
        let top = at(x0, y0, k) * (1.0 - fx) + at(x1, y0, k) * fx;
        let bot = at(x0, y1, k) * (1.0 - fx) + at(x1, y1, k) * fx;
        *o = top * (1.0 - fy) + bot * fy;
    }
    out
}

#[test]
fn true_depth_and_pose_warp_beats_identity() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("synth");
    let cfg = common::small(256, 80, 1, 5);
    generate(&cfg, &out).expect("generate");
    let calib = Calibration::from_date_dir(&out.join(SYNTH_DATE)).expect("calibration");
    let p = calib.cam_to_cam.camera(2).rect_projection;
    let (fx, fy, cx, cy) = (p[(0, 0)], p[(1, 1)], p[(0, 2)], p[(1, 2)]);
    let poses = common::read_poses(&common::truth_dir(&out, 0).join("poses_cam2.txt"));
    assert_eq!(poses.len(), 5);

    let (mut warped_sum, mut plain_sum, mut n) = (0.0, 0.0, 0usize);
    for t in [1usize, 3] {
        let img = |k: usize| {
            common::read_rgb(
                &common::drive_dir(&out, 0).join(format!("image_02/data/{}.png", common::frame(k))),
            )
        };
        let mask = |k: usize| {
            common::read_gray(
                &common::truth_dir(&out, 0).join(format!("moving/{}.png", common::frame(k))),
            )
        };
        let (w, h, target) = img(t);
        let (_, _, source) = img(t + 1);
        let (m_t, m_s) = (mask(t), mask(t + 1));
        let (_, _, depth) = npy::read_f32_2d(
            &common::truth_dir(&out, 0).join(format!("depth/{}.npy", common::frame(t))),
        )
        .expect("npy");
        let source_from_target = poses[t + 1].try_inverse().expect("pose inverse") * poses[t];
        for r in 0..h {
            for c in 0..w {
                let z = f64::from(depth[r * w + c]);
                if z <= 0.0 || m_t[r * w + c] > 0 {
                    continue; // sky or a moving car
                }
                // Convention (crate docs): pixel (c, r) is centred on (u, v) = (c + 1, r + 1).
                let x = Vector4::new(
                    z * (c as f64 + 1.0 - cx) / fx,
                    z * (r as f64 + 1.0 - cy) / fy,
                    z,
                    1.0,
                );
                let xs = source_from_target * x;
                if xs.z <= 0.1 {
                    continue;
                }
                let us = fx * xs.x / xs.z + cx - 1.0;
                let vs = fy * xs.y / xs.z + cy - 1.0;
                if !(0.0..=(w - 1) as f64).contains(&us) || !(0.0..=(h - 1) as f64).contains(&vs) {
                    continue; // projects outside frame t+1
                }
                if m_s[vs.round() as usize * w + us.round() as usize] > 0 {
                    continue; // lands on a moving car in frame t+1
                }
                let warped = bilinear(&source, w, us, vs);
                for k in 0..3 {
                    let target_v = f64::from(target[(r * w + c) * 3 + k]);
                    warped_sum += (target_v - warped[k]).abs() / 255.0;
                    plain_sum += (target_v - f64::from(source[(r * w + c) * 3 + k])).abs() / 255.0;
                }
                n += 3;
            }
        }
    }
    let (warped, plain) = (warped_sum / n as f64, plain_sum / n as f64);
    println!("photometric MAE on {} static pixels: warped {warped:.4}, unwarped {plain:.4} (ratio {:.3})", n / 3, warped / plain);
    assert!(n / 3 > 10_000, "only {} static pixels", n / 3);
    assert!(
        warped < 0.3 * plain,
        "warped MAE {warped:.4} is not < 0.3 x unwarped MAE {plain:.4}"
    );
}
