//! The pinhole camera: the pixel grid, back-projection, projection, the validity of a
//! projected pixel, and intrinsics scaled or inverted for a resized image.
//!
//! Convention: the module docs of [`crate::geometry`] (pixel centres at integers,
//! `align_corners = false` grids, `target_from_source` names).

use burn::tensor::{DType, Device, Tensor};

use super::{tensor_from_f64, to_f64_vec, MIN_PROJECTION_DEPTH};

/// Homogeneous pixel grid `[1, 3, H*W]`: rows `(u, v, 1)`, row-major over `(v, u)`, so index
/// `v * W + u` is pixel `(u, v)`.
///
/// Convention: pixel centres at integer coordinates (module docs). Cache it per `(H, W)` and
/// pass it to [`backproject`]; it broadcasts over any batch size.
pub fn pixel_grid(height: usize, width: usize, device: &Device, dtype: DType) -> Tensor<3> {
    let n = height * width;
    let mut values = vec![0.0f64; 3 * n];
    for v in 0..height {
        for u in 0..width {
            let i = v * width + u;
            values[i] = u as f64;
            values[n + i] = v as f64;
            values[2 * n + i] = 1.0;
        }
    }
    tensor_from_f64(values, [1, 3, n], device, dtype)
}

/// Back-projects a depth map to camera-frame points.
///
/// `depth [B,1,H,W]`, `inv_intrinsics [B,3,3]` (or `[1,3,3]`, broadcast) → `points [B,3,H*W]`,
/// `p = depth(u, v) * K⁻¹ (u, v, 1)ᵀ`.
///
/// Convention: pixel centres at integer coordinates (module docs); `grid` is
/// [`pixel_grid`]`(H, W)` if given, otherwise it is built here.
pub fn backproject(
    depth: Tensor<4>,
    inv_intrinsics: Tensor<3>,
    grid: Option<Tensor<3>>,
) -> Tensor<3> {
    let [b, c, h, w] = depth.dims();
    assert_eq!(
        c,
        1,
        "backproject: depth must be [B,1,H,W], got {:?}",
        depth.dims()
    );
    let grid = grid.unwrap_or_else(|| pixel_grid(h, w, &depth.device(), depth.dtype()));
    assert_eq!(
        grid.dims(),
        [1, 3, h * w],
        "backproject: grid must be [1,3,H*W] for depth {:?}",
        depth.dims()
    );
    let kb = inv_intrinsics.dims()[0];
    assert!(
        inv_intrinsics.dims()[1..] == [3, 3] && (kb == b || kb == 1),
        "backproject: inv_intrinsics must be [B,3,3] or [1,3,3], got {:?} for B = {b}",
        inv_intrinsics.dims()
    );
    let rays = inv_intrinsics.matmul(grid); // [B or 1, 3, HW]
    let depth = depth.reshape([b, 1, h * w]);
    rays * depth
}

/// Projects camera-frame points `[B,3,N]` with intrinsics `[B,3,3]` (or `[1,3,3]`).
///
/// Returns `(pixels [B,2,N], z [B,1,N])`, `pixels = (K p)_{xy} / max(z, MIN_PROJECTION_DEPTH)`.
///
/// Convention: pixel centres at integer coordinates (module docs).
pub fn project(points: Tensor<3>, intrinsics: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
    let uvw = intrinsics.matmul(points.clone());
    let z = points.narrow(1, 2, 1);
    let denom = uvw.clone().narrow(1, 2, 1).clamp_min(MIN_PROJECTION_DEPTH);
    let pixels = uvw.narrow(1, 0, 2) / denom;
    (pixels, z)
}

/// Maps pixel coordinates `[B,2,H_out*W_out]` of an image of `height x width` to a
/// `grid_sample` grid `[B,H_out,W_out,2]` in `[-1, 1]`.
///
/// Convention: `align_corners = false`, pixel centres at integer coordinates:
/// `x = (2u + 1) / width − 1`, `y = (2v + 1) / height − 1`. Use [`grid_sample_options`].
pub fn pixels_to_grid(
    pixels: Tensor<3>,
    height: usize,
    width: usize,
    out_height: usize,
    out_width: usize,
) -> Tensor<4> {
    let b = pixels.dims()[0];
    let u = pixels
        .clone()
        .narrow(1, 0, 1)
        .mul_scalar(2.0 / width as f64)
        .add_scalar(1.0 / width as f64 - 1.0);
    let v = pixels
        .narrow(1, 1, 1)
        .mul_scalar(2.0 / height as f64)
        .add_scalar(1.0 / height as f64 - 1.0);
    Tensor::cat(vec![u, v], 1)
        .swap_dims(1, 2)
        .reshape([b, out_height, out_width, 2])
}

/// Validity mask `[B,1,H_out,W_out]` (1.0 or 0.0, no gradient) of projected pixels
/// `[B,2,H_out*W_out]` with depths `z [B,1,H_out*W_out]` into a `height x width` image.
///
/// Convention: valid iff `z > MIN_PROJECTION_DEPTH` (in front of the camera) and
/// `0 ≤ u ≤ width − 1`, `0 ≤ v ≤ height − 1` (pixel centres at integers): exactly the
/// positions whose four bilinear neighbours are all real pixels, so a valid sample is never
/// blended with [`sample_bilinear`]'s zero padding.
pub fn valid_mask(
    pixels: Tensor<3>,
    z: Tensor<3>,
    height: usize,
    width: usize,
    out_height: usize,
    out_width: usize,
) -> Tensor<4> {
    let b = pixels.dims()[0];
    let dtype = pixels.dtype();
    let pixels = pixels.detach();
    let u = pixels.clone().narrow(1, 0, 1);
    let v = pixels.narrow(1, 1, 1);
    let ok = z
        .detach()
        .greater_elem(MIN_PROJECTION_DEPTH)
        .bool_and(u.clone().greater_equal_elem(0.0))
        .bool_and(u.lower_equal_elem((width - 1) as f64))
        .bool_and(v.clone().greater_equal_elem(0.0))
        .bool_and(v.lower_equal_elem((height - 1) as f64));
    ok.float()
        .cast(dtype)
        .reshape([b, 1, out_height, out_width])
        .detach()
}

/// Host-side 3x3 intrinsics of a batch `[B,3,3]` (no gradient flows through intrinsics).
fn intrinsics_to_host(intrinsics: Tensor<3>) -> Vec<[f64; 9]> {
    let v = to_f64_vec(intrinsics);
    v.chunks(9)
        .map(|c| {
            let mut m = [0.0; 9];
            m.copy_from_slice(c);
            m
        })
        .collect()
}

/// Scales intrinsics `[B,3,3]` for an image resized by `(scale_x, scale_y)`.
///
/// Convention: pixel centres at integer coordinates, and the resize keeps the image's outer
/// edges (as `align_corners = false` resampling does): `u' + ½ = s (u + ½)`, so
/// `fx' = s fx`, `cx' = s (cx + ½) − ½` (same for y). (SfMLearner multiplies `cx` by `s`, a
/// half-pixel approximation of this.)
pub fn scale_intrinsics(intrinsics: Tensor<3>, scale_x: f64, scale_y: f64) -> Tensor<3> {
    let device = intrinsics.device();
    let dtype = intrinsics.dtype();
    let b = intrinsics.dims()[0];
    let mut out = Vec::with_capacity(b * 9);
    for k in intrinsics_to_host(intrinsics) {
        let mut m = k;
        for (row, s) in [(0, scale_x), (1, scale_y)] {
            for col in 0..3 {
                m[row * 3 + col] = s * k[row * 3 + col] + 0.5 * (s - 1.0) * k[6 + col];
            }
        }
        out.extend_from_slice(&m);
    }
    tensor_from_f64(out, [b, 3, 3], &device, dtype)
}

/// Inverts each 3x3 matrix of `[B,3,3]` on the host (intrinsics carry no gradient).
///
/// # Panics
/// If a matrix is singular.
pub fn invert_intrinsics(intrinsics: Tensor<3>) -> Tensor<3> {
    let device = intrinsics.device();
    let dtype = intrinsics.dtype();
    let b = intrinsics.dims()[0];
    let mut out = Vec::with_capacity(b * 9);
    for m in intrinsics_to_host(intrinsics) {
        let [a, bb, c, d, e, f, g, h, i] = m;
        let co = [
            e * i - f * h,
            -(d * i - f * g),
            d * h - e * g,
            -(bb * i - c * h),
            a * i - c * g,
            -(a * h - bb * g),
            bb * f - c * e,
            -(a * f - c * d),
            a * e - bb * d,
        ];
        let det = a * co[0] + bb * co[1] + c * co[2];
        assert!(
            det.abs() > 1e-12,
            "invert_intrinsics: singular matrix {m:?}"
        );
        // inverse = adjugate / det, adjugate = transpose of the cofactor matrix.
        for r in 0..3 {
            for col in 0..3 {
                out.push(co[col * 3 + r] / det);
            }
        }
    }
    tensor_from_f64(out, [b, 3, 3], &device, dtype)
}
