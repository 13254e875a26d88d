//! Metric scale of a sequence from its known motion: the distance the camera travelled between
//! frames (GPS/INS, wheel odometry) over the length of the pose network's translation for the
//! same pairs.
//!
//! A self-supervised depth network and its pose network share one unknown scale per snippet
//! (the warp ties them), so the ratio of true to predicted translation scales the depth too.
//! Source: the "scale from velocity" of Guizilini et al., "3D Packing for Self-Supervised
//! Monocular Depth Estimation" (CVPR 2020), which supervises the pose translation with the
//! vehicle's speed; here it is applied after training, as one median ratio per sequence.

use crate::depth::median;

/// Pairs whose true motion is shorter than this (metres) say nothing about the scale: a
/// standing car's pose translation is noise.
pub const MIN_TRAVEL: f64 = 0.1;

/// The scale of one sequence and what it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedScale {
    /// Median of `travelled / predicted` over the pairs used.
    pub scale: f64,
    /// Pairs used, and pairs given.
    pub used: usize,
    pub pairs: usize,
    /// Spread of the per-pair ratios: the median of `|ratio / scale − 1|`.
    pub spread: f64,
}

/// The scale of a sequence from `pairs` of (true distance travelled, length of the predicted
/// translation): the median ratio over the pairs that moved at least [`MIN_TRAVEL`] with a
/// positive predicted translation; `None` without one such pair.
pub fn speed_scale(pairs: &[(f64, f64)]) -> Option<SpeedScale> {
    let mut ratios: Vec<f64> = pairs
        .iter()
        .filter(|(d, t)| d.is_finite() && t.is_finite() && *d >= MIN_TRAVEL && *t > 0.0)
        .map(|(d, t)| d / t)
        .collect();
    if ratios.is_empty() {
        return None;
    }
    let scale = median(&mut ratios);
    let mut deviations: Vec<f64> = ratios.iter().map(|r| (r / scale - 1.0).abs()).collect();
    Some(SpeedScale {
        scale,
        used: ratios.len(),
        pairs: pairs.len(),
        spread: median(&mut deviations),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_ratio_of_moving_pairs_is_the_scale() {
        let pairs = [
            (1.0, 0.5),
            (1.2, 0.6),
            (0.9, 0.3),
            (0.05, 0.001),
            (1.0, 0.0),
        ];
        let s = speed_scale(&pairs).unwrap();
        assert_eq!((s.used, s.pairs), (3, 5));
        assert!((s.scale - 2.0).abs() < 1e-12, "{s:?}");
        assert!((s.spread - 0.0).abs() < 1e-12);
        assert_eq!(speed_scale(&[(0.0, 1.0), (f64::NAN, 1.0)]), None);
    }
}
