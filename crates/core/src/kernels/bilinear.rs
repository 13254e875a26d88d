//! Bilinear sampling at a grid, forward and both gradients, on plain slices.
//!
//! Convention: `image [B,C,H,W]`, `grid [B,N,2]` (`x` then `y`, in `[-1, 1]`,
//! `align_corners = false`: `-1`/`1` are the outer pixel edges, pixel centres at integers
//! after `u = ((x + 1) W − 1) / 2`), zeros padding (a neighbour outside the image contributes
//! 0). Output `[B,C,N]`. These are the semantics of burn's `grid_sample_2d` with bilinear
//! interpolation, zeros padding and `align_corners = false`, which is the tests' reference;
//! its gradient in the grid holds the floor fixed (one-sided at integer positions), as
//! burn's decomposition does.

use super::conv::Element;

/// The sizes of one sampling: `b` items of `c` planes `h x w`, `n` sample positions each.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BilinearShape {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    /// Sample positions per item.
    pub n: usize,
}

/// One sample position's four neighbours: their offsets in a plane and their bilinear
/// weights, a weight 0 for a neighbour outside the image (its offset then points at a
/// clamped pixel that is read but multiplied by 0), and the fractional position for the
/// derivatives.
struct Taps<T> {
    offset: [usize; 4],
    weight: [T; 4],
    inside: [T; 4],
    fu: T,
    fv: T,
}

/// A plane's constants for [`Plane::taps`].
struct Plane<T> {
    h: usize,
    w: usize,
    wf: T,
    hf: T,
    half: T,
}

impl<T: Element> Plane<T> {
    fn new(h: usize, w: usize) -> Self {
        Plane {
            h,
            w,
            wf: T::from(w).expect("width"),
            hf: T::from(h).expect("height"),
            half: T::from(0.5).expect("0.5"),
        }
    }

    /// The neighbours of grid point `(x, y)`, in the order (u0,v0), (u0+1,v0), (u0,v0+1),
    /// (u0+1,v0+1).
    #[inline(always)]
    fn taps(&self, x: T, y: T) -> Taps<T> {
        let one = T::one();
        // Pixel coordinates (inverse of `geometry::pixels_to_grid`): u = ((x + 1) W − 1) / 2.
        let u = ((x + one) * self.wf - one) * self.half;
        let v = ((y + one) * self.hf - one) * self.half;
        let (Some(u0), Some(v0)) = (floor(u), floor(v)) else {
            // Non-finite or far outside: every neighbour is outside.
            return Taps {
                offset: [0; 4],
                weight: [T::zero(); 4],
                inside: [T::zero(); 4],
                fu: T::zero(),
                fv: T::zero(),
            };
        };
        let (fu, fv) = (u - T::from(u0).expect("u0"), v - T::from(v0).expect("v0"));
        let (w, h) = (self.w as isize, self.h as isize);
        let in_u = [u0 >= 0 && u0 < w, u0 >= -1 && u0 < w - 1];
        let in_v = [v0 >= 0 && v0 < h, v0 >= -1 && v0 < h - 1];
        let col = |c: isize| c.clamp(0, w - 1) as usize;
        let row = |r: isize| r.clamp(0, h - 1) as usize;
        let (c0, c1, r0, r1) = (col(u0), col(u0 + 1), row(v0), row(v0 + 1));
        let flag = |b: bool| if b { one } else { T::zero() };
        let inside = [
            flag(in_u[0] && in_v[0]),
            flag(in_u[1] && in_v[0]),
            flag(in_u[0] && in_v[1]),
            flag(in_u[1] && in_v[1]),
        ];
        let weight = [
            (one - fu) * (one - fv) * inside[0],
            fu * (one - fv) * inside[1],
            (one - fu) * fv * inside[2],
            fu * fv * inside[3],
        ];
        Taps {
            offset: [
                r0 * self.w + c0,
                r0 * self.w + c1,
                r1 * self.w + c0,
                r1 * self.w + c1,
            ],
            weight,
            inside,
            fu,
            fv,
        }
    }
}

/// `floor(t)` as an integer without a libm call (baseline x86-64 has no rounding
/// instruction); `None` if `t` is not finite or beyond ±2^53, which the caller treats as
/// outside the image.
#[inline(always)]
fn floor<T: Element>(t: T) -> Option<isize> {
    const LIMIT: f64 = 9_007_199_254_740_992.0; // 2^53
    let limit = T::from(LIMIT).expect("limit");
    if !(t > -limit && t < limit) {
        return None;
    }
    let i = t.to_isize()?; // truncates toward zero
    Some(if T::from(i).expect("integer") > t {
        i - 1
    } else {
        i
    })
}

#[inline(always)]
fn check<T>(image: &[T], grid: &[T], s: BilinearShape) {
    assert_eq!(image.len(), s.b * s.c * s.h * s.w, "bilinear: image size");
    assert_eq!(grid.len(), s.b * s.n * 2, "bilinear: grid size");
}

/// The sampled values `[B,C,N]`.
#[inline(always)]
pub fn sample<T: Element>(image: &[T], grid: &[T], s: BilinearShape) -> Vec<T> {
    check(image, grid, s);
    let plane = s.h * s.w;
    let plane_of = Plane::<T>::new(s.h, s.w);
    let mut out = vec![T::zero(); s.b * s.c * s.n];
    for bi in 0..s.b {
        for p in 0..s.n {
            let g = (bi * s.n + p) * 2;
            let t = plane_of.taps(grid[g], grid[g + 1]);
            for ch in 0..s.c {
                let src = &image[(bi * s.c + ch) * plane..][..plane];
                out[(bi * s.c + ch) * s.n + p] = t.weight[0] * src[t.offset[0]]
                    + t.weight[1] * src[t.offset[1]]
                    + t.weight[2] * src[t.offset[2]]
                    + t.weight[3] * src[t.offset[3]];
            }
        }
    }
    out
}

/// The gradient in the image `[B,C,H,W]` of `Σ output_grad · sample(image, grid)`: each
/// output's gradient scattered to its four neighbours with their weights.
#[inline(always)]
pub fn image_grad<T: Element>(
    image_len: usize,
    grid: &[T],
    output_grad: &[T],
    s: BilinearShape,
) -> Vec<T> {
    assert_eq!(image_len, s.b * s.c * s.h * s.w, "bilinear: image size");
    assert_eq!(grid.len(), s.b * s.n * 2, "bilinear: grid size");
    assert_eq!(
        output_grad.len(),
        s.b * s.c * s.n,
        "bilinear: gradient size"
    );
    let plane = s.h * s.w;
    let plane_of = Plane::<T>::new(s.h, s.w);
    let mut grad = vec![T::zero(); image_len];
    for bi in 0..s.b {
        for p in 0..s.n {
            let g = (bi * s.n + p) * 2;
            let t = plane_of.taps(grid[g], grid[g + 1]);
            for ch in 0..s.c {
                let go = output_grad[(bi * s.c + ch) * s.n + p];
                let dst = &mut grad[(bi * s.c + ch) * plane..][..plane];
                for k in 0..4 {
                    dst[t.offset[k]] = dst[t.offset[k]] + go * t.weight[k];
                }
            }
        }
    }
    grad
}

/// The gradient in the grid `[B,N,2]` of `Σ output_grad · sample(image, grid)`: per position,
/// `Σ_c output_grad · ∂value/∂x` and the same in `y`, with `∂u/∂x = W / 2`, `∂v/∂y = H / 2`.
#[inline(always)]
pub fn grid_grad<T: Element>(
    image: &[T],
    grid: &[T],
    output_grad: &[T],
    s: BilinearShape,
) -> Vec<T> {
    check(image, grid, s);
    assert_eq!(
        output_grad.len(),
        s.b * s.c * s.n,
        "bilinear: gradient size"
    );
    let plane = s.h * s.w;
    let plane_of = Plane::<T>::new(s.h, s.w);
    let one = T::one();
    let half = T::from(0.5).expect("0.5");
    let du_dx = T::from(s.w).expect("width") * half;
    let dv_dy = T::from(s.h).expect("height") * half;
    let mut grad = vec![T::zero(); grid.len()];
    for bi in 0..s.b {
        for p in 0..s.n {
            let g = (bi * s.n + p) * 2;
            let t = plane_of.taps(grid[g], grid[g + 1]);
            let (mut gx, mut gy) = (T::zero(), T::zero());
            for ch in 0..s.c {
                let src = &image[(bi * s.c + ch) * plane..][..plane];
                let q = [
                    src[t.offset[0]] * t.inside[0],
                    src[t.offset[1]] * t.inside[1],
                    src[t.offset[2]] * t.inside[2],
                    src[t.offset[3]] * t.inside[3],
                ];
                let go = output_grad[(bi * s.c + ch) * s.n + p];
                gx = gx + go * ((one - t.fv) * (q[1] - q[0]) + t.fv * (q[3] - q[2]));
                gy = gy + go * ((one - t.fu) * (q[2] - q[0]) + t.fu * (q[3] - q[1]));
            }
            grad[g] = gx * du_dx;
            grad[g + 1] = gy * dv_dy;
        }
    }
    grad
}
