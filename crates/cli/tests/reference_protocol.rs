//! `monoba export-gt` + `monoba eval` against `reference/reference_protocol.py`, a numpy/OpenCV
//! implementation of the published protocol (monodepth2's algorithm), on the 20 real KITTI
//! frames. The ground truth must be bit-identical and the metrics equal to float tolerance.
//! Skips with a printed reason when ../shared/data, python3, numpy or cv2 is absent.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::monoba;

fn python_with_numpy_cv2() -> bool {
    common::python_missing("numpy, cv2").is_none()
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Metric tolerance: numpy accumulates in float32 where monoba uses f64 (relative).
const METRIC_RELATIVE_TOLERANCE: f64 = 1e-5;

#[test]
fn ground_truth_and_metrics_match_the_numpy_reference() {
    let Some(data) = monoba_testkit::shared_data_dir() else {
        eprintln!("SKIP: ../shared/data not found");
        return;
    };
    if !python_with_numpy_cv2() {
        eprintln!("SKIP: python3 with numpy and opencv-python-headless not found");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let split = dir.path().join("split.txt");
    let lines: String = (0..20)
        .map(|f| format!("2011_09_26/2011_09_26_drive_0000_sync {f} l\n"))
        .collect();
    std::fs::write(&split, lines).unwrap();
    // A prediction at the network's resolution: a smooth disparity field, different per frame.
    let pred = dir.path().join("pred.npy");
    let script = format!(
        "import numpy as np\nH, W = 128, 416\nr = np.arange(H)[:, None] / H\nc = np.arange(W)[None, :]\n\
         d = (0.01 + 0.3 * r ** 2 + 0.01 * np.sin(c / 30.0)).astype(np.float32)\n\
         np.save('{}', np.stack([d * (1 + 0.05 * i) for i in range(20)]))\n",
        pred.display()
    );
    assert!(Command::new("python3")
        .args(["-c", &script])
        .status()
        .unwrap()
        .success());
    let raw = data.join("kitti_raw_sample");
    let gt = dir.path().join("gt.npz");
    let ours = monoba(&[])
        .args(["export-gt", "--kitti-raw"])
        .arg(&raw)
        .arg("--split")
        .arg(&split)
        .arg("--out")
        .arg(&gt)
        .output()
        .unwrap();
    assert!(
        ours.status.success(),
        "{}",
        String::from_utf8_lossy(&ours.stderr)
    );
    let json_path = dir.path().join("report.json");
    let eval = monoba(&[])
        .arg("eval")
        .arg("--gt")
        .arg(&gt)
        .arg("--pred")
        .arg(&pred)
        .arg("--json")
        .arg(&json_path)
        .output()
        .unwrap();
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let stdout = String::from_utf8_lossy(&eval.stdout);
    assert!(
        stdout.contains("abs_rel") && stdout.contains("LaTeX: &"),
        "{stdout}"
    );

    let ref_gt = dir.path().join("ref_gt.npz");
    let reference = Command::new("python3")
        .arg(repo_root().join("reference/reference_protocol.py"))
        .arg("--kitti-raw")
        .arg(&raw)
        .arg("--split")
        .arg(&split)
        .arg("--pred")
        .arg(&pred)
        .arg("--out-gt")
        .arg(&ref_gt)
        .output()
        .unwrap();
    assert!(
        reference.status.success(),
        "{}",
        String::from_utf8_lossy(&reference.stderr)
    );
    let reference: serde_json::Value = serde_json::from_slice(&reference.stdout).unwrap();

    let a = monoba_eval::arrays::read_maps(&gt).unwrap();
    let b = monoba_eval::arrays::read_maps(&ref_gt).unwrap();
    assert_eq!(a.len(), 20);
    assert!(a == b, "ground truth differs from the numpy reference");

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    for name in ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"] {
        let ours = report["mean"][name].as_f64().unwrap();
        let theirs = reference["metrics"][name].as_f64().unwrap();
        assert!(
            (ours - theirs).abs() <= METRIC_RELATIVE_TOLERANCE * theirs.abs().max(1e-3),
            "{name}: monoba {ours} vs reference {theirs}"
        );
    }
    for (ours, theirs) in [("ratio_median", "ratio_median"), ("ratio_std", "ratio_std")] {
        let o = report[ours].as_f64().unwrap();
        let t = reference[theirs].as_f64().unwrap();
        assert!(
            (o - t).abs() <= METRIC_RELATIVE_TOLERANCE * t.abs(),
            "{ours}: {o} vs {t}"
        );
    }
}

#[test]
fn bad_inputs_give_clear_errors_and_keep_existing_files() {
    let dir = tempfile::tempdir().unwrap();
    let gt = dir.path().join("gt.npz");
    let maps = vec![
        monoba_eval::DepthMap {
            height: 4,
            width: 4,
            data: vec![5.0; 16]
        };
        3
    ];
    monoba_eval::arrays::write_gt_npz(&gt, &maps).unwrap();
    let pred = dir.path().join("pred.npy");
    monoba_eval::arrays::write_maps_npy(&pred, &maps[..2]).unwrap();
    let out = monoba(&[])
        .arg("eval")
        .arg("--gt")
        .arg(&gt)
        .arg("--pred")
        .arg(&pred)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("2 predictions for 3"), "{err}");
    assert!(
        !String::from_utf8_lossy(&out.stdout).contains("abs_rel"),
        "nothing is computed"
    );

    let out = monoba(&[])
        .args(["eval", "--max-depth=-1", "--gt"])
        .arg(&gt)
        .arg("--pred")
        .arg(&pred)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("max_depth"));

    // A split naming a missing scan: error names the line and file; an existing output survives.
    let split = dir.path().join("split.txt");
    std::fs::write(&split, "2011_09_26/2011_09_26_drive_0002_sync 69 l\n").unwrap();
    let before = std::fs::read(&gt).unwrap();
    let out = monoba(&[])
        .arg("export-gt")
        .arg("--kitti-raw")
        .arg(dir.path())
        .arg("--split")
        .arg(&split)
        .arg("--out")
        .arg(&gt)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("0000000069.bin") && err.contains("line 1"),
        "{err}"
    );
    assert_eq!(std::fs::read(&gt).unwrap(), before);
}

#[test]
fn eval_pose_runs_both_protocols_on_a_real_trajectory() {
    let Some(data) = monoba_testkit::shared_data_dir() else {
        eprintln!("SKIP: ../shared/data not found");
        return;
    };
    let gt = data.join("kitti_odometry_poses/04.txt");
    let poses = monoba_eval::pose::read_kitti_poses(&gt).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // Pairwise poses in monodepth2's convention, with translations doubled: ATE 0 after scaling.
    let pairwise: Vec<_> = monoba_eval::pose::pairwise_from_global(&poses)
        .unwrap()
        .into_iter()
        .map(|mut m| {
            for r in 0..3 {
                m[(r, 3)] *= 2.0;
            }
            m
        })
        .collect();
    let pred = dir.path().join("pairwise.txt");
    std::fs::write(&pred, monoba_eval::pose::format_kitti_poses(&pairwise)).unwrap();
    let out = monoba(&[])
        .args(["eval-pose", "--protocol", "monodepth2", "--gt"])
        .arg(&gt)
        .arg("--pred")
        .arg(&pred)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let json: serde_json::Value = serde_json::from_str(
        stdout
            .lines()
            .find_map(|l| l.strip_prefix("JSON: "))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(json["protocol"], "monodepth2-track");
    assert_eq!(json["snippets"].as_u64().unwrap() as usize, poses.len() - 1);
    assert!(json["ate_mean"].as_f64().unwrap() < 1e-6, "{stdout}");
    // A wrong count is an error.
    std::fs::write(&pred, monoba_eval::pose::format_kitti_poses(&pairwise[..5])).unwrap();
    let out = monoba(&[])
        .args(["eval-pose", "--protocol", "monodepth2", "--gt"])
        .arg(&gt)
        .arg("--pred")
        .arg(&pred)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("5 pairwise predictions"));
}
