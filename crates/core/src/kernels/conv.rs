//! Convolution and transposed convolution, forward and both gradients, on plain slices.
//!
//! Convention: tensors are NCHW, row-major and dense; weights are `[C_out, C_in, kh, kw]` for a
//! convolution and `[C_in, C_out, kh, kw]` for a transposed one (burn's and PyTorch's layouts);
//! groups 1, dilation 1. Output pixel `(oy, ox)` reads input pixel
//! `(oy · stride + ky − pad, ox · stride + kx − pad)`, zero outside the image.
//!
//! Everything is three primitives over one [`ConvGeometry`] (a convolution from an "input"
//! plane to an "output" plane): `im2col` (gather the patches of a band of output rows),
//! `col2im` (scatter-add them back), and a GEMM. A transposed convolution is described by the
//! convolution it transposes, so its forward pass is that convolution's input gradient, its
//! input gradient that convolution's forward pass, and its weight gradient that convolution's
//! weight gradient with the roles of the two planes swapped.
//!
//! Why bands: the patch matrix of a whole 64x208 plane with 32 channels and a 7x7 kernel is
//! 83 MB; a band of output rows keeps it near the size of the caches whatever the layer.

use std::cell::RefCell;

use gemm::Parallelism;
use num_traits::Float;
use rayon::prelude::*;

use super::{direct, winograd};

/// The element types the kernels run on (`gemm` has kernels for both).
pub trait Element: Float + Send + Sync + std::fmt::Debug + 'static {
    /// This thread's spare buffers of this type (see [`Buffer`]).
    fn spare_buffers() -> &'static std::thread::LocalKey<RefCell<Vec<Vec<Self>>>>;

    /// Runs the forward convolution into `y` on the direct kernel ([`super::direct`]) and
    /// returns `true`, where that kernel exists for this type and CPU and suits `g`.
    fn direct_conv2d(
        _g: &ConvGeometry,
        _images: usize,
        _x: &[Self],
        _weight: &[Self],
        _bias: Option<&[Self]>,
        _y: &mut [Self],
    ) -> bool {
        false
    }
}

thread_local! {
    static SPARE_F32: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
    static SPARE_F64: RefCell<Vec<Vec<f64>>> = const { RefCell::new(Vec::new()) };
}

impl Element for f32 {
    fn spare_buffers() -> &'static std::thread::LocalKey<RefCell<Vec<Vec<f32>>>> {
        &SPARE_F32
    }

    fn direct_conv2d(
        g: &ConvGeometry,
        images: usize,
        x: &[f32],
        weight: &[f32],
        bias: Option<&[f32]>,
        y: &mut [f32],
    ) -> bool {
        match direct::chosen() {
            Some(isa) if direct::suits(g) => {
                direct::conv2d(isa, g, images, x, weight, bias, y);
                true
            }
            _ => false,
        }
    }
}
impl Element for f64 {
    fn spare_buffers() -> &'static std::thread::LocalKey<RefCell<Vec<Vec<f64>>>> {
        &SPARE_F64
    }
}

/// Spare buffers kept per thread: enough for the two a task holds at once, with room for a
/// task of another call stolen while a GEMM waits.
const SPARE_BUFFERS: usize = 4;

/// A scratch vector taken from this thread's spare buffers and given back when dropped, so
/// the patch matrices of successive bands and calls reuse memory instead of each allocating
/// (and the system zeroing) megabytes. Its contents are stale: every user overwrites what it
/// reads. The pool is borrowed only to take or give back, so a task stolen by this thread
/// while it waits inside a GEMM gets its own buffer.
pub(super) struct Buffer<E: Element>(Vec<E>);

impl<E: Element> Buffer<E> {
    pub(super) fn take() -> Self {
        Buffer(E::spare_buffers().with(|spare| spare.borrow_mut().pop().unwrap_or_default()))
    }
}

impl<E: Element> Drop for Buffer<E> {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.0);
        E::spare_buffers().with(|spare| {
            let mut spare = spare.borrow_mut();
            if spare.len() < SPARE_BUFFERS {
                spare.push(v);
            }
        });
    }
}

impl<E: Element> std::ops::Deref for Buffer<E> {
    type Target = Vec<E>;
    fn deref(&self) -> &Vec<E> {
        &self.0
    }
}

impl<E: Element> std::ops::DerefMut for Buffer<E> {
    fn deref_mut(&mut self) -> &mut Vec<E> {
        &mut self.0
    }
}

/// Target size of one band's patch matrix, in elements: about 1 MiB of f32, so the band
/// stays in a core's L2 cache while the GEMM reads it.
const BAND_ELEMENTS: usize = 1 << 18;

/// Fewest columns (output pixels) one GEMM should get: below this the GEMM's packing and
/// edge handling cost more than its arithmetic, so small planes are batched across images.
const MIN_COLUMNS: usize = 256;

/// One 2-D convolution from an input plane `[channels_in, input]` to an output plane
/// `[channels_out, output]`, per image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeometry {
    pub channels_in: usize,
    pub channels_out: usize,
    /// `[kh, kw]`.
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    /// Padding before the first row and column (the end padding only changes `output`).
    pub padding: [usize; 2],
    /// `[height, width]` of the input plane.
    pub input: [usize; 2],
    /// `[height, width]` of the output plane.
    pub output: [usize; 2],
}

impl ConvGeometry {
    /// A convolution's geometry, with its output size from the input size and the padding on
    /// both sides (`(H + pad_begin + pad_end − k) / stride + 1`).
    pub fn convolution(
        channels: [usize; 2],
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [(usize, usize); 2],
        input: [usize; 2],
    ) -> ConvGeometry {
        let out = |d: usize| {
            let padded = input[d] + padding[d].0 + padding[d].1;
            assert!(
                padded >= kernel[d] && stride[d] > 0,
                "convolution: kernel {kernel:?} larger than the padded input {input:?}"
            );
            (padded - kernel[d]) / stride[d] + 1
        };
        ConvGeometry {
            channels_in: channels[0],
            channels_out: channels[1],
            kernel,
            stride,
            padding: [padding[0].0, padding[1].0],
            input,
            output: [out(0), out(1)],
        }
    }

    /// The convolution that a transposed convolution `[channels_in → channels_out]` with
    /// this stride, padding and output padding transposes: its input plane is the transposed
    /// convolution's output (`(H − 1) · stride − 2 · pad + k + out_pad`), its output plane the
    /// transposed convolution's input.
    pub fn transposed(
        channels: [usize; 2],
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        padding_out: [usize; 2],
        input: [usize; 2],
    ) -> ConvGeometry {
        let size = |d: usize| {
            let full = (input[d] - 1) * stride[d] + kernel[d] + padding_out[d];
            assert!(
                full >= 2 * padding[d],
                "transposed convolution: padding {padding:?} larger than the output"
            );
            full - 2 * padding[d]
        };
        ConvGeometry {
            channels_in: channels[1],
            channels_out: channels[0],
            kernel,
            stride,
            padding,
            input: [size(0), size(1)],
            output: input,
        }
    }

    /// Rows of the patch matrix: `channels_in · kh · kw`.
    pub fn patch_len(&self) -> usize {
        self.channels_in * self.kernel[0] * self.kernel[1]
    }

    fn input_plane(&self) -> usize {
        self.channels_in * self.input[0] * self.input[1]
    }

    fn output_plane(&self) -> usize {
        self.channels_out * self.output[0] * self.output[1]
    }

    fn output_pixels(&self) -> usize {
        self.output[0] * self.output[1]
    }

    /// A 1x1, stride-1, unpadded convolution: the input plane is its own patch matrix.
    fn is_pointwise(&self) -> bool {
        self.kernel == [1, 1] && self.stride == [1, 1] && self.padding == [0, 0]
    }

    /// Valid output columns `[lo, hi)` for kernel column `kx`: those reading inside the input.
    fn valid_columns(&self, kx: usize) -> (usize, usize) {
        let (s, p, w) = (self.stride[1], self.padding[1], self.input[1]);
        let lo = if p > kx { (p - kx).div_ceil(s) } else { 0 };
        let hi = if w + p > kx {
            (w + p - kx).div_ceil(s)
        } else {
            0
        };
        (
            lo.min(self.output[1]),
            hi.min(self.output[1]).max(lo.min(self.output[1])),
        )
    }

    /// The input row read by output row `oy` at kernel row `ky`, if inside the image.
    fn input_row(&self, oy: usize, ky: usize) -> Option<usize> {
        let y = (oy * self.stride[0] + ky).checked_sub(self.padding[0])?;
        (y < self.input[0]).then_some(y)
    }
}

/// Parallelism inside each GEMM of a call cut into `tasks` parallel tasks: none when the tasks
/// alone keep every thread busy, else the whole pool.
pub(super) fn gemm_parallelism(tasks: usize) -> Parallelism {
    let threads = rayon::current_num_threads();
    if tasks >= threads || threads == 1 {
        Parallelism::None
    } else {
        Parallelism::Rayon(threads)
    }
}

/// How one call is cut into tasks: `group` consecutive images per task, and within a
/// one-image task, bands of `band_rows` output rows; `parallelism` inside each GEMM.
#[derive(Clone, Copy, Debug)]
struct Plan {
    group: usize,
    band_rows: usize,
    tasks: usize,
    parallelism: Parallelism,
}

impl Plan {
    fn new(g: &ConvGeometry, images: usize) -> Plan {
        let [oh, ow] = g.output;
        let pixels = g.output_pixels().max(1);
        let (group, band_rows) = if pixels >= MIN_COLUMNS {
            let by_cache = BAND_ELEMENTS / (g.patch_len() * ow).max(1);
            let by_width = MIN_COLUMNS.div_ceil(ow.max(1));
            let rows = if g.is_pointwise() {
                oh
            } else {
                by_cache.max(by_width)
            };
            (1, rows.clamp(1, oh.max(1)))
        } else {
            (
                MIN_COLUMNS.div_ceil(pixels).clamp(1, images.max(1)),
                oh.max(1),
            )
        };
        let tasks = images.div_ceil(group);
        Plan {
            group,
            band_rows,
            tasks,
            parallelism: gemm_parallelism(tasks),
        }
    }

    /// The blocks of one task of `images` images: `(oy0, rows)` bands of the whole group.
    fn bands(&self, g: &ConvGeometry, images: usize) -> Vec<(usize, usize)> {
        if images > 1 {
            return vec![(0, g.output[0])];
        }
        (0..g.output[0])
            .step_by(self.band_rows)
            .map(|oy0| (oy0, self.band_rows.min(g.output[0] - oy0)))
            .collect()
    }
}

/// Gathers the patches of output rows `[oy0, oy0 + rows)` of one image's input plane `x` into
/// `col` (row `(ci · kh + ky) · kw + kx` at `r · col_stride`, the band's pixels from column
/// `col_offset`).
fn im2col<E: Element>(
    g: &ConvGeometry,
    x: &[E],
    (oy0, rows): (usize, usize),
    col: &mut [E],
    col_stride: usize,
    col_offset: usize,
) {
    let [kh, kw] = g.kernel;
    let (ow, iw, ih) = (g.output[1], g.input[1], g.input[0]);
    let sx = g.stride[1];
    for ci in 0..g.channels_in {
        let plane = &x[ci * ih * iw..(ci + 1) * ih * iw];
        for ky in 0..kh {
            for kx in 0..kw {
                let r = (ci * kh + ky) * kw + kx;
                let start = r * col_stride + col_offset;
                let out = &mut col[start..start + rows * ow];
                let (lo, hi) = g.valid_columns(kx);
                for (j, oy) in (oy0..oy0 + rows).enumerate() {
                    let dst = &mut out[j * ow..(j + 1) * ow];
                    let Some(y) = g.input_row(oy, ky) else {
                        dst.fill(E::zero());
                        continue;
                    };
                    let src = &plane[y * iw..(y + 1) * iw];
                    dst[..lo].fill(E::zero());
                    dst[hi..].fill(E::zero());
                    // A column that reads only padding (a kernel wider than a tiny input).
                    if lo == hi {
                        continue;
                    }
                    let first = lo * sx + kx - g.padding[1];
                    if sx == 1 {
                        dst[lo..hi].copy_from_slice(&src[first..first + (hi - lo)]);
                    } else {
                        for (d, s) in dst[lo..hi].iter_mut().zip(src[first..].iter().step_by(sx)) {
                            *d = *s;
                        }
                    }
                }
            }
        }
    }
}

/// Adds the patches in `col` (as [`im2col`] lays them out) back onto one image's input plane
/// `x`: the adjoint of [`im2col`].
fn col2im<E: Element>(
    g: &ConvGeometry,
    col: &[E],
    col_stride: usize,
    col_offset: usize,
    (oy0, rows): (usize, usize),
    x: &mut [E],
) {
    let [kh, kw] = g.kernel;
    let (ow, iw, ih) = (g.output[1], g.input[1], g.input[0]);
    let sx = g.stride[1];
    for ci in 0..g.channels_in {
        let plane = &mut x[ci * ih * iw..(ci + 1) * ih * iw];
        for ky in 0..kh {
            for kx in 0..kw {
                let r = (ci * kh + ky) * kw + kx;
                let start = r * col_stride + col_offset;
                let src_rows = &col[start..start + rows * ow];
                let (lo, hi) = g.valid_columns(kx);
                if lo >= hi {
                    continue;
                }
                for (j, oy) in (oy0..oy0 + rows).enumerate() {
                    let Some(y) = g.input_row(oy, ky) else {
                        continue;
                    };
                    let src = &src_rows[j * ow + lo..j * ow + hi];
                    let dst = &mut plane[y * iw..(y + 1) * iw];
                    let first = lo * sx + kx - g.padding[1];
                    if sx == 1 {
                        for (d, s) in dst[first..first + (hi - lo)].iter_mut().zip(src) {
                            *d = *d + *s;
                        }
                    } else {
                        for (d, s) in dst[first..].iter_mut().step_by(sx).zip(src) {
                            *d = *d + *s;
                        }
                    }
                }
            }
        }
    }
}

/// A read-only matrix view: element `(i, j)` at `data[i · row_stride + j · col_stride]`.
#[derive(Clone, Copy)]
pub(super) struct View<'a, E> {
    data: &'a [E],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a, E> View<'a, E> {
    /// A dense row-major `rows x cols` matrix.
    fn dense(data: &'a [E], rows: usize, cols: usize) -> Self {
        View {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// Rows of `cols` elements, `row_stride` apart.
    pub(super) fn strided(data: &'a [E], rows: usize, cols: usize, row_stride: usize) -> Self {
        View {
            data,
            rows,
            cols,
            row_stride,
            col_stride: 1,
        }
    }

    /// The transpose (no copy).
    fn t(self) -> Self {
        View {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
        }
    }

    fn fits(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride
                < self.data.len()
    }
}

/// `dst = (accumulate ? dst : 0) + lhs · rhs`, `dst` dense row-major with row stride
/// `dst_stride` (bounds checked here, so the unsafe call below stays inside the slices).
pub(super) fn matmul<E: Element>(
    dst: &mut [E],
    dst_stride: usize,
    lhs: View<E>,
    rhs: View<E>,
    accumulate: bool,
    parallelism: Parallelism,
) {
    let (m, n) = (lhs.rows, rhs.cols);
    assert!(
        m == 0 || n == 0 || (m - 1) * dst_stride + n <= dst.len(),
        "matmul: destination too small"
    );
    // SAFETY: the destination's extent fits in `dst` (checked above), and `dst` is borrowed
    // mutably, so it aliases neither operand.
    unsafe {
        matmul_raw(
            dst.as_mut_ptr(),
            dst_stride,
            lhs,
            rhs,
            accumulate,
            parallelism,
        )
    }
}

/// [`matmul`] into a raw destination.
///
/// # Safety
/// `dst` must be valid for writes of the `lhs.rows x rhs.cols` matrix with row stride
/// `dst_stride`, and no other thread may read or write those elements meanwhile.
unsafe fn matmul_raw<E: Element>(
    dst: *mut E,
    dst_stride: usize,
    lhs: View<E>,
    rhs: View<E>,
    accumulate: bool,
    parallelism: Parallelism,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    assert_eq!(k, rhs.rows, "matmul: inner dimensions differ");
    assert!(
        lhs.fits() && rhs.fits(),
        "matmul: operand outside its slice"
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                // SAFETY: row `i` of the destination is writable (the caller's contract).
                unsafe { std::slice::from_raw_parts_mut(dst.add(i * dst_stride), n) }
                    .fill(E::zero());
            }
        }
        return;
    }
    // SAFETY: every operand index the GEMM touches is inside its slice (checked above), and
    // the destination is the caller's to write.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_stride as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.col_stride as isize,
            lhs.row_stride as isize,
            rhs.data.as_ptr(),
            rhs.col_stride as isize,
            rhs.row_stride as isize,
            E::one(),
            E::one(),
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// A raw pointer that rayon's tasks may share; each task writes only its own elements.
#[derive(Clone, Copy)]
pub(super) struct SharedOut<E>(pub(super) *mut E);

// SAFETY: the pointer is only dereferenced through `matmul_raw` and Winograd's output
// transform, by tasks whose destination blocks are disjoint (see `forward_bands_in_parallel`,
// `winograd::conv2d`).
unsafe impl<E: Send> Send for SharedOut<E> {}
unsafe impl<E: Send> Sync for SharedOut<E> {}

impl<E> SharedOut<E> {
    /// The pointer (a method, so closures capture the `Sync` wrapper, not the bare pointer).
    pub(super) fn get(&self) -> *mut E {
        self.0
    }
}

/// Copies the output-plane rows `[oy0, oy0 + rows)` of `images` consecutive planes of `planes`
/// into one `[channels_out, images · rows · out_w]` matrix (images side by side).
fn gather_outputs<E: Element>(
    g: &ConvGeometry,
    planes: &[E],
    images: usize,
    (oy0, rows): (usize, usize),
    out: &mut Vec<E>,
) {
    let (p, band) = (g.output_pixels(), rows * g.output[1]);
    let ncols = images * band;
    out.resize(g.channels_out * ncols, E::zero());
    for j in 0..images {
        for c in 0..g.channels_out {
            let src = (j * g.channels_out + c) * p + oy0 * g.output[1];
            out[c * ncols + j * band..c * ncols + (j + 1) * band]
                .copy_from_slice(&planes[src..src + band]);
        }
    }
}

/// The inverse of [`gather_outputs`]: writes `out` (`[channels_out, images · rows · out_w]`)
/// back into rows `[oy0, oy0 + rows)` of `images` consecutive output planes of `planes`.
fn scatter_outputs<E: Element>(
    g: &ConvGeometry,
    out: &[E],
    images: usize,
    (oy0, rows): (usize, usize),
    planes: &mut [E],
) {
    let (p, band) = (g.output_pixels(), rows * g.output[1]);
    let ncols = images * band;
    for j in 0..images {
        for c in 0..g.channels_out {
            let dst = (j * g.channels_out + c) * p + oy0 * g.output[1];
            planes[dst..dst + band].copy_from_slice(&out[c * ncols + j * band..][..band]);
        }
    }
}

/// The band's output-plane rows of `images` consecutive planes of `dy` as one
/// `[channels_out, images · rows · out_w]` matrix: a view into `dy` for one image, else
/// gathered into `gathered`.
fn output_band<'a, E: Element>(
    g: &ConvGeometry,
    dy: &'a [E],
    images: usize,
    band: (usize, usize),
    gathered: &'a mut Vec<E>,
) -> View<'a, E> {
    let width = band.1 * g.output[1];
    if images == 1 {
        View::strided(
            &dy[band.0 * g.output[1]..],
            g.channels_out,
            width,
            g.output_pixels(),
        )
    } else {
        gather_outputs(g, dy, images, band, gathered);
        View::dense(gathered, g.channels_out, images * width)
    }
}

/// The patch matrix of the band of `images` consecutive input planes `x`, images side by side,
/// in `col` (resized to `[patch_len, images · rows · out_w]`); returns its column count.
fn patches<E: Element>(
    g: &ConvGeometry,
    x: &[E],
    images: usize,
    band: (usize, usize),
    col: &mut Vec<E>,
) -> usize {
    let width = band.1 * g.output[1];
    let ncols = images * width;
    col.resize(g.patch_len() * ncols, E::zero());
    for j in 0..images {
        let xj = &x[j * g.input_plane()..(j + 1) * g.input_plane()];
        im2col(g, xj, band, col, ncols, j * width);
    }
    ncols
}

/// The forward pass of one task: `images` consecutive input planes `x` to their output
/// planes `y`.
fn forward_task<E: Element>(g: &ConvGeometry, plan: &Plan, x: &[E], weight: &[E], y: &mut [E]) {
    let (k, p) = (g.patch_len(), g.output_pixels());
    let images = x.len() / g.input_plane();
    let w = View::dense(weight, g.channels_out, k);
    if images == 1 && g.is_pointwise() {
        matmul(y, p, w, View::dense(x, k, p), false, plan.parallelism);
        return;
    }
    let mut col = Buffer::take();
    let mut out = Buffer::take();
    for band in plan.bands(g, images) {
        let ncols = patches(g, x, images, band, &mut col);
        let col = View::dense(&col[..k * ncols], k, ncols);
        if images == 1 {
            matmul(
                &mut y[band.0 * g.output[1]..],
                p,
                w,
                col,
                false,
                plan.parallelism,
            );
        } else {
            out.resize(g.channels_out * ncols, E::zero());
            matmul(&mut out, ncols, w, col, false, plan.parallelism);
            scatter_outputs(g, &out, images, band, y);
        }
    }
}

/// The forward pass with every (image, band) its own task: for fewer images than threads
/// (inference on one image), where one GEMM per band is too small to spread over the pool.
/// Each task writes its band's rows of every output channel straight into `y`.
fn forward_bands_in_parallel<E: Element>(
    g: &ConvGeometry,
    images: usize,
    x: &[E],
    weight: &[E],
    bands: &[(usize, usize)],
    y: &mut [E],
) {
    let (k, p, ow) = (g.patch_len(), g.output_pixels(), g.output[1]);
    let w = View::dense(weight, g.channels_out, k);
    let blocks: Vec<(usize, usize)> = (0..images)
        .flat_map(|b| (0..bands.len()).map(move |i| (b, i)))
        .collect();
    assert_eq!(y.len(), images * g.output_plane(), "forward: output size");
    let out = SharedOut(y.as_mut_ptr());
    blocks.par_iter().for_each(|&(b, i)| {
        let band = bands[i];
        let xb = &x[b * g.input_plane()..(b + 1) * g.input_plane()];
        let mut col = Buffer::take();
        let width = patches(g, xb, 1, band, &mut col);
        let offset = b * g.output_plane() + band.0 * ow;
        assert!(
            band.0 + band.1 <= g.output[0] && width == band.1 * ow,
            "forward: band outside the plane"
        );
        // SAFETY: rows `[band.0, band.0 + band.1)` of every channel of image `b` lie inside
        // `y` (the band is inside the plane, checked above), and no two (image, band) blocks
        // share an element; `y` stays mutably borrowed until every task has finished.
        unsafe {
            matmul_raw(
                out.get().add(offset),
                p,
                w,
                View::dense(&col[..k * width], k, width),
                false,
                Parallelism::None,
            )
        };
    });
}

/// The input gradient of one task: `images` consecutive output-plane gradients `dy` to their
/// input-plane gradients `dx` (`col2im(Wᵀ · dy)`).
fn input_grad_task<E: Element>(
    g: &ConvGeometry,
    plan: &Plan,
    dy: &[E],
    weight: &[E],
    dx: &mut [E],
) {
    let (k, p) = (g.patch_len(), g.output_pixels());
    let images = dy.len() / g.output_plane();
    let wt = View::dense(weight, g.channels_out, k).t();
    if images == 1 && g.is_pointwise() {
        matmul(
            dx,
            p,
            wt,
            View::dense(dy, g.channels_out, p),
            false,
            plan.parallelism,
        );
        return;
    }
    dx.fill(E::zero());
    let mut col = Buffer::take();
    let mut gathered = Buffer::take();
    for band in plan.bands(g, images) {
        let width = band.1 * g.output[1];
        let ncols = images * width;
        let dy_band = output_band(g, dy, images, band, &mut gathered);
        col.resize(k * ncols, E::zero());
        matmul(&mut col, ncols, wt, dy_band, false, plan.parallelism);
        for j in 0..images {
            let dxj = &mut dx[j * g.input_plane()..(j + 1) * g.input_plane()];
            col2im(g, &col, ncols, j * width, band, dxj);
        }
    }
}

/// Adds the weight gradient of one task to `dw`: `dw += dy · im2col(x)ᵀ`.
fn weight_grad_task<E: Element>(
    g: &ConvGeometry,
    plan: &Plan,
    x: &[E],
    dy: &[E],
    dw: &mut [E],
    scratch: &mut (Buffer<E>, Buffer<E>),
) {
    let (k, p) = (g.patch_len(), g.output_pixels());
    let images = x.len() / g.input_plane();
    if images == 1 && g.is_pointwise() {
        let xt = View::dense(x, k, p).t();
        matmul(
            dw,
            k,
            View::dense(dy, g.channels_out, p),
            xt,
            true,
            plan.parallelism,
        );
        return;
    }
    let (col, gathered) = scratch;
    for band in plan.bands(g, images) {
        let ncols = patches(g, x, images, band, col);
        let dy_band = output_band(g, dy, images, band, gathered);
        let colt = View::dense(&col[..k * ncols], k, ncols).t();
        matmul(dw, k, dy_band, colt, true, plan.parallelism);
    }
}

/// `Σ_images dy · im2col(x)ᵀ` as `[channels_out, patch_len]`: the tasks split into one
/// contiguous run per thread, each run summed into its own buffer, the buffers then added
/// in run order (so the result does not depend on scheduling).
fn weight_grad_all<E: Element>(g: &ConvGeometry, x: &[E], dy: &[E], images: usize) -> Vec<E> {
    let len = g.channels_out * g.patch_len();
    let plan = Plan::new(g, images);
    let runs = rayon::current_num_threads().clamp(1, plan.tasks.max(1));
    let tasks_per_run = plan.tasks.div_ceil(runs);
    let images_per_run = tasks_per_run * plan.group;
    let partials: Vec<Vec<E>> = (0..runs)
        .into_par_iter()
        .map(|run| {
            let mut dw = vec![E::zero(); len];
            let mut scratch = (Buffer::take(), Buffer::take());
            let first = run * images_per_run;
            let last = ((run + 1) * images_per_run).min(images);
            let mut b = first;
            while b < last {
                let n = plan.group.min(last - b);
                let xs = &x[b * g.input_plane()..(b + n) * g.input_plane()];
                let dys = &dy[b * g.output_plane()..(b + n) * g.output_plane()];
                weight_grad_task(g, &plan, xs, dys, &mut dw, &mut scratch);
                b += n;
            }
            dw
        })
        .collect();
    let mut parts = partials.into_iter();
    let mut dw = parts.next().unwrap_or_else(|| vec![E::zero(); len]);
    for part in parts {
        dw.iter_mut().zip(part).for_each(|(a, b)| *a = *a + b);
    }
    dw
}

/// Adds `bias[c]` to every pixel of channel `c` of NCHW `y` with `pixels` per channel.
fn add_bias<E: Element>(y: &mut [E], bias: &[E], pixels: usize) {
    if pixels == 0 {
        return;
    }
    for (i, channel) in y.chunks_mut(pixels).enumerate() {
        let b = bias[i % bias.len()];
        channel.iter_mut().for_each(|v| *v = *v + b);
    }
}

fn check_len<E>(what: &str, data: &[E], expected: usize) {
    assert_eq!(
        data.len(),
        expected,
        "{what}: {} elements, expected {expected}",
        data.len()
    );
}

/// Convolution forward: `x [images, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, optional
/// `bias [C_out]` → `[images, C_out, Ho, Wo]`.
pub fn conv2d<E: Element>(
    g: &ConvGeometry,
    images: usize,
    x: &[E],
    weight: &[E],
    bias: Option<&[E]>,
) -> Vec<E> {
    check_len("conv2d input", x, images * g.input_plane());
    check_len("conv2d weight", weight, g.channels_out * g.patch_len());
    let mut y = vec![E::zero(); images * g.output_plane()];
    if E::direct_conv2d(g, images, x, weight, bias, &mut y) {
        return y;
    }
    if winograd::suits(g, images) {
        winograd::conv2d(g, images, x, weight, bias, &mut y);
        return y;
    }
    conv2d_by_gemm(g, images, x, weight, bias, &mut y);
    y
}

/// The forward pass as im2col + GEMM, band by band, into `y` (overwritten): the path of every
/// convolution the direct and Winograd kernels do not take, and their reference in the tests.
pub(super) fn conv2d_by_gemm<E: Element>(
    g: &ConvGeometry,
    images: usize,
    x: &[E],
    weight: &[E],
    bias: Option<&[E]>,
    y: &mut [E],
) {
    let plan = Plan::new(g, images);
    let bands = plan.bands(g, 1);
    let empty = g.output_plane() == 0 || g.input_plane() == 0;
    let spread_bands = plan.group == 1 && plan.tasks < rayon::current_num_threads();
    if !empty && spread_bands && bands.len() > 1 {
        forward_bands_in_parallel(g, images, x, weight, &bands, y);
    } else if !empty {
        y.par_chunks_mut(plan.group * g.output_plane())
            .zip(x.par_chunks(plan.group * g.input_plane()))
            .for_each(|(yb, xb)| forward_task(g, &plan, xb, weight, yb));
    }
    if let Some(bias) = bias {
        add_bias(y, bias, g.output_pixels());
    }
}

/// Convolution input gradient: `dy [images, C_out, Ho, Wo]` → `dx [images, C_in, H, W]`.
pub fn conv2d_input_grad<E: Element>(
    g: &ConvGeometry,
    images: usize,
    dy: &[E],
    weight: &[E],
) -> Vec<E> {
    check_len("conv2d output gradient", dy, images * g.output_plane());
    check_len("conv2d weight", weight, g.channels_out * g.patch_len());
    let mut dx = vec![E::zero(); images * g.input_plane()];
    if input_grad_by_turned_convolution(g, images, dy, weight, &mut dx) {
        return dx;
    }
    if PHASE_SPLIT.is_on() && suits_phases(g) {
        input_grad_by_phase(g, images, dy, weight, &mut dx);
        return dx;
    }
    input_grad_col2im(g, images, dy, weight, &mut dx);
    dx
}

/// The input gradient as `col2im(Wᵀ · dy)`, band by band, into `dx` (overwritten).
fn input_grad_col2im<E: Element>(
    g: &ConvGeometry,
    images: usize,
    dy: &[E],
    weight: &[E],
    dx: &mut [E],
) {
    let plan = Plan::new(g, images);
    if g.output_plane() > 0 && g.input_plane() > 0 {
        dx.par_chunks_mut(plan.group * g.input_plane())
            .zip(dy.par_chunks(plan.group * g.output_plane()))
            .for_each(|(dxb, dyb)| input_grad_task(g, &plan, dyb, weight, dxb));
    }
}

/// The input gradient of a stride-1 convolution as a forward convolution of `dy` with the
/// kernel transposed and turned by 180° (`dx[ci] = Σ_co dy[co] ⋆ rot180(W[co, ci])`, padded by
/// `k − 1 − pad` on each side), into `dx`, where the direct or the Winograd kernel suits that
/// convolution; `false` (and `dx` untouched) otherwise.
fn input_grad_by_turned_convolution<E: Element>(
    g: &ConvGeometry,
    images: usize,
    dy: &[E],
    weight: &[E],
    dx: &mut [E],
) -> bool {
    let Some(t) = turned_convolution(g) else {
        return false;
    };
    let direct = direct::chosen().is_some() && direct::suits(&t);
    if !direct && !winograd::suits(&t, images) {
        return false;
    }
    let turned = turned_weights(g, weight);
    if direct {
        E::direct_conv2d(&t, images, dy, &turned, None, dx)
    } else {
        winograd::conv2d(&t, images, dy, &turned, None, dx);
        true
    }
}

/// The forward convolution from `g`'s output plane to its input plane that computes a
/// stride-1 `g`'s input gradient, if its padding is not negative.
fn turned_convolution(g: &ConvGeometry) -> Option<ConvGeometry> {
    if g.stride != [1, 1] || g.input_plane() == 0 {
        return None;
    }
    let [kh, kw] = g.kernel;
    // End padding of the forward convolution: out = in + begin + end − k + 1.
    let end = |d: usize| (g.output[d] + g.kernel[d] - 1).checked_sub(g.input[d] + g.padding[d]);
    let flip = |k: usize, p: usize| k.checked_sub(1 + p);
    let (top, left) = (flip(kh, g.padding[0])?, flip(kw, g.padding[1])?);
    let (bottom, right) = (flip(kh, end(0)?)?, flip(kw, end(1)?)?);
    let t = ConvGeometry::convolution(
        [g.channels_out, g.channels_in],
        g.kernel,
        [1, 1],
        [(top, bottom), (left, right)],
        g.output,
    );
    (t.output == g.input).then_some(t)
}

/// `W [C_out, C_in, kh, kw]` as the turned convolution's `[C_in, C_out, kh, kw]`, each kernel
/// rotated by 180°.
fn turned_weights<E: Element>(g: &ConvGeometry, weight: &[E]) -> Vec<E> {
    let (cin, cout, taps) = (g.channels_in, g.channels_out, g.kernel[0] * g.kernel[1]);
    let mut turned = vec![E::zero(); weight.len()];
    for co in 0..cout {
        for ci in 0..cin {
            let src = &weight[(co * cin + ci) * taps..][..taps];
            let dst = &mut turned[(ci * cout + co) * taps..][..taps];
            for (d, s) in dst.iter_mut().zip(src.iter().rev()) {
                *d = *s;
            }
        }
    }
    turned
}

/// Fewest input-gradient channels (the split's GEMM rows) and output-gradient pixels per image
/// for the phase split. Below 8 rows most of a micro-kernel's rows would idle (DispNet's `cnv1`
/// and the SR layer have 3 and 1), and planes under [`MIN_COLUMNS`] pixels are the ones im2col
/// batches across images. Layer timings: experiments/2026-12-22-phase-split-avx2.md.
const PHASE_MIN_CHANNELS: usize = 8;
/// See [`PHASE_MIN_CHANNELS`].
const PHASE_MIN_PIXELS: usize = MIN_COLUMNS;

static PHASE_SPLIT: super::Switch = super::Switch::new("MONOBA_PHASE_GRAD");

/// Switches the phase split of strided input gradients ([`input_grad_by_phase`]) on or off
/// for the whole process (benchmarks compare the two paths; `MONOBA_PHASE_GRAD=0` switches it
/// off at start-up).
pub fn set_phase_split(on: bool) {
    PHASE_SPLIT.set(on);
}

/// Whether [`input_grad_by_phase`] should run `g`'s input gradient: a strided convolution
/// (so also every stride-2 transposed convolution's forward pass) with enough channels and
/// pixels to fill its GEMMs.
fn suits_phases(g: &ConvGeometry) -> bool {
    g.stride != [1, 1]
        && g.channels_in >= PHASE_MIN_CHANNELS
        && g.output_pixels() >= PHASE_MIN_PIXELS
        && g.channels_out > 0
        && g.input_plane() > 0
}

/// The taps of one dimension that land on input phase `r`: kernel offsets `r, r + s, ..`
/// below `k`.
fn phase_taps(k: usize, s: usize, r: usize) -> usize {
    if r < k {
        (k - r).div_ceil(s)
    } else {
        0
    }
}

/// The input positions of phase `r` of one dimension as `q` in `[lo, hi)`, position
/// `q · s + r − pad` (input size `n`).
fn phase_range(n: usize, s: usize, pad: usize, r: usize) -> (usize, usize) {
    let lo = pad.saturating_sub(r).div_ceil(s);
    let hi = if n + pad > r {
        (n + pad - r - 1) / s + 1
    } else {
        0
    };
    (lo, hi.max(lo))
}

/// The input gradient of a strided convolution, split by sub-pixel phase: into `dx`
/// (zero-filled, `[images, C_in, H, W]`).
///
/// Convention: input position `y` with `(y + pad) mod s = r` is written `q · s + r − pad`;
/// only kernel rows `r + t · s` reach it, from output row `q − t`. So each of the `s²`
/// phases is a stride-1 correlation of the output gradient with its `⌈k/s⌉²`-tap part of the
/// kernel, computed as one accumulated GEMM per tap (`W_tapᵀ [C_in, C_out]` times a shifted
/// view of the zero-padded output gradient) and written to every `s`-th pixel. im2col's
/// path instead writes a `C_in · k²`-row patch matrix and scatter-adds it (`col2im`), which
/// for a stride-2 layer is `k²/s²` times the gradient's size in extra memory traffic.
///
/// The views run over whole rows of the padded gradient (`cols` wide), so each tap's view is
/// one contiguous run; the columns past a phase's width are computed and discarded.
fn input_grad_by_phase<E: Element>(
    g: &ConvGeometry,
    images: usize,
    dy: &[E],
    weight: &[E],
    dx: &mut [E],
) {
    let [kh, kw] = g.kernel;
    let [sy, sx] = g.stride;
    let [py, px] = g.padding;
    let [ih, iw] = g.input;
    let [oh, ow] = g.output;
    let (cin, cout) = (g.channels_in, g.channels_out);
    // Phases of each dimension: (phase, taps, q range).
    let phases = |k, s, pad, n| -> Vec<(usize, usize, (usize, usize))> {
        (0..s)
            .map(|r| (r, phase_taps(k, s, r), phase_range(n, s, pad, r)))
            .filter(|&(_, taps, (lo, hi))| taps > 0 && hi > lo)
            .collect()
    };
    let rows_p = phases(kh, sy, py, ih);
    let cols_p = phases(kw, sx, px, iw);
    if rows_p.is_empty() || cols_p.is_empty() {
        return;
    }
    // The padded gradient covers output positions [lo, hi) of each dimension: every
    // `q − t` a phase reads. Signed, since `q − t` may be negative.
    let span = |p: &[(usize, usize, (usize, usize))]| {
        let lo = p
            .iter()
            .map(|&(_, taps, (q0, _))| q0 as isize - (taps as isize - 1))
            .min()
            .unwrap_or(0);
        let hi = p
            .iter()
            .map(|&(_, _, (_, q1))| q1 as isize)
            .max()
            .unwrap_or(0);
        (lo, hi)
    };
    let (ry_lo, ry_hi) = span(&rows_p);
    let (rx_lo, rx_hi) = span(&cols_p);
    let rows = (ry_hi - ry_lo) as usize;
    let cols = (rx_hi - rx_lo) as usize;
    // One spare row per channel: the last view of a channel runs `cols − 1` past its end.
    let plane = (rows + 1) * cols;
    let mut padded = vec![E::zero(); images * cout * plane];
    padded
        .par_chunks_mut(plane)
        .zip(dy.par_chunks(oh * ow))
        .for_each(|(dst, src)| {
            // Output positions inside both the gradient and the padded span.
            let inside = |lo: isize, hi: isize, n: usize| {
                (
                    lo.max(0) as usize,
                    (hi.min(n as isize)).max(lo.max(0)) as usize,
                )
            };
            let (y0, y1) = inside(ry_lo, ry_hi, oh);
            let (x0, x1) = inside(rx_lo, rx_hi, ow);
            for oy in y0..y1 {
                let r = (oy as isize - ry_lo) as usize;
                let c = (x0 as isize - rx_lo) as usize;
                dst[r * cols + c..][..x1 - x0].copy_from_slice(&src[oy * ow + x0..][..x1 - x0]);
            }
        });
    // Per tap (ky, kx): W[.., .., ky, kx]ᵀ as a dense [C_in, C_out] matrix.
    let mut taps = vec![E::zero(); kh * kw * cin * cout];
    for co in 0..cout {
        for ci in 0..cin {
            for t in 0..kh * kw {
                taps[(t * cin + ci) * cout + co] = weight[(co * cin + ci) * kh * kw + t];
            }
        }
    }
    // Tasks: (image, row phase, column phase, band of phase rows), a band's sums about the
    // size of im2col's patch band.
    let band_rows = (BAND_ELEMENTS / (cin * cols).max(1)).max(MIN_COLUMNS.div_ceil(cols));
    let mut tasks = Vec::new();
    for b in 0..images {
        for &(ry, ty, (qy0, qy1)) in &rows_p {
            let band = band_rows.clamp(1, qy1 - qy0);
            for &(rx, tx, (qx0, qx1)) in &cols_p {
                for a in (qy0..qy1).step_by(band) {
                    tasks.push((b, (ry, ty), (rx, tx, qx0, qx1), (a, band.min(qy1 - a))));
                }
            }
        }
    }
    let out = SharedOut(dx.as_mut_ptr());
    let dx_len = dx.len();
    tasks
        .par_iter()
        .for_each(|&(b, (ry, ty), (rx, tx, qx0, qx1), (a, n))| {
            let width = n * cols;
            let mut acc = Buffer::take();
            acc.resize(cin * width, E::zero());
            let image = &padded[b * cout * plane..(b + 1) * cout * plane];
            let mut first = true;
            for t in 0..ty {
                for u in 0..tx {
                    let (ky, kx) = (ry + t * sy, rx + u * sx);
                    let lhs = View::dense(
                        &taps[(ky * kw + kx) * cin * cout..][..cin * cout],
                        cin,
                        cout,
                    );
                    let row = (a as isize - t as isize - ry_lo) as usize;
                    let col = (qx0 as isize - u as isize - rx_lo) as usize;
                    let start = row * cols + col;
                    let rhs = View::strided(&image[start..], cout, width, plane);
                    matmul(&mut acc, width, lhs, rhs, !first, Parallelism::None);
                    first = false;
                }
            }
            // Phase pixel (q, j) is input pixel (q · s + r − pad, (qx0 + j) · s + rx − pad).
            let x0 = qx0 * sx + rx - px;
            for ci in 0..cin {
                for i in 0..n {
                    let y = (a + i) * sy + ry - py;
                    let src = &acc[ci * width + i * cols..][..qx1 - qx0];
                    let offset = (b * cin + ci) * ih * iw + y * iw + x0;
                    assert!(
                        offset + (qx1 - qx0 - 1) * sx < dx_len,
                        "input gradient: phase outside the plane"
                    );
                    for (j, v) in src.iter().enumerate() {
                        // SAFETY: inside `dx` (checked above); phases and bands write
                        // disjoint pixels, and `dx` stays borrowed until every task ends.
                        unsafe { *out.get().add(offset + j * sx) = *v };
                    }
                }
            }
        });
}

/// Convolution weight gradient: `[C_out, C_in, kh, kw]` from the input and the output gradient.
pub fn conv2d_weight_grad<E: Element>(
    g: &ConvGeometry,
    images: usize,
    x: &[E],
    dy: &[E],
) -> Vec<E> {
    check_len("conv2d input", x, images * g.input_plane());
    check_len("conv2d output gradient", dy, images * g.output_plane());
    weight_grad_all(g, x, dy, images)
}

/// Transposed convolution forward, `g` as [`ConvGeometry::transposed`] gives it:
/// `x [images, C_in, Hin, Win]`, `weight [C_in, C_out, kh, kw]`, optional `bias [C_out]` →
/// `[images, C_out, Hout, Wout]`.
pub fn conv_transpose2d<E: Element>(
    g: &ConvGeometry,
    images: usize,
    x: &[E],
    weight: &[E],
    bias: Option<&[E]>,
) -> Vec<E> {
    let mut y = conv2d_input_grad(g, images, x, weight);
    if let Some(bias) = bias {
        add_bias(&mut y, bias, g.input[0] * g.input[1]);
    }
    y
}

/// Transposed convolution input gradient: `dy [images, C_out, Hout, Wout]` → `[images, C_in,
/// Hin, Win]`.
pub fn conv_transpose2d_input_grad<E: Element>(
    g: &ConvGeometry,
    images: usize,
    dy: &[E],
    weight: &[E],
) -> Vec<E> {
    conv2d(g, images, dy, weight, None)
}

/// Transposed convolution weight gradient `[C_in, C_out, kh, kw]`.
pub fn conv_transpose2d_weight_grad<E: Element>(
    g: &ConvGeometry,
    images: usize,
    x: &[E],
    dy: &[E],
) -> Vec<E> {
    conv2d_weight_grad(g, images, dy, x)
}

/// Bias gradient of either convolution: `dy [images, C, H, W]` summed to `[C]`.
pub fn bias_grad<E: Element>(dy: &[E], images: usize, channels: usize) -> Vec<E> {
    let mut db = vec![E::zero(); channels];
    if images == 0 || channels == 0 {
        return db;
    }
    let pixels = dy.len() / (images * channels);
    for plane in dy.chunks(channels * pixels) {
        for (d, channel) in db.iter_mut().zip(plane.chunks(pixels)) {
            *d = *d + channel.iter().fold(E::zero(), |a, v| a + *v);
        }
    }
    db
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// A small deterministic generator (xorshift) for test data in `[-1, 1)`.
    pub(in crate::kernels) fn values(seed: u64, n: usize) -> Vec<f64> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }

    /// max |a − b| over two equally long results.
    pub(in crate::kernels) fn largest_difference(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len(), "results of different lengths");
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    /// The phase split against `col2im` in f64 on strided convolutions: the networks'
    /// stride-2 3x3, 5x5 and 7x7 layers and their transposed forms (output padding), odd
    /// sizes, asymmetric and large padding, a kernel smaller than the stride (phases with no
    /// taps), stride 3 and unequal strides, several bands and images.
    #[test]
    fn the_phase_split_input_gradient_equals_col2im() {
        // (channels, kernel, stride, padding, input size, images)
        type Case = (
            [usize; 2],
            [usize; 2],
            [usize; 2],
            [(usize, usize); 2],
            [usize; 2],
            usize,
        );
        let cases: &[Case] = &[
            ([8, 6], [3, 3], [2, 2], [(1, 1), (1, 1)], [33, 40], 1),
            ([9, 5], [5, 5], [2, 2], [(2, 2), (2, 2)], [35, 31], 2),
            ([8, 4], [7, 7], [2, 2], [(3, 3), (3, 3)], [36, 42], 1),
            ([8, 3], [3, 3], [2, 2], [(1, 2), (1, 2)], [32, 32], 3),
            ([10, 3], [3, 3], [2, 2], [(0, 1), (2, 0)], [35, 33], 1),
            ([8, 2], [1, 1], [2, 2], [(0, 0), (0, 0)], [33, 35], 1),
            ([8, 3], [4, 5], [3, 3], [(2, 0), (0, 3)], [49, 50], 2),
            ([12, 4], [3, 5], [2, 3], [(1, 1), (2, 2)], [40, 61], 1),
            ([8, 2], [3, 3], [2, 2], [(4, 4), (4, 4)], [30, 30], 1),
            ([16, 3], [3, 3], [2, 2], [(1, 1), (1, 1)], [180, 160], 1),
        ];
        for &(channels, kernel, stride, padding, input, images) in cases {
            let g = ConvGeometry::convolution(channels, kernel, stride, padding, input);
            assert!(suits_phases(&g), "{g:?} does not take the phase split");
            let dy = values(1, images * g.output_plane());
            let w = values(2, g.channels_out * g.patch_len());
            let mut reference = vec![0.0; images * g.input_plane()];
            input_grad_col2im(&g, images, &dy, &w, &mut reference);
            let mut ours = vec![0.0; images * g.input_plane()];
            input_grad_by_phase(&g, images, &dy, &w, &mut ours);
            let worst = largest_difference(&ours, &reference);
            assert!(worst < 1e-12, "{g:?}: largest difference {worst}");
        }
    }
}
