//! The ground-truth protocol on crafted calibrations, and every bad-input path.

use std::path::Path;

use monoba_kitti::calib::{CalibFile, Calibration, CamToCam};
use monoba_kitti::gt_depth::{lidar_depth_map, DuplicateRule, GtDepthOptions};
use monoba_kitti::splits::{Side, SplitList, StaticFrames, TestScenes};
use monoba_kitti::velodyne::{encode_scan, read_scan};
use monoba_kitti::KittiError;

/// A `calib_cam_to_cam.txt` whose four cameras are identical pinholes with `P_rect = [f 0 0 0;
/// 0 f 0 0; 0 0 1 0]`, identity rotations, and a `width x height` image.
fn cam_to_cam_text(f: f64, width: usize, height: usize, skip: Option<&str>) -> String {
    let mut s = String::from("calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n");
    for i in 0..4 {
        let lines = [
            (format!("S_{i:02}"), format!("{width} {height}")),
            (format!("K_{i:02}"), format!("{f} 0 0 0 {f} 0 0 0 1")),
            (format!("D_{i:02}"), "0 0 0 0 0".to_string()),
            (format!("R_{i:02}"), "1 0 0 0 1 0 0 0 1".to_string()),
            (format!("T_{i:02}"), "0 0 0".to_string()),
            (format!("S_rect_{i:02}"), format!("{width} {height}")),
            (format!("R_rect_{i:02}"), "1 0 0 0 1 0 0 0 1".to_string()),
            (
                format!("P_rect_{i:02}"),
                format!("{f} 0 0 0 0 {f} 0 0 0 0 1 0"),
            ),
        ];
        for (k, v) in lines {
            if Some(k.as_str()) != skip {
                s.push_str(&format!("{k}: {v}\n"));
            }
        }
    }
    s
}

fn write_calib(dir: &Path, width: usize, height: usize) -> Calibration {
    std::fs::write(
        dir.join("calib_cam_to_cam.txt"),
        cam_to_cam_text(1.0, width, height, None),
    )
    .unwrap();
    std::fs::write(
        dir.join("calib_velo_to_cam.txt"),
        "calib_time: x\nR: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n",
    )
    .unwrap();
    Calibration::from_date_dir(dir).unwrap()
}

#[test]
fn monodepth2_duplicate_quirk_is_reproduced_and_nearest_is_offered() {
    let dir = tempfile::tempdir().unwrap();
    // W = 4, H = 3, f = 1, identity extrinsics: velodyne (x, y, z) is camera (x, y, z), so a
    // point lands at col = round(x / z) - 1, row = round(y / z) - 1, with depth = x.
    let calib = write_calib(dir.path(), 4, 3);
    // z = 1: depth (= x) equals u. Points:
    //   a: u = 4, v = 2 -> (row 1, col 3), depth 4    sub2ind = 1*3 + 3 - 1 = 5
    //   b: u = 1, v = 3 -> (row 2, col 0), depth 1    sub2ind = 2*3 + 0 - 1 = 5 (collides with a)
    //   c, d: u = 2, v = 1 -> (row 0, col 1), depths 2 then 2 (x = 2 both; z differs below)
    // Rows and cols use round-half-to-even: u = 2.5 rounds to 2 -> col 1, u = 3.5 to 4 -> col 3.
    let points = [
        [4.0, 2.0, 1.0, 1.0],
        [1.0, 3.0, 1.0, 1.0],
        [2.5, 1.0, 1.0, 1.0],  // (row 0, col 1) by ties-to-even, depth 2.5
        [2.0, 1.0, 1.0, 1.0],  // (row 0, col 1), depth 2: last write, and the group minimum
        [3.5, 2.0, 1.0, 1.0],  // u = 3.5 -> 4 -> col 3, (row 1, col 3), depth 3.5
        [-1.0, 1.0, 1.0, 1.0], // x < 0: dropped
    ];
    let quirk = lidar_depth_map(&calib, &points, &GtDepthOptions::default());
    // Group sub2ind 5 = {a, b, e}: first point a's pixel (1, 3) takes min(4, 1, 3.5) = 1; b's
    // pixel (2, 0) keeps its own last write, 1. Group sub2ind 0 = {c, d} -> (0, 1) = min = 2.
    assert_eq!(quirk.get(1, 3), 1.0);
    assert_eq!(quirk.get(2, 0), 1.0);
    assert_eq!(quirk.get(0, 1), 2.0);
    assert_eq!(quirk.valid_count(), 3);
    let nearest = lidar_depth_map(
        &calib,
        &points,
        &GtDepthOptions {
            duplicates: DuplicateRule::Nearest,
            ..Default::default()
        },
    );
    assert_eq!(nearest.get(1, 3), 3.5);
    assert_eq!(nearest.get(2, 0), 1.0);
    assert_eq!(nearest.get(0, 1), 2.0);
}

#[test]
fn truncated_scan_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("0000000000.bin");
    let mut bytes = encode_scan(&[[1.0, 2.0, 3.0, 0.5], [4.0, 5.0, 6.0, 0.25]]);
    assert_eq!(
        read_scan(&{
            std::fs::write(&path, &bytes).unwrap();
            path.clone()
        })
        .unwrap(),
        vec![[1.0, 2.0, 3.0, 0.5], [4.0, 5.0, 6.0, 0.25]]
    );
    bytes.truncate(23);
    std::fs::write(&path, &bytes).unwrap();
    let err = read_scan(&path).unwrap_err();
    assert!(matches!(err, KittiError::TruncatedScan { len: 23, .. }));
    let msg = err.to_string();
    assert!(
        msg.contains("0000000000.bin") && msg.contains("23 bytes"),
        "{msg}"
    );
    let missing = read_scan(&dir.path().join("nope.bin"))
        .unwrap_err()
        .to_string();
    assert!(
        missing.contains("nope.bin") && missing.contains("missing"),
        "{missing}"
    );
}

#[test]
fn a_non_finite_point_in_a_scan_is_an_error_naming_the_point_field_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("0000000003.bin");
    for (field, at, value) in [
        ("x", 0, f32::NAN),
        ("z", 2, f32::INFINITY),
        ("reflectance", 3, f32::NEG_INFINITY),
    ] {
        let mut points = vec![[1.0, 2.0, 3.0, 0.5]; 4];
        points[2][at] = value;
        std::fs::write(&path, encode_scan(&points)).unwrap();
        let err = read_scan(&path).unwrap_err();
        assert!(
            matches!(err, KittiError::NonFinitePoint { index: 2, .. }),
            "{err}"
        );
        let msg = err.to_string();
        assert!(
            msg.contains("0000000003.bin")
                && msg.contains("point 2 (byte 32)")
                && msg.contains(&format!("{field} = {value}")),
            "{field}: {msg}"
        );
        // The in-memory decoder the fuzz target drives says the same.
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(
            monoba_kitti::velodyne::parse_scan(&path, &bytes)
                .unwrap_err()
                .to_string(),
            msg
        );
    }
}

#[test]
fn a_non_finite_calibration_number_names_the_file_line_key_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let velo = dir.path().join("calib_velo_to_cam.txt");
    std::fs::write(&velo, "calib_time: x\nR: 1 0 0 0 1 0 0 0 1\nT: 0 nan 0\n").unwrap();
    let msg = monoba_kitti::calib::VeloToCam::from_file(&velo)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("calib_velo_to_cam.txt:3")
            && msg.contains("`T`")
            && msg.contains("`nan`")
            && msg.contains("not a finite number"),
        "{msg}"
    );
    // In the camera file, an infinite focal length in the rectified projection of camera 2.
    let cam = dir.path().join("calib_cam_to_cam.txt");
    let text = cam_to_cam_text(721.0, 1242, 375, None)
        .replace("P_rect_02: 721 0 0 0 0 721", "P_rect_02: 721 0 0 0 0 inf");
    assert!(text.contains("0 inf"), "the replacement took");
    let line = text
        .lines()
        .position(|l| l.starts_with("P_rect_02"))
        .unwrap()
        + 1;
    std::fs::write(&cam, text).unwrap();
    let msg = CamToCam::from_file(&cam).unwrap_err().to_string();
    assert!(
        msg.contains(&format!("calib_cam_to_cam.txt:{line}"))
            && msg.contains("`P_rect_02`")
            && msg.contains("`inf`"),
        "{msg}"
    );
}

#[test]
fn calibration_without_p_rect_02_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("calib_cam_to_cam.txt");
    std::fs::write(&path, cam_to_cam_text(721.0, 1242, 375, Some("P_rect_02"))).unwrap();
    let msg = CamToCam::from_file(&path).unwrap_err().to_string();
    assert!(
        msg.contains("calib_cam_to_cam.txt") && msg.contains("P_rect_02"),
        "{msg}"
    );
}

#[test]
fn non_numeric_value_names_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("calib_velo_to_cam.txt");
    std::fs::write(
        &path,
        "calib_time: 15-Mar-2012\nR: 1 0 0 0 1 0 0 0 1\nT: 0 0.1x 0\n",
    )
    .unwrap();
    let msg = monoba_kitti::calib::VeloToCam::from_file(&path)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("calib_velo_to_cam.txt:3") && msg.contains("`T`") && msg.contains("0.1x"),
        "{msg}"
    );
    // Wrong count and a line without a key.
    std::fs::write(&path, "R: 1 0 0 0 1 0 0 0\nT: 0 0 0\n").unwrap();
    let msg = monoba_kitti::calib::VeloToCam::from_file(&path)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains(":1") && msg.contains("8 values, expected 9"),
        "{msg}"
    );
    let msg = CalibFile::parse(&path, "R 1 0 0").unwrap_err().to_string();
    assert!(msg.contains(":1") && msg.contains("KEY: values"), "{msg}");
}

#[test]
fn split_lines_in_both_grammars() {
    let path = Path::new("split.txt");
    let list = SplitList::parse(
        path,
        "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n\
         2011_09_29/2011_09_29_drive_0026_sync 1 r\n\
         2011_09_26/2011_09_26_drive_0002_sync/image_03/data/0000000054.png\n",
    )
    .unwrap();
    let e = &list.entries;
    assert_eq!(
        (
            e[0].date.as_str(),
            e[0].drive.as_str(),
            e[0].frame,
            e[0].side
        ),
        ("2011_09_26", "2011_09_26_drive_0002_sync", 69, Side::Left)
    );
    assert_eq!((e[1].frame, e[1].side), (1, Side::Right));
    assert_eq!(
        (e[2].frame, e[2].side, e[2].drive.as_str()),
        (54, Side::Right, "2011_09_26_drive_0002_sync")
    );
    assert_eq!(
        e[1].to_monodepth2_line(),
        "2011_09_29/2011_09_29_drive_0026_sync 0000000001 r"
    );
}

#[test]
fn a_byte_order_mark_is_not_part_of_the_first_path_or_key() {
    let list = SplitList::parse(
        Path::new("split.txt"),
        "\u{feff}2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n",
    )
    .unwrap();
    assert_eq!(list.entries[0].date, "2011_09_26");
    let scenes = TestScenes::parse("\u{feff}2011_09_26_drive_0002\n");
    assert!(scenes.contains("2011_09_26_drive_0002_sync"), "{scenes:?}");
    let calib = CalibFile::parse(Path::new("calib.txt"), "\u{feff}R: 1 0 0\n").unwrap();
    assert!(calib.contains("R"));
}

#[test]
fn split_line_with_bad_frame_id_names_the_line() {
    let path = Path::new("test_files.txt");
    for (text, needle) in [
        (
            "a/b 1 l\n2011_09_26/2011_09_26_drive_0002_sync 00x9 l\n",
            "frame id `00x9`",
        ),
        (
            "2011_09_26/2011_09_26_drive_0002_sync -3 l",
            "frame id `-3`",
        ),
        ("2011_09_26/2011_09_26_drive_0002_sync 3 x", "side `x`"),
        ("2011_09_26/d/image_05/data/0000000001.png", "image_05"),
    ] {
        let msg = SplitList::parse(path, text).unwrap_err().to_string();
        assert!(
            msg.contains("test_files.txt:") && msg.contains(needle),
            "{msg}"
        );
    }
    let msg = SplitList::parse(path, "a/b 1 l\nc/d 2x l")
        .unwrap_err()
        .to_string();
    assert!(msg.starts_with("test_files.txt:2:"), "{msg}");
}

#[test]
fn split_line_with_missing_file_names_line_and_file() {
    let dir = tempfile::tempdir().unwrap();
    let split = dir.path().join("files.txt");
    std::fs::write(&split, "2011_09_26/2011_09_26_drive_0002_sync 69 l\n").unwrap();
    let list = SplitList::read(&split).unwrap();
    let err = list
        .check_files(|e| Ok(e.drive_in(dir.path()).velodyne(e.frame)))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("0000000069.bin") && err.contains("line 1") && err.contains("files.txt"),
        "{err}"
    );
    // A folder where the scan belongs, and a link to nothing, are named as such.
    let scan = list.entries[0].drive_in(dir.path()).velodyne(69);
    std::fs::create_dir_all(&scan).unwrap();
    let check = || {
        list.check_files(|e| Ok(e.drive_in(dir.path()).velodyne(e.frame)))
            .unwrap_err()
            .to_string()
    };
    let err = check();
    assert!(
        err.contains("a folder where a file belongs")
            && err.contains("line 1")
            && !err.contains("missing"),
        "{err}"
    );
    std::fs::remove_dir(&scan).unwrap();
    std::os::unix::fs::symlink(dir.path().join("nowhere.bin"), &scan).unwrap();
    let err = check();
    assert!(
        err.contains("points nowhere") && err.contains("line 1") && err.contains("0000000069.bin"),
        "{err}"
    );
}

#[test]
fn static_frames_and_test_scenes_of_the_shared_lists() {
    let Some(data) = monoba_testkit::shared_data_dir() else {
        eprintln!("SKIP: ../shared/data not found");
        return;
    };
    let s = data.join("splits/sfmlearner");
    let statics = StaticFrames::read(&s.join("static_frames.txt")).unwrap();
    assert_eq!(statics.len(), 8044);
    assert!(statics.contains("2011_09_26_drive_0009_sync", 386));
    assert!(!statics.contains("2011_09_26_drive_0009_sync", 385));
    let scenes = TestScenes::read(&s.join("test_scenes_eigen.txt")).unwrap();
    assert_eq!(scenes.len(), 28);
    assert!(scenes.contains("2011_09_26_drive_0117_sync"));
    // Every Eigen test frame lies in a test scene, and both test lists name the same frames.
    let eigen = SplitList::read(&data.join("splits/eigen/test_files.txt")).unwrap();
    let sfm = SplitList::read(&s.join("test_files_eigen.txt")).unwrap();
    assert_eq!(eigen.entries.len(), 697);
    assert_eq!(eigen.entries, sfm.entries);
    assert!(eigen.entries.iter().all(|e| scenes.contains(&e.drive)));
    let zhou = SplitList::read(&data.join("splits/eigen_zhou/train_files.txt")).unwrap();
    assert_eq!(zhou.entries.len(), 39_810);
    assert!(zhou.entries.iter().all(|e| !scenes.contains(&e.drive)));
}

#[test]
fn oxts_and_timestamps() {
    use monoba_kitti::oxts::{parse_timestamp, world_from_imu, OxtsPacket};
    // 2011-09-26 13:02:25.964389445 UTC = 1317042145.964389445 (date -u -d @1317042145).
    let t = parse_timestamp("2011-09-26 13:02:25.964389445").unwrap();
    assert!((t - 1_317_042_145.964_389_6).abs() < 1e-6, "{t}");
    assert!(parse_timestamp("2011-13-26 13:02:25").is_none());
    let path = Path::new("0000000000.txt");
    let mut v = vec!["0"; 30];
    v[0] = "49.0";
    v[1] = "8.4";
    v[2] = "112.5";
    v[5] = "1.5707963267948966";
    let p0 = OxtsPacket::parse(path, &v.join(" ")).unwrap();
    // 1 m north: dlat = 1 / (er * cos(lat0)) in Mercator scaled units ~ 1/6378137 rad.
    let mut p1 = p0;
    p1.values[0] += (1.0 / 6_378_137.0f64).to_degrees() / 1.0;
    let poses = world_from_imu(&[p0, p1]);
    assert_eq!(poses[0].fixed_view::<3, 1>(0, 3).norm(), 0.0);
    let north = poses[1][(1, 3)];
    // Mercator northing is er * s * ln tan(...): its derivative at lat0 is er * s / cos(lat0) = er.
    assert!((north - 1.0).abs() < 1e-3, "{north}");
    // yaw = 90 degrees: the IMU's x axis points north.
    assert!((poses[0][(1, 0)] - 1.0).abs() < 1e-12);
    v[7] = "abc";
    let msg = OxtsPacket::parse(path, &v.join(" "))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("`ve`") && msg.contains("abc"), "{msg}");
    let msg = OxtsPacket::parse(path, "1 2 3").unwrap_err().to_string();
    assert!(msg.contains("3 values, expected 30"), "{msg}");
}

#[test]
fn benchmark_ground_truth_png_is_uint16_over_256() {
    use monoba_kitti::gt_depth::read_benchmark_depth;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("0000000005.png");
    // 0 = no measurement; 256 = 1 m; 5120 = 20 m; 65535 = 255.996 m.
    let img =
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 2, vec![0u16, 256, 5120, 65535])
            .unwrap();
    img.save(&path).unwrap();
    let map = read_benchmark_depth(&path).unwrap();
    assert_eq!((map.height, map.width), (2, 2));
    assert_eq!(map.data, vec![0.0, 1.0, 20.0, 65535.0 / 256.0]);
    // An 8-bit PNG is not benchmark ground truth.
    image::GrayImage::from_raw(2, 1, vec![1u8, 2])
        .unwrap()
        .save(&path)
        .unwrap();
    let msg = read_benchmark_depth(&path).unwrap_err().to_string();
    assert!(
        msg.contains("0000000005.png") && msg.contains("16-bit"),
        "{msg}"
    );
    std::fs::write(&path, b"not a png").unwrap();
    let msg = read_benchmark_depth(&path).unwrap_err().to_string();
    assert!(msg.contains("cannot decode"), "{msg}");
}

/// A depth PNG that declares a side beyond `image_limits::MAX_IMAGE_SIDE` is refused before
/// decoding, by both readers, with the file named (a small file may declare a huge picture).
#[test]
fn a_benchmark_png_declaring_a_huge_side_is_refused() {
    use monoba_kitti::gt_depth::{parse_benchmark_depth, read_benchmark_depth};
    use monoba_kitti::image_limits::MAX_IMAGE_SIDE;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("0000000007.png");
    let wide = MAX_IMAGE_SIDE + 1;
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(wide, 1, vec![256u16; wide as usize])
        .unwrap()
        .save(&path)
        .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert!(
        bytes.len() < 4096,
        "the test file is small: {} bytes",
        bytes.len()
    );
    for err in [
        read_benchmark_depth(&path).unwrap_err(),
        parse_benchmark_depth(&path, &bytes).unwrap_err(),
    ] {
        let msg = err.to_string();
        assert!(
            msg.contains("0000000007.png") && msg.to_lowercase().contains("limit"),
            "{msg}"
        );
    }
    // At the cap itself the picture decodes.
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(
        MAX_IMAGE_SIDE,
        1,
        vec![256u16; MAX_IMAGE_SIDE as usize],
    )
    .unwrap()
    .save(&path)
    .unwrap();
    assert_eq!(
        read_benchmark_depth(&path).unwrap().width,
        MAX_IMAGE_SIDE as usize
    );
}

#[test]
fn drive_layout_finds_png_or_jpeg_images() {
    use monoba_kitti::layout::Drive;
    let dir = tempfile::tempdir().unwrap();
    let drive = Drive::new(dir.path(), "2011_09_26", "2011_09_26_drive_0001_sync");
    let data = drive.dir().join("image_02/data");
    std::fs::create_dir_all(&data).unwrap();
    std::fs::write(data.join("0000000003.jpg"), b"x").unwrap();
    std::fs::write(data.join("0000000004.png"), b"x").unwrap();
    assert_eq!(drive.image(2, 3).unwrap(), data.join("0000000003.jpg"));
    assert_eq!(drive.image(2, 4).unwrap(), data.join("0000000004.png"));
    let msg = drive.image(2, 5).unwrap_err().to_string();
    assert!(
        msg.contains("0000000005.png") && msg.contains("missing"),
        "{msg}"
    );
    assert_eq!(drive.frames("image_02").unwrap(), vec![3, 4]);
    assert!(drive
        .velodyne(7)
        .ends_with("2011_09_26_drive_0001_sync/velodyne_points/data/0000000007.bin"));
    let msg = drive.frames("image_03").unwrap_err().to_string();
    assert!(msg.contains("image_03"), "{msg}");
}
