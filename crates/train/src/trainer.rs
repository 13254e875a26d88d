//! The training loop as a [`Run`]: Adam on the paper's objective, with the step schedule,
//! budgets, periodic validation and crash-safe checkpoints. [`Run::new`] starts a run and
//! [`Run::resume`] continues one from its own saved config; [`Run::step`], [`Run::validate`]
//! and [`Run::checkpoint`] are the loop's parts, [`Run::train`] the loop. Progress goes to an
//! [`Observer`] (the CLI draws its progress bar from it); everything else to the run folder:
//!
//! ```text
//! RUN/config.json   RUN/log.jsonl   RUN/curves.png   RUN/samples/step-*.png
//! RUN/checkpoints/  (see crate::checkpoint)
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Device;
use monoba_core::{objective_gradients_of_part, LossBreakdown, MonobaModel};

use crate::batcher::{loss_resolution_factor, to_batch};
use crate::checkpoint::{self, write_atomic, Checkpoint, TrainState};
use crate::dataset::SnippetDataset;
use crate::group::{all_reduce_gradients, weights_checksum, Group, GroupError};
use crate::infer::DepthPredictor;
use crate::loader::{steps_per_epoch, Loader, LoaderOptions};
use crate::log::{Record, RunLog, StepRecord, ValidationRecord};
use crate::validation::{validation_loss, write_sample, EvalSet};
use crate::{curves, Result, TrainConfig, TrainError};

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
    /// Seconds per step in the group's collectives (0 for a process on its own).
    pub mean_communication_s: f64,
    /// Bytes this process sent per step in the group's collectives.
    pub mean_bytes_sent: f64,
}

/// A longer budget for a resumed run: each given limit replaces the saved one.
#[derive(Debug, Clone, Copy, Default)]
pub struct BudgetExtension {
    pub max_steps: Option<usize>,
    pub max_minutes: Option<f64>,
}

/// Faults a test can inject (a genuinely diverging run takes far longer than a test).
#[derive(Debug, Clone, Copy, Default)]
pub struct Faults {
    /// The loss of this step is replaced by NaN.
    pub nan_at_step: Option<usize>,
}

/// The lock file of a run folder (see [`RunLock`]).
pub const LOCK_FILE: &str = "train.lock";

/// One writer per run folder: an exclusive OS lock on `RUN/train.lock`, held while a [`Run`]
/// lives and released by the kernel when the process ends, however it ends (so a `kill -9`
/// never leaves a stale lock). The file holds the holder's pid, for the refusal message.
pub struct RunLock {
    _file: std::fs::File,
}

impl RunLock {
    /// Takes the lock of the run folder `run`, or refuses naming the process that holds it.
    pub fn take(run: &Path) -> Result<Self> {
        use std::io::{Read, Seek, Write};
        let path = run.join(LOCK_FILE);
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&path)
            .map_err(|e| TrainError::io("open", &path, e))?;
        match file.try_lock() {
            Ok(()) => {
                let pid = std::process::id().to_string();
                file.set_len(0)
                    .and_then(|_| file.rewind())
                    .and_then(|_| file.write_all(pid.as_bytes()))
                    .and_then(|_| file.flush())
                    .map_err(|e| TrainError::io("write", &path, e))?;
                Ok(Self { _file: file })
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = match holder.trim() {
                    "" => "another process".to_string(),
                    pid => format!("process {pid}"),
                };
                Err(TrainError::checkpoint(
                    run,
                    format!(
                        "{holder} is training in this run folder ({}); wait for it to end or \
                         stop it (nothing was changed)",
                        path.display()
                    ),
                ))
            }
            Err(std::fs::TryLockError::Error(e)) => Err(TrainError::io("lock", &path, e)),
        }
    }
}

/// `dir` as a checkpoint folder of `run` (`RUN/checkpoints/step-*`), or an error saying what
/// it is instead.
fn checkpoint_of_run(run: &Path, dir: &Path) -> Result<PathBuf> {
    let folder = checkpoint::checkpoints_dir(run);
    let canonical = |p: &Path| p.canonicalize().map_err(|e| TrainError::io("find", p, e));
    let (dir_c, folder_c) = (canonical(dir)?, canonical(&folder)?);
    let is_step = dir_c
        .file_name()
        .is_some_and(|n| n.to_string_lossy().starts_with("step-"));
    if dir_c.parent() != Some(folder_c.as_path()) || !is_step || !dir_c.is_dir() {
        return Err(TrainError::checkpoint(
            dir,
            format!(
                "--resume-from takes a checkpoint folder of this run, one of {}/step-*",
                folder.display()
            ),
        ));
    }
    Ok(folder.join(dir_c.file_name().expect("checked above")))
}

/// The error for a latest checkpoint that cannot be read: the damage, and the newest intact
/// checkpoint with the flag that resumes from it.
fn damaged_latest(run: &Path, damage: TrainError) -> TrainError {
    let latest = checkpoint::latest_dir(run)
        .ok()
        .flatten()
        .unwrap_or_default();
    let intact = Checkpoint::newest_intact(run, &latest).ok().flatten();
    let advice = match intact {
        Some(c) => format!(
            "the newest intact checkpoint is {} (step {}): resume from it with --resume-from {} \
             (the steps after {} are trained again; newer checkpoints are moved aside, not deleted)",
            c.dir.display(),
            c.state.step,
            c.dir.display(),
            c.state.step
        ),
        None => "no earlier checkpoint of the run is intact either; start a new run in another \
                 folder"
            .to_string(),
    };
    TrainError::checkpoint(
        &latest,
        format!("the latest checkpoint cannot be resumed ({damage}); {advice}"),
    )
}

/// Adam with the run's β1, β2 and ε.
pub fn adam(config: &TrainConfig) -> ModuleOptimizer {
    config.optimizer.init()
}

/// Where a run starts: fresh weights or a checkpoint's, with the folder's lock already held.
struct Start {
    model: MonobaModel,
    /// The moving average of the weights, if the config keeps one.
    average: Option<MonobaModel>,
    optim: ModuleOptimizer,
    state: TrainState,
    /// The checkpoint resumed from, if any.
    resumed_from: Option<PathBuf>,
    /// Rank 0's (or a lone process's) hold on the folder; other ranks do not write it.
    lock: Option<RunLock>,
    /// Lines for the user about where the run starts.
    notes: Vec<String>,
}

/// A training run in a run folder, between steps.
pub struct Run<'a> {
    config: TrainConfig,
    run: PathBuf,
    data: PathBuf,
    device: Device,
    eval: Option<&'a EvalSet>,
    /// Always `Some` between calls (taken for the optimiser's step only).
    model: Option<MonobaModel>,
    /// The moving average of the weights (`schedule.weight_average_decay`), validated with.
    average: Option<MonobaModel>,
    optim: ModuleOptimizer,
    state: TrainState,
    train_set: Arc<SnippetDataset>,
    val_set: Option<SnippetDataset>,
    loader: Option<Loader>,
    /// The log, written by rank 0 only.
    log: Option<RunLog>,
    per_epoch: usize,
    total_steps: usize,
    step_threads: usize,
    resumed_from: Option<PathBuf>,
    last_checkpoint: Option<PathBuf>,
    session_start: Instant,
    elapsed_before: f64,
    faults: Faults,
    /// Whether the last [`Trainer::step`] stopped at loading its batch (the model untouched).
    load_failed: bool,
    /// Whether this session's event file has the validation input image.
    input_logged: bool,
    notes: Vec<String>,
    group: Group,
    _lock: Option<RunLock>,
}

impl<'a> Run<'a> {
    /// Starts a new run of `config` on the prepared snippets in `data`, in the folder `run`
    /// (created; it must hold no checkpoint). `eval` adds Eigen metrics to every validation.
    pub fn new(
        config: &TrainConfig,
        data: &Path,
        run: &Path,
        eval: Option<&'a EvalSet>,
        device: &Device,
    ) -> Result<Self> {
        Self::start(config, data, run, eval, device, None, Group::single())
    }

    /// Starts a new run as rank `group.rank()` of a data-parallel group: every rank takes
    /// its part of each global batch of `config.batch_size` snippets, the gradients are
    /// summed over the group, and rank 0 alone writes the run folder (the others only read
    /// `data`). `weights` as for [`Run::new_initialised`]. Every rank must pass the same
    /// config and data.
    pub fn new_member(
        config: &TrainConfig,
        data: &Path,
        run: &Path,
        eval: Option<&'a EvalSet>,
        device: &Device,
        weights: Option<&Checkpoint>,
        group: Group,
    ) -> Result<Self> {
        if let Some(w) = weights {
            Self::check_weights_fit(config, w)?;
        }
        Self::start(config, data, run, eval, device, weights, group)
    }

    /// Starts a new run as [`Run::new`] does, with the networks' weights of `weights` (another
    /// run's checkpoint: pretraining, then fine-tuning) instead of a fresh initialisation; the
    /// optimiser, the schedule and the step count start afresh. The two runs' model settings
    /// must agree (the weights would not fit otherwise); an error names those that differ.
    pub fn new_initialised(
        config: &TrainConfig,
        data: &Path,
        run: &Path,
        eval: Option<&'a EvalSet>,
        device: &Device,
        weights: &Checkpoint,
    ) -> Result<Self> {
        Self::check_weights_fit(config, weights)?;
        Self::start(
            config,
            data,
            run,
            eval,
            device,
            Some(weights),
            Group::single(),
        )
    }

    /// Refuses `weights` whose networks differ from `config`'s, naming the settings.
    fn check_weights_fit(config: &TrainConfig, weights: &Checkpoint) -> Result<()> {
        let mut theirs = config.clone();
        theirs.model = weights.config.model.clone();
        let differ: Vec<String> = config
            .differences(&theirs)
            .into_iter()
            .filter(|p| p.starts_with("model"))
            .collect();
        if !differ.is_empty() {
            return Err(TrainError::checkpoint(
                &weights.dir,
                format!(
                    "its networks differ from this run's in {}: the weights cannot start it",
                    differ.join(", ")
                ),
            ));
        }
        Ok(())
    }

    /// Starts a run; a run folder this start created is removed again when the start fails, so
    /// a failed start leaves no folder of a lock and a config behind.
    fn start(
        config: &TrainConfig,
        data: &Path,
        run: &Path,
        eval: Option<&'a EvalSet>,
        device: &Device,
        weights: Option<&Checkpoint>,
        group: Group,
    ) -> Result<Self> {
        let created = group.is_leader() && !run.exists();
        let started = (|| -> Result<Self> {
            let lock = if group.is_leader() {
                std::fs::create_dir_all(run).map_err(|e| TrainError::io("create", run, e))?;
                let lock = RunLock::take(run)?;
                if let Some(dir) = checkpoint::latest_dir(run)? {
                    return Err(TrainError::checkpoint(
                        &dir,
                        "the run folder already holds checkpoints: pass --resume to continue it, \
                         or choose another folder (nothing was changed)",
                    ));
                }
                Some(lock)
            } else {
                None
            };
            config.validate()?;
            device.seed(config.seed);
            let (model, notes) = match weights {
                None => (MonobaModel::new(&config.model, device), Vec::new()),
                Some(c) => (
                    c.model(device)?,
                    vec![format!(
                        "networks initialised from {} (step {} of its run); optimiser and schedule \
                         start afresh",
                        c.dir.display(),
                        c.state.step
                    )],
                ),
            };
            let state = TrainState {
                step: 0,
                epoch: 0,
                step_in_epoch: 0,
                seed: config.seed,
                elapsed_seconds: 0.0,
                last_loss: None,
                train_snippets: None,
            };
            let average = config.schedule.weight_average_decay.map(|_| model.clone());
            let start = Start {
                model,
                average,
                optim: adam(config),
                state,
                resumed_from: None,
                lock,
                notes,
            };
            Self::open(config.clone(), data, run, eval, device, start, group)
        })();
        if started.is_err() && created {
            let _ = std::fs::remove_dir_all(run);
        }
        started
    }

    /// Continues the run in `run` from its latest checkpoint, or from `from` (an earlier
    /// checkpoint folder of the run, for when the latest is damaged), with the config saved
    /// there (only the budget may be extended: a run's model and objective are its own).
    /// A damaged latest checkpoint is an error naming the newest intact one; resuming `from`
    /// an earlier one moves the newer ones aside and says so.
    pub fn resume(
        data: &Path,
        run: &Path,
        from: Option<&Path>,
        budget: BudgetExtension,
        eval: Option<&'a EvalSet>,
        device: &Device,
    ) -> Result<Self> {
        Self::resume_member(data, run, from, budget, eval, device, Group::single())
    }

    /// Continues a group's run as [`Run::resume`] does: every rank reads the checkpoint from
    /// `run` (a folder that every machine sees, or a copy of rank 0's), rank 0 alone moves
    /// checkpoints aside and writes; the ranks check that they resume the same step and
    /// weights.
    pub fn resume_member(
        data: &Path,
        run: &Path,
        from: Option<&Path>,
        budget: BudgetExtension,
        eval: Option<&'a EvalSet>,
        device: &Device,
        group: Group,
    ) -> Result<Self> {
        let no_checkpoint =
            || TrainError::checkpoint(run, "--resume: the run folder holds no checkpoint");
        if !run.is_dir() {
            return Err(no_checkpoint());
        }
        let lock = match group.is_leader() {
            true => Some(RunLock::take(run)?),
            false => None,
        };
        let mut notes = Vec::new();
        let c = match from {
            Some(dir) => {
                let c = Checkpoint::read(&checkpoint_of_run(run, dir)?, true)?;
                // Rank 0 alone moves the newer checkpoints aside.
                if group.is_leader() {
                    if checkpoint::latest_dir(run)?.as_deref() != Some(c.dir.as_path()) {
                        notes.push(format!(
                            "resuming from {} (step {}), not from the run's latest checkpoint",
                            c.dir.display(),
                            c.state.step
                        ));
                    }
                    notes.extend(checkpoint::rewind_to(run, &c.dir)?);
                }
                c
            }
            None => match Checkpoint::latest(run, true) {
                Ok(Some(c)) => c,
                Ok(None) => return Err(no_checkpoint()),
                Err(damage) => return Err(damaged_latest(run, damage)),
            },
        };
        let mut config = c.config.clone();
        config.budget.max_steps = budget.max_steps.or(config.budget.max_steps);
        config.budget.max_minutes = budget.max_minutes.or(config.budget.max_minutes);
        config.validate()?;
        let model = c.model(device)?;
        let average = match (config.schedule.weight_average_decay, c.average(device)?) {
            (Some(_), Some(average)) => Some(average),
            (Some(_), None) => Some(model.clone()),
            (None, _) => None,
        };
        let start = Start {
            model,
            average,
            optim: c.optimizer(adam(&config))?,
            state: c.state.clone(),
            resumed_from: Some(c.dir),
            lock,
            notes,
        };
        Self::open(config, data, run, eval, device, start, group)
    }

    /// Injects `faults` (tests only).
    #[doc(hidden)]
    pub fn with_faults(mut self, faults: Faults) -> Self {
        self.faults = faults;
        self
    }

    fn open(
        config: TrainConfig,
        data: &Path,
        run: &Path,
        eval: Option<&'a EvalSet>,
        device: &Device,
        start: Start,
        group: Group,
    ) -> Result<Self> {
        let Start {
            model,
            average,
            optim,
            mut state,
            resumed_from,
            lock,
            notes: start_notes,
        } = start;
        if group.nodes() > config.batch_size {
            return Err(TrainError::BadConfig {
                name: "--nodes",
                value: group.nodes().to_string(),
                reason: format!(
                    "more processes than snippets in a batch ({}): each takes a part of it",
                    config.batch_size
                ),
            });
        }
        let cache = config.system.cache_mib;
        let train_set = Arc::new(SnippetDataset::open(data, "train.txt", cache)?);
        let mut notes = start_notes;
        let (w, h) = train_set.size();
        let input = &config.model.input;
        let factor = loss_resolution_factor((w as usize, h as usize), (input.width, input.height));
        if factor.is_some() && train_set.snippet_frames() != input.snippet_frames {
            return Err(TrainError::bad_input(
                data,
                format!(
                    "prepared with {}-frame snippets, the config trains on {}-frame ones: train \
                     with `--set model.input.snippet_frames={}`, or prepare with \
                     `--snippet-frames {}`",
                    train_set.snippet_frames(),
                    input.snippet_frames,
                    train_set.snippet_frames(),
                    input.snippet_frames
                ),
            ));
        }
        if factor.is_none() || train_set.snippet_frames() != input.snippet_frames {
            return Err(TrainError::bad_input(
                data,
                format!(
                    "prepared at {w}x{h} with {}-frame snippets, the config trains at {}x{} with \
                     {} frames: run `monoba prepare --width {} --height {}` (or twice that size, \
                     for loss images at the super-resolved size) or change the config",
                    train_set.snippet_frames(),
                    input.width,
                    input.height,
                    input.snippet_frames,
                    input.width,
                    input.height
                ),
            ));
        }
        if factor == Some(2) {
            notes.push(format!(
                "frames prepared at {w}x{h}: the network sees their 2x2 means at {}x{}, the \
                 loss compares the {w}x{h} frames",
                input.width, input.height
            ));
        }
        let val_set = if config.validation.snippets == 0 {
            None
        } else {
            match SnippetDataset::open(data, "val.txt", cache) {
                Ok(v) => Some(v),
                Err(e) => {
                    notes.push(format!("no validation loss: {e}"));
                    None
                }
            }
        };
        let per_epoch = steps_per_epoch(train_set.len(), config.batch_size);
        if per_epoch == 0 {
            return Err(TrainError::bad_input(
                &data.join("train.txt"),
                format!(
                    "{} snippets, fewer than one batch of {}",
                    train_set.len(),
                    config.batch_size
                ),
            ));
        }
        let budget = &config.budget;
        let total_steps = (budget.epochs * per_epoch).min(budget.max_steps.unwrap_or(usize::MAX));
        if let Some(n) = state.train_snippets.filter(|&n| n != train_set.len()) {
            return Err(TrainError::bad_input(
                &data.join("train.txt"),
                format!(
                    "{} training snippets, and the run resumed trained on {n}: --resume takes \
                     the run's own --data (to train on other data, start a new run with \
                     --init-from {})",
                    train_set.len(),
                    run.display()
                ),
            ));
        }
        if state.step > 0 && budget.max_steps.is_some_and(|m| m < state.step) {
            return Err(TrainError::BadConfig {
                name: "--max-steps",
                value: budget.max_steps.unwrap_or(0).to_string(),
                reason: format!(
                    "the run is at step {} already: give more steps, or none to keep its budget",
                    state.step
                ),
            });
        }
        state.train_snippets = Some(train_set.len());
        // Written once the data and the budget are known to fit: a start that fails leaves the
        // saved config as it was.
        if group.is_leader() {
            write_atomic(
                &run.join(checkpoint::CONFIG_FILE),
                config.to_json().as_bytes(),
            )?;
        }
        let log = if group.is_leader() {
            let resumed_at = resumed_from.as_ref().map(|_| state.step);
            let (log, log_note) = RunLog::open(run, resumed_at)?;
            let log = match config.system.tensorboard {
                true => log.with_tensorboard(run, resumed_at.map(|s| s + 1))?,
                false => log,
            };
            notes.extend(log_note);
            Some(log)
        } else {
            None
        };
        agree_on_start(&group, &config, &state, &model, train_set.len())?;
        let step_threads = config.resolved_step_threads(device);
        let elapsed_before = state.elapsed_seconds;
        Ok(Self {
            config,
            run: run.to_path_buf(),
            data: data.to_path_buf(),
            device: device.clone(),
            eval,
            model: Some(model),
            average,
            optim,
            state,
            train_set,
            val_set,
            loader: None,
            log,
            per_epoch,
            total_steps,
            step_threads,
            last_checkpoint: resumed_from.clone(),
            resumed_from,
            session_start: Instant::now(),
            elapsed_before,
            faults: Faults::default(),
            load_failed: false,
            input_logged: false,
            notes,
            group,
            _lock: lock,
        })
    }

    /// The run's config (for a resumed run, the saved one with the budget extended).
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The model as trained so far.
    pub fn model(&self) -> &MonobaModel {
        self.model
            .as_ref()
            .expect("a run holds its model between steps")
    }

    /// The moving average of the weights, if the run keeps one.
    pub fn average(&self) -> Option<&MonobaModel> {
        self.average.as_ref()
    }

    /// What the run validates and predicts with: the weights' average if it keeps one, else
    /// the model.
    pub fn prediction_model(&self) -> &MonobaModel {
        self.average.as_ref().unwrap_or_else(|| self.model())
    }

    /// Steps taken so far, over resumes.
    pub fn steps(&self) -> usize {
        self.state.step
    }

    /// Training seconds so far, over resumes.
    pub fn elapsed(&self) -> f64 {
        self.elapsed_before + self.session_start.elapsed().as_secs_f64()
    }

    /// Whether the budget (epochs, steps or minutes) is spent.
    pub fn finished(&self) -> bool {
        let out_of_time = self
            .config
            .budget
            .max_minutes
            .is_some_and(|m| self.elapsed() >= m * 60.0);
        self.state.step >= self.total_steps || out_of_time
    }

    /// What the run starts from.
    pub fn start_info(&self) -> StartInfo {
        StartInfo {
            first_step: self.state.step,
            total_steps: self.total_steps,
            steps_per_epoch: self.per_epoch,
            train_snippets: self.train_set.len(),
            resumed_from: self.resumed_from.clone(),
            parameters: self.model().num_params(),
            max_minutes: self.config.budget.max_minutes,
        }
    }

    /// One optimiser step on the next batch, logged. A non-finite objective stops the run
    /// with an error naming the last checkpoint (the model is not updated).
    pub fn step(&mut self) -> Result<StepRecord> {
        let loader = match &mut self.loader {
            Some(l) => l,
            None => {
                let c = &self.config;
                let options = LoaderOptions {
                    batch_size: c.batch_size,
                    seed: c.seed,
                    augmentation: c.augment.ranges(),
                    prefetch: c.system.prefetch_batches,
                    part: (self.group.nodes() > 1).then(|| (self.group.rank(), self.group.nodes())),
                };
                let (epoch, at) = (self.state.epoch, self.state.step_in_epoch);
                self.loader
                    .insert(Loader::start(self.train_set.clone(), options, epoch, at))
            }
        };
        let t_wait = Instant::now();
        self.load_failed = true;
        let loaded = loader.next_batch()?;
        self.load_failed = false;
        let data_wait_s = t_wait.elapsed().as_secs_f64();
        debug_assert_eq!(
            (loaded.epoch, loaded.step_in_epoch),
            (self.state.epoch, self.state.step_in_epoch)
        );
        let t0 = Instant::now();
        let comm_before = self.group.stats().seconds;
        let mut lr = self
            .config
            .learning_rate_at(loaded.epoch, self.state.step, self.elapsed());
        if self.group.nodes() > 1 {
            // A time-based schedule reads the clock: rank 0's reading counts.
            lr = self.group.leader_values(&[lr])?[0];
        }
        let input = &self.config.model.input;
        let batch = to_batch(&loaded.host, input.width, input.height, &self.device);
        let (mut grads, mut terms) = objective_gradients_of_part(
            self.model(),
            &batch,
            self.step_threads,
            &self.config.objective,
            &self.group,
            self.config.batch_size,
        );
        if self.group.nodes() > 1 {
            if let Some(failure) = self.group.failure() {
                return Err(failure.into());
            }
            all_reduce_gradients(&self.group, self.model(), &mut grads)?;
            terms = sum_over_group(&self.group, &terms)?;
        }
        if self.faults.nan_at_step == Some(self.state.step + 1) {
            terms.total = f64::NAN;
        }
        if !terms.total.is_finite() {
            let last = self
                .last_checkpoint
                .as_ref()
                .map_or(String::new(), |c| format!(": {}", c.display()));
            return Err(TrainError::NonFinite {
                step: self.state.step + 1,
                epoch: loaded.epoch,
                value: terms.total,
                terms: format!(
                    "photometric {:.4e} / {:.4e}, depth consistency {:.4e} / {:.4e}, \
                     smoothness {:.4e}",
                    terms.photometric_forward,
                    terms.photometric_backward,
                    terms.depth_consistency_forward,
                    terms.depth_consistency_backward,
                    terms.smoothness
                ),
                last,
            });
        }
        let model = self
            .model
            .take()
            .expect("a run holds its model between steps");
        let model = self.optim.step(lr, model, grads);
        if let (Some(decay), Some(average)) = (
            self.config.schedule.weight_average_decay,
            self.average.take(),
        ) {
            let d = crate::average::decay_after(decay, self.state.step);
            self.average = Some(crate::average::blend(average, &model, d));
        }
        self.model = Some(model);
        let communication_s = self.group.stats().seconds - comm_before;
        let compute_s = t0.elapsed().as_secs_f64() - communication_s;
        let state = &mut self.state;
        state.step += 1;
        state.step_in_epoch = loaded.step_in_epoch + 1;
        state.epoch = loaded.epoch;
        if state.step_in_epoch == self.per_epoch {
            state.epoch += 1;
            state.step_in_epoch = 0;
        }
        state.last_loss = Some(terms.total);
        state.elapsed_seconds = self.elapsed_before + self.session_start.elapsed().as_secs_f64();
        let record = StepRecord {
            step: state.step,
            epoch: loaded.epoch,
            learning_rate: lr,
            terms,
            data_wait_s,
            data_load_s: loaded.load_seconds,
            compute_s,
            communication_s,
            elapsed_s: state.elapsed_seconds,
        };
        if let Some(log) = &mut self.log {
            log.write(&Record::Step(record.clone()))?;
        }
        Ok(record)
    }

    /// Validates the model as it is (its weights' average, if the run keeps one): Eigen
    /// metrics on the evaluation split (if any), a sample depth image, and the objective on
    /// the validation snippets; logged.
    pub fn validate(&mut self) -> Result<ValidationRecord> {
        let t0 = Instant::now();
        let elapsed = if self.state.step == 0 {
            0.0
        } else {
            self.elapsed()
        };
        let validated = self.prediction_model();
        let predictor = DepthPredictor::new(&validated.depth, self.config.model.clone());
        let report = self.eval.map(|e| e.evaluate(&predictor)).transpose()?;
        let mut sample = None;
        if let Some(e) = self.eval {
            let written = write_sample(&predictor, e, &self.run.join("samples"), self.state.step)?;
            if self.log.is_some() {
                let mut images = vec![(
                    "validation/inverse_depth",
                    written.png,
                    written.width,
                    written.height,
                )];
                // The input does not change: once per session.
                if !self.input_logged {
                    let input = &e.images[0];
                    let mut encoded = Vec::new();
                    input
                        .write_to(
                            &mut std::io::Cursor::new(&mut encoded),
                            image::ImageFormat::Png,
                        )
                        .map_err(|err| {
                            TrainError::bad_input(
                                &e.split,
                                format!("its first frame as PNG: {err}"),
                            )
                        })?;
                    images.push(("validation/input", encoded, input.width(), input.height()));
                }
                sample = Some(images);
            }
        }
        let val_loss = match &self.val_set {
            Some(v) => {
                validation_loss(validated, &self.config, v, self.config.validation.snippets)?
            }
            None => None,
        };
        let record = ValidationRecord {
            step: self.state.step,
            elapsed_s: elapsed,
            images: report.as_ref().map_or(0, |r| r.images),
            by_range: report.as_ref().map(|r| r.by_range.clone()),
            metrics: report.map(|r| r.mean),
            val_loss,
            seconds: t0.elapsed().as_secs_f64(),
        };
        if let Some(log) = &mut self.log {
            log.write(&Record::Validation(record.clone()))?;
            for (tag, png, w, h) in sample.into_iter().flatten() {
                log.image(record.step, tag, png, w, h)?;
                self.input_logged |= tag == "validation/input";
            }
        }
        Ok(record)
    }

    /// Writes a checkpoint of the model, optimiser and state (crash-safe) and returns its folder.
    /// In a group every rank calls it: the ranks check that their weights are still equal,
    /// and rank 0 writes (the others return the folder rank 0 writes).
    pub fn checkpoint(&mut self) -> Result<PathBuf> {
        if self.state.step > 0 || self.resumed_from.is_some() {
            self.state.elapsed_seconds = self.elapsed();
        }
        if self.group.nodes() > 1 {
            let mine = [f64::from(weights_checksum(self.model()))];
            if let Some((r, ..)) = first_disagreement(&self.group, &mine)? {
                return Err(GroupError::Mismatch(format!(
                    "rank {r}'s weights differ from rank 0's at step {}: the machines compute \
                     differently (another build or vector unit?)",
                    self.state.step
                ))
                .into());
            }
            if !self.group.is_leader() {
                let dir = checkpoint::step_dir(&self.run, self.state.step);
                self.last_checkpoint = Some(dir.clone());
                return Ok(dir);
            }
        }
        let dir = checkpoint::save(
            &self.run,
            self.model(),
            self.average.as_ref(),
            &self.optim,
            &self.state,
            &self.config,
            self.config.checkpoints.keep,
        )?;
        self.last_checkpoint = Some(dir.clone());
        Ok(dir)
    }

    /// Redraws `RUN/curves.png` from the log; `false` if drawn without text (no font found).
    pub fn plot(&self) -> Result<bool> {
        match &self.log {
            Some(log) => curves::plot(&crate::log::read(log.path())?, &self.run.join("curves.png")),
            None => Ok(true),
        }
    }

    /// This process's group (a group of one unless started as a member).
    pub fn group(&self) -> &Group {
        &self.group
    }

    /// The prepared data folder this run trains on.
    pub fn data(&self) -> &Path {
        &self.data
    }

    /// Trains until the budget is spent: a validation and a checkpoint at the start of a new
    /// run, validations and checkpoints at their intervals, and both at the end.
    pub fn train(mut self, observer: &mut dyn Observer) -> Result<TrainSummary> {
        for note in std::mem::take(&mut self.notes) {
            observer.on_message(&note);
        }
        observer.on_start(&self.start_info());
        let mut first_validation = None;
        let leader = self.group.is_leader();
        if self.resumed_from.is_none() {
            if leader {
                let v = self.validate()?;
                observer.on_validation(&v);
                first_validation = Some(v);
            }
            self.checkpoint()?;
        }
        // Training time excludes the first validation and checkpoint.
        self.session_start = Instant::now();
        let mut last_ckpt_time = Instant::now();
        let (mut compute_sum, mut wait_sum, mut comm_sum, mut steps_here) = (0.0, 0.0, 0.0, 0usize);
        let (validate_every, checkpoints) = (
            self.config.validation.every_steps,
            self.config.checkpoints.clone(),
        );
        let bytes_before = self.group.stats().bytes_sent;
        // In a group, rank 0's clock decides the time budget and timed checkpoints.
        let mut finishing = self.leader_flags([self.finished(), false])?[0];
        while !finishing {
            let record = match self.step() {
                Ok(r) => r,
                Err(e) => return Err(self.keep_work_on_data_error(e)),
            };
            compute_sum += record.compute_s;
            wait_sum += record.data_wait_s;
            comm_sum += record.communication_s;
            steps_here += 1;
            observer.on_step(&record);
            let step = record.step;
            let due = step % checkpoints.every_steps == 0
                || last_ckpt_time.elapsed().as_secs_f64() >= checkpoints.every_minutes * 60.0;
            let [finished, due] = self.leader_flags([self.finished(), due])?;
            finishing = finished;
            if step % validate_every == 0 && !finishing && leader {
                let v = self.validate()?;
                observer.on_validation(&v);
                let _ = self.plot();
            }
            if due && !finishing {
                let dir = self.checkpoint()?;
                last_ckpt_time = Instant::now();
                observer.on_checkpoint(&dir);
            }
        }
        self.loader = None;
        let last_checkpoint = self.checkpoint()?;
        observer.on_checkpoint(&last_checkpoint);
        let last_validation = match leader {
            true => Some(self.validate()?),
            false => None,
        };
        if let Some(v) = &last_validation {
            observer.on_validation(v);
        }
        if !self.plot()? {
            observer.on_message(
                "curves.png drawn without text: no TrueType font found (set MONOBA_FONT)",
            );
        }
        let n = steps_here.max(1) as f64;
        Ok(TrainSummary {
            steps: self.state.step,
            epochs_completed: self.state.step as f64 / self.per_epoch as f64,
            elapsed_seconds: self.state.elapsed_seconds,
            first_validation,
            last_validation,
            last_checkpoint,
            mean_compute_s: compute_sum / n,
            mean_data_wait_s: wait_sum / n,
            mean_communication_s: comm_sum / n,
            mean_bytes_sent: (self.group.stats().bytes_sent - bytes_before) as f64 / n,
        })
    }

    /// A lone process whose loader failed (a bad frame) holds a good model of its last step: it
    /// is checkpointed (unless it is already), and the error says where. Any other error, or a
    /// group (whose other ranks are mid-step), returns `e` as it is.
    fn keep_work_on_data_error(&mut self, e: TrainError) -> TrainError {
        if !self.load_failed || self.group.nodes() > 1 {
            return e;
        }
        let step = self.state.step;
        let saved = checkpoint::step_dir(&self.run, step);
        let checkpoint = if self.last_checkpoint.as_ref() == Some(&saved) {
            saved
        } else {
            self.loader = None;
            match self.checkpoint() {
                Ok(dir) => dir,
                Err(_) => return e,
            }
        };
        TrainError::DataStopped {
            source: Box::new(e),
            step,
            next: step + 1,
            checkpoint,
        }
    }

    /// `flags` as rank 0 has them (a lone process's own).
    fn leader_flags(&self, flags: [bool; 2]) -> Result<[bool; 2]> {
        if self.group.nodes() == 1 {
            return Ok(flags);
        }
        let v = self
            .group
            .leader_values(&flags.map(|f| f64::from(u8::from(f))))?;
        Ok([v[0] != 0.0, v[1] != 0.0])
    }
}

/// The group's terms: every rank's, summed in rank order (the same sum on every rank).
fn sum_over_group(group: &Group, terms: &LossBreakdown) -> Result<LossBreakdown> {
    let t = terms;
    let mine = [
        t.photometric_forward,
        t.photometric_backward,
        t.depth_consistency_forward,
        t.depth_consistency_backward,
        t.smoothness,
        t.scale_limit,
        t.total,
    ];
    let all = group.all_gather_f64(&mine)?;
    let mut sum = LossBreakdown::default();
    for r in all.chunks_exact(mine.len()) {
        sum += &LossBreakdown {
            photometric_forward: r[0],
            photometric_backward: r[1],
            depth_consistency_forward: r[2],
            depth_consistency_backward: r[3],
            smoothness: r[4],
            scale_limit: r[5],
            total: r[6],
        };
    }
    Ok(sum)
}

/// The ranks of a group check, before the first step, that they train the same run: the
/// config (its system part aside, which may differ per machine), the training snippets, the
/// step they start from and the weights.
fn agree_on_start(
    group: &Group,
    config: &TrainConfig,
    state: &TrainState,
    model: &MonobaModel,
    snippets: usize,
) -> Result<()> {
    if group.nodes() == 1 {
        return Ok(());
    }
    let mut recipe: serde_json::Value =
        serde_json::from_str(&config.to_json()).expect("a config's JSON reads back");
    if let Some(fields) = recipe.as_object_mut() {
        fields.remove("system");
    }
    let recipe = crc32fast::hash(recipe.to_string().as_bytes());
    let mine = [
        f64::from(recipe),
        snippets as f64,
        state.step as f64,
        f64::from(weights_checksum(model)),
    ];
    let what = [
        "config",
        "number of training snippets",
        "starting step",
        "weights",
    ];
    if let Some((r, i, theirs, ours)) = first_disagreement(group, &mine)? {
        return Err(GroupError::Mismatch(format!(
            "rank {r}'s {} differs from rank 0's ({theirs} against {ours}): every process must \
             train the same run on the same data",
            what[i]
        ))
        .into());
    }
    Ok(())
}

/// Gathers every rank's `mine` and returns the first rank, index and value (with rank 0's)
/// that differ from rank 0's; `None` when all agree.
fn first_disagreement(group: &Group, mine: &[f64]) -> Result<Option<(usize, usize, f64, f64)>> {
    let all = group.all_gather_f64(mine)?;
    let lead = &all[..mine.len()];
    Ok(all
        .chunks_exact(mine.len())
        .enumerate()
        .find_map(|(r, theirs)| {
            (0..mine.len())
                .find(|&i| theirs[i] != lead[i])
                .map(|i| (r, i, theirs[i], lead[i]))
        }))
}
