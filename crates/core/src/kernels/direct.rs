//! Direct convolution forward for f32: no patch matrix, the kernel reads the (padded) input
//! plane itself.
//!
//! Convention: as [`super::conv`] (NCHW, weights `[C_out, C_in, kh, kw]`, output pixel
//! `(oy, ox)` reads input `(oy · s + ky − pad, ox · s + kx − pad)`, zero outside the image).
//!
//! Why: im2col copies every input pixel `kh · kw` times into a patch matrix, and the GEMM then
//! packs that matrix again; for the first layers (3 to 64 channels, 7x7 and 5x5 kernels, wide
//! planes) those copies cost as much as the arithmetic. Here each tile of `MR` output channels
//! by `NR` consecutive output pixels of one row keeps its sums in vector registers while it
//! runs over every (input channel, kernel row, kernel column): one unaligned load of `NR`
//! input pixels serves `MR` multiply-adds per lane.
//!
//! Two preparations make every load contiguous and in bounds:
//! - the input is copied once per call into a zero-padded plane, its columns split by phase
//!   for a stride `s > 1` (column `c` of the padded row goes to phase `c mod s`, position
//!   `c / s`), so output pixels `ox .. ox + NR` at kernel column `kx` read positions
//!   `ox + kx / s ..` of phase `kx mod s`;
//! - the weights are packed per block of `MR` output channels, `MR` values per kernel tap.
//!
//! The sums run over `(ci, ky, kx)` in that order in fused multiply-adds, so results differ
//! from the GEMM path by rounding only (the tests hold them to burn's convolution).

use rayon::prelude::*;

use super::conv::ConvGeometry;

/// The vector units the kernel is built for, fastest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// 16 lanes; tiles of 8 channels x 32 pixels (16 accumulators of the 32 registers).
    Avx512,
    /// 8 lanes; tiles of 6 channels x 16 pixels (12 accumulators of the 16 registers).
    Avx2Fma,
}

impl Isa {
    /// The best this CPU runs, if any (`None`: the GEMM path does every convolution).
    pub fn detect() -> Option<Isa> {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Some(Isa::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Some(Isa::Avx2Fma);
            }
        }
        None
    }

    /// Output channels per tile.
    fn mr(self) -> usize {
        match self {
            Isa::Avx512 => 8,
            Isa::Avx2Fma => 6,
        }
    }

    /// Output pixels per tile.
    fn nr(self) -> usize {
        match self {
            Isa::Avx512 => 32,
            Isa::Avx2Fma => 16,
        }
    }
}

/// On where the CPU has a kernel, unless switched off.
static ENABLED: super::Switch = super::Switch::new("MONOBA_DIRECT_CONV");

/// Switches the direct kernel on or off for the whole process (benchmarks and tests compare
/// the two paths; `MONOBA_DIRECT_CONV=0` switches it off at start-up).
pub fn set_enabled(on: bool) {
    ENABLED.set(on);
}

/// The ISA the forward convolution uses the direct kernel on, or `None` (off, or no kernel
/// for this CPU).
pub fn chosen() -> Option<Isa> {
    if ENABLED.is_on() {
        Isa::detect()
    } else {
        None
    }
}

/// The narrowest output row the direct kernel takes: below it most lanes of a tile would
/// compute padding, and the GEMM path (which batches small planes across images) is faster.
pub const MIN_WIDTH: usize = 24;

/// The most input channels, and the smallest kernel area, of a convolution the direct kernel
/// takes. Measured layer by layer at batch 1 against im2col + GEMM
/// (experiments/2026-12-18-direct-conv.md): it wins on the 7x7 and 5x5 layers of 3 to 32
/// input channels (DispNet's `cnv1`, `cnv1b`, `cnv2`, PoseNet's `cnv1`, `cnv2`), where im2col
/// copies each pixel 25 to 49 times, and loses on the 3x3 layers of 17 to 512 channels, where
/// the GEMM's packed panels reuse cache better than its one-row tiles.
pub const MAX_CHANNELS_IN: usize = 32;
/// See [`MAX_CHANNELS_IN`].
pub const MIN_KERNEL_AREA: usize = 25;

/// Whether `g` is one the direct kernel runs faster than im2col + GEMM (see
/// [`MAX_CHANNELS_IN`]): a row wide enough to fill tiles, a stride the phase split keeps
/// small, few input channels and a large kernel.
pub fn suits(g: &ConvGeometry) -> bool {
    fits(g) && g.channels_in <= MAX_CHANNELS_IN && g.kernel[0] * g.kernel[1] >= MIN_KERNEL_AREA
}

/// Whether the direct kernel can run `g` at all (what its tests cover): any kernel of more
/// than one tap, strides up to 4, rows of at least [`MIN_WIDTH`].
pub fn fits(g: &ConvGeometry) -> bool {
    let [kh, kw] = g.kernel;
    g.output[1] >= MIN_WIDTH
        && kh * kw > 1
        && g.stride[0] <= 4
        && g.stride[1] <= 4
        && g.channels_in > 0
        && g.channels_out > 0
        && g.output[0] > 0
}

/// The padded, phase-split copy of one image's input: `[channels_in, phases, rows, cols]`.
struct PaddedInput {
    data: Vec<f32>,
    phases: usize,
    rows: usize,
    cols: usize,
}

thread_local! {
    /// The last padded copy's memory, reused by the next call on this thread: a fresh
    /// allocation of megabytes costs page faults comparable to a small layer's arithmetic.
    static SPARE: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl PaddedInput {
    fn new(g: &ConvGeometry, nr: usize, x: &[f32]) -> PaddedInput {
        let [kh, kw] = g.kernel;
        let [sy, sx] = g.stride;
        let [ih, iw] = g.input;
        let [ho, wo] = g.output;
        let rows = (ho - 1) * sy + kh;
        let cols = wo.div_ceil(nr) * nr + (kw - 1) / sx;
        let phases = sx;
        let mut data = SPARE.with(|s| std::mem::take(&mut *s.borrow_mut()));
        // Every element is written below (zeros outside the image), so the stale values of a
        // reused buffer need no clearing.
        let len = g.channels_in * phases * rows * cols;
        if data.len() < len {
            data.resize(len, 0.0);
        }
        data.truncate(len);
        data.par_chunks_mut(phases * rows * cols)
            .enumerate()
            .for_each(|(ci, dst)| {
                let plane = &x[ci * ih * iw..(ci + 1) * ih * iw];
                for p in 0..phases {
                    // Positions j of this phase read input column j · s + p − pad: inside the
                    // image for j in [lo, hi).
                    let lo = g.padding[1].saturating_sub(p).div_ceil(sx);
                    let hi = (iw + g.padding[1])
                        .saturating_sub(p)
                        .div_ceil(sx)
                        .min(cols)
                        .max(lo);
                    for r in 0..rows {
                        let row = &mut dst[(p * rows + r) * cols..][..cols];
                        let Some(y) = r.checked_sub(g.padding[0]).filter(|y| *y < ih) else {
                            row.fill(0.0);
                            continue;
                        };
                        let src = &plane[y * iw..(y + 1) * iw];
                        row[..lo].fill(0.0);
                        row[hi..].fill(0.0);
                        let first = lo * sx + p - g.padding[1];
                        if sx == 1 {
                            row[lo..hi].copy_from_slice(&src[first..first + (hi - lo)]);
                        } else {
                            for (d, v) in
                                row[lo..hi].iter_mut().zip(src[first..].iter().step_by(sx))
                            {
                                *d = *v;
                            }
                        }
                    }
                }
            });
        PaddedInput {
            data,
            phases,
            rows,
            cols,
        }
    }
}

impl Drop for PaddedInput {
    fn drop(&mut self) {
        let data = std::mem::take(&mut self.data);
        SPARE.with(|s| {
            let mut spare = s.borrow_mut();
            if spare.capacity() < data.capacity() {
                *spare = data;
            }
        });
    }
}

/// The weights `[C_out, C_in, kh, kw]` as blocks of `mr` output channels, each
/// `[C_in, kh, kw, mr]` (the last block zero-filled past `C_out`).
fn pack_weights(g: &ConvGeometry, mr: usize, weight: &[f32]) -> Vec<f32> {
    let taps = g.patch_len();
    let blocks = g.channels_out.div_ceil(mr);
    let mut packed = vec![0f32; blocks * taps * mr];
    for co in 0..g.channels_out {
        let (b, m) = (co / mr, co % mr);
        for t in 0..taps {
            packed[(b * taps + t) * mr + m] = weight[co * taps + t];
        }
    }
    packed
}

/// What one tile needs to find its inputs.
#[derive(Clone, Copy)]
struct TileGeometry {
    channels_in: usize,
    kernel: [usize; 2],
    stride_x: usize,
    /// Elements between phases of one channel's padded plane, and between channels.
    phase_stride: usize,
    channel_stride: usize,
    cols: usize,
    /// Packed weights per tap: the ISA's full block of channels.
    weight_stride: usize,
}

/// Generates the tile kernel of one vector type: `acc[m][v]` for `MR` channels by `NV`
/// vectors of pixels, summed over every tap, stored into `out[m][..]`.
macro_rules! tile_kernel {
    ($name:ident, $feature:literal, $vec:ty, $lanes:expr, $zero:ident, $load:ident, $splat:ident,
     $fma:ident, $store:ident) => {
        /// # Safety
        /// The CPU must have the target feature; `x` must point at the tile's first pixel
        /// (channel 0, phase 0, its padded row `oy · sy`) with every tap's `NV · lanes`
        /// pixels inside the padded input, and `w` at the tile's channel block.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        unsafe fn $name<const MR: usize, const NV: usize>(
            t: &TileGeometry,
            x: *const f32,
            w: *const f32,
            out: &mut [[f32; 32]; 8],
        ) {
            use std::arch::x86_64::*;
            let mut acc: [[$vec; NV]; MR] = [[$zero(); NV]; MR];
            let [kh, kw] = t.kernel;
            let mut wp = w;
            for ci in 0..t.channels_in {
                let xc = x.add(ci * t.channel_stride);
                for ky in 0..kh {
                    let xr = xc.add(ky * t.cols);
                    // Kernel column kx reads phase kx mod s at position kx / s, stepped
                    // here without a division in the loop.
                    let (mut phase, mut position) = (0, 0);
                    for _ in 0..kw {
                        let src = xr.add(phase * t.phase_stride + position);
                        phase += 1;
                        if phase == t.stride_x {
                            phase = 0;
                            position += 1;
                        }
                        let mut xv: [$vec; NV] = [$zero(); NV];
                        for (v, xv) in xv.iter_mut().enumerate() {
                            *xv = $load(src.add(v * $lanes));
                        }
                        for (m, acc) in acc.iter_mut().enumerate() {
                            let wv = $splat(*wp.add(m));
                            for (a, xv) in acc.iter_mut().zip(&xv) {
                                *a = $fma(wv, *xv, *a);
                            }
                        }
                        wp = wp.add(t.weight_stride);
                    }
                }
            }
            for (m, acc) in acc.iter().enumerate() {
                for (v, a) in acc.iter().enumerate() {
                    $store(out[m].as_mut_ptr().add(v * $lanes), *a);
                }
            }
        }
    };
}

tile_kernel!(
    tile_avx512,
    "avx512f",
    __m512,
    16,
    _mm512_setzero_ps,
    _mm512_loadu_ps,
    _mm512_set1_ps,
    _mm512_fmadd_ps,
    _mm512_storeu_ps
);
tile_kernel!(
    tile_avx2,
    "avx2,fma",
    __m256,
    8,
    _mm256_setzero_ps,
    _mm256_loadu_ps,
    _mm256_set1_ps,
    _mm256_fmadd_ps,
    _mm256_storeu_ps
);

/// One tile of `mr` (≤ the ISA's block) channels; `MR` is a compile-time count, so the
/// partial last block of channels runs its own instantiation.
///
/// # Safety
/// As the tile kernels, and `isa` must be what [`Isa::detect`] found.
#[cfg(target_arch = "x86_64")]
unsafe fn run_tile(
    isa: Isa,
    mr: usize,
    t: &TileGeometry,
    x: *const f32,
    w: *const f32,
    out: &mut [[f32; 32]; 8],
) {
    macro_rules! by_rows {
        ($kernel:ident, $nv:expr, $($m:literal)*) => {
            match mr {
                $($m => $kernel::<$m, $nv>(t, x, w, out),)*
                _ => unreachable!("a channel block has at most the ISA's rows"),
            }
        };
    }
    match isa {
        Isa::Avx512 => by_rows!(tile_avx512, 2, 1 2 3 4 5 6 7 8),
        Isa::Avx2Fma => by_rows!(tile_avx2, 2, 1 2 3 4 5 6),
    }
}

/// A raw output pointer the row tasks share; each writes only its own rows.
#[derive(Clone, Copy)]
struct Rows(*mut f32);
// SAFETY: tasks write disjoint rows (one output row of one image each), see `conv2d`.
unsafe impl Send for Rows {}
unsafe impl Sync for Rows {}
impl Rows {
    fn get(&self) -> *mut f32 {
        self.0
    }
}

/// Convolution forward on the direct kernel: `x [images, C_in, H, W]`, `weight [C_out, C_in,
/// kh, kw]`, optional `bias [C_out]` into `y [images, C_out, Ho, Wo]` (overwritten).
///
/// # Panics
/// If a slice does not have the size `g` and `images` give.
pub fn conv2d(
    isa: Isa,
    g: &ConvGeometry,
    images: usize,
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    let [ih, iw] = g.input;
    let [ho, wo] = g.output;
    assert_eq!(
        x.len(),
        images * g.channels_in * ih * iw,
        "direct conv: input"
    );
    assert_eq!(
        weight.len(),
        g.channels_out * g.patch_len(),
        "direct conv: weight"
    );
    assert_eq!(
        y.len(),
        images * g.channels_out * ho * wo,
        "direct conv: output"
    );
    if let Some(b) = bias {
        assert_eq!(b.len(), g.channels_out, "direct conv: bias");
    }
    if y.is_empty() {
        return;
    }
    let (mr, nr) = (isa.mr(), isa.nr());
    let packed = pack_weights(g, mr, weight);
    let taps = g.patch_len();
    let inputs: Vec<PaddedInput> = (0..images)
        .map(|b| {
            PaddedInput::new(
                g,
                nr,
                &x[b * g.channels_in * ih * iw..][..g.channels_in * ih * iw],
            )
        })
        .collect();
    let t = TileGeometry {
        channels_in: g.channels_in,
        kernel: g.kernel,
        stride_x: g.stride[1],
        phase_stride: inputs[0].rows * inputs[0].cols,
        channel_stride: inputs[0].phases * inputs[0].rows * inputs[0].cols,
        cols: inputs[0].cols,
        weight_stride: mr,
    };
    let out = Rows(y.as_mut_ptr());
    let plane = ho * wo;
    (0..images * ho).into_par_iter().for_each(|task| {
        let (b, oy) = (task / ho, task % ho);
        let padded = &inputs[b];
        let row = oy * g.stride[0];
        debug_assert!(row + g.kernel[0] <= padded.rows);
        let mut tile = [[0f32; 32]; 8];
        // Pixel tiles outside, channel blocks inside: one tile's input pixels (every channel,
        // kernel row and column) stay in L1 while each block of weights streams past them.
        for ox0 in (0..wo).step_by(nr) {
            let first = row * padded.cols + ox0;
            // The tile's last read: channel C_in − 1, the last phase, row + kh − 1, column
            // ox0 + (kw − 1) / s + nr − 1, inside the padded copy by its size.
            let last = (g.channels_in - 1) * t.channel_stride
                + (padded.phases - 1) * t.phase_stride
                + (g.kernel[0] - 1) * padded.cols
                + first
                + (g.kernel[1] - 1) / g.stride[1]
                + nr;
            assert!(
                last <= padded.data.len(),
                "direct conv: tile outside the input"
            );
            let width = nr.min(wo - ox0);
            for block in 0..g.channels_out.div_ceil(mr) {
                let (co0, rows) = (block * mr, mr.min(g.channels_out - block * mr));
                let w = &packed[block * taps * mr..(block + 1) * taps * mr];
                // SAFETY: `isa` was detected on this CPU, and every tap of the tile reads
                // inside `padded.data` (its last read is checked above; the packed weights
                // hold `taps · mr` values per block).
                #[cfg(target_arch = "x86_64")]
                unsafe {
                    run_tile(
                        isa,
                        rows,
                        &t,
                        padded.data.as_ptr().add(first),
                        w.as_ptr(),
                        &mut tile,
                    )
                };
                for (m, sums) in tile.iter().take(rows).enumerate() {
                    let co = co0 + m;
                    let add = bias.map_or(0.0, |b| b[co]);
                    let offset = (b * g.channels_out + co) * plane + oy * wo + ox0;
                    // SAFETY: row `oy` of channel `co` of image `b` is inside `y` (sizes
                    // checked on entry) and belongs to this task alone.
                    let dst =
                        unsafe { std::slice::from_raw_parts_mut(out.get().add(offset), width) };
                    for (d, s) in dst.iter_mut().zip(sums) {
                        *d = s + add;
                    }
                }
            }
        }
    });
}
