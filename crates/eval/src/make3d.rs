//! Make3D evaluation, the protocol posted in monodepth2 issue #89 and used by every
//! self-supervised paper since:
//!
//! - ground truth: `Position3DGrid[:, :, 3]` (55x305, metres) of `depth_sph_corr-*.mat`, rows
//!   17:38 (`(55 − 21) // 2 : (55 + 21) // 2`), i.e. 21x305;
//! - input image: rows 710:1562 of the 2272x1704 image (a 2:1 central crop, [`IMAGE_ROWS`]);
//! - the predicted depth is resized *nearest* to 21x305; mask `0 < gt < 70`; per-image median
//!   scaling; predictions capped at 70 m;
//! - abs_rel, sq_rel, rmse, and rmse_log with log10.

use std::path::Path;

use serde::Serialize;

use crate::depth::median;
use crate::resize::nearest;
use crate::{DepthMap, EvalError, Result};

/// The Make3D laser grid: 55 x 305 (`Position3DGrid` is 55 x 305 x 4).
pub const GRID_SHAPE: (usize, usize) = (55, 305);
/// Ground-truth rows kept: `(55 - 21) // 2 .. (55 + 21) // 2`.
pub const GT_ROWS: std::ops::Range<usize> = 17..38;
/// Image rows kept: `(2272 - 1704 // 2) // 2 .. (2272 + 1704 // 2) // 2` (a 2:1 crop).
pub const IMAGE_ROWS: std::ops::Range<usize> = 710..1562;
/// Depth cap of the protocol, metres.
pub const MAX_DEPTH: f64 = 70.0;

/// Reads `Position3DGrid[:, :, 3]` of a Make3D `.mat` (v5, compressed or not) as a 55x305 map.
pub fn read_make3d_depth(path: &Path) -> Result<DepthMap> {
    let bytes = std::fs::read(path).map_err(|e| EvalError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    parse_make3d_depth(path, &bytes)
}

/// [`read_make3d_depth`] of `bytes`, the contents of the `.mat` file `path` (named in errors).
pub fn parse_make3d_depth(path: &Path, bytes: &[u8]) -> Result<DepthMap> {
    let bad = |message: String| EvalError::BadArray {
        path: path.to_path_buf(),
        message,
    };
    check_mat_layout(bytes).map_err(|e| bad(format!("damaged MATLAB v5 .mat file: {e}")))?;
    let mat = matfile::MatFile::parse(bytes)
        .map_err(|e| bad(format!("not a readable MATLAB v5 .mat file: {e}")))?;
    let array = mat
        .find_by_name("Position3DGrid")
        .ok_or_else(|| bad("no array named `Position3DGrid`".to_string()))?;
    let size = array.size();
    // Every Make3D test grid is 55 x 305 x 4; any other size is not one, and evaluating it
    // would crop and compare the wrong pixels.
    if size.as_slice() != [GRID_SHAPE.0, GRID_SHAPE.1, 4] {
        return Err(bad(format!(
            "`Position3DGrid` has size {size:?}, expected [{}, {}, 4]",
            GRID_SHAPE.0, GRID_SHAPE.1
        )));
    }
    let (rows, cols) = (size[0], size[1]);
    // `check_mat_layout` bounds every dimension product by i32::MAX, so these cannot overflow.
    let plane = rows * cols;
    let depth = 3 * plane..4 * plane;
    let short = |len: usize| {
        bad(format!(
            "`Position3DGrid` of size {size:?} holds only {len} values"
        ))
    };
    let values: Vec<f64> = match array.data() {
        matfile::NumericData::Double { real, .. } => {
            real.get(depth).ok_or_else(|| short(real.len()))?.to_vec()
        }
        matfile::NumericData::Single { real, .. } => real
            .get(depth)
            .ok_or_else(|| short(real.len()))?
            .iter()
            .map(|&v| v as f64)
            .collect(),
        _ => {
            return Err(bad(
                "`Position3DGrid` is not a double or single array".to_string()
            ))
        }
    };
    // MATLAB is column-major: element (r, c) of the plane is at c * rows + r.
    let mut data = vec![0.0f32; plane];
    for c in 0..cols {
        for r in 0..rows {
            data[r * cols + c] = values[c * rows + r] as f32;
        }
    }
    Ok(DepthMap {
        height: rows,
        width: cols,
        data,
    })
}

/// MAT-file element types (MathWorks, "MAT-File Format", Level 5): a matrix, a zlib-compressed
/// element, and the 32-bit integers of a matrix's dimensions.
const MI_INT32: u32 = 5;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

/// The most one compressed element may inflate to: a whole 55x305x4 double grid is 537 kB.
const MAX_MAT_INFLATED: u64 = 64 << 20;

/// Walks the elements of a MATLAB v5 file before `matfile` parses it, refusing what that crate
/// would panic on or over-allocate for: an element or sub-element declaring more bytes than
/// follow it, array dimensions that are negative or whose product overflows `i32`, and a
/// compressed element inflating past [`MAX_MAT_INFLATED`]. What it cannot read as a v5 file
/// is left to `matfile`'s own errors.
fn check_mat_layout(bytes: &[u8]) -> std::result::Result<(), String> {
    let Some(flag) = bytes.get(126..128) else {
        return Ok(());
    };
    let little = match flag {
        b"IM" => true,
        b"MI" => false,
        _ => return Ok(()),
    };
    check_elements(&bytes[128..], little, true)
}

fn u32_at(b: &[u8], little: bool) -> u32 {
    let a = [b[0], b[1], b[2], b[3]];
    if little {
        u32::from_le_bytes(a)
    } else {
        u32::from_be_bytes(a)
    }
}

/// `(type, payload, rest)` of the element at the start of `b`; `None` at the end or where no
/// tag can be read (`matfile` reports those).
type Element<'a> = (u32, &'a [u8], &'a [u8]);

fn element(b: &[u8], little: bool) -> std::result::Result<Option<Element<'_>>, String> {
    if b.len() < 8 {
        return Ok(None);
    }
    let first = u32_at(b, little);
    if first & 0xFFFF_0000 != 0 {
        // The small format: up to 4 bytes of data inside the 8-byte tag.
        let size = (first >> 16) as usize;
        return Ok((size <= 4).then(|| (first & 0xFFFF, &b[4..4 + size], &b[8..])));
    }
    let size = u32_at(&b[4..], little) as usize;
    let rest = &b[8..];
    if size > rest.len() {
        return Err(format!(
            "an element of type {first} declares {size} bytes, {} follow it",
            rest.len()
        ));
    }
    let padded = if first == MI_COMPRESSED {
        size
    } else {
        size.div_ceil(8) * 8
    };
    Ok(Some((
        first,
        &rest[..size],
        &rest[padded.min(rest.len())..],
    )))
}

fn check_elements(mut b: &[u8], little: bool, top: bool) -> std::result::Result<(), String> {
    while let Some((kind, payload, rest)) = element(b, little)? {
        match kind {
            MI_MATRIX => check_matrix(payload, little)?,
            MI_COMPRESSED if top => {
                use std::io::Read;
                let mut inflated = Vec::new();
                flate2::read::ZlibDecoder::new(payload)
                    .take(MAX_MAT_INFLATED + 1)
                    .read_to_end(&mut inflated)
                    .map_err(|e| format!("a compressed element is not a zlib stream ({e})"))?;
                if inflated.len() as u64 > MAX_MAT_INFLATED {
                    return Err(format!(
                        "a compressed element inflates past {MAX_MAT_INFLATED} bytes"
                    ));
                }
                check_elements(&inflated, little, false)?;
            }
            _ => {}
        }
        b = rest;
    }
    Ok(())
}

/// The sub-elements of a matrix: flags, dimensions, name, data; each must fit, and the
/// dimensions must count elements `matfile` can hold.
fn check_matrix(mut b: &[u8], little: bool) -> std::result::Result<(), String> {
    let mut index = 0;
    while let Some((kind, payload, rest)) = element(b, little)? {
        if index == 1 && kind == MI_INT32 {
            let dims: Vec<i32> = payload
                .chunks_exact(4)
                .map(|d| u32_at(d, little) as i32)
                .collect();
            // `matfile` multiplies them in i32 in file order: every partial product must fit.
            let count = dims
                .iter()
                .try_fold(1i32, |n, &d| (d >= 0).then(|| n.checked_mul(d)).flatten());
            if count.is_none() {
                return Err(format!(
                    "array dimensions {dims:?} are negative or count more than {} elements",
                    i32::MAX
                ));
            }
        }
        index += 1;
        b = rest;
    }
    Ok(())
}

/// The evaluated part of a 55x305 ground-truth grid: rows 17:38.
pub fn crop_ground_truth(grid: &DepthMap) -> DepthMap {
    let rows = GT_ROWS.start.min(grid.height)..GT_ROWS.end.min(grid.height);
    DepthMap {
        height: rows.len(),
        width: grid.width,
        data: grid.data[rows.start * grid.width..rows.end * grid.width].to_vec(),
    }
}

/// The four Make3D metrics (log10 in rmse_log).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Make3dMetrics {
    pub abs_rel: f64,
    pub sq_rel: f64,
    pub rmse: f64,
    pub rmse_log10: f64,
}

impl Make3dMetrics {
    pub const NAMES: [&'static str; 4] = ["abs_rel", "sq_rel", "rmse", "rmse_log10"];

    pub fn values(&self) -> [f64; 4] {
        [self.abs_rel, self.sq_rel, self.rmse, self.rmse_log10]
    }
}

/// Evaluates one image: `gt` is the cropped 21x305 grid, `pred_depth` a depth map of any size.
pub fn evaluate_image(index: usize, gt: &DepthMap, pred_depth: &DepthMap) -> Result<Make3dMetrics> {
    let pred = nearest(pred_depth, gt.height, gt.width);
    let (g, mut p): (Vec<f64>, Vec<f64>) = gt
        .data
        .iter()
        .zip(&pred.data)
        .filter(|(&d, _)| d > 0.0 && (d as f64) < MAX_DEPTH)
        .map(|(&d, &q)| (d as f64, q as f64))
        .unzip();
    if g.is_empty() {
        return Err(EvalError::EmptyMask { index });
    }
    // The published script would turn these into NaN metrics or a division by zero.
    let is_broken = |v: &f64| !(v.is_finite() && *v > 0.0);
    let broken = p.iter().filter(|v| is_broken(v)).count();
    if let Some(first) = p.iter().find(|v| is_broken(v)) {
        return Err(EvalError::BadPrediction {
            index,
            message: format!(
                "{broken} of {} evaluated pixels have a non-finite or non-positive depth \
                 (the first is {first})",
                p.len()
            ),
        });
    }
    let ratio = median(&mut g.clone()) / median(&mut p.clone());
    for v in &mut p {
        *v *= ratio;
        if *v > MAX_DEPTH {
            *v = MAX_DEPTH;
        }
    }
    let n = g.len() as f64;
    let mut m = Make3dMetrics::default();
    let (mut se, mut sle) = (0.0, 0.0);
    for (&gv, &pv) in g.iter().zip(&p) {
        let d = gv - pv;
        se += d * d;
        let dl = gv.log10() - pv.log10();
        sle += dl * dl;
        m.abs_rel += d.abs() / gv;
        m.sq_rel += d * d / gv;
    }
    m.abs_rel /= n;
    m.sq_rel /= n;
    m.rmse = (se / n).sqrt();
    m.rmse_log10 = (sle / n).sqrt();
    Ok(m)
}

/// Mean Make3D metrics over images; `gt_grids` are full 55x305 grids, `pred_depths` depths.
pub fn evaluate(gt_grids: &[DepthMap], pred_depths: &[DepthMap]) -> Result<Make3dMetrics> {
    if gt_grids.len() != pred_depths.len() || gt_grids.is_empty() {
        return Err(EvalError::Mismatch(format!(
            "{} predictions for {} Make3D ground-truth files",
            pred_depths.len(),
            gt_grids.len()
        )));
    }
    let all = gt_grids
        .iter()
        .zip(pred_depths)
        .enumerate()
        .map(|(i, (g, p))| evaluate_image(i, &crop_ground_truth(g), p))
        .collect::<Result<Vec<_>>>()?;
    let n = all.len() as f64;
    let mut mean = Make3dMetrics::default();
    for m in &all {
        mean.abs_rel += m.abs_rel / n;
        mean.sq_rel += m.sq_rel / n;
        mean.rmse += m.rmse / n;
        mean.rmse_log10 += m.rmse_log10 / n;
    }
    Ok(mean)
}
