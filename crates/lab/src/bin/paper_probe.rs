//! A diagnostic, not a training mode: a preset trained from scratch on a synthetic world's
//! snippets, with the depth signal of each objective term measured on the way. It answers
//! where a run that does not learn depth loses it: which term's gradient reaches the depth
//! network's output, whether it points towards the true depth, and what the poses do.
//!
//! ```text
//! cargo run --release -p monoba-lab --bin paper_probe -- \
//!     PREPARED TRUTH STEPS EVAL_ROOT EVAL_SPLIT EVAL_GT
//! ```
//! `PREPARED` is a `monoba prepare` folder of a `monoba synth` world, `TRUTH` its `truth/`
//! folder; the evaluation arguments are `monoba train`'s `--eval-*` ones. The model is the
//! `PROBE_PRESET` preset (`paper`, the default, or `cpu-demo`) at the prepared snippets' size,
//! then `PROBE_SET="path=value;path=value"` applied as `monoba train --set` does. `PROBE_EVERY`
//! (default 25) spaces the gradient reports, `PROBE_EVAL_EVERY` (default 100) the Eigen
//! evaluations; `PROBE_THREADS` sets the step threads (default: automatic).
//!
//! Each gradient report takes the step's batch before the update and, with the network's
//! outputs held fixed, the gradient of each term with respect to the finest inverse depth
//! (`photo`: both photometric directions; `dc`: depth consistency, times α; `smooth`: times β;
//! the three sum to the objective's). For each it prints the gradient's norm and its cosine
//! with the way to the true inverse depth (the truth scaled to each snippet's mean, minus the
//! output): positive pushes towards the truth. Beside them: the spread of the output (mean
//! over images of the standard deviation of log depth), the poses' mean forward translation
//! against the truth's (in the objective's units: metres times the snippet's mean true
//! disparity over `objective.normalized_inverse_depth_mean`) and each term's derivative with
//! respect to it.
//!
//! Camera-2 snippets only (the truth is camera 2's), drawn at random with the preset's
//! augmentation.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use burn::tensor::{Device, Tensor};
use monoba_core::geometry::to_f64_vec;
use monoba_core::nets::super_resolved_scales;
use monoba_core::objective::{network_outputs, objective_of_outputs, LossBreakdown};
use monoba_core::{objective_gradients, ObjectiveConfig};
use monoba_eval::pose::{pairwise_from_global, read_kitti_poses};
use monoba_train::batcher::{pack, to_batch, Augmentation};
use monoba_train::config::TrainConfig;
use monoba_train::dataset::SnippetDataset;
use monoba_train::infer::DepthPredictor;
use monoba_train::rng::SplitMix64;
use ndarray::Array2;

/// Depth of a sky pixel (no hit in the truth), metres (as `objective_at_truth`).
const SKY_DEPTH: f64 = 1000.0;

/// Mean of 1/depth over each cell of an `h x w` grid laid over the full-size depth map; a
/// cell covers the truth's pixels `[y·fh/h, (y+1)·fh/h)` (any sizes).
fn disparity_at(depth: &Array2<f32>, h: usize, w: usize) -> Vec<f32> {
    let (fh, fw) = depth.dim();
    let mut out = vec![0f32; h * w];
    for y in 0..h {
        let (y0, y1) = (y * fh / h, ((y + 1) * fh / h).max(y * fh / h + 1));
        for x in 0..w {
            let (x0, x1) = (x * fw / w, ((x + 1) * fw / w).max(x * fw / w + 1));
            let mut s = 0.0;
            for yy in y0..y1 {
                for xx in x0..x1 {
                    let z = depth[[yy, xx]] as f64;
                    s += 1.0 / if z > 0.0 { z } else { SKY_DEPTH };
                }
            }
            out[y * w + x] = (s / ((y1 - y0) * (x1 - x0)) as f64) as f32;
        }
    }
    out
}

/// One camera-2 training snippet: its index in `train.txt`, the true inverse depth of each
/// frame at the finest output size, and the true `T(i+1 ← i)` translation's z of each pair
/// in metres.
struct Item {
    index: usize,
    disparity: Vec<Vec<f32>>,
    forward: Vec<f64>,
}

fn read_items(prepared: &Path, truth: &Path, th: usize, tw: usize) -> Result<Vec<Item>> {
    let lines = std::fs::read_to_string(prepared.join("train.txt"))?;
    let mut next_from_current = HashMap::new();
    let mut items = Vec::new();
    for (index, line) in lines.lines().enumerate() {
        let mut f = line.split_whitespace();
        let seq = f.next().context("empty line")?;
        let Some(drive) = seq.strip_suffix("_02") else {
            continue;
        };
        if !next_from_current.contains_key(drive) {
            let path = truth.join(drive).join("poses_cam2.txt");
            let poses = read_kitti_poses(&path).with_context(|| format!("{}", path.display()))?;
            next_from_current.insert(drive.to_string(), pairwise_from_global(&poses)?);
        }
        let pairwise = &next_from_current[drive];
        let names: Vec<&str> = f.collect();
        let mut disparity = Vec::new();
        for name in &names {
            let path = truth.join(drive).join("depth").join(format!("{name}.npy"));
            let depth: Array2<f32> =
                ndarray_npy::read_npy(&path).with_context(|| format!("{}", path.display()))?;
            disparity.push(disparity_at(&depth, th, tw));
        }
        let mut forward = Vec::new();
        for name in &names[..names.len() - 1] {
            let k: usize = name.parse()?;
            let m = pairwise
                .get(k)
                .with_context(|| format!("{drive}: no true pose after frame {k}"))?;
            forward.push(m[(2, 3)]);
        }
        items.push(Item {
            index,
            disparity,
            forward,
        });
    }
    Ok(items)
}

/// The gradient of `config`'s objective, with the outputs fixed, with respect to the finest
/// inverse depth (`[N·B·H·W]`) and each pose's forward translation (`tz`, `[B·(N−1)]`), and
/// the objective's terms.
fn output_gradients(
    finest: &Tensor<4>,
    poses: &[Tensor<3>],
    batch: &monoba_core::Batch,
    config: &ObjectiveConfig,
) -> (Vec<f64>, Vec<f64>, LossBreakdown) {
    let leaf = finest.clone().detach().require_grad();
    let pyramid = super_resolved_scales(leaf.clone());
    let pose_leaves: Vec<Tensor<3>> = poses
        .iter()
        .map(|p| p.clone().detach().require_grad())
        .collect();
    let (loss, breakdown) = objective_of_outputs(&pyramid, &pose_leaves, batch, config);
    let grads = loss.backward();
    let g = leaf.grad(&grads).map(to_f64_vec).unwrap_or_default();
    let mut gz = Vec::new();
    for p in &pose_leaves {
        let v = p.grad(&grads).map(to_f64_vec).unwrap_or_default();
        // Row-major [B,4,4]: tz is entry (2, 3) of each.
        gz.extend(v.chunks(16).map(|m| m[11]));
    }
    (g, gz, breakdown)
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn cosine(a: &[f64], b: &[f64]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    dot / (norm(a) * norm(b)).max(1e-30)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn env_usize(name: &str, default: usize) -> Result<usize> {
    match std::env::var(name) {
        Ok(v) => v
            .parse()
            .with_context(|| format!("{name}={v} is not a number")),
        Err(_) => Ok(default),
    }
}

fn main() -> Result<()> {
    let monoba_lab::ProbeArgs {
        prepared,
        truth,
        steps,
        eval,
        ..
    } = monoba_lab::probe_args("paper_probe PREPARED TRUTH STEPS EVAL_ROOT EVAL_SPLIT EVAL_GT")?;
    let every = env_usize("PROBE_EVERY", 25)?.max(1);
    let eval_every = env_usize("PROBE_EVAL_EVERY", 100)?.max(1);

    let data = SnippetDataset::open(&prepared, "train.txt", 2048)?;
    let (w, h) = data.size();
    let (w, h) = (w as usize, h as usize);
    let mut config = match std::env::var("PROBE_PRESET").as_deref() {
        Ok("cpu-demo") => TrainConfig::cpu_demo(),
        Ok("paper") | Err(_) => TrainConfig::paper_128x416(),
        Ok(other) => bail!("PROBE_PRESET={other}: paper or cpu-demo"),
    };
    config.model.input.width = w;
    config.model.input.height = h;
    if let Ok(sets) = std::env::var("PROBE_SET") {
        for item in sets.split(';').filter(|s| !s.trim().is_empty()) {
            let (path, value) = item
                .split_once('=')
                .with_context(|| format!("PROBE_SET item `{item}` is not PATH=VALUE"))?;
            config.set(path.trim(), value.trim())?;
        }
    }
    if let Ok(t) = std::env::var("PROBE_THREADS") {
        config.system.step_threads = t.parse().context("PROBE_THREADS")?;
    }
    config.validate()?;
    let device = Device::flex().autodiff();
    device.seed(config.seed);
    let mut model = monoba_core::MonobaModel::new(&config.model, &device);
    let mut optim = monoba_train::trainer::adam(&config);
    let threads = config.resolved_step_threads(&device);
    let sr = config.model.depth_net.super_resolution;
    let (th, tw) = if sr { (2 * h, 2 * w) } else { (h, w) };
    let items = read_items(&prepared, &truth, th, tw)?;
    if items.is_empty() {
        bail!("{}: no camera-2 training snippets", prepared.display());
    }
    let n = data.snippet_frames();
    let b = config.batch_size;
    let ranges = config.augment.ranges();
    // Translations in the objective's units: metres times the mean true disparity over the
    // normalised mean (depth is `m / (c · disparity)`).
    let c = config.objective.normalized_inverse_depth_mean;
    println!(
        "{} camera-2 snippets, {w}x{h} input, finest output {tw}x{th}, batch {b}, {threads} step threads",
        items.len()
    );
    println!("config differences from the paper preset: {:?}", {
        let mut base = TrainConfig::paper_128x416();
        base.model.input.width = w;
        base.model.input.height = h;
        config.differences(&base)
    });

    // The three configs whose gradients difference into the terms.
    let full = config.objective.clone();
    let mut no_dc = full.clone();
    no_dc.depth_consistency = false;
    let mut photo_only = no_dc.clone();
    photo_only.smoothness_weight = 0.0;

    let report_eval = |model: &monoba_core::MonobaModel, step: usize| -> Result<()> {
        let predictor = DepthPredictor::new(&model.depth, config.model.clone());
        let r = eval.evaluate(&predictor)?;
        println!(
            "eval step {step}: abs_rel {:.4} rmse {:.3} a1 {:.3}",
            r.mean.abs_rel, r.mean.rmse, r.mean.a1
        );
        Ok(())
    };
    report_eval(&model, 0)?;
    println!(
        "| step | loss | photo | dc | smooth | std log depth | tz model | tz true | |g| photo | dc | smooth | cos photo | dc | smooth | all | dL/dtz photo | dc | smooth |"
    );
    let mut draw = SplitMix64::keyed(&[config.seed, 0x9e37]);
    let started = std::time::Instant::now();
    for step in 0..steps {
        let picked: Vec<usize> = (0..b).map(|_| draw.below(items.len())).collect();
        let host: Vec<_> = picked
            .iter()
            .enumerate()
            .map(|(i, &k)| {
                let aug = match &ranges {
                    Some(r) => Augmentation::draw(
                        &mut SplitMix64::keyed(&[config.seed, step as u64, i as u64]),
                        r,
                    ),
                    None => Augmentation::NONE,
                };
                Ok((data.get(items[k].index)?, aug))
            })
            .collect::<Result<_>>()?;
        let batch = to_batch(&pack(&host, w, h), w, h, &device);
        if step % every == 0 {
            let (disp, poses) = network_outputs(&model, &batch);
            let finest = disp[0].clone().detach();
            let d = to_f64_vec(finest.clone());
            let plane = th * tw;
            // Frame-major [N·B]; each snippet's truth scaled to the output's snippet mean.
            let mut truth_dir = vec![0.0; d.len()];
            let mut spreads = Vec::new();
            let mut true_tz = Vec::new();
            for (j, &k) in picked.iter().enumerate() {
                let rows: Vec<usize> = (0..n).map(|i| i * b + j).collect();
                let out_mean = mean(
                    &rows
                        .iter()
                        .flat_map(|&r| d[r * plane..(r + 1) * plane].iter().copied())
                        .collect::<Vec<_>>(),
                );
                let true_mean = mean(
                    &items[k]
                        .disparity
                        .iter()
                        .flatten()
                        .map(|v| *v as f64)
                        .collect::<Vec<_>>(),
                );
                for (i, &r) in rows.iter().enumerate() {
                    for p in 0..plane {
                        let t = items[k].disparity[i][p] as f64 * out_mean / true_mean;
                        truth_dir[r * plane + p] = t - d[r * plane + p];
                    }
                }
                true_tz.extend(items[k].forward.iter().map(|z| z * true_mean / c));
            }
            for r in 0..n * b {
                let logs: Vec<f64> = d[r * plane..(r + 1) * plane]
                    .iter()
                    .map(|v| -v.ln())
                    .collect();
                let m = mean(&logs);
                spreads
                    .push(mean(&logs.iter().map(|x| (x - m) * (x - m)).collect::<Vec<_>>()).sqrt());
            }
            let model_tz: Vec<f64> = poses
                .iter()
                .flat_map(|p| {
                    to_f64_vec(p.clone().detach())
                        .chunks(16)
                        .map(|m| m[11])
                        .collect::<Vec<_>>()
                })
                .collect();
            let (g_full, z_full, bd) = output_gradients(&finest, &poses, &batch, &full);
            let (g_nodc, z_nodc, _) = output_gradients(&finest, &poses, &batch, &no_dc);
            let (g_photo, z_photo, _) = output_gradients(&finest, &poses, &batch, &photo_only);
            let sub =
                |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x - y).collect::<Vec<_>>();
            let g_dc = sub(&g_full, &g_nodc);
            let g_smooth = sub(&g_nodc, &g_photo);
            let (z_dc, z_smooth) = (sub(&z_full, &z_nodc), sub(&z_nodc, &z_photo));
            let neg = |v: &[f64]| v.iter().map(|x| -x).collect::<Vec<_>>();
            println!(
                "| {step} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.2e} | {:.2e} | {:.2e} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2e} | {:.2e} | {:.2e} |",
                bd.total,
                bd.photometric_forward + bd.photometric_backward,
                bd.depth_consistency_forward + bd.depth_consistency_backward,
                bd.smoothness,
                mean(&spreads),
                mean(&model_tz),
                mean(&true_tz),
                norm(&g_photo),
                norm(&g_dc),
                norm(&g_smooth),
                cosine(&neg(&g_photo), &truth_dir),
                cosine(&neg(&g_dc), &truth_dir),
                cosine(&neg(&g_smooth), &truth_dir),
                cosine(&neg(&g_full), &truth_dir),
                mean(&z_photo),
                mean(&z_dc),
                mean(&z_smooth),
            );
        }
        let (grads, _) = objective_gradients(&model, &batch, threads, &config.objective);
        let lr = config.learning_rate_at(0, step, started.elapsed().as_secs_f64());
        model = optim.step(lr, model, grads);
        if (step + 1) % eval_every == 0 {
            report_eval(&model, step + 1)?;
        }
    }
    println!("{steps} steps in {:.0} s", started.elapsed().as_secs_f64());
    Ok(())
}
