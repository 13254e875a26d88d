//! `monoba train`, `predict` and `eval` as a user runs them, on a tiny synthetic world:
//! `kill -9` during training then `--resume`, and the prediction outputs.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use monoba_train::checkpoint::{list, Checkpoint};
use monoba_train::log::{read, Record};

mod common;
use common::{monoba, ok, s};

/// World (2 drives x 8 frames, 128x40) and its snippets at 48x16.
fn world(root: &Path) -> (PathBuf, PathBuf) {
    let world = root.join("world");
    let prepared = root.join("prepared");
    ok(monoba(&[
        "synth",
        "--out",
        s(&world),
        "--drives",
        "2",
        "--frames",
        "8",
        "--width",
        "128",
        "--height",
        "40",
    ]));
    ok(monoba(&[
        "prepare",
        "--kitti-raw",
        s(&world),
        "--out",
        s(&prepared),
        "--width",
        "48",
        "--height",
        "16",
        "--val-percent",
        "20",
    ]));
    (world, prepared)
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

fn latest_step(run: &Path) -> usize {
    std::fs::read_to_string(run.join("checkpoints/latest"))
        .ok()
        .and_then(|t| t.trim().strip_prefix("step-").and_then(|n| n.parse().ok()))
        .unwrap_or(0)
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
        // Mid-step, perhaps mid-checkpoint: SIGKILL, no chance to clean up.
        std::thread::sleep(Duration::from_millis(7 * round as u64));
        child.kill().unwrap();
        child.wait().unwrap();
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
    ok(monoba(&[
        "predict",
        "--checkpoint",
        s(&run),
        "--split",
        s(&split),
        "--kitti-raw",
        s(&world),
        "--out",
        s(&pred),
    ]));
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
    ok(monoba(&[
        "export-gt",
        "--kitti-raw",
        s(&world),
        "--split",
        s(&split),
        "--out",
        s(&gt),
    ]));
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
    let has_ffmpeg = Command::new("ffmpeg")
        .arg("-version")
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !has_ffmpeg {
        println!("SKIP video decoding: no `ffmpeg` on PATH (.ci/run installs it)");
        return;
    }
    // A corrupt video: ffmpeg's complaint, naming the file.
    let out = predict_input(&run, &video, &none, &[]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("could not decode"));
    // The drive's frames as a lossless video (FFV1, RGB): its predictions equal the frames'.
    let status = Command::new("ffmpeg")
        .args(["-y", "-v", "error", "-framerate", "10", "-i"])
        .arg(frames.join("%010d.png"))
        .args(["-c:v", "ffv1", "-pix_fmt", "bgr0"])
        .arg(&video)
        .status()
        .unwrap();
    assert!(status.success());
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
}

#[test]
fn objective_weights_are_flags_and_bad_ones_are_named_before_anything_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let missing = tmp.path().join("no-such-data");
    for (flag, name) in [
        ("--depth-consistency-weight=-1", "depth consistency weight"),
        ("--smoothness-weight=NaN", "smoothness weight"),
    ] {
        let out = monoba(&["train", "--data", s(&missing), "--run", s(&run), flag])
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
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["demo", "--out", s(&demo_out), "--steps", "0"],
            "max steps",
        ),
        (
            vec!["demo", "--out", s(&demo_out), "--width", "100"],
            "multiples of 8",
        ),
        (
            vec![
                "predict",
                "--checkpoint",
                "x",
                "--input",
                "y",
                "--out",
                s(&out),
                "--batch",
                "0",
            ],
            "--batch 0",
        ),
        (
            vec![
                "predict",
                "--checkpoint",
                "x",
                "--input",
                "y",
                "--out",
                s(&out),
                "--scale",
                "0",
            ],
            "--scale",
        ),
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
