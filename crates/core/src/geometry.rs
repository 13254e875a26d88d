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

use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};
use burn::tensor::{DType, Device, Tensor, TensorData};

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

/// Skew-symmetric matrices `[r]ₓ` `[B,3,3]` of vectors `r [B,3]`.
fn skew(r: Tensor<2>) -> Tensor<3> {
    let b = r.dims()[0];
    let x = r.clone().narrow(1, 0, 1);
    let y = r.clone().narrow(1, 1, 1);
    let z = r.narrow(1, 2, 1);
    let zero = x.zeros_like();
    Tensor::cat(
        vec![
            zero.clone(),
            z.clone().neg(),
            y.clone(),
            z,
            zero.clone(),
            x.clone().neg(),
            y.neg(),
            x,
            zero,
        ],
        1,
    )
    .reshape([b, 3, 3])
}

/// Rotation matrices `[B,3,3]` from axis-angle vectors `[B,3]` (direction = axis, norm = angle
/// in radians, right-handed).
///
/// Rodrigues' formula: `R = I + (sin θ / θ) [r]ₓ + ((1 − cos θ) / θ²) [r]ₓ²` with
/// `θ = sqrt(|r|² + ROTATION_EPS)`; the second coefficient is computed as
/// `½ (sin(θ/2) / (θ/2))²`, which has no cancellation for small angles.
pub fn axis_angle_to_rotation(axis_angle: Tensor<2>) -> Tensor<3> {
    let [b, three] = axis_angle.dims();
    assert_eq!(
        three,
        3,
        "axis_angle must be [B,3], got {:?}",
        axis_angle.dims()
    );
    let theta = axis_angle
        .clone()
        .square()
        .sum_dim(1)
        .add_scalar(ROTATION_EPS)
        .sqrt(); // [B,1]
    let a = theta.clone().sin() / theta.clone();
    let half = theta.mul_scalar(0.5);
    let c = (half.clone().sin() / half).square().mul_scalar(0.5);
    let k = skew(axis_angle);
    let k2 = k.clone().matmul(k.clone());
    let eye = identity3(b, &k.device(), k.dtype());
    eye + k * a.reshape([b, 1, 1]) + k2 * c.reshape([b, 1, 1])
}

fn identity3(batch: usize, device: &Device, dtype: DType) -> Tensor<3> {
    let mut v = Vec::with_capacity(batch * 9);
    for _ in 0..batch {
        v.extend_from_slice(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    }
    tensor_from_f64(v, [batch, 3, 3], device, dtype)
}

/// Rigid transforms `[B,4,4]` from rotations `[B,3,3]` and translations `[B,3]`.
pub fn rigid_transform(rotation: Tensor<3>, translation: Tensor<2>) -> Tensor<3> {
    let b = rotation.dims()[0];
    let top = Tensor::cat(vec![rotation, translation.reshape([b, 3, 1])], 2); // [B,3,4]
    let mut last = Vec::with_capacity(b * 4);
    for _ in 0..b {
        last.extend_from_slice(&[0.0, 0.0, 0.0, 1.0]);
    }
    let bottom = tensor_from_f64(last, [b, 1, 4], &top.device(), top.dtype());
    Tensor::cat(vec![top, bottom], 1)
}

/// 4x4 transforms `[B,4,4]` from 6-vectors `[B,6]`.
///
/// Layout (SfMLearner's order): `(tx, ty, tz, rx, ry, rz)`: translation first, then the
/// axis-angle rotation (SfMLearner uses Euler angles in that slot; monoba uses axis-angle, see
/// [`axis_angle_to_rotation`]). The result is `[R t; 0 1]`: it rotates, then translates. The
/// frames are the caller's: the pose CNN's output for `(frame_a, frame_b)` is read as
/// `b_from_a` (see `nets::PoseNet`).
pub fn pose_vector_to_transform(pose: Tensor<2>) -> Tensor<3> {
    let [_, six] = pose.dims();
    assert_eq!(six, 6, "pose must be [B,6], got {:?}", pose.dims());
    let translation = pose.clone().narrow(1, 0, 3);
    let rotation = axis_angle_to_rotation(pose.narrow(1, 3, 3));
    rigid_transform(rotation, translation)
}

/// Inverts rigid transforms: `a_from_b [B,4,4]` → `b_from_a [B,4,4]` = `[Rᵀ, −Rᵀ t; 0 1]`
/// (exact for rotations, differentiable).
pub fn invert_rigid(a_from_b: Tensor<3>) -> Tensor<3> {
    let b = a_from_b.dims()[0];
    let r = a_from_b.clone().narrow(1, 0, 3).narrow(2, 0, 3);
    let t = a_from_b.narrow(1, 0, 3).narrow(2, 3, 1); // [B,3,1]
    let rt = r.swap_dims(1, 2);
    let t_inv = rt.clone().matmul(t).neg().reshape([b, 3]);
    rigid_transform(rt, t_inv)
}

/// Composes transforms: `c_from_b [B,4,4]` after `b_from_a [B,4,4]` → `c_from_a`.
pub fn compose(c_from_b: Tensor<3>, b_from_a: Tensor<3>) -> Tensor<3> {
    c_from_b.matmul(b_from_a)
}

/// Chains consecutive poses along a snippet.
///
/// `next_from_current[i]` is `T(i+1 ← i)` `[B,4,4]` (frame `i` to frame `i+1`). Returns
/// `T(j ← i)` = `T(j ← j−1) ··· T(i+1 ← i)` for `i < j`, the identity for `i == j`, and the
/// inverse chain [`invert_rigid`]`(T(i ← j))` for `i > j` (backward sequence).
pub fn chain_transforms(next_from_current: &[Tensor<3>], i: usize, j: usize) -> Tensor<3> {
    assert!(
        i <= next_from_current.len() && j <= next_from_current.len(),
        "chain_transforms: frames {i}, {j} outside a snippet of {} frames",
        next_from_current.len() + 1
    );
    if i > j {
        return invert_rigid(chain_transforms(next_from_current, j, i));
    }
    let first = &next_from_current[0];
    let b = first.dims()[0];
    let mut acc = rigid_transform(
        identity3(b, &first.device(), first.dtype()),
        Tensor::zeros([b, 3], (&first.device(), first.dtype())),
    );
    for pose in &next_from_current[i..j] {
        acc = compose(pose.clone(), acc);
    }
    acc
}

/// Applies `target_from_source [B,4,4]` to `points_source [B,3,N]` → `points_target [B,3,N]`.
pub fn transform_points(target_from_source: Tensor<3>, points_source: Tensor<3>) -> Tensor<3> {
    let r = target_from_source.clone().narrow(1, 0, 3).narrow(2, 0, 3);
    let t = target_from_source.narrow(1, 0, 3).narrow(2, 3, 1);
    r.matmul(points_source) + t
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

#[derive(Clone, Copy)]
struct BilinearShape {
    b: usize,
    c: usize,
    h: usize,
    w: usize,
    /// Sample positions per item.
    n: usize,
}

/// One pass of bilinear sampling (zeros padding, `align_corners = false`) over host data:
/// `img [B,C,H,W]`, `grid [B,N,2]` in `[-1, 1]` → values `[B,C,N]` (empty if `taps`: the
/// selection with the taps gives them, tracked); if `derivatives`, also
/// `∂value/∂x` and `∂value/∂y` with respect to the grid's coordinates (the floor held:
/// one-sided at integer positions, as burn's decomposition); if `taps`, the neighbours'
/// indices into the flattened image `[B,C,4,N]` and their weights `[B,1,4,N]` (order (u0,v0),
/// (u0+1,v0), (u0,v0+1), (u0+1,v0+1); weight 0 outside the image) for a selection with
/// constant weights.
#[allow(clippy::type_complexity)]
fn bilinear_kernel<T>(
    img: &[T],
    grid: &[T],
    shape: BilinearShape,
    derivatives: bool,
    taps: bool,
) -> (
    TensorData,
    TensorData,
    TensorData,
    Option<(TensorData, TensorData)>,
)
where
    T: burn::tensor::Element + num_traits::Float,
{
    let BilinearShape { b, c, h, w, n } = shape;
    let plane = h * w;
    let zero = T::zero();
    let one = T::one();
    let half = T::from(0.5).expect("0.5");
    let (wf, hf) = (T::from(w).expect("width"), T::from(h).expect("height"));
    let (wmax, hmax) = (wf - one, hf - one);
    // ∂u/∂x = W / 2, ∂v/∂y = H / 2.
    let (du_dx, dv_dy) = (wf * half, hf * half);
    let mut value = if taps { vec![] } else { vec![zero; b * c * n] };
    let (mut d_dx, mut d_dy) = if derivatives {
        (vec![zero; b * c * n], vec![zero; b * c * n])
    } else {
        (vec![], vec![])
    };
    let (mut index, mut weight) = if taps {
        (vec![0i64; b * c * 4 * n], vec![zero; b * 4 * n])
    } else {
        (vec![], vec![])
    };
    for bi in 0..b {
        for p in 0..n {
            let gi = (bi * n + p) * 2;
            // Pixel coordinates (inverse of `pixels_to_grid`): u = ((x + 1) W − 1) / 2.
            let u = ((grid[gi] + one) * wf - one) * half;
            let v = ((grid[gi + 1] + one) * hf - one) * half;
            let (u0, v0) = (u.floor(), v.floor());
            let (fu, fv) = (u - u0, v - v0);
            let in_u = [
                u0 >= zero && u0 <= wmax,
                u0 + one >= zero && u0 + one <= wmax,
            ];
            let in_v = [
                v0 >= zero && v0 <= hmax,
                v0 + one >= zero && v0 + one <= hmax,
            ];
            let col = |du: T| {
                num_traits::ToPrimitive::to_usize(&(u0 + du).max(zero).min(wmax)).unwrap_or(0)
            };
            let row = |dv: T| {
                num_traits::ToPrimitive::to_usize(&(v0 + dv).max(zero).min(hmax)).unwrap_or(0)
            };
            let (c0, c1, r0, r1) = (col(zero), col(one), row(zero), row(one));
            let idx = [r0 * w + c0, r0 * w + c1, r1 * w + c0, r1 * w + c1];
            let inside = [
                in_u[0] && in_v[0],
                in_u[1] && in_v[0],
                in_u[0] && in_v[1],
                in_u[1] && in_v[1],
            ];
            let wt = [
                (one - fu) * (one - fv),
                fu * (one - fv),
                (one - fu) * fv,
                fu * fv,
            ];
            let mask = |k: usize| if inside[k] { one } else { zero };
            let (m0, m1, m2, m3) = (mask(0), mask(1), mask(2), mask(3));
            if taps {
                let base = bi * 4 * n + p;
                for k in 0..4 {
                    weight[base + k * n] = wt[k] * mask(k);
                    for ch in 0..c {
                        index[((bi * c + ch) * 4 + k) * n + p] =
                            ((bi * c + ch) * plane + idx[k]) as i64;
                    }
                }
            }
            for ch in 0..c {
                let src = &img[(bi * c + ch) * plane..(bi * c + ch + 1) * plane];
                // Outside neighbours read a clamped pixel and are zeroed by their mask.
                let q0 = src[idx[0]] * m0;
                let q1 = src[idx[1]] * m1;
                let q2 = src[idx[2]] * m2;
                let q3 = src[idx[3]] * m3;
                let o = (bi * c + ch) * n + p;
                if !taps {
                    value[o] = wt[0] * q0 + wt[1] * q1 + wt[2] * q2 + wt[3] * q3;
                }
                if derivatives {
                    d_dx[o] = ((one - fv) * (q1 - q0) + fv * (q3 - q2)) * du_dx;
                    d_dy[o] = ((one - fu) * (q2 - q0) + fu * (q3 - q1)) * dv_dy;
                }
            }
        }
    }
    let data = |v: Vec<T>| {
        let len = v.len();
        TensorData::new(v, [len])
    };
    let taps = taps.then(|| (TensorData::new(index, [b * c * 4 * n]), data(weight)));
    (data(value), data(d_dx), data(d_dy), taps)
}

/// burn's own `grid_sample_2d` with [`grid_sample_options`] (zeros padding): what
/// [`sample_bilinear`] equals in value and gradient. Under autodiff, burn 0.22.1 runs its
/// reference decomposition for it (floor, gather, multiply-add on tracked tensors).
pub fn sample_bilinear_reference(image: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    image.grid_sample_2d(grid, grid_sample_options(GridSamplePaddingMode::Zeros))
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

/// Result of [`inverse_warp`]: all at the target's resolution.
#[derive(Debug, Clone)]
pub struct Warp {
    /// The source image resampled into the target view `[B,C,H,W]`.
    pub warped: Tensor<4>,
    /// [`valid_mask`] `[B,1,H,W]`.
    pub valid: Tensor<4>,
    /// Target pixels projected into the source image `[B,2,H*W]`.
    pub source_pixels: Tensor<3>,
    /// The target points' depth in the source camera frame `[B,1,H*W]`.
    pub source_z: Tensor<3>,
    /// The sampling grid `[B,H,W,2]`.
    pub grid: Tensor<4>,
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
    let [_, _, h, w] = target_depth.dims();
    let [_, _, hs, ws] = source_image.dims();
    let points = backproject(target_depth, target_inv_intrinsics, grid);
    let points_source = transform_points(source_from_target, points);
    let (source_pixels, source_z) = project(points_source, source_intrinsics);
    let grid = pixels_to_grid(source_pixels.clone(), hs, ws, h, w);
    let warped = sample_bilinear(source_image, grid.clone());
    let valid = valid_mask(source_pixels.clone(), source_z.clone(), hs, ws, h, w);
    Warp {
        warped,
        valid,
        source_pixels,
        source_z,
        grid,
    }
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
