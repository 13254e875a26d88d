//! Bilinear sampling of images and depth maps at a grid: burn's `grid_sample_2d` as the
//! reference, and on host-memory backends one pass of [`host_kernel`] with analytic
//! derivatives.
//!
//! Convention: grids from [`super::pixels_to_grid`] (`align_corners = false`), zeros padding.

mod host_kernel;

use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};
use burn::tensor::{DType, Device, Tensor, TensorData};

use host_kernel::{bilinear_kernel, BilinearShape};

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
/// ([`sample_bilinear_reference`], pinned by the tests). How: burn 0.22.1's autodiff has no
/// grid-sample backward of its own and runs a decomposition of a dozen tracked ops. Here, on
/// the Flex backend (and LibTorch on the CPU), one pass over the host data gives the value
/// and its analytic derivatives `∂out/∂u`, `∂out/∂v`; the gradient reaches the grid through
/// `value + ∂out/∂x · (x − x₀) + ∂out/∂y · (y − y₀)` (zero in value, exact first-order term
/// in gradient), and the image, when tracked, through a `select` of its four neighbours with
/// constant bilinear weights. On other backends burn's own op runs.
pub fn sample_bilinear(image: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    let device = image.device();
    if !host_memory(&device) || (!image.is_autodiff() && !grid.is_autodiff()) {
        return sample_bilinear_reference(image, grid);
    }
    let [b, c, h, w] = image.dims();
    let [gb, ho, wo, two] = grid.dims();
    assert!(
        gb == b && two == 2,
        "sample_bilinear: grid {:?} for image {:?}",
        grid.dims(),
        image.dims()
    );
    let dtype = image.dtype();
    let grid_tracked = grid.is_tracked();
    let image_tracked = image.is_tracked();
    let plain = device.clone().without_autodiff();
    let img = image.clone().without_autodiff();
    let g = grid.clone().without_autodiff();
    let shape = BilinearShape {
        b,
        c,
        h,
        w,
        n: ho * wo,
    };
    // f64 tensors (the gradient tests) in f64, anything else in f32.
    let (value, d_dx, d_dy, taps) = if dtype == DType::F64 {
        let (img, g) = (host_vec::<f64>(img), host_vec::<f64>(g));
        bilinear_kernel(&img, &g, shape, grid_tracked, image_tracked)
    } else {
        let (img, g) = (host_vec::<f32>(img), host_vec::<f32>(g));
        bilinear_kernel(&img, &g, shape, grid_tracked, image_tracked)
    };
    let make = |data: TensorData, shape: [usize; 4]| -> Tensor<4> {
        Tensor::<1>::from_data(data, (&plain, dtype))
            .reshape(shape)
            .autodiff()
    };
    let mut out = match taps {
        Some((index, weight)) => {
            // One `select` on the flattened image (its backward a 1-D scatter-add): cheaper
            // on Flex than `gather` along the last axis.
            let n = shape.n;
            let idx = Tensor::<1, burn::tensor::Int>::from_data(index, &plain).autodiff();
            let wt = make(weight, [b, 1, 4, n]);
            let values = image
                .reshape([b * c * h * w])
                .select(0, idx)
                .reshape([b, c, 4, n]);
            (values * wt).sum_dim(2).reshape([b, c, ho, wo])
        }
        None => make(value, [b, c, ho, wo]),
    };
    if grid_tracked {
        let delta = grid.clone() - grid.detach();
        let dx = delta.clone().narrow(3, 0, 1).reshape([b, 1, ho, wo]);
        let dy = delta.narrow(3, 1, 1).reshape([b, 1, ho, wo]);
        out = out + make(d_dx, [b, c, ho, wo]) * dx + make(d_dy, [b, c, ho, wo]) * dy;
    }
    out
}

/// Whether `device` keeps its tensors in host memory, where [`sample_bilinear`]'s one-pass
/// host kernel beats burn's decomposed grid-sample backward: Flex, and LibTorch on the CPU
/// (there the decomposition is a dozen LibTorch ops with their own backward).
fn host_memory(device: &Device) -> bool {
    let plain = device.clone().without_autodiff();
    #[cfg(feature = "tch")]
    #[allow(deprecated)]
    if plain == Device::libtorch() {
        return true;
    }
    plain == Device::flex()
}

/// A tensor's values on the host in its own element type.
fn host_vec<T: burn::tensor::Element>(t: Tensor<4>) -> Vec<T> {
    t.into_data()
        .convert::<T>()
        .try_into_vec::<T>()
        .expect("host readback of a float tensor")
}

/// burn's own `grid_sample_2d` with [`grid_sample_options`] (zeros padding): what
/// [`sample_bilinear`] equals in value and gradient. Under autodiff, burn 0.22.1 runs its
/// reference decomposition for it (floor, gather, multiply-add on tracked tensors).
pub fn sample_bilinear_reference(image: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    image.grid_sample_2d(grid, grid_sample_options(GridSamplePaddingMode::Zeros))
}
