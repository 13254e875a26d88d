//! Benchmark: ground-truth export + Eigen evaluation per frame on the 20 real KITTI scans,
//! side by side with `reference/reference_protocol.py` (numpy + OpenCV, the same protocol) in the
//! same run. Run with `cargo bench -p monoba-eval --bench gt_eval` (needs python3 with numpy
//! and opencv-python-headless, and ../shared/data).
//!
//! Both sides run single-threaded for a like-for-like ratio; monoba's parallel export is
//! reported beside it.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use monoba_eval::depth::{evaluate, evaluate_image, DepthEvalOptions};
use monoba_eval::DepthMap;
use monoba_kitti::calib::Calibration;
use monoba_kitti::gt_depth::{export_split, lidar_depth_map, GtDepthOptions, GtSource};
use monoba_kitti::splits::SplitList;

const REPEATS: usize = 20;

fn prediction(frame: usize) -> DepthMap {
    // The same smooth disparity field as the reference test: 0.01 + 0.3 (r/H)^2 + 0.01 sin(c/30).
    let (h, w) = (128, 416);
    DepthMap {
        height: h,
        width: w,
        data: (0..h * w)
            .map(|i| {
                let (r, c) = ((i / w) as f64 / h as f64, (i % w) as f64);
                ((0.01 + 0.3 * r * r + 0.01 * (c / 30.0).sin()) as f32)
                    * (1.0 + 0.05 * frame as f32)
            })
            .collect(),
    }
}

fn main() {
    let Some(data) = monoba_testkit::shared_data_dir() else {
        eprintln!("SKIP: ../shared/data not found");
        return;
    };
    let root = data.join("kitti_raw_sample");
    let dir = tempfile::tempdir().unwrap();
    let split_path = dir.path().join("split.txt");
    let text: String = (0..20)
        .map(|f| format!("2011_09_26/2011_09_26_drive_0000_sync {f} l\n"))
        .collect();
    std::fs::write(&split_path, text).unwrap();
    let split = SplitList::read(&split_path).unwrap();
    let preds: Vec<DepthMap> = (0..20).map(prediction).collect();
    let pred_path = dir.path().join("pred.npy");
    monoba_eval::arrays::write_maps_npy(&pred_path, &preds).unwrap();
    let options = DepthEvalOptions::default();

    // monoba, one thread: per frame, read the scan, project it, then evaluate.
    let calib = Calibration::from_date_dir(&root.join("2011_09_26")).unwrap();
    let scans: Vec<_> = split
        .entries
        .iter()
        .map(|e| e.drive_in(&root).velodyne(e.frame))
        .collect();
    let mut gt = Vec::new();
    let t0 = Instant::now();
    for _ in 0..REPEATS {
        gt = scans
            .iter()
            .map(|p| {
                lidar_depth_map(
                    &calib,
                    &monoba_kitti::velodyne::read_scan(p).unwrap(),
                    &GtDepthOptions::default(),
                )
            })
            .collect();
    }
    let gt_s = t0.elapsed().as_secs_f64() / (REPEATS * 20) as f64;
    let t1 = Instant::now();
    for _ in 0..REPEATS {
        for (i, (g, p)) in gt.iter().zip(&preds).enumerate() {
            std::hint::black_box(evaluate_image(i, g, p, &options).unwrap());
        }
    }
    let eval_s = t1.elapsed().as_secs_f64() / (REPEATS * 20) as f64;
    // monoba, all threads, as the CLI runs (export_split + evaluate).
    let t2 = Instant::now();
    for _ in 0..REPEATS {
        let maps = export_split(
            &root,
            &split,
            GtSource::Velodyne,
            &GtDepthOptions::default(),
            &|| {},
        )
        .unwrap();
        std::hint::black_box(evaluate(&maps, &preds, &options).unwrap());
    }
    let par_s = t2.elapsed().as_secs_f64() / (REPEATS * 20) as f64;

    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/reference_protocol.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg("--kitti-raw")
        .arg(&root)
        .arg("--split")
        .arg(&split_path)
        .arg("--pred")
        .arg(&pred_path)
        .args(["--repeat", "5", "--single-thread"])
        .output();
    let reference: Option<serde_json::Value> = match out {
        Ok(o) if o.status.success() => serde_json::from_slice(&o.stdout).ok(),
        Ok(o) => {
            eprintln!("reference failed: {}", String::from_utf8_lossy(&o.stderr));
            None
        }
        Err(e) => {
            eprintln!("python3 not runnable: {e}");
            None
        }
    };
    println!("GT export + Eigen evaluation, 20 real KITTI frames (375x1242), per frame:");
    println!(
        "{:<28} {:>12} {:>12} {:>12}",
        "", "gt export", "evaluation", "total"
    );
    let ms = |s: f64| format!("{:.3} ms", s * 1e3);
    println!(
        "{:<28} {:>12} {:>12} {:>12}",
        "monoba, 1 thread",
        ms(gt_s),
        ms(eval_s),
        ms(gt_s + eval_s)
    );
    println!(
        "{:<28} {:>12} {:>12} {:>12}",
        format!("monoba, {} threads", rayon::current_num_threads()),
        "",
        "",
        ms(par_s)
    );
    if let Some(r) = reference {
        let rg = r["gt_seconds_per_frame"].as_f64().unwrap();
        let re = r["eval_seconds_per_frame"].as_f64().unwrap();
        println!(
            "{:<28} {:>12} {:>12} {:>12}",
            "numpy reference, 1 thread",
            ms(rg),
            ms(re),
            ms(rg + re)
        );
        println!(
            "{:<28} {:>11.1}x {:>11.1}x {:>11.1}x",
            "ratio (reference / monoba)",
            rg / gt_s,
            re / eval_s,
            (rg + re) / (gt_s + eval_s)
        );
        println!(
            "{:<28} {:>38.1}x",
            "ratio, monoba all threads",
            (rg + re) / par_s
        );
    }
}
