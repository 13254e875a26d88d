//! The photometric cost (SSIM + L1, monodepth2's `compute_reprojection_loss`), forward and
//! gradient, on plain slices, in one pass per plane instead of burn's chain of some forty
//! element-wise, slicing and pooling ops (each with its own backward).
//!
//! Convention: `x`, `y` `[B,C,H,W]` (H, W ≥ 2); the cost is `[B,1,H,W]`:
//! `α · mean_c clamp((1 − SSIM_c) / 2, 0, 1) + (1 − α) · mean_c |x_c − y_c|`, SSIM over 3x3
//! windows of a 1-pixel reflection padding (PyTorch's `ReflectionPad2d(1)`: row −1 is row 1),
//! with `C1 = 0.01²`, `C2 = 0.03²` (`losses::SSIM_C1`, `SSIM_C2`). The reference is
//! `losses::photometric_cost_reference`, burn's ops; gradients follow burn's conventions
//! where the function has a kink: `clamp` passes the gradient on `[0, 1]` inclusive, and
//! `|t|` has gradient `sign(t)` (0 at 0).

use super::conv::Element;

/// `b` items of `c` planes `h x w`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlaneShape {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
}

/// Reflection of index `i ∈ [−1, n]` into `[0, n)` (`−1 → 1`, `n → n − 2`).
#[inline]
fn reflect(i: isize, n: usize) -> usize {
    if i < 0 {
        1
    } else if i as usize >= n {
        n - 2
    } else {
        i as usize
    }
}

/// `plane [h, w]` padded by one pixel on each side by reflection: `[h + 2, w + 2]`.
#[inline(always)]
fn pad_reflect<T: Element>(plane: &[T], h: usize, w: usize) -> Vec<T> {
    let (ph, pw) = (h + 2, w + 2);
    let mut out = Vec::with_capacity(ph * pw);
    for a in 0..ph {
        let row = &plane[reflect(a as isize - 1, h) * w..][..w];
        out.push(row[1]);
        out.extend_from_slice(row);
        out.push(row[w - 2]);
    }
    out
}

/// 3x3 box sums over the windows that fit: `[rows, cols]` → `[rows − 2, cols − 2]`.
#[inline(always)]
fn box_valid<T: Element>(src: &[T], rows: usize, cols: usize) -> Vec<T> {
    let (oh, ow) = (rows - 2, cols - 2);
    let mut horizontal = Vec::with_capacity(rows * ow);
    for r in 0..rows {
        let row = &src[r * cols..][..cols];
        horizontal.extend((0..ow).map(|j| row[j] + row[j + 1] + row[j + 2]));
    }
    let mut out = Vec::with_capacity(oh * ow);
    for i in 0..oh {
        let (r0, r1, r2) = (
            &horizontal[i * ow..][..ow],
            &horizontal[(i + 1) * ow..][..ow],
            &horizontal[(i + 2) * ow..][..ow],
        );
        out.extend((0..ow).map(|j| r0[j] + r1[j] + r2[j]));
    }
    out
}

/// The transpose of [`box_valid`]: `[rows, cols]` → `[rows + 2, cols + 2]`, each output the
/// sum of the inputs whose 3x3 window covers it (the input zero-padded by 2, then summed over
/// the windows that fit).
#[inline(always)]
fn box_full<T: Element>(src: &[T], rows: usize, cols: usize) -> Vec<T> {
    let (ph, pw) = (rows + 4, cols + 4);
    let mut padded = vec![T::zero(); ph * pw];
    for (r, row) in src.chunks_exact(cols).enumerate() {
        padded[(r + 2) * pw + 2..][..cols].copy_from_slice(row);
    }
    box_valid(&padded, ph, pw)
}

/// One plane's SSIM statistics over its 3x3 windows (means of `x`, `y`, `x²`, `y²`, `xy`),
/// each `[h, w]`, and the padded planes they came from.
struct Moments<T> {
    xp: Vec<T>,
    yp: Vec<T>,
    mx: Vec<T>,
    my: Vec<T>,
    exx: Vec<T>,
    eyy: Vec<T>,
    exy: Vec<T>,
}

#[inline(always)]
fn moments<T: Element>(x: &[T], y: &[T], h: usize, w: usize) -> Moments<T> {
    let xp = pad_reflect(x, h, w);
    let yp = pad_reflect(y, h, w);
    let ninth = T::one() / T::from(9.0).expect("9");
    let (ph, pw) = (h + 2, w + 2);
    let mean = |v: Vec<T>| -> Vec<T> {
        let mut m = box_valid(&v, ph, pw);
        m.iter_mut().for_each(|e| *e = *e * ninth);
        m
    };
    let product = |a: &[T], b: &[T]| a.iter().zip(b).map(|(a, b)| *a * *b).collect::<Vec<T>>();
    Moments {
        mx: mean(xp.clone()),
        my: mean(yp.clone()),
        exx: mean(product(&xp, &xp)),
        eyy: mean(product(&yp, &yp)),
        exy: mean(product(&xp, &yp)),
        xp,
        yp,
    }
}

/// SSIM's four factors at one pixel: `S = A·B / (C·D)` with `A = 2 μx μy + C1`,
/// `B = 2 σxy + C2`, `C = μx² + μy² + C1`, `D = σx² + σy² + C2`.
#[inline]
fn factors<T: Element>(mx: T, my: T, exx: T, eyy: T, exy: T) -> [T; 4] {
    let c1 = T::from(crate::losses::SSIM_C1).expect("C1");
    let c2 = T::from(crate::losses::SSIM_C2).expect("C2");
    let two = T::from(2.0).expect("2");
    let a = two * mx * my + c1;
    let b = two * (exy - mx * my) + c2;
    let c = mx * mx + my * my + c1;
    let d = (exx - mx * mx) + (eyy - my * my) + c2;
    [a, b, c, d]
}

#[inline(always)]
fn check<T>(x: &[T], y: &[T], s: PlaneShape) {
    assert!(
        s.h >= 2 && s.w >= 2,
        "photometric: planes must be at least 2x2, got {}x{}",
        s.h,
        s.w
    );
    assert_eq!(x.len(), s.b * s.c * s.h * s.w, "photometric: x size");
    assert_eq!(y.len(), x.len(), "photometric: y size");
}

/// The photometric cost `[B,1,H,W]` of `x` against `y` with SSIM weight `alpha`.
#[inline(always)]
pub fn cost<T: Element>(x: &[T], y: &[T], s: PlaneShape, alpha: f64) -> Vec<T> {
    check(x, y, s);
    let plane = s.h * s.w;
    let channels = T::from(s.c).expect("channels");
    let half = T::from(0.5).expect("0.5");
    let (zero, one) = (T::zero(), T::one());
    let ssim_w = T::from(alpha).expect("alpha") / channels;
    let l1_w = T::from(1.0 - alpha).expect("alpha") / channels;
    let mut out = vec![zero; s.b * plane];
    for bi in 0..s.b {
        let dst = &mut out[bi * plane..][..plane];
        for ch in 0..s.c {
            let base = (bi * s.c + ch) * plane;
            let (xs, ys) = (&x[base..][..plane], &y[base..][..plane]);
            let m = moments(xs, ys, s.h, s.w);
            for p in 0..plane {
                let [a, b, c, d] = factors(m.mx[p], m.my[p], m.exx[p], m.eyy[p], m.exy[p]);
                let dis = ((one - a * b / (c * d)) * half).max(zero).min(one);
                dst[p] = dst[p] + ssim_w * dis + l1_w * (xs[p] - ys[p]).abs();
            }
        }
    }
    out
}

/// The gradient in `x` `[B,C,H,W]` of `Σ output_grad · cost(x, y)` (`output_grad [B,1,H,W]`).
/// The cost is symmetric in its two images, so the gradient in `y` is this with `x` and `y`
/// exchanged.
#[inline(always)]
pub fn x_grad<T: Element>(
    x: &[T],
    y: &[T],
    output_grad: &[T],
    s: PlaneShape,
    alpha: f64,
) -> Vec<T> {
    check(x, y, s);
    let plane = s.h * s.w;
    assert_eq!(output_grad.len(), s.b * plane, "photometric: gradient size");
    let (h, w) = (s.h, s.w);
    let (pw, ph) = (w + 2, h + 2);
    let channels = T::from(s.c).expect("channels");
    let (zero, one) = (T::zero(), T::one());
    let half = T::from(0.5).expect("0.5");
    let two = T::from(2.0).expect("2");
    let ninth = one / T::from(9.0).expect("9");
    let ssim_w = T::from(alpha).expect("alpha") / channels;
    let l1_w = T::from(1.0 - alpha).expect("alpha") / channels;
    let mut grad = vec![zero; x.len()];
    let (mut gm, mut gxx, mut gxy) = (vec![zero; plane], vec![zero; plane], vec![zero; plane]);
    for bi in 0..s.b {
        let go = &output_grad[bi * plane..][..plane];
        for ch in 0..s.c {
            let base = (bi * s.c + ch) * plane;
            let (xs, ys) = (&x[base..][..plane], &y[base..][..plane]);
            let m = moments(xs, ys, h, w);
            // Per window: ∂cost/∂μx, ∂cost/∂E[x²], ∂cost/∂E[xy] (μy, E[y²] are constants here).
            for p in 0..plane {
                let (mx, my) = (m.mx[p], m.my[p]);
                let [a, b, c, d] = factors(mx, my, m.exx[p], m.eyy[p], m.exy[p]);
                let den = c * d;
                let ssim = a * b / den;
                let raw = (one - ssim) * half;
                let d_ssim = if raw >= zero && raw <= one {
                    -(go[p] * ssim_w) * half
                } else {
                    zero
                };
                // ∂S/∂μx = [2μy (B − A) − S · 2μx (D − C)] / (C·D); ∂S/∂E[x²] = −S·C / (C·D);
                // ∂S/∂E[xy] = 2A / (C·D).
                gm[p] = d_ssim * (two * my * (b - a) - ssim * two * mx * (d - c)) / den;
                gxx[p] = d_ssim * (-ssim * c / den);
                gxy[p] = d_ssim * (two * a / den);
            }
            let (tm, txx, txy) = (
                box_full(&gm, h, w),
                box_full(&gxx, h, w),
                box_full(&gxy, h, w),
            );
            let dst = &mut grad[base..][..plane];
            // Each padded pixel's gradient, folded back through the reflection.
            for pa in 0..ph {
                let i = reflect(pa as isize - 1, h);
                for pb in 0..pw {
                    let q = pa * pw + pb;
                    let j = reflect(pb as isize - 1, w);
                    let g = (tm[q] + two * m.xp[q] * txx[q] + m.yp[q] * txy[q]) * ninth;
                    dst[i * w + j] = dst[i * w + j] + g;
                }
            }
            for p in 0..plane {
                let t = xs[p] - ys[p];
                let sign = if t > zero {
                    one
                } else if t < zero {
                    -one
                } else {
                    zero
                };
                dst[p] = dst[p] + go[p] * l1_w * sign;
            }
        }
    }
    grad
}
