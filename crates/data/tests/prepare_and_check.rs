//! `prepare` and `check` on a tiny synthetic world, a custom frame folder and the real sample.

use std::collections::HashSet;

use monoba_data::check::check_kitti_tree;
use monoba_data::prepare::{prepare, read_snippets, scale_intrinsics, PrepareConfig, MARKER_FILE};
use monoba_data::sources::{folder_sequence, kitti_sequences, read_intrinsics};
use monoba_kitti::splits::SplitList;

use monoba_testkit::{shared_data_dir, tiny_world};

#[test]
fn synthetic_world_becomes_snippets_without_its_test_drive() {
    let tmp = tempfile::tempdir().unwrap();
    let world = tmp.path().join("world");
    tiny_world(&world);
    let test_split = SplitList::read(&world.join("splits/test_files.txt")).unwrap();
    let test_drives: HashSet<String> = test_split.entries.iter().map(|e| e.drive.clone()).collect();
    assert_eq!(test_drives.len(), 1);
    let sequences = kitti_sequences(&world).unwrap();
    assert_eq!(sequences.len(), 4, "2 drives x cameras 2 and 3");
    assert!(sequences
        .iter()
        .all(|s| s.frames.len() == 8 && s.frames.iter().all(|f| f.speed_mps.is_some())));
    let out = tmp.path().join("prepared");
    let config = PrepareConfig {
        width: 64,
        height: 20,
        excluded_drives: test_drives.clone(),
        val_percent: 20,
        ..Default::default()
    };
    let summary = prepare(&sequences, &config, &out, &|| {}).unwrap();
    assert_eq!(summary.sequences, 2, "{summary:?}");
    assert_eq!(summary.excluded_sequences.len(), 2);
    // The car moves ~10 m/s: nothing is static. 8 frames give 6 three-frame windows.
    assert_eq!(summary.static_frames_removed, 0);
    assert_eq!(summary.train_snippets + summary.val_snippets, 2 * 6);
    let train = read_snippets(&out.join("train.txt")).unwrap();
    let val = read_snippets(&out.join("val.txt")).unwrap();
    assert_eq!(train.len(), summary.train_snippets);
    for s in train.iter().chain(&val) {
        assert_eq!(s.frames.len(), 3);
        assert!(s.frames.windows(2).all(|w| w[1] == w[0] + 1), "{s:?}");
        assert!(
            !test_drives
                .iter()
                .any(|d| s.sequence.starts_with(d.as_str())),
            "{s:?}"
        );
        for f in &s.frames {
            let p = out.join(&s.sequence).join(format!("{f:010}.png"));
            assert_eq!(
                image::image_dimensions(&p).unwrap(),
                (64, 20),
                "{}",
                p.display()
            );
        }
    }
    // Intrinsics are the calibration's, scaled by 1/2 with the pixel-centre convention.
    let seq = &sequences
        .iter()
        .find(|s| !test_drives.contains(s.drive.as_ref().unwrap()))
        .unwrap();
    let k = read_intrinsics(&out.join(&seq.name).join("intrinsics.txt")).unwrap();
    let expected = scale_intrinsics(&seq.intrinsics, (128, 40), (64, 20));
    for (a, b) in k.iter().zip(expected) {
        assert!(
            (a - b).abs() < 1e-6 * b.abs().max(1.0),
            "{k:?} vs {expected:?}"
        );
    }
    assert!((expected[0] - seq.intrinsics[0] / 2.0).abs() < 1e-12);
    assert!((expected[2] - ((seq.intrinsics[2] + 0.5) / 2.0 - 0.5)).abs() < 1e-12);

    // Without --force a second run refuses; with it, it replaces its own output.
    let err = prepare(&sequences, &config, &out, &|| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("not empty") && err.contains("prepared"),
        "{err}"
    );
    let forced = PrepareConfig {
        force: true,
        ..config.clone()
    };
    prepare(&sequences, &forced, &out, &|| {}).unwrap();
    // A folder that is not ours is never cleared, even with --force.
    let foreign = tmp.path().join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("precious.txt"), "keep").unwrap();
    let err = prepare(&sequences, &forced, &foreign, &|| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("--force never clears it"), "{err}");
    assert!(foreign.join("precious.txt").is_file());
}

#[test]
fn check_passes_a_complete_tree_and_names_every_hole() {
    let tmp = tempfile::tempdir().unwrap();
    let world = tmp.path().join("world");
    tiny_world(&world);
    let report = check_kitti_tree(&world).unwrap();
    assert!(report.is_ok(), "{:?}", report.problems);
    assert_eq!((report.dates, report.drives, report.frames), (1, 2, 16));
    let drive = world.join("2011_09_26/2011_09_26_drive_0001_sync");
    std::fs::remove_file(drive.join("image_03/data/0000000004.png")).unwrap();
    std::fs::write(drive.join("velodyne_points/data/0000000002.bin"), [0u8; 20]).unwrap();
    std::fs::write(drive.join("image_02/data/0000000003.png"), b"not a png").unwrap();
    let calib = world.join("2011_09_26/calib_cam_to_cam.txt");
    let text = std::fs::read_to_string(&calib).unwrap();
    std::fs::write(&calib, text.replace("P_rect_02", "P_rect_xx")).unwrap();
    let report = check_kitti_tree(&world).unwrap();
    let all = report.problems.join("\n");
    assert_eq!(report.problems.len(), 5, "{all}");
    assert!(
        all.contains("image_03: 1 missing frames: 0000000004"),
        "{all}"
    );
    assert!(
        all.contains("image_03/timestamps.txt: 8 timestamps for 7 frames"),
        "{all}"
    );
    assert!(all.contains("0000000002.bin: 20 bytes"), "{all}");
    assert!(
        all.contains("0000000003.png: an image that does not decode"),
        "{all}"
    );
    assert!(all.contains("missing key `P_rect_02`"), "{all}");
}

#[test]
fn check_finds_what_later_commands_would_trip_on() {
    let tmp = tempfile::tempdir().unwrap();
    let world = tmp.path().join("world");
    tiny_world(&world);
    let drive = world.join("2011_09_26/2011_09_26_drive_0001_sync");
    let data = |sensor: &str, name: &str| drive.join(sensor).join("data").join(name);
    // A truncated image: its header still reads, its pixels do not.
    let png = data("image_02", "0000000001.png");
    let bytes = std::fs::read(&png).unwrap();
    std::fs::write(&png, &bytes[..bytes.len() / 2]).unwrap();
    // A folder where a frame belongs, and a link that points nowhere.
    let frame = data("image_03", "0000000002.png");
    std::fs::remove_file(&frame).unwrap();
    std::fs::create_dir(&frame).unwrap();
    let link = data("image_03", "0000000005.png");
    std::fs::remove_file(&link).unwrap();
    std::os::unix::fs::symlink(tmp.path().join("gone.png"), &link).unwrap();
    // A scan with a NaN, and an empty one.
    let mut points = std::fs::read(data("velodyne_points", "0000000003.bin")).unwrap();
    points[16 * 7 + 8..16 * 7 + 12].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(data("velodyne_points", "0000000003.bin"), points).unwrap();
    std::fs::write(data("velodyne_points", "0000000006.bin"), []).unwrap();
    // A non-finite calibration number and a key given twice.
    let calib = world.join("2011_09_26/calib_velo_to_cam.txt");
    let text = std::fs::read_to_string(&calib).unwrap();
    let first = text.lines().find(|l| l.starts_with("R:")).unwrap();
    let nan = first.replacen(first.split_whitespace().nth(1).unwrap(), "nan", 1);
    std::fs::write(&calib, text.replace(first, &nan)).unwrap();
    let cam = world.join("2011_09_26/calib_cam_to_cam.txt");
    let text = std::fs::read_to_string(&cam).unwrap();
    let k02 = text
        .lines()
        .find(|l| l.starts_with("K_02:"))
        .unwrap()
        .to_string();
    std::fs::write(&cam, format!("{text}{k02}\n")).unwrap();

    let report = check_kitti_tree(&world).unwrap();
    let all = report.problems.join("\n");
    let expect = [
        "0000000001.png: an image that does not decode",
        "0000000002.png: a folder where a file belongs",
        "0000000005.png: a link to",
        "that points nowhere",
        "0000000003.bin: point 7 (byte 112) has z = NaN",
        "0000000006.bin: an empty scan (no points)",
        "calib_velo_to_cam.txt:",
        "key `R`: `nan` is not a finite number",
        "key `K_02` given again (first on line",
    ];
    for e in expect {
        assert!(all.contains(e), "`{e}` not in:\n{all}");
    }
}

#[test]
fn a_frame_missing_mid_drive_splits_the_snippets_and_is_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let world = tmp.path().join("world");
    tiny_world(&world);
    let drive = world.join("2011_09_26/2011_09_26_drive_0001_sync");
    for sensor in ["image_02", "image_03"] {
        std::fs::remove_file(drive.join(sensor).join("data/0000000004.png")).unwrap();
    }
    let sequences: Vec<_> = kitti_sequences(&world)
        .unwrap()
        .into_iter()
        .filter(|s| s.drive.as_deref() == Some("2011_09_26_drive_0001_sync"))
        .collect();
    let config = PrepareConfig {
        width: 64,
        height: 20,
        val_percent: 0,
        ..Default::default()
    };
    let out = tmp.path().join("prepared");
    let summary = prepare(&sequences, &config, &out, &|| {}).unwrap();
    // Frames 0-3 and 5-7 of each camera: 2 + 1 three-frame windows instead of 6.
    assert_eq!(summary.train_snippets, 2 * 3, "{summary:?}");
    assert_eq!(summary.gaps.len(), 2, "{:?}", summary.gaps);
    assert!(
        summary.gaps[0].ends_with("frame 4 missing"),
        "{:?}",
        summary.gaps
    );
    for s in read_snippets(&out.join("train.txt")).unwrap() {
        assert!(s.frames.windows(2).all(|w| w[1] == w[0] + 1), "{s:?}");
    }
}

#[test]
fn custom_frame_folder_with_repeated_frames_loses_them_as_static() {
    let tmp = tempfile::tempdir().unwrap();
    let frames = tmp.path().join("my_video");
    std::fs::create_dir(&frames).unwrap();
    // Frames 0..6: a 64-px sawtooth sliding 6 px per frame (a mean change of ~0.1 at 1/8
    // size), except frames 3 and 4 repeat frame 2.
    let shift = [0u32, 6, 12, 12, 12, 18, 24];
    for (i, s) in shift.iter().enumerate() {
        let img = image::RgbImage::from_fn(96, 32, |x, y| {
            let v = ((x + s) * 4 % 256) as u8;
            image::Rgb([v, v / 2, (y * 8) as u8])
        });
        img.save(frames.join(format!("frame_{i:03}.png"))).unwrap();
    }
    let k = tmp.path().join("K.txt");
    std::fs::write(&k, "100 100 47.5 15.5\n").unwrap();
    let seq = folder_sequence(&frames, &k).unwrap();
    assert_eq!((seq.width, seq.height, seq.frames.len()), (96, 32, 7));
    let out = tmp.path().join("out");
    let config = PrepareConfig {
        width: 96,
        height: 32,
        val_percent: 0,
        ..Default::default()
    };
    let summary = prepare(&[seq], &config, &out, &|| {}).unwrap();
    assert_eq!(summary.static_frames_removed, 2, "{summary:?}");
    let train = read_snippets(&out.join("train.txt")).unwrap();
    let frames: Vec<Vec<u32>> = train.iter().map(|s| s.frames.clone()).collect();
    assert_eq!(frames, vec![vec![0, 1, 2], vec![1, 2, 5], vec![2, 5, 6]]);
    assert!(!out.join("my_video/0000000003.png").exists());
}

#[test]
fn bad_inputs_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let k = tmp.path().join("K.txt");
    for (text, needle) in [
        ("1 2 3", "3 numbers"),
        ("100 100 x 5", "`x`"),
        ("-1 100 5 5", "positive"),
        ("100 100 NaN 5", "cx = NaN is not a finite number"),
    ] {
        std::fs::write(&k, text).unwrap();
        let msg = read_intrinsics(&k).unwrap_err().to_string();
        assert!(msg.contains("K.txt") && msg.contains(needle), "{msg}");
    }
    std::fs::write(&k, "\u{feff}1 0 2 0 1 3 0 0 1").unwrap();
    assert_eq!(read_intrinsics(&k).unwrap()[5], 3.0);
    // A frame that is a link to nothing is named, not skipped.
    let frames = tmp.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    image::RgbImage::new(8, 4)
        .save(frames.join("0001.png"))
        .unwrap();
    std::os::unix::fs::symlink(tmp.path().join("gone.png"), frames.join("0002.png")).unwrap();
    let msg = folder_sequence(&frames, &k).unwrap_err().to_string();
    assert!(
        msg.contains("0002.png") && msg.contains("points nowhere"),
        "{msg}"
    );
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let msg = folder_sequence(&empty, &k).unwrap_err().to_string();
    assert!(msg.contains("empty") && msg.contains("no .png"), "{msg}");
    let bad = PrepareConfig {
        snippet_frames: 1,
        ..Default::default()
    };
    assert!(bad
        .validate()
        .unwrap_err()
        .to_string()
        .contains("snippet frames = 1"));
    let bad = PrepareConfig {
        width: 0,
        ..Default::default()
    };
    assert!(bad
        .validate()
        .unwrap_err()
        .to_string()
        .contains("width = 0"));
}

#[test]
fn real_kitti_sample_is_prepared() {
    let Some(data) = shared_data_dir() else {
        eprintln!("SKIP: ../shared/data not found");
        return;
    };
    let root = data.join("kitti_raw_sample");
    let sequences = kitti_sequences(&root).unwrap();
    // Only image_02 is in the sample; no oxts, so the image-change rule applies.
    assert_eq!(sequences.len(), 1);
    assert_eq!((sequences[0].width, sequences[0].height), (1242, 375));
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let summary = prepare(&sequences, &PrepareConfig::default(), &out, &|| {}).unwrap();
    println!("real sample: {summary:?}");
    // The 78-frame clip stands nearly still for about a third of its frames: the image-change
    // rule drops those, at the paper's size and at the cpu-demo's, and the moving rest still
    // makes tens of snippets.
    let small = PrepareConfig {
        width: 104,
        height: 32,
        ..Default::default()
    };
    let at_104 = prepare(&sequences, &small, &tmp.path().join("out104"), &|| {}).unwrap();
    for s in [&summary, &at_104] {
        assert!((15..=35).contains(&s.static_frames_removed), "{s:?}");
        assert!(s.train_snippets + s.val_snippets >= 30, "{s:?}");
    }
    let k = read_intrinsics(&out.join("2011_09_26_drive_0000_sync_02/intrinsics.txt")).unwrap();
    // fx = 721.5377 * 416 / 1242; cx = (609.5593 + 0.5) * 416 / 1242 - 0.5.
    assert!((k[0] - 721.5377 * 416.0 / 1242.0).abs() < 1e-6, "{k:?}");
    assert!(
        (k[2] - ((609.5593 + 0.5) * 416.0 / 1242.0 - 0.5)).abs() < 1e-6,
        "{k:?}"
    );
    let report = check_kitti_tree(&root).unwrap();
    assert!(report.is_ok(), "{:?}", report.problems);
    assert!(
        report.notes.iter().any(|n| n.contains("no image_03")),
        "{:?}",
        report.notes
    );
    assert!(
        report.notes.iter().any(|n| n.contains("no oxts")),
        "{:?}",
        report.notes
    );
}

#[test]
fn a_yaml_calibration_with_distortion_undistorts_every_frame() {
    use monoba_data::calibration::{parse_yaml_calibration, undistort};
    let tmp = tempfile::tempdir().unwrap();
    let frames = tmp.path().join("lens");
    std::fs::create_dir(&frames).unwrap();
    let mut originals = Vec::new();
    for i in 0..3u32 {
        let img = image::RgbImage::from_fn(96, 32, |x, y| {
            image::Rgb([
                ((x * 5 + i * 7) % 256) as u8,
                (y * 8) as u8,
                ((x ^ y) * 3 % 256) as u8,
            ])
        });
        img.save(frames.join(format!("{i:03}.png"))).unwrap();
        originals.push(img);
    }
    let yaml = |d: &str| {
        format!(
            "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [80, 0, 47.5, 0, 80, 15.5, 0, 0, 1]\n\
             distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  \
             data: [{d}]\n"
        )
    };
    let prepared = |name: &str, coefficients: &str| {
        let k = tmp.path().join(format!("{name}.yaml"));
        std::fs::write(&k, yaml(coefficients)).unwrap();
        let seq = folder_sequence(&frames, &k).unwrap();
        assert_eq!(
            seq.intrinsics,
            [80.0, 0.0, 47.5, 0.0, 80.0, 15.5, 0.0, 0.0, 1.0]
        );
        let out = tmp.path().join(name);
        let config = PrepareConfig {
            width: 96,
            height: 32,
            val_percent: 0,
            static_rule: monoba_data::prepare::StaticRule {
                min_image_change: 0.0,
                ..Default::default()
            },
            ..Default::default()
        };
        prepare(&[seq], &config, &out, &|| {}).unwrap();
        (0..3)
            .map(|i| {
                image::open(out.join(format!("lens/{i:010}.png")))
                    .unwrap()
                    .to_rgb8()
            })
            .collect::<Vec<_>>()
    };
    // Zero coefficients: the frames as they are.
    assert_eq!(prepared("plain", "0, 0, 0, 0, 0"), originals);
    // Barrel distortion: each frame as `calibration::undistort` gives it, not as it was.
    let coefficients = "-0.3, 0.08, 0.001, 0.002, 0";
    let calibration =
        parse_yaml_calibration(std::path::Path::new("k"), &yaml(coefficients)).unwrap();
    let d = calibration.distortion.expect("non-zero coefficients");
    let got = prepared("barrel", coefficients);
    for (g, o) in got.iter().zip(&originals) {
        assert_eq!(g, &undistort(o, &calibration.intrinsics, &d));
        assert_ne!(g, o);
    }
}

#[test]
fn a_prepare_that_failed_half_way_is_replaced_by_force() {
    use monoba_data::prepare::PARTIAL_MARKER;
    let tmp = tempfile::tempdir().unwrap();
    let frames = tmp.path().join("clip");
    std::fs::create_dir(&frames).unwrap();
    for i in 0..4u32 {
        let img = image::RgbImage::from_fn(48, 16, |x, y| {
            image::Rgb([((x * 9 + i * 11) % 256) as u8, (y * 15) as u8, 7])
        });
        img.save(frames.join(format!("{i:03}.png"))).unwrap();
    }
    let k = tmp.path().join("K.txt");
    std::fs::write(&k, "50 50 23.5 7.5\n").unwrap();
    let config = PrepareConfig {
        width: 48,
        height: 16,
        val_percent: 0,
        ..Default::default()
    };
    // The last frame is damaged after the folder was listed: prepare fails half-way.
    let seq = folder_sequence(&frames, &k).unwrap();
    std::fs::write(frames.join("003.png"), b"not a png").unwrap();
    let out = tmp.path().join("out");
    let err = prepare(&[seq], &config, &out, &|| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("003.png"), "{err}");
    assert!(out.join(PARTIAL_MARKER).is_file() && !out.join(MARKER_FILE).exists());
    // Without --force the half-written folder is kept, and the message says how to replace it.
    let seq = folder_sequence(&frames, &k).unwrap();
    let err = prepare(&[seq], &config, &out, &|| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("--force"), "{err}");
    // With --force it is replaced, and a finished output has no partial marker.
    std::fs::copy(frames.join("002.png"), frames.join("003.png")).unwrap();
    let seq = folder_sequence(&frames, &k).unwrap();
    let forced = PrepareConfig {
        force: true,
        ..config
    };
    prepare(&[seq], &forced, &out, &|| {}).unwrap();
    assert!(out.join(MARKER_FILE).is_file() && !out.join(PARTIAL_MARKER).exists());
}

/// A byte-order mark at the start of a snippet list (a Windows editor's) is not part of the
/// first sequence name.
#[test]
fn a_snippet_list_with_a_byte_order_mark_reads_its_first_sequence_by_name() {
    let snippets = monoba_data::prepare::parse_snippets(
        std::path::Path::new("train.txt"),
        "\u{feff}drive_a 0000000001 0000000002 0000000003\ndrive_b 4 5 6\n",
    )
    .unwrap();
    assert_eq!(snippets[0].sequence, "drive_a");
    assert_eq!(snippets[0].frames, vec![1, 2, 3]);
    assert_eq!(snippets[1].sequence, "drive_b");
}
