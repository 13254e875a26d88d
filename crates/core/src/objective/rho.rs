//! ρ of the paper over one cost set of the whole batch: the clip loss, then the masked mean,
//! with the pixel count and the clip percentile of every share of the batch (see
//! [`BatchShare`]).

use burn::tensor::Tensor;

use super::BatchShare;
use crate::geometry::to_f64_vec;
use crate::losses::{clip_above, masked_sum, percentile, valid_values};

/// ρ over the union of `costs` (`(cost, valid)` pairs, each `[B,1,h,w]`): clipped at the
/// `clip` percentile of the batch's valid costs if given, summed over the valid pixels and
/// divided by the batch's count of them. A share's results over the shares sum to the whole
/// batch's.
pub(super) fn rho(
    costs: Vec<(Tensor<4>, Tensor<4>)>,
    clip: Option<f64>,
    share: &dyn BatchShare,
) -> Tensor<1> {
    let (c, m): (Vec<_>, Vec<_>) = costs.into_iter().unzip();
    let cost = Tensor::cat(c, 0);
    let valid = Tensor::cat(m, 0).detach();
    let count: f64 = share
        .gather(vec![to_f64_vec(valid.clone().sum())[0]])
        .into_iter()
        .fold(0.0, |acc, c| acc + c);
    let cost = match clip {
        // `count` is the whole batch's, so every share takes this branch or none does.
        Some(q) if count > 0.0 => {
            let mut kept = share.gather(valid_values(cost.clone(), valid.clone()));
            clip_above(cost, percentile(&mut kept, q))
        }
        _ => cost,
    };
    // `mul_scalar` by the reciprocal, not `div_scalar`: burn-autodiff 0.22.1 computes the
    // `div_scalar` backward as `1.0 / rhs.elem::<f32>()`, losing f64 precision.
    masked_sum(cost, valid).mul_scalar(1.0 / count.max(1.0))
}
