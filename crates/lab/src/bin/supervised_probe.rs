//! A diagnostic, not a training mode: the CPU demo's depth network trained *with* the
//! synthetic world's true depth, to see what the network, its input size and the step budget
//! can reach at all. If a supervised run of the same length scores far below the
//! self-supervised one, the gap is the self-supervised signal's (objective, poses,
//! optimisation); if not, it is the network's or the budget's.
//!
//! ```text
//! cargo run --release -p monoba-lab --bin supervised_probe -- \
//!     PREPARED TRUTH STEPS EVAL_ROOT EVAL_SPLIT EVAL_GT [MIN_CHANNELS]
//! ```
//! `PREPARED` is a `monoba prepare` folder of a `monoba synth` world, `TRUTH` its `truth/`
//! folder; the evaluation arguments are `monoba train`'s `--eval-*` ones. With
//! `PROBE_PREDICTIONS=FILE.npy` the last report's inverse depth of the evaluation frames is
//! written there as `[N, H, W]` float32, for looking at what the network makes of them.
//!
//! `PROBE_AUGMENT=SATURATION,HUE` augments every snippet as training does (the config's
//! contrast and brightness, and the given saturation and hue ranges); `PROBE_SEED=N` sets
//! the seed of the initialisation and of the snippets drawn (default: the preset's seed, and
//! one fixed draw order), to tell a change from the spread of runs.
//!
//! Loss: the scale-invariant mean |log(d / mean d) − log(d* / mean d*)| between the network's
//! finest inverse depth and the true one (each image normalised by its own mean, as the
//! Eigen protocol's median scaling removes the scale), on pixels nearer than 500 m (sky
//! excluded). Camera-2 snippets only (the truth is camera 2's); all frames of a snippet are
//! used. Adam and learning rate as the `cpu-demo` preset.

use anyhow::{Context, Result};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use monoba_core::MonobaModel;
use monoba_train::batcher::{pack, to_batch, Augmentation};
use monoba_train::config::TrainConfig;
use monoba_train::dataset::SnippetDataset;
use monoba_train::infer::DepthPredictor;
use monoba_train::rng::SplitMix64;
use ndarray::Array2;

/// Pixels farther than this (metres) are sky and left out of the loss.
const FAR_LIMIT: f32 = 500.0;

/// Mean of 1/depth over each cell of an `h x w` grid (0 where the cell has sky).
fn disparity_at(depth: &Array2<f32>, h: usize, w: usize) -> Vec<f32> {
    let (fh, fw) = depth.dim();
    let (sy, sx) = (fh / h, fw / w);
    let mut out = vec![0f32; h * w];
    for y in 0..h {
        for x in 0..w {
            let (mut s, mut sky) = (0.0, false);
            for yy in 0..sy {
                for xx in 0..sx {
                    let z = depth[[y * sy + yy, x * sx + xx]];
                    if !(z > 0.0 && z < FAR_LIMIT) {
                        sky = true;
                    }
                    s += 1.0 / z.max(1e-3) as f64;
                }
            }
            out[y * w + x] = if sky {
                0.0
            } else {
                (s / (sy * sx) as f64) as f32
            };
        }
    }
    out
}

fn main() -> Result<()> {
    let monoba_lab::ProbeArgs {
        prepared,
        truth,
        steps,
        eval,
        rest,
    } = monoba_lab::probe_args(
        "supervised_probe PREPARED TRUTH STEPS EVAL_ROOT EVAL_SPLIT EVAL_GT [MIN_CHANNELS]",
    )?;
    let mut config = TrainConfig::cpu_demo();
    if let Some(m) = rest.first() {
        let m = m
            .parse()
            .with_context(|| format!("MIN_CHANNELS `{m}` is not a number"))?;
        config.model = config.model.narrowed(4, m);
        config.validate()?;
    }
    // PROBE_STANDARDIZE=1: the depth network standardises its input images.
    config.model.depth_net.standardize_input = std::env::var_os("PROBE_STANDARDIZE").is_some();
    let augment = match std::env::var("PROBE_AUGMENT") {
        Ok(v) => {
            let (sat, hue) = v
                .split_once(',')
                .context("PROBE_AUGMENT must be SATURATION,HUE")?;
            config.augment.saturation = sat.parse().context("PROBE_AUGMENT saturation")?;
            config.augment.hue = hue.parse().context("PROBE_AUGMENT hue")?;
            config.augment.ranges()
        }
        Err(_) => None,
    };
    let mut rng = 0x9E37_79B9_7F4A_7C15u64;
    if let Ok(v) = std::env::var("PROBE_SEED") {
        config.seed = v.parse().context("PROBE_SEED")?;
        rng ^= SplitMix64::keyed(&[config.seed]).next_u64() | 1;
    }
    config.validate()?;
    let device = Device::flex().autodiff();
    device.seed(config.seed);
    let mut model = MonobaModel::new(&config.model, &device);
    let mut optim = monoba_train::trainer::adam(&config);

    let data = SnippetDataset::open(&prepared, "train.txt", 256)?;
    let (w, h) = data.size();
    let (w, h) = (w as usize, h as usize);
    let (th, tw) = (2 * h, 2 * w); // the super-resolved output
    let lines = std::fs::read_to_string(prepared.join("train.txt"))?;
    let mut items = Vec::new(); // (snippet index, true disparity per frame)
    for (index, line) in lines.lines().enumerate() {
        let mut f = line.split_whitespace();
        let seq = f.next().context("empty line")?;
        let Some(drive) = seq.strip_suffix("_02") else {
            continue;
        };
        let mut maps = Vec::new();
        for name in f {
            let path = truth.join(drive).join("depth").join(format!("{name}.npy"));
            let depth: Array2<f32> =
                ndarray_npy::read_npy(&path).with_context(|| format!("{}", path.display()))?;
            maps.push(disparity_at(&depth, th, tw));
        }
        items.push((index, maps));
    }
    println!(
        "{} camera-2 snippets, {w}x{h} input, {tw}x{th} truth",
        items.len()
    );
    let n = data.snippet_frames();
    let b = config.batch_size;
    let mut next = |m: usize| {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng % m as u64) as usize
    };
    let report = |model: &MonobaModel, step: usize| -> Result<()> {
        let predictor = DepthPredictor::new(&model.depth, config.model.clone());
        let r = eval.evaluate(&predictor)?;
        if let (Some(path), true) = (std::env::var_os("PROBE_PREDICTIONS"), step == steps) {
            let maps = predictor.inverse_depth(&eval.images, 8);
            let (h, w) = (maps[0].height, maps[0].width);
            let flat: Vec<f32> = maps.iter().flat_map(|m| m.data.iter().copied()).collect();
            let array = ndarray::Array3::from_shape_vec((maps.len(), h, w), flat)?;
            ndarray_npy::write_npy(&path, &array)
                .with_context(|| format!("cannot write {}", path.to_string_lossy()))?;
        }
        println!(
            "step {step}: abs_rel {:.4} sq_rel {:.3} rmse {:.3} a1 {:.3}",
            r.mean.abs_rel, r.mean.sq_rel, r.mean.rmse, r.mean.a1
        );
        Ok(())
    };
    report(&model, 0)?;
    for step in 1..=steps {
        let picked: Vec<usize> = (0..b).map(|_| next(items.len())).collect();
        let host: Vec<_> = picked
            .iter()
            .enumerate()
            .map(|(i, &k)| {
                let aug = match &augment {
                    Some(r) => {
                        Augmentation::draw(&mut SplitMix64::keyed(&[step as u64, i as u64]), r)
                    }
                    None => Augmentation::NONE,
                };
                Ok((data.get(items[k].0)?, aug))
            })
            .collect::<Result<_>>()?;
        let batch = to_batch(&pack(&host, w, h), w, h, &device);
        // Frame-major [N·B], as `DispNet::forward` of the frame-major images.
        let mut v: Vec<f32> = Vec::with_capacity(n * b * th * tw);
        for frame in 0..n {
            for &k in &picked {
                v.extend(&items[k].1[frame]);
            }
        }
        let target = Tensor::<4>::from_data(TensorData::new(v, [n * b, 1, th, tw]), &device);
        let images = batch
            .frames
            .clone()
            .swap_dims(0, 1)
            .reshape([n * b, 3, h, w]);
        let pred = model.depth.forward(images).disparities[0].clone();
        let mask = target.clone().greater_elem(0.0).float();
        let count = mask.clone().sum_dim(2).sum_dim(3).clamp_min(1.0);
        let mean = |x: Tensor<4>| (x * mask.clone()).sum_dim(2).sum_dim(3) / count.clone();
        let log_pred = pred.clone().log() - mean(pred.clone()).log();
        let log_true = target.clone().clamp_min(1e-6).log() - mean(target.clone()).log();
        let loss = ((log_pred - log_true).abs() * mask.clone()).sum() / mask.sum();
        let value = monoba_core::geometry::to_f64_vec(loss.clone().detach())[0];
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(config.schedule.learning_rate, model, grads);
        if step % 100 == 0 {
            println!("step {step}: loss {value:.4}");
        }
        if step % 500 == 0 || step == steps {
            report(&model, step)?;
        }
    }
    Ok(())
}
