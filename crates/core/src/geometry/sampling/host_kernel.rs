//! The host kernel of [`super::sample_bilinear`]: one pass over the image and grid giving the
//! bilinear value, its derivatives in the grid coordinates, and the four taps with their
//! weights.
//!
//! Convention: zeros padding, `align_corners = false` (grid `-1`/`1` are the outer pixel
//! edges), pixel centres at integers.

use burn::tensor::TensorData;

#[derive(Clone, Copy)]
pub(super) struct BilinearShape {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    /// Sample positions per item.
    pub n: usize,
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
pub(super) fn bilinear_kernel<T>(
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
