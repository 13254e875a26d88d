//! Shared test helpers: f64 tensors, a deterministic RNG, finite-difference checks.

use burn::tensor::{DType, Device, Tensor, TensorData};

use crate::geometry::to_f64_vec;

pub fn flex() -> Device {
    Device::flex()
}

pub fn t64<const D: usize>(v: Vec<f64>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v, shape), (device, DType::F64))
}

/// The tests' deterministic generator.
pub use monoba_testkit::SplitMix64 as Rng;

/// Intrinsics `[b,3,3]` (host values) for a `w x h` image: fx = fy = w/2, centre at the middle.
pub fn intrinsics_host(h: usize, w: usize) -> [f64; 9] {
    let f = w as f64 / 2.0;
    [
        f,
        0.0,
        (w as f64 - 1.0) / 2.0,
        0.0,
        f,
        (h as f64 - 1.0) / 2.0,
        0.0,
        0.0,
        1.0,
    ]
}

pub fn intrinsics(b: usize, h: usize, w: usize, device: &Device) -> Tensor<3> {
    let k = intrinsics_host(h, w);
    t64(k.repeat(b), [b, 3, 3], device)
}

/// Result of a gradient check.
#[derive(Debug)]
pub struct GradCheck {
    /// max |analytic − fd| / max |fd|.
    pub max_rel_err: f64,
    /// max |fd|.
    pub scale: f64,
}

/// Central finite differences in f64 (step `h`) of the scalar `f` at `x0` (shape `shape`),
/// against burn's autodiff gradient, over the entries `indices` (all if `None`).
pub fn grad_check<const D: usize>(
    x0: &[f64],
    shape: [usize; D],
    h: f64,
    indices: Option<&[usize]>,
    f: impl Fn(&Device, Tensor<D>) -> Tensor<1>,
) -> GradCheck {
    let ad = Device::flex().autodiff();
    let x = t64(x0.to_vec(), shape, &ad).require_grad();
    let y = f(&ad, x.clone());
    let grads = y.backward();
    let analytic = to_f64_vec(x.grad(&grads).expect("gradient of the input"));
    let plain = Device::flex();
    let all: Vec<usize> = (0..x0.len()).collect();
    let indices = indices.unwrap_or(&all);
    let mut fd = Vec::with_capacity(indices.len());
    for &i in indices {
        let mut xp = x0.to_vec();
        xp[i] += h;
        let mut xm = x0.to_vec();
        xm[i] -= h;
        let yp = to_f64_vec(f(&plain, t64(xp, shape, &plain)))[0];
        let ym = to_f64_vec(f(&plain, t64(xm, shape, &plain)))[0];
        fd.push((yp - ym) / (2.0 * h));
    }
    let scale = fd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = indices
        .iter()
        .zip(&fd)
        .fold(0.0f64, |m, (&i, g)| m.max((analytic[i] - g).abs()));
    GradCheck {
        max_rel_err: err / scale.max(1e-300),
        scale,
    }
}
