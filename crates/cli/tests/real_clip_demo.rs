//! `monoba demo --kitti-raw --drive` end to end on the real 78-frame KITTI clip in
//! `../shared/data`: the own-clip path a user takes with a drive they downloaded, with the
//! preset's whole budget, so that it must learn the clip's depth (below a constant depth by a
//! margin); and a clip without velodyne. Skips with a printed reason when `../shared/data` is
//! absent.

use std::path::Path;

mod common;
use common::{monoba, ok, s};

const DRIVE: &str = "2011_09_26_drive_0000_sync";

/// The abs_rel of a table row of the demo's result (`| label | step | abs_rel | ...`).
fn abs_rel_of(stdout: &str, label: &str) -> f64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with(&format!("| {label}")))
        .unwrap_or_else(|| panic!("no `{label}` row in:\n{stdout}"));
    line.split('|').nth(3).unwrap().trim().parse().unwrap()
}

#[test]
fn the_real_clip_demo_trains_scores_and_films_the_clip() {
    let Some(data) = monoba_testkit::shared_data_dir() else {
        eprintln!("SKIP: ../shared/data not found");
        return;
    };
    let raw = data.join("kitti_raw_sample");
    let dir = tempfile::tempdir().unwrap();
    let out = ok(monoba(&[
        "demo",
        "--kitti-raw",
        s(&raw),
        "--drive",
        DRIVE,
        "--out",
        s(dir.path()),
    ]));
    assert!(out.contains("78 with a velodyne scan, scored"), "{out}");
    assert!(
        out.contains("static frames found by the image change (no oxts)"),
        "{out}"
    );
    assert!(
        out.contains("Eigen protocol on the clip's 78 scanned frames"),
        "{out}"
    );
    // A constant depth on these 78 frames: the floor of issue 35 (0.335).
    let constant = abs_rel_of(&out, "constant depth");
    assert!(
        (constant - 0.335).abs() < 0.005,
        "constant depth {constant}\n{out}"
    );
    let (untrained, trained) = (abs_rel_of(&out, "untrained"), abs_rel_of(&out, "trained"));
    assert!(untrained > 0.2 && untrained < 0.6, "{out}");
    // A run that does not learn stays at the constant's score; the preset's seeds end well
    // below the bound (experiments/2026-12-24-own-clip-recipe.md).
    assert!(
        trained < 0.30 && trained < 0.9 * constant,
        "the own-clip preset must learn the clip's depth: {trained} against a constant's \
         {constant}\n{out}"
    );
    assert!(
        out.contains("abs_rel by depth, trained vs constant: < 5 m (16 %): "),
        "{out}"
    );
    let clip = dir.path().join(DRIVE);
    assert_eq!(
        std::fs::read_to_string(clip.join("scanned.txt"))
            .unwrap()
            .lines()
            .count(),
        78
    );
    if common::has_ffmpeg() {
        let video = clip.join("video/depth.mp4");
        let mut frames = monoba_data::video::VideoFrames::open(&video).unwrap();
        let mut n = 0;
        while frames.next_frame().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, 78, "one video frame per clip frame");
    } else {
        println!("skipped the depth video check: ffmpeg is not installed");
        assert!(out.contains("no depth video"), "{out}");
    }
}

fn link(from: &Path, to: &Path) {
    #[cfg(unix)]
    std::os::unix::fs::symlink(from, to).unwrap();
    #[cfg(not(unix))]
    std::fs::copy(from, to).unwrap();
}

#[test]
fn a_clip_without_velodyne_still_trains_and_a_wrong_drive_is_named() {
    let Some(data) = monoba_testkit::shared_data_dir() else {
        eprintln!("SKIP: ../shared/data not found");
        return;
    };
    let raw = data.join("kitti_raw_sample/2011_09_26");
    let dir = tempfile::tempdir().unwrap();
    // The clip's first 12 frames and its calibration, without the velodyne scans.
    let date = dir.path().join("root/2011_09_26");
    let images = date.join(DRIVE).join("image_02/data");
    std::fs::create_dir_all(&images).unwrap();
    for f in ["calib_cam_to_cam.txt", "calib_velo_to_cam.txt"] {
        link(&raw.join(f), &date.join(f));
    }
    for i in 0..12 {
        let name = format!("{i:010}.png");
        link(
            &raw.join(DRIVE).join("image_02/data").join(&name),
            &images.join(name),
        );
    }
    let root = dir.path().join("root");
    let out = ok(monoba(&[
        "demo",
        "--kitti-raw",
        s(&root),
        "--drive",
        DRIVE,
        "--steps",
        "2",
        "--out",
        s(&dir.path().join("out")),
    ]));
    assert!(out.contains("no metrics: no velodyne scans"), "{out}");
    assert!(out.contains("== result: no metrics"), "{out}");
    if common::has_ffmpeg() {
        assert!(dir
            .path()
            .join("out")
            .join(DRIVE)
            .join("video/depth.mp4")
            .is_file());
    }
    let wrong = monoba(&[
        "demo",
        "--kitti-raw",
        s(&root),
        "--drive",
        "2011_09_26_drive_0013_sync",
        "--out",
        s(&dir.path().join("out")),
    ])
    .output()
    .unwrap();
    assert!(!wrong.status.success());
    let err = String::from_utf8_lossy(&wrong.stderr);
    assert!(
        err.contains(
            "--drive 2011_09_26_drive_0013_sync: no <date>/2011_09_26_drive_0013_sync folder"
        ) && err.contains(&format!("drives found: {DRIVE}")),
        "{err}"
    );
}
