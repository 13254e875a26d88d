//! The objective's two hot ops as single autodiff nodes on Flex: bilinear sampling
//! ([`sample_bilinear`]) and the photometric cost ([`photometric_cost`]), with their
//! gradients written here ([`super::bilinear`], [`super::photometric`]).
//!
//! Why: under burn's autodiff each is a chain of small tracked ops (the sampler a dozen, the
//! SSIM + L1 cost about forty, with slicing, concatenation and pooling), every one allocating
//! its output and recording a backward step; at the cpu-demo's sizes that chain, not the
//! arithmetic, is the objective's time. The routing is [`super::ConvKernels`]'s: a backend
//! extension implemented for `Flex` and for `Autodiff<B>`; every other device, and dtypes
//! other than f32 and f64, run burn's ops (the tests' reference).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::NodeId;
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, AutodiffBackend, Backend, Dispatch, Flex};
use burn::tensor::{DType, Device, Tensor};

use std::borrow::Cow;

use super::bilinear::{self, BilinearShape};
use super::conv::Element;
use super::photometric::{self, PlaneShape};
use super::warp::{self, WarpInputs, WarpOutput};
use super::{dims4, flex_tensor, values, KernelPath};

/// Bilinear sampling of `image [B,C,H,W]` at `grid [B,H_out,W_out,2]` → `[B,C,H_out,W_out]`
/// (zeros padding, `align_corners = false`; [`super::bilinear`]'s convention), on monoba's
/// kernel where it applies, else burn's `grid_sample_2d` (`reference`).
pub fn sample_bilinear(
    image: Tensor<4>,
    grid: Tensor<4>,
    reference: impl FnOnce(Tensor<4>, Tensor<4>) -> Tensor<4>,
) -> Tensor<4> {
    if !runs_loss_kernels(&image.device(), image.dtype()) || grid.dtype() != image.dtype() {
        return reference(image, grid);
    }
    let [b, _, _, _] = image.dims();
    let [gb, _, _, two] = grid.dims();
    assert!(
        gb == b && two == 2,
        "sample_bilinear: grid {:?} for image {:?}",
        grid.dims(),
        image.dims()
    );
    Tensor::from_dispatch(<Dispatch as LossKernels>::monoba_sample_bilinear(
        image.into_dispatch(),
        grid.into_dispatch(),
    ))
}

/// The photometric cost `[B,1,H,W]` of `reconstruction` against `target` (both `[B,C,H,W]`,
/// H, W ≥ 2) with SSIM weight `ssim_weight` ([`super::photometric`]'s definition), on
/// monoba's kernel where it applies, else `reference` (burn's ops).
pub fn photometric_cost(
    reconstruction: Tensor<4>,
    target: Tensor<4>,
    ssim_weight: f64,
    reference: impl FnOnce(Tensor<4>, Tensor<4>, f64) -> Tensor<4>,
) -> Tensor<4> {
    let [_, _, h, w] = reconstruction.dims();
    if !runs_loss_kernels(&reconstruction.device(), reconstruction.dtype())
        || target.dtype() != reconstruction.dtype()
        || h < 2
        || w < 2
    {
        return reference(reconstruction, target, ssim_weight);
    }
    assert_eq!(
        reconstruction.dims(),
        target.dims(),
        "photometric_cost: reconstruction and target differ in shape"
    );
    Tensor::from_dispatch(<Dispatch as LossKernels>::monoba_photometric(
        reconstruction.into_dispatch(),
        target.into_dispatch(),
        ssim_weight,
    ))
}

/// A warp's coordinates on monoba's kernel ([`super::warp`]): the sampling grid
/// `[B,H,W,2]`, the points' depth in the source frame `[B,1,H·W]` and the validity mask
/// `[B,1,H,W]`; `None` where burn's ops must run instead (another device or dtype, or
/// tracked intrinsics or pixel grid, which the kernel treats as constants).
pub fn warp_coordinates(
    depth: Tensor<4>,
    source_from_target: Tensor<3>,
    intrinsics: Tensor<3>,
    inv_intrinsics: Tensor<3>,
    pixel_grid: Tensor<3>,
    source: [usize; 2],
) -> Option<(Tensor<4>, Tensor<3>, Tensor<4>)> {
    let dtype = depth.dtype();
    let same_dtype = [
        source_from_target.dtype(),
        intrinsics.dtype(),
        inv_intrinsics.dtype(),
        pixel_grid.dtype(),
    ]
    .iter()
    .all(|d| *d == dtype);
    let constants =
        !intrinsics.is_tracked() && !inv_intrinsics.is_tracked() && !pixel_grid.is_tracked();
    if !runs_loss_kernels(&depth.device(), dtype) || !same_dtype || !constants {
        return None;
    }
    let d = depth.into_dispatch();
    let t = source_from_target.into_dispatch();
    let k = intrinsics.into_dispatch();
    let ki = inv_intrinsics.into_dispatch();
    let g = pixel_grid.into_dispatch();
    type Op = fn(
        burn::backend::DispatchTensor,
        burn::backend::DispatchTensor,
        burn::backend::DispatchTensor,
        burn::backend::DispatchTensor,
        burn::backend::DispatchTensor,
        [usize; 2],
    ) -> burn::backend::DispatchTensor;
    let run = |op: Op| {
        op(
            d.clone(),
            t.clone(),
            k.clone(),
            ki.clone(),
            g.clone(),
            source,
        )
    };
    let grid = run(<Dispatch as LossKernels>::monoba_warp_grid);
    let z = run(<Dispatch as LossKernels>::monoba_warp_z);
    let valid = run(<Dispatch as LossKernels>::monoba_warp_valid);
    Some((
        Tensor::from_dispatch(grid),
        Tensor::from_dispatch(z),
        Tensor::from_dispatch(valid),
    ))
}

/// Whether the loss ops on `device` in `dtype` run monoba's kernels: the Flex device, f32
/// or f64, unless [`super::loss_path`] says burn's.
fn runs_loss_kernels(device: &Device, dtype: DType) -> bool {
    device.clone().without_autodiff() == Device::flex()
        && matches!(dtype, DType::F32 | DType::F64)
        && super::loss_path() == KernelPath::Own
}

/// The loss ops monoba computes itself. Only `Flex` and `Autodiff` implement them: the
/// functions above route every other backend to burn's ops before reaching here.
#[backend_extension(Flex, Autodiff)]
pub trait LossKernels: Backend {
    /// Bilinear sampling forward.
    fn monoba_sample_bilinear(
        image: FloatTensor<Self>,
        grid: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// Bilinear sampling's gradient in the image.
    fn monoba_sample_bilinear_image_grad(
        image: FloatTensor<Self>,
        grid: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// Bilinear sampling's gradient in the grid.
    fn monoba_sample_bilinear_grid_grad(
        image: FloatTensor<Self>,
        grid: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// The warp's sampling grid `[B,H,W,2]` (see [`super::warp`]; `source` is `[H_s, W_s]`).
    fn monoba_warp_grid(
        depth: FloatTensor<Self>,
        source_from_target: FloatTensor<Self>,
        intrinsics: FloatTensor<Self>,
        inv_intrinsics: FloatTensor<Self>,
        pixel_grid: FloatTensor<Self>,
        source: [usize; 2],
    ) -> FloatTensor<Self>;

    /// The warped points' depth in the source frame `[B,1,H·W]`.
    fn monoba_warp_z(
        depth: FloatTensor<Self>,
        source_from_target: FloatTensor<Self>,
        intrinsics: FloatTensor<Self>,
        inv_intrinsics: FloatTensor<Self>,
        pixel_grid: FloatTensor<Self>,
        source: [usize; 2],
    ) -> FloatTensor<Self>;

    /// The warp's validity mask `[B,1,H,W]` (no gradient).
    fn monoba_warp_valid(
        depth: FloatTensor<Self>,
        source_from_target: FloatTensor<Self>,
        intrinsics: FloatTensor<Self>,
        inv_intrinsics: FloatTensor<Self>,
        pixel_grid: FloatTensor<Self>,
        source: [usize; 2],
    ) -> FloatTensor<Self>;

    /// A warp output's gradient in the depth (`transform = false`) or in the transform.
    #[allow(clippy::too_many_arguments)]
    fn monoba_warp_grad(
        depth: FloatTensor<Self>,
        source_from_target: FloatTensor<Self>,
        intrinsics: FloatTensor<Self>,
        inv_intrinsics: FloatTensor<Self>,
        pixel_grid: FloatTensor<Self>,
        source: [usize; 2],
        output: WarpOutput,
        output_grad: FloatTensor<Self>,
        transform: bool,
    ) -> FloatTensor<Self>;

    /// The photometric cost forward.
    fn monoba_photometric(
        x: FloatTensor<Self>,
        y: FloatTensor<Self>,
        ssim_weight: f64,
    ) -> FloatTensor<Self>;

    /// The photometric cost's gradient in its first image (in the second: the images
    /// exchanged, the cost being symmetric).
    fn monoba_photometric_grad(
        x: FloatTensor<Self>,
        y: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
        ssim_weight: f64,
    ) -> FloatTensor<Self>;
}

// ---------------------------------------------------------------------------------------
// Flex: the kernels.
// ---------------------------------------------------------------------------------------

fn bilinear_shape(image: &FlexTensor, grid: &FlexTensor) -> BilinearShape {
    let [b, c, h, w] = dims4(image);
    let [_, ho, wo, _] = dims4(grid);
    BilinearShape {
        b,
        c,
        h,
        w,
        n: ho * wo,
    }
}

fn plane_shape(x: &FlexTensor) -> PlaneShape {
    let [b, c, h, w] = dims4(x);
    PlaneShape { b, c, h, w }
}

/// Runs `$f::<E>` for the f32 and f64 dtypes (the routing sends no other here).
macro_rules! float_only {
    ($dtype:expr, $f:ident ( $($arg:expr),* )) => {
        match $dtype {
            DType::F32 => $f::<f32>($($arg),*),
            DType::F64 => $f::<f64>($($arg),*),
            other => unreachable!("monoba's loss kernels are routed f32 and f64 only, got {other:?}"),
        }
    };
}

fn flex_sample<E: Element + burn::tensor::Element + bytemuck::Pod>(
    image: FlexTensor,
    grid: FlexTensor,
) -> FlexTensor {
    let s = bilinear_shape(&image, &grid);
    let [_, ho, wo, _] = dims4(&grid);
    let (img, g) = (values::<E>(&image), values::<E>(&grid));
    let out = with_wide_simd!(bilinear::sample(&img, &g, s));
    flex_tensor(out, vec![s.b, s.c, ho, wo])
}

fn flex_sample_image_grad<E: Element + burn::tensor::Element + bytemuck::Pod>(
    image: FlexTensor,
    grid: FlexTensor,
    output_grad: FlexTensor,
) -> FlexTensor {
    let s = bilinear_shape(&image, &grid);
    let len = s.b * s.c * s.h * s.w;
    let (grid, og) = (values::<E>(&grid), values::<E>(&output_grad));
    let g = with_wide_simd!(bilinear::image_grad(len, &grid, &og, s));
    flex_tensor(g, dims4(&image).to_vec())
}

fn flex_sample_grid_grad<E: Element + burn::tensor::Element + bytemuck::Pod>(
    image: FlexTensor,
    grid: FlexTensor,
    output_grad: FlexTensor,
) -> FlexTensor {
    let s = bilinear_shape(&image, &grid);
    let (img, g, og) = (
        values::<E>(&image),
        values::<E>(&grid),
        values::<E>(&output_grad),
    );
    let g = with_wide_simd!(bilinear::grid_grad(&img, &g, &og, s));
    flex_tensor(g, dims4(&grid).to_vec())
}

fn flex_photometric<E: Element + burn::tensor::Element + bytemuck::Pod>(
    x: FlexTensor,
    y: FlexTensor,
    ssim_weight: f64,
) -> FlexTensor {
    let s = plane_shape(&x);
    let (xv, yv) = (values::<E>(&x), values::<E>(&y));
    let cost = with_wide_simd!(photometric::cost(&xv, &yv, s, ssim_weight));
    flex_tensor(cost, vec![s.b, 1, s.h, s.w])
}

fn flex_photometric_grad<E: Element + burn::tensor::Element + bytemuck::Pod>(
    x: FlexTensor,
    y: FlexTensor,
    output_grad: FlexTensor,
    ssim_weight: f64,
) -> FlexTensor {
    let s = plane_shape(&x);
    let (xv, yv, og) = (values::<E>(&x), values::<E>(&y), values::<E>(&output_grad));
    let g = with_wide_simd!(photometric::x_grad(&xv, &yv, &og, s, ssim_weight));
    flex_tensor(g, dims4(&x).to_vec())
}

/// The host values of a warp's inputs (`values` borrows or copies each tensor).
struct WarpValues<'a, E: Clone> {
    depth: Cow<'a, [E]>,
    transform: Cow<'a, [E]>,
    intrinsics: Cow<'a, [E]>,
    inv_intrinsics: Cow<'a, [E]>,
    pixel_grid: Cow<'a, [E]>,
    b: usize,
    source: [usize; 2],
}

impl<'a, E: Element + burn::tensor::Element + bytemuck::Pod> WarpValues<'a, E> {
    fn new(t: [&'a FlexTensor; 5], source: [usize; 2]) -> Self {
        WarpValues {
            depth: values::<E>(t[0]),
            transform: values::<E>(t[1]),
            intrinsics: values::<E>(t[2]),
            inv_intrinsics: values::<E>(t[3]),
            pixel_grid: values::<E>(t[4]),
            b: dims4(t[0])[0],
            source,
        }
    }

    fn inputs(&self) -> WarpInputs<'_, E> {
        WarpInputs {
            depth: &self.depth,
            source_from_target: &self.transform,
            intrinsics: &self.intrinsics,
            inv_intrinsics: &self.inv_intrinsics,
            pixel_grid: &self.pixel_grid,
            b: self.b,
            source: self.source,
        }
    }
}

/// Which of the warp's forward outputs [`flex_warp`] computes.
#[derive(Clone, Copy)]
enum WarpForward {
    Grid,
    Z,
    Valid,
}

fn flex_warp<E: Element + burn::tensor::Element + bytemuck::Pod>(
    t: [FlexTensor; 5],
    source: [usize; 2],
    what: WarpForward,
) -> FlexTensor {
    let [b, _, h, w] = dims4(&t[0]);
    let v = WarpValues::<E>::new([&t[0], &t[1], &t[2], &t[3], &t[4]], source);
    match what {
        WarpForward::Grid => flex_tensor(warp::grid(v.inputs()), vec![b, h, w, 2]),
        WarpForward::Z => flex_tensor(warp::z(v.inputs()), vec![b, 1, h * w]),
        WarpForward::Valid => flex_tensor(warp::valid(v.inputs()), vec![b, 1, h, w]),
    }
}

fn flex_warp_grad<E: Element + burn::tensor::Element + bytemuck::Pod>(
    t: [FlexTensor; 5],
    source: [usize; 2],
    output: WarpOutput,
    output_grad: FlexTensor,
    transform: bool,
) -> FlexTensor {
    let v = WarpValues::<E>::new([&t[0], &t[1], &t[2], &t[3], &t[4]], source);
    let g = warp::grad(v.inputs(), output, &values::<E>(&output_grad), transform);
    if transform {
        flex_tensor(g, t[1].layout().shape().to_vec())
    } else {
        flex_tensor(g, dims4(&t[0]).to_vec())
    }
}

impl LossKernels for Flex {
    fn monoba_warp_grid(
        depth: FlexTensor,
        source_from_target: FlexTensor,
        intrinsics: FlexTensor,
        inv_intrinsics: FlexTensor,
        pixel_grid: FlexTensor,
        source: [usize; 2],
    ) -> FlexTensor {
        let t = [
            depth,
            source_from_target,
            intrinsics,
            inv_intrinsics,
            pixel_grid,
        ];
        float_only!(t[0].dtype(), flex_warp(t, source, WarpForward::Grid))
    }

    fn monoba_warp_z(
        depth: FlexTensor,
        source_from_target: FlexTensor,
        intrinsics: FlexTensor,
        inv_intrinsics: FlexTensor,
        pixel_grid: FlexTensor,
        source: [usize; 2],
    ) -> FlexTensor {
        let t = [
            depth,
            source_from_target,
            intrinsics,
            inv_intrinsics,
            pixel_grid,
        ];
        float_only!(t[0].dtype(), flex_warp(t, source, WarpForward::Z))
    }

    fn monoba_warp_valid(
        depth: FlexTensor,
        source_from_target: FlexTensor,
        intrinsics: FlexTensor,
        inv_intrinsics: FlexTensor,
        pixel_grid: FlexTensor,
        source: [usize; 2],
    ) -> FlexTensor {
        let t = [
            depth,
            source_from_target,
            intrinsics,
            inv_intrinsics,
            pixel_grid,
        ];
        float_only!(t[0].dtype(), flex_warp(t, source, WarpForward::Valid))
    }

    fn monoba_warp_grad(
        depth: FlexTensor,
        source_from_target: FlexTensor,
        intrinsics: FlexTensor,
        inv_intrinsics: FlexTensor,
        pixel_grid: FlexTensor,
        source: [usize; 2],
        output: WarpOutput,
        output_grad: FlexTensor,
        transform: bool,
    ) -> FlexTensor {
        let t = [
            depth,
            source_from_target,
            intrinsics,
            inv_intrinsics,
            pixel_grid,
        ];
        float_only!(
            t[0].dtype(),
            flex_warp_grad(t, source, output, output_grad, transform)
        )
    }

    fn monoba_sample_bilinear(image: FlexTensor, grid: FlexTensor) -> FlexTensor {
        float_only!(image.dtype(), flex_sample(image, grid))
    }

    fn monoba_sample_bilinear_image_grad(
        image: FlexTensor,
        grid: FlexTensor,
        output_grad: FlexTensor,
    ) -> FlexTensor {
        float_only!(
            image.dtype(),
            flex_sample_image_grad(image, grid, output_grad)
        )
    }

    fn monoba_sample_bilinear_grid_grad(
        image: FlexTensor,
        grid: FlexTensor,
        output_grad: FlexTensor,
    ) -> FlexTensor {
        float_only!(
            image.dtype(),
            flex_sample_grid_grad(image, grid, output_grad)
        )
    }

    fn monoba_photometric(x: FlexTensor, y: FlexTensor, ssim_weight: f64) -> FlexTensor {
        float_only!(x.dtype(), flex_photometric(x, y, ssim_weight))
    }

    fn monoba_photometric_grad(
        x: FlexTensor,
        y: FlexTensor,
        output_grad: FlexTensor,
        ssim_weight: f64,
    ) -> FlexTensor {
        float_only!(
            x.dtype(),
            flex_photometric_grad(x, y, output_grad, ssim_weight)
        )
    }
}

// ---------------------------------------------------------------------------------------
// Autodiff: one node per op, its backward through the inner backend's gradient kernels.
// ---------------------------------------------------------------------------------------

/// Bilinear sampling's backward step: parents the image and the grid.
#[derive(Debug)]
struct SampleBackward;

impl<B: Backend + LossKernels> Backward<B, 2> for SampleBackward {
    type State = (NodeId, NodeId);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let (image_state, grid_state) = ops.state;
        let image = checkpointer.retrieve_node_output::<FloatTensor<B>>(image_state);
        let grid = checkpointer.retrieve_node_output::<FloatTensor<B>>(grid_state);
        let [node_image, node_grid] = ops.parents;
        if let Some(node) = node_grid {
            let g = B::monoba_sample_bilinear_grid_grad(image.clone(), grid.clone(), grad.clone());
            grads.register::<B>(node.id, g);
        }
        if let Some(node) = node_image {
            grads.register::<B>(
                node.id,
                B::monoba_sample_bilinear_image_grad(image, grid, grad),
            );
        }
    }
}

/// The photometric cost's backward step: parents the two images.
#[derive(Debug)]
struct PhotometricBackward;

impl<B: Backend + LossKernels> Backward<B, 2> for PhotometricBackward {
    type State = (NodeId, NodeId, f64);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let (x_state, y_state, ssim_weight) = ops.state;
        let x = checkpointer.retrieve_node_output::<FloatTensor<B>>(x_state);
        let y = checkpointer.retrieve_node_output::<FloatTensor<B>>(y_state);
        let [node_x, node_y] = ops.parents;
        if let Some(node) = node_y {
            let g = B::monoba_photometric_grad(y.clone(), x.clone(), grad.clone(), ssim_weight);
            grads.register::<B>(node.id, g);
        }
        if let Some(node) = node_x {
            grads.register::<B>(node.id, B::monoba_photometric_grad(x, y, grad, ssim_weight));
        }
    }
}

/// A warp output's backward step: parents the depth and the transform; the intrinsics,
/// their inverse and the pixel grid are constants (the routing guarantees it), kept in the
/// state.
#[derive(Debug)]
struct WarpBackward;

impl<B: Backend + LossKernels> Backward<B, 2> for WarpBackward {
    type State = (NodeId, NodeId, [FloatTensor<B>; 3], [usize; 2], WarpOutput);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let (depth_state, transform_state, [k, k_inv, pixels], source, output) = ops.state;
        let depth = checkpointer.retrieve_node_output::<FloatTensor<B>>(depth_state);
        let transform = checkpointer.retrieve_node_output::<FloatTensor<B>>(transform_state);
        let [node_depth, node_transform] = ops.parents;
        let run = |transform_grad: bool| {
            B::monoba_warp_grad(
                depth.clone(),
                transform.clone(),
                k.clone(),
                k_inv.clone(),
                pixels.clone(),
                source,
                output,
                grad.clone(),
                transform_grad,
            )
        };
        if let Some(node) = node_transform {
            grads.register::<B>(node.id, run(true));
        }
        if let Some(node) = node_depth {
            grads.register::<B>(node.id, run(false));
        }
    }
}

/// Records one warp output on the autodiff graph.
fn tracked_warp<B: Backend + LossKernels, C: CheckpointStrategy>(
    depth: FloatTensor<Autodiff<B, C>>,
    transform: FloatTensor<Autodiff<B, C>>,
    constants: [FloatTensor<Autodiff<B, C>>; 3],
    source: [usize; 2],
    output: WarpOutput,
) -> FloatTensor<Autodiff<B, C>> {
    let [k, k_inv, pixels] = constants.map(|t| t.into_primitive());
    let forward = |d: FloatTensor<B>, t: FloatTensor<B>, c: [FloatTensor<B>; 3]| {
        let [k, k_inv, pixels] = c;
        match output {
            WarpOutput::Grid => B::monoba_warp_grid(d, t, k, k_inv, pixels, source),
            WarpOutput::Z => B::monoba_warp_z(d, t, k, k_inv, pixels, source),
        }
    };
    match WarpBackward
        .prepare::<C>([depth.node(), transform.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(mut prep) => {
            let depth_state = prep.checkpoint(&depth);
            let transform_state = prep.checkpoint(&transform);
            let constants = [k, k_inv, pixels];
            let out = forward(
                depth.into_primitive(),
                transform.into_primitive(),
                constants.clone(),
            );
            prep.finish(
                (depth_state, transform_state, constants, source, output),
                out,
            )
        }
        OpsKind::UnTracked(prep) => prep.finish(forward(
            depth.into_primitive(),
            transform.into_primitive(),
            [k, k_inv, pixels],
        )),
    }
}

impl<B: Backend + LossKernels, C: CheckpointStrategy> LossKernels for Autodiff<B, C> {
    fn monoba_warp_grid(
        depth: FloatTensor<Self>,
        source_from_target: FloatTensor<Self>,
        intrinsics: FloatTensor<Self>,
        inv_intrinsics: FloatTensor<Self>,
        pixel_grid: FloatTensor<Self>,
        source: [usize; 2],
    ) -> FloatTensor<Self> {
        let constants = [intrinsics, inv_intrinsics, pixel_grid];
        tracked_warp::<B, C>(
            depth,
            source_from_target,
            constants,
            source,
            WarpOutput::Grid,
        )
    }

    fn monoba_warp_z(
        depth: FloatTensor<Self>,
        source_from_target: FloatTensor<Self>,
        intrinsics: FloatTensor<Self>,
        inv_intrinsics: FloatTensor<Self>,
        pixel_grid: FloatTensor<Self>,
        source: [usize; 2],
    ) -> FloatTensor<Self> {
        let constants = [intrinsics, inv_intrinsics, pixel_grid];
        tracked_warp::<B, C>(depth, source_from_target, constants, source, WarpOutput::Z)
    }

    fn monoba_warp_valid(
        depth: FloatTensor<Self>,
        source_from_target: FloatTensor<Self>,
        intrinsics: FloatTensor<Self>,
        inv_intrinsics: FloatTensor<Self>,
        pixel_grid: FloatTensor<Self>,
        source: [usize; 2],
    ) -> FloatTensor<Self> {
        Self::from_inner(B::monoba_warp_valid(
            depth.into_primitive(),
            source_from_target.into_primitive(),
            intrinsics.into_primitive(),
            inv_intrinsics.into_primitive(),
            pixel_grid.into_primitive(),
            source,
        ))
    }

    fn monoba_warp_grad(
        depth: FloatTensor<Self>,
        source_from_target: FloatTensor<Self>,
        intrinsics: FloatTensor<Self>,
        inv_intrinsics: FloatTensor<Self>,
        pixel_grid: FloatTensor<Self>,
        source: [usize; 2],
        output: WarpOutput,
        output_grad: FloatTensor<Self>,
        transform: bool,
    ) -> FloatTensor<Self> {
        Self::from_inner(B::monoba_warp_grad(
            depth.into_primitive(),
            source_from_target.into_primitive(),
            intrinsics.into_primitive(),
            inv_intrinsics.into_primitive(),
            pixel_grid.into_primitive(),
            source,
            output,
            output_grad.into_primitive(),
            transform,
        ))
    }

    fn monoba_sample_bilinear(
        image: FloatTensor<Self>,
        grid: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        match SampleBackward
            .prepare::<C>([image.node(), grid.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let image_state = prep.checkpoint(&image);
                let grid_state = prep.checkpoint(&grid);
                let out = B::monoba_sample_bilinear(image.into_primitive(), grid.into_primitive());
                prep.finish((image_state, grid_state), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::monoba_sample_bilinear(
                image.into_primitive(),
                grid.into_primitive(),
            )),
        }
    }

    fn monoba_photometric(
        x: FloatTensor<Self>,
        y: FloatTensor<Self>,
        ssim_weight: f64,
    ) -> FloatTensor<Self> {
        match PhotometricBackward
            .prepare::<C>([x.node(), y.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let y_state = prep.checkpoint(&y);
                let out =
                    B::monoba_photometric(x.into_primitive(), y.into_primitive(), ssim_weight);
                prep.finish((x_state, y_state, ssim_weight), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::monoba_photometric(
                x.into_primitive(),
                y.into_primitive(),
                ssim_weight,
            )),
        }
    }

    // The gradients are computed, not differentiated again: second-order gradients of these
    // ops are not tracked (the objective needs first order only).
    fn monoba_sample_bilinear_image_grad(
        image: FloatTensor<Self>,
        grid: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        Self::from_inner(B::monoba_sample_bilinear_image_grad(
            image.into_primitive(),
            grid.into_primitive(),
            output_grad.into_primitive(),
        ))
    }

    fn monoba_sample_bilinear_grid_grad(
        image: FloatTensor<Self>,
        grid: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        Self::from_inner(B::monoba_sample_bilinear_grid_grad(
            image.into_primitive(),
            grid.into_primitive(),
            output_grad.into_primitive(),
        ))
    }

    fn monoba_photometric_grad(
        x: FloatTensor<Self>,
        y: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
        ssim_weight: f64,
    ) -> FloatTensor<Self> {
        Self::from_inner(B::monoba_photometric_grad(
            x.into_primitive(),
            y.into_primitive(),
            output_grad.into_primitive(),
            ssim_weight,
        ))
    }
}
