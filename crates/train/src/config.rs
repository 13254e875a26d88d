//! [`TrainConfig`]: the model/objective settings of `monoba-core` plus the optimisation,
//! augmentation, budget and bookkeeping of a run. Saved as `config.json` beside the weights.

use burn::prelude::Config;
use monoba_core::MonobaConfig;

use crate::{Result, TrainError};

/// Everything a training run needs to know; the defaults are the paper's (Sec. 4.1).
#[derive(Config, Debug)]
pub struct TrainConfig {
    /// Networks and objective (`monoba_core::MonobaConfig`); its `learning_rate` is the
    /// initial rate.
    pub model: MonobaConfig,
    /// Snippets per batch (paper: 4 at 128x416, 3 at 192x640).
    #[config(default = 4)]
    pub batch_size: usize,
    /// Epochs (paper: 20).
    #[config(default = 20)]
    pub epochs: usize,
    /// After this many epochs the learning rate becomes `decayed_learning_rate`
    /// (paper: 1e-4 for 15 epochs, then 1e-5).
    #[config(default = 15)]
    pub decay_epoch: usize,
    /// Learning rate after `decay_epoch` (paper: 1e-5).
    #[config(default = 1e-5)]
    pub decayed_learning_rate: f64,
    /// With a budget (`max_steps`, `max_minutes`): the learning rate becomes
    /// `decayed_learning_rate` once this fraction of the budget is spent (steps or minutes,
    /// whichever is further along), or at `decay_epoch`, whichever comes first. The paper's
    /// schedule decays after 15 of 20 epochs: 0.75 of the run.
    #[config(default = "None")]
    pub decay_at_fraction: Option<f64>,
    /// The learning rate rises linearly over the first this many steps, from
    /// `1 / warmup_steps` of its value (Goyal et al. 2017, "Accurate, large minibatch SGD",
    /// Sec. 2.2): Adam's first updates move every weight by about the full learning rate
    /// whatever its gradient's size. 0: none (the paper).
    #[config(default = 0)]
    pub warmup_steps: usize,
    /// Adam β1, β2 and ε (paper: 0.9, 0.999; ε is PyTorch's and TensorFlow-SfMLearner's 1e-8).
    #[config(default = 0.9)]
    pub adam_beta1: f32,
    #[config(default = 0.999)]
    pub adam_beta2: f32,
    #[config(default = 1e-8)]
    pub adam_epsilon: f32,
    /// Stop after this many optimiser steps in all (budget; none: run all epochs).
    #[config(default = "None")]
    pub max_steps: Option<usize>,
    /// Stop once this many minutes of training have passed, counted over resumes (budget).
    #[config(default = "None")]
    pub max_minutes: Option<f64>,
    /// Photometric augmentation of each snippet, the same for all its frames (paper).
    #[config(default = true)]
    pub augment: bool,
    /// Contrast factor range (paper: ×[0.8, 1.2]), applied to 0..255 intensities.
    #[config(default = 0.8)]
    pub contrast_min: f64,
    #[config(default = 1.2)]
    pub contrast_max: f64,
    /// Brightness offset range ±this, in 0..255 intensity units (paper: ±10).
    #[config(default = 10.0)]
    pub brightness: f64,
    /// Seed of the epoch orders and augmentations (and of weight initialisation).
    #[config(default = 0)]
    pub seed: u64,
    /// Write a checkpoint every this many steps...
    #[config(default = 1000)]
    pub checkpoint_every_steps: usize,
    /// ...or after this many minutes since the last one, whichever comes first.
    #[config(default = 10.0)]
    pub checkpoint_every_minutes: f64,
    /// Checkpoints kept on disk (the newest ones).
    #[config(default = 2)]
    pub keep_checkpoints: usize,
    /// Validate (Eigen metrics on the evaluation split, val loss) every this many steps;
    /// also at the end.
    #[config(default = 1000)]
    pub validate_every_steps: usize,
    /// Validation snippets whose loss is averaged (0: no val loss).
    #[config(default = 32)]
    pub val_snippets: usize,
    /// Batches decoded ahead by the loader thread.
    #[config(default = 4)]
    pub prefetch_batches: usize,
    /// Decoded frames kept in memory when the whole set fits in this many MiB.
    #[config(default = 2048)]
    pub cache_mib: usize,
    /// Threads that compute one step's gradients, each on its share of the batch (data
    /// parallelism on one machine, the batch's objective unchanged: see
    /// `monoba_core::objective_gradients`). 0: automatic, the CPU's cores (capped at the batch
    /// size) on the Flex backend and 1 on any other.
    ///
    /// Why: at the demo's sizes Flex's kernels stay below their own multi-threading
    /// thresholds, so a single-threaded step left the second core of a 2-core machine idle
    /// (user time = wall time).
    #[config(default = 0)]
    pub step_threads: usize,
}

impl TrainConfig {
    /// The paper's main setting: 128x416, batch 4, 20 epochs (lr 1e-4, 1e-5 after 15).
    pub fn paper_128x416() -> Self {
        Self::new(MonobaConfig::paper_128x416())
    }

    /// The paper's high-resolution setting: 192x640, batch 3.
    pub fn paper_192x640() -> Self {
        Self::new(MonobaConfig::paper_192x640()).with_batch_size(3)
    }

    /// The CPU demo preset: the paper's objective with every component on (plus the two
    /// additions below), on a network with a quarter of the channels at 32x104 input (64x208
    /// depth with super-resolution), with a 10x higher learning rate and a 10x larger pose
    /// output scale, and a 12-minute budget.
    ///
    /// Why these values (measured on the synthetic world, 2-core CPU, see the README):
    /// - 32x104: the step costs 0.38 s against 1.3 s at 64x208; the loss terms at the
    ///   super-resolved scale dominate the step, so resolution buys the most steps.
    /// - pose output scale 0.1: depth is DDVO-normalised (mean inverse depth 1), so a car's
    ///   ~1 m per frame is a translation of ~0.1 in those units, 10 raw units at SfMLearner's
    ///   0.01. At 0.01 abs_rel did not move in 1000 steps; at 0.1 it fell from 0.53 to 0.38 by
    ///   step 584.
    /// - lr 1e-3: with it abs_rel was 0.275 after 1500 steps, against 0.32 with 4e-4.
    /// - Two additions to the paper, with which every seed tried learns (experiments/README.md,
    ///   runs amf*: seeds 0-2 end at 0.243-0.301 after 2000 steps, against 0.293-0.650 without):
    ///   monodepth2's auto-masking, which keeps what moves with the camera and textureless
    ///   regions from pulling the depth to "far", and a pose network that starts at a forward
    ///   motion of 0.05 normalised units per frame (about half the world's: ~1 m per frame at
    ///   ~10.5 m mean inverse-depth distance is 0.09). Auto-masking alone stalls the start
    ///   (with no motion the unwarped source is as good as any warp, so no pixel learns); the
    ///   forward start alone leaves the raw scale free to saturate.
    /// - Depth-consistency weight α = 0.1 instead of the paper's 1 (runs dcw*). With α = 1
    ///   the depth maps were a smooth street-canyon layout with no objects in it: the term is
    ///   lowest for depth with no edges (bilinear sampling across a depth edge and occlusions
    ///   cost the true depth 0.02 a pixel, a smooth map 0.007), and on textureless car bodies
    ///   the photometric term cannot pay for an edge. At 0.1 the term still ties the frames'
    ///   scales and the objects appear: seed 0 reached 0.188 after 1500 steps (0.308 at 1).
    pub fn cpu_demo() -> Self {
        Self::new(
            MonobaConfig::paper_128x416()
                .with_height(32)
                .with_width(104)
                .with_channel_divisor(4)
                .with_learning_rate(1e-3)
                .with_pose_output_scale(0.1)
                .with_auto_mask(true)
                .with_pose_initial_forward(0.05)
                .with_depth_consistency_weight(0.1),
        )
        .with_decay_epoch(1_000_000)
        .with_epochs(1_000_000)
        .with_max_minutes(Some(12.0))
        .with_checkpoint_every_steps(250)
        .with_checkpoint_every_minutes(2.0)
        .with_validate_every_steps(200)
        .with_val_snippets(8)
    }

    /// The number of threads a step runs on `device` (see [`Self::step_threads`]).
    pub fn resolved_step_threads(&self, device: &burn::tensor::Device) -> usize {
        let threads = match self.step_threads {
            0 => monoba_core::automatic_step_threads(device),
            n => n,
        };
        threads.clamp(1, self.batch_size.max(1))
    }

    /// The learning rate at `epoch`, after `step` steps and `elapsed_s` seconds of training:
    /// decayed from `decay_epoch` on, or once `decay_at_fraction` of the budget is spent, and
    /// scaled down over the first `warmup_steps`.
    pub fn learning_rate_at(&self, epoch: usize, step: usize, elapsed_s: f64) -> f64 {
        let budget_spent = self.decay_at_fraction.is_some_and(|f| {
            let by_steps = self.max_steps.map_or(0.0, |m| step as f64 / m as f64);
            let by_time = self.max_minutes.map_or(0.0, |m| elapsed_s / (m * 60.0));
            by_steps.max(by_time) >= f
        });
        let lr = if epoch < self.decay_epoch && !budget_spent {
            self.model.learning_rate
        } else {
            self.decayed_learning_rate
        };
        match self.warmup_steps {
            0 => lr,
            n => lr * ((step + 1) as f64 / n as f64).min(1.0),
        }
    }

    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: String, reason: &str| {
            Err(TrainError::BadConfig {
                name,
                value,
                reason: reason.to_string(),
            })
        };
        let m = &self.model;
        if !(16..=4096).contains(&m.height) || !(16..=4096).contains(&m.width) {
            return bad(
                "model size",
                format!("{}x{}", m.width, m.height),
                "width and height must be in 16..=4096",
            );
        }
        if !m.height.is_multiple_of(8) || !m.width.is_multiple_of(8) {
            return bad(
                "model size",
                format!("{}x{}", m.width, m.height),
                "width and height must be multiples of 8 (the 4 scales halve them 3 times)",
            );
        }
        if !(2..=16).contains(&m.snippet_frames) {
            return bad(
                "snippet frames",
                m.snippet_frames.to_string(),
                "must be in 2..=16",
            );
        }
        if !(m.clip_percentile > 0.0 && m.clip_percentile <= 100.0) {
            return bad(
                "clip percentile",
                m.clip_percentile.to_string(),
                "must be in (0, 100]",
            );
        }
        if !(m.channel_divisor >= 1 && m.channel_divisor <= 32) {
            return bad(
                "channel divisor",
                m.channel_divisor.to_string(),
                "must be in 1..=32",
            );
        }
        if !(1..=512).contains(&m.min_channels) {
            return bad(
                "min channels",
                m.min_channels.to_string(),
                "must be in 1..=512",
            );
        }
        if let Some(f) = self.decay_at_fraction {
            if !(f > 0.0 && f <= 1.0) {
                return bad("decay at fraction", f.to_string(), "must be in (0, 1]");
            }
            if self.max_steps.is_none() && self.max_minutes.is_none() {
                return bad(
                    "decay at fraction",
                    f.to_string(),
                    "needs a budget to be a fraction of (max steps or max minutes)",
                );
            }
        }
        for (name, v) in [
            ("learning rate", m.learning_rate),
            ("decayed learning rate", self.decayed_learning_rate),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return bad(name, v.to_string(), "must be in (0, 1)");
            }
        }
        for (name, v) in [
            ("depth consistency weight", m.depth_consistency_weight),
            ("smoothness weight", m.smoothness_weight),
            ("scale limit weight", m.scale_limit_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v.to_string(), "must be a non-negative number");
            }
        }
        if !(m.scale_limit.is_finite() && m.scale_limit > 0.0) {
            return bad(
                "scale limit",
                m.scale_limit.to_string(),
                "must be a positive number",
            );
        }
        if !m.pose_initial_forward.is_finite() {
            return bad(
                "pose initial forward",
                m.pose_initial_forward.to_string(),
                "must be a finite number",
            );
        }
        if !(0.0..=1.0).contains(&m.ssim_weight) {
            return bad(
                "ssim weight",
                m.ssim_weight.to_string(),
                "must be in [0, 1]",
            );
        }
        if self.batch_size == 0 || self.batch_size > 256 {
            return bad(
                "batch size",
                self.batch_size.to_string(),
                "must be in 1..=256",
            );
        }
        if self.epochs == 0 {
            return bad("epochs", "0".into(), "must be at least 1");
        }
        if !(self.contrast_min > 0.0 && self.contrast_min <= self.contrast_max) {
            return bad(
                "contrast range",
                format!("[{}, {}]", self.contrast_min, self.contrast_max),
                "needs 0 < min <= max",
            );
        }
        if !(self.brightness.is_finite() && (0.0..=255.0).contains(&self.brightness)) {
            return bad(
                "brightness",
                self.brightness.to_string(),
                "must be in [0, 255]",
            );
        }
        if let Some(m) = self.max_minutes {
            if !(m.is_finite() && m > 0.0) {
                return bad("max minutes", m.to_string(), "must be a positive number");
            }
        }
        if self.max_steps == Some(0) {
            return bad("max steps", "0".into(), "must be at least 1");
        }
        if self.checkpoint_every_steps == 0
            || !(self.checkpoint_every_minutes.is_finite() && self.checkpoint_every_minutes > 0.0)
        {
            return bad(
                "checkpoint interval",
                format!(
                    "{} steps / {} min",
                    self.checkpoint_every_steps, self.checkpoint_every_minutes
                ),
                "both must be positive",
            );
        }
        if self.keep_checkpoints == 0 {
            return bad("keep checkpoints", "0".into(), "must be at least 1");
        }
        if self.validate_every_steps == 0 {
            return bad("validate every", "0".into(), "must be at least 1 step");
        }
        if self.prefetch_batches == 0 {
            return bad("prefetch batches", "0".into(), "must be at least 1");
        }
        Ok(())
    }

    /// Reads a JSON config file (the format saved beside checkpoints); errors name the file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::io("read", path, e))?;
        let config = Self::from_json(&text)
            .map_err(|e| TrainError::bad_input(path, format!("not a training config: {e}")))?;
        config.validate()?;
        Ok(config)
    }

    /// Parses a config; a field the text does not name takes its `#[config(default)]` value,
    /// so a config written by an earlier version still loads (a run resumed from it trains
    /// with the current defaults of the fields it lacks).
    pub fn from_json(text: &str) -> std::result::Result<Self, serde_json::Error> {
        let given: serde_json::Value = serde_json::from_str(text)?;
        let mut merged = serde_json::to_value(Self::new(MonobaConfig::new()))?;
        fn overlay(base: &mut serde_json::Value, given: serde_json::Value) {
            match (base, given) {
                (serde_json::Value::Object(b), serde_json::Value::Object(g)) => {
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
        overlay(&mut merged, given);
        serde_json::from_value(merged)
    }

    /// Writes the config as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a config always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_follow_the_paper() {
        let p = TrainConfig::paper_128x416();
        p.validate().unwrap();
        assert_eq!((p.model.height, p.model.width, p.batch_size), (128, 416, 4));
        assert_eq!(p.learning_rate_at(0, 0, 0.0), 1e-4);
        assert_eq!(p.learning_rate_at(14, 0, 0.0), 1e-4);
        assert_eq!(p.learning_rate_at(15, 0, 0.0), 1e-5);
        let h = TrainConfig::paper_192x640();
        h.validate().unwrap();
        assert_eq!((h.model.height, h.model.width, h.batch_size), (192, 640, 3));
        // The additions to the paper stay off in its presets, and its weights α 1, β 0.01.
        for c in [&p, &h] {
            let m = &c.model;
            assert!(!m.auto_mask && !m.he_init && c.warmup_steps == 0);
            assert_eq!((m.pose_initial_forward, m.scale_limit_weight), (0.0, 0.0));
            assert_eq!(
                (m.depth_consistency_weight, m.smoothness_weight),
                (1.0, 0.01)
            );
        }
        let d = TrainConfig::cpu_demo();
        d.validate().unwrap();
        assert!(d.model.auto_mask && d.model.clip_loss && d.model.depth_consistency);
        assert_eq!(d.model.pose_initial_forward, 0.05);
        assert_eq!(d.model.depth_consistency_weight, 0.1);
    }

    #[test]
    fn bad_values_are_named() {
        let cases: Vec<(TrainConfig, &str)> = vec![
            (
                TrainConfig::paper_128x416().with_batch_size(0),
                "batch size",
            ),
            (
                TrainConfig::new(MonobaConfig::new().with_height(100)),
                "multiples of 8",
            ),
            (
                TrainConfig::paper_128x416().with_contrast_min(1.5),
                "contrast range",
            ),
            (
                TrainConfig::new(MonobaConfig::new().with_learning_rate(f64::NAN)),
                "learning rate",
            ),
            (
                TrainConfig::paper_128x416().with_max_minutes(Some(-1.0)),
                "max minutes",
            ),
            (
                TrainConfig::new(MonobaConfig::new().with_clip_percentile(0.0)),
                "clip percentile",
            ),
            (
                TrainConfig::new(MonobaConfig::new().with_min_channels(0)),
                "min channels",
            ),
            (
                TrainConfig::new(MonobaConfig::new().with_scale_limit_weight(-1.0)),
                "scale limit weight",
            ),
            (
                TrainConfig::new(MonobaConfig::new().with_scale_limit(0.0)),
                "scale limit",
            ),
            (
                TrainConfig::new(MonobaConfig::new().with_pose_initial_forward(f64::NAN)),
                "pose initial forward",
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
        let back: TrainConfig = serde_json::from_str(&c.to_json()).unwrap();
        assert_eq!(back.to_json(), c.to_json());
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad.json");
        std::fs::write(&bad, "{ not json").unwrap();
        let err = TrainConfig::read(&bad).unwrap_err().to_string();
        assert!(err.contains("bad.json"), "{err}");
    }

    #[test]
    fn learning_rate_decays_at_the_epoch_or_at_the_budget_fraction() {
        let c = TrainConfig::paper_128x416()
            .with_max_steps(Some(1000))
            .with_max_minutes(Some(10.0))
            .with_decay_at_fraction(Some(0.75));
        assert_eq!(c.learning_rate_at(0, 749, 0.0), 1e-4);
        assert_eq!(c.learning_rate_at(0, 750, 0.0), 1e-5);
        // Minutes: 7.5 of 10 spent.
        assert_eq!(c.learning_rate_at(0, 10, 449.0), 1e-4);
        assert_eq!(c.learning_rate_at(0, 10, 450.0), 1e-5);
        // The epoch rule still applies.
        assert_eq!(c.learning_rate_at(15, 0, 0.0), 1e-5);
        // No fraction: the epoch rule alone.
        let plain = c.clone().with_decay_at_fraction(None);
        assert_eq!(plain.learning_rate_at(0, 999, 599.0), 1e-4);
        let warm = c.clone().with_warmup_steps(100);
        let close = |a: f64, e: f64| (a - e).abs() < 1e-15;
        assert!(close(warm.learning_rate_at(0, 0, 0.0), 1e-6));
        assert!(close(warm.learning_rate_at(0, 49, 0.0), 0.5e-4));
        assert_eq!(warm.learning_rate_at(0, 99, 0.0), 1e-4);
        assert_eq!(warm.learning_rate_at(0, 500, 0.0), 1e-4);
        let no_budget = c
            .clone()
            .with_max_steps(None)
            .with_max_minutes(None)
            .validate()
            .unwrap_err()
            .to_string();
        assert!(
            no_budget.contains("decay at fraction") && no_budget.contains("budget"),
            "{no_budget}"
        );
        for bad in [0.0, 1.5, f64::NAN] {
            let err = c
                .clone()
                .with_decay_at_fraction(Some(bad))
                .validate()
                .unwrap_err();
            assert!(err.to_string().contains("decay at fraction"), "{err}");
        }
    }

    #[test]
    fn a_config_written_before_a_field_existed_reads_with_its_default() {
        let mut c = TrainConfig::cpu_demo().with_seed(7);
        c.model.mean_over_all_pixels = true;
        let mut v: serde_json::Value = serde_json::from_str(&c.to_json()).unwrap();
        v["model"]
            .as_object_mut()
            .unwrap()
            .remove("mean_over_all_pixels");
        v.as_object_mut().unwrap().remove("keep_checkpoints");
        let back = TrainConfig::from_json(&v.to_string()).unwrap();
        assert!(!back.model.mean_over_all_pixels);
        assert_eq!(
            back.keep_checkpoints,
            TrainConfig::new(MonobaConfig::new()).keep_checkpoints
        );
        assert_eq!(back.seed, 7);
        assert_eq!(back.max_minutes, c.max_minutes);
        // A field the text names keeps the text's value, also when it differs from the default.
        let full = TrainConfig::from_json(&c.to_json()).unwrap();
        assert!(full.model.mean_over_all_pixels);
    }
}
