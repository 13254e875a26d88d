//! The training loop: Adam on the paper's objective, with the step schedule, budgets,
//! periodic validation and crash-safe checkpoints. Progress is reported to an [`Observer`]
//! (the CLI draws its progress bar from it); everything else goes to the run folder:
//!
//! ```text
//! RUN/config.json   RUN/log.jsonl   RUN/curves.png   RUN/samples/step-*.png
//! RUN/checkpoints/  (see crate::checkpoint)
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::Device;
use monoba_core::{objective_gradients, LossBreakdown, MonobaModel};

use crate::batcher::{loss_resolution_factor, to_batch};
use crate::checkpoint::{self, write_atomic, Checkpoint, TrainState};
use crate::dataset::SnippetDataset;
use crate::infer::DepthPredictor;
use crate::loader::{steps_per_epoch, Loader, LoaderOptions};
use crate::log::{Record, RunLog, StepRecord, ValidationRecord};
use crate::validation::{validation_loss, EvalSet};
use crate::visual::colorize_inverse_depth;
use crate::{curves, Result, TrainConfig, TrainError};

/// Where a run reads and writes.
pub struct RunPaths {
    /// A `monoba prepare` output (train.txt, val.txt).
    pub data: PathBuf,
    /// The run folder (created; must hold no checkpoints unless resuming).
    pub run: PathBuf,
    /// Fault injection for tests of the NaN stop: the loss of this step is replaced by NaN
    /// (a genuinely diverging run takes far longer than a test). `None` in normal use; the
    /// CLI reads it from `MONOBA_INJECT_NAN_AT_STEP`.
    pub inject_nan_at_step: Option<usize>,
}

/// What the run tells its caller as it goes.
pub trait Observer {
    fn on_start(&mut self, _info: &StartInfo) {}
    fn on_step(&mut self, _record: &StepRecord) {}
    fn on_validation(&mut self, _record: &ValidationRecord) {}
    fn on_checkpoint(&mut self, _dir: &Path) {}
    fn on_message(&mut self, _text: &str) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {}

#[derive(Debug, Clone)]
pub struct StartInfo {
    pub first_step: usize,
    pub total_steps: usize,
    pub steps_per_epoch: usize,
    pub train_snippets: usize,
    pub resumed_from: Option<PathBuf>,
    pub parameters: usize,
    /// The time budget, if any (the run ends at whichever of it and `total_steps` comes first).
    pub max_minutes: Option<f64>,
}

/// How a run ended.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    pub steps: usize,
    pub epochs_completed: f64,
    pub elapsed_seconds: f64,
    pub first_validation: Option<ValidationRecord>,
    pub last_validation: Option<ValidationRecord>,
    pub last_checkpoint: PathBuf,
    pub mean_compute_s: f64,
    pub mean_data_wait_s: f64,
}

/// Adam with the run's β1, β2 and ε.
pub fn adam(config: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new()
        .with_beta_1(config.adam_beta1)
        .with_beta_2(config.adam_beta2)
        .with_epsilon(config.adam_epsilon)
        .init()
}

/// Logs a validation and tells the observer.
fn report(log: &mut RunLog, observer: &mut dyn Observer, v: &ValidationRecord) -> Result<()> {
    log.write(&Record::Validation(v.clone()))?;
    observer.on_validation(v);
    Ok(())
}

fn terms(bd: &LossBreakdown) -> String {
    format!(
        "photometric {:.4e} / {:.4e}, depth consistency {:.4e} / {:.4e}, smoothness {:.4e}",
        bd.photometric_forward,
        bd.photometric_backward,
        bd.depth_consistency_forward,
        bd.depth_consistency_backward,
        bd.smoothness
    )
}

/// Trains `config` on `paths.data`, or continues the run in `paths.run` when `resume` (then
/// the run's saved config is used, with `budget` overriding its `max_steps`/`max_minutes`).
/// `eval` adds Eigen metrics to every validation.
pub fn train(
    config: &TrainConfig,
    paths: &RunPaths,
    eval: Option<&EvalSet>,
    resume: bool,
    device: &Device,
    observer: &mut dyn Observer,
) -> Result<TrainSummary> {
    let run = &paths.run;
    std::fs::create_dir_all(run).map_err(|e| TrainError::io("create", run, e))?;
    let existing = Checkpoint::latest(run, resume)?;
    let (config, mut model, mut optim, mut state, resumed_from) = match (resume, existing) {
        (false, Some(c)) => {
            return Err(TrainError::checkpoint(
                &c.dir,
                "the run folder already holds checkpoints: pass --resume to continue it, or \
                 choose another folder (nothing was changed)",
            ))
        }
        (true, None) => {
            return Err(TrainError::checkpoint(
                run,
                "--resume: the run folder holds no checkpoint",
            ))
        }
        (true, Some(c)) => {
            let mut saved = c.config.clone();
            saved.max_steps = config.max_steps.or(saved.max_steps);
            saved.max_minutes = config.max_minutes.or(saved.max_minutes);
            saved.validate()?;
            let model = c.model(device)?;
            let optim = c.optimizer(adam(&saved))?;
            (saved, model, optim, c.state.clone(), Some(c.dir.clone()))
        }
        (false, None) => {
            config.validate()?;
            device.seed(config.seed);
            let model = MonobaModel::new(&config.model, device);
            let state = TrainState {
                step: 0,
                epoch: 0,
                step_in_epoch: 0,
                seed: config.seed,
                elapsed_seconds: 0.0,
                last_loss: None,
            };
            (config.clone(), model, adam(config), state, None)
        }
    };
    write_atomic(
        &run.join(checkpoint::CONFIG_FILE),
        config.to_json().as_bytes(),
    )?;

    let train_set = Arc::new(SnippetDataset::open(
        &paths.data,
        "train.txt",
        config.cache_mib,
    )?);
    let (w, h) = train_set.size();
    let m = &config.model;
    let factor = loss_resolution_factor((w as usize, h as usize), (m.width, m.height));
    if factor.is_none() || train_set.snippet_frames() != m.snippet_frames {
        return Err(TrainError::bad_input(
            &paths.data,
            format!(
                "prepared at {w}x{h} with {}-frame snippets, the config trains at {}x{} with {} \
                 frames: run `monoba prepare --width {} --height {}` (or twice that size, for \
                 loss images at the super-resolved size) or change the config",
                train_set.snippet_frames(),
                m.width,
                m.height,
                m.snippet_frames,
                m.width,
                m.height
            ),
        ));
    }
    if factor == Some(2) {
        observer.on_message(&format!(
            "frames prepared at {w}x{h}: the network sees their 2x2 means at {}x{}, the loss \
             compares the {w}x{h} frames",
            m.width, m.height
        ));
    }
    let val_set = if config.val_snippets == 0 {
        None
    } else {
        match SnippetDataset::open(&paths.data, "val.txt", config.cache_mib) {
            Ok(v) => Some(v),
            Err(e) => {
                observer.on_message(&format!("no validation loss: {e}"));
                None
            }
        }
    };
    let per_epoch = steps_per_epoch(train_set.len(), config.batch_size);
    if per_epoch == 0 {
        return Err(TrainError::bad_input(
            &paths.data.join("train.txt"),
            format!(
                "{} snippets, fewer than one batch of {}",
                train_set.len(),
                config.batch_size
            ),
        ));
    }
    let total_steps = (config.epochs * per_epoch).min(config.max_steps.unwrap_or(usize::MAX));
    let mut log = RunLog::open(run, resumed_from.as_ref().map(|_| state.step))?;
    observer.on_start(&StartInfo {
        first_step: state.step,
        total_steps,
        steps_per_epoch: per_epoch,
        train_snippets: train_set.len(),
        resumed_from: resumed_from.clone(),
        parameters: model.num_params(),
        max_minutes: config.max_minutes,
    });

    let validate = |model: &MonobaModel, step: usize, elapsed: f64| -> Result<ValidationRecord> {
        let t0 = Instant::now();
        let predictor = DepthPredictor::new(&model.depth, config.model.clone());
        let report = eval.map(|e| e.evaluate(&predictor)).transpose()?;
        if let Some(e) = eval {
            let sample_dir = run.join("samples");
            std::fs::create_dir_all(&sample_dir)
                .map_err(|err| TrainError::io("create", &sample_dir, err))?;
            let disp = predictor.inverse_depth(&e.images[..1], 1);
            let png = sample_dir.join(format!("step-{step:08}.png"));
            colorize_inverse_depth(&disp[0])
                .save(&png)
                .map_err(|err| TrainError::bad_input(&png, err.to_string()))?;
        }
        let val_loss = match &val_set {
            Some(v) => validation_loss(
                model,
                &config.model,
                v,
                config.val_snippets,
                config.batch_size,
            )?,
            None => None,
        };
        Ok(ValidationRecord {
            step,
            elapsed_s: elapsed,
            images: report.as_ref().map_or(0, |r| r.images),
            metrics: report.map(|r| r.mean),
            val_loss,
            seconds: t0.elapsed().as_secs_f64(),
        })
    };

    let save = |model: &MonobaModel, optim: &ModuleOptimizer, state: &TrainState| {
        checkpoint::save(run, model, optim, state, &config, config.keep_checkpoints)
    };
    let mut first_validation = None;
    if resumed_from.is_none() {
        let v = validate(&model, 0, 0.0)?;
        report(&mut log, observer, &v)?;
        first_validation = Some(v);
    }
    let mut last_checkpoint = match &resumed_from {
        Some(d) => d.clone(),
        None => save(&model, &optim, &state)?,
    };

    let options = LoaderOptions {
        batch_size: config.batch_size,
        seed: config.seed,
        augmentation: config.augment.then_some((
            (config.contrast_min, config.contrast_max),
            config.brightness,
        )),
        prefetch: config.prefetch_batches,
    };
    let step_threads = config.resolved_step_threads(device);
    let mut loader = Loader::start(train_set.clone(), options, state.epoch, state.step_in_epoch);
    let session_start = Instant::now();
    let elapsed_before = state.elapsed_seconds;
    let elapsed = || elapsed_before + session_start.elapsed().as_secs_f64();
    let mut last_ckpt_time = Instant::now();
    let (mut compute_sum, mut wait_sum, mut steps_here) = (0.0, 0.0, 0usize);
    let out_of_time = |e: f64| config.max_minutes.is_some_and(|m| e >= m * 60.0);

    while state.step < total_steps && !out_of_time(elapsed()) {
        let t_wait = Instant::now();
        let loaded = loader.next_batch()?;
        let data_wait_s = t_wait.elapsed().as_secs_f64();
        debug_assert_eq!(
            (loaded.epoch, loaded.step_in_epoch),
            (state.epoch, state.step_in_epoch)
        );
        let t0 = Instant::now();
        let lr = config.learning_rate_at(loaded.epoch, state.step, elapsed());
        let batch = to_batch(
            &loaded.host,
            config.model.width,
            config.model.height,
            device,
        );
        let (grads, mut bd) = objective_gradients(&model, &batch, step_threads, &config.model);
        if paths.inject_nan_at_step == Some(state.step + 1) {
            bd.total = f64::NAN;
        }
        if !bd.total.is_finite() {
            return Err(TrainError::NonFinite {
                step: state.step + 1,
                epoch: loaded.epoch,
                value: bd.total,
                terms: terms(&bd),
                last: format!(": {}", last_checkpoint.display()),
            });
        }
        model = optim.step(lr, model, grads);
        let compute_s = t0.elapsed().as_secs_f64();
        state.step += 1;
        state.step_in_epoch = loaded.step_in_epoch + 1;
        state.epoch = loaded.epoch;
        if state.step_in_epoch == per_epoch {
            state.epoch += 1;
            state.step_in_epoch = 0;
        }
        state.last_loss = Some(bd.total);
        state.elapsed_seconds = elapsed();
        compute_sum += compute_s;
        wait_sum += data_wait_s;
        steps_here += 1;
        let record = StepRecord {
            step: state.step,
            epoch: loaded.epoch,
            learning_rate: lr,
            loss: bd.total,
            photometric_forward: bd.photometric_forward,
            photometric_backward: bd.photometric_backward,
            depth_consistency_forward: bd.depth_consistency_forward,
            depth_consistency_backward: bd.depth_consistency_backward,
            smoothness: bd.smoothness,
            scale_limit: bd.scale_limit,
            data_wait_s,
            data_load_s: loaded.load_seconds,
            compute_s,
            elapsed_s: state.elapsed_seconds,
        };
        log.write(&Record::Step(record.clone()))?;
        observer.on_step(&record);

        let finishing = state.step >= total_steps || out_of_time(elapsed());
        if state.step % config.validate_every_steps == 0 && !finishing {
            let v = validate(&model, state.step, elapsed())?;
            report(&mut log, observer, &v)?;
            let _ = curves::plot(&crate::log::read(log.path())?, &run.join("curves.png"));
        }
        let ckpt_due = state.step % config.checkpoint_every_steps == 0
            || last_ckpt_time.elapsed().as_secs_f64() >= config.checkpoint_every_minutes * 60.0;
        if ckpt_due && !finishing {
            state.elapsed_seconds = elapsed();
            last_checkpoint = save(&model, &optim, &state)?;
            last_ckpt_time = Instant::now();
            observer.on_checkpoint(&last_checkpoint);
        }
    }
    drop(loader);
    state.elapsed_seconds = elapsed();
    last_checkpoint = save(&model, &optim, &state)?;
    observer.on_checkpoint(&last_checkpoint);
    let v = validate(&model, state.step, state.elapsed_seconds)?;
    report(&mut log, observer, &v)?;
    let last_validation = Some(v);
    let with_text = curves::plot(&crate::log::read(log.path())?, &run.join("curves.png"))?;
    if !with_text {
        observer
            .on_message("curves.png drawn without text: no TrueType font found (set MONOBA_FONT)");
    }
    let n = steps_here.max(1) as f64;
    Ok(TrainSummary {
        steps: state.step,
        epochs_completed: state.step as f64 / per_epoch as f64,
        elapsed_seconds: state.elapsed_seconds,
        first_validation,
        last_validation,
        last_checkpoint,
        mean_compute_s: compute_sum / n,
        mean_data_wait_s: wait_sum / n,
    })
}
