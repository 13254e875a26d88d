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
    let file = std::fs::File::open(path).map_err(|e| EvalError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let bad = |message: String| EvalError::BadArray {
        path: path.to_path_buf(),
        message,
    };
    let mat = matfile::MatFile::parse(file)
        .map_err(|e| bad(format!("not a readable MATLAB v5 .mat file: {e}")))?;
    let array = mat
        .find_by_name("Position3DGrid")
        .ok_or_else(|| bad("no array named `Position3DGrid`".to_string()))?;
    let size = array.size();
    if size.len() != 3 || size[2] < 4 {
        return Err(bad(format!(
            "`Position3DGrid` has size {size:?}, expected [55, 305, 4]"
        )));
    }
    let (rows, cols) = (size[0], size[1]);
    let plane = rows * cols;
    let values: Vec<f64> = match array.data() {
        matfile::NumericData::Double { real, .. } => real[3 * plane..4 * plane].to_vec(),
        matfile::NumericData::Single { real, .. } => real[3 * plane..4 * plane]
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
