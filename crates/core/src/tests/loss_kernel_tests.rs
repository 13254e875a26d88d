//! monoba's loss kernels (bilinear sampling, the photometric cost) against burn's ops in f32
//! (values and every gradient, on several shapes), and the photometric cost against central
//! finite differences in f64. The sampler's f64 checks are in `gradient_tests`.

use burn::tensor::{DType, Device, Tensor, TensorData};

use super::common::{grad_check, t64, Rng};
use crate::geometry::{sample_bilinear, sample_bilinear_reference, to_f64_vec};
use crate::losses::{photometric_cost, photometric_cost_reference};

fn t32<const D: usize>(v: &[f64], shape: [usize; D], device: &Device) -> Tensor<D> {
    let v: Vec<f32> = v.iter().map(|x| *x as f32).collect();
    Tensor::from_data(TensorData::new(v, shape), (device, DType::F32))
}

/// max |a − b| / max(max |b|, floor).
fn rel_diff(a: &[f64], b: &[f64], floor: f64) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(floor, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

type Sampler = fn(Tensor<4>, Tensor<4>) -> Tensor<4>;

/// Value, image gradient and grid gradient of `Σ weight · sampler(image, grid)` in f32.
fn sample_f32(
    sampler: Sampler,
    image: &[f64],
    grid: &[f64],
    weight: &[f64],
    shapes: ([usize; 4], [usize; 4]),
) -> [Vec<f64>; 3] {
    let ad = Device::flex().autodiff();
    let (is, gs) = shapes;
    let img = t32(image, is, &ad).require_grad();
    let g = t32(grid, gs, &ad).require_grad();
    let out = sampler(img.clone(), g.clone());
    let value = to_f64_vec(out.clone().detach());
    let os = out.dims();
    let grads = (out * t32(weight, os, &ad)).sum().backward();
    [
        value,
        to_f64_vec(img.grad(&grads).expect("image gradient")),
        to_f64_vec(g.grad(&grads).expect("grid gradient")),
    ]
}

#[test]
fn sampler_kernel_matches_burn_grid_sample_in_f32_on_every_shape() {
    // (b, c, h, w, h_out, w_out): one channel (depth), three (images), a 2x2 plane, a plane
    // larger than its grid and one smaller; the grid spills over every border.
    let cases = [
        (2, 3, 8, 13, 8, 13),
        (3, 1, 6, 9, 6, 9),
        (1, 3, 2, 2, 3, 4),
        (2, 2, 16, 20, 5, 7),
        (1, 4, 4, 5, 9, 11),
    ];
    for (seed, &(b, c, h, w, ho, wo)) in cases.iter().enumerate() {
        let mut rng = Rng(900 + seed as u64);
        let image = rng.vec(b * c * h * w, 0.0, 1.0);
        let grid = rng.vec(b * ho * wo * 2, -1.3, 1.3);
        let weight = rng.vec(b * c * ho * wo, -1.0, 1.0);
        let shapes = ([b, c, h, w], [b, ho, wo, 2]);
        let ours = sample_f32(sample_bilinear, &image, &grid, &weight, shapes);
        let burns = sample_f32(sample_bilinear_reference, &image, &grid, &weight, shapes);
        for (k, what) in ["value", "image gradient", "grid gradient"]
            .iter()
            .enumerate()
        {
            let r = rel_diff(&ours[k], &burns[k], 1e-3);
            assert!(r < 1e-4, "case {:?}: {what} differs by {r:e}", cases[seed]);
        }
    }
}

/// Value and both gradients of `Σ weight · cost(x, y)` in f32, both images tracked.
fn photometric_f32(
    cost: fn(Tensor<4>, Tensor<4>, f64) -> Tensor<4>,
    x: &[f64],
    y: &[f64],
    weight: &[f64],
    shape: [usize; 4],
    alpha: f64,
) -> [Vec<f64>; 3] {
    let ad = Device::flex().autodiff();
    let xt = t32(x, shape, &ad).require_grad();
    let yt = t32(y, shape, &ad).require_grad();
    let out = cost(xt.clone(), yt.clone(), alpha);
    let [b, _, h, w] = shape;
    assert_eq!(out.dims(), [b, 1, h, w]);
    let value = to_f64_vec(out.clone().detach());
    let grads = (out * t32(weight, [b, 1, h, w], &ad)).sum().backward();
    [
        value,
        to_f64_vec(xt.grad(&grads).expect("x gradient")),
        to_f64_vec(yt.grad(&grads).expect("y gradient")),
    ]
}

#[test]
fn photometric_kernel_matches_burn_ops_in_f32_on_every_shape() {
    // The smallest plane the reflection padding allows, odd sizes, one channel and three,
    // the paper's α and the extremes (pure L1, pure SSIM).
    let cases = [
        ([2, 3, 8, 13], 0.85),
        ([1, 3, 2, 2], 0.85),
        ([3, 1, 5, 3], 0.85),
        ([1, 3, 2, 7], 0.5),
        ([2, 3, 9, 6], 0.0),
        ([1, 2, 6, 6], 1.0),
    ];
    for (seed, &(shape, alpha)) in cases.iter().enumerate() {
        let mut rng = Rng(950 + seed as u64);
        let n: usize = shape.iter().product();
        let x = rng.vec(n, 0.0, 1.0);
        // A target near the reconstruction, as a good warp gives, and a far one.
        let y: Vec<f64> = if seed % 2 == 0 {
            x.iter().map(|v| v + rng.uniform(-0.1, 0.1)).collect()
        } else {
            rng.vec(n, 0.0, 1.0)
        };
        let weight = rng.vec(n / shape[1], -1.0, 1.0);
        let ours = photometric_f32(photometric_cost, &x, &y, &weight, shape, alpha);
        let burns = photometric_f32(photometric_cost_reference, &x, &y, &weight, shape, alpha);
        for (k, what) in ["value", "x gradient", "y gradient"].iter().enumerate() {
            let r = rel_diff(&ours[k], &burns[k], 1e-3);
            assert!(r < 1e-4, "case {:?}: {what} differs by {r:e}", cases[seed]);
        }
    }
}

#[test]
fn photometric_kernel_of_an_image_with_itself_is_zero_with_burns_gradient() {
    // SSIM = 1 puts the clamp at its boundary and |x − y| at its kink: with burn's
    // conventions there (clamp passes the gradient on [0, 1], sign(0) = 0) the gradient is
    // that of SSIM at its maximum, zero up to f32 rounding, on both paths (a gradient of a
    // cost this size elsewhere is ~1e-2).
    let shape = [2, 3, 5, 6];
    let n: usize = shape.iter().product();
    let x = Rng(970).vec(n, 0.0, 1.0);
    let weight = Rng(971).vec(n / 3, -1.0, 1.0);
    let ours = photometric_f32(photometric_cost, &x, &x, &weight, shape, 0.85);
    let burns = photometric_f32(photometric_cost_reference, &x, &x, &weight, shape, 0.85);
    assert!(
        ours[0].iter().all(|v| v.abs() < 1e-6),
        "{:?}",
        &ours[0][..4]
    );
    let largest = |v: &[f64]| v.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    for k in 1..3 {
        assert!(
            largest(&ours[k]) < 1e-5,
            "gradient {k}: {:e}",
            largest(&ours[k])
        );
        assert!(
            largest(&burns[k]) < 1e-5,
            "reference {k}: {:e}",
            largest(&burns[k])
        );
    }
}

#[test]
fn photometric_kernel_gradients_match_finite_differences_in_f64() {
    let shape = [2, 3, 4, 5];
    let n: usize = shape.iter().product();
    let x = Rng(980).vec(n, 0.0, 1.0);
    let y: Vec<f64> = x
        .iter()
        .zip(Rng(981).vec(n, -0.2, 0.2))
        .map(|(a, d)| a + d)
        .collect();
    let weight = Rng(982).vec(n / 3, -1.0, 1.0);
    let weighted = |d: &Device, c: Tensor<4>| (c * t64(weight.clone(), [2, 1, 4, 5], d)).sum();
    let r = grad_check(&x, shape, 1e-6, None, |d, xt| {
        weighted(d, photometric_cost(xt, t64(y.clone(), shape, d), 0.85))
    });
    println!("photometric d/dx: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < 1e-6, "{r:?}");
    let r = grad_check(&y, shape, 1e-6, None, |d, yt| {
        weighted(d, photometric_cost(t64(x.clone(), shape, d), yt, 0.85))
    });
    println!("photometric d/dy: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < 1e-6, "{r:?}");
}

/// A random rigid motion `[b,4,4]` (small rotation, translation up to 0.3) and depths.
fn warp_case(seed: u64, b: usize, h: usize, w: usize) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Rng(seed);
    let depth = rng.vec(b * h * w, 1.0, 10.0);
    let mut transform = Vec::with_capacity(b * 16);
    for _ in 0..b {
        let [ax, ay, az] = [0, 1, 2].map(|_| rng.uniform(-0.1, 0.1));
        // First-order rotation, then orthogonality is not needed: the warp takes any [R | t].
        let r = [1.0, -az, ay, az, 1.0, -ax, -ay, ax, 1.0];
        let t = [0, 1, 2].map(|_| rng.uniform(-0.3, 0.3));
        for i in 0..3 {
            transform.extend_from_slice(&[r[i * 3], r[i * 3 + 1], r[i * 3 + 2], t[i]]);
        }
        transform.extend_from_slice(&[0.0, 0.0, 0.0, 1.0]);
    }
    (depth, transform)
}

/// [`source_coordinates`]'s signature.
type Coordinates = fn(
    Tensor<4>,
    Tensor<3>,
    Tensor<3>,
    Tensor<3>,
    Option<Tensor<3>>,
    (usize, usize),
) -> crate::geometry::SourceCoordinates;

/// `Σ wg · grid + Σ wz · z` of [`source_coordinates`] (or the reference) and the mask.
fn warp_objective(
    coordinates: Coordinates,
    depth: Tensor<4>,
    transform: Tensor<3>,
    weights: (&[f64], &[f64]),
    source: (usize, usize),
) -> (Tensor<1>, Tensor<4>) {
    let [b, _, h, w] = depth.dims();
    let device = depth.device();
    let dtype = depth.dtype();
    let k = crate::geometry::tensor_from_f64(
        super::common::intrinsics_host(source.0, source.1).repeat(b),
        [b, 3, 3],
        &device,
        dtype,
    );
    let k_target = crate::geometry::tensor_from_f64(
        super::common::intrinsics_host(h, w).repeat(b),
        [b, 3, 3],
        &device,
        dtype,
    );
    let k_inv = crate::geometry::invert_intrinsics(k_target);
    let c = coordinates(depth, transform, k, k_inv, None, source);
    let wg = crate::geometry::tensor_from_f64(weights.0.to_vec(), [b, h, w, 2], &device, dtype);
    let wz = crate::geometry::tensor_from_f64(weights.1.to_vec(), [b, 1, h * w], &device, dtype);
    ((c.grid * wg).sum() + (c.z * wz).sum(), c.valid)
}

#[test]
fn warp_kernel_matches_burn_ops_in_f32() {
    use crate::geometry::{source_coordinates, source_coordinates_reference};
    // Same size and a source of another size (the grid normalises by the source's).
    for (seed, (b, h, w, source)) in [(2, 6, 9, (6, 9)), (3, 4, 7, (8, 5))]
        .into_iter()
        .enumerate()
    {
        let (depth, transform) = warp_case(990 + seed as u64, b, h, w);
        let mut rng = Rng(995 + seed as u64);
        let wg = rng.vec(b * h * w * 2, -1.0, 1.0);
        let wz = rng.vec(b * h * w, -1.0, 1.0);
        let ad = Device::flex().autodiff();
        let run = |coordinates| {
            let d = t32(&depth, [b, 1, h, w], &ad).require_grad();
            let t = t32(&transform, [b, 4, 4], &ad).require_grad();
            let (value, valid) =
                warp_objective(coordinates, d.clone(), t.clone(), (&wg, &wz), source);
            let v = to_f64_vec(value.clone().detach());
            let grads = value.backward();
            (
                v,
                to_f64_vec(valid),
                to_f64_vec(d.grad(&grads).expect("depth gradient")),
                to_f64_vec(t.grad(&grads).expect("transform gradient")),
            )
        };
        let ours = run(source_coordinates);
        let burns = run(source_coordinates_reference);
        assert!(rel_diff(&ours.0, &burns.0, 1e-3) < 1e-4, "value");
        assert_eq!(ours.1, burns.1, "validity masks differ");
        assert!(
            ours.1.contains(&0.0) && ours.1.contains(&1.0),
            "a mask of one kind"
        );
        let r = rel_diff(&ours.2, &burns.2, 1e-3);
        assert!(r < 1e-4, "depth gradient differs by {r:e}");
        let r = rel_diff(&ours.3, &burns.3, 1e-3);
        assert!(r < 1e-4, "transform gradient differs by {r:e}");
    }
}

#[test]
fn warp_kernel_gradients_match_finite_differences_in_f64() {
    use crate::geometry::source_coordinates;
    let (b, h, w) = (2, 4, 5);
    let (depth, transform) = warp_case(999, b, h, w);
    let mut rng = Rng(1000);
    let wg = rng.vec(b * h * w * 2, -1.0, 1.0);
    let wz = rng.vec(b * h * w, -1.0, 1.0);
    let t_of = |d: &Device| t64(transform.clone(), [b, 4, 4], d);
    let r = grad_check(&depth, [b, 1, h, w], 1e-6, None, |d, x| {
        warp_objective(source_coordinates, x, t_of(d), (&wg, &wz), (h, w)).0
    });
    println!("warp d/d depth: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < 1e-6, "{r:?}");
    // The transform's top three rows (its last row does not enter the warp).
    let top: Vec<usize> = (0..b)
        .flat_map(|i| (0..12).map(move |k| i * 16 + k))
        .collect();
    let r = grad_check(&transform, [b, 4, 4], 1e-6, Some(&top), |d, x| {
        let depth = t64(depth.clone(), [b, 1, h, w], d);
        warp_objective(source_coordinates, depth, x, (&wg, &wz), (h, w)).0
    });
    println!("warp d/d transform: {r:?}");
    assert!(r.scale > 1e-3 && r.max_rel_err < 1e-6, "{r:?}");
}
