//! Winograd's minimal filtering for the stride-1 3x3 and 5x5 convolutions: F(4x4, 3x3) makes
//! each 4x4 block of outputs from a 6x6 block of input in 36 multiplies per (input, output)
//! channel pair instead of 144, F(2x2, 5x5) each 2x2 block in 36 instead of 100 (Lavin & Gray,
//! "Fast Algorithms for Convolutional Neural Networks", CVPR 2016). Both are Toom-Cook at the
//! points 0, ±1, ±2 and ∞, so they share the input transform `Bᵀ` (that paper's F(4x4, 3x3)
//! matrices; F(2x2, 5x5)'s `G` and `Aᵀ` are the same construction's, with `Bᵀ`'s row scales
//! moved into `G` as the paper does).
//!
//! Convention: as [`super::conv`] (NCHW, weights `[C_out, C_in, r, r]`, output pixel
//! `(oy, ox)` reads input `(oy + ky − pad, ox + kx − pad)`, zero outside the image). With
//! output tiles of `m` = 4 (r = 3) or 2 (r = 5), tile `(ty, tx)` covers outputs
//! `(m·ty .. m·ty + m, m·tx .. m·tx + m)` and reads the 6x6 input block whose corner is
//! `(m·ty − pad_y, m·tx − pad_x)`.
//!
//! Why: a 3x3 layer's GEMM multiply-adds fall to a quarter, a 5x5 layer's to 36 %; the
//! transforms that replace them are additions by small constants, linear in the data. Over
//! half of DispNet's arithmetic is in such layers (`cnv2b`, `cnv3b`–`cnv7b` and every `icnv`),
//! and so are the stride-1 input gradients.
//!
//! Per call: (1) the input is copied once into a zero-padded, channels-last plane, so a tile's
//! 6x6 block of a run of channels is contiguous; (2) the weights are transformed to
//! `U = G·g·Gᵀ`, laid out `[C_in][36][C_out]`; then (3) the tiles go in blocks (a fixed number
//! of tiles, fewer only where a thread would otherwise go without one), each block one task: every
//! tile's `V = Bᵀ·d·B` (`[tile][36][C_in]`), 36 GEMMs `M_ξ = V_ξ · U_ξ`, and every tile's
//! `Aᵀ·M·A` plus the bias written into the output. The transforms run on runs of [`LANES`]
//! channels so they compile to vector code.
//!
//! Rounding: the transforms scale by up to 8 and 1/24, so results differ from the GEMM
//! path's by a few units in the last place more than direct sums do; the tests hold them to
//! burn's convolution and, in f64, to im2col + GEMM.

use rayon::prelude::*;

use super::conv::{gemm_parallelism, matmul, Buffer, ConvGeometry, Element, SharedOut, View};

/// Inputs per tile side: `m + r − 1` of both F(4x4, 3x3) and F(2x2, 5x5).
const T: usize = 6;
/// Points of the transformed tile, one GEMM each.
const POINTS: usize = T * T;
/// Channels one transform step handles: a ymm register of f32.
pub const LANES: usize = 8;
/// Target elements of one block's transformed tiles (`tiles · 36 · max(C_in, C_out)`): about
/// 1 MiB of f32, so a block's `V` and `M` stay near the size of a core's L2 cache.
const BLOCK_ELEMENTS: usize = 1 << 18;
/// Fewest and most tiles per block: fewer rows would leave the GEMM's packing of `U_ξ`
/// uncovered by arithmetic; more buy nothing once `U_ξ`'s packing is spread.
const BLOCK_TILES: (usize, usize) = (16, 128);

/// Fewest input and output channels for the Winograd path: below it the transforms cost more
/// than the multiplies they save (DispNet's `icnv1`, 17 to 16 channels, is slower on it).
/// Layer timings: experiments/2026-12-22-winograd.md.
pub const MIN_CHANNELS: usize = 32;
/// Fewest tiles of a call: two blocks of the fewest tiles, so both cores of a small machine
/// get a block; below it (the deepest layers of one image) the transformed weights, 4x the
/// weights, cost more than the GEMMs save.
pub const MIN_TILES: usize = 2 * BLOCK_TILES.0;
/// The least share of a tile's outputs inside the plane: planes of 4x13 or 2x7 outputs
/// compute 19 % to 56 % of their tiles' outputs for nothing.
pub const MIN_COVERAGE: f64 = 0.85;

static ENABLED: super::Switch = super::Switch::new("MONOBA_WINOGRAD");

/// Switches the Winograd path on or off for the whole process (benchmarks compare the two
/// paths; `MONOBA_WINOGRAD=0` switches it off at start-up).
pub fn set_enabled(on: bool) {
    ENABLED.set(on);
}

/// Whether the Winograd path is on.
pub fn enabled() -> bool {
    ENABLED.is_on()
}

/// Output tile side for a kernel side `r`: F(4x4, 3x3) and F(2x2, 5x5).
fn tile_side(r: usize) -> Option<usize> {
    match r {
        3 => Some(4),
        5 => Some(2),
        _ => None,
    }
}

/// Whether [`conv2d`] can run `g` at all: a 3x3 or 5x5 stride-1 convolution whose padding
/// keeps every tile's block within `r − 1` pixels of the image.
pub fn fits(g: &ConvGeometry) -> bool {
    g.kernel[0] == g.kernel[1]
        && tile_side(g.kernel[0]).is_some()
        && g.stride == [1, 1]
        && g.padding[0] < g.kernel[0]
        && g.padding[1] < g.kernel[1]
        && g.channels_in > 0
        && g.channels_out > 0
        && g.output[0] > 0
        && g.output[1] > 0
}

/// Whether `g` on `images` images should run on the Winograd path (see [`MIN_CHANNELS`],
/// [`MIN_TILES`], [`MIN_COVERAGE`]).
pub fn suits(g: &ConvGeometry, images: usize) -> bool {
    if !(enabled() && fits(g)) || g.channels_in < MIN_CHANNELS || g.channels_out < MIN_CHANNELS {
        return false;
    }
    let lay = Layout::new(g);
    let covered = (lay.tiles_per_image() * lay.m * lay.m) as f64;
    images * lay.tiles_per_image() >= MIN_TILES
        && (g.output[0] * g.output[1]) as f64 >= MIN_COVERAGE * covered
}

fn c<E: Element>(v: f64) -> E {
    E::from(v).expect("a small constant")
}

type Lanes<E> = [E; LANES];

/// `Bᵀ · d` along one dimension of the tile, lane by lane.
#[inline(always)]
fn input_1d<E: Element>(d: &[Lanes<E>; T]) -> [Lanes<E>; T] {
    let (two, four, five) = (c::<E>(2.0), c::<E>(4.0), c::<E>(5.0));
    let mut r = [[E::zero(); LANES]; T];
    for l in 0..LANES {
        let [d0, d1, d2, d3, d4, d5] = [d[0][l], d[1][l], d[2][l], d[3][l], d[4][l], d[5][l]];
        r[0][l] = four * d0 - five * d2 + d4;
        r[1][l] = d3 + d4 - four * (d1 + d2);
        r[2][l] = four * (d1 - d2) + d4 - d3;
        r[3][l] = two * (d3 - d1) + d4 - d2;
        r[4][l] = two * (d1 - d3) + d4 - d2;
        r[5][l] = four * d1 - five * d3 + d5;
    }
    r
}

/// `Aᵀ · m` along one dimension of the tile, lane by lane: `M` = 4 outputs (F(4x4, 3x3)) or 2
/// (F(2x2, 5x5)).
#[inline(always)]
fn output_1d<E: Element, const M: usize>(m: &[Lanes<E>; T]) -> [Lanes<E>; M] {
    let (two, four, eight) = (c::<E>(2.0), c::<E>(4.0), c::<E>(8.0));
    let mut r = [[E::zero(); LANES]; M];
    for l in 0..LANES {
        let [m0, m1, m2, m3, m4, m5] = [m[0][l], m[1][l], m[2][l], m[3][l], m[4][l], m[5][l]];
        let (p12, n12, p34, n34) = (m1 + m2, m1 - m2, m3 + m4, m3 - m4);
        r[0][l] = m0 + p12 + p34;
        if M == 2 {
            r[1][l] = n12 + two * n34 + m5;
        } else {
            r[1][l] = n12 + two * n34;
            r[2][l] = p12 + four * p34;
            r[3][l] = n12 + eight * n34 + m5;
        }
    }
    r
}

/// `G · g` along one dimension of a 3- or 5-tap kernel.
fn weight_1d<E: Element>(g: &[E]) -> [E; T] {
    let (sixth, twelfth, quarter) = (c::<E>(1.0 / 6.0), c::<E>(1.0 / 12.0), c::<E>(0.25));
    let g0_24 = g[0] * c::<E>(1.0 / 24.0);
    match *g {
        [g0, g1, g2] => [
            g0 * quarter,
            -(g0 + g1 + g2) * sixth,
            -(g0 - g1 + g2) * sixth,
            g0_24 + g1 * twelfth + g2 * sixth,
            g0_24 - g1 * twelfth + g2 * sixth,
            g2,
        ],
        [g0, g1, g2, g3, g4] => {
            let (third, two_thirds) = (c::<E>(1.0 / 3.0), c::<E>(2.0 / 3.0));
            let (even, odd) = (g0 + g2 + g4, g1 + g3);
            [
                g0 * quarter,
                -(even + odd) * sixth,
                -(even - odd) * sixth,
                g0_24 + g1 * twelfth + g2 * sixth + g3 * third + g4 * two_thirds,
                g0_24 - g1 * twelfth + g2 * sixth - g3 * third + g4 * two_thirds,
                g4,
            ]
        }
        _ => unreachable!("Winograd kernels have 3 or 5 taps"),
    }
}

/// `U = G · g · Gᵀ` of every (input, output) channel pair, as `[C_in][36][C_out]`.
fn transform_weights<E: Element>(g: &ConvGeometry, weight: &[E]) -> Vec<E> {
    let (cin, cout, r) = (g.channels_in, g.channels_out, g.kernel[0]);
    let mut u = vec![E::zero(); cin * POINTS * cout];
    u.par_chunks_mut(POINTS * cout)
        .enumerate()
        .for_each(|(ci, uc)| {
            let mut taps = [E::zero(); 5];
            for co in 0..cout {
                let w = &weight[(co * cin + ci) * r * r..][..r * r];
                // G along each kernel column (over ky), then along each resulting row (kx).
                let mut cols = [[E::zero(); T]; 5];
                for (kx, col) in cols.iter_mut().enumerate().take(r) {
                    for ky in 0..r {
                        taps[ky] = w[ky * r + kx];
                    }
                    *col = weight_1d(&taps[..r]);
                }
                for i in 0..T {
                    for kx in 0..r {
                        taps[kx] = cols[kx][i];
                    }
                    for (j, v) in weight_1d(&taps[..r]).into_iter().enumerate() {
                        uc[(i * T + j) * cout + co] = v;
                    }
                }
            }
        });
    u
}

/// The tile grid and the padded input plane of one call.
struct Layout {
    /// Outputs per tile side: 4 for 3x3 kernels, 2 for 5x5.
    m: usize,
    /// Tiles per column and per row of one image.
    tiles: [usize; 2],
    /// Channels of the padded plane: `C_in` rounded up to [`LANES`].
    channels: usize,
    /// `[rows, columns]` of the padded plane: `m · tiles + 6 − m`.
    plane: [usize; 2],
}

impl Layout {
    /// Panics unless [`fits`]`(g)`.
    fn new(g: &ConvGeometry) -> Layout {
        let m = tile_side(g.kernel[0]).expect("a 3x3 or 5x5 kernel");
        let tiles = [g.output[0].div_ceil(m), g.output[1].div_ceil(m)];
        Layout {
            m,
            tiles,
            channels: g.channels_in.div_ceil(LANES) * LANES,
            plane: [tiles[0] * m + T - m, tiles[1] * m + T - m],
        }
    }

    fn plane_len(&self) -> usize {
        self.plane[0] * self.plane[1] * self.channels
    }

    fn tiles_per_image(&self) -> usize {
        self.tiles[0] * self.tiles[1]
    }
}

/// Copies the NCHW input into zero-padded channels-last planes (`[image][row][column][channel]`
/// with `pad` rows and columns of zeros before the image and zeros after it up to the plane).
fn padded_input<E: Element>(g: &ConvGeometry, lay: &Layout, images: usize, x: &[E]) -> Vec<E> {
    let [h, w] = g.input;
    let [py, px] = g.padding;
    let cin = g.channels_in;
    let row_len = lay.plane[1] * lay.channels;
    let mut xp = vec![E::zero(); images * lay.plane_len()];
    xp.par_chunks_mut(row_len).enumerate().for_each(|(r, row)| {
        let (b, yy) = (r / lay.plane[0], r % lay.plane[0]);
        let Some(y) = yy.checked_sub(py).filter(|&y| y < h) else {
            return;
        };
        for ci in 0..cin {
            let src = &x[((b * cin + ci) * h + y) * w..][..w];
            for (ix, &v) in src.iter().enumerate() {
                row[(ix + px) * lay.channels + ci] = v;
            }
        }
    });
    xp
}

/// `V = Bᵀ · d · B` of tiles `first .. first + count` (global indices over every image) into
/// `v` as `[tile][36][C_in]`.
#[inline(always)]
fn input_transform<E: Element>(
    g: &ConvGeometry,
    lay: &Layout,
    xp: &[E],
    first: usize,
    count: usize,
    v: &mut [E],
) {
    let cin = g.channels_in;
    let (cp, row_len) = (lay.channels, lay.plane[1] * lay.channels);
    for t in 0..count {
        let tile = first + t;
        let (b, rest) = (tile / lay.tiles_per_image(), tile % lay.tiles_per_image());
        let (ty, tx) = (rest / lay.tiles[1], rest % lay.tiles[1]);
        let corner = b * lay.plane_len() + ty * lay.m * row_len + tx * lay.m * cp;
        let vt = &mut v[t * POINTS * cin..][..POINTS * cin];
        for c0 in (0..cin).step_by(LANES) {
            let mut cols = [[[E::zero(); LANES]; T]; T];
            for j in 0..T {
                let mut d = [[E::zero(); LANES]; T];
                for (i, di) in d.iter_mut().enumerate() {
                    let at = corner + i * row_len + j * cp + c0;
                    di.copy_from_slice(&xp[at..at + LANES]);
                }
                for (ci, ri) in cols.iter_mut().zip(input_1d(&d)) {
                    ci[j] = ri;
                }
            }
            let n = LANES.min(cin - c0);
            for (i, row) in cols.iter().enumerate() {
                let r = input_1d(row);
                for (j, rj) in r.iter().enumerate() {
                    vt[(i * T + j) * cin + c0..][..n].copy_from_slice(&rj[..n]);
                }
            }
        }
    }
}

/// `Aᵀ · M · A` plus the bias of tiles `first .. first + count` from `m` (`[tile][36][C_out]`)
/// into their places of the NCHW output behind `y`; `M` is the layout's tile side.
///
/// # Safety
/// `y` must point to the whole `[images, C_out, Ho, Wo]` output, and no other thread may touch
/// these tiles' outputs meanwhile.
#[inline(always)]
unsafe fn output_transform<E: Element, const M: usize>(
    g: &ConvGeometry,
    lay: &Layout,
    m: &[E],
    bias: Option<&[E]>,
    first: usize,
    count: usize,
    y: SharedOut<E>,
) {
    let cout = g.channels_out;
    let [oh, ow] = g.output;
    assert_eq!(lay.m, M, "winograd: output transform of another tile size");
    for t in 0..count {
        let tile = first + t;
        let (b, rest) = (tile / lay.tiles_per_image(), tile % lay.tiles_per_image());
        let (ty, tx) = (rest / lay.tiles[1], rest % lay.tiles[1]);
        let (rows, cols) = (M.min(oh - ty * M), M.min(ow - tx * M));
        let mt = &m[t * POINTS * cout..][..POINTS * cout];
        for k0 in (0..cout).step_by(LANES) {
            let n = LANES.min(cout - k0);
            let mut half = [[[E::zero(); LANES]; T]; M];
            for j in 0..T {
                let mut col = [[E::zero(); LANES]; T];
                for (i, ci) in col.iter_mut().enumerate() {
                    ci[..n].copy_from_slice(&mt[(i * T + j) * cout + k0..][..n]);
                }
                for (hi, ri) in half.iter_mut().zip(output_1d::<E, M>(&col)) {
                    hi[j] = ri;
                }
            }
            let mut lanes_bias = [E::zero(); LANES];
            if let Some(bias) = bias {
                lanes_bias[..n].copy_from_slice(&bias[k0..k0 + n]);
            }
            for (i, row) in half.iter().enumerate().take(rows) {
                let out = output_1d::<E, M>(row);
                for (l, &bl) in lanes_bias.iter().enumerate().take(n) {
                    let plane = (b * cout + k0 + l) * oh * ow + (ty * M + i) * ow + tx * M;
                    for (j, oj) in out.iter().enumerate().take(cols) {
                        // SAFETY: `(ty·m + i, tx·m + j)` is inside the output plane (rows and
                        // cols are clipped to it) of channel `k0 + l < C_out` of image
                        // `b < images`, and this tile belongs to this task alone.
                        unsafe { *y.get().add(plane + j) = oj[l] + bl };
                    }
                }
            }
        }
    }
}

/// Tiles per block for `g` and `total` tiles (see [`BLOCK_ELEMENTS`]): fewer where that
/// leaves a thread without a block, since 36 small GEMMs spread over the pool cost more in
/// hand-offs than they gain.
fn block_tiles(g: &ConvGeometry, total: usize, threads: usize) -> usize {
    let widest = POINTS * g.channels_in.max(g.channels_out);
    let by_cache = (BLOCK_ELEMENTS / widest).clamp(BLOCK_TILES.0, BLOCK_TILES.1);
    if total.div_ceil(by_cache) >= threads {
        by_cache
    } else {
        total.div_ceil(threads.max(1)).max(BLOCK_TILES.0)
    }
}

/// The 3x3 or 5x5 stride-1 convolution `x [images, C_in, H, W]` → `y [images, C_out, Ho, Wo]`
/// (plus `bias [C_out]`), every output overwritten. Panics unless [`fits`]`(g)`.
pub fn conv2d<E: Element>(
    g: &ConvGeometry,
    images: usize,
    x: &[E],
    weight: &[E],
    bias: Option<&[E]>,
    y: &mut [E],
) {
    assert!(
        fits(g),
        "winograd: {g:?} is not a 3x3 or 5x5 stride-1 convolution"
    );
    let [h, w] = g.input;
    let (cin, cout) = (g.channels_in, g.channels_out);
    assert_eq!(x.len(), images * cin * h * w, "winograd: input size");
    assert_eq!(weight.len(), cout * g.patch_len(), "winograd: weight size");
    assert_eq!(
        y.len(),
        images * cout * g.output[0] * g.output[1],
        "winograd: output size"
    );
    if let Some(b) = bias {
        assert_eq!(b.len(), cout, "winograd: bias size");
    }
    if images == 0 {
        return;
    }
    let lay = Layout::new(g);
    let xp = padded_input(g, &lay, images, x);
    let u = transform_weights(g, weight);
    let total = images * lay.tiles_per_image();
    let per_block = block_tiles(g, total, rayon::current_num_threads());
    let blocks = total.div_ceil(per_block);
    let parallelism = gemm_parallelism(blocks);
    let out = SharedOut(y.as_mut_ptr());
    (0..blocks).into_par_iter().for_each(|blk| {
        let first = blk * per_block;
        let count = per_block.min(total - first);
        let mut v = Buffer::take();
        v.resize(count * POINTS * cin, E::zero());
        let mut m = Buffer::take();
        m.resize(count * POINTS * cout, E::zero());
        with_wide_simd!(input_transform(g, &lay, &xp, first, count, &mut v));
        for p in 0..POINTS {
            matmul(
                &mut m[p * cout..],
                POINTS * cout,
                View::strided(&v[p * cin..], count, cin, POINTS * cin),
                View::strided(&u[p * cout..], cin, cout, POINTS * cout),
                false,
                parallelism,
            );
        }
        // SAFETY: `out` points to the whole output (its length checked above), `y` stays
        // mutably borrowed until every task has finished, and blocks cover disjoint tiles.
        #[allow(unused_unsafe)] // the macro's wide path is inside an unsafe block already
        let () = with_wide_simd!(unsafe {
            if lay.m == 4 {
                output_transform::<E, 4>(g, &lay, &m, bias, first, count, out)
            } else {
                output_transform::<E, 2>(g, &lay, &m, bias, first, count, out)
            }
        });
    });
}

#[cfg(test)]
mod tests {
    use super::super::conv::tests::{largest_difference, values};
    use super::*;

    /// The three 1-D transforms compose to a 3-tap correlation of 6 inputs at 4 outputs and a
    /// 5-tap one at 2.
    #[test]
    fn the_transforms_compute_a_correlation_of_six_inputs() {
        let d = values(3, T);
        for taps in [3, 5] {
            let k = values(4, taps);
            let u = weight_1d(&k);
            let lanes: [Lanes<f64>; T] = std::array::from_fn(|i| [d[i]; LANES]);
            let v = input_1d(&lanes);
            let prod: [Lanes<f64>; T] = std::array::from_fn(|i| [u[i] * v[i][0]; LANES]);
            let y: Vec<f64> = if taps == 3 {
                output_1d::<f64, 4>(&prod).iter().map(|o| o[0]).collect()
            } else {
                output_1d::<f64, 2>(&prod).iter().map(|o| o[0]).collect()
            };
            assert_eq!(y.len(), T + 1 - taps);
            for (o, yo) in y.iter().enumerate() {
                let reference: f64 = (0..taps).map(|t| d[o + t] * k[t]).sum();
                assert!(
                    (yo - reference).abs() < 1e-14,
                    "{taps} taps, output {o}: {yo} against {reference}"
                );
            }
        }
    }

    /// Against im2col + GEMM in f64 (transforms are exact up to rounding there), 3x3 and 5x5:
    /// no, same, the largest and asymmetric padding, planes not a multiple of the tile,
    /// channels not a multiple of the lanes, several images, several blocks with a partial
    /// last one, one channel, and a one-pixel input.
    #[test]
    fn winograd_equals_im2col_in_f64() {
        // (channels, kernel side, padding, input size, images)
        type Case = ([usize; 2], usize, [(usize, usize); 2], [usize; 2], usize);
        let cases: &[Case] = &[
            ([16, 16], 3, [(1, 1), (1, 1)], [8, 8], 1),
            ([17, 9], 3, [(1, 1), (1, 1)], [13, 22], 2),
            ([3, 20], 3, [(0, 0), (0, 0)], [11, 9], 1),
            ([1, 1], 3, [(2, 2), (2, 2)], [5, 7], 3),
            ([9, 5], 3, [(0, 2), (1, 0)], [10, 15], 1),
            ([24, 40], 3, [(1, 1), (1, 1)], [30, 41], 2),
            ([2, 3], 3, [(1, 1), (1, 1)], [1, 1], 2),
            ([16, 16], 5, [(2, 2), (2, 2)], [8, 8], 1),
            ([17, 9], 5, [(2, 2), (2, 2)], [13, 22], 2),
            ([3, 20], 5, [(0, 0), (0, 0)], [11, 9], 1),
            ([2, 1], 5, [(4, 4), (4, 4)], [3, 5], 3),
            ([9, 5], 5, [(0, 3), (4, 1)], [10, 15], 1),
            ([2, 3], 5, [(2, 2), (2, 2)], [1, 1], 2),
        ];
        for &(channels, r, padding, input, images) in cases {
            let g = ConvGeometry::convolution(channels, [r, r], [1, 1], padding, input);
            assert!(fits(&g), "{g:?}");
            let x = values(1, images * channels[0] * input[0] * input[1]);
            let w = values(2, channels[0] * channels[1] * r * r);
            let b = values(5, channels[1]);
            let mut reference = vec![f64::NAN; images * channels[1] * g.output[0] * g.output[1]];
            super::super::conv::conv2d_by_gemm(&g, images, &x, &w, Some(&b), &mut reference);
            let mut ours = vec![f64::NAN; reference.len()];
            conv2d(&g, images, &x, &w, Some(&b), &mut ours);
            let worst = largest_difference(&ours, &reference);
            assert!(worst < 1e-12, "{g:?} x{images}: largest difference {worst}");
        }
    }
}
