//! Resizing with OpenCV's semantics, so evaluation matches `cv2.resize` in the published scripts.
//!
//! Convention: pixel centres. Destination pixel `x` samples the source at
//! `(x + 0.5) · (src / dst) − 0.5` (OpenCV `INTER_LINEAR`, i.e. `align_corners = false`),
//! clamped to the border; `INTER_NEAREST` takes source index `floor(x · src / dst)`, capped at
//! `src − 1`. No antialiasing on downscaling, as OpenCV.

use crate::DepthMap;

/// One axis of a bilinear resize: (lower index, upper index, weight of the upper one).
fn linear_taps(src: usize, dst: usize) -> Vec<(usize, usize, f32)> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|x| {
            let f = (x as f64 + 0.5) * scale - 0.5;
            let mut s = f.floor();
            let mut w = f - s;
            if s < 0.0 {
                s = 0.0;
                w = 0.0;
            }
            let s = s as usize;
            if s + 1 >= src {
                (src - 1, src - 1, 0.0)
            } else {
                (s, s + 1, w as f32)
            }
        })
        .collect()
}

/// `cv2.resize` with `INTER_LINEAR` from a `src_height x src_width` map to
/// `height x width`, evaluated one destination pixel at a time, so an evaluation that needs a
/// few thousand GT pixels does not resize the whole frame.
#[derive(Debug, Clone)]
pub struct BilinearSampler {
    xs: Vec<(usize, usize, f32)>,
    ys: Vec<(usize, usize, f32)>,
}

impl BilinearSampler {
    pub fn new(src_height: usize, src_width: usize, height: usize, width: usize) -> Self {
        Self {
            xs: linear_taps(src_width, width),
            ys: linear_taps(src_height, height),
        }
    }

    /// The resized value at destination (`row`, `col`); `src` must have the size given to `new`.
    #[inline]
    pub fn sample(&self, src: &DepthMap, row: usize, col: usize) -> f32 {
        let (y0, y1, wy) = self.ys[row];
        let (x0, x1, wx) = self.xs[col];
        let r0 = &src.data[y0 * src.width..(y0 + 1) * src.width];
        let r1 = &src.data[y1 * src.width..(y1 + 1) * src.width];
        let top = r0[x0] + (r0[x1] - r0[x0]) * wx;
        let bottom = r1[x0] + (r1[x1] - r1[x0]) * wx;
        top + (bottom - top) * wy
    }
}

/// `cv2.resize(src, (width, height))` with the default `INTER_LINEAR`.
pub fn bilinear(src: &DepthMap, height: usize, width: usize) -> DepthMap {
    if src.height == height && src.width == width {
        return src.clone();
    }
    let sampler = BilinearSampler::new(src.height, src.width, height, width);
    let data = (0..height)
        .flat_map(|r| (0..width).map(move |c| (r, c)))
        .map(|(r, c)| sampler.sample(src, r, c))
        .collect();
    DepthMap {
        height,
        width,
        data,
    }
}

/// `cv2.resize(src, (width, height), interpolation=cv2.INTER_NEAREST)`.
pub fn nearest(src: &DepthMap, height: usize, width: usize) -> DepthMap {
    let index = |x: usize, s: usize, d: usize| {
        ((x as f64 * s as f64 / d as f64).floor() as usize).min(s - 1)
    };
    let cols: Vec<usize> = (0..width).map(|x| index(x, src.width, width)).collect();
    let mut data = Vec::with_capacity(height * width);
    for y in 0..height {
        let row = index(y, src.height, height);
        data.extend(cols.iter().map(|&c| src.data[row * src.width + c]));
    }
    DepthMap {
        height,
        width,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(h: usize, w: usize, data: Vec<f32>) -> DepthMap {
        DepthMap {
            height: h,
            width: w,
            data,
        }
    }

    #[test]
    fn bilinear_upscale_by_two_matches_opencv() {
        // cv2.resize(np.array([[0, 4]], np.float32), (4, 1)) == [[0, 1, 3, 4]]:
        // dst x = 0..3 samples src at -0.25 (clamped to 0), 0.25, 0.75, 1.25 (clamped to 1).
        let out = bilinear(&map(1, 2, vec![0.0, 4.0]), 1, 4);
        assert_eq!(out.data, vec![0.0, 1.0, 3.0, 4.0]);
    }

    #[test]
    fn bilinear_downscale_by_two_averages_pairs() {
        // dst x samples src at 2x + 0.5: the mean of a pair.
        let out = bilinear(&map(2, 4, vec![0., 2., 4., 6., 8., 10., 12., 14.]), 1, 2);
        assert_eq!(out.data, vec![5.0, 9.0]);
    }

    #[test]
    fn nearest_picks_floor_of_scaled_index() {
        // 3 -> 7: indices floor(x * 3 / 7) = 0 0 0 1 1 2 2.
        let out = nearest(&map(1, 3, vec![1., 2., 3.]), 1, 7);
        assert_eq!(out.data, vec![1., 1., 1., 2., 2., 3., 3.]);
        let out = nearest(&map(3, 1, vec![1., 2., 3.]), 2, 1);
        assert_eq!(out.data, vec![1., 2.]);
    }
}
