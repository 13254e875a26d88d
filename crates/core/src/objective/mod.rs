//! The paper's training objective over a snippet batch.
//!
//! `Σ_{s=1..4} L_s / 2^(s−1)`,
//! `L_s = ρ(L_re^f) + ρ(L_re^b) + α (ρ(L_dc^f) + ρ(L_dc^b)) + β L_ds`, ρ = clip loss then mean.
//!
//! - `L_re^f`: photometric cost of every consecutive pair `(i, i+1)` of the snippet, target
//!   `i`, source `i+1`, with `D_i` and `T(i+1 ← i)`; `L_re^b` the same on the reversed snippet
//!   (target `i+1`, source `i`, `D_{i+1}`, `T(i ← i+1)` = the inverse).
//! - `L_dc^f`: depth consistency of every `(t, t+n)`, `n ≥ 1`: `D_t`'s points moved by the
//!   chained `T(t+n ← t)` against `D_{t+n}` sampled at their projections; `L_dc^b` from `t+n`
//!   to `t`.
//! - `L_ds`: edge-aware smoothness of every frame's disparity, averaged over frames.
//! - A term's cost set at one scale is the union of the valid pixels of all its pairs and of
//!   the whole batch; its clip percentile and mean are taken over that set.
//!
//! Scales: the depth network's 4 outputs (see `nets::DispOutput`). At scale factor `f` the
//! images are resized to `f·H x f·W` (2x: bilinear up-sampling, `align_corners = false`;
//! 1/2^k: repeated 2x2 average pooling) and the intrinsics scaled by
//! `geometry::scale_intrinsics` (pixel-centre convention).
//! Depth is `1 / (c · disp / m)` (DDVO normalisation), `m` the mean inverse depth of the
//! snippet's frames at the finest scale, one factor for all scales
//! (`nets::snippet_inverse_depth_mean`), or with `normalize_over_snippet = false` each map's own
//! mean; `c` is `normalized_inverse_depth_mean` (DDVO's code: 10).
//!
//! Files: this one (entry points, the term values, [`BatchShare`]), `scales.rs` (the sum
//! over scales and terms), `pairs.rs` (one warp's costs), `rho.rs` (clip loss and mean of a
//! cost set). The threaded step is [`crate::step`].

mod pairs;
mod rho;
mod scales;

use burn::tensor::Tensor;

use crate::batch::Batch;
use crate::config::ObjectiveConfig;
use crate::geometry::pose_vector_to_transform;
use crate::model::MonobaModel;

/// How the objective of one share of a batch meets the other shares, so that batch-wide
/// statistics (a cost set's pixel count and clip percentile) are those of the whole batch and
/// the shares' objectives sum to the batch's. [`WholeBatch`] is a batch on its own; the
/// threaded step ([`crate::step`]) gives each thread its share.
pub trait BatchShare {
    /// Every share's `values`, concatenated in share order. Each share calls it at the same
    /// points in the same order (the shares run the same objective on the same shapes).
    fn gather(&self, values: Vec<f64>) -> Vec<f64>;
    /// This share's fraction of the batch's snippets (weight of its plain means).
    fn fraction(&self) -> f64;
}

/// A batch that is not split: its own statistics.
pub struct WholeBatch;

impl BatchShare for WholeBatch {
    fn gather(&self, values: Vec<f64>) -> Vec<f64> {
        values
    }
    fn fraction(&self) -> f64 {
        1.0
    }
}

/// The objective's term values (after clipping and averaging), each summed over the scales
/// with the scale weights `1 / 2^(s−1)` (unweighted by α, β).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossBreakdown {
    /// Σ_s ρ(L_re^f) / 2^(s−1).
    pub photometric_forward: f64,
    /// Σ_s ρ(L_re^b) / 2^(s−1) (0 when `backward_sequence` is off).
    pub photometric_backward: f64,
    /// Σ_s ρ(L_dc^f) / 2^(s−1) (0 when `depth_consistency` is off).
    pub depth_consistency_forward: f64,
    /// Σ_s ρ(L_dc^b) / 2^(s−1).
    pub depth_consistency_backward: f64,
    /// Σ_s L_ds / 2^(s−1).
    pub smoothness: f64,
    /// The disparity scale limit's term (0 without `extensions.scale_limit`).
    #[serde(default)]
    pub scale_limit: f64,
    /// The objective's value (`loss` in the run log).
    #[serde(rename = "loss")]
    pub total: f64,
}

/// Term by term: the breakdown of a sum of objectives (the shares of a batch, or snippets
/// scored one batch at a time).
impl std::ops::AddAssign<&LossBreakdown> for LossBreakdown {
    fn add_assign(&mut self, other: &LossBreakdown) {
        self.photometric_forward += other.photometric_forward;
        self.photometric_backward += other.photometric_backward;
        self.depth_consistency_forward += other.depth_consistency_forward;
        self.depth_consistency_backward += other.depth_consistency_backward;
        self.smoothness += other.smoothness;
        self.scale_limit += other.scale_limit;
        self.total += other.total;
    }
}

/// Runs the full forward of a snippet batch and returns the objective and its breakdown.
///
/// The depth network sees every frame (batched as `[B·N,3,H,W]`), the pose network every
/// consecutive pair `(i, i+1)`, giving `T(i+1 ← i)`.
pub fn objective(
    model: &MonobaModel,
    batch: &Batch,
    config: &ObjectiveConfig,
) -> (Tensor<1>, LossBreakdown) {
    objective_of_share(model, batch, config, &WholeBatch)
}

/// [`objective`] of one share of a batch (see [`BatchShare`]).
pub fn objective_of_share(
    model: &MonobaModel,
    batch: &Batch,
    config: &ObjectiveConfig,
    share: &dyn BatchShare,
) -> (Tensor<1>, LossBreakdown) {
    let (disparities, next_from_current) = network_outputs(model, batch);
    scales::objective_of_outputs(&disparities, &next_from_current, batch, config, share)
}

/// The networks' outputs on a snippet batch: the depth network's 4 disparity scales of every
/// frame (finest first, each `[N·B,1,h,w]`, frame-major: frame `i` is rows `[i·B, (i+1)·B)`)
/// and `T(i+1 ← i)` `[B,4,4]` of every consecutive pair from the pose network.
pub fn network_outputs(model: &MonobaModel, batch: &Batch) -> (Vec<Tensor<4>>, Vec<Tensor<3>>) {
    let [b, n, c, h, w] = batch.frames.dims();
    assert_eq!(
        c,
        3,
        "objective: frames must be [B,N,3,H,W], got {:?}",
        batch.frames.dims()
    );
    assert!(n >= 2, "objective: a snippet needs at least 2 frames");
    let frames = batch.frames.clone();
    let images = frames.clone().swap_dims(0, 1).reshape([n * b, 3, h, w]);
    let out = model.depth.forward(images);
    let pairs = |first: usize| {
        frames
            .clone()
            .narrow(1, first, n - 1)
            .swap_dims(0, 1)
            .reshape([(n - 1) * b, 3, h, w])
    };
    let pose = pose_vector_to_transform(model.pose.forward(pairs(0), pairs(1))); // [(N-1)B,4,4]
    let next_from_current = (0..n - 1)
        .map(|i| pose.clone().narrow(0, i * b, b))
        .collect();
    (out.disparities, next_from_current)
}

/// The objective of given network outputs: `disparities`, the 4 scales (finest first, each
/// `[N·B,1,h,w]`, frame-major as `DispNet::forward` gives them for the snippet's frames) and
/// `next_from_current[i]`, `T(i+1 ← i)` `[B,4,4]` for each consecutive pair.
///
/// [`objective`] is this on [`network_outputs`]; it also scores given depth and poses (the
/// ground truth of the synthetic world, in the lab's `objective_at_truth`).
pub fn objective_of_outputs(
    disparities: &[Tensor<4>],
    next_from_current: &[Tensor<3>],
    batch: &Batch,
    config: &ObjectiveConfig,
) -> (Tensor<1>, LossBreakdown) {
    scales::objective_of_outputs(disparities, next_from_current, batch, config, &WholeBatch)
}
