//! `monoba train`, `predict` and `eval` as a user runs them, on a tiny synthetic world:
//! `kill -9` during training then `--resume`, and the prediction outputs.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use monoba_train::checkpoint::{list, Checkpoint};
use monoba_train::log::{read, Record};

mod common;
use common::{latest_step, monoba, ok, s, tiny_world};

/// World (2 drives x 8 frames, 128x40) and its snippets at 48x16.
fn world(root: &Path) -> (PathBuf, PathBuf) {
    tiny_world(root)
}

fn train_args<'a>(prepared: &'a Path, run: &'a Path, steps: &'a str) -> Vec<&'a str> {
    vec![
        "train",
        "--data",
        s(prepared),
        "--run",
        s(run),
        "--width",
        "48",
        "--height",
        "16",
        "--channel-divisor",
        "8",
        "--batch-size",
        "2",
        "--max-steps",
        steps,
        "--checkpoint-every",
        "1",
        "--validate-every",
        "1000",
    ]
}

/// A world, its snippets and a run trained `steps` steps on them: `(world, run)`.
fn trained_run(root: &Path, steps: &str) -> (PathBuf, PathBuf) {
    let (world, prepared) = world(root);
    let run = root.join("run");
    ok(monoba(&train_args(&prepared, &run, steps)));
    (world, run)
}

/// `monoba predict --checkpoint RUN --input INPUT --out OUT` and any further flags.
fn predict_input(run: &Path, input: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = monoba(&[
        "predict",
        "--checkpoint",
        s(run),
        "--input",
        s(input),
        "--out",
        s(out),
    ]);
    c.args(extra);
    c
}

/// `monoba predict --checkpoint RUN --split SPLIT --kitti-raw ROOT --out OUT` and any
/// further flags.
fn predict_split(run: &Path, split: &Path, root: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = monoba(&[
        "predict",
        "--checkpoint",
        s(run),
        "--split",
        s(split),
        "--kitti-raw",
        s(root),
        "--out",
        s(out),
    ]);
    c.args(extra);
    c
}

/// `monoba export-gt --kitti-raw ROOT --split SPLIT --out GT`.
fn export_gt(root: &Path, split: &Path, gt: &Path) -> Command {
    monoba(&[
        "export-gt",
        "--kitti-raw",
        s(root),
        "--split",
        s(split),
        "--out",
        s(gt),
    ])
}

/// `frames/%010d.png` at 10 frames/s as a lossless (FFV1, RGB) video `video`, through the
/// ffmpeg video filter `filter`.
fn lossless_video(frames: &Path, filter: &str, video: &Path) {
    let status = Command::new("ffmpeg")
        .args(["-y", "-v", "error", "-framerate", "10", "-i"])
        .arg(frames.join("%010d.png"))
        .args(["-vf", filter, "-c:v", "ffv1", "-pix_fmt", "bgr0"])
        .arg(video)
        .status()
        .unwrap();
    assert!(status.success());
}

#[test]
fn kill_9_during_training_then_resume_loses_nothing_and_corrupts_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, prepared) = world(tmp.path());
    let run = tmp.path().join("run");
    // Three kills at different moments of a run that checkpoints every step.
    let mut resume = false;
    for (round, wait_for) in [3usize, 6, 9].into_iter().enumerate() {
        let mut args = train_args(&prepared, &run, "100000");
        if resume {
            args.push("--resume");
        }
        let mut child = monoba(&args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        while latest_step(&run) < wait_for {
            assert!(
                t0.elapsed() < Duration::from_secs(120),
                "round {round}: no progress"
            );
            assert!(
                child.try_wait().unwrap().is_none(),
                "round {round}: exited early"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        // The lock is this child's: the file names it.
        let lock = run.join("train.lock");
        let holder = || std::fs::read_to_string(&lock).unwrap().trim().to_string();
        assert_eq!(holder(), child.id().to_string(), "round {round}");
        // Mid-step, perhaps mid-checkpoint: SIGKILL, no chance to clean up.
        std::thread::sleep(Duration::from_millis(7 * round as u64));
        child.kill().unwrap();
        child.wait().unwrap();
        // The file stays behind naming the dead process; the kernel has dropped its lock,
        // so the next round's process takes it at once (it would exit refused otherwise).
        assert_eq!(holder(), child.id().to_string(), "round {round}");
        resume = true;
        // Every checkpoint under a real name is complete and verifies.
        let dirs = list(&run).unwrap();
        assert!(!dirs.is_empty());
        for d in &dirs {
            let c = Checkpoint::read(d, true).unwrap_or_else(|e| panic!("round {round}: {e}"));
            assert_eq!(
                d.file_name().unwrap().to_string_lossy(),
                format!("step-{:08}", c.state.step)
            );
        }
        let latest = Checkpoint::latest(&run, true).unwrap().unwrap();
        assert!(latest.state.step >= wait_for);
    }
    // Resume to a fixed budget: the run ends there, its log holds each step exactly once.
    let target = latest_step(&run) + 3;
    let target_s = target.to_string();
    let mut args = train_args(&prepared, &run, &target_s);
    args.push("--resume");
    let out = ok(monoba(&args));
    assert!(out.contains(&format!("trained {target} steps")), "{out}");
    let steps: Vec<usize> = read(&run.join("log.jsonl"))
        .unwrap()
        .into_iter()
        .filter_map(|r| match r {
            Record::Step(s) => Some(s.step),
            _ => None,
        })
        .collect();
    assert_eq!(steps, (1..=target).collect::<Vec<_>>());
    assert!(run.join("curves.png").is_file());
    // A flag that would change the saved run is refused by name, and the run is left as it is.
    let mut args = train_args(&prepared, &run, &target_s);
    args.extend(["--resume", "--learning-rate", "0.5"]);
    let out = monoba(&args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {err}");
    assert!(err.contains("schedule.learning_rate"), "{err}");
    assert_eq!(latest_step(&run), target);
}

#[test]
fn predict_writes_colour_maps_depth_point_clouds_and_an_evaluable_stack() {
    let tmp = tempfile::tempdir().unwrap();
    let (world, run) = trained_run(tmp.path(), "2");
    let split = world.join("splits/test_files.txt");
    let n_frames = std::fs::read_to_string(&split).unwrap().lines().count();
    let pred = tmp.path().join("pred");
    ok(predict_split(&run, &split, &world, &pred, &[]));
    let pngs = std::fs::read_dir(&pred)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with("_disp.png")
        })
        .count();
    assert_eq!(pngs, n_frames);
    let img = image::open(
        std::fs::read_dir(&pred)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.to_string_lossy().ends_with("_disp.png"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(
        (img.width(), img.height()),
        (128, 40),
        "PNG at the input image's size"
    );
    let depth: ndarray::Array2<f32> = ndarray_npy::read_npy(
        std::fs::read_dir(&pred)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.to_string_lossy().ends_with("_depth.npy"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(depth.dim(), (40, 128));
    assert!(depth.iter().all(|d| d.is_finite() && *d > 0.0));
    // The stack evaluates against ground truth exported from the world's lidar.
    let gt = tmp.path().join("gt.npz");
    ok(export_gt(&world, &split, &gt));
    let table = ok(monoba(&[
        "eval",
        "--gt",
        s(&gt),
        "--pred",
        s(&pred.join("disparities.npy")),
    ]));
    assert!(table.contains("abs_rel"), "{table}");
    // A point cloud with the camera's projection; a folder input; a missing input.
    let image =
        std::fs::read_dir(world.join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .next()
            .unwrap();
    let k = tmp.path().join("k.txt");
    std::fs::write(&k, "60 60 63.5 19.5\n").unwrap();
    let cloud = tmp.path().join("cloud");
    let out = ok(predict_input(
        &run,
        &image,
        &cloud,
        &["--ply", "--intrinsics", s(&k)],
    ));
    assert!(out.contains(&format!("{} points", 128 * 40)), "{out}");
    // Metric depth from the camera height: scaled depths and their scales, or, when the
    // barely trained network sees no road, an error naming the frame.
    let metric = tmp.path().join("metric");
    let out = predict_input(
        &run,
        &image,
        &metric,
        &["--camera-height", "1.65", "--intrinsics", s(&k)],
    )
    .output()
    .unwrap();
    if out.status.success() {
        let scales = std::fs::read_to_string(metric.join("scales.txt")).unwrap();
        let scale: f64 = scales
            .lines()
            .nth(1)
            .unwrap()
            .split(' ')
            .nth(1)
            .unwrap()
            .parse()
            .unwrap();
        assert!(scale.is_finite() && scale > 0.0, "{scales}");
        let depths: ndarray::Array3<f32> =
            ndarray_npy::read_npy(metric.join("depths.npy")).unwrap();
        assert_eq!(depths.dim().0, 1);
    } else {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("camera height") && err.contains(".png"),
            "{err}"
        );
    }
    for (extra, expected) in [
        (
            vec!["--camera-height", "0", "--intrinsics", s(&k)],
            "--camera-height 0",
        ),
        (vec!["--camera-height", "1.65"], "--intrinsics"),
        (
            vec![
                "--camera-height",
                "1.65",
                "--intrinsics",
                s(&k),
                "--scale",
                "2",
            ],
            "--scale",
        ),
    ] {
        let out = predict_input(&run, &image, &metric, &extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(expected),
            "{extra:?}: {err}"
        );
    }
    let bad = predict_input(&run, &tmp.path().join("nope.png"), &cloud, &[])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("nope.png"));
}

#[test]
fn predict_reads_a_video_frame_by_frame_like_its_extracted_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let (world, run) = trained_run(tmp.path(), "1");
    let frames = world.join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data");
    let video = tmp.path().join("drive.mkv");
    // Without ffmpeg on PATH: a clear error naming the video and what to do.
    std::fs::write(&video, b"not yet a video").unwrap();
    let none = tmp.path().join("none");
    let out = predict_input(&run, &video, &none, &[])
        .env("PATH", tmp.path().join("empty-path"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("drive.mkv") && err.contains("ffmpeg"), "{err}");
    if !common::has_ffmpeg() {
        println!("SKIP video decoding: no `ffmpeg` on PATH (.ci/run installs it)");
        return;
    }
    // A corrupt video: ffmpeg's complaint, naming the file.
    let out = predict_input(&run, &video, &none, &[]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("could not decode"));
    // The drive's frames as a lossless video (FFV1, RGB): its predictions equal the frames'.
    lossless_video(&frames, "null", &video);
    let n = std::fs::read_dir(&frames).unwrap().count();
    let from_video = tmp.path().join("from_video");
    let from_frames = tmp.path().join("from_frames");
    let said = ok(predict_input(&run, &video, &from_video, &["--batch", "3"]));
    assert!(said.contains(&format!("predicted {n} images")), "{said}");
    assert!(from_video.join("drive_000000_disp.png").is_file());
    assert!(from_video
        .join(format!("drive_{:06}_depth.npy", n - 1))
        .is_file());
    ok(predict_input(&run, &frames, &from_frames, &[]));
    let a: ndarray::Array3<f32> =
        ndarray_npy::read_npy(from_video.join("disparities.npy")).unwrap();
    let b: ndarray::Array3<f32> =
        ndarray_npy::read_npy(from_frames.join("disparities.npy")).unwrap();
    assert_eq!(a.dim().0, n);
    assert_eq!(a, b, "video frames decode to the same pixels as the PNGs");
    // The depth video: every frame beside its depth, at the input's size and rate.
    assert!(
        said.contains(&format!("a depth video of {n} frames")),
        "{said}"
    );
    let written = from_video.join("drive_depth.mp4");
    let mut depth_video = monoba_data::video::VideoFrames::open(&written).unwrap();
    let first_input = image::open(frames.join("0000000000.png"))
        .unwrap()
        .to_rgb8();
    let mut count = 0;
    while let Some(frame) = depth_video.next_frame().unwrap() {
        assert_eq!(frame.dimensions(), (256, 40));
        if count == 0 {
            // H.264 is lossy: the left half is the input frame up to its coding error.
            let diff: f64 = first_input
                .pixels()
                .zip(
                    image::imageops::crop_imm(&frame, 0, 0, 128, 40)
                        .to_image()
                        .pixels(),
                )
                .map(|(a, b)| {
                    (0..3)
                        .map(|c| (a.0[c] as f64 - b.0[c] as f64).abs())
                        .sum::<f64>()
                })
                .sum::<f64>()
                / (128.0 * 40.0 * 3.0);
            assert!(
                diff < 12.0,
                "the left half differs from the input by {diff}"
            );
        }
        count += 1;
    }
    assert_eq!(count, n);
    assert_eq!(
        monoba_data::video::frame_rate(&written).unwrap(),
        "10/1",
        "the input's rate"
    );
    let leftovers: Vec<_> = std::fs::read_dir(&from_video)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".partial"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let off = tmp.path().join("no_video");
    ok(predict_input(
        &run,
        &video,
        &off,
        &["--depth-video", "false"],
    ));
    assert!(!off.join("drive_depth.mp4").exists());
}

#[test]
fn objective_weights_are_flags_and_bad_ones_are_named_before_anything_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let missing = tmp.path().join("no-such-data");
    for (flag, name) in [
        ("--depth-consistency-weight=-1", "depth consistency weight"),
        ("--smoothness-weight=NaN", "smoothness weight"),
        // A negative value after a space is a value too, refused by its meaning.
        ("--learning-rate -1", "learning rate"),
        (
            "--depth-consistency-weight -0.5",
            "depth consistency weight",
        ),
    ] {
        let out = monoba(&["train", "--data", s(&missing), "--run", s(&run)])
            .args(flag.split(' '))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flag} was accepted");
        assert!(
            err.contains(name),
            "{flag}: the error does not name it:\n{err}"
        );
        assert!(
            !err.contains("no-such-data"),
            "{flag}: data was read first:\n{err}"
        );
        assert!(!run.exists(), "{flag}: the run folder was created");
    }
}

#[test]
fn bad_flags_are_refused_before_any_work_naming_the_flag() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let demo_out = root.join("demo");
    let out = root.join("out");
    let run = root.join("run");
    // `predict` on a checkpoint and input that are never read, then `extra`.
    let predict = |extra: &[&'static str]| -> Vec<&str> {
        let mut args = vec![
            "predict",
            "--checkpoint",
            "x",
            "--input",
            "y",
            "--out",
            s(&out),
        ];
        args.extend_from_slice(extra);
        args
    };
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["demo", "--out", s(&demo_out), "--steps", "0"],
            "max steps",
        ),
        (
            vec!["demo", "--out", s(&demo_out), "--width", "100"],
            "multiples of 8",
        ),
        (predict(&["--batch", "0"]), "--batch 0"),
        (predict(&["--scale", "0"]), "--scale"),
        (predict(&["--scale=-2"]), "--scale -2"),
        (predict(&["--scale", "NaN"]), "--scale NaN"),
        (predict(&["--frame-rate", "0"]), "--frame-rate 0"),
        (predict(&["--frame-rate", "-10"]), "--frame-rate -10"),
        (
            vec![
                "train",
                "--data",
                "d",
                "--run",
                s(&run),
                "--eval-split",
                "split.txt",
            ],
            "--eval-kitti-raw",
        ),
        (
            vec![
                "train",
                "--data",
                "d",
                "--run",
                s(&run),
                "--step-threads",
                "100000",
            ],
            "--step-threads",
        ),
        (
            vec![
                "train",
                "--data",
                "d",
                "--run",
                s(&run),
                "--eval-kitti-raw",
                "k",
                "--eval-split",
                "s",
                "--eval-gt",
                "g",
                "--eval-stride",
                "0",
            ],
            "--eval-stride 0",
        ),
    ];
    for (args, expected) in cases {
        let t0 = Instant::now();
        let result = monoba(&args).output().unwrap();
        let err = String::from_utf8_lossy(&result.stderr);
        assert!(!result.status.success(), "{args:?} was accepted");
        assert!(err.contains(expected), "{args:?}: {err}");
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{args:?} did work first"
        );
    }
    assert!(
        !demo_out.join("synth").exists(),
        "the demo synthesised before refusing"
    );
    assert!(!run.join("checkpoints").exists());
}

#[test]
fn odometry_writes_a_trajectory_that_every_pose_protocol_reads() {
    use monoba_eval::pose::{
        chain_pairwise, format_tum, read_kitti_poses, read_pose_npy, read_tum, snippet_files,
    };
    let tmp = tempfile::tempdir().unwrap();
    let (world, run) = trained_run(tmp.path(), "1");
    let drive = "2011_09_26_drive_0001_sync";
    let frames = world.join("2011_09_26").join(drive).join("image_02/data");
    let truth = world.join("truth").join(drive).join("poses_cam2.txt");
    let out = tmp.path().join("odo");
    let (traj, tum, pairwise, snippets) = (
        out.join("traj.txt"),
        out.join("traj_tum.txt"),
        out.join("pairwise.npy"),
        out.join("snippets"),
    );
    let said = ok(monoba(&[
        "odometry",
        "--checkpoint",
        s(&run),
        "--input",
        s(&frames),
        "--out",
        s(&traj),
        "--tum",
        s(&tum),
        "--pairwise",
        s(&pairwise),
        "--snippets",
        s(&snippets),
        "--batch",
        "3",
    ]));
    assert!(said.contains("odometry of 8 frames"), "{said}");
    // One pose per frame, the first camera the world; the pairwise motions chain into it.
    let poses = read_kitti_poses(&traj).unwrap();
    assert_eq!(poses.len(), 8);
    assert!((poses[0] - nalgebra::Matrix4::identity()).abs().max() < 1e-12);
    let motions = read_pose_npy(&pairwise).unwrap();
    assert_eq!(motions.len(), 7);
    for (a, b) in chain_pairwise(&motions).unwrap().iter().zip(&poses) {
        assert!((a - b).abs().max() < 1e-9, "{a} against {b}");
    }
    // Batches of 3 pairs give the motions of batches of 1 (the last frame carries over).
    let one = tmp.path().join("one.txt");
    ok(monoba(&[
        "odometry",
        "--checkpoint",
        s(&run),
        "--input",
        s(&frames),
        "--out",
        s(&one),
        "--batch",
        "1",
    ]));
    for (a, b) in read_kitti_poses(&one).unwrap().iter().zip(&poses) {
        assert!((a - b).abs().max() < 1e-4, "{a} against {b}");
    }
    let tum_poses = read_tum(&tum).unwrap();
    assert_eq!(tum_poses.len(), 8);
    assert!((tum_poses[7].timestamp - 0.7).abs() < 1e-9);
    let snippet_names: Vec<_> = std::fs::read_dir(&snippets).unwrap().collect();
    assert_eq!(snippet_names.len(), 4, "8 frames: 4 windows of 5");
    // Every protocol of eval-pose reads what odometry wrote.
    for (pred, protocol) in [(&traj, "sfmlearner"), (&pairwise, "monodepth2")] {
        let said = ok(monoba(&[
            "eval-pose",
            "--gt",
            s(&truth),
            "--pred",
            s(pred),
            "--protocol",
            protocol,
        ]));
        assert!(said.contains("ATE"), "{said}");
    }
    let gt_snippets = tmp.path().join("gt_snippets");
    std::fs::create_dir_all(&gt_snippets).unwrap();
    let truth_poses = read_kitti_poses(&truth).unwrap();
    let times: Vec<f64> = (0..8).map(|i| i as f64 / 10.0).collect();
    for (first, p) in snippet_files(&truth_poses, &times).unwrap() {
        std::fs::write(gt_snippets.join(format!("{first:06}.txt")), format_tum(&p)).unwrap();
    }
    let said = ok(monoba(&[
        "eval-pose",
        "--gt",
        s(&gt_snippets),
        "--pred",
        s(&snippets),
        "--snippets",
    ]));
    assert!(said.contains("over 4 snippets"), "{said}");
    // Output into a pipe already closed (`| head -0`) ends the process quietly, not a panic.
    let mut child = monoba(&["eval-pose", "--gt", s(&truth), "--pred", s(&traj)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let closed = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&closed.stderr);
    assert!(!err.contains("panicked"), "{err}");

    // A split with a gap is refused, naming the line; so are a bad rate and a short times file.
    let split = tmp.path().join("gap.txt");
    std::fs::write(
        &split,
        format!("2011_09_26/{drive} 0000000000 l\n2011_09_26/{drive} 0000000001 l\n2011_09_26/{drive} 0000000003 l\n"),
    )
    .unwrap();
    let times_file = tmp.path().join("times.txt");
    std::fs::write(&times_file, "0.0\n0.1\n").unwrap();
    let garbled = tmp.path().join("garbled_times.txt");
    std::fs::write(&garbled, "0.0\n0.1\nsoon\n").unwrap();
    let backwards = tmp.path().join("backwards_times.txt");
    std::fs::write(&backwards, "0.0\n0.2\n0.1\n").unwrap();
    for (extra, expected) in [
        (
            vec!["--split", s(&split), "--kitti-raw", s(&world)],
            "line 3",
        ),
        (vec!["--input", s(&frames), "--fps", "0"], "--fps 0"),
        (
            vec!["--input", s(&frames), "--times", s(&times_file)],
            "2 times for 8 frames",
        ),
        (
            vec!["--input", s(&frames), "--times", s(&garbled)],
            "garbled_times.txt:3: \"soon\"",
        ),
        (
            vec!["--input", s(&frames), "--times", s(&backwards)],
            "backwards_times.txt:3: time 0.1 does not come after 0.2",
        ),
    ] {
        let mut c = monoba(&["odometry", "--checkpoint", s(&run), "--out", s(&one)]);
        c.args(&extra);
        let out = c.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{extra:?} was accepted");
        assert!(err.contains(expected), "{extra:?}: {err}");
    }
}

#[test]
fn the_ground_plane_of_the_worlds_true_depth_gives_its_camera_height() {
    use monoba_eval::ground::{fit_ground, GroundOptions, KITTI_CAMERA_HEIGHT};
    use monoba_eval::map::{Depth, Map};
    let tmp = tempfile::tempdir().unwrap();
    let (world, _) = world(tmp.path());
    let calib =
        monoba_kitti::calib::CalibFile::read(&world.join("2011_09_26/calib_cam_to_cam.txt"))
            .unwrap();
    let p = calib.matrix3x4("P_rect_02").unwrap();
    let k = [p[(0, 0)], p[(1, 1)], p[(0, 2)], p[(1, 2)]];
    let depth_dir = world.join("truth/2011_09_26_drive_0001_sync/depth");
    let mut heights = Vec::new();
    for entry in std::fs::read_dir(&depth_dir).unwrap() {
        let arr: ndarray::Array2<f32> = ndarray_npy::read_npy(entry.unwrap().path()).unwrap();
        let (h, w) = arr.dim();
        let depth = Map::<Depth>::new(h, w, arr.into_raw_vec_and_offset().0);
        // The world's camera rides 1.65 m above the road, as KITTI's does.
        for scale in [1.0f32, 0.1] {
            let scaled = Map::<Depth>::new(h, w, depth.data.iter().map(|d| d * scale).collect());
            let fit = fit_ground(&scaled, k, &GroundOptions::default()).unwrap();
            heights.push(fit.height / scale as f64);
        }
    }
    assert!(heights.len() >= 8);
    for h in &heights {
        assert!(
            (h / KITTI_CAMERA_HEIGHT - 1.0).abs() < 0.04,
            "fitted camera heights {heights:?}"
        );
    }
}

#[test]
fn a_video_prepares_into_the_snippets_of_its_frame_folder() {
    if !common::has_ffmpeg() {
        println!("SKIP video preparation: no `ffmpeg` on PATH (.ci/run installs it)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (world, _) = world(tmp.path());
    let frames = world.join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data");
    let k = tmp.path().join("k.txt");
    std::fs::write(&k, "60 60 63.5 19.5\n").unwrap();
    let encode = |name: &str, filter: &str| {
        let video = tmp.path().join(name);
        lossless_video(&frames, filter, &video);
        video
    };
    // Lossless, so the video's frames are the folder's pixels.
    let video = encode("drive.mkv", "null");
    let prepare = |input: &[&str], out: &Path, extra: &[&str]| {
        let mut c = monoba(&[
            "prepare",
            "--out",
            s(out),
            "--width",
            "48",
            "--height",
            "16",
        ]);
        c.args(input).args(["--val-percent", "0"]).args(extra);
        c
    };
    let from_frames = tmp.path().join("from_frames");
    let from_video = tmp.path().join("from_video");
    ok(prepare(
        &["--frames", s(&frames), "--intrinsics", s(&k)],
        &from_frames,
        &[],
    ));
    let said = ok(prepare(
        &["--video", s(&video), "--intrinsics", s(&k)],
        &from_video,
        &[],
    ));
    assert!(
        said.contains("8 frames decoded; frame step 1 (from the motion)"),
        "{said}"
    );
    let snippets = |dir: &Path| std::fs::read_to_string(dir.join("train.txt")).unwrap();
    let (a, b) = (snippets(&from_frames), snippets(&from_video));
    assert_eq!(a.lines().count(), b.lines().count(), "{a}\n{b}");
    assert!(!a.is_empty());
    let read_k = |dir: &Path, seq: &str| {
        std::fs::read_to_string(dir.join(seq).join("intrinsics.txt")).unwrap()
    };
    assert_eq!(read_k(&from_frames, "data"), read_k(&from_video, "drive"));
    for i in 0..8 {
        let name = format!("{i:010}.png");
        let x = image::open(from_frames.join("data").join(&name))
            .unwrap()
            .to_rgb8();
        let y = image::open(from_video.join("drive").join(&name))
            .unwrap()
            .to_rgb8();
        assert_eq!(x, y, "frame {i}");
    }
    assert!(
        !tmp.path().join(".from_video.video-frames").exists(),
        "staging removed"
    );
    // Each frame three times (a 30 fps video of a 10 Hz drive): a larger step is chosen;
    // --frame-step overrides it.
    let slow = encode("slow.mkv", "fps=30");
    let out = tmp.path().join("slow");
    let said = ok(prepare(
        &["--video", s(&slow), "--intrinsics", s(&k)],
        &out,
        &[],
    ));
    let step: usize = said
        .split("frame step ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(step > 1, "{said}");
    let said = ok(prepare(
        &["--video", s(&slow), "--intrinsics", s(&k)],
        &out,
        &["--frame-step", "3", "--force"],
    ));
    assert!(said.contains("frame step 3 (--frame-step)"), "{said}");
    // An approximate camera is said to be one; bad flags are refused before decoding.
    let said = ok(prepare(
        &["--video", s(&video), "--horizontal-fov", "90"],
        &out,
        &["--force"],
    ));
    assert!(said.contains("warning: intrinsics approximated"), "{said}");
    for (extra, expected) in [
        (
            vec![
                "--video",
                s(&video),
                "--intrinsics",
                s(&k),
                "--frame-step",
                "0",
            ],
            "--frame-step 0",
        ),
        (
            vec!["--video", s(&video), "--horizontal-fov", "200"],
            "--horizontal-fov 200",
        ),
    ] {
        let out = prepare(&extra, &tmp.path().join("bad"), &[])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(expected),
            "{extra:?}: {err}"
        );
    }
}

#[test]
fn cityscapes_prepares_as_sfmlearner_does_frames_two_apart_and_the_bonnet_cut_off() {
    let tmp = tempfile::tempdir().unwrap();
    let (world, _) = world(tmp.path());
    let frames = world.join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data");
    // A Cityscapes-layout tree of one city and sequence, from the world's frames.
    let root = tmp.path().join("cityscapes");
    let images = root.join("leftImg8bit_sequence/train/aachen");
    let cameras = root.join("camera/train/aachen");
    std::fs::create_dir_all(&images).unwrap();
    std::fs::create_dir_all(&cameras).unwrap();
    for i in 0..8 {
        std::fs::copy(
            frames.join(format!("{i:010}.png")),
            images.join(format!("aachen_000001_{i:06}_leftImg8bit.png")),
        )
        .unwrap();
    }
    let camera = cameras.join("aachen_000001_000019_camera.json");
    std::fs::write(
        &camera,
        r#"{"extrinsic": {"baseline": 0.21}, "intrinsic": {"fx": 100.0, "fy": 90.0, "u0": 63.5, "v0": 19.5}}"#,
    )
    .unwrap();
    let out = tmp.path().join("cs_prepared");
    let prepare = |out: &Path| {
        monoba(&[
            "prepare",
            "--cityscapes",
            s(&root),
            "--out",
            s(out),
            "--width",
            "48",
            "--height",
            "16",
            "--val-percent",
            "0",
        ])
    };
    let said = ok(prepare(&out));
    assert!(said.contains("prepared 2 sequences"), "{said}");
    // Frames two apart: even and odd frames are one sequence each, 4 frames, 2 snippets each.
    assert_eq!(
        std::fs::read_to_string(out.join("train.txt"))
            .unwrap()
            .lines()
            .count(),
        4
    );
    let even = out.join("aachen_000001_0");
    // Resized to 48 x round(16 / 0.75) = 21 rows, the top 16 kept: the intrinsics of the
    // resized frame (pixel centres at integers), the crop changing none of them.
    let k: Vec<f64> = std::fs::read_to_string(even.join("intrinsics.txt"))
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    let (sx, sy) = (48.0 / 128.0, 21.0 / 40.0);
    let expected = [
        100.0 * sx,
        0.0,
        sx * 64.0 - 0.5,
        0.0,
        90.0 * sy,
        sy * 20.0 - 0.5,
        0.0,
        0.0,
        1.0,
    ];
    for (a, b) in k.iter().zip(expected) {
        assert!((a - b).abs() < 1e-6, "{k:?} against {expected:?}");
    }
    let frame = image::open(even.join("0000000001.png")).unwrap().to_rgb8();
    let source = image::open(frames.join("0000000002.png"))
        .unwrap()
        .to_rgb8();
    let resized = image::imageops::resize(&source, 48, 21, image::imageops::FilterType::Triangle);
    assert_eq!(
        frame,
        image::imageops::crop_imm(&resized, 0, 0, 48, 16).to_image()
    );
    // A sequence without its camera file, or a stray name, is an error naming it.
    std::fs::remove_file(&camera).unwrap();
    let out = prepare(&tmp.path().join("no_camera")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("aachen_000001_*_camera.json"),
        "{err}"
    );
    std::fs::write(&camera, r#"{"intrinsic": {"fx": 100.0}}"#).unwrap();
    let out = prepare(&tmp.path().join("bad_camera")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("intrinsic.fy"),
        "{err}"
    );
    // A file in a city folder that is not a Cityscapes frame name is named, not skipped.
    std::fs::write(
        &camera,
        r#"{"intrinsic": {"fx": 100.0, "fy": 90.0, "u0": 63.5, "v0": 19.5}}"#,
    )
    .unwrap();
    let stray = images.join("aachen_01_leftImg8bit.png");
    std::fs::copy(frames.join("0000000000.png"), &stray).unwrap();
    let out = prepare(&tmp.path().join("stray")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("aachen_01_leftImg8bit.png"),
        "{err}"
    );
}

/// Why ONNX Runtime cannot run here, if it cannot (the ONNX checks skip, saying so).
fn onnx_runtime_missing() -> Option<String> {
    common::python_missing("onnxruntime, numpy")
}

#[test]
fn export_writes_onnx_models_that_onnx_runtime_runs_as_monoba_predicts() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, run) = trained_run(tmp.path(), "2");
    let (depth, pose) = (
        tmp.path().join("out/depth.onnx"),
        tmp.path().join("out/pose.onnx"),
    );
    let out = ok(monoba(&[
        "export",
        "--checkpoint",
        s(&run),
        "--onnx",
        s(&depth),
        "--pose-onnx",
        s(&pose),
    ]));
    assert!(out.contains("image [batch, 3, 16, 48]"), "{out}");
    assert!(depth.is_file() && pose.is_file());
    // Bad flags are named; a failed export leaves the earlier file in place.
    let before = std::fs::read(&depth).unwrap();
    let err = monoba(&[
        "export",
        "--checkpoint",
        s(&run),
        "--onnx",
        s(&depth),
        "--height",
        "0",
    ])
    .output()
    .unwrap();
    assert!(!err.status.success());
    assert!(String::from_utf8_lossy(&err.stderr).contains("--height 0"));
    let err = monoba(&["export", "--checkpoint", s(&run)])
        .output()
        .unwrap();
    assert!(!err.status.success(), "an export of nothing is refused");
    assert_eq!(std::fs::read(&depth).unwrap(), before);

    if let Some(why) = onnx_runtime_missing() {
        println!("skipped the ONNX Runtime comparison: {why}");
        return;
    }
    // One image at the network's input size, through monoba's predictor and through ONNX.
    let mut rng = monoba_testkit::SplitMix64(3);
    let image = image::RgbImage::from_fn(48, 16, |_, _| {
        image::Rgb([0, 1, 2].map(|_| (rng.next_u64() % 256) as u8))
    });
    let checkpoint = Checkpoint::resolve(&run, false).unwrap();
    let predictor = monoba_train::infer::DepthPredictor::from_checkpoint(
        &checkpoint,
        &burn::tensor::Device::flex(),
    )
    .unwrap();
    let want = predictor
        .inverse_depth(std::slice::from_ref(&image), 1)
        .remove(0);
    let input: Vec<u8> = (0..3)
        .flat_map(|c| image.pixels().map(move |p| p.0[c] as f32 / 255.0))
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let input_file = tmp.path().join("image.f32");
    std::fs::write(&input_file, input).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/onnx_run.py");
    let ran = Command::new("python3")
        .arg(script)
        .arg(&depth)
        .arg(tmp.path())
        .arg(format!("image={}:1x3x16x48", input_file.display()))
        .output()
        .unwrap();
    assert!(
        ran.status.success(),
        "{}",
        String::from_utf8_lossy(&ran.stderr)
    );
    let shape = std::fs::read_to_string(tmp.path().join("inverse_depth.shape")).unwrap();
    assert_eq!(
        shape, "1x1x32x96",
        "super-resolution output at 2x the input"
    );
    let got: Vec<f32> = std::fs::read(tmp.path().join("inverse_depth.f32"))
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let want = &want.data;
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    let diff = got
        .iter()
        .zip(want)
        .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    println!("ONNX Runtime against monoba predict: max difference {diff:.2e} (scale {scale})");
    assert!(diff <= 1e-4 * scale, "ONNX differs from monoba by {diff}");
}

#[test]
fn scale_from_oxts_scales_each_drives_depth_by_its_motion() {
    let tmp = tempfile::tempdir().unwrap();
    let (world, run) = trained_run(tmp.path(), "2");
    let split = world.join("splits/test_files.txt");
    let n_frames = std::fs::read_to_string(&split).unwrap().lines().count();
    let out = tmp.path().join("oxts");
    ok(predict_split(
        &run,
        &split,
        &world,
        &out,
        &["--scale-from-oxts", "--png", "false"],
    ));
    // One scale per drive and camera, from every frame of the drive in the split.
    let scales = std::fs::read_to_string(out.join("scales.txt")).unwrap();
    let rows: Vec<Vec<&str>> = scales
        .lines()
        .skip(1)
        .map(|l| l.split(' ').collect())
        .collect();
    assert_eq!(rows.len(), 1, "the test split is one drive: {scales}");
    let scale: f32 = rows[0][2].parse().unwrap();
    assert!(scale.is_finite() && scale > 0.0, "{scales}");
    assert_eq!(rows[0][4], n_frames.to_string(), "{scales}");
    // The metric depths are the relative depths (1 / normalised inverse depth) times it.
    let disp: ndarray::Array3<f32> = ndarray_npy::read_npy(out.join("disparities.npy")).unwrap();
    let depths: ndarray::Array3<f32> = ndarray_npy::read_npy(out.join("depths.npy")).unwrap();
    assert_eq!(depths.dim(), disp.dim());
    assert_eq!(depths.dim().0, n_frames);
    for (d, inv) in depths.iter().zip(disp.iter()) {
        assert!(
            (d * inv / scale - 1.0).abs() < 1e-4,
            "depth {d}, inverse depth {inv}"
        );
    }
    // `eval` scores them as metric depth; `camera-height` and `metric` spell `none`.
    let gt = tmp.path().join("gt.npz");
    ok(export_gt(&world, &split, &gt));
    let depths_npy = out.join("depths.npy");
    let eval = |scaling: &str| {
        ok(monoba(&[
            "eval",
            "--gt",
            s(&gt),
            "--pred",
            s(&depths_npy),
            "--pred-kind",
            "depth",
            "--scaling",
            scaling,
        ]))
    };
    let none = eval("none");
    assert!(none.contains("abs_rel"), "{none}");
    assert_eq!(eval("camera-height"), none);
    assert_eq!(eval("metric"), none);
    // A drive whose oxts are missing is named; the flag needs a split.
    let broken = tmp.path().join("broken");
    copy_dir(&world, &broken);
    let first_line = std::fs::read_to_string(&split).unwrap();
    let mut first = first_line.lines().next().unwrap().split(' ');
    let (drive, frame) = (first.next().unwrap(), first.next().unwrap());
    let packet = broken.join(drive).join(format!("oxts/data/{frame}.txt"));
    std::fs::remove_file(&packet).unwrap();
    let err = predict_split(&run, &split, &broken, &out, &["--scale-from-oxts"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&err.stderr);
    assert!(!err.status.success(), "a missing oxts packet was accepted");
    assert!(text.contains(&format!("{frame}.txt")), "{text}");
    let err = predict_input(&run, &world, &out, &["--scale-from-oxts"])
        .output()
        .unwrap();
    assert!(!err.status.success());
    assert!(String::from_utf8_lossy(&err.stderr).contains("--split"));
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn a_frame_that_turns_unreadable_mid_run_stops_training_with_a_checkpoint_to_resume_from() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, prepared) = world(tmp.path());
    let run = tmp.path().join("run");
    // A training frame that no validation snippet reads, cut short on disk. With no frame
    // cache every batch reads its frames from disk, so the first batch that draws it fails.
    let train = std::fs::read_to_string(prepared.join("train.txt")).unwrap();
    let val = std::fs::read_to_string(prepared.join("val.txt")).unwrap();
    let (seq, frame) = train
        .lines()
        .flat_map(|l| {
            let mut f = l.split_whitespace();
            let seq = f.next().unwrap().to_string();
            f.map(move |id| (seq.clone(), id.to_string()))
        })
        .find(|(seq, id)| {
            !val.lines()
                .any(|l| l.starts_with(seq.as_str()) && l.contains(id.as_str()))
        })
        .expect("a frame only training reads");
    let png = prepared.join(&seq).join(format!("{frame}.png"));
    let good = std::fs::read(&png).unwrap();
    std::fs::write(&png, &good[..good.len() / 3]).unwrap();
    let args = |resume: bool| {
        let mut a = train_args(&prepared, &run, "40");
        let at = a.iter().position(|f| *f == "--checkpoint-every").unwrap();
        a[at + 1] = "1000";
        a.extend(["--set", "system.cache_mib=0"]);
        if resume {
            a.push("--resume");
        }
        a
    };
    let out = monoba(&args(false)).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("{frame}.png")),
        "names the frame: {err}"
    );
    let step = latest_step(&run);
    assert!(
        step > 0,
        "the steps before the bad batch are checkpointed: {err}"
    );
    assert!(
        err.contains(&format!("the model of step {step} is saved in")) && err.contains("--resume"),
        "{err}"
    );
    // The frame fixed, `--resume` continues from that checkpoint to the end.
    std::fs::write(&png, &good).unwrap();
    let said = ok(monoba(&args(true)));
    assert!(
        said.contains(&format!("step-{step:08}")),
        "resumed from it: {said}"
    );
    assert_eq!(latest_step(&run), 40);
}

#[test]
fn resume_refuses_a_budget_behind_the_run_and_other_data() {
    let tmp = tempfile::tempdir().unwrap();
    let (world, prepared) = world(tmp.path());
    let run = tmp.path().join("run");
    ok(monoba(&train_args(&prepared, &run, "6")));
    let saved = std::fs::read_to_string(run.join("config.json")).unwrap();
    let mut behind = train_args(&prepared, &run, "3");
    behind.push("--resume");
    let out = monoba(&behind).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--max-steps") && err.contains("at step 6 already"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(run.join("config.json")).unwrap(),
        saved
    );
    // The same world prepared with another split: other snippets, another epoch.
    let other = tmp.path().join("other");
    ok(monoba(&[
        "prepare",
        "--kitti-raw",
        s(&world),
        "--out",
        s(&other),
        "--width",
        "48",
        "--height",
        "16",
        "--val-percent",
        "50",
    ]));
    let mut moved = train_args(&other, &run, "8");
    moved.push("--resume");
    let out = monoba(&moved).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("train.txt") && err.contains("--resume takes the run's own --data"),
        "{err}"
    );
    assert_eq!(latest_step(&run), 6, "nothing was trained");
    // The run's own data resumes.
    let mut own = train_args(&prepared, &run, "8");
    own.push("--resume");
    ok(monoba(&own));
    assert_eq!(latest_step(&run), 8);
}

#[test]
fn a_train_that_fails_at_its_start_leaves_no_run_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, prepared) = world(tmp.path());
    // Snippets too small for the network's input: refused once the data is read.
    std::fs::write(prepared.join("train.txt"), "").unwrap();
    let run = tmp.path().join("run");
    let out = monoba(&train_args(&prepared, &run, "2")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("train.txt"), "{err}");
    assert!(!run.exists(), "the run folder it made is gone: {err}");
}

#[test]
fn a_config_missing_a_part_is_refused_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, prepared) = world(tmp.path());
    let run = tmp.path().join("run");
    ok(monoba(&train_args(&prepared, &run, "1")));
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    let mut partial = saved.clone();
    partial.as_object_mut().unwrap().remove("objective");
    let file = tmp.path().join("partial.json");
    std::fs::write(&file, partial.to_string()).unwrap();
    let again = tmp.path().join("again");
    let train = |config: &Path| {
        monoba(&[
            "train",
            "--data",
            s(&prepared),
            "--run",
            s(&again),
            "--config",
            s(config),
            "--max-steps",
            "1",
        ])
    };
    let out = train(&file).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("partial.json") && err.contains("no `objective` part"),
        "{err}"
    );
    assert!(!again.exists());
    // The whole config trains.
    ok(train(&run.join("config.json")));
}

/// Why the `tensorboard` Python package cannot read event files here, if it cannot.
fn tensorboard_missing() -> Option<String> {
    common::python_missing("tensorboard.backend.event_processing.event_accumulator")
}

#[test]
fn tensorboard_reads_the_runs_events_as_its_log_with_one_value_per_step_after_a_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let (world, prepared) = world(tmp.path());
    let split = tmp.path().join("split.txt");
    std::fs::write(
        &split,
        "2011_09_26/2011_09_26_drive_0001_sync 0 l\n2011_09_26/2011_09_26_drive_0001_sync 3 l\n",
    )
    .unwrap();
    let gt = tmp.path().join("gt.npz");
    ok(export_gt(&world, &split, &gt));
    let run = tmp.path().join("run");
    let train = |steps: &str, extra: &[&str]| {
        let mut a = train_args(&prepared, &run, steps);
        let at = a.iter().position(|f| *f == "--checkpoint-every").unwrap();
        a[at + 1] = "3";
        let at = a.iter().position(|f| *f == "--validate-every").unwrap();
        a[at + 1] = "2";
        a.extend([
            "--eval-kitti-raw",
            s(&world),
            "--eval-split",
            s(&split),
            "--eval-gt",
            s(&gt),
        ]);
        a.extend(extra);
        ok(monoba(&a));
    };
    train("6", &[]);
    // Back to step 3: the second session logs steps 4-8, the first had logged 4-6.
    let from = run.join("checkpoints/step-00000003");
    train("8", &["--resume-from", s(&from)]);
    let files = std::fs::read_dir(run.join("tensorboard")).unwrap().count();
    assert_eq!(files, 2, "one event file per session");
    if let Some(why) = tensorboard_missing() {
        println!("SKIP the TensorBoard read-back: {why} (`pip install tensorboard`; .ci/run does)");
        return;
    }
    let script = format!(
        "import json\nfrom tensorboard.backend.event_processing import event_accumulator as ea\n\
         acc = ea.EventAccumulator('{}', size_guidance={{ea.SCALARS: 0, ea.IMAGES: 0}})\nacc.Reload()\n\
         tags = acc.Tags()\n\
         print(json.dumps({{'scalars': {{t: [[e.step, e.value] for e in acc.Scalars(t)] for t in tags['scalars']}},\n\
         'images': {{t: [[e.step, e.width, e.height, e.encoded_image_string[:8].hex()] for e in acc.Images(t)] for t in tags['images']}}}}))\n",
        run.join("tensorboard").display()
    );
    let out = Command::new("python3")
        .args(["-c", &script])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seen: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let log = read(&run.join("log.jsonl")).unwrap();
    let steps: Vec<_> = log
        .iter()
        .filter_map(|r| match r {
            Record::Step(s) => Some(s),
            _ => None,
        })
        .collect();
    let loss = seen["scalars"]["train/loss"]
        .as_array()
        .expect("train/loss");
    let got: Vec<(u64, f64)> = loss
        .iter()
        .map(|p| (p[0].as_u64().unwrap(), p[1].as_f64().unwrap()))
        .collect();
    assert_eq!(
        got.iter().map(|p| p.0).collect::<Vec<_>>(),
        (1..=8).collect::<Vec<u64>>(),
        "one value per step"
    );
    for (s, (step, value)) in steps.iter().zip(&got) {
        assert_eq!(s.step as u64, *step);
        // The log's loss as the float32 TensorBoard keeps (to serde_json's parsing of the
        // printed number, which is not always the nearest double).
        let want = s.terms.total as f32 as f64;
        assert!(
            (value - want).abs() <= 1e-12 * want.abs(),
            "step {step}: {value} against {want}"
        );
    }
    let lr = seen["scalars"]["train/learning_rate"].as_array().unwrap();
    assert_eq!(lr.len(), 8);
    let abs_rel = seen["scalars"]["validation/metrics/abs_rel"]
        .as_array()
        .expect("abs_rel");
    let vals: Vec<_> = log
        .iter()
        .filter_map(|r| match r {
            Record::Validation(v) => Some(v),
            _ => None,
        })
        .collect();
    assert_eq!(abs_rel.len(), vals.len(), "{abs_rel:?}");
    for (v, p) in vals.iter().zip(abs_rel) {
        assert_eq!(p[0].as_u64().unwrap(), v.step as u64);
        let want = v.metrics.as_ref().unwrap().abs_rel as f32 as f64;
        assert!(
            (p[1].as_f64().unwrap() - want).abs() <= 1e-12 * want,
            "{p:?} against {want}"
        );
    }
    let depth = seen["images"]["validation/inverse_depth"]
        .as_array()
        .expect("images");
    assert_eq!(depth.len(), vals.len());
    for im in depth {
        assert_eq!(im[3].as_str().unwrap(), "89504e470d0a1a0a", "a PNG");
    }
    let by_range: Vec<&String> = seen["scalars"]
        .as_object()
        .unwrap()
        .keys()
        .filter(|k| k.starts_with("validation/abs_rel_by_depth/"))
        .collect();
    assert!(
        !by_range.is_empty(),
        "abs_rel by depth range: {:?}",
        seen["scalars"]
    );
    for tag in by_range {
        assert_eq!(
            seen["scalars"][tag].as_array().unwrap().len(),
            vals.len(),
            "{tag}"
        );
    }
    assert!(seen["images"]["validation/input"]
        .as_array()
        .is_some_and(|a| !a.is_empty()));
}
