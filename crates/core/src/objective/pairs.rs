//! The costs of one warp of a source frame into a target frame at one scale: photometric
//! (SSIM + L1, optionally auto-masked) and depth consistency, from one projection.

use burn::tensor::Tensor;

use crate::geometry::{sample_bilinear, source_coordinates, SourceCoordinates};
use crate::losses::{depth_consistency_cost, photometric_cost};

/// Per-scale inputs shared by the loss terms.
pub(super) struct ScaleData {
    /// Images `[N]` of `[B,3,h,w]`.
    pub images: Vec<Tensor<4>>,
    /// Depths `[N]` of `[B,1,h,w]`.
    pub depths: Vec<Tensor<4>>,
    /// Disparities (normalised) `[N]` of `[B,1,h,w]`.
    pub disps: Vec<Tensor<4>>,
    pub intrinsics: Tensor<3>,
    pub inv_intrinsics: Tensor<3>,
}

/// How [`pair_costs`] scores the photometric term: its SSIM weight and, when it auto-masks,
/// the unwarped source's cost against the target.
#[derive(Clone)]
pub(super) struct PhotometricOptions {
    pub ssim_weight: f64,
    pub identity: Option<Tensor<4>>,
}

/// Relative depth within which a target point counts as on the source's surface, not behind
/// it: float rounding of the warp's depth, with room to spare.
const SURFACE_MARGIN: f64 = 1e-4;

/// How [`pair_costs`] scores depth consistency.
#[derive(Clone, Copy)]
pub(super) struct ConsistencyOptions {
    /// See `Extensions::occlusion_aware_consistency`.
    pub occlusion_aware: bool,
}

/// Costs of one warp of `source` into `target`, each `(cost [B,1,h,w], valid [B,1,h,w])`.
pub(super) struct PairCosts {
    pub photometric: Option<(Tensor<4>, Tensor<4>)>,
    pub depth_consistency: Option<(Tensor<4>, Tensor<4>)>,
}

/// Warps frame `source` into frame `target` with `D_target` and `source_from_target`, and
/// returns the photometric cost (if `photometric`) and the depth-consistency cost of
/// `D_target` against `D_source` (if `depth_consistency` is given). When both are asked, one
/// back-projection, transform, projection and grid serve both terms.
pub(super) fn pair_costs(
    data: &ScaleData,
    target: usize,
    source: usize,
    source_from_target: Tensor<3>,
    grid: &Tensor<3>,
    photometric: Option<PhotometricOptions>,
    depth_consistency: Option<ConsistencyOptions>,
) -> PairCosts {
    let [b, _, h, w] = data.depths[target].dims();
    let SourceCoordinates {
        z,
        grid: sgrid,
        valid,
        ..
    } = source_coordinates(
        data.depths[target].clone(),
        source_from_target,
        data.intrinsics.clone(),
        data.inv_intrinsics.clone(),
        Some(grid.clone()),
        (h, w),
    );
    // The image and the depth map are sampled separately on the shared grid: the image is a
    // constant, so its sampling needs no scatter in the backward pass (cheaper on Flex than
    // one sampling of the concatenated, tracked channels).
    let photo = photometric.map(
        |PhotometricOptions {
             ssim_weight,
             identity,
         }| {
            let warped = sample_bilinear(data.images[source].clone(), sgrid.clone());
            let cost = photometric_cost(warped, data.images[target].clone(), ssim_weight);
            // Auto-masking, monodepth2's form: the per-pixel minimum with the unwarped source's
            // cost. That cost is a constant, so a pixel where no warp is better gives no
            // gradient, yet still counts in the mean: masking cannot lower the term.
            let cost = match identity {
                Some(identity) => cost.min_pair(identity),
                None => cost,
            };
            (cost, valid.clone())
        },
    );
    let depth = depth_consistency.map(|options| {
        let sampled_depth = sample_bilinear(data.depths[source].clone(), sgrid.clone());
        let z = z.reshape([b, 1, h, w]).clamp_min(1e-3);
        let valid = match options.occlusion_aware {
            // A point behind the source's surface at its projection is hidden in the source:
            // its depths need not agree (Gordon et al. 2019, Sec. 3.3). The margin keeps a
            // point on the source's surface (equal depths up to rounding) in.
            true => {
                let surface = sampled_depth.clone().mul_scalar(1.0 + SURFACE_MARGIN);
                let visible = z.clone().lower_equal(surface).float().detach();
                valid.clone() * visible
            }
            false => valid.clone(),
        };
        (depth_consistency_cost(z, sampled_depth), valid)
    });
    PairCosts {
        photometric: photo,
        depth_consistency: depth,
    }
}
