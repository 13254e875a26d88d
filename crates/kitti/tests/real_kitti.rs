//! The data layer on the 78 real KITTI frames in `../shared/data/kitti_raw_sample`.

use std::path::PathBuf;

use monoba_kitti::calib::Calibration;
use monoba_kitti::gt_depth::{lidar_depth_map, DepthSource, DuplicateRule, GtDepthOptions};
use monoba_kitti::layout::Drive;
use monoba_kitti::velodyne::read_scan;

fn sample() -> Option<PathBuf> {
    let Some(dir) = monoba_testkit::shared_data_dir() else {
        eprintln!("SKIP: ../shared/data not found (set MONOBA_SHARED_DATA)");
        return None;
    };
    Some(dir.join("kitti_raw_sample"))
}

fn drive(root: &std::path::Path) -> Drive {
    Drive::new(root, "2011_09_26", "2011_09_26_drive_0000_sync")
}

#[test]
fn calibration_of_2011_09_26_is_parsed() {
    let Some(root) = sample() else { return };
    let calib = Calibration::from_date_dir(&root.join("2011_09_26")).unwrap();
    let cam2 = calib.cam_to_cam.camera(2);
    // Values from the file: `P_rect_02: 7.215377e+02 0 6.095593e+02 4.485728e+01 ...`.
    assert_eq!(cam2.rect_projection[(0, 0)], 721.5377);
    assert_eq!(cam2.rect_projection[(0, 2)], 609.5593);
    assert_eq!(cam2.rect_projection[(0, 3)], 44.85728);
    assert_eq!(cam2.rect_projection[(1, 2)], 172.854);
    assert_eq!(cam2.rect_height_width(), (375, 1242));
    assert_eq!(
        calib.cam_to_cam.camera(0).rect_rotation[(0, 1)],
        9.837760e-03
    );
    assert_eq!(calib.velo_to_cam.0.translation[2], -2.717806e-01);
    let imu = calib.imu_to_velo.as_ref().expect("imu calibration present");
    assert_eq!(imu.0.translation[0], -8.086759e-01);
    // Camera 2 sits 6 cm left of camera 0 in the rectified frame: 44.85728 / 721.5377.
    let t = cam2.rect_from_rect0()[(0, 3)];
    assert!((t - 0.062_168_5).abs() < 1e-6, "{t}");
}

#[test]
fn scans_are_read_with_every_point() {
    let Some(root) = sample() else { return };
    let d = drive(&root);
    let frames = d.frames("velodyne_points").unwrap();
    assert_eq!(frames, (0..78).collect::<Vec<_>>());
    for f in [0, 19, 77] {
        let path = d.velodyne(f);
        let points = read_scan(&path).unwrap();
        let bytes = std::fs::metadata(&path).unwrap().len() as usize;
        assert_eq!(points.len() * 16, bytes);
        // An HDL-64E scan of this clip holds about 70k (frame 77) to 120k points.
        assert!(points.len() > 50_000, "{} points", points.len());
        // HDL-64E range is about 120 m; reflectance is in [0, 1].
        assert!(points
            .iter()
            .all(|p| p[0].abs() < 130.0 && (0.0..=1.0).contains(&p[3])));
    }
}

/// Projects point `i` by hand, with explicit sums over the three calibration matrices (no
/// nalgebra products), returning (row, col, lidar x).
fn project_by_hand(calib: &Calibration, p: [f32; 4]) -> Option<(usize, usize, f64)> {
    let c = calib.cam_to_cam.camera(2);
    let r = &calib.velo_to_cam.0.rotation;
    let t = &calib.velo_to_cam.0.translation;
    let rr = &calib.cam_to_cam.camera(0).rect_rotation;
    let x = [p[0] as f64, p[1] as f64, p[2] as f64];
    if x[0] < 0.0 {
        return None;
    }
    let cam0: Vec<f64> = (0..3)
        .map(|i| (0..3).map(|j| r[(i, j)] * x[j]).sum::<f64>() + t[i])
        .collect();
    let rect: Vec<f64> = (0..3)
        .map(|i| (0..3).map(|j| rr[(i, j)] * cam0[j]).sum())
        .collect();
    let hom: Vec<f64> = (0..3)
        .map(|i| {
            (0..3)
                .map(|j| c.rect_projection[(i, j)] * rect[j])
                .sum::<f64>()
                + c.rect_projection[(i, 3)]
        })
        .collect();
    let u = (hom[0] / hom[2]).round_ties_even() - 1.0;
    let v = (hom[1] / hom[2]).round_ties_even() - 1.0;
    (u >= 0.0 && v >= 0.0 && u < 1242.0 && v < 375.0).then_some((v as usize, u as usize, x[0]))
}

#[test]
fn ground_truth_maps_match_points_projected_by_hand() {
    let Some(root) = sample() else { return };
    let d = drive(&root);
    let calib = Calibration::from_date_dir(&d.date_dir()).unwrap();
    let points = read_scan(&d.velodyne(7)).unwrap();
    let map = lidar_depth_map(&calib, &points, &GtDepthOptions::default());
    assert_eq!((map.height, map.width), (375, 1242));
    // A KITTI scan lands on roughly 15-20k pixels of the left image.
    let valid = map.valid_count();
    assert!((10_000..30_000).contains(&valid), "{valid} valid pixels");
    assert!(map.data.iter().all(|&v| (0.0..=130.0).contains(&v)));

    let projected: Vec<(usize, usize, f64)> = points
        .iter()
        .filter_map(|&p| project_by_hand(&calib, p))
        .collect();
    // Check a spread of points: each interior pixel holds the nearest x among the points that
    // land on it (the monodepth2 duplicate rule only differs on the first and last column).
    let mut checked = 0;
    for &(row, col, _) in projected.iter().step_by(997) {
        if col == 0 || col == 1241 {
            continue;
        }
        let nearest = projected
            .iter()
            .filter(|&&(r, c, _)| r == row && c == col)
            .map(|&(_, _, x)| x)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(map.get(row, col), nearest as f32, "pixel ({row}, {col})");
        checked += 1;
    }
    assert!(checked > 10, "only {checked} points checked");
    // Every projected pixel has a depth, and no other pixel has one.
    let mut hit = vec![false; 375 * 1242];
    for &(r, c, _) in &projected {
        hit[r * 1242 + c] = true;
    }
    for (i, (&h, &v)) in hit.iter().zip(&map.data).enumerate() {
        assert_eq!(h, v > 0.0, "pixel {i}");
    }
}

#[test]
fn duplicate_rules_differ_only_on_the_border_columns() {
    let Some(root) = sample() else { return };
    let d = drive(&root);
    let calib = Calibration::from_date_dir(&d.date_dir()).unwrap();
    let points = read_scan(&d.velodyne(3)).unwrap();
    let quirk = lidar_depth_map(&calib, &points, &GtDepthOptions::default());
    let nearest = lidar_depth_map(
        &calib,
        &points,
        &GtDepthOptions {
            duplicates: DuplicateRule::Nearest,
            ..Default::default()
        },
    );
    for row in 0..375 {
        for col in 1..1241 {
            assert_eq!(quirk.get(row, col), nearest.get(row, col), "({row}, {col})");
        }
    }
    // Camera z and lidar x agree to a few percent in front of the car (the axes are nearly
    // parallel: R_velo_to_cam maps x forward onto z), and z = x - 0.27 m + small terms.
    let z = lidar_depth_map(
        &calib,
        &points,
        &GtDepthOptions {
            depth: DepthSource::CameraZ,
            ..Default::default()
        },
    );
    let mut ratios: Vec<f32> = z
        .data
        .iter()
        .zip(&quirk.data)
        .filter(|(&a, &b)| a > 5.0 && b > 5.0)
        .map(|(a, b)| a / b)
        .collect();
    ratios.sort_by(f32::total_cmp);
    let median = ratios[ratios.len() / 2];
    assert!((0.95..1.0).contains(&median), "median z/x = {median}");
}
