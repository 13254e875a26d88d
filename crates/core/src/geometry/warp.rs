//! The inverse warp: a target view's depth moved into a source camera, the source pixel
//! coordinates and their validity, and the source image sampled there. Training's pair costs
//! use [`source_coordinates`] and [`sample_bilinear`] exactly as [`inverse_warp`] does.
//!
//! Convention: the module docs of [`crate::geometry`].

use burn::tensor::Tensor;

use super::{backproject, pixels_to_grid, project, sample_bilinear, transform_points, valid_mask};

/// Result of [`inverse_warp`]: all at the target's resolution.
#[derive(Debug, Clone)]
pub struct Warp {
    /// The source image resampled into the target view `[B,C,H,W]`.
    pub warped: Tensor<4>,
    /// [`valid_mask`] `[B,1,H,W]`.
    pub valid: Tensor<4>,
    /// The target points' depth in the source camera frame `[B,1,H*W]`.
    pub source_z: Tensor<3>,
    /// The sampling grid `[B,H,W,2]`.
    pub grid: Tensor<4>,
}

/// Where a target view's pixels land in a source camera, all at the target's resolution.
#[derive(Debug, Clone)]
pub struct SourceCoordinates {
    /// The target points' depth in the source camera frame `[B,1,H*W]`.
    pub z: Tensor<3>,
    /// The sampling grid `[B,H,W,2]` into the source image.
    pub grid: Tensor<4>,
    /// [`valid_mask`] `[B,1,H,W]`.
    pub valid: Tensor<4>,
}

/// Back-projects `target_depth [B,1,H,W]` with `target_inv_intrinsics`, moves the points by
/// `source_from_target [B,4,4]` and projects them with `source_intrinsics` into a source
/// image of `source_height x source_width`: the coordinates, grid and validity that
/// [`inverse_warp`] samples at (and the pair costs sample an image and a depth map at).
///
/// Convention: module docs (pixel centres, `align_corners = false`); `grid` is
/// [`super::pixel_grid`]`(H, W)` if given.
///
/// On Flex this is one pass of monoba's kernel (`kernels::warp`; two autodiff nodes, the grid
/// and `z`, with gradients in the depth and the transform) where the intrinsics and the
/// pixel grid are constants; elsewhere [`source_coordinates_reference`], burn's ops.
pub fn source_coordinates(
    target_depth: Tensor<4>,
    source_from_target: Tensor<3>,
    source_intrinsics: Tensor<3>,
    target_inv_intrinsics: Tensor<3>,
    grid: Option<Tensor<3>>,
    (source_height, source_width): (usize, usize),
) -> SourceCoordinates {
    let [_, c, h, w] = target_depth.dims();
    let [kb, kr, kc] = source_intrinsics.dims();
    let usable = c == 1 && [kr, kc] == [3, 3] && target_inv_intrinsics.dims()[1..] == [3, 3];
    let pixel_grid = grid
        .unwrap_or_else(|| super::pixel_grid(h, w, &target_depth.device(), target_depth.dtype()));
    if usable && pixel_grid.dims() == [1, 3, h * w] && (kb == 1 || kb == target_depth.dims()[0]) {
        if let Some((grid, z, valid)) = crate::kernels::loss_ops::warp_coordinates(
            target_depth.clone(),
            source_from_target.clone(),
            source_intrinsics.clone(),
            target_inv_intrinsics.clone(),
            pixel_grid.clone(),
            [source_height, source_width],
        ) {
            return SourceCoordinates { z, grid, valid };
        }
    }
    source_coordinates_reference(
        target_depth,
        source_from_target,
        source_intrinsics,
        target_inv_intrinsics,
        Some(pixel_grid),
        (source_height, source_width),
    )
}

/// [`source_coordinates`] as burn's ops: [`backproject`], [`transform_points`], [`project`],
/// [`pixels_to_grid`] and [`valid_mask`] composed.
pub fn source_coordinates_reference(
    target_depth: Tensor<4>,
    source_from_target: Tensor<3>,
    source_intrinsics: Tensor<3>,
    target_inv_intrinsics: Tensor<3>,
    grid: Option<Tensor<3>>,
    (source_height, source_width): (usize, usize),
) -> SourceCoordinates {
    let [_, _, h, w] = target_depth.dims();
    let points = backproject(target_depth, target_inv_intrinsics, grid);
    let points_source = transform_points(source_from_target, points);
    let (pixels, z) = project(points_source, source_intrinsics);
    let grid = pixels_to_grid(pixels.clone(), source_height, source_width, h, w);
    let valid = valid_mask(pixels, z.clone(), source_height, source_width, h, w);
    SourceCoordinates { z, grid, valid }
}

/// Warps `source_image [B,C,Hs,Ws]` into the target view: back-projects `target_depth
/// [B,1,H,W]` with `inv_intrinsics` (target camera), moves the points by `source_from_target
/// [B,4,4]`, projects with `source_intrinsics` and samples bilinearly.
///
/// Convention: module docs (pixel centres, `align_corners = false`, zeros padding).
pub fn inverse_warp(
    source_image: Tensor<4>,
    target_depth: Tensor<4>,
    source_from_target: Tensor<3>,
    source_intrinsics: Tensor<3>,
    target_inv_intrinsics: Tensor<3>,
    grid: Option<Tensor<3>>,
) -> Warp {
    let [_, _, hs, ws] = source_image.dims();
    let at = source_coordinates(
        target_depth,
        source_from_target,
        source_intrinsics,
        target_inv_intrinsics,
        grid,
        (hs, ws),
    );
    Warp {
        warped: sample_bilinear(source_image, at.grid.clone()),
        valid: at.valid,
        source_z: at.z,
        grid: at.grid,
    }
}
