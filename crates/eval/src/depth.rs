//! KITTI Eigen-split depth evaluation, as monodepth2's `evaluate_depth.py`:
//!
//! 1. resize each prediction to its ground truth's size bilinearly (OpenCV semantics; the
//!    disparity is resized, then inverted, by default);
//! 2. mask `min_depth < gt < max_depth` (1e-3, 80 m) and the Garg crop (rows
//!    0.40810811–0.99189189, cols 0.03594771–0.96405229 of the GT size, truncated to integers);
//! 3. scale by a fixed factor, then per image by `median(gt) / median(pred)` (median scaling);
//! 4. clamp to `[min_depth, max_depth]`;
//! 5. abs_rel, sq_rel, rmse, rmse_log, δ < 1.25, 1.25², 1.25³ per image, averaged over images.
//!
//! Medians follow numpy (the mean of the two middle values for an even count).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::resize::BilinearSampler;
use crate::{DepthMap, EvalError, Result};

/// Garg et al. (2016) crop as fractions of the GT height and width (monodepth2
/// `evaluate_depth.py`): top, bottom, left, right.
pub const GARG_CROP: [f64; 4] = [0.40810811, 0.99189189, 0.03594771, 0.96405229];
/// Eigen et al. (2014) crop (monodepth's `evaluation_utils`): top, bottom, left, right.
pub const EIGEN_CROP: [f64; 4] = [0.3324324, 0.91351351, 0.0359477, 0.96405229];
/// Depth bounds of the KITTI protocol, metres (monodepth2 `MIN_DEPTH`, `MAX_DEPTH`).
pub const KITTI_MIN_DEPTH: f64 = 1e-3;
pub const KITTI_MAX_DEPTH: f64 = 80.0;
/// Inner edges of the depth ranges of the by-range breakdown, metres: < 5, 5–10, 10–20, 20–40
/// and 40–`max_depth` m, the ranges of the error-by-depth study
/// (experiments/2026-12-14-error-by-depth.md) and of the quality issue's goals.
pub const DEPTH_RANGE_EDGES: [f64; 4] = [5.0, 10.0, 20.0, 40.0];
/// Number of ranges of [`DEPTH_RANGE_EDGES`].
pub const DEPTH_RANGES: usize = DEPTH_RANGE_EDGES.len() + 1;

/// The range of [`DEPTH_RANGE_EDGES`] that ground-truth depth `gt` falls in.
pub fn depth_range(gt: f64) -> usize {
    DEPTH_RANGE_EDGES.iter().take_while(|&&e| gt >= e).count()
}

/// What the prediction maps hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub enum PredKind {
    /// Inverse depth (any scale): resized, then inverted (monodepth2).
    #[default]
    Disparity,
    /// Depth (any scale): resized as depth.
    Depth,
}

/// Which crop of the GT frame is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub enum Crop {
    /// Garg et al. crop: the one every Eigen-split number since 2016 uses.
    #[default]
    Garg,
    /// Eigen et al. crop.
    Eigen,
    /// The whole frame.
    Full,
}

impl Crop {
    /// (top, bottom, left, right) in pixels for a GT size, as `np.array([...]).astype(np.int32)`.
    pub fn bounds(self, height: usize, width: usize) -> (usize, usize, usize, usize) {
        let f = match self {
            Crop::Garg => GARG_CROP,
            Crop::Eigen => EIGEN_CROP,
            Crop::Full => return (0, height, 0, width),
        };
        let (h, w) = (height as f64, width as f64);
        (
            (f[0] * h) as usize,
            (f[1] * h) as usize,
            (f[2] * w) as usize,
            (f[3] * w) as usize,
        )
    }
}

/// How predictions are brought to metric scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Scaling {
    /// Per-image `median(gt) / median(pred)` (monocular methods; the default).
    Median,
    /// One fixed factor for every image (stereo-trained methods use 5.4).
    Fixed(f64),
    /// The predictions are metric already.
    None,
}

/// Options of the protocol; [`DepthEvalOptions::default`] is the published one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DepthEvalOptions {
    pub pred_kind: PredKind,
    pub min_depth: f64,
    pub max_depth: f64,
    pub crop: Crop,
    pub scaling: Scaling,
}

impl Default for DepthEvalOptions {
    fn default() -> Self {
        Self {
            pred_kind: PredKind::Disparity,
            min_depth: KITTI_MIN_DEPTH,
            max_depth: KITTI_MAX_DEPTH,
            crop: Crop::Garg,
            scaling: Scaling::Median,
        }
    }
}

impl DepthEvalOptions {
    /// Checks the option values once, before any work.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: f64, reason: &str| EvalError::BadOption {
            name,
            value: value.to_string(),
            reason: reason.to_string(),
        };
        if !(self.min_depth.is_finite() && self.min_depth > 0.0) {
            return Err(bad(
                "min_depth",
                self.min_depth,
                "must be a positive number",
            ));
        }
        if !(self.max_depth.is_finite() && self.max_depth > self.min_depth) {
            return Err(bad(
                "max_depth",
                self.max_depth,
                "must be finite and above min_depth",
            ));
        }
        if let Scaling::Fixed(f) = self.scaling {
            if !(f.is_finite() && f > 0.0) {
                return Err(bad("scale factor", f, "must be a positive number"));
            }
        }
        Ok(())
    }
}

/// The seven standard metrics.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, serde::Deserialize)]
pub struct DepthMetrics {
    pub abs_rel: f64,
    pub sq_rel: f64,
    pub rmse: f64,
    pub rmse_log: f64,
    pub a1: f64,
    pub a2: f64,
    pub a3: f64,
}

impl DepthMetrics {
    /// Column names, in the order of the published tables.
    pub const NAMES: [&'static str; 7] =
        ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"];

    pub fn values(&self) -> [f64; 7] {
        [
            self.abs_rel,
            self.sq_rel,
            self.rmse,
            self.rmse_log,
            self.a1,
            self.a2,
            self.a3,
        ]
    }

    /// monodepth2 `compute_errors` on paired valid pixels (f64 accumulation).
    pub fn compute(gt: &[f64], pred: &[f64]) -> Self {
        assert_eq!(
            gt.len(),
            pred.len(),
            "compute: {} gt vs {} pred values",
            gt.len(),
            pred.len()
        );
        Self::from_pairs(gt.iter().copied().zip(pred.iter().copied()))
    }

    /// [`DepthMetrics::compute`] on (gt, pred) pairs.
    pub fn from_pairs(pairs: impl Iterator<Item = (f64, f64)>) -> Self {
        let mut m = Self::default();
        let (mut se, mut sle, mut n) = (0.0, 0.0, 0usize);
        for (g, p) in pairs {
            let thresh = (g / p).max(p / g);
            m.a1 += f64::from(thresh < 1.25);
            m.a2 += f64::from(thresh < 1.25 * 1.25);
            m.a3 += f64::from(thresh < 1.25 * 1.25 * 1.25);
            let d = g - p;
            se += d * d;
            let dl = (g / p).ln(); // = ln g - ln p, one logarithm
            sle += dl * dl;
            m.abs_rel += d.abs() / g;
            m.sq_rel += d * d / g;
            n += 1;
        }
        let n = n as f64;
        m.a1 /= n;
        m.a2 /= n;
        m.a3 /= n;
        m.abs_rel /= n;
        m.sq_rel /= n;
        m.rmse = (se / n).sqrt();
        m.rmse_log = (sle / n).sqrt();
        m
    }

    /// The mean over images.
    pub fn mean(all: &[Self]) -> Self {
        let n = all.len() as f64;
        let mut sum = [0.0; 7];
        for m in all {
            for (s, v) in sum.iter_mut().zip(m.values()) {
                *s += v;
            }
        }
        let v = sum.map(|s| s / n);
        Self {
            abs_rel: v[0],
            sq_rel: v[1],
            rmse: v[2],
            rmse_log: v[3],
            a1: v[4],
            a2: v[5],
            a3: v[6],
        }
    }
}

/// numpy's median of `key` over a non-empty slice (reorders it; linear-time selection).
pub fn median_by<T>(values: &mut [T], key: impl Fn(&T) -> f64) -> f64 {
    let n = values.len();
    let cmp = |a: &T, b: &T| key(a).total_cmp(&key(b));
    let (lower, mid, _) = values.select_nth_unstable_by(n / 2, cmp);
    let mid = key(mid);
    if n % 2 == 1 {
        mid
    } else {
        let below = lower.iter().map(&key).fold(f64::NEG_INFINITY, f64::max);
        0.5 * (below + mid)
    }
}

/// numpy's median of a non-empty slice (reorders it; linear-time selection).
pub fn median(values: &mut [f64]) -> f64 {
    median_by(values, |v| *v)
}

/// The result of one image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImageResult {
    pub metrics: DepthMetrics,
    /// The median-scaling ratio applied (1 without median scaling).
    pub scale_ratio: f64,
    /// What median scaling would multiply the (fixed-scaled) prediction by: 1 for a
    /// prediction whose scale is right, so it measures the error of a metric scale (from the
    /// camera height, say) against the per-image oracle.
    pub oracle_ratio: f64,
    pub valid_pixels: usize,
    /// Per depth range ([`DEPTH_RANGE_EDGES`], by ground truth): the sum of the pixels'
    /// abs_rel and their count, after this image's scaling and clamping.
    pub by_range: [RangeSum; DEPTH_RANGES],
}

/// Sums of one depth range of one image (see [`ImageResult::by_range`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RangeSum {
    pub abs_rel_sum: f64,
    pub pixels: usize,
}

/// abs_rel of one depth range over a split, pooled over its pixels (images hold different
/// shares of each range, and some none).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeResult {
    /// Ground-truth depth bounds, metres: `min ≤ gt < max`.
    pub min: f64,
    pub max: f64,
    /// Mean abs_rel of the range's pixels; `None` when it has none.
    pub abs_rel: Option<f64>,
    /// The range's share of the split's evaluated pixels.
    pub share: f64,
}

/// The result over a split.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DepthReport {
    pub options: DepthEvalOptions,
    pub images: usize,
    pub mean: DepthMetrics,
    /// Median of the per-image ratios, and the std of `ratios / median` (monodepth2's print).
    pub ratio_median: Option<f64>,
    pub ratio_std: Option<f64>,
    /// Without median scaling: the median over images of the oracle ratio, and of
    /// `|oracle ratio − 1|` (the relative error of the prediction's own scale).
    pub oracle_ratio_median: Option<f64>,
    pub oracle_error_median: Option<f64>,
    /// abs_rel by ground-truth depth range ([`DEPTH_RANGE_EDGES`]).
    pub by_range: Vec<RangeResult>,
    pub per_image: Vec<ImageResult>,
}

/// Evaluates one image; `index` is for error messages.
pub fn evaluate_image(
    index: usize,
    gt: &DepthMap,
    pred: &DepthMap,
    options: &DepthEvalOptions,
) -> Result<ImageResult> {
    // Only the GT pixels are needed: sample the resized prediction there (same arithmetic as
    // resizing the whole frame).
    let sampler = BilinearSampler::new(pred.height, pred.width, gt.height, gt.width);
    let (top, bottom, left, right) = options.crop.bounds(gt.height, gt.width);
    // (gt, pred depth) pairs: kept together so both medians can be found by reordering one
    // buffer, with no copies (the metrics are sums over pairs, so order does not matter).
    let mut pairs: Vec<(f64, f64)> = Vec::with_capacity(16_384);
    let mut broken = 0usize;
    // (row, column, predicted value) of the first pixel that cannot be evaluated.
    let mut first_broken: Option<(usize, usize, f64)> = None;
    // KITTI lidar GT is ~95 % empty: skip all-zero runs of 16 pixels in one vectorised test.
    const RUN: usize = 16;
    let right = right.min(gt.width);
    for r in top..bottom.min(gt.height) {
        let row = &gt.data[r * gt.width..(r + 1) * gt.width];
        let mut c = left;
        while c < right {
            let end = (c + RUN).min(right);
            // OR of the bit patterns: zero only if all 16 are +0.0; vectorises, unlike `all`.
            if row[c..end].iter().fold(0u32, |acc, d| acc | d.to_bits()) == 0 {
                c = end;
                continue;
            }
            for (k, &d) in row[c..end].iter().enumerate() {
                let d = d as f64;
                if d > options.min_depth && d < options.max_depth {
                    let v = sampler.sample(pred, r, c + k) as f64;
                    let depth = match options.pred_kind {
                        PredKind::Disparity => 1.0 / v,
                        PredKind::Depth => v,
                    };
                    if !(depth.is_finite() && depth > 0.0) {
                        broken += 1;
                        first_broken.get_or_insert((r, c + k, v));
                    }
                    pairs.push((d, depth));
                }
            }
            c = end;
        }
    }
    if pairs.is_empty() {
        return Err(EvalError::EmptyMask { index });
    }
    if let Some((row, column, value)) = first_broken {
        return Err(EvalError::BadPrediction {
            index,
            message: format!(
                "{broken} of {} evaluated pixels have a non-finite or non-positive {} \
                 (the first is {value} at ground-truth row {row}, column {column})",
                pairs.len(),
                match options.pred_kind {
                    PredKind::Disparity => "depth (disparity 0, negative, NaN or Inf)",
                    PredKind::Depth => "depth",
                }
            ),
        });
    }
    let fixed = match options.scaling {
        Scaling::Fixed(f) => f,
        _ => 1.0,
    };
    let oracle_ratio = median_by(&mut pairs, |q| q.0) / (fixed * median_by(&mut pairs, |q| q.1));
    let scale_ratio = match options.scaling {
        Scaling::Median => oracle_ratio,
        _ => 1.0,
    };
    let factor = fixed * scale_ratio;
    // `pred[pred < MIN] = MIN; pred[pred > MAX] = MAX` after scaling.
    let scaled =
        |&(g, p): &(f64, f64)| (g, (p * factor).clamp(options.min_depth, options.max_depth));
    // The ranges' sums ride along the metrics' one pass over the pairs.
    let mut by_range = [RangeSum::default(); DEPTH_RANGES];
    let metrics = DepthMetrics::from_pairs(pairs.iter().map(scaled).inspect(|&(g, p)| {
        let range = &mut by_range[depth_range(g)];
        range.abs_rel_sum += (g - p).abs() / g;
        range.pixels += 1;
    }));
    Ok(ImageResult {
        metrics,
        scale_ratio,
        oracle_ratio,
        valid_pixels: pairs.len(),
        by_range,
    })
}

/// Evaluates a split: one prediction per ground-truth map, in order (parallel over images).
pub fn evaluate(
    gt: &[DepthMap],
    pred: &[DepthMap],
    options: &DepthEvalOptions,
) -> Result<DepthReport> {
    options.validate()?;
    if gt.len() != pred.len() {
        return Err(EvalError::Mismatch(format!(
            "{} predictions for {} ground-truth maps: they must pair up one to one, in split order",
            pred.len(),
            gt.len()
        )));
    }
    if gt.is_empty() {
        return Err(EvalError::Mismatch(
            "no ground-truth maps to evaluate".to_string(),
        ));
    }
    let per_image = gt
        .par_iter()
        .zip(pred)
        .enumerate()
        .map(|(i, (g, p))| evaluate_image(i, g, p, options))
        .collect::<Result<Vec<_>>>()?;
    let metrics: Vec<DepthMetrics> = per_image.iter().map(|r| r.metrics).collect();
    let (ratio_median, ratio_std) = if options.scaling == Scaling::Median {
        let mut ratios: Vec<f64> = per_image.iter().map(|r| r.scale_ratio).collect();
        let med = median(&mut ratios);
        let normalised: Vec<f64> = ratios.iter().map(|r| r / med).collect();
        let mean = normalised.iter().sum::<f64>() / normalised.len() as f64;
        let var =
            normalised.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / normalised.len() as f64;
        (Some(med), Some(var.sqrt()))
    } else {
        (None, None)
    };
    let (oracle_ratio_median, oracle_error_median) = if options.scaling == Scaling::Median {
        (None, None)
    } else {
        let mut ratios: Vec<f64> = per_image.iter().map(|r| r.oracle_ratio).collect();
        let mut errors: Vec<f64> = ratios.iter().map(|r| (r - 1.0).abs()).collect();
        (Some(median(&mut ratios)), Some(median(&mut errors)))
    };
    let by_range = range_results(&per_image, options);
    Ok(DepthReport {
        options: *options,
        by_range,
        images: gt.len(),
        mean: DepthMetrics::mean(&metrics),
        ratio_median,
        ratio_std,
        oracle_ratio_median,
        oracle_error_median,
        per_image,
    })
}

/// The split's [`RangeResult`]s from its images' sums.
fn range_results(per_image: &[ImageResult], options: &DepthEvalOptions) -> Vec<RangeResult> {
    let total: usize = per_image.iter().map(|r| r.valid_pixels).sum();
    (0..DEPTH_RANGES)
        .map(|k| {
            let (sum, pixels) = per_image.iter().fold((0.0, 0usize), |(s, n), r| {
                (s + r.by_range[k].abs_rel_sum, n + r.by_range[k].pixels)
            });
            RangeResult {
                min: if k == 0 {
                    options.min_depth
                } else {
                    DEPTH_RANGE_EDGES[k - 1]
                },
                max: DEPTH_RANGE_EDGES
                    .get(k)
                    .copied()
                    .unwrap_or(options.max_depth),
                abs_rel: (pixels > 0).then(|| sum / pixels as f64),
                share: pixels as f64 / total.max(1) as f64,
            }
        })
        .collect()
}

impl DepthReport {
    /// One line of abs_rel by depth range, with each range's share of the pixels:
    /// ` abs_rel by depth | < 5 m: 0.331 (10 %) | 5-10 m: ...`.
    pub fn range_line(&self) -> String {
        let mut s = String::from(" abs_rel by depth");
        for (k, r) in self.by_range.iter().enumerate() {
            let name = if k == 0 {
                format!("< {} m", r.max)
            } else {
                format!("{}-{} m", r.min, r.max)
            };
            let value = r.abs_rel.map_or("-".to_string(), |v| format!("{v:.3}"));
            s.push_str(&format!(" | {name}: {value} ({:.0} %)", 100.0 * r.share));
        }
        s
    }

    /// A monodepth2-style table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        if let (Some(m), Some(sd)) = (self.ratio_median, self.ratio_std) {
            s.push_str(&format!(" Scaling ratios | med: {m:0.3} | std: {sd:0.3}\n"));
        }
        if let (Some(m), Some(e)) = (self.oracle_ratio_median, self.oracle_error_median) {
            s.push_str(&format!(
                " Own scale against median scaling | ratio med: {m:0.3} | |ratio - 1| med: {e:0.3}\n"
            ));
        }
        s.push_str(&format!(" Images: {}\n", self.images));
        s.push('\n');
        for name in DepthMetrics::NAMES {
            s.push_str(&format!("{:>8} | ", name));
        }
        s.push('\n');
        for v in self.mean.values() {
            s.push_str(&format!("{v:>8.3} | "));
        }
        s.push('\n');
        s.push('\n');
        s.push_str(&self.range_line());
        s.push('\n');
        s
    }

    /// A LaTeX table row: `& 0.139 & 1.057 & ... \\`.
    pub fn latex_row(&self) -> String {
        let mut s = String::new();
        for v in self.mean.values() {
            s.push_str(&format!("& {v:.3} "));
        }
        s.push_str("\\\\");
        s
    }

    /// JSON with the means, the options and the per-image results.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("report serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constant(h: usize, w: usize, v: f32) -> DepthMap {
        DepthMap {
            height: h,
            width: w,
            data: vec![v; h * w],
        }
    }

    #[test]
    fn garg_crop_of_the_kitti_frame() {
        // 0.40810811 * 375 = 153.04, 0.99189189 * 375 = 371.96, 0.03594771 * 1242 = 44.65,
        // 0.96405229 * 1242 = 1197.35: truncated by astype(np.int32).
        assert_eq!(Crop::Garg.bounds(375, 1242), (153, 371, 44, 1197));
        assert_eq!(Crop::Full.bounds(3, 4), (0, 3, 0, 4));
    }

    #[test]
    fn metrics_by_hand() {
        // gt = [1, 2, 4], pred = [2, 2, 2]:
        // abs_rel = (1/1 + 0 + 2/4) / 3 = 0.5; sq_rel = (1/1 + 0 + 4/4) / 3 = 2/3;
        // rmse = sqrt((1 + 0 + 4) / 3); rmse_log = sqrt(((ln 1 - ln 2)^2 + 0 + (ln 4 - ln 2)^2)/3)
        //      = ln 2 * sqrt(2/3); thresh = [2, 1, 2]: a1 = a2 = 1/3 (2 > 1.5625), a3 = 1 (2 < 1.953)?
        // 1.25^3 = 1.953125 < 2, so a3 = 1/3 as well.
        let m = DepthMetrics::compute(&[1.0, 2.0, 4.0], &[2.0, 2.0, 2.0]);
        assert!((m.abs_rel - 0.5).abs() < 1e-12);
        assert!((m.sq_rel - 2.0 / 3.0).abs() < 1e-12);
        assert!((m.rmse - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((m.rmse_log - 2f64.ln() * (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!((m.a1, m.a2, m.a3), (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0));
        // pred = 1.5 * gt: thresh = 1.5 everywhere: a1 = 0, a2 = a3 = 1, abs_rel = 0.5.
        let m = DepthMetrics::compute(&[1.0, 3.0], &[1.5, 4.5]);
        assert_eq!((m.a1, m.a2, m.a3), (0.0, 1.0, 1.0));
        assert!((m.abs_rel - 0.5).abs() < 1e-12);
    }

    #[test]
    fn abs_rel_by_depth_range_pools_pixels() {
        // One row per range (3, 7, 15, 30, 60 m; 4, 4, 4, 4, 8 pixels), all exact but the
        // near row, predicted at twice its depth (abs_rel 1), and half the far row at 90 m,
        // clamped to 80 (abs_rel 1/3); a second image holds only 7 m pixels, all exact.
        let depths = [3.0f32, 7.0, 15.0, 30.0, 60.0];
        let w = 8;
        let gt = DepthMap {
            height: 5,
            width: w,
            data: (0..5 * w)
                .map(|i| {
                    if i / w < 4 && i % w >= 4 {
                        0.0
                    } else {
                        depths[i / w]
                    }
                })
                .collect(),
        };
        let pred = DepthMap {
            height: 5,
            width: w,
            data: (0..5 * w)
                .map(|i| match (i / w, i % w) {
                    (0, _) => 6.0,
                    (4, c) if c >= 4 => 90.0,
                    (r, _) => depths[r],
                })
                .collect(),
        };
        let options = DepthEvalOptions {
            pred_kind: PredKind::Depth,
            crop: Crop::Full,
            scaling: Scaling::None,
            ..DepthEvalOptions::default()
        };
        let r = evaluate(
            &[gt, constant(2, 2, 7.0)],
            &[pred, constant(2, 2, 7.0)],
            &options,
        )
        .unwrap();
        let abs_rel: Vec<Option<f64>> = r.by_range.iter().map(|b| b.abs_rel).collect();
        assert_eq!(abs_rel[..4], [Some(1.0), Some(0.0), Some(0.0), Some(0.0)]);
        assert!((abs_rel[4].unwrap() - 4.0 * (1.0 / 3.0) / 8.0).abs() < 1e-12);
        // 24 + 4 pixels in all; the 5-10 m range holds 4 + 4 of them.
        let shares: Vec<f64> = r.by_range.iter().map(|b| b.share).collect();
        assert_eq!(
            shares,
            [4.0 / 28.0, 8.0 / 28.0, 4.0 / 28.0, 4.0 / 28.0, 8.0 / 28.0]
        );
        assert_eq!(
            (r.by_range[0].min, r.by_range[0].max),
            (KITTI_MIN_DEPTH, 5.0)
        );
        assert_eq!((r.by_range[4].min, r.by_range[4].max), (40.0, 80.0));
        let line = r.range_line();
        assert!(line.contains("< 5 m: 1.000 (14 %)"), "{line}");
        assert!(line.contains("40-80 m: 0.167 (29 %)"), "{line}");
        // A range with no pixels prints a dash.
        let r = evaluate(&[constant(2, 2, 7.0)], &[constant(2, 2, 7.0)], &options).unwrap();
        assert_eq!(r.by_range[0].abs_rel, None);
        assert!(
            r.range_line().contains("< 5 m: - (0 %)"),
            "{}",
            r.range_line()
        );
    }

    #[test]
    fn median_scaling_removes_any_global_scale() {
        // GT: a ramp of depths on the cropped rows; prediction = disparity of GT / 7.
        let (h, w) = (40, 60);
        let gt = DepthMap {
            height: h,
            width: w,
            data: (0..h * w).map(|i| 2.0 + (i % w) as f32).collect(),
        };
        let pred = DepthMap {
            height: h,
            width: w,
            data: gt.data.iter().map(|d| 7.0 / d).collect(),
        };
        let r = evaluate(
            std::slice::from_ref(&gt),
            &[pred],
            &DepthEvalOptions::default(),
        )
        .unwrap();
        assert!(r.mean.abs_rel < 1e-6, "{:?}", r.mean);
        assert_eq!(r.mean.a1, 1.0);
        // ratio = median(gt) / median(1/(7/gt)) = 1/7 ... prediction depth = gt / 7.
        assert!((r.ratio_median.unwrap() - 7.0).abs() < 1e-4);
        assert!(r.ratio_std.unwrap() < 1e-9);
        // A constant prediction: after median scaling pred = median(gt) everywhere.
        let r = evaluate(
            std::slice::from_ref(&gt),
            &[constant(h, w, 0.1)],
            &DepthEvalOptions::default(),
        )
        .unwrap();
        let (t, b, l, rr) = Crop::Garg.bounds(h, w);
        let g: Vec<f64> = (t..b)
            .flat_map(|_| (l..rr).map(|c| 2.0 + c as f64))
            .collect();
        let med = median(&mut g.clone());
        let abs_rel = g.iter().map(|d| (d - med).abs() / d).sum::<f64>() / g.len() as f64;
        assert!(
            (r.mean.abs_rel - abs_rel).abs() < 1e-9,
            "{} vs {abs_rel}",
            r.mean.abs_rel
        );
    }

    #[test]
    fn clamping_and_masking_follow_the_protocol() {
        // gt 100 m is masked out (>= 80); a prediction of 200 m with no scaling clamps to 80.
        let gt = DepthMap {
            height: 1,
            width: 2,
            data: vec![100.0, 40.0],
        };
        let pred = DepthMap {
            height: 1,
            width: 2,
            data: vec![1.0, 200.0],
        };
        let opts = DepthEvalOptions {
            pred_kind: PredKind::Depth,
            crop: Crop::Full,
            scaling: Scaling::None,
            ..Default::default()
        };
        let r = evaluate(&[gt], &[pred], &opts).unwrap();
        assert_eq!(r.per_image[0].valid_pixels, 1);
        assert!((r.mean.abs_rel - 1.0).abs() < 1e-12, "(80 - 40) / 40 = 1");
    }

    #[test]
    fn nan_or_zero_predictions_are_errors_naming_the_image() {
        let g = constant(20, 20, 5.0);
        let mut bad = constant(20, 20, 0.2);
        bad.data[15 * 20 + 10] = f32::NAN;
        let err = evaluate(
            &[g.clone(), g.clone()],
            &[constant(20, 20, 0.2), bad],
            &DepthEvalOptions::default(),
        )
        .unwrap_err()
        .to_string();
        // Bilinear resizing spreads the NaN to its 4 neighbours, as OpenCV does.
        assert!(
            err.contains("image 1") && err.contains("4 of") && err.contains("the first is NaN at"),
            "{err}"
        );
        let zero = constant(20, 20, 0.0);
        let err = evaluate(
            std::slice::from_ref(&g),
            &[zero],
            &DepthEvalOptions::default(),
        )
        .unwrap_err();
        assert!(
            err.to_string().contains("disparity 0")
                && err.to_string().contains("the first is 0 at"),
            "{err}"
        );
    }

    #[test]
    fn count_mismatch_and_bad_options_compute_nothing() {
        let g = constant(10, 10, 5.0);
        let err = evaluate(
            &[g.clone(), g.clone()],
            std::slice::from_ref(&g),
            &DepthEvalOptions::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("1 predictions for 2"), "{err}");
        let opts = DepthEvalOptions {
            max_depth: 0.0,
            ..Default::default()
        };
        assert!(
            evaluate(std::slice::from_ref(&g), std::slice::from_ref(&g), &opts)
                .unwrap_err()
                .to_string()
                .contains("max_depth")
        );
        let opts = DepthEvalOptions {
            scaling: Scaling::Fixed(f64::NAN),
            ..Default::default()
        };
        assert!(
            evaluate(std::slice::from_ref(&g), std::slice::from_ref(&g), &opts)
                .unwrap_err()
                .to_string()
                .contains("scale factor")
        );
    }
}
