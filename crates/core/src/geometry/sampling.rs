//! Bilinear sampling of images and depth maps at a grid: burn's `grid_sample_2d` as the
//! reference, and on Flex monoba's kernel with its analytic gradients.
//!
//! Convention: grids from [`super::pixels_to_grid`] (`align_corners = false`), zeros padding.

use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};
use burn::tensor::Tensor;

/// The `grid_sample` options every sampler of monoba uses: bilinear, `align_corners = false`
/// (matching [`pixels_to_grid`]) and the given padding.
pub fn grid_sample_options(padding: GridSamplePaddingMode) -> GridSampleOptions {
    GridSampleOptions::new(InterpolateMode::Bilinear)
        .with_padding_mode(padding)
        .with_align_corners(false)
}

/// Bilinearly samples `image [B,C,H,W]` at `grid [B,H_out,W_out,2]` → `[B,C,H_out,W_out]`.
///
/// Convention: the grid comes from [`pixels_to_grid`] (`align_corners = false`). Padding is
/// [`GridSamplePaddingMode::Zeros`]: a neighbour outside the image contributes 0, so near the
/// border the value is blended with zeros; [`valid_mask`] excludes every such pixel. Used for
/// both images and depth maps (a depth map is a 1-channel image).
///
/// Value and gradients equal burn's `grid_sample_2d` with these options
/// ([`sample_bilinear_reference`], pinned by the tests). On Flex it is one autodiff node with
/// its own gradients (`kernels::bilinear`): burn 0.22.1's autodiff has no grid-sample
/// backward and runs a decomposition of a dozen tracked ops. On other backends burn's op runs.
pub fn sample_bilinear(image: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    crate::kernels::loss_ops::sample_bilinear(image, grid, sample_bilinear_reference)
}

/// burn's own `grid_sample_2d` with [`grid_sample_options`] (zeros padding): what
/// [`sample_bilinear`] equals in value and gradient. Under autodiff, burn 0.22.1 runs its
/// reference decomposition for it (floor, gather, multiply-add on tracked tensors).
pub fn sample_bilinear_reference(image: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    image.grid_sample_2d(grid, grid_sample_options(GridSamplePaddingMode::Zeros))
}
