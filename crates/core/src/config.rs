//! The model's and the objective's settings, each part validating itself. The paper's method
//! is [`ObjectiveConfig`]'s own fields; what monoba adds beyond the paper sits apart, in
//! [`Extensions`] (and the pose net's forward start, [`PoseNetConfig::initial_forward_translation`]).

use burn::prelude::Config;

use crate::error::ConfigError;
use crate::nets::{DispNetConfig, PoseNetConfig};

/// The networks' input: image size and snippet length.
#[derive(Config, Debug)]
pub struct InputConfig {
    /// Input height (paper: 128, as SfMLearner).
    #[config(default = 128)]
    pub height: usize,
    /// Input width (paper: 416).
    #[config(default = 416)]
    pub width: usize,
    /// Frames per snippet (paper and SfMLearner: 3).
    #[config(default = 3)]
    pub snippet_frames: usize,
}

impl InputConfig {
    /// Rejects sizes the networks cannot take, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let size = format!("{}x{}", self.width, self.height);
        if !(16..=4096).contains(&self.height) || !(16..=4096).contains(&self.width) {
            return ConfigError::bad("model size", size, "width and height must be in 16..=4096");
        }
        if !self.height.is_multiple_of(8) || !self.width.is_multiple_of(8) {
            return ConfigError::bad(
                "model size",
                size,
                "width and height must be multiples of 8 (the 4 scales halve them 3 times)",
            );
        }
        if !(2..=16).contains(&self.snippet_frames) {
            return ConfigError::bad("snippet frames", self.snippet_frames, "must be in 2..=16");
        }
        Ok(())
    }
}

/// Depth and pose networks and what they see.
#[derive(Config, Debug)]
pub struct ModelConfig {
    /// Image size and snippet length.
    #[config(default = "InputConfig::new()")]
    pub input: InputConfig,
    /// The depth network (DispNet with the super-resolution layer).
    #[config(default = "DispNetConfig::new()")]
    pub depth_net: DispNetConfig,
    /// The pose network (one pair of consecutive frames).
    #[config(default = "PoseNetConfig::new()")]
    pub pose_net: PoseNetConfig,
}

impl ModelConfig {
    /// The paper's main setting: 128x416 input (256x832 depth).
    pub fn paper_128x416() -> Self {
        Self::new()
    }

    /// The paper's high-resolution setting: 192x640 input (384x1280 depth).
    pub fn paper_192x640() -> Self {
        Self::new().with_input(InputConfig::new().with_height(192).with_width(640))
    }

    /// The same model at `height x width`.
    pub fn at_size(mut self, height: usize, width: usize) -> Self {
        self.input.height = height;
        self.input.width = width;
        self
    }

    /// Both networks narrowed alike (see [`crate::nets::narrowed`]).
    pub fn narrowed(mut self, channel_divisor: usize, min_channels: usize) -> Self {
        self.depth_net.channel_divisor = channel_divisor;
        self.depth_net.min_channels = min_channels;
        self.pose_net.channel_divisor = channel_divisor;
        self.pose_net.min_channels = min_channels;
        self
    }

    /// Rejects values no model can use, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.input.validate()?;
        self.depth_net.validate()?;
        self.pose_net.validate()
    }
}

/// The paper's objective (Sec. 3): its terms, their switches for the ablation, and weights.
#[derive(Config, Debug)]
pub struct ObjectiveConfig {
    /// Backward sequence (paper Sec. 3.1): the terms also on the reversed snippet.
    #[config(default = true)]
    pub backward_sequence: bool,
    /// Cross-sequence depth consistency (paper Sec. 3.2, "bundle adjustment").
    #[config(default = true)]
    pub depth_consistency: bool,
    /// Clip loss (paper Sec. 3.4) on the photometric and depth-consistency terms.
    #[config(default = true)]
    pub clip_loss: bool,
    /// Percentile of the clip loss (paper: 95).
    #[config(default = 95.0)]
    pub clip_percentile: f64,
    /// α of the objective, weight of depth consistency (paper: 1).
    #[config(default = 1.0)]
    pub depth_consistency_weight: f64,
    /// β of the objective, weight of smoothness (paper: 0.01).
    #[config(default = 0.01)]
    pub smoothness_weight: f64,
    /// SSIM weight of the photometric cost (paper and monodepth2: 0.85).
    #[config(default = 0.85)]
    pub ssim_weight: f64,
    /// DDVO normalisation by one mean per snippet (all its frames, finest scale), as DDVO's
    /// code does; `false`: each map by its own mean, which gives a snippet's frames different
    /// depth scales under the depth-consistency term (experiments/2026-12-14-objective-at-truth.md).
    #[config(default = true)]
    pub normalize_over_snippet: bool,
    /// The mean inverse depth the DDVO normalisation gives each snippet (or map): the unit of
    /// depth and so of the pose network's translation. DDVO's code divides by
    /// `inv_depth_pyramid[0].mean() * 0.1`, a mean of 10 (`LKVOLearner`/`SfMLearner.py`), which
    /// puts a KITTI frame's motion at about one raw unit of SfMLearner's pose output (scale
    /// 0.01); at a mean of 1 it is about ten, out of reach of the first epochs
    /// (experiments/2026-12-24-paper-preset-learning.md). Configs written before this field
    /// existed were trained at 1 and load as 1.
    #[config(default = 10.0)]
    pub normalized_inverse_depth_mean: f64,
    /// What monoba adds beyond the paper; all off by default.
    #[config(default = "Extensions::new()")]
    pub extensions: Extensions,
}

impl ObjectiveConfig {
    /// Rejects values no objective can use, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.clip_percentile > 0.0 && self.clip_percentile <= 100.0) {
            return ConfigError::bad(
                "clip percentile",
                self.clip_percentile,
                "must be in (0, 100]",
            );
        }
        for (name, v) in [
            ("depth consistency weight", self.depth_consistency_weight),
            ("smoothness weight", self.smoothness_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return ConfigError::bad(name, v, "must be a non-negative number");
            }
        }
        if !(self.normalized_inverse_depth_mean.is_finite()
            && self.normalized_inverse_depth_mean > 0.0)
        {
            return ConfigError::bad(
                "normalized inverse depth mean",
                self.normalized_inverse_depth_mean,
                "must be a positive number",
            );
        }
        if !(0.0..=1.0).contains(&self.ssim_weight) {
            return ConfigError::bad("ssim weight", self.ssim_weight, "must be in [0, 1]");
        }
        self.extensions.validate()
    }
}

/// Additions to the paper's objective, each one field, off by default.
#[derive(Config, Debug)]
pub struct Extensions {
    /// monodepth2's auto-masking (Godard et al. 2019, Sec. 3.3): a pixel's photometric cost
    /// is the lower of the warped and the unwarped source's, so what moves with the camera and
    /// textureless regions, whose cost no depth can lower, give no gradient.
    #[config(default = false)]
    pub auto_mask: bool,
    /// monodepth2's per-pixel minimum reprojection (Godard et al. 2019, Sec. 3.2): each
    /// target's photometric cost is, per pixel, the lowest over every other frame of the
    /// snippet warped into it (consecutive and chained poses, in the directions the objective
    /// runs), so a pixel occluded or out of view in one source is scored by a source that
    /// sees it. The two photometric terms become one (`photometric_forward`).
    #[config(default = false)]
    pub min_reprojection: bool,
    /// The photometric cost of every pair `(t, t+n)` of the snippet, `n ≥ 2` too (through
    /// the chained poses, in the directions the objective runs), pooled with the consecutive
    /// pairs' in each direction's masked mean, as the depth-consistency term pools them. Why: a far point
    /// moves a fraction of a pixel between consecutive frames at a CPU's resolutions, and the
    /// wider baselines give it the parallax the depth needs. With `min_reprojection` the
    /// pairs are there already, as sources of the minimum.
    #[config(default = false)]
    pub all_pairs_photometric: bool,
    /// monodepth2's full-resolution multi-scale loss (Godard et al. 2019, "Multi-scale
    /// Estimation"): a scale's inverse depth coarser than the loss frames is bilinearly
    /// up-sampled to their size before its photometric and depth-consistency costs, so every
    /// scale is scored on the same pixels; smoothness stays at the scale's own size. Why: a
    /// coarse scale's cost on down-sampled frames rewards holes and texture-copy in
    /// low-texture regions, and sees a far point's parallax shrink with it.
    #[config(default = false)]
    pub full_resolution_scales: bool,
    /// Occlusion-aware depth consistency (Gordon et al. 2019, "Depth from Videos in the Wild",
    /// Sec. 3.3): a target point that lands behind the source's surface at its projection is
    /// hidden in the source, and leaves the depth-consistency cost set. Why: at an object's
    /// edge the background's points project onto the object, and the plain term pulls the
    /// background towards the object's depth.
    #[config(default = false)]
    pub occlusion_aware_consistency: bool,
    /// A limit on the raw disparity scale, which the DDVO normalisation leaves free
    /// (experiments/2026-12-15-failure-fixes.md); `None`: none (the paper).
    #[config(default = "None")]
    pub scale_limit: Option<ScaleLimitConfig>,
}

impl Extensions {
    /// Rejects values no objective can use, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        match &self.scale_limit {
            Some(limit) => limit.validate(),
            None => Ok(()),
        }
    }
}

/// The term `weight · mean over snippets of max(0, ln(m / limit))²`, `m` a snippet's mean raw
/// inverse depth (finest scale, before the DDVO normalisation). Why: the normalisation makes
/// the other terms blind to `m`, and once `m` drifts up the heads' sigmoid cap
/// (`DISP_SCALING + MIN_DISP`) keeps near pixels from being near.
#[derive(Config, Debug)]
pub struct ScaleLimitConfig {
    /// Weight of the term.
    pub weight: f64,
    /// The `m` above which the term acts: 2 leaves 5x headroom to the sigmoid's cap of 10.01.
    #[config(default = 2.0)]
    pub limit: f64,
}

impl ScaleLimitConfig {
    /// Rejects values no objective can use, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.weight.is_finite() && self.weight >= 0.0) {
            return ConfigError::bad(
                "scale limit weight",
                self.weight,
                "must be a non-negative number",
            );
        }
        if !(self.limit.is_finite() && self.limit > 0.0) {
            return ConfigError::bad("scale limit", self.limit, "must be a positive number");
        }
        Ok(())
    }
}
