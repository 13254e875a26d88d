//! The paper's objective scored on the synthetic world's true depth and poses, next to a
//! trained model's own outputs and the two mixtures, on the same training snippets.
//!
//! It answers whether a model's remaining depth error is the objective's doing (the model's
//! outputs score lower than the truth: no optimiser can fix it) or the optimiser's (the truth
//! scores lower: more or better training can).
//!
//! ```text
//! cargo run --release -p monoba-lab --bin objective_at_truth -- \
//!     PREPARED TRUTH RUN [SNIPPETS] [CONFIG.json]
//! ```
//! `PREPARED` is a `monoba prepare` folder of a `monoba synth` world, `TRUTH` its `truth/`
//! folder, `RUN` a training run (its latest checkpoint), `SNIPPETS` how many camera-2 training
//! snippets (default 48), `CONFIG.json` a training config (as a run's `config.json`) whose objective settings replace the run's.
//!
//! True disparity at each scale is the 1/depth of the world's dense truth (sky: 1/1000 m)
//! averaged over each output pixel's footprint; the true `T(i+1 ← i)` comes from
//! `poses_cam2.txt`, its translation multiplied by the mean true disparity of the snippet's
//! frames over `objective.normalized_inverse_depth_mean`, because the objective scales
//! disparity to that mean (DDVO normalisation) and so measures depth in those units.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use burn::tensor::{Device, Tensor, TensorData};
use monoba_core::objective::{network_outputs, objective_of_outputs, LossBreakdown};
use monoba_core::ObjectiveConfig;
use monoba_eval::pose::{pairwise_from_global, read_kitti_poses};
use monoba_train::batcher::{pack, to_batch, Augmentation};
use monoba_train::checkpoint::Checkpoint;
use monoba_train::dataset::SnippetDataset;
use ndarray::Array2;

/// Depth of a sky pixel (no hit in the truth), metres.
const SKY_DEPTH: f64 = 1000.0;

/// Mean of 1/depth over each cell of an `h x w` grid laid over the full-size depth map.
fn disparity_at(depth: &Array2<f32>, h: usize, w: usize) -> Vec<f32> {
    let (fh, fw) = depth.dim();
    let (sy, sx) = (fh / h, fw / w);
    assert!(
        sy * h == fh && sx * w == fw,
        "{fh}x{fw} truth is not a multiple of {h}x{w}"
    );
    let mut out = vec![0f32; h * w];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for yy in 0..sy {
                for xx in 0..sx {
                    let z = depth[[y * sy + yy, x * sx + xx]] as f64;
                    s += 1.0 / if z > 0.0 { z } else { SKY_DEPTH };
                }
            }
            out[y * w + x] = (s / (sy * sx) as f64) as f32;
        }
    }
    out
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        bail!("usage: objective_at_truth PREPARED TRUTH RUN [SNIPPETS] [CONFIG.json]");
    }
    let (prepared, truth, run) = (
        PathBuf::from(&args[0]),
        PathBuf::from(&args[1]),
        PathBuf::from(&args[2]),
    );
    let wanted: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(48);
    let device = Device::flex();
    let checkpoint = Checkpoint::resolve(&run, false)?;
    let model = checkpoint.prediction_model(&device)?;
    let config: ObjectiveConfig = match args.get(4) {
        Some(p) => monoba_train::config::TrainConfig::read(Path::new(p))?.objective,
        None => checkpoint.config.objective.clone(),
    };
    let data = SnippetDataset::open(&prepared, "train.txt", 256)?;
    let (w, h) = data.size();
    let (w, h) = (w as usize, h as usize);
    let n = data.snippet_frames();
    let lines = std::fs::read_to_string(prepared.join("train.txt"))?;

    // Camera-2 snippets only (the truth is camera 2's).
    let mut picked = Vec::new();
    for (index, line) in lines.lines().enumerate() {
        let mut f = line.split_whitespace();
        let seq = f.next().context("empty line")?;
        if let Some(drive) = seq.strip_suffix("_02") {
            picked.push((
                index,
                drive.to_string(),
                f.map(String::from).collect::<Vec<_>>(),
            ));
        }
    }
    let stride = (picked.len() / wanted).max(1);
    let picked: Vec<_> = picked.into_iter().step_by(stride).take(wanted).collect();
    let sizes = [(2 * h, 2 * w), (h, w), (h / 2, w / 2), (h / 4, w / 4)];

    let names = [
        "truth",
        "model",
        "true depth + model pose",
        "model depth + true pose",
    ];
    let mut sums = vec![LossBreakdown::default(); names.len()];
    let mut batches = 0;
    let (mut rotation_errors, mut direction_errors) = (Vec::new(), Vec::new());
    let (mut true_angles, mut scale_ratios) = (Vec::new(), Vec::new());
    let mut raw_stats = Vec::new();
    // T(k+1 ← k) of every frame k of each drive, from its `poses_cam2.txt`.
    let mut next_from_current = HashMap::new();
    for chunk in picked.chunks(4) {
        let b = chunk.len();
        let mut items = Vec::new();
        let mut poses = vec![Vec::new(); n - 1];
        // per_frame[frame][scale]: the chunk's snippets' maps in batch order.
        let mut per_frame: Vec<Vec<Vec<f32>>> = vec![vec![Vec::new(); 4]; n];
        for (index, drive, names) in chunk {
            items.push((data.get(*index)?, Augmentation::NONE));
            if !next_from_current.contains_key(drive) {
                let path = truth.join(drive).join("poses_cam2.txt");
                let first_from_frame =
                    read_kitti_poses(&path).with_context(|| format!("{}", path.display()))?;
                next_from_current.insert(drive.clone(), pairwise_from_global(&first_from_frame)?);
            }
            let pairwise = &next_from_current[drive];
            let mut mean_disp = 0.0;
            for (i, name) in names.iter().enumerate() {
                let path = truth.join(drive).join("depth").join(format!("{name}.npy"));
                let depth: Array2<f32> =
                    ndarray_npy::read_npy(&path).with_context(|| format!("{}", path.display()))?;
                for (s, &(hs, ws)) in sizes.iter().enumerate() {
                    let d = disparity_at(&depth, hs, ws);
                    if s == 0 {
                        mean_disp += d.iter().map(|v| *v as f64).sum::<f64>() / d.len() as f64;
                    }
                    per_frame[i][s].extend(d);
                }
            }
            mean_disp /= names.len() as f64;
            // Depth in the objective's units is `m / (c · disparity)`, c the normalised mean.
            mean_disp /= config.normalized_inverse_depth_mean;
            for i in 0..n - 1 {
                let k: usize = names[i].parse()?;
                let next_from_i = pairwise
                    .get(k)
                    .with_context(|| format!("{drive}: no true pose after frame {k}"))?;
                // Row-major, the translation in units of 1 / mean disparity.
                for r in 0..4 {
                    for c in 0..4 {
                        let scale = if c == 3 && r < 3 { mean_disp } else { 1.0 };
                        poses[i].push((next_from_i[(r, c)] * scale) as f32);
                    }
                }
            }
        }
        // As the batcher makes them, without augmentation.
        let batch = to_batch(&pack(&items, w, h), w, h, &device);
        let true_disp: Vec<Tensor<4>> = sizes
            .iter()
            .enumerate()
            .map(|(s, &(hs, ws))| {
                // Frame-major [N·B], as `DispNet::forward` of the frame-major images.
                let plane = hs * ws;
                let mut v: Vec<f32> = Vec::with_capacity(n * b * plane);
                for f in &per_frame {
                    v.extend(&f[s]);
                }
                Tensor::from_data(TensorData::new(v, [n * b, 1, hs, ws]), &device)
            })
            .collect();
        let true_pose: Vec<Tensor<3>> = poses
            .iter()
            .map(|p| Tensor::from_data(TensorData::new(p.clone(), [b, 4, 4]), &device))
            .collect();

        // The model's outputs, as `objective` computes them.
        let (model_disp, model_pose) = network_outputs(&model, &batch);

        // Pose errors of the model: rotation angle of R_trueᵀ R_model, angle between the
        // translation directions (the scales differ by the depth normalisation).
        for (i, p) in model_pose.iter().enumerate() {
            let m = monoba_core::geometry::to_f64_vec(p.clone());
            for j in 0..b {
                let t: Vec<f64> = poses[i][j * 16..(j + 1) * 16]
                    .iter()
                    .map(|v| *v as f64)
                    .collect();
                let q = &m[j * 16..(j + 1) * 16];
                let trace: f64 = (0..3)
                    .map(|r| (0..3).map(|c| t[c * 4 + r] * q[c * 4 + r]).sum::<f64>())
                    .sum();
                rotation_errors.push(((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees());
                let (tt, tq) = ([t[3], t[7], t[11]], [q[3], q[7], q[11]]);
                let dot: f64 = (0..3).map(|k| tt[k] * tq[k]).sum();
                let norm = |v: [f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
                direction_errors.push(
                    (dot / (norm(tt) * norm(tq)).max(1e-12))
                        .clamp(-1.0, 1.0)
                        .acos()
                        .to_degrees(),
                );
                true_angles.push(
                    ((t[0] + t[5] + t[10] - 1.0) / 2.0)
                        .clamp(-1.0, 1.0)
                        .acos()
                        .to_degrees(),
                );
                scale_ratios.push(norm(tq) / norm(tt).max(1e-12));
            }
        }

        let raw = monoba_core::geometry::to_f64_vec(model_disp[0].clone());
        raw_stats.push((
            raw.iter().cloned().fold(f64::INFINITY, f64::min),
            raw.iter().sum::<f64>() / raw.len() as f64,
            raw.iter().cloned().fold(0.0, f64::max),
        ));

        let runs = [
            (&true_disp, &true_pose),
            (&model_disp, &model_pose),
            (&true_disp, &model_pose),
            (&model_disp, &true_pose),
        ];
        for (k, (d, p)) in runs.iter().enumerate() {
            let (_, bd) = objective_of_outputs(d, p, &batch, &config);
            sums[k] += &bd;
        }
        batches += 1;
    }
    println!(
        "{} camera-2 training snippets of {}, {}x{}; objective of the run's config{}",
        picked.len(),
        prepared.display(),
        w,
        h,
        if args.len() > 4 { " replaced" } else { "" }
    );
    println!("| outputs | total | photo fwd | photo bwd | dc fwd | dc bwd | smooth |");
    println!("|---|---|---|---|---|---|---|");
    for (name, s) in names.iter().zip(&sums) {
        let m = 1.0 / batches as f64;
        println!(
            "| {name} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            s.total * m,
            s.photometric_forward * m,
            s.photometric_backward * m,
            s.depth_consistency_forward * m,
            s.depth_consistency_backward * m,
            s.smoothness * m
        );
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let lo = raw_stats.iter().map(|s| s.0).fold(f64::INFINITY, f64::min);
    let hi = raw_stats.iter().map(|s| s.2).fold(0.0, f64::max);
    let avg = raw_stats.iter().map(|s| s.1).sum::<f64>() / raw_stats.len().max(1) as f64;
    println!("model's raw disparity (finest scale, before normalisation): min {lo:.4}, mean {avg:.4}, max {hi:.4}");
    println!(
        "model poses: rotation error {:.3}° (true rotations {:.3}°), translation direction error \
         {:.2}°, |t_model| / |t_true| {:.3} (normalised units), {} pairs",
        mean(&rotation_errors),
        mean(&true_angles),
        mean(&direction_errors),
        mean(&scale_ratios),
        rotation_errors.len()
    );
    Ok(())
}
