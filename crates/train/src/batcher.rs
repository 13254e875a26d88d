//! Augmentation and batching. Items stay plain data until [`to_batch`], the only place where
//! tensors are made.

use burn::tensor::{Device, Tensor, TensorData};
use monoba_core::Batch;

use crate::dataset::SnippetItem;
use crate::rng::SplitMix64;

/// The photometric augmentation of one snippet (paper Sec. 4.1): every frame's 0..255
/// intensities become `clamp(contrast · v + brightness, 0, 255)`, the same for all frames of
/// the snippet so that the photometric loss still compares like with like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Augmentation {
    pub contrast: f64,
    pub brightness: f64,
}

impl Augmentation {
    pub const NONE: Self = Self {
        contrast: 1.0,
        brightness: 0.0,
    };

    /// Draws contrast in `[contrast_min, contrast_max)` and brightness in `[-b, b)`.
    pub fn draw(rng: &mut SplitMix64, contrast: (f64, f64), brightness: f64) -> Self {
        Self {
            contrast: rng.uniform(contrast.0, contrast.1),
            brightness: rng.uniform(-brightness, brightness),
        }
    }

    /// One intensity, to `[0, 1]`.
    #[inline]
    pub fn apply(&self, v: u8) -> f32 {
        ((self.contrast * v as f64 + self.brightness).clamp(0.0, 255.0) / 255.0) as f32
    }
}

/// A batch on the host: `frames [B, N, 3, H, W]` in `[0, 1]` and `intrinsics [B, 3, 3]`.
#[derive(Debug, Clone)]
pub struct HostBatch {
    pub batch: usize,
    pub snippet_frames: usize,
    pub height: usize,
    pub width: usize,
    pub frames: Vec<f32>,
    pub intrinsics: Vec<f32>,
}

/// Packs snippets (HWC RGB8 frames) into a planar `[B, N, 3, H, W]` host batch, each snippet
/// with its augmentation.
pub fn pack(items: &[(SnippetItem, Augmentation)], width: usize, height: usize) -> HostBatch {
    let n = items[0].0.frames.len();
    let plane = width * height;
    let mut frames = vec![0f32; items.len() * n * 3 * plane];
    let mut intrinsics = Vec::with_capacity(items.len() * 9);
    for (b, (item, aug)) in items.iter().enumerate() {
        // A lookup table: 256 entries instead of a multiply-add-clamp per sample.
        let lut: Vec<f32> = (0..=255u8).map(|v| aug.apply(v)).collect();
        for (i, frame) in item.frames.iter().enumerate() {
            assert_eq!(frame.len(), plane * 3, "frame of the wrong size");
            let base = (b * n + i) * 3 * plane;
            let (r, rest) = frames[base..base + 3 * plane].split_at_mut(plane);
            let (g, bl) = rest.split_at_mut(plane);
            for (p, px) in frame.chunks_exact(3).enumerate() {
                r[p] = lut[px[0] as usize];
                g[p] = lut[px[1] as usize];
                bl[p] = lut[px[2] as usize];
            }
        }
        intrinsics.extend(item.intrinsics.iter().map(|v| *v as f32));
    }
    HostBatch {
        batch: items.len(),
        snippet_frames: n,
        height,
        width,
        frames,
        intrinsics,
    }
}

/// The tensors of a host batch on `device`.
pub fn to_batch(host: &HostBatch, device: &Device) -> Batch {
    let HostBatch {
        batch: b,
        snippet_frames: n,
        height: h,
        width: w,
        ..
    } = *host;
    Batch {
        frames: Tensor::from_data(
            TensorData::new(host.frames.clone(), [b, n, 3, h, w]),
            device,
        ),
        intrinsics: Tensor::from_data(TensorData::new(host.intrinsics.clone(), [b, 3, 3]), device),
    }
}

/// One RGB8 image (HWC) as a `[1, 3, H, W]` tensor in `[0, 1]`.
pub fn image_tensor(rgb: &[u8], width: usize, height: usize, device: &Device) -> Tensor<4> {
    let plane = width * height;
    let mut data = vec![0f32; 3 * plane];
    for (p, px) in rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            data[c * plane + p] = px[c] as f32 / 255.0;
        }
    }
    Tensor::from_data(TensorData::new(data, [1, 3, height, width]), device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn packing_is_planar_and_applies_each_snippets_augmentation() {
        // 2x1 frames: pixel 0 = (10, 20, 30), pixel 1 = (250, 0, 128).
        let frame = Arc::new(vec![10u8, 20, 30, 250, 0, 128]);
        let item = SnippetItem {
            frames: vec![frame.clone(), frame],
            intrinsics: [1.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        };
        let aug = Augmentation {
            contrast: 1.2,
            brightness: 10.0,
        };
        let host = pack(&[(item.clone(), Augmentation::NONE), (item, aug)], 2, 1);
        assert_eq!(host.frames.len(), 2 * 2 * 3 * 2);
        // Snippet 0, frame 0: planes R, G, B.
        let expect0 = [10.0, 250.0, 20.0, 0.0, 30.0, 128.0].map(|v: f32| v / 255.0);
        assert_eq!(&host.frames[0..6], &expect0);
        // Snippet 1, frame 1 (offset (1*2+1)*6): 1.2 v + 10, clamped at 255.
        let expect1 = [22.0, 255.0, 34.0, 10.0, 46.0, 163.6].map(|v: f32| v / 255.0);
        for (a, b) in host.frames[18..24].iter().zip(expect1) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        assert_eq!(host.intrinsics[2], 0.5);
        let batch = to_batch(&host, &Device::flex());
        assert_eq!(batch.frames.dims(), [2, 2, 3, 1, 2]);
        assert_eq!(batch.intrinsics.dims(), [2, 3, 3]);
    }

    #[test]
    fn augmentation_draws_stay_in_the_paper_ranges() {
        let mut rng = SplitMix64::keyed(&[3]);
        for _ in 0..1000 {
            let a = Augmentation::draw(&mut rng, (0.8, 1.2), 10.0);
            assert!((0.8..1.2).contains(&a.contrast));
            assert!((-10.0..10.0).contains(&a.brightness));
        }
    }
}
