//! The velodyne scans, projected by the project's ground-truth code
//! (`monoba-kitti`, the monodepth2 / Eigen protocol with camera-z depth),
//! agree with the dense camera-2 depth truth.
//!
//! This also pins the pixel convention: the synthetic images put pixel
//! index `c` on `u = c + 1` (the protocol's `round(u) - 1` index), so the
//! protocol's pixels are the ones whose rays pass nearest each lidar point,
//! and the comparison below needs no shift. Because of that, "the pixel the
//! protocol assigns" and "the rounded pixel the point really falls in" are
//! the same pixel here; the residual error is the point's offset within its
//! pixel (up to half a pixel on steep depth gradients such as the road far
//! ahead), plus 1 cm range noise and the lidar seeing round occluding edges
//! from 0.27 m behind the camera. A one-pixel shift of the truth (what a
//! 0-based `round(u)` protocol would compare against) must be clearly worse.

mod common;

use monoba_kitti::calib::Calibration;
use monoba_kitti::gt_depth::{lidar_depth_map, DepthSource, DuplicateRule, GtDepthOptions};
use monoba_kitti::velodyne::read_scan;
use monoba_synth::{generate, npy, SynthConfig, SYNTH_DATE};

#[test]
fn projected_lidar_matches_dense_truth() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("synth");
    let cfg = SynthConfig {
        supersample: false,
        ..common::small(416, 128, 1, 5)
    };
    generate(&cfg, &out).expect("generate");
    let calib = Calibration::from_date_dir(&out.join(SYNTH_DATE)).expect("calibration");
    let opts = GtDepthOptions {
        camera: 2,
        depth: DepthSource::CameraZ,
        duplicates: DuplicateRule::Monodepth2,
    };
    let mut rel = Vec::new();
    let mut rel_shifted = Vec::new();
    let mut on_sky = 0usize;
    for k in [0, 4] {
        let scan = read_scan(
            &common::drive_dir(&out, 0)
                .join(format!("velodyne_points/data/{}.bin", common::frame(k))),
        )
        .expect("scan");
        let gt = lidar_depth_map(&calib, &scan, &opts);
        let (h, w, truth) = npy::read_f32_2d(
            &common::truth_dir(&out, 0).join(format!("depth/{}.npy", common::frame(k))),
        )
        .expect("npy");
        assert_eq!((gt.height, gt.width), (h, w), "GT map size is S_rect_02");
        for r in 0..h {
            for c in 0..w {
                let g = gt.get(r, c) as f64;
                if g <= 0.0 {
                    continue;
                }
                let t = truth[r * w + c] as f64;
                if t <= 0.0 {
                    on_sky += 1;
                    continue;
                }
                rel.push((g - t).abs() / t);
                if r + 1 < h && c + 1 < w {
                    let ts = truth[(r + 1) * w + c + 1] as f64;
                    if ts > 0.0 {
                        rel_shifted.push((g - ts).abs() / ts);
                    }
                }
            }
        }
    }
    let n = rel.len();
    let within_5pc = rel.iter().filter(|&&e| e < 0.05).count() as f64 / n as f64;
    let med = common::median(&mut rel);
    let med_shifted = common::median(&mut rel_shifted);
    println!(
        "lidar vs dense truth on {n} protocol pixels: median relative error {:.3} %, {:.1} % of pixels within 5 %, {on_sky} lidar pixels on sky; truth shifted by (+1, +1) px: median {:.3} %",
        100.0 * med,
        100.0 * within_5pc,
        100.0 * med_shifted
    );
    assert!(n > 2000, "only {n} lidar pixels compared");
    assert!(
        med < 0.01,
        "median relative error {:.3} % >= 1 %",
        100.0 * med
    );
    assert!(
        within_5pc > 0.9,
        "only {:.1} % of pixels within 5 %",
        100.0 * within_5pc
    );
    assert!(
        (on_sky as f64) < 0.01 * n as f64,
        "{on_sky} of {n} lidar pixels fall on truth-sky pixels"
    );
    assert!(
        med_shifted > 2.0 * med,
        "a one-pixel shift should be clearly worse: shifted median {:.3} % vs {:.3} %",
        100.0 * med_shifted,
        100.0 * med
    );
}
