//! Where a target view's pixels land in a source camera: back-projection, rigid motion,
//! projection and the sampling grid in one pass per pixel, with the gradients in the depth
//! and in the transform, on plain slices.
//!
//! Convention: `geometry`'s (pixel centres at integers, `align_corners = false`). For pixel
//! `p` of item `b` with depth `d` and homogeneous pixel `g_p` (a column of
//! `geometry::pixel_grid`): `P = d · K⁻¹ g_p`, `Q = R P + t` (`[R | t]` the top of the 4x4
//! `source_from_target`), `(a, b, c) = K Q`, `u = a / max(c, ε)`, `v = b / max(c, ε)` with
//! `ε = geometry::MIN_PROJECTION_DEPTH`, grid `x = u · 2/W_s + 1/W_s − 1` (and `y` with
//! `H_s`), `z = Q_z`; valid when `z > ε` and `0 ≤ u ≤ W_s − 1`, `0 ≤ v ≤ H_s − 1`. This is
//! `geometry::{backproject, transform_points, project, pixels_to_grid, valid_mask}` composed,
//! the tests' reference; `max(c, ε)` passes its gradient where `c ≥ ε`, as burn's
//! `clamp_min`.

use super::conv::Element;
use crate::geometry::MIN_PROJECTION_DEPTH;

/// The inputs of one warp, as dense row-major slices.
#[derive(Clone, Copy)]
pub struct WarpInputs<'a, T> {
    /// `[B, H·W]`.
    pub depth: &'a [T],
    /// `[B, 4, 4]`.
    pub source_from_target: &'a [T],
    /// `[B or 1, 3, 3]`.
    pub intrinsics: &'a [T],
    /// `[B or 1, 3, 3]`.
    pub inv_intrinsics: &'a [T],
    /// Homogeneous target pixels `[3, H·W]`.
    pub pixel_grid: &'a [T],
    /// Items.
    pub b: usize,
    /// `[H_s, W_s]` of the source image.
    pub source: [usize; 2],
}

/// Which output a gradient belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WarpOutput {
    /// The sampling grid `[B, H·W, 2]`.
    Grid,
    /// The depth in the source frame `[B, H·W]`.
    Z,
}

/// One pixel's forward values, kept for its backward step.
struct Pixel<T> {
    ray: [T; 3],
    p: [T; 3],
    q: [T; 3],
    abc: [T; 3],
    den: T,
}

/// One item's matrices: `K⁻¹`, `K` and the top three rows of the transform.
struct Item<T> {
    k_inv: [T; 9],
    k: [T; 9],
    m: [T; 12],
    eps: T,
}

impl<T: Element> Item<T> {
    // Written out: `[_; 3].map` with closures is not reliably inlined in this hot loop.
    #[inline(always)]
    fn pixel(&self, g: [T; 3], d: T) -> Pixel<T> {
        let (ki, k, m) = (&self.k_inv, &self.k, &self.m);
        let ray = [
            ki[0] * g[0] + ki[1] * g[1] + ki[2] * g[2],
            ki[3] * g[0] + ki[4] * g[1] + ki[5] * g[2],
            ki[6] * g[0] + ki[7] * g[1] + ki[8] * g[2],
        ];
        let pt = [ray[0] * d, ray[1] * d, ray[2] * d];
        let q = [
            m[0] * pt[0] + m[1] * pt[1] + m[2] * pt[2] + m[3],
            m[4] * pt[0] + m[5] * pt[1] + m[6] * pt[2] + m[7],
            m[8] * pt[0] + m[9] * pt[1] + m[10] * pt[2] + m[11],
        ];
        let abc = [
            k[0] * q[0] + k[1] * q[1] + k[2] * q[2],
            k[3] * q[0] + k[4] * q[1] + k[5] * q[2],
            k[6] * q[0] + k[7] * q[1] + k[8] * q[2],
        ];
        Pixel {
            ray,
            p: pt,
            q,
            abc,
            den: abc[2].max(self.eps),
        }
    }
}

impl<'a, T: Element> WarpInputs<'a, T> {
    fn n(&self) -> usize {
        self.pixel_grid.len() / 3
    }

    fn check(&self) {
        let n = self.n();
        assert_eq!(self.pixel_grid.len(), 3 * n, "warp: pixel grid size");
        assert_eq!(self.depth.len(), self.b * n, "warp: depth size");
        assert_eq!(
            self.source_from_target.len(),
            self.b * 16,
            "warp: transform size"
        );
        for (k, what) in [
            (self.intrinsics, "intrinsics"),
            (self.inv_intrinsics, "inverse"),
        ] {
            assert!(
                k.len() == 9 || k.len() == 9 * self.b,
                "warp: {what} must be [B,3,3] or [1,3,3]"
            );
        }
    }

    fn matrix(k: &[T], bi: usize) -> [T; 9] {
        let k = if k.len() == 9 { k } else { &k[bi * 9..][..9] };
        std::array::from_fn(|i| k[i])
    }

    /// Item `bi`'s matrices, copied out of the slices for the per-pixel loop.
    fn item(&self, bi: usize) -> Item<T> {
        let m = &self.source_from_target[bi * 16..][..16];
        Item {
            k_inv: Self::matrix(self.inv_intrinsics, bi),
            k: Self::matrix(self.intrinsics, bi),
            m: std::array::from_fn(|i| m[i]),
            eps: epsilon(),
        }
    }

    /// Homogeneous pixel `p` of the grid.
    #[inline(always)]
    fn grid_point(&self, n: usize, p: usize) -> [T; 3] {
        [
            self.pixel_grid[p],
            self.pixel_grid[n + p],
            self.pixel_grid[2 * n + p],
        ]
    }

    fn grid_scale(&self) -> ([T; 2], [T; 2]) {
        let [hs, ws] = self.source;
        let (wf, hf) = (T::from(ws).expect("width"), T::from(hs).expect("height"));
        let two = T::from(2.0).expect("2");
        let one = T::one();
        ([two / wf, two / hf], [one / wf - one, one / hf - one])
    }
}

fn epsilon<T: Element>() -> T {
    T::from(MIN_PROJECTION_DEPTH).expect("epsilon")
}

/// The sampling grid `[B, H·W, 2]` (`x`, `y` per pixel).
/// The sampling grid `[B, H·W, 2]` (`x`, `y` per pixel).
pub fn grid<T: Element>(input: WarpInputs<'_, T>) -> Vec<T> {
    input.check();
    with_wide_simd!(grid_impl(input))
}

#[inline(always)]
fn grid_impl<T: Element>(input: WarpInputs<'_, T>) -> Vec<T> {
    let n = input.n();
    let (scale, offset) = input.grid_scale();
    let mut out = vec![T::zero(); input.b * n * 2];
    for (bi, out) in out.chunks_exact_mut(n * 2).enumerate() {
        let item = input.item(bi);
        let depth = &input.depth[bi * n..][..n];
        for (p, (d, o)) in depth.iter().zip(out.chunks_exact_mut(2)).enumerate() {
            let px = item.pixel(input.grid_point(n, p), *d);
            o[0] = px.abc[0] / px.den * scale[0] + offset[0];
            o[1] = px.abc[1] / px.den * scale[1] + offset[1];
        }
    }
    out
}

/// The target points' depth in the source frame `[B, H·W]`.
pub fn z<T: Element>(input: WarpInputs<'_, T>) -> Vec<T> {
    input.check();
    with_wide_simd!(z_impl(input))
}

#[inline(always)]
fn z_impl<T: Element>(input: WarpInputs<'_, T>) -> Vec<T> {
    let n = input.n();
    let mut out = vec![T::zero(); input.b * n];
    for (bi, out) in out.chunks_exact_mut(n).enumerate() {
        let item = input.item(bi);
        let depth = &input.depth[bi * n..][..n];
        for (p, (d, o)) in depth.iter().zip(out.iter_mut()).enumerate() {
            *o = item.pixel(input.grid_point(n, p), *d).q[2];
        }
    }
    out
}

/// The validity mask `[B, H·W]` (1 valid, 0 not).
pub fn valid<T: Element>(input: WarpInputs<'_, T>) -> Vec<T> {
    input.check();
    with_wide_simd!(valid_impl(input))
}

#[inline(always)]
fn valid_impl<T: Element>(input: WarpInputs<'_, T>) -> Vec<T> {
    let n = input.n();
    let [hs, ws] = input.source;
    let (umax, vmax) = (
        T::from(ws - 1).expect("width"),
        T::from(hs - 1).expect("height"),
    );
    let zero = T::zero();
    let mut out = vec![zero; input.b * n];
    for (bi, out) in out.chunks_exact_mut(n).enumerate() {
        let item = input.item(bi);
        let depth = &input.depth[bi * n..][..n];
        for (p, (d, o)) in depth.iter().zip(out.iter_mut()).enumerate() {
            let px = item.pixel(input.grid_point(n, p), *d);
            let (u, v) = (px.abc[0] / px.den, px.abc[1] / px.den);
            let ok = px.q[2] > item.eps && u >= zero && u <= umax && v >= zero && v <= vmax;
            *o = if ok { T::one() } else { zero };
        }
    }
    out
}

/// The gradient of `Σ output_grad · output`, for `output` the grid (`output_grad
/// [B, H·W, 2]`) or `z` (`[B, H·W]`), in `source_from_target` `[B, 4, 4]` (its last row 0;
/// summed in f64 over the pixels) if `transform`, else in the depth `[B, H·W]`.
pub fn grad<T: Element>(
    input: WarpInputs<'_, T>,
    output: WarpOutput,
    output_grad: &[T],
    transform: bool,
) -> Vec<T> {
    input.check();
    let n = input.n();
    let per_pixel = if output == WarpOutput::Grid { 2 } else { 1 };
    assert_eq!(
        output_grad.len(),
        input.b * n * per_pixel,
        "warp: gradient size"
    );
    with_wide_simd!(grad_impl(input, output, output_grad, transform))
}

#[inline(always)]
fn grad_impl<T: Element>(
    input: WarpInputs<'_, T>,
    output: WarpOutput,
    output_grad: &[T],
    transform: bool,
) -> Vec<T> {
    let n = input.n();
    let (scale, _) = input.grid_scale();
    let zero = T::zero();
    let mut out = vec![zero; if transform { input.b * 16 } else { input.b * n }];
    let to64 = |t: T| t.to_f64().unwrap_or(f64::NAN);
    // One loop per (output, input) pair, each with only the arithmetic it needs, so the
    // compiler keeps the loops branch-free.
    for bi in 0..input.b {
        let item = input.item(bi);
        let (k, m) = (&item.k, &item.m);
        let depth = &input.depth[bi * n..][..n];
        let mut acc = [0.0f64; 12];
        match (output, transform) {
            (WarpOutput::Grid, _) => {
                let grads = &output_grad[bi * n * 2..][..n * 2];
                for (p, (d, g)) in depth.iter().zip(grads.chunks_exact(2)).enumerate() {
                    let px = item.pixel(input.grid_point(n, p), *d);
                    let du = g[0] * scale[0];
                    let dv = g[1] * scale[1];
                    let da = du / px.den;
                    let db = dv / px.den;
                    let dc = if px.abc[2] >= item.eps {
                        -(da * px.abc[0] + db * px.abc[1]) / px.den
                    } else {
                        zero
                    };
                    // ∂/∂Q = Kᵀ (∂a, ∂b, ∂c).
                    let dq = [
                        k[0] * da + k[3] * db + k[6] * dc,
                        k[1] * da + k[4] * db + k[7] * dc,
                        k[2] * da + k[5] * db + k[8] * dc,
                    ];
                    if transform {
                        // ∂/∂[R | t] = ∂/∂Q · [P; 1]ᵀ.
                        for i in 0..3 {
                            let g = to64(dq[i]);
                            for j in 0..3 {
                                acc[i * 4 + j] += g * to64(px.p[j]);
                            }
                            acc[i * 4 + 3] += g;
                        }
                    } else {
                        // ∂/∂P = Rᵀ ∂/∂Q; ∂/∂d = ∂/∂P · K⁻¹ g_p.
                        let dp = [
                            m[0] * dq[0] + m[4] * dq[1] + m[8] * dq[2],
                            m[1] * dq[0] + m[5] * dq[1] + m[9] * dq[2],
                            m[2] * dq[0] + m[6] * dq[1] + m[10] * dq[2],
                        ];
                        out[bi * n + p] = dp[0] * px.ray[0] + dp[1] * px.ray[1] + dp[2] * px.ray[2];
                    }
                }
            }
            // z = Q_z: ∂/∂Q = (0, 0, ∂z).
            (WarpOutput::Z, true) => {
                let grads = &output_grad[bi * n..][..n];
                for (p, (d, g)) in depth.iter().zip(grads).enumerate() {
                    let px = item.pixel(input.grid_point(n, p), *d);
                    let g = to64(*g);
                    for j in 0..3 {
                        acc[8 + j] += g * to64(px.p[j]);
                    }
                    acc[11] += g;
                }
            }
            (WarpOutput::Z, false) => {
                let grads = &output_grad[bi * n..][..n];
                let ki = &item.k_inv;
                for (p, g) in grads.iter().enumerate() {
                    let gp = input.grid_point(n, p);
                    let ray = [
                        ki[0] * gp[0] + ki[1] * gp[1] + ki[2] * gp[2],
                        ki[3] * gp[0] + ki[4] * gp[1] + ki[5] * gp[2],
                        ki[6] * gp[0] + ki[7] * gp[1] + ki[8] * gp[2],
                    ];
                    out[bi * n + p] = *g * (m[8] * ray[0] + m[9] * ray[1] + m[10] * ray[2]);
                }
            }
        }
        if transform {
            for (i, a) in acc.iter().enumerate() {
                out[bi * 16 + i] = T::from(*a).unwrap_or_else(T::nan);
            }
        }
    }
    out
}
