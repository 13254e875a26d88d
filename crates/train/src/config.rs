//! [`TrainConfig`]: the model and objective of `monoba-core` plus the optimiser, schedule,
//! budget, augmentation and bookkeeping of a run, each a nested part that validates itself.
//! Saved as `config.json` beside the weights; [`TrainConfig::from_json`] also reads the flat
//! files of earlier versions ([`crate::legacy_config`]), and [`TrainConfig::set`] overrides
//! one value by its dotted path.

use burn::optim::AdamConfig;
use burn::prelude::Config;
use monoba_core::{ConfigError, ModelConfig, ObjectiveConfig, ScaleLimitConfig};
use serde_json::Value;

use crate::{Result, TrainError};

/// Everything a training run needs to know; the defaults are the paper's (Sec. 4.1).
#[derive(Config, Debug)]
pub struct TrainConfig {
    /// The networks and their input.
    #[config(default = "ModelConfig::new()")]
    pub model: ModelConfig,
    /// The paper's objective and the extensions beyond it.
    #[config(default = "ObjectiveConfig::new()")]
    pub objective: ObjectiveConfig,
    /// Adam (paper, as SfMLearner: β = (0.9, 0.999); ε is PyTorch's and TensorFlow's 1e-8,
    /// burn's default 1e-5 is not).
    #[config(default = "paper_adam()")]
    pub optimizer: AdamConfig,
    /// The learning rate and its decay.
    #[config(default = "ScheduleConfig::new()")]
    pub schedule: ScheduleConfig,
    /// When the run stops.
    #[config(default = "BudgetConfig::new()")]
    pub budget: BudgetConfig,
    /// Photometric augmentation of each snippet.
    #[config(default = "AugmentConfig::new()")]
    pub augment: AugmentConfig,
    /// When checkpoints are written and how many are kept.
    #[config(default = "CheckpointConfig::new()")]
    pub checkpoints: CheckpointConfig,
    /// When the run is validated and on how much.
    #[config(default = "ValidationConfig::new()")]
    pub validation: ValidationConfig,
    /// Threads, prefetching and the frame cache: how fast, never what is learned.
    #[config(default = "SystemConfig::new()")]
    pub system: SystemConfig,
    /// Snippets per batch (paper: 4 at 128x416, 3 at 192x640).
    #[config(default = 4)]
    pub batch_size: usize,
    /// Seed of the weight initialisation, the epoch orders and the augmentations.
    #[config(default = 0)]
    pub seed: u64,
}

/// The paper's Adam: β = (0.9, 0.999), ε = 1e-8.
pub fn paper_adam() -> AdamConfig {
    AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
}

/// The learning rate: `learning_rate`, then `decayed_learning_rate` from `decay_epoch` on or
/// once `decay_at_fraction` of the budget is spent (paper: 1e-4 for 15 of 20 epochs, then 1e-5).
#[derive(Config, Debug)]
pub struct ScheduleConfig {
    /// Initial learning rate (paper: 1e-4).
    #[config(default = 1e-4)]
    pub learning_rate: f64,
    /// Learning rate after the decay (paper: 1e-5).
    #[config(default = 1e-5)]
    pub decayed_learning_rate: f64,
    /// The epoch from which the rate is decayed (paper: 15).
    #[config(default = 15)]
    pub decay_epoch: usize,
    /// With a step or time budget: decay once this fraction of it is spent (steps or minutes,
    /// whichever is further along), or at `decay_epoch`, whichever comes first. The paper's
    /// 15 of 20 epochs is 0.75.
    #[config(default = "None")]
    pub decay_at_fraction: Option<f64>,
    /// Validate, checkpoint for prediction and predict with an exponential moving average of
    /// the weights instead of the last step's (Polyak averaging, as TensorFlow's
    /// `ExponentialMovingAverage` with `num_updates`: after step t the average moves by
    /// `1 - min(decay, (1 + t) / (10 + t))`). Training itself goes on from the last step's
    /// weights. None: no average (the paper).
    #[config(default = "None")]
    pub weight_average_decay: Option<f64>,
}

/// When the run stops: after `epochs`, `max_steps` or `max_minutes`, whichever comes first.
#[derive(Config, Debug)]
pub struct BudgetConfig {
    /// Epochs (paper: 20).
    #[config(default = 20)]
    pub epochs: usize,
    /// Optimiser steps in all, counted over resumes.
    #[config(default = "None")]
    pub max_steps: Option<usize>,
    /// Minutes of training in all, counted over resumes.
    #[config(default = "None")]
    pub max_minutes: Option<f64>,
}

/// Contrast and brightness augmentation, the same for all frames of a snippet (paper Sec. 4.1).
#[derive(Config, Debug)]
pub struct AugmentConfig {
    /// Whether snippets are augmented.
    #[config(default = true)]
    pub enabled: bool,
    /// Contrast factor range (paper: ×[0.8, 1.2]), applied to 0..255 intensities.
    #[config(default = 0.8)]
    pub contrast_min: f64,
    #[config(default = 1.2)]
    pub contrast_max: f64,
    /// Brightness offset range ±this, in 0..255 intensity units (paper: ±10).
    #[config(default = 10.0)]
    pub brightness: f64,
    /// Mirror half the snippets left to right, with the intrinsics mirrored too (monodepth2's
    /// flip augmentation, Godard et al. 2019 Sec. 4; beyond the paper). A mirrored snippet is
    /// a true camera's view of the mirrored world, so the objective is unchanged.
    #[config(default = false)]
    pub horizontal_flip: bool,
    /// Saturation factor range 1 ± this (monodepth2's colour jitter: 0.2; beyond the paper),
    /// the same for all frames of a snippet. 0: off.
    #[config(default = 0.0)]
    pub saturation: f64,
    /// Hue rotation range ± this many turns about the grey axis (monodepth2: 0.1; beyond the
    /// paper), the same for all frames of a snippet. 0: off.
    #[config(default = 0.0)]
    pub hue: f64,
}

/// The draws of [`AugmentConfig`]: contrast in `[contrast.0, contrast.1)`, brightness in
/// `[-brightness, brightness)`, and a mirror with probability ½ if `horizontal_flip`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AugmentRanges {
    pub contrast: (f64, f64),
    pub brightness: f64,
    pub horizontal_flip: bool,
    /// Saturation factor in `[1 − saturation, 1 + saturation)`, drawn only if positive.
    pub saturation: f64,
    /// Hue rotation in `[−hue, hue)` turns, drawn only if positive.
    pub hue: f64,
}

/// When checkpoints are written: every `every_steps` steps or `every_minutes`, whichever
/// comes first; the newest `keep` stay on disk.
#[derive(Config, Debug)]
pub struct CheckpointConfig {
    #[config(default = 1000)]
    pub every_steps: usize,
    #[config(default = 10.0)]
    pub every_minutes: f64,
    #[config(default = 2)]
    pub keep: usize,
}

/// Validation: Eigen metrics on the evaluation split and the validation loss, every
/// `every_steps` steps and at the end.
#[derive(Config, Debug)]
pub struct ValidationConfig {
    #[config(default = 1000)]
    pub every_steps: usize,
    /// Validation snippets whose loss is averaged (0: no validation loss).
    #[config(default = 32)]
    pub snippets: usize,
}

/// How the run uses the machine; none of it changes what is learned beyond float rounding.
#[derive(Config, Debug)]
pub struct SystemConfig {
    /// Threads that compute one step's gradients, each on its share of the batch (the batch's
    /// objective unchanged: `monoba_core::objective_gradients`). 0: automatic, the CPU's cores
    /// (capped at the batch size) on Flex and 1 on any other backend. Why: at small sizes
    /// Flex's kernels stay below their own multi-threading thresholds.
    #[config(default = 0)]
    pub step_threads: usize,
    /// Batches decoded ahead by the loader thread.
    #[config(default = 4)]
    pub prefetch_batches: usize,
    /// Decoded frames kept in memory when the whole set fits in this many MiB.
    #[config(default = 2048)]
    pub cache_mib: usize,
    /// TensorBoard event files in `RUN/tensorboard/` (rank 0), beside `log.jsonl`.
    #[config(default = true)]
    pub tensorboard: bool,
}

/// The own-clip preset's epochs: the synthetic demo's budget in passes over its data
/// (2600 steps x batch 4 / 311 snippets, experiments/2026-12-24-own-clip-recipe.md).
pub const OWN_CLIP_EPOCHS: usize = 33;

impl TrainConfig {
    /// The paper's main setting: 128x416, batch 4, 20 epochs (lr 1e-4, 1e-5 after 15), with
    /// the additions its objective needs to learn at all ([`Self::with_paper_additions`]).
    pub fn paper_128x416() -> Self {
        Self::new().with_paper_additions()
    }

    /// The paper's high-resolution setting: 192x640, batch 3 (and the same additions).
    pub fn paper_192x640() -> Self {
        Self::new()
            .with_model(ModelConfig::paper_192x640())
            .with_batch_size(3)
            .with_paper_additions()
    }

    /// The paper's objective cannot leave a flat depth and a still camera from SfMLearner's
    /// initialisation (its depth-consistency term holds both there, and without that term a
    /// region saturates), so its presets add what monodepth2 and the cpu-demo preset start
    /// with: auto-masking and a forward start of the pose (0.005 units, about half a KITTI
    /// frame's motion at DDVO's mean inverse depth of 10); each alone stalls. And since the
    /// normalisation leaves the raw inverse depth's scale free, a seed can drift to the
    /// heads' sigmoid cap, where the depth is flat and gets no gradient: the scale limit
    /// holds the mean raw inverse depth under 3.5 (the cpu-demo study's limit, above a
    /// learning run's mean). All three are beyond the paper
    /// (experiments/2026-12-24-paper-preset-learning.md).
    pub fn with_paper_additions(mut self) -> Self {
        self.objective.extensions.auto_mask = true;
        self.objective.extensions.scale_limit = Some(ScaleLimitConfig::new(1.0).with_limit(3.5));
        self.model.pose_net.initial_forward_translation = 0.005;
        self
    }

    /// The CPU demo preset: the paper's objective with every term on, on a network with a
    /// quarter of the channels at 32x104 input, and four choices beyond the paper; each
    /// choice and the study behind it is listed in docs/training.md ("The cpu-demo preset").
    pub fn cpu_demo() -> Self {
        let mut c = Self::new();
        c.model = ModelConfig::new().at_size(32, 104).narrowed(4, 4);
        c.model.depth_net.resize_convolution = true;
        // The depth normalised to a mean inverse depth of 1 and a pose output ten times the
        // paper's: the same unit of translation as the paper's 10 and 0.01 (~1 m per frame is
        // ~1 raw unit), kept so that the demo's runs repeat bit for bit.
        c.objective.normalized_inverse_depth_mean = 1.0;
        c.model.pose_net.output_scale = 0.1;
        c.model.pose_net.initial_forward_translation = 0.05;
        c.objective.extensions.auto_mask = true;
        c.objective.depth_consistency_weight = 0.1;
        c.schedule.learning_rate = 1e-3;
        c.schedule.decay_epoch = 1_000_000;
        c.budget.epochs = 1_000_000;
        c.budget.max_minutes = Some(12.0);
        c.checkpoints.every_steps = 250;
        c.checkpoints.every_minutes = 2.0;
        c.validation.every_steps = 200;
        c.validation.snippets = 8;
        c
    }

    /// The own-clip preset: training on one short real clip, a user's own video. The cpu-demo
    /// preset's network, size and budget; docs/training.md ("The own-clip preset") gives each
    /// change and the study behind it.
    pub fn own_clip() -> Self {
        let mut c = Self::cpu_demo();
        // Twice cpu-demo's size: a slow car's frames differ by a fraction of a pixel at 104x32,
        // and a clip's few hundred steps leave the time for it.
        c.model = c.model.at_size(64, 208);
        // A short clip is a few dozen snippets: mirroring doubles the views the depth net must
        // agree on, so it learns each frame's depth by heart later (monodepth2's flip).
        c.augment.horizontal_flip = true;
        // The budget in passes over the clip, not in steps: a step budget sized for a world of
        // hundreds of snippets is hundreds of epochs of a clip of a few dozen, and there the
        // depth drifts to what the moving traffic fits.
        c.budget.epochs = OWN_CLIP_EPOCHS;
        // The paper's decay: a tenth of the rate for the last quarter (15 of 20 epochs).
        c.schedule.decay_epoch = (OWN_CLIP_EPOCHS * 3).div_ceil(4);
        c.schedule.decayed_learning_rate = c.schedule.learning_rate / 10.0;
        c.validation.every_steps = 50;
        c.checkpoints.every_steps = 100;
        c
    }

    /// The number of threads a step runs on `device` (see [`SystemConfig::step_threads`]).
    pub fn resolved_step_threads(&self, device: &burn::tensor::Device) -> usize {
        let threads = match self.system.step_threads {
            0 => monoba_core::automatic_step_threads(device),
            n => n,
        };
        threads.clamp(1, self.batch_size.max(1))
    }

    /// The learning rate at `epoch`, after `step` steps and `elapsed_s` seconds of training:
    /// decayed from `decay_epoch` on, or once `decay_at_fraction` of the budget is spent.
    pub fn learning_rate_at(&self, epoch: usize, step: usize, elapsed_s: f64) -> f64 {
        let (s, b) = (&self.schedule, &self.budget);
        let budget_spent = s.decay_at_fraction.is_some_and(|f| {
            let by_steps = b.max_steps.map_or(0.0, |m| step as f64 / m as f64);
            let by_time = b.max_minutes.map_or(0.0, |m| elapsed_s / (m * 60.0));
            by_steps.max(by_time) >= f
        });
        if epoch < s.decay_epoch && !budget_spent {
            s.learning_rate
        } else {
            s.decayed_learning_rate
        }
    }

    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<()> {
        self.model.validate()?;
        self.objective.validate()?;
        self.schedule.validate(&self.budget)?;
        self.budget.validate()?;
        self.augment.validate()?;
        self.checkpoints.validate()?;
        self.validation.validate()?;
        self.system.validate()?;
        if self.batch_size == 0 || self.batch_size > 256 {
            return Err(bad("batch size", self.batch_size, "must be in 1..=256"));
        }
        if self.system.step_threads > self.batch_size {
            return Err(bad(
                "step threads",
                self.system.step_threads,
                "each thread takes whole snippets: at most the batch size (0: automatic)",
            ));
        }
        Ok(())
    }

    /// Reads a JSON config file (the format saved beside checkpoints, or an earlier version's
    /// flat one); errors name the file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::io("read", path, e))?;
        Self::parse_file(path, &text)
    }

    /// [`Self::read`] of a config a person gives (`train --config`): it must name every part
    /// of the config, since a part left out would silently take the defaults (the paper's),
    /// where a key no part has is refused. A flat config of an earlier version, which names
    /// every setting flatly, is converted as [`Self::read`] converts it.
    pub fn read_complete(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::io("read", path, e))?;
        let config = Self::parse_file(path, &text)?;
        let given: Value = serde_json::from_str(&text).expect("parsed above");
        let full = serde_json::to_value(Self::new()).expect("a config serialises");
        if let (Some(given), Some(full)) = (given.as_object(), full.as_object()) {
            if given.values().any(Value::is_object) {
                let missing: Vec<&str> = full
                    .iter()
                    .filter(|(k, v)| v.is_object() && !given.contains_key(*k))
                    .map(|(k, _)| k.as_str())
                    .collect();
                if !missing.is_empty() {
                    return Err(TrainError::bad_input(
                        path,
                        format!(
                            "no `{}` part; a --config names every part (a run's config.json \
                             does), so that none silently takes the defaults: add it, or start \
                             from a --preset and change settings with --set",
                            missing.join("`, `")
                        ),
                    ));
                }
            }
        }
        Ok(config)
    }

    fn parse_file(path: &std::path::Path, text: &str) -> Result<Self> {
        let config = Self::from_json(text)
            .map_err(|e| TrainError::bad_input(path, format!("not a training config: {e}")))?;
        config.validate()?;
        Ok(config)
    }

    /// Parses a config. A field the text does not name takes its default, so a config written
    /// before a field existed still loads; a flat config of an earlier version is converted
    /// ([`crate::legacy_config`]); a key that no field has is an error, not ignored.
    pub fn from_json(text: &str) -> std::result::Result<Self, String> {
        let given: Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let given = crate::legacy_config::upgrade(given)?;
        let given = crate::legacy_config::pin_normalized_inverse_depth_mean(given);
        let mut merged = serde_json::to_value(Self::new()).map_err(|e| e.to_string())?;
        check_known_keys(&merged, &given, "")?;
        overlay(&mut merged, given);
        serde_json::from_value(merged).map_err(|e| e.to_string())
    }

    /// The dotted paths of the settings whose values differ between `self` and `other`.
    pub fn differences(&self, other: &TrainConfig) -> Vec<String> {
        fn walk(a: &Value, b: &Value, at: &str, out: &mut Vec<String>) {
            match (a, b) {
                (Value::Object(x), Value::Object(y)) => {
                    for (k, v) in x {
                        let path = if at.is_empty() {
                            k.clone()
                        } else {
                            format!("{at}.{k}")
                        };
                        walk(v, y.get(k).unwrap_or(&Value::Null), &path, out);
                    }
                }
                _ if a != b => out.push(at.to_string()),
                _ => {}
            }
        }
        let mut out = Vec::new();
        let tree = |c: &TrainConfig| serde_json::to_value(c).expect("a config always serialises");
        walk(&tree(self), &tree(other), "", &mut out);
        out
    }

    /// Writes the config as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a config always serialises")
    }

    /// Sets the value at `path` (dotted, e.g. `objective.extensions.auto_mask`) to `value`, a
    /// JSON text (a bare word that is not JSON is taken as a string). The path must name a
    /// field; the result is not validated here.
    pub fn set(&mut self, path: &str, value: &str) -> Result<()> {
        let bad_key = |reason: String| TrainError::BadConfig {
            name: "--set",
            value: format!("{path}={value}"),
            reason,
        };
        let parsed: Value = match serde_json::from_str(value) {
            Ok(v) => v,
            // A number JSON cannot hold (`1e400`) is said so, not taken for a string.
            Err(_) if value.trim().parse::<f64>().is_ok_and(f64::is_infinite) => {
                return Err(bad_key(format!(
                    "`{value}` is beyond the range of a 64-bit float"
                )))
            }
            Err(_) => Value::String(value.to_string()),
        };
        let mut tree = serde_json::to_value(&*self).expect("a config always serialises");
        let mut slot = &mut tree;
        let mut walked = Vec::new();
        for key in path.split('.') {
            let here = walked.join(".");
            let object = slot
                .as_object_mut()
                .ok_or_else(|| bad_key(format!("`{here}` is a value, not a group of settings")))?;
            let keys = object.keys().cloned().collect::<Vec<_>>().join(", ");
            slot = object.get_mut(key).ok_or_else(|| {
                let at = if here.is_empty() {
                    "the config".into()
                } else {
                    format!("`{here}`")
                };
                bad_key(format!("{at} has no setting `{key}` (it has: {keys})"))
            })?;
            walked.push(key);
        }
        let group = slot.is_object().then(|| {
            let keys: Vec<String> = slot
                .as_object()
                .map(|o| o.keys().cloned().collect())
                .unwrap_or_default();
            keys.join(", ")
        });
        let not_an_object = !parsed.is_object();
        *slot = parsed;
        *self =
            serde_json::from_value(tree).map_err(|e| match group.filter(|_| not_an_object) {
                // serde names the settings group by an internal type: say what it holds instead.
                Some(keys) => bad_key(format!(
                    "`{path}` is a group of settings ({keys}): give a JSON object of them, or set \
                 one as `{path}.<setting>=<value>`"
                )),
                None => bad_key(format!("the value does not fit the setting: {e}")),
            })?;
        Ok(())
    }
}

/// A [`TrainError::BadConfig`] naming `name`.
fn bad(name: &'static str, value: impl ToString, reason: &str) -> TrainError {
    TrainError::BadConfig {
        name,
        value: value.to_string(),
        reason: reason.to_string(),
    }
}

impl From<ConfigError> for TrainError {
    fn from(e: ConfigError) -> Self {
        TrainError::BadConfig {
            name: e.name,
            value: e.value,
            reason: e.reason,
        }
    }
}

impl ScheduleConfig {
    /// Rejects values no run can use, naming the field.
    pub fn validate(&self, budget: &BudgetConfig) -> Result<()> {
        for (name, v) in [
            ("learning rate", self.learning_rate),
            ("decayed learning rate", self.decayed_learning_rate),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return Err(bad(name, v, "must be in (0, 1)"));
            }
        }
        if let Some(d) = self.weight_average_decay {
            if !(d > 0.0 && d < 1.0) {
                return Err(bad("weight average decay", d, "must be in (0, 1)"));
            }
        }
        if let Some(f) = self.decay_at_fraction {
            if !(f > 0.0 && f <= 1.0) {
                return Err(bad("decay at fraction", f, "must be in (0, 1]"));
            }
            if budget.max_steps.is_none() && budget.max_minutes.is_none() {
                return Err(bad(
                    "decay at fraction",
                    f,
                    "needs a budget to be a fraction of (max steps or max minutes)",
                ));
            }
        }
        Ok(())
    }
}

impl BudgetConfig {
    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<()> {
        if self.epochs == 0 {
            return Err(bad("epochs", 0, "must be at least 1"));
        }
        if let Some(m) = self.max_minutes {
            if !(m.is_finite() && m > 0.0) {
                return Err(bad("max minutes", m, "must be a positive number"));
            }
        }
        if self.max_steps == Some(0) {
            return Err(bad("max steps", 0, "must be at least 1"));
        }
        Ok(())
    }
}

impl AugmentConfig {
    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.contrast_min > 0.0 && self.contrast_min <= self.contrast_max) {
            return Err(bad(
                "contrast range",
                format!("[{}, {}]", self.contrast_min, self.contrast_max),
                "needs 0 < min <= max",
            ));
        }
        if !(self.brightness.is_finite() && (0.0..=255.0).contains(&self.brightness)) {
            return Err(bad("brightness", self.brightness, "must be in [0, 255]"));
        }
        if !(self.saturation.is_finite() && (0.0..1.0).contains(&self.saturation)) {
            return Err(bad("saturation", self.saturation, "must be in [0, 1)"));
        }
        if !(self.hue.is_finite() && (0.0..=0.5).contains(&self.hue)) {
            return Err(bad("hue", self.hue, "must be in [0, 0.5] turns"));
        }
        Ok(())
    }

    /// What the loader draws from, if augmenting.
    pub fn ranges(&self) -> Option<AugmentRanges> {
        self.enabled.then_some(AugmentRanges {
            contrast: (self.contrast_min, self.contrast_max),
            brightness: self.brightness,
            horizontal_flip: self.horizontal_flip,
            saturation: self.saturation,
            hue: self.hue,
        })
    }
}

impl CheckpointConfig {
    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<()> {
        if self.every_steps == 0 || !(self.every_minutes.is_finite() && self.every_minutes > 0.0) {
            return Err(bad(
                "checkpoint interval",
                format!("{} steps / {} min", self.every_steps, self.every_minutes),
                "both must be positive",
            ));
        }
        if self.keep == 0 {
            return Err(bad("keep checkpoints", 0, "must be at least 1"));
        }
        Ok(())
    }
}

impl ValidationConfig {
    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<()> {
        if self.every_steps == 0 {
            return Err(bad("validate every", 0, "must be at least 1 step"));
        }
        Ok(())
    }
}

impl SystemConfig {
    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<()> {
        if self.prefetch_batches == 0 {
            return Err(bad("prefetch batches", 0, "must be at least 1"));
        }
        Ok(())
    }
}

/// Every key of `given` must be a key of `base` at the same place (`at` is the path so far).
/// Inside a setting whose default is `null` (an optional group) the deserialiser checks.
fn check_known_keys(base: &Value, given: &Value, at: &str) -> std::result::Result<(), String> {
    if let (Value::Object(b), Value::Object(g)) = (base, given) {
        for (k, v) in g {
            let path = if at.is_empty() {
                k.clone()
            } else {
                format!("{at}.{k}")
            };
            match b.get(k) {
                Some(slot) => check_known_keys(slot, v, &path)?,
                None => return Err(format!("unknown setting `{path}`")),
            }
        }
    }
    Ok(())
}

/// Writes `given` over `base`, object by object, keeping what `given` does not name.
fn overlay(base: &mut Value, given: Value) {
    match (base, given) {
        (Value::Object(b), Value::Object(g)) => {
            for (k, v) in g {
                match b.get_mut(&k) {
                    Some(slot) => overlay(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use monoba_core::ScaleLimitConfig;

    /// burn's AdamConfig keeps its fields private: read them from its JSON.
    fn adam_field(c: &TrainConfig, key: &str) -> f64 {
        serde_json::to_value(&c.optimizer).unwrap()[key]
            .as_f64()
            .unwrap()
    }

    #[test]
    fn the_own_clip_preset_is_cpu_demo_at_208x64_with_a_flip_and_an_epoch_budget() {
        let (o, d) = (TrainConfig::own_clip(), TrainConfig::cpu_demo());
        o.validate().unwrap();
        assert!(o.augment.horizontal_flip && !d.augment.horizontal_flip);
        assert_eq!(o.budget.epochs, 33);
        // 1e-3 for epochs 0-24, 1e-4 for the last 8 of 33.
        assert_eq!(o.learning_rate_at(24, 0, 0.0), 1e-3);
        assert_eq!(o.learning_rate_at(25, 0, 0.0), 1e-4);
        // Everything else is the demo's: the same network at twice the size, the same
        // objective and unit.
        assert_eq!((o.model.input.height, o.model.input.width), (64, 208));
        assert_eq!(
            o.model.to_string(),
            d.model.clone().at_size(64, 208).to_string()
        );
        assert_eq!(o.objective.to_string(), d.objective.to_string());
        assert_eq!(o.batch_size, d.batch_size);
    }

    #[test]
    fn presets_are_valid_and_follow_the_paper() {
        let p = TrainConfig::paper_128x416();
        p.validate().unwrap();
        let size = |c: &TrainConfig| (c.model.input.height, c.model.input.width, c.batch_size);
        assert_eq!(size(&p), (128, 416, 4));
        assert_eq!(p.learning_rate_at(0, 0, 0.0), 1e-4);
        assert_eq!(p.learning_rate_at(14, 0, 0.0), 1e-4);
        assert_eq!(p.learning_rate_at(15, 0, 0.0), 1e-5);
        let h = TrainConfig::paper_192x640();
        h.validate().unwrap();
        assert_eq!(size(&h), (192, 640, 3));
        for c in [&p, &h] {
            // Adam (0.9, 0.999), ε 1e-8; α 1, β 0.01; 20 epochs; DDVO's mean of 10; of the
            // extensions only the ones the objective needs (with_paper_additions).
            assert_eq!(adam_field(c, "beta_1") as f32, 0.9);
            assert_eq!(adam_field(c, "beta_2") as f32, 0.999);
            assert_eq!(adam_field(c, "epsilon") as f32, 1e-8);
            let o = &c.objective;
            assert_eq!(o.normalized_inverse_depth_mean, 10.0);
            assert!(o.extensions.auto_mask);
            let limit = o.extensions.scale_limit.as_ref().expect("the scale limit");
            assert_eq!((limit.weight, limit.limit), (1.0, 3.5));
            let e = &o.extensions;
            assert!(!e.min_reprojection && !e.all_pairs_photometric && !e.full_resolution_scales);
            assert!(!e.occlusion_aware_consistency);
            assert!(o.clip_loss && o.depth_consistency && o.backward_sequence);
            assert_eq!(c.model.pose_net.initial_forward_translation, 0.005);
            assert_eq!(c.model.pose_net.output_scale, 0.01);
            assert_eq!(
                (o.depth_consistency_weight, o.smoothness_weight),
                (1.0, 0.01)
            );
            assert_eq!((o.clip_percentile, o.ssim_weight), (95.0, 0.85));
            assert!(c.model.depth_net.super_resolution && !c.model.depth_net.resize_convolution);
            assert_eq!((c.budget.epochs, c.schedule.decay_epoch), (20, 15));
        }
        let d = TrainConfig::cpu_demo();
        d.validate().unwrap();
        assert!(d.objective.extensions.auto_mask && d.objective.clip_loss);
        assert_eq!(d.model.pose_net.initial_forward_translation, 0.05);
        // The paper presets' unit of translation at a mean of 1 (the demo's runs unchanged).
        assert_eq!(d.objective.normalized_inverse_depth_mean, 1.0);
        assert_eq!(d.model.pose_net.output_scale, 0.1);
        assert!(d.objective.extensions.scale_limit.is_none());
        assert_eq!(d.objective.depth_consistency_weight, 0.1);
        assert!(d.model.depth_net.resize_convolution);
        assert_eq!(
            (
                d.model.depth_net.channel_divisor,
                d.model.pose_net.channel_divisor
            ),
            (4, 4)
        );
    }

    #[test]
    fn bad_values_are_named_by_the_part_that_holds_them() {
        let paper = TrainConfig::paper_128x416;
        let cases: Vec<(TrainConfig, &str)> = vec![
            (paper().with_batch_size(0), "batch size"),
            (
                paper().with_model(ModelConfig::new().at_size(100, 416)),
                "multiples of 8",
            ),
            (
                paper().with_augment(AugmentConfig::new().with_contrast_min(1.5)),
                "contrast range",
            ),
            (
                paper().with_augment(AugmentConfig::new().with_saturation(1.0)),
                "saturation",
            ),
            (
                paper().with_augment(AugmentConfig::new().with_hue(f64::NAN)),
                "hue",
            ),
            (
                paper().with_schedule(ScheduleConfig::new().with_learning_rate(f64::NAN)),
                "learning rate",
            ),
            (
                paper().with_budget(BudgetConfig::new().with_max_minutes(Some(-1.0))),
                "max minutes",
            ),
            (
                paper().with_objective(ObjectiveConfig::new().with_clip_percentile(0.0)),
                "clip percentile",
            ),
            (
                paper().with_model(ModelConfig::new().narrowed(1, 0)),
                "min channels",
            ),
            (
                paper().with_model(ModelConfig::new().narrowed(0, 4)),
                "channel divisor",
            ),
            (
                paper().with_objective(
                    ObjectiveConfig::new().with_extensions(
                        monoba_core::Extensions::new()
                            .with_scale_limit(Some(ScaleLimitConfig::new(-1.0))),
                    ),
                ),
                "scale limit weight",
            ),
            (
                paper().with_objective(
                    ObjectiveConfig::new().with_extensions(
                        monoba_core::Extensions::new()
                            .with_scale_limit(Some(ScaleLimitConfig::new(1.0).with_limit(0.0))),
                    ),
                ),
                "scale limit",
            ),
            (
                {
                    let mut c = paper();
                    c.model.pose_net.initial_forward_translation = f64::NAN;
                    c
                },
                "pose initial forward",
            ),
            (
                {
                    let mut c = paper();
                    c.objective.normalized_inverse_depth_mean = 0.0;
                    c
                },
                "normalized inverse depth mean",
            ),
            (
                {
                    let mut c = paper();
                    c.objective.normalized_inverse_depth_mean = f64::INFINITY;
                    c
                },
                "normalized inverse depth mean",
            ),
            (
                paper().with_checkpoints(CheckpointConfig::new().with_keep(0)),
                "keep checkpoints",
            ),
            (
                paper().with_system(SystemConfig::new().with_step_threads(5)),
                "step threads",
            ),
        ];
        for (config, expected) in cases {
            let err = config.validate().unwrap_err().to_string();
            assert!(err.contains(expected), "`{err}` should name `{expected}`");
        }
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = TrainConfig::cpu_demo().with_seed(42);
        let back = TrainConfig::from_json(&c.to_json()).unwrap();
        assert_eq!(back.to_json(), c.to_json());
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad.json");
        std::fs::write(&bad, "{ not json").unwrap();
        let err = TrainConfig::read(&bad).unwrap_err().to_string();
        assert!(err.contains("bad.json"), "{err}");
    }

    #[test]
    fn an_unknown_key_is_an_error_naming_it_not_ignored() {
        let mut v: Value = serde_json::from_str(&TrainConfig::cpu_demo().to_json()).unwrap();
        v["objective"]["extensions"]["automask"] = Value::Bool(true);
        let err = TrainConfig::from_json(&v.to_string()).unwrap_err();
        assert!(err.contains("objective.extensions.automask"), "{err}");
    }

    #[test]
    fn learning_rate_decays_at_the_epoch_or_at_the_budget_fraction() {
        let mut c = TrainConfig::paper_128x416();
        c.budget.max_steps = Some(1000);
        c.budget.max_minutes = Some(10.0);
        c.schedule.decay_at_fraction = Some(0.75);
        assert_eq!(c.learning_rate_at(0, 749, 0.0), 1e-4);
        assert_eq!(c.learning_rate_at(0, 750, 0.0), 1e-5);
        // Minutes: 7.5 of 10 spent.
        assert_eq!(c.learning_rate_at(0, 10, 449.0), 1e-4);
        assert_eq!(c.learning_rate_at(0, 10, 450.0), 1e-5);
        // The epoch rule still applies.
        assert_eq!(c.learning_rate_at(15, 0, 0.0), 1e-5);
        // No fraction: the epoch rule alone.
        let mut plain = c.clone();
        plain.schedule.decay_at_fraction = None;
        assert_eq!(plain.learning_rate_at(0, 999, 599.0), 1e-4);
        let mut no_budget = c.clone();
        no_budget.budget = BudgetConfig::new();
        let err = no_budget.validate().unwrap_err().to_string();
        assert!(
            err.contains("decay at fraction") && err.contains("budget"),
            "{err}"
        );
        for bad in [0.0, 1.5, f64::NAN] {
            let mut b = c.clone();
            b.schedule.decay_at_fraction = Some(bad);
            let err = b.validate().unwrap_err();
            assert!(err.to_string().contains("decay at fraction"), "{err}");
        }
        for bad in [0.0, 1.0, -0.5, f64::NAN] {
            let mut b = c.clone();
            b.schedule.weight_average_decay = Some(bad);
            let err = b.validate().unwrap_err();
            assert!(err.to_string().contains("weight average decay"), "{err}");
        }
        c.schedule.weight_average_decay = Some(0.995);
        c.validate().unwrap();
    }

    #[test]
    fn a_config_written_before_a_field_existed_reads_with_its_default() {
        let c = TrainConfig::cpu_demo().with_seed(7);
        let mut v: Value = serde_json::from_str(&c.to_json()).unwrap();
        v["objective"]
            .as_object_mut()
            .unwrap()
            .remove("ssim_weight");
        v["checkpoints"].as_object_mut().unwrap().remove("keep");
        let back = TrainConfig::from_json(&v.to_string()).unwrap();
        assert_eq!(back.objective.ssim_weight, 0.85);
        assert_eq!(back.checkpoints.keep, CheckpointConfig::new().keep);
        assert_eq!(back.seed, 7);
        assert_eq!(back.budget.max_minutes, c.budget.max_minutes);
        assert_eq!(back.objective.depth_consistency_weight, 0.1);
    }

    #[test]
    fn set_reaches_any_setting_by_its_path_and_names_a_wrong_one() {
        let mut c = TrainConfig::paper_128x416();
        c.set("objective.extensions.auto_mask", "true").unwrap();
        c.set("system.cache_mib", "512").unwrap();
        c.set(
            "objective.extensions.scale_limit",
            r#"{"weight": 0.5, "limit": 3}"#,
        )
        .unwrap();
        c.set("optimizer.epsilon", "1e-6").unwrap();
        assert!(c.objective.extensions.auto_mask);
        assert_eq!(c.system.cache_mib, 512);
        let limit = c.objective.extensions.scale_limit.as_ref().unwrap();
        assert_eq!((limit.weight, limit.limit), (0.5, 3.0));
        assert_eq!(adam_field(&c, "epsilon") as f32, 1e-6);
        // The rest is the paper's still.
        assert_eq!(c.objective.depth_consistency_weight, 1.0);
        let wrong = c.set("objective.extensions.automask", "true").unwrap_err();
        assert!(wrong.to_string().contains("automask"), "{wrong}");
        assert!(
            wrong.to_string().contains("auto_mask"),
            "lists the real keys: {wrong}"
        );
        let misfit = c.set("batch_size", "many").unwrap_err().to_string();
        assert!(misfit.contains("batch_size"), "{misfit}");
        let into_value = c.set("seed.x", "1").unwrap_err().to_string();
        assert!(into_value.contains("seed"), "{into_value}");
        // A group given a plain value names what it holds, not serde's internal type.
        let group = c.set("objective", "5").unwrap_err().to_string();
        assert!(
            group.contains("group of settings") && group.contains("clip_loss"),
            "{group}"
        );
        assert!(!group.contains("Serde"), "{group}");
        // A number beyond f64 is said to be one, not taken for a string.
        let huge = c
            .set("schedule.learning_rate", "1e400")
            .unwrap_err()
            .to_string();
        assert!(
            huge.contains("beyond the range of a 64-bit float"),
            "{huge}"
        );
    }
}
