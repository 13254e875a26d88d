//! Camera geometry: back-projection, rigid transforms, projection, resampling.
//!
//! Every function is a small pure function over batched tensors; any batch size works and a
//! batch of 1 broadcasts where stated. No state is fixed at construction: the pixel grid is an
//! optional, cacheable argument ([`pixel_grid`]).
//!
//! Convention (shared by every pixel-coordinate function of this module):
//! - Pixel `(u, v)` is column `u`, row `v`; **integer coordinates are pixel centres**, so the
//!   top-left pixel's centre is `(0, 0)` and the image covers `[-0.5, W - 0.5] x [-0.5, H - 0.5]`.
//! - Camera frame: x right, y down, z forward (OpenCV / KITTI); depth is the z coordinate.
//! - Intrinsics `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` in that pixel-centre convention.
//! - Transforms are named by their frames: `target_from_source` maps points expressed in the
//!   source camera frame to the target camera frame: `p_target = target_from_source * p_source`.
//! - The sampling grid of [`pixels_to_grid`] is for `grid_sample` with
//!   **`align_corners = false`**: `x_norm = (2u + 1) / W - 1`, so `-1` and `1` are the outer
//!   edges of the border pixels and pixel centre `u` maps back exactly to `u`. The options are
//!   always built by hand ([`grid_sample_options`]); burn 0.22.1 defaults `grid_sample` to
//!   `align_corners = false` but `interpolate` to `align_corners = true`.

//!
//! Modules: [`camera`] (pixel grid, back-projection, projection, validity, intrinsics),
//! [`rigid`] (axis-angle, rigid transforms, chaining), [`sampling`] (bilinear sampling) and
//! [`warp`] (the inverse warp every loss uses); on Flex the last two run `crate::kernels`.

use burn::tensor::{DType, Device, Tensor, TensorData};

pub mod camera;
pub mod rigid;
pub mod sampling;
pub mod warp;

pub use camera::{
    backproject, invert_intrinsics, pixel_grid, pixels_to_grid, project, scale_intrinsics,
    valid_mask,
};
pub use rigid::{
    axis_angle_to_rotation, chain_transforms, compose, invert_rigid, pose_vector_to_transform,
    rigid_transform, transform_points,
};
pub use sampling::{grid_sample_options, sample_bilinear, sample_bilinear_reference};
pub use warp::{
    inverse_warp, source_coordinates, source_coordinates_reference, SourceCoordinates, Warp,
};

/// Smallest depth treated as "in front of the camera" when projecting (same units as depth).
/// Points with `z <= MIN_PROJECTION_DEPTH` are invalid and their division is clamped.
pub const MIN_PROJECTION_DEPTH: f64 = 1e-3;

/// Squared-angle floor in the Rodrigues formula: `theta = sqrt(|r|^2 + ROTATION_EPS)` keeps the
/// gradient finite at the zero rotation (error on R below 1e-12 relative).
pub const ROTATION_EPS: f64 = 1e-12;

/// Creates a tensor of the given dtype from `f64` host values.
pub(crate) fn tensor_from_f64<const D: usize>(
    values: Vec<f64>,
    shape: [usize; D],
    device: &Device,
    dtype: DType,
) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), (device, dtype))
}

/// Reads a tensor back to the host as `f64`s.
pub fn to_f64_vec<const D: usize>(tensor: Tensor<D>) -> Vec<f64> {
    tensor
        .try_into_vec_as::<f64>()
        .expect("tensor readback to f64")
}
