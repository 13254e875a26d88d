//! Bad inputs through the commands that read them: each is refused with an error naming the
//! file and what is wrong in it, the process exits with status 1 (no abort, no panic), and a
//! file already written survives.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::{monoba, ok, s};
use monoba_eval::arrays::write_maps_npy;
use monoba_eval::DepthMap;
use monoba_kitti::velodyne::encode_scan;

/// Runs `c`, which must fail with status 1; its standard error.
fn refused(mut c: Command) -> String {
    let out: Output = c.output().expect("monoba runs");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{c:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

/// The tiny world's first drive, frames 1 to 4, as a split list in `dir`.
fn split_of_four(dir: &Path) -> std::path::PathBuf {
    let split = dir.join("split.txt");
    let lines: String = (1..=4)
        .map(|f| format!("2011_09_26/2011_09_26_drive_0001_sync {f} l\n"))
        .collect();
    std::fs::write(&split, lines).unwrap();
    split
}

fn scan_path(world: &Path, frame: usize) -> std::path::PathBuf {
    world.join(format!(
        "2011_09_26/2011_09_26_drive_0001_sync/velodyne_points/data/{frame:010}.bin"
    ))
}

fn export_gt(world: &Path, split: &Path, out: &Path) -> Command {
    monoba(&[
        "export-gt",
        "--kitti-raw",
        s(world),
        "--split",
        s(split),
        "--out",
        s(out),
    ])
}

#[test]
fn export_gt_notes_an_empty_scan_and_refuses_a_non_finite_point() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    monoba_testkit::tiny_world(&world);
    let split = split_of_four(dir.path());
    let gt = dir.path().join("gt.npz");
    // An empty scan is a valid file: its map has no pixel, which the export says by line.
    std::fs::write(scan_path(&world, 2), b"").unwrap();
    let out = ok(export_gt(&world, &split, &gt));
    assert!(
        out.contains("note: 1 of 4 maps have no valid pixel")
            && out.contains("line 2 (2011_09_26_drive_0001_sync 2)"),
        "{out}"
    );
    let maps = monoba_eval::arrays::read_maps(&gt).unwrap();
    assert_eq!(maps.len(), 4);
    assert_eq!(maps[1].valid_count(), 0);
    assert!(maps[0].valid_count() > 0);
    // A NaN coordinate is refused naming the scan, the point and the value; the ground truth
    // already written is kept as it was.
    let before = std::fs::read(&gt).unwrap();
    let scan = scan_path(&world, 3);
    let mut points = vec![[5.0f32, 0.5, -1.0, 0.3]; 3];
    points[1][1] = f32::NAN;
    std::fs::write(&scan, encode_scan(&points)).unwrap();
    let err = refused(export_gt(&world, &split, &gt));
    assert!(
        err.contains("0000000003.bin") && err.contains("point 1") && err.contains("y = NaN"),
        "{err}"
    );
    assert_eq!(std::fs::read(&gt).unwrap(), before);
}

/// A disk that fills while the ground truth is written: the process may write at most `bytes`
/// to any file (`RLIMIT_FSIZE`, with `SIGXFSZ` ignored so the write fails with `EFBIG` as
/// it would with `ENOSPC`, instead of the signal killing the process).
#[cfg(target_os = "linux")]
fn with_file_size_limit(c: &mut Command, bytes: u64) {
    use std::os::unix::process::CommandExt;
    // SAFETY: between fork and exec the hook calls only `setrlimit` and `signal`, which are
    // async-signal-safe, and touches no memory shared with the parent.
    unsafe {
        c.pre_exec(move || {
            let limit = libc::rlimit {
                rlim_cur: bytes,
                rlim_max: bytes,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
}

#[cfg(target_os = "linux")]
#[test]
fn a_disk_that_fills_during_export_gt_keeps_the_old_ground_truth_and_says_why_once() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    monoba_testkit::tiny_world(&world);
    let split = split_of_four(dir.path());
    let gt = dir.path().join("gt.npz");
    ok(export_gt(&world, &split, &gt));
    let before = std::fs::read(&gt).unwrap();
    assert!(before.len() > 1024, "the archive outgrows the limit below");
    let mut c = export_gt(&world, &split, &gt);
    with_file_size_limit(&mut c, 1024);
    let err = refused(c);
    assert!(
        err.contains("gt.npz") && err.contains("File too large"),
        "names the file and the OS error: {err}"
    );
    assert_eq!(err.matches("os error").count(), 1, "said once: {err}");
    assert!(!err.contains("ZipWriter") && !err.contains("Io("), "{err}");
    assert_eq!(
        std::fs::read(&gt).unwrap(),
        before,
        "the old file is intact"
    );
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("gt.npz."))
        .collect();
    assert!(left.is_empty(), "no temporary file is left: {left:?}");
}

/// A 55x305x4 Make3D grid (column-major) whose depth plane is `depth` everywhere.
fn make3d_grid(depth: f64) -> Vec<f64> {
    let plane = 55 * 305;
    let mut v = vec![-1.0; 4 * plane];
    v[3 * plane..].fill(depth);
    v
}

/// An `.npy` of float32 whose header declares `shape` over only 16 bytes of data.
fn lying_npy(shape: &str) -> Vec<u8> {
    monoba_testkit::npy_f4_bytes(shape, &[0; 16])
}

#[test]
fn eval_make3d_reads_a_list_with_a_byte_order_mark_and_names_bad_predictions() {
    let dir = tempfile::tempdir().unwrap();
    let gt_dir = dir.path().join("Gridlaser");
    std::fs::create_dir(&gt_dir).unwrap();
    for (name, depth) in [("img-a", 10.0), ("img-b", 20.0)] {
        let bytes = monoba_testkit::mat_v5_bytes(
            "Position3DGrid",
            &[55, 305, 4],
            &make3d_grid(depth),
            true,
        );
        std::fs::write(gt_dir.join(format!("depth_sph_corr-{name}.mat")), bytes).unwrap();
    }
    // The list as Windows tools save it: a byte-order mark, CRLF line ends.
    let list = dir.path().join("make3d_test_files.txt");
    std::fs::write(&list, "\u{feff}img-a\r\nimg-b\r\n").unwrap();
    let map = |v: f32| DepthMap {
        height: 21,
        width: 305,
        data: vec![v; 21 * 305],
    };
    let pred = dir.path().join("pred.npy");
    write_maps_npy(&pred, &[map(3.0), map(7.0)]).unwrap();
    let eval = |pred: &Path| {
        monoba(&[
            "eval-make3d",
            "--gt-dir",
            s(&gt_dir),
            "--files",
            s(&list),
            "--pred",
            s(pred),
        ])
    };
    // Constant predictions of constant grids: median scaling makes them exact.
    let out = ok(eval(&pred));
    assert!(
        out.contains("abs_rel") && out.contains("\"abs_rel\":0.0"),
        "{out}"
    );
    // A NaN prediction names the prediction file, the image and the value.
    let mut bad = map(7.0);
    bad.data[100] = f32::NAN;
    write_maps_npy(&pred, &[map(3.0), bad]).unwrap();
    let err = refused(eval(&pred));
    assert!(
        err.contains("pred.npy") && err.contains("image 1") && err.contains("the first is NaN"),
        "{err}"
    );
    // A header declaring petabytes over 16 bytes of data: refused before allocating.
    std::fs::write(&pred, lying_npy("(99999999, 99999, 99)")).unwrap();
    let err = refused(eval(&pred));
    assert!(
        err.contains("pred.npy") && err.contains("99999999") && err.contains("16 bytes"),
        "{err}"
    );
    // A name in the list without its grid names the grid's path.
    std::fs::write(&list, "img-a\nimg-c\n").unwrap();
    let err = refused(eval(&pred));
    assert!(err.contains("depth_sph_corr-img-c.mat"), "{err}");
}

#[test]
fn eval_refuses_a_huge_declared_array_as_prediction_or_inside_the_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let maps = vec![
        DepthMap {
            height: 4,
            width: 4,
            data: vec![5.0; 16],
        };
        2
    ];
    let gt = dir.path().join("gt.npz");
    monoba_eval::arrays::write_gt_npz(&gt, &maps).unwrap();
    let pred = dir.path().join("pred.npy");
    std::fs::write(&pred, lying_npy("(99999999, 99999, 99)")).unwrap();
    let eval = |gt: &Path, pred: &Path| monoba(&["eval", "--gt", s(gt), "--pred", s(pred)]);
    let err = refused(eval(&gt, &pred));
    assert!(
        err.contains("pred.npy") && err.contains("99999999"),
        "{err}"
    );
    // The same header inside the ground truth's archive.
    let lying_gt = dir.path().join("lying_gt.npz");
    let mut w = zip::ZipWriter::new(std::fs::File::create(&lying_gt).unwrap());
    w.start_file("data.npy", zip::write::SimpleFileOptions::default())
        .unwrap();
    std::io::Write::write_all(&mut w, &lying_npy("(99999999, 99999, 99)")).unwrap();
    w.finish().unwrap();
    write_maps_npy(&pred, &maps).unwrap();
    let err = refused(eval(&lying_gt, &pred));
    assert!(
        err.contains("lying_gt.npz") && err.contains("data.npy") && err.contains("99999999"),
        "{err}"
    );
}

#[cfg(target_os = "linux")]
#[test]
fn a_disk_that_fills_under_the_depth_video_keeps_the_old_video_and_says_so() {
    if !common::has_ffmpeg() {
        println!("SKIP: no ffmpeg/ffprobe on PATH (.ci/run installs them)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (world, prepared) = common::tiny_world(dir.path());
    let run = dir.path().join("run");
    ok(common::tiny_train(&prepared, &run, "1", &[]));
    let frames = world.join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data");
    let out = dir.path().join("pred");
    let predict = || {
        monoba(&[
            "predict",
            "--checkpoint",
            s(&run),
            "--input",
            s(&frames),
            "--out",
            s(&out),
            "--frame-rate",
            "10",
            "--png",
            "false",
            "--npy",
            "false",
            "--stack",
            "false",
        ])
    };
    let said = ok(predict());
    assert!(said.contains("a depth video of 8 frames"), "{said}");
    let video = out.join("depth.mp4");
    let before = std::fs::read(&video).unwrap();
    // A disk that fills part-way (ffmpeg then exits 0 with an mp4 without its index), and one
    // that is full from the start (ffmpeg stops reading its pipe).
    for limit in [before.len() as u64 / 2, 0] {
        let mut c = predict();
        with_file_size_limit(&mut c, limit);
        let err = refused(c);
        assert!(err.contains("depth.mp4"), "names the video: {err}");
        assert!(err.contains("File too large"), "quotes ffmpeg: {err}");
        assert_eq!(
            std::fs::read(&video).unwrap(),
            before,
            "the old video is intact"
        );
        let left: Vec<_> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n != "depth.mp4")
            .collect();
        assert!(left.is_empty(), "nothing is left beside it: {left:?}");
    }
}

#[cfg(target_os = "linux")]
#[test]
fn a_checkpoint_that_meets_a_full_disk_leaves_no_temporary_folder_behind() {
    let dir = tempfile::tempdir().unwrap();
    let (_, prepared) = common::tiny_world(dir.path());
    let run = dir.path().join("run");
    let train =
        |steps: &str| common::tiny_train(&prepared, &run, steps, &["--checkpoint-every", "1"]);
    ok(train("2"));
    let weights = std::fs::metadata(run.join("checkpoints/step-00000002/model.bpk"))
        .unwrap()
        .len();
    // The next checkpoint's weights outgrow what the disk still takes.
    let mut c = train("4");
    c.arg("--resume");
    with_file_size_limit(&mut c, weights / 2);
    let err = refused(c);
    assert!(err.contains("File too large"), "{err}");
    let left: Vec<_> = std::fs::read_dir(run.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "no temporary checkpoint is left: {left:?}");
    // With room again, `--resume` goes on from the last complete checkpoint.
    let mut c = train("4");
    c.arg("--resume");
    let said = ok(c);
    assert!(said.contains("step-00000002"), "{said}");
    assert_eq!(common::latest_step(&run), 4);
}

#[cfg(target_os = "linux")]
#[test]
fn predict_on_a_full_disk_leaves_its_earlier_outputs_whole_and_no_half_files() {
    let dir = tempfile::tempdir().unwrap();
    let (world, prepared) = common::tiny_world(dir.path());
    let run = dir.path().join("run");
    ok(common::tiny_train(&prepared, &run, "1", &[]));
    let frames = world.join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data");
    let out = dir.path().join("pred");
    let predict = |what: &[&str]| {
        let mut c = monoba(&["predict", "--checkpoint", s(&run), "--input", s(&frames)]);
        c.args(["--out", s(&out)]).args(what);
        c
    };
    ok(predict(&[]));
    let snapshot = || {
        let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().path())
            .map(|p| {
                (
                    p.file_name().unwrap().to_string_lossy().into_owned(),
                    std::fs::read(p).unwrap(),
                )
            })
            .collect();
        files.sort();
        files
    };
    let before = snapshot();
    assert!(before.iter().any(|(n, _)| n == "disparities.npy"));
    // Each kind of output in turn meets a disk that takes only part of it.
    for what in [
        &["--npy", "false", "--stack", "false"][..],
        &["--png", "false", "--stack", "false"][..],
        &["--png", "false", "--npy", "false"][..],
    ] {
        let mut c = predict(what);
        with_file_size_limit(&mut c, 200);
        let err = refused(c);
        assert!(
            err.contains("writing") && err.contains("File too large"),
            "{err}"
        );
        assert!(
            snapshot() == before,
            "the earlier outputs are whole, nothing else is left ({what:?})"
        );
    }
}

#[cfg(target_os = "linux")]
#[test]
fn prepare_on_a_full_disk_says_write_and_leaves_no_half_frame() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    monoba_testkit::tiny_world(&world);
    let out = dir.path().join("prepared");
    // Frames of the world's own size: a few KB each, more than the disk still takes.
    let mut c = monoba(&["prepare", "--kitti-raw", s(&world), "--out", s(&out)]);
    c.args(["--width", "128", "--height", "40"]);
    with_file_size_limit(&mut c, 2000);
    let err = refused(c);
    assert!(
        err.contains("cannot write") && err.contains("File too large") && !err.contains("decode"),
        "{err}"
    );
    fn frames(d: &Path, found: &mut Vec<std::path::PathBuf>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                frames(&p, found);
            } else if p.extension().is_some_and(|x| x == "png") {
                found.push(p);
            }
        }
    }
    let mut written = Vec::new();
    frames(&out, &mut written);
    let half: Vec<_> = written.iter().filter(|p| image::open(p).is_err()).collect();
    assert!(half.is_empty(), "half-written frames: {half:?}");
}

#[test]
fn prepare_frames_reports_a_gap_in_the_numbers_and_counts_what_it_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    monoba_testkit::tiny_world(&world);
    let source = world.join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data");
    // Frames 0-2 and 5-7 of the drive: 3 and 4 are missing.
    let frames = dir.path().join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for i in [0, 1, 2, 5, 6, 7] {
        let name = format!("{i:010}.png");
        std::fs::copy(source.join(&name), frames.join(&name)).unwrap();
    }
    let k = dir.path().join("K.txt");
    std::fs::write(&k, "100 100 64 20\n").unwrap();
    let out = dir.path().join("prepared");
    let said = ok(monoba(&[
        "prepare",
        "--frames",
        s(&frames),
        "--intrinsics",
        s(&k),
        "--out",
        s(&out),
        "--width",
        "48",
        "--height",
        "16",
        "--val-percent",
        "0",
    ]));
    assert!(said.contains("frames 3-4 missing"), "{said}");
    assert!(
        said.contains("6 frames written, 0 static removed, 2 train"),
        "{said}"
    );
    let train = std::fs::read_to_string(out.join("train.txt")).unwrap();
    assert!(
        train
            .lines()
            .all(|l| !(l.contains("0000000002") && l.contains("0000000005"))),
        "no snippet spans the gap: {train}"
    );
}

#[cfg(target_os = "linux")]
#[test]
fn export_on_a_full_disk_keeps_the_old_model_and_leaves_no_temporary_file() {
    let dir = tempfile::tempdir().unwrap();
    let (_, prepared) = common::tiny_world(dir.path());
    let run = dir.path().join("run");
    ok(common::tiny_train(&prepared, &run, "1", &[]));
    let onnx = dir.path().join("depth.onnx");
    let export = || monoba(&["export", "--checkpoint", s(&run), "--onnx", s(&onnx)]);
    ok(export());
    let before = std::fs::read(&onnx).unwrap();
    let mut c = export();
    with_file_size_limit(&mut c, before.len() as u64 / 2);
    let err = refused(c);
    assert!(
        err.contains("depth.onnx") && err.contains("File too large"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&onnx).unwrap(),
        before,
        "the old model is intact"
    );
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("onnx") && n != "depth.onnx")
        .collect();
    assert!(left.is_empty(), "no temporary file is left: {left:?}");
}

#[test]
fn a_latest_file_that_points_out_of_the_run_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (_, prepared) = common::tiny_world(dir.path());
    let run = dir.path().join("run");
    ok(common::tiny_train(&prepared, &run, "1", &[]));
    // A copy of the checkpoint outside the run, which `latest` must not reach.
    let outside = dir.path().join("step-00000001");
    std::fs::create_dir_all(&outside).unwrap();
    for e in std::fs::read_dir(run.join("checkpoints/step-00000001")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, outside.join(p.file_name().unwrap())).unwrap();
    }
    for name in ["../../step-00000001", &outside.display().to_string()] {
        std::fs::write(run.join("checkpoints/latest"), format!("{name}\n")).unwrap();
        let err = refused(monoba(&[
            "predict",
            "--checkpoint",
            s(&run),
            "--input",
            s(&prepared.join("2011_09_26_drive_0001_sync_02/0000000000.png")),
            "--out",
            s(&dir.path().join("pred")),
        ]));
        assert!(
            err.contains("latest") && err.contains("not a `step-*` checkpoint folder of this run"),
            "{err}"
        );
    }
}

#[test]
fn messages_name_the_real_fault() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    monoba_testkit::tiny_world(&world);
    let frames = world.join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data");
    let out = dir.path().join("prepared");
    // An OpenCV calibration without its camera matrix.
    let yaml = dir.path().join("calib.yaml");
    std::fs::write(
        &yaml,
        "%YAML:1.0\n---\nimage_width: 128\nimage_height: 40\n",
    )
    .unwrap();
    let err = refused(monoba(&[
        "prepare",
        "--frames",
        s(&frames),
        "--intrinsics",
        s(&yaml),
        "--out",
        s(&out),
    ]));
    assert!(
        err.contains("calib.yaml") && err.contains("no `camera_matrix`"),
        "{err}"
    );
    // A .npy where a text trajectory belongs.
    let gt = dir.path().join("gt.txt");
    std::fs::write(&gt, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 1 0 1 0 0 0 0 1 0\n").unwrap();
    let npy = dir.path().join("poses.npy");
    std::fs::write(&npy, monoba_testkit::npy_f4_bytes("(1, 4)", &[0u8; 16])).unwrap();
    let err = refused(monoba(&["eval-pose", "--gt", s(&gt), "--pred", s(&npy)]));
    assert!(
        err.contains("poses.npy") && err.contains("not a text trajectory"),
        "{err}"
    );
    // Frames too few for a validation snippet: prepare says so.
    let k = dir.path().join("K.txt");
    std::fs::write(&k, "100 100 64 20\n").unwrap();
    let said = ok(monoba(&[
        "prepare",
        "--frames",
        s(&frames),
        "--intrinsics",
        s(&k),
        "--out",
        s(&out),
        "--width",
        "48",
        "--height",
        "16",
        "--val-percent",
        "1",
    ]));
    assert!(said.contains("drew no validation snippet"), "{said}");
}

#[test]
fn a_second_prepare_into_a_folder_being_written_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (world, prepared) = common::tiny_world(dir.path());
    let before = std::fs::read_to_string(prepared.join("train.txt")).unwrap();
    // Another prepare holds the folder's lock (as a running one does).
    let lock = dir.path().join(".prepared.prepare-lock");
    let held = std::fs::File::create(&lock).unwrap();
    held.try_lock().unwrap();
    let prepare = || {
        monoba(&[
            "prepare",
            "--kitti-raw",
            s(&world),
            "--out",
            s(&prepared),
            "--width",
            "48",
            "--height",
            "16",
            "--force",
        ])
    };
    let err = refused(prepare());
    assert!(
        err.contains("another `monoba prepare` is writing this folder"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(prepared.join("train.txt")).unwrap(),
        before
    );
    drop(held);
    ok(prepare());
    assert!(
        !lock.exists(),
        "the lock goes with the prepare that held it"
    );
}

#[test]
fn a_checkpoint_with_another_models_config_or_no_state_is_named_in_a_line() {
    let dir = tempfile::tempdir().unwrap();
    let (_, prepared) = common::tiny_world(dir.path());
    let train = |run: &Path, divisor: &str| {
        ok(monoba(&[
            "train",
            "--data",
            s(&prepared),
            "--run",
            s(run),
            "--width",
            "48",
            "--height",
            "16",
            "--channel-divisor",
            divisor,
            "--batch-size",
            "2",
            "--max-steps",
            "1",
        ]))
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    train(&a, "8");
    train(&b, "4");
    let ckpt = a.join("checkpoints/step-00000001");
    std::fs::copy(
        b.join("checkpoints/step-00000001/config.json"),
        ckpt.join("config.json"),
    )
    .unwrap();
    let image = prepared.join("2011_09_26_drive_0001_sync_02/0000000000.png");
    let predict = || {
        monoba(&[
            "predict",
            "--checkpoint",
            s(&ckpt),
            "--input",
            s(&image),
            "--out",
            s(&dir.path().join("pred")),
        ])
    };
    let err = refused(predict());
    assert!(
        err.contains("do not fit the networks its config.json describes"),
        "{err}"
    );
    assert!(
        err.len() < 600,
        "one line, not every tensor: {} bytes",
        err.len()
    );
    std::fs::remove_file(ckpt.join("state.json")).unwrap();
    let err = refused(predict());
    assert!(err.contains("holds model.bpk but not state.json"), "{err}");
}

#[test]
fn a_yaml_calibration_of_another_image_size_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    monoba_testkit::tiny_world(&world);
    let frames = world.join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data");
    let yaml = dir.path().join("camera_info.yaml");
    // A ROS camera_info of 256x80 images; the frames are 128x40 (its principal point still
    // falls inside them).
    std::fs::write(
        &yaml,
        "image_width: 256\nimage_height: 80\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
         data: [100, 0, 60, 0, 100, 30, 0, 0, 1]\n",
    )
    .unwrap();
    let out = dir.path().join("prepared");
    let err = refused(monoba(&[
        "prepare",
        "--frames",
        s(&frames),
        "--intrinsics",
        s(&yaml),
        "--out",
        s(&out),
    ]));
    assert!(
        err.contains("camera_info.yaml")
            && err.contains("calibrated for 256x80 images, and the frames are 128x40"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn prepare_drive_names_a_missing_drive_and_lists_the_ones_found() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    monoba_testkit::tiny_world(&world);
    let out = dir.path().join("prepared");
    let err = refused(monoba(&[
        "prepare",
        "--kitti-raw",
        s(&world),
        "--drive",
        "2011_09_26_drive_0009_sync",
        "--out",
        s(&out),
    ]));
    assert!(
        err.contains("--drive 2011_09_26_drive_0009_sync: no such drive")
            && err.contains("drives found: 2011_09_26_drive_0001_sync, 2011_09_26_drive_0002_sync"),
        "{err}"
    );
    assert!(!out.exists(), "nothing is written");
    // The drive it names is the only one prepared.
    let said = ok(monoba(&[
        "prepare",
        "--kitti-raw",
        s(&world),
        "--drive",
        "2011_09_26_drive_0001_sync",
        "--out",
        s(&out),
        "--width",
        "48",
        "--height",
        "16",
    ]));
    let train = std::fs::read_to_string(out.join("train.txt")).unwrap();
    assert!(
        !train.is_empty()
            && train
                .lines()
                .all(|l| l.starts_with("2011_09_26_drive_0001_sync_")),
        "{said}
{train}"
    );
}
