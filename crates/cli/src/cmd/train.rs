use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use monoba_train::checkpoint::Checkpoint;
use monoba_train::group::{Group, GroupOptions};
use monoba_train::log::{StepRecord, ValidationRecord};
use monoba_train::trainer::{BudgetExtension, Observer, Run, StartInfo};
use monoba_train::validation::EvalSet;
use monoba_train::TrainConfig;

use crate::device::{describe, device, DeviceArg};

#[derive(Clone, Copy, clap::ValueEnum, Debug)]
pub enum Preset {
    /// The paper: 128x416, batch 4, DispNet + SR, 20 epochs (lr 1e-4, 1e-5 after 15).
    Paper,
    /// The paper's 192x640 setting, batch 3.
    Paper192x640,
    /// Sized for a CPU: 32x104, a quarter of the channels, lr 1e-3, pose scale 0.1, 12 minutes.
    CpuDemo,
    /// A user's own clip: cpu-demo's network and size, with what a short real clip needs
    /// (docs/training.md, "The own-clip preset").
    OwnClip,
}

/// Options of training, shared by `train` and `demo`. The flags people use are here; every
/// other setting of the config tree is reached with `--set path=value`.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainFlags {
    /// The starting configuration (the flags below override it) [default: paper].
    #[arg(long, value_enum, help_heading = "Configuration")]
    pub preset: Option<Preset>,
    /// A JSON config (as saved in a run's config.json) instead of a preset.
    #[arg(long, conflicts_with = "preset", help_heading = "Configuration")]
    pub config: Option<PathBuf>,
    /// Any setting by its path in the config tree, with a JSON value, e.g.
    /// `--set objective.extensions.auto_mask=true` (docs/training.md lists the tree);
    /// repeatable, applied before the flags below.
    #[arg(
        long = "set",
        value_name = "PATH=VALUE",
        help_heading = "Configuration"
    )]
    pub set: Vec<String>,

    /// Input width of the networks (the prepared frames' width).
    #[arg(long, help_heading = "Input")]
    pub width: Option<usize>,
    /// Input height of the networks.
    #[arg(long, help_heading = "Input")]
    pub height: Option<usize>,

    /// Network channels divided by this (1: the paper's networks).
    #[arg(long, help_heading = "Model")]
    pub channel_divisor: Option<usize>,
    /// The fewest channels a narrowed layer keeps.
    #[arg(long, help_heading = "Model")]
    pub min_channels: Option<usize>,
    /// Super-resolution depth (paper Sec. 3.3). `false` for the ablation.
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Model")]
    pub super_resolution: Option<bool>,
    /// Up-sample by nearest 2x and a 3x3 convolution instead of transposed convolutions in
    /// the decoder and the SR layer (no checkerboard; beyond the paper; off in its presets).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Model")]
    pub resize_convolution: Option<bool>,
    /// Standardise each input image to one mean and spread before the depth network
    /// (exposure and contrast carry no depth cue; beyond the paper).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Model")]
    pub standardize_input: Option<bool>,
    /// Scale of the pose CNN's output (SfMLearner: 0.01).
    #[arg(long, help_heading = "Model")]
    pub pose_output_scale: Option<f64>,
    /// The pose network's initial forward translation per frame, in normalised depth units
    /// (beyond the paper; 0: none).
    #[arg(long, help_heading = "Model")]
    pub pose_initial_forward: Option<f64>,

    /// Clip loss (paper Sec. 3.4). `false` for the ablation.
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Objective")]
    pub clip_loss: Option<bool>,
    /// Percentile of the clip loss (paper: 95).
    #[arg(long, help_heading = "Objective")]
    pub clip_percentile: Option<f64>,
    /// Cross-sequence depth consistency (paper Sec. 3.2). `false` for the ablation.
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Objective")]
    pub depth_consistency: Option<bool>,
    /// α of the objective: weight of the depth-consistency terms (paper: 1).
    #[arg(long, help_heading = "Objective")]
    pub depth_consistency_weight: Option<f64>,
    /// β of the objective: weight of the edge-aware smoothness (paper: 0.01).
    #[arg(long, help_heading = "Objective")]
    pub smoothness_weight: Option<f64>,
    /// Backward (reversed) sequence terms (paper Sec. 3.1).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Objective")]
    pub backward_sequence: Option<bool>,
    /// monodepth2's auto-masking: each pixel's photometric cost is the lower of the warped and
    /// the unwarped source's (beyond the paper; on in every preset: without it the paper's
    /// objective does not learn from a still start).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Objective")]
    pub auto_mask: Option<bool>,
    /// monodepth2's per-pixel minimum reprojection: each target's photometric cost is the
    /// lowest over every other frame of the snippet warped into it (beyond the paper; off in
    /// its presets).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Objective")]
    pub min_reprojection: Option<bool>,
    /// The photometric cost of every pair (t, t+n) of a snippet, not only the consecutive
    /// ones: wider baselines for far points (beyond the paper; off in every preset).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Objective")]
    pub all_pairs_photometric: Option<bool>,
    /// Score every scale's pairs at the loss frames' size, its inverse depth up-sampled
    /// (monodepth2's full-resolution multi-scale; beyond the paper, off in every preset).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Objective")]
    pub full_resolution_scales: Option<bool>,
    /// Leave a point hidden in the source (behind its surface there) out of the depth
    /// consistency (Gordon et al.'s occlusion-aware consistency; beyond the paper, off in
    /// every preset).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Objective")]
    pub occlusion_aware_consistency: Option<bool>,

    /// Initial learning rate.
    #[arg(long, help_heading = "Schedule and budget")]
    pub learning_rate: Option<f64>,
    /// Learning rate after the decay (paper: 1e-5).
    #[arg(long, help_heading = "Schedule and budget")]
    pub decayed_learning_rate: Option<f64>,
    /// Decay the learning rate once this fraction of the budget (--max-steps or
    /// --max-minutes) is spent (paper: 15 of 20 epochs, 0.75).
    #[arg(long, help_heading = "Schedule and budget")]
    pub decay_at_fraction: Option<f64>,
    /// Validate and predict with a moving average of the weights with this decay per step
    /// (e.g. 0.995); training goes on from the last step's weights (beyond the paper).
    #[arg(long, help_heading = "Schedule and budget")]
    pub weight_average_decay: Option<f64>,
    #[arg(long, help_heading = "Schedule and budget")]
    pub epochs: Option<usize>,
    #[arg(long, help_heading = "Schedule and budget")]
    pub batch_size: Option<usize>,
    /// Stop after this many steps in all.
    #[arg(long, help_heading = "Schedule and budget")]
    pub max_steps: Option<usize>,
    /// Stop after this many minutes of training in all.
    #[arg(long, help_heading = "Schedule and budget")]
    pub max_minutes: Option<f64>,

    #[arg(long, help_heading = "Run")]
    pub seed: Option<u64>,
    /// Contrast and brightness augmentation (paper Sec. 4.1).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Run")]
    pub augment: Option<bool>,
    /// Mirror half the snippets left to right with their intrinsics (monodepth2's flip;
    /// beyond the paper; off in its presets).
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Run")]
    pub horizontal_flip: Option<bool>,
    /// Colour jitter: saturation factor range 1 ± this per snippet (monodepth2: 0.2; beyond
    /// the paper; 0, off, in every preset).
    #[arg(long, help_heading = "Run")]
    pub saturation: Option<f64>,
    /// Colour jitter: hue rotation range ± this many turns per snippet (monodepth2: 0.1;
    /// beyond the paper; 0, off, in every preset).
    #[arg(long, help_heading = "Run")]
    pub hue: Option<f64>,
    /// Steps between validations.
    #[arg(long, help_heading = "Run")]
    pub validate_every: Option<usize>,
    /// TensorBoard event files in RUN/tensorboard/ (`tensorboard --logdir RUN`): every logged
    /// number and the validation images [default: true].
    #[arg(long, action = clap::ArgAction::Set, help_heading = "Run")]
    pub tensorboard: Option<bool>,
    /// Steps between checkpoints (also every --checkpoint-minutes).
    #[arg(long, help_heading = "Run")]
    pub checkpoint_every: Option<usize>,
    #[arg(long, help_heading = "Run")]
    pub checkpoint_minutes: Option<f64>,
    /// Threads that compute a step, each on its share of the batch (0: the CPU's cores on
    /// the CPU backend, 1 on the others).
    #[arg(long, help_heading = "Run")]
    pub step_threads: Option<usize>,
    #[arg(long, value_enum, default_value = "auto", help_heading = "Run")]
    pub device: DeviceArg,
}

impl TrainFlags {
    /// The config: the preset or file, then `--set`, then the flags; validated.
    pub fn config(&self) -> Result<TrainConfig> {
        self.config_over(None)
    }

    /// [`Self::config`], starting from `base` when neither --preset nor --config is given
    /// (from the `paper` preset when `base` is `None` too).
    pub fn config_over(&self, base: Option<TrainConfig>) -> Result<TrainConfig> {
        let mut c = match (&self.config, self.preset, base) {
            (Some(p), _, _) => TrainConfig::read_complete(p)?,
            (None, None, Some(base)) => base,
            (None, preset, _) => match preset.unwrap_or(Preset::Paper) {
                Preset::Paper => TrainConfig::paper_128x416(),
                Preset::Paper192x640 => TrainConfig::paper_192x640(),
                Preset::CpuDemo => TrainConfig::cpu_demo(),
                Preset::OwnClip => TrainConfig::own_clip(),
            },
        };
        for item in &self.set {
            let (path, value) = item.split_once('=').with_context(|| {
                format!("--set {item}: expected PATH=VALUE, e.g. objective.clip_loss=false")
            })?;
            c.set(path.trim(), value.trim())?;
        }
        macro_rules! set {
            ($flag:expr, $field:expr) => {
                if let Some(v) = $flag {
                    $field = v;
                }
            };
        }
        set!(self.width, c.model.input.width);
        set!(self.height, c.model.input.height);
        if let Some(d) = self.channel_divisor {
            c.model.depth_net.channel_divisor = d;
            c.model.pose_net.channel_divisor = d;
        }
        if let Some(m) = self.min_channels {
            c.model.depth_net.min_channels = m;
            c.model.pose_net.min_channels = m;
        }
        set!(self.super_resolution, c.model.depth_net.super_resolution);
        set!(
            self.resize_convolution,
            c.model.depth_net.resize_convolution
        );
        set!(self.standardize_input, c.model.depth_net.standardize_input);
        set!(self.pose_output_scale, c.model.pose_net.output_scale);
        set!(
            self.pose_initial_forward,
            c.model.pose_net.initial_forward_translation
        );
        let o = &mut c.objective;
        set!(self.clip_loss, o.clip_loss);
        set!(self.clip_percentile, o.clip_percentile);
        set!(self.depth_consistency, o.depth_consistency);
        set!(self.depth_consistency_weight, o.depth_consistency_weight);
        set!(self.smoothness_weight, o.smoothness_weight);
        set!(self.backward_sequence, o.backward_sequence);
        set!(self.auto_mask, o.extensions.auto_mask);
        set!(self.min_reprojection, o.extensions.min_reprojection);
        set!(
            self.all_pairs_photometric,
            o.extensions.all_pairs_photometric
        );
        set!(
            self.full_resolution_scales,
            o.extensions.full_resolution_scales
        );
        set!(
            self.occlusion_aware_consistency,
            o.extensions.occlusion_aware_consistency
        );
        set!(self.learning_rate, c.schedule.learning_rate);
        set!(self.decayed_learning_rate, c.schedule.decayed_learning_rate);
        if self.decay_at_fraction.is_some() {
            c.schedule.decay_at_fraction = self.decay_at_fraction;
        }
        if self.weight_average_decay.is_some() {
            c.schedule.weight_average_decay = self.weight_average_decay;
        }
        set!(self.epochs, c.budget.epochs);
        set!(self.batch_size, c.batch_size);
        if self.max_steps.is_some() {
            c.budget.max_steps = self.max_steps;
        }
        if self.max_minutes.is_some() {
            c.budget.max_minutes = self.max_minutes;
        }
        set!(self.seed, c.seed);
        set!(self.augment, c.augment.enabled);
        set!(self.horizontal_flip, c.augment.horizontal_flip);
        set!(self.saturation, c.augment.saturation);
        set!(self.hue, c.augment.hue);
        set!(self.validate_every, c.validation.every_steps);
        set!(self.tensorboard, c.system.tensorboard);
        set!(self.checkpoint_every, c.checkpoints.every_steps);
        set!(self.checkpoint_minutes, c.checkpoints.every_minutes);
        set!(self.step_threads, c.system.step_threads);
        if let Some(t) = self.step_threads {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            if t > cores {
                anyhow::bail!("--step-threads {t}: this machine has {cores} cores");
            }
        }
        c.validate()?;
        Ok(c)
    }
}

/// Ground truth for validation during training.
#[derive(clap::Args, Debug, Clone)]
pub struct EvalFlags {
    /// KITTI raw root holding the evaluation split's images (with --eval-split, --eval-gt).
    #[arg(long, requires_all = ["eval_split", "eval_gt"])]
    pub eval_kitti_raw: Option<PathBuf>,
    /// Evaluation split (e.g. the synthetic world's splits/test_files.txt or Eigen's).
    #[arg(long, requires_all = ["eval_kitti_raw", "eval_gt"])]
    pub eval_split: Option<PathBuf>,
    /// Its ground truth from `monoba export-gt`.
    #[arg(long, requires_all = ["eval_kitti_raw", "eval_split"])]
    pub eval_gt: Option<PathBuf>,
    /// Validate on every n-th frame of the split only.
    #[arg(long, default_value_t = 1)]
    pub eval_stride: usize,
}

impl EvalFlags {
    pub fn open(&self) -> Result<Option<EvalSet>> {
        if self.eval_stride == 0 {
            anyhow::bail!("--eval-stride 0: validate on every n-th frame, n at least 1");
        }
        match (&self.eval_kitti_raw, &self.eval_split, &self.eval_gt) {
            (Some(root), Some(split), Some(gt)) => Ok(Some(
                EvalSet::open(root, split, gt)
                    .with_context(|| format!("opening the evaluation split {}", split.display()))?
                    .subsample(self.eval_stride),
            )),
            _ => Ok(None),
        }
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// A `monoba prepare` output.
    #[arg(long)]
    data: PathBuf,
    /// The run folder: config, log, curves, samples and checkpoints.
    #[arg(long)]
    run: PathBuf,
    /// Continue the run in --run from its last checkpoint (its saved config; --max-steps and
    /// --max-minutes may extend the budget).
    #[arg(long)]
    resume: bool,
    /// Continue the run in --run from this checkpoint folder of it (RUN/checkpoints/step-*),
    /// when its latest is damaged: newer checkpoints are moved aside, not deleted.
    #[arg(long, value_name = "CHECKPOINT")]
    resume_from: Option<PathBuf>,
    /// Start a new run from another run's weights (a run folder: its latest checkpoint, or a
    /// checkpoint folder), with a fresh optimiser and schedule: pretraining then fine-tuning
    /// (the paper's Cityscapes then KITTI). The networks' settings must match.
    #[arg(long, value_name = "RUN", conflicts_with_all = ["resume", "resume_from"])]
    init_from: Option<PathBuf>,
    #[command(flatten)]
    train: TrainFlags,
    #[command(flatten)]
    eval: EvalFlags,
    #[command(flatten)]
    group: GroupFlags,
}

/// Data-parallel training over several processes, on one machine or several: start the same
/// command once per rank (each with its --node-rank); --batch-size is the global batch.
#[derive(clap::Args, Clone)]
pub struct GroupFlags {
    /// Processes in the group; each takes its part of every batch.
    #[arg(long, default_value_t = 1, help_heading = "Data-parallel group")]
    nodes: usize,
    /// This process's rank, 0 to --nodes - 1; rank 0 writes the run folder.
    #[arg(long, default_value_t = 0, help_heading = "Data-parallel group")]
    node_rank: usize,
    /// HOST:PORT where rank 0 listens and the other ranks connect.
    #[arg(long, value_name = "HOST:PORT", help_heading = "Data-parallel group")]
    coordinator: Option<String>,
    /// Seconds a rank waits for the others (to join, or in a step) before it gives up.
    #[arg(long, default_value_t = 600, help_heading = "Data-parallel group")]
    group_timeout_s: u64,
}

impl GroupFlags {
    /// The joined group (a group of one without --nodes).
    fn join(&self) -> Result<Group> {
        if self.nodes <= 1 && self.node_rank == 0 && self.coordinator.is_none() {
            return Ok(Group::single());
        }
        let Some(coordinator) = &self.coordinator else {
            anyhow::bail!(
                "--nodes {} needs --coordinator HOST:PORT (rank 0's address)",
                self.nodes
            );
        };
        let options = GroupOptions {
            nodes: self.nodes,
            rank: self.node_rank,
            coordinator: coordinator.clone(),
            timeout: std::time::Duration::from_secs(self.group_timeout_s),
        };
        Ok(Group::join(&options)?)
    }
}

/// Progress bar and messages on the terminal.
pub struct Progress {
    bar: indicatif::ProgressBar,
    started: Instant,
    first_step: usize,
    total_steps: usize,
    max_minutes: Option<f64>,
}

/// Steps timed before the run's expected length is printed (the first includes warm-up).
const STEPS_BEFORE_ESTIMATE: usize = 20;

/// The line saying how long the rest of a run takes at the speed of its first steps: `done`
/// steps in `seconds`, `remaining` to go, and the time budget if any (of which `seconds` is
/// already spent).
pub fn expected_time(
    done: usize,
    seconds: f64,
    remaining: usize,
    max_minutes: Option<f64>,
) -> String {
    let per_step = seconds / done.max(1) as f64;
    let minutes = per_step * remaining as f64 / 60.0;
    let mut line = format!(
        "expected: {remaining} more steps take about {minutes:.1} minutes at {per_step:.2} s/step"
    );
    if let Some(cap) = max_minutes {
        let left = cap - seconds / 60.0;
        if minutes > left {
            let reached = done + (left.max(0.0) * 60.0 / per_step) as usize;
            line += &format!(
                "; the {cap}-minute budget ends the run near step {reached} of {} (a longer \
                 budget lets it finish)",
                done + remaining
            );
        }
    }
    line
}

impl Progress {
    /// A line above the bar, or on stdout when the bar is hidden (not a terminal).
    pub fn say(&self, text: impl AsRef<str>) {
        if self.bar.is_hidden() {
            println!("{}", text.as_ref());
        } else {
            self.bar.println(text.as_ref());
        }
    }

    pub fn new() -> Self {
        Self {
            bar: indicatif::ProgressBar::hidden(),
            started: Instant::now(),
            first_step: 0,
            total_steps: 0,
            max_minutes: None,
        }
    }
}

pub fn print_validation(v: &ValidationRecord) -> String {
    let mut s = format!("validation at step {}:", v.step);
    if let Some(m) = &v.metrics {
        s += &format!(
            " abs_rel {:.4} sq_rel {:.4} rmse {:.3} rmse_log {:.4} a1 {:.4} ({} images)",
            m.abs_rel, m.sq_rel, m.rmse, m.rmse_log, m.a1, v.images
        );
    }
    if let Some(l) = v.val_loss {
        s += &format!(" val loss {l:.4}");
    }
    s + &format!(" [{:.1} s]", v.seconds)
}

impl Observer for Progress {
    fn on_start(&mut self, info: &StartInfo) {
        self.bar = crate::progress::progress(info.total_steps as u64, "train");
        self.bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} {msg} eta {eta}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        self.bar.set_prefix("train");
        self.bar.set_position(info.first_step as u64);
        self.first_step = info.first_step;
        self.total_steps = info.total_steps;
        self.max_minutes = info.max_minutes;
        self.started = Instant::now();
        let from = match &info.resumed_from {
            Some(d) => format!(", resumed from {}", d.display()),
            None => String::new(),
        };
        let budget = match info.max_minutes {
            Some(m) => format!("at most {} steps or {m} minutes", info.total_steps),
            None => format!("{} steps", info.total_steps),
        };
        self.say(format!(
            "{} train snippets, {} steps per epoch, {budget}, {} parameters{from}",
            info.train_snippets, info.steps_per_epoch, info.parameters
        ));
    }
    fn on_step(&mut self, r: &StepRecord) {
        self.bar.set_position(r.step as u64);
        let done = (r.step - self.first_step).max(1) as f64;
        self.bar.set_message(format!(
            "loss {:.4} | {:.2} s/step (data wait {:.0} ms) | epoch {}",
            r.terms.total,
            self.started.elapsed().as_secs_f64() / done,
            r.data_wait_s * 1e3,
            r.epoch
        ));
        if r.step - self.first_step == STEPS_BEFORE_ESTIMATE && r.step < self.total_steps {
            self.say(expected_time(
                STEPS_BEFORE_ESTIMATE,
                self.started.elapsed().as_secs_f64(),
                self.total_steps - r.step,
                self.max_minutes,
            ));
        }
    }
    fn on_validation(&mut self, v: &ValidationRecord) {
        self.say(print_validation(v));
    }
    fn on_checkpoint(&mut self, dir: &std::path::Path) {
        self.bar
            .set_message(format!("checkpoint {}", dir.display()));
    }
    fn on_message(&mut self, text: &str) {
        self.say(text);
    }
}

/// The evaluation flags of a run, kept in `RUN/eval.json` so `--resume` validates on the same
/// split without repeating them.
const EVAL_FILE: &str = "eval.json";

fn eval_flags(args: &Args) -> Result<EvalFlags> {
    let path = args.run.join(EVAL_FILE);
    if args.eval.eval_kitti_raw.is_some() {
        std::fs::create_dir_all(&args.run)
            .with_context(|| format!("creating {}", args.run.display()))?;
        let json = serde_json::json!({
            "kitti_raw": args.eval.eval_kitti_raw,
            "split": args.eval.eval_split,
            "gt": args.eval.eval_gt,
            "stride": args.eval.eval_stride,
        });
        let text = serde_json::to_string_pretty(&json)?;
        super::replace_file(&path, |tmp| Ok(std::fs::write(tmp, &text)?))?;
        return Ok(args.eval.clone());
    }
    if (args.resume || args.resume_from.is_some()) && path.is_file() {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: corrupt", path.display()))?;
        let p = |k: &str| v.get(k).and_then(|x| x.as_str()).map(PathBuf::from);
        return Ok(EvalFlags {
            eval_kitti_raw: p("kitti_raw"),
            eval_split: p("split"),
            eval_gt: p("gt"),
            eval_stride: v.get("stride").and_then(|x| x.as_u64()).unwrap_or(1) as usize,
        });
    }
    Ok(args.eval.clone())
}

pub fn run(args: Args) -> Result<()> {
    let eval = eval_flags(&args)?.open()?;
    let device = device(args.train.device)?.autodiff();
    println!("{}", describe(&device));
    let group = args.group.join()?;
    if group.nodes() > 1 {
        println!(
            "rank {} of {} processes{}",
            group.rank(),
            group.nodes(),
            if group.is_leader() {
                ", writing the run folder"
            } else {
                ""
            }
        );
    }
    let run = if args.resume || args.resume_from.is_some() {
        // The same command again with --resume is fine; a flag that would change the run is
        // refused, not ignored. Without --preset or --config the flags apply to the saved config.
        let saved_file = args.run.join("config.json");
        if saved_file.is_file() {
            let saved = TrainConfig::read(&saved_file)?;
            let asked = args.train.config_over(Some(saved.clone()))?;
            let changed: Vec<String> = saved
                .differences(&asked)
                .into_iter()
                .filter(|path| !path.starts_with("budget."))
                .collect();
            if !changed.is_empty() {
                anyhow::bail!(
                    "--resume continues the run with its saved config ({}); only --max-steps and \
                     --max-minutes may change it, and these flags would change {}",
                    saved_file.display(),
                    changed.join(", ")
                );
            }
        }
        let budget = BudgetExtension {
            max_steps: args.train.max_steps,
            max_minutes: args.train.max_minutes,
        };
        let from = args.resume_from.as_deref();
        Run::resume_member(
            &args.data,
            &args.run,
            from,
            budget,
            eval.as_ref(),
            &device,
            group,
        )?
    } else {
        let config = args.train.config()?;
        let weights = match &args.init_from {
            Some(from) => Some(Checkpoint::resolve(from, false)?),
            None => None,
        };
        Run::new_member(
            &config,
            &args.data,
            &args.run,
            eval.as_ref(),
            &device,
            weights.as_ref(),
            group,
        )?
    };
    let mut progress = Progress::new();
    let summary = run.train(&mut progress)?;
    progress.bar.finish_and_clear();
    println!(
        "trained {} steps ({:.2} epochs) in {:.1} min: {:.3} s compute + {:.3} s data wait per step; \
         checkpoint {}",
        summary.steps,
        summary.epochs_completed,
        summary.elapsed_seconds / 60.0,
        summary.mean_compute_s,
        summary.mean_data_wait_s,
        summary.last_checkpoint.display()
    );
    if summary.mean_communication_s > 0.0 {
        println!(
            "communication: {:.3} s and {:.1} MB sent per step in the group's collectives \
             (waiting for slower ranks included)",
            summary.mean_communication_s,
            summary.mean_bytes_sent / 1e6
        );
    }
    println!("log: {}", args.run.join("log.jsonl").display());
    println!("curves: {}", args.run.join("curves.png").display());
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_expected_time_names_the_step_a_short_budget_stops_at() {
        // 20 steps in 10 s: 0.5 s a step, 2580 more take 21.5 minutes.
        let fits = expected_time(20, 10.0, 2580, Some(60.0));
        assert!(fits.contains("about 21.5 minutes at 0.50 s/step"), "{fits}");
        assert!(!fits.contains("budget"), "{fits}");
        let cut = expected_time(20, 10.0, 2580, Some(12.0));
        // (12 min − 10 s) / 0.5 s = 1420 more steps.
        assert!(cut.contains("near step 1440 of 2600"), "{cut}");
        assert!(expected_time(20, 10.0, 100, None).contains("about 0.8 minutes"));
    }

    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        train: TrainFlags,
    }

    #[test]
    fn weight_flags_set_the_objective_and_leave_the_preset_otherwise() {
        let parse = |args: &[&str]| {
            let mut all = vec!["monoba", "--preset", "cpu-demo"];
            all.extend_from_slice(args);
            Cli::try_parse_from(all).unwrap().train.config().unwrap()
        };
        let plain = parse(&[]);
        assert_eq!(plain.objective.depth_consistency_weight, 0.1);
        assert_eq!(plain.objective.smoothness_weight, 0.01);
        let set = parse(&[
            "--depth-consistency-weight",
            "0.3",
            "--smoothness-weight",
            "0.002",
        ]);
        assert_eq!(set.objective.depth_consistency_weight, 0.3);
        assert_eq!(set.objective.smoothness_weight, 0.002);
        assert_eq!(
            set.objective.clip_percentile,
            plain.objective.clip_percentile
        );
    }

    #[test]
    fn set_reaches_a_setting_without_a_flag_and_names_a_bad_one() {
        let parse = |args: &[&str]| {
            let mut all = vec!["monoba", "--preset", "cpu-demo"];
            all.extend_from_slice(args);
            Cli::try_parse_from(all).unwrap().train.config()
        };
        let c = parse(&["--set", "objective.ssim_weight=0.5"]).unwrap();
        assert_eq!(c.objective.ssim_weight, 0.5);
        // A flag still wins over --set.
        let c = parse(&["--set", "objective.clip_loss=false", "--clip-loss", "true"]).unwrap();
        assert!(c.objective.clip_loss);
        let no_value = parse(&["--set", "objective.clip_loss"])
            .unwrap_err()
            .to_string();
        assert!(no_value.contains("PATH=VALUE"), "{no_value}");
        let unknown = parse(&["--set", "objective.clip=0.5"])
            .unwrap_err()
            .to_string();
        assert!(
            unknown.contains("objective.clip=0.5") && unknown.contains("clip_loss"),
            "{unknown}"
        );
        // The result is validated like any config.
        let invalid = parse(&["--set", "objective.ssim_weight=2"])
            .unwrap_err()
            .to_string();
        assert!(invalid.contains("ssim weight"), "{invalid}");
    }
}
