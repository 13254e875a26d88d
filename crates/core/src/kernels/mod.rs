//! monoba's own CPU kernels: the convolutions the networks call ([`conv2d`],
//! [`conv_transpose2d`]) and the objective's two hot ops ([`loss_ops::sample_bilinear`],
//! [`loss_ops::photometric_cost`], reached through `geometry::sample_bilinear` and
//! `losses::photometric_cost`).
//!
//! On the Flex device (plain or autodiff) they run monoba's kernels: band-wise im2col +
//! GEMM (the `gemm` crate) for the convolutions' forward pass and both gradients, with the
//! autodiff backward written here (burn's generic backward computes the weight gradient as a
//! convolution with the output gradient as its kernel, which on Flex is one skinny GEMM per
//! input channel); one pass per plane for sampling and the SSIM + L1 cost, each a single
//! autodiff node instead of a chain of tracked ops. On every other device, and for grouped or
//! dilated convolutions, they are burn's ops, which also serve as the reference in the tests.
//!
//! The routing is burn's backend-extension mechanism: [`ConvKernels`] and [`LossKernels`]
//! are implemented for `Flex` (the kernels) and for `Autodiff<B>` (forward on `B`, backward
//! through `B`'s gradient kernels); `#[backend_extension]` generates the `Dispatch` glue that
//! picks between them at run time. `MONOBA_CONV=burn` and `MONOBA_LOSS_KERNELS=burn` (or
//! [`set_conv_path`], [`set_loss_path`]) select burn's ops instead, for comparisons.

/// Evaluates `$e` compiled for AVX2 + FMA when the CPU has them (chosen at run time, as the
/// GEMMs are), else for baseline x86-64; the kernels it calls are `#[inline(always)]` so they
/// are compiled into it. Their per-pixel loops are independent, so the wider vectors change no
/// result: no sum is reordered and no multiply-add is fused.
macro_rules! with_wide_simd {
    ($e:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2,fma")]
            unsafe fn wide<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU has AVX2 and FMA (checked just above).
                unsafe { wide(|| $e) }
            } else {
                $e
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $e
        }
    }};
}

pub mod bilinear;
pub mod conv;
pub mod direct;
pub mod loss_ops;
pub mod memory;
pub mod photometric;
pub mod warp;
pub mod winograd;

pub use loss_ops::LossKernels;

use std::borrow::Cow;
use std::sync::atomic::{AtomicU8, Ordering};

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::NodeId;
use burn::backend::flex::FlexTensor;
use burn::backend::ops::ModuleOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::TensorMetadata;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::{DType, Device, Tensor, TensorData};

use conv::{ConvGeometry, Element};

/// A convolution as [`burn::tensor::module::conv2d`] computes it (`x [N, C_in, H, W]`,
/// `weight [C_out, C_in / groups, kh, kw]`), on monoba's kernels where they apply.
pub fn conv2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    options: ConvOptions<2>,
) -> Tensor<4> {
    if !runs_own_kernels(&x.device(), options.dilation, options.groups) {
        return burn::tensor::module::conv2d(x, weight, bias, options);
    }
    let out = match bias {
        Some(b) => <Dispatch as ConvKernels>::monoba_conv2d_with_bias(
            x.into_dispatch(),
            weight.into_dispatch(),
            b.into_dispatch(),
            options,
        ),
        None => <Dispatch as ConvKernels>::monoba_conv2d(
            x.into_dispatch(),
            weight.into_dispatch(),
            options,
        ),
    };
    Tensor::from_dispatch(out)
}

/// A transposed convolution as [`burn::tensor::module::conv_transpose2d`] computes it
/// (`weight [C_in, C_out / groups, kh, kw]`), on monoba's kernels where they apply.
pub fn conv_transpose2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    options: ConvTransposeOptions<2>,
) -> Tensor<4> {
    if !runs_own_kernels(&x.device(), options.dilation, options.groups) {
        return burn::tensor::module::conv_transpose2d(x, weight, bias, options);
    }
    let out = match bias {
        Some(b) => <Dispatch as ConvKernels>::monoba_conv_transpose2d_with_bias(
            x.into_dispatch(),
            weight.into_dispatch(),
            b.into_dispatch(),
            options,
        ),
        None => <Dispatch as ConvKernels>::monoba_conv_transpose2d(
            x.into_dispatch(),
            weight.into_dispatch(),
            options,
        ),
    };
    Tensor::from_dispatch(out)
}

/// The widest SIMD the `gemm` kernels pick on this CPU at run time: `"avx512f"`,
/// `"avx2+fma"` or `"baseline"` (also non-x86 CPUs: their own kernels).
pub fn simd_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512f";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "avx2+fma";
        }
    }
    "baseline"
}

/// Which implementation of an op family runs on the Flex device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelPath {
    /// monoba's kernels (the default).
    Own,
    /// burn's ops, as before monoba had its own: for benchmarks and comparisons.
    Burn,
}

/// One process-wide [`KernelPath`] setting, read from `env` on first use.
struct PathSetting {
    state: AtomicU8,
    env: &'static str,
}

const UNSET: u8 = 0;
const OWN: u8 = 1;
const BURN: u8 = 2;

impl PathSetting {
    const fn new(env: &'static str) -> Self {
        PathSetting {
            state: AtomicU8::new(UNSET),
            env,
        }
    }

    fn set(&self, path: KernelPath) {
        let v = if path == KernelPath::Burn { BURN } else { OWN };
        self.state.store(v, Ordering::Relaxed);
    }

    fn get(&self) -> KernelPath {
        match self.state.load(Ordering::Relaxed) {
            OWN => KernelPath::Own,
            BURN => KernelPath::Burn,
            _ => {
                let path = match std::env::var(self.env).as_deref() {
                    Ok("burn") => KernelPath::Burn,
                    _ => KernelPath::Own,
                };
                self.set(path);
                path
            }
        }
    }
}

const SWITCH_ON: u8 = 1;
const SWITCH_OFF: u8 = 2;

/// One process-wide on/off switch of a kernel variant, on unless `env=0` at first use or
/// [`Switch::set`] says otherwise (benchmarks and tests compare a kernel with its fallback).
pub(crate) struct Switch {
    state: AtomicU8,
    env: &'static str,
}

impl Switch {
    pub(crate) const fn new(env: &'static str) -> Self {
        Switch {
            state: AtomicU8::new(UNSET),
            env,
        }
    }

    pub(crate) fn set(&self, on: bool) {
        self.state
            .store(if on { SWITCH_ON } else { SWITCH_OFF }, Ordering::Relaxed);
    }

    pub(crate) fn is_on(&self) -> bool {
        match self.state.load(Ordering::Relaxed) {
            SWITCH_ON => true,
            SWITCH_OFF => false,
            _ => {
                let on = std::env::var(self.env).map_or(true, |v| v != "0");
                self.set(on);
                on
            }
        }
    }
}

static CONV_PATH: PathSetting = PathSetting::new("MONOBA_CONV");
static LOSS_PATH: PathSetting = PathSetting::new("MONOBA_LOSS_KERNELS");

/// Sets the convolution path for the whole process (benchmarks compare the two).
pub fn set_conv_path(path: KernelPath) {
    CONV_PATH.set(path);
}

/// The convolution path: as set by [`set_conv_path`], else `MONOBA_CONV=burn` in the
/// environment selects burn's ops, else monoba's.
pub fn conv_path() -> KernelPath {
    CONV_PATH.get()
}

/// Sets the path of the loss ops (bilinear sampling, the photometric cost) for the whole
/// process.
pub fn set_loss_path(path: KernelPath) {
    LOSS_PATH.set(path);
}

/// The loss ops' path: as set by [`set_loss_path`], else `MONOBA_LOSS_KERNELS=burn` selects
/// burn's ops, else monoba's.
pub fn loss_path() -> KernelPath {
    LOSS_PATH.get()
}

/// Whether a convolution on `device` runs monoba's kernels: the Flex device, groups 1,
/// dilation 1, unless [`conv_path`] says burn's.
fn runs_own_kernels(device: &Device, dilation: [usize; 2], groups: usize) -> bool {
    device.clone().without_autodiff() == Device::flex()
        && dilation == [1, 1]
        && groups == 1
        && conv_path() == KernelPath::Own
}

/// `[N, C, H, W]` summed to `[C]` with burn's ops.
fn sum_to_channels<B: Backend>(t: FloatTensor<B>) -> FloatTensor<B> {
    let channels = t.shape()[1];
    B::float_reshape(B::float_sum_dims(t, &[0, 2, 3]), [channels].into())
}

/// The convolutions monoba computes itself, with burn's ops as the default body.
#[backend_extension(Flex, Autodiff)]
pub trait ConvKernels: Backend {
    /// Convolution forward.
    fn monoba_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d(x, weight, None, options)
    }

    /// Convolution forward with the bias (`[C_out]`) added in the same pass: one op, where a
    /// separate broadcast add would read and write the whole output again.
    fn monoba_conv2d_with_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d(x, weight, Some(bias), options)
    }

    /// Convolution gradient in its input.
    fn monoba_conv2d_x_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d_x_backward(x, weight, output_grad, options)
    }

    /// Convolution gradient in its weight.
    fn monoba_conv2d_weight_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d_weight_backward(x, weight, output_grad, options)
    }

    /// Transposed convolution forward.
    fn monoba_conv_transpose2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv_transpose2d(x, weight, None, options)
    }

    /// Transposed convolution forward with the bias (`[C_out]`) added in the same pass.
    fn monoba_conv_transpose2d_with_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv_transpose2d(x, weight, Some(bias), options)
    }

    /// Either convolution's gradient in its bias: the output gradient `[N, C, H, W]` summed
    /// to `[C]`.
    fn monoba_conv_bias_backward(output_grad: FloatTensor<Self>) -> FloatTensor<Self> {
        sum_to_channels::<Self>(output_grad)
    }

    /// Transposed convolution gradient in its input.
    fn monoba_conv_transpose2d_x_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        let _ = x;
        Self::conv_transpose2d_x_backward(weight, output_grad, options)
    }

    /// Transposed convolution gradient in its weight.
    fn monoba_conv_transpose2d_weight_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv_transpose2d_weight_backward(x, weight, output_grad, options)
    }
}

// ---------------------------------------------------------------------------------------
// Flex: the kernels.
// ---------------------------------------------------------------------------------------

/// A Flex tensor's values as a dense slice of `E` (a copy only when it is not dense).
fn values<E: Element + burn::tensor::Element + bytemuck::Pod>(t: &FlexTensor) -> Cow<'_, [E]> {
    match t.as_slice::<E>() {
        Some(slice) => Cow::Borrowed(slice),
        None => Cow::Owned(
            t.to_contiguous()
                .as_slice::<E>()
                .expect("contiguous")
                .to_vec(),
        ),
    }
}

fn flex_tensor<E: burn::tensor::Element>(data: Vec<E>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, shape))
}

fn dims4(t: &FlexTensor) -> [usize; 4] {
    let s = t.layout().shape();
    [s[0], s[1], s[2], s[3]]
}

/// Runs `f` on f32 or f64 values; any other dtype takes burn's op (`fallback`).
macro_rules! by_dtype {
    ($dtype:expr, $f:ident ( $($arg:expr),* ), $fallback:expr) => {
        match $dtype {
            DType::F32 => $f::<f32>($($arg),*),
            DType::F64 => $f::<f64>($($arg),*),
            _ => $fallback,
        }
    };
}

fn conv_geometry(x: &FlexTensor, weight: &FlexTensor, options: &ConvOptions<2>) -> ConvGeometry {
    let [_, cin, h, w] = dims4(x);
    let [cout, wcin, kh, kw] = dims4(weight);
    assert_eq!(
        cin, wcin,
        "conv2d: input has {cin} channels, the weight {wcin}"
    );
    ConvGeometry::convolution(
        [cin, cout],
        [kh, kw],
        options.stride,
        options.padding,
        [h, w],
    )
}

fn transposed_geometry(
    x: &FlexTensor,
    weight: &FlexTensor,
    options: &ConvTransposeOptions<2>,
) -> ConvGeometry {
    let [_, cin, h, w] = dims4(x);
    let [wcin, cout, kh, kw] = dims4(weight);
    assert_eq!(
        cin, wcin,
        "conv_transpose2d: input has {cin} channels, the weight {wcin}"
    );
    ConvGeometry::transposed(
        [cin, cout],
        [kh, kw],
        options.stride,
        options.padding,
        options.padding_out,
        [h, w],
    )
}

fn flex_conv2d<E: Element + burn::tensor::Element + bytemuck::Pod>(
    x: FlexTensor,
    weight: FlexTensor,
    bias: Option<FlexTensor>,
    options: ConvOptions<2>,
) -> FlexTensor {
    let g = conv_geometry(&x, &weight, &options);
    let n = dims4(&x)[0];
    let bias = bias.as_ref().map(|b| values::<E>(b));
    check_bias(bias.as_deref(), g.channels_out);
    let y = conv::conv2d(
        &g,
        n,
        &values::<E>(&x),
        &values::<E>(&weight),
        bias.as_deref(),
    );
    flex_tensor(y, vec![n, g.channels_out, g.output[0], g.output[1]])
}

/// A bias has one value per output channel.
fn check_bias<E>(bias: Option<&[E]>, channels: usize) {
    if let Some(b) = bias {
        assert_eq!(
            b.len(),
            channels,
            "convolution: bias of {} values for {channels} output channels",
            b.len()
        );
    }
}

fn flex_bias_backward<E: Element + burn::tensor::Element + bytemuck::Pod>(
    output_grad: FlexTensor,
) -> FlexTensor {
    let [n, c, _, _] = dims4(&output_grad);
    flex_tensor(conv::bias_grad(&values::<E>(&output_grad), n, c), vec![c])
}

fn flex_conv2d_x_backward<E: Element + burn::tensor::Element + bytemuck::Pod>(
    x: FlexTensor,
    weight: FlexTensor,
    output_grad: FlexTensor,
    options: ConvOptions<2>,
) -> FlexTensor {
    let g = conv_geometry(&x, &weight, &options);
    let n = dims4(&x)[0];
    let dx = conv::conv2d_input_grad(&g, n, &values::<E>(&output_grad), &values::<E>(&weight));
    flex_tensor(dx, vec![n, g.channels_in, g.input[0], g.input[1]])
}

fn flex_conv2d_weight_backward<E: Element + burn::tensor::Element + bytemuck::Pod>(
    x: FlexTensor,
    weight: FlexTensor,
    output_grad: FlexTensor,
    options: ConvOptions<2>,
) -> FlexTensor {
    let g = conv_geometry(&x, &weight, &options);
    let n = dims4(&x)[0];
    let dw = conv::conv2d_weight_grad(&g, n, &values::<E>(&x), &values::<E>(&output_grad));
    flex_tensor(dw, dims4(&weight).to_vec())
}

fn flex_conv_transpose2d<E: Element + burn::tensor::Element + bytemuck::Pod>(
    x: FlexTensor,
    weight: FlexTensor,
    bias: Option<FlexTensor>,
    options: ConvTransposeOptions<2>,
) -> FlexTensor {
    let g = transposed_geometry(&x, &weight, &options);
    let n = dims4(&x)[0];
    let bias = bias.as_ref().map(|b| values::<E>(b));
    // The transposed convolution's output channels are its geometry's input plane's.
    check_bias(bias.as_deref(), g.channels_in);
    let y = conv::conv_transpose2d(
        &g,
        n,
        &values::<E>(&x),
        &values::<E>(&weight),
        bias.as_deref(),
    );
    flex_tensor(y, vec![n, g.channels_in, g.input[0], g.input[1]])
}

fn flex_conv_transpose2d_x_backward<E: Element + burn::tensor::Element + bytemuck::Pod>(
    x: FlexTensor,
    weight: FlexTensor,
    output_grad: FlexTensor,
    options: ConvTransposeOptions<2>,
) -> FlexTensor {
    let g = transposed_geometry(&x, &weight, &options);
    let n = dims4(&x)[0];
    let dx =
        conv::conv_transpose2d_input_grad(&g, n, &values::<E>(&output_grad), &values::<E>(&weight));
    flex_tensor(dx, dims4(&x).to_vec())
}

fn flex_conv_transpose2d_weight_backward<E: Element + burn::tensor::Element + bytemuck::Pod>(
    x: FlexTensor,
    weight: FlexTensor,
    output_grad: FlexTensor,
    options: ConvTransposeOptions<2>,
) -> FlexTensor {
    let g = transposed_geometry(&x, &weight, &options);
    let n = dims4(&x)[0];
    let dw =
        conv::conv_transpose2d_weight_grad(&g, n, &values::<E>(&x), &values::<E>(&output_grad));
    flex_tensor(dw, dims4(&weight).to_vec())
}

impl ConvKernels for Flex {
    fn monoba_conv2d(x: FlexTensor, weight: FlexTensor, options: ConvOptions<2>) -> FlexTensor {
        by_dtype!(
            x.dtype(),
            flex_conv2d(x, weight, None, options),
            Flex::conv2d(x, weight, None, options)
        )
    }

    fn monoba_conv2d_with_bias(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        options: ConvOptions<2>,
    ) -> FlexTensor {
        by_dtype!(
            x.dtype(),
            flex_conv2d(x, weight, Some(bias), options),
            Flex::conv2d(x, weight, Some(bias), options)
        )
    }

    fn monoba_conv_bias_backward(output_grad: FlexTensor) -> FlexTensor {
        by_dtype!(
            output_grad.dtype(),
            flex_bias_backward(output_grad),
            sum_to_channels::<Flex>(output_grad)
        )
    }

    fn monoba_conv2d_x_backward(
        x: FlexTensor,
        weight: FlexTensor,
        output_grad: FlexTensor,
        options: ConvOptions<2>,
    ) -> FlexTensor {
        by_dtype!(
            x.dtype(),
            flex_conv2d_x_backward(x, weight, output_grad, options),
            Flex::conv2d_x_backward(x, weight, output_grad, options)
        )
    }

    fn monoba_conv2d_weight_backward(
        x: FlexTensor,
        weight: FlexTensor,
        output_grad: FlexTensor,
        options: ConvOptions<2>,
    ) -> FlexTensor {
        by_dtype!(
            x.dtype(),
            flex_conv2d_weight_backward(x, weight, output_grad, options),
            Flex::conv2d_weight_backward(x, weight, output_grad, options)
        )
    }

    fn monoba_conv_transpose2d(
        x: FlexTensor,
        weight: FlexTensor,
        options: ConvTransposeOptions<2>,
    ) -> FlexTensor {
        by_dtype!(
            x.dtype(),
            flex_conv_transpose2d(x, weight, None, options),
            Flex::conv_transpose2d(x, weight, None, options)
        )
    }

    fn monoba_conv_transpose2d_with_bias(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        options: ConvTransposeOptions<2>,
    ) -> FlexTensor {
        by_dtype!(
            x.dtype(),
            flex_conv_transpose2d(x, weight, Some(bias), options),
            Flex::conv_transpose2d(x, weight, Some(bias), options)
        )
    }

    fn monoba_conv_transpose2d_x_backward(
        x: FlexTensor,
        weight: FlexTensor,
        output_grad: FlexTensor,
        options: ConvTransposeOptions<2>,
    ) -> FlexTensor {
        by_dtype!(
            x.dtype(),
            flex_conv_transpose2d_x_backward(x, weight, output_grad, options),
            Flex::conv_transpose2d_x_backward(weight, output_grad, options)
        )
    }

    fn monoba_conv_transpose2d_weight_backward(
        x: FlexTensor,
        weight: FlexTensor,
        output_grad: FlexTensor,
        options: ConvTransposeOptions<2>,
    ) -> FlexTensor {
        by_dtype!(
            x.dtype(),
            flex_conv_transpose2d_weight_backward(x, weight, output_grad, options),
            Flex::conv_transpose2d_weight_backward(x, weight, output_grad, options)
        )
    }
}

// ---------------------------------------------------------------------------------------
// Autodiff: forward on the inner backend, backward through its gradient kernels.
// ---------------------------------------------------------------------------------------

/// Which of the two convolutions a backward step differentiates.
#[derive(Clone, Debug)]
enum Options {
    Conv(ConvOptions<2>),
    Transposed(ConvTransposeOptions<2>),
}

/// The gradients of either convolution in its input and its weight, registered for the
/// parents that are tracked.
fn conv_input_and_weight_grads<B: Backend + ConvKernels>(
    grads: &mut Gradients,
    checkpointer: &mut Checkpointer,
    grad: &FloatTensor<B>,
    (x_state, weight_state, options): (NodeId, NodeId, Options),
    [node_x, node_weight]: [Option<NodeId>; 2],
) {
    let x = checkpointer.retrieve_node_output::<FloatTensor<B>>(x_state);
    let weight = checkpointer.retrieve_node_output::<FloatTensor<B>>(weight_state);
    if let Some(id) = node_weight {
        let dw = match &options {
            Options::Conv(o) => {
                B::monoba_conv2d_weight_backward(x.clone(), weight.clone(), grad.clone(), o.clone())
            }
            Options::Transposed(o) => B::monoba_conv_transpose2d_weight_backward(
                x.clone(),
                weight.clone(),
                grad.clone(),
                o.clone(),
            ),
        };
        grads.register::<B>(id, dw);
    }
    if let Some(id) = node_x {
        let dx = match options {
            Options::Conv(o) => B::monoba_conv2d_x_backward(x, weight, grad.clone(), o),
            Options::Transposed(o) => {
                B::monoba_conv_transpose2d_x_backward(x, weight, grad.clone(), o)
            }
        };
        grads.register::<B>(id, dx);
    }
}

/// The backward step of either convolution without a bias: its parents are the input and
/// the weight.
#[derive(Debug)]
struct ConvBackward;

impl<B: Backend + ConvKernels> Backward<B, 2> for ConvBackward {
    type State = (NodeId, NodeId, Options);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let parents = ops.parents.map(|p| p.map(|node| node.id));
        conv_input_and_weight_grads::<B>(grads, checkpointer, &grad, ops.state, parents);
    }
}

/// The backward step of either convolution with a bias: its parents are the input, the
/// weight and the bias.
#[derive(Debug)]
struct ConvBiasBackward;

impl<B: Backend + ConvKernels> Backward<B, 3> for ConvBiasBackward {
    type State = (NodeId, NodeId, Options);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let [node_x, node_weight, node_bias] = ops.parents;
        if let Some(node) = node_bias {
            grads.register::<B>(node.id, B::monoba_conv_bias_backward(grad.clone()));
        }
        conv_input_and_weight_grads::<B>(
            grads,
            checkpointer,
            &grad,
            ops.state,
            [node_x.map(|n| n.id), node_weight.map(|n| n.id)],
        );
    }
}

/// Records one convolution on the autodiff graph: `forward` runs it on the inner backend.
fn tracked<B: Backend + ConvKernels, C: CheckpointStrategy>(
    x: FloatTensor<Autodiff<B, C>>,
    weight: FloatTensor<Autodiff<B, C>>,
    bias: Option<FloatTensor<Autodiff<B, C>>>,
    options: Options,
    forward: impl FnOnce(FloatTensor<B>, FloatTensor<B>, Option<FloatTensor<B>>) -> FloatTensor<B>,
) -> FloatTensor<Autodiff<B, C>> {
    let Some(bias) = bias else {
        return match ConvBackward
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let weight_state = prep.checkpoint(&weight);
                let out = forward(x.into_primitive(), weight.into_primitive(), None);
                prep.finish((x_state, weight_state, options), out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(forward(x.into_primitive(), weight.into_primitive(), None))
            }
        };
    };
    match ConvBiasBackward
        .prepare::<C>([x.node(), weight.node(), bias.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(mut prep) => {
            let x_state = prep.checkpoint(&x);
            let weight_state = prep.checkpoint(&weight);
            let out = forward(
                x.into_primitive(),
                weight.into_primitive(),
                Some(bias.into_primitive()),
            );
            prep.finish((x_state, weight_state, options), out)
        }
        OpsKind::UnTracked(prep) => prep.finish(forward(
            x.into_primitive(),
            weight.into_primitive(),
            Some(bias.into_primitive()),
        )),
    }
}

impl<B: Backend + ConvKernels, C: CheckpointStrategy> ConvKernels for Autodiff<B, C> {
    fn monoba_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        let o = options.clone();
        tracked::<B, C>(x, weight, None, Options::Conv(options), move |x, w, _| {
            B::monoba_conv2d(x, w, o)
        })
    }

    fn monoba_conv2d_with_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        let o = options.clone();
        tracked::<B, C>(
            x,
            weight,
            Some(bias),
            Options::Conv(options),
            move |x, w, b| B::monoba_conv2d_with_bias(x, w, b.expect("the bias is passed on"), o),
        )
    }

    fn monoba_conv_transpose2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        let o = options.clone();
        tracked::<B, C>(
            x,
            weight,
            None,
            Options::Transposed(options),
            move |x, w, _| B::monoba_conv_transpose2d(x, w, o),
        )
    }

    fn monoba_conv_transpose2d_with_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        let o = options.clone();
        tracked::<B, C>(
            x,
            weight,
            Some(bias),
            Options::Transposed(options),
            move |x, w, b| {
                B::monoba_conv_transpose2d_with_bias(x, w, b.expect("the bias is passed on"), o)
            },
        )
    }
}
