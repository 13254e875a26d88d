//! Augmentation and batching. Items stay plain data until [`to_batch`], the only place where
//! tensors are made.

use burn::tensor::{Device, Tensor, TensorData};
use monoba_core::geometry::scale_intrinsics;
use monoba_core::nets::downsample2;
use monoba_core::Batch;

use crate::config::AugmentRanges;
use crate::dataset::SnippetItem;
use crate::rng::SplitMix64;

/// The augmentation of one snippet, the same for all its frames so that the photometric
/// loss still compares like with like: every 0..255 intensity becomes
/// `clamp(contrast · v + brightness, 0, 255)` (paper Sec. 4.1); then, if drawn, the colour is
/// scaled away from its luma by `saturation` and turned about the grey axis by `hue` turns
/// (monodepth2's colour jitter, Godard et al. 2019 Sec. 4.1); with `flip` every frame is
/// mirrored left to right with its intrinsics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Augmentation {
    pub contrast: f64,
    pub brightness: f64,
    pub flip: bool,
    /// 1: the colours as they are; 0: grey.
    pub saturation: f64,
    /// A rotation about the grey axis (1, 1, 1), in turns: the linear form of a hue shift.
    pub hue: f64,
}

/// Luma weights of ITU-R BT.601, the grey that saturation scales towards.
const LUMA: [f64; 3] = [0.299, 0.587, 0.114];

impl Augmentation {
    pub const NONE: Self = Self {
        contrast: 1.0,
        brightness: 0.0,
        flip: false,
        saturation: 1.0,
        hue: 0.0,
    };

    /// Draws contrast, brightness and (if `ranges.horizontal_flip`) the mirror, then the
    /// saturation and hue where their ranges are set, in that order (each later draw comes
    /// after the earlier ones, so runs without it draw what they drew before).
    pub fn draw(rng: &mut SplitMix64, ranges: &AugmentRanges) -> Self {
        let contrast = rng.uniform(ranges.contrast.0, ranges.contrast.1);
        let brightness = rng.uniform(-ranges.brightness, ranges.brightness);
        let flip = ranges.horizontal_flip && rng.uniform(0.0, 1.0) < 0.5;
        let saturation = if ranges.saturation > 0.0 {
            rng.uniform(1.0 - ranges.saturation, 1.0 + ranges.saturation)
        } else {
            1.0
        };
        let hue = if ranges.hue > 0.0 {
            rng.uniform(-ranges.hue, ranges.hue)
        } else {
            0.0
        };
        Self {
            contrast,
            brightness,
            flip,
            saturation,
            hue,
        }
    }

    /// One intensity, to `[0, 1]`.
    #[inline]
    pub fn apply(&self, v: u8) -> f32 {
        ((self.contrast * v as f64 + self.brightness).clamp(0.0, 255.0) / 255.0) as f32
    }

    /// The colour transform `rgb' = M rgb` of the saturation and hue draws (the hue's rotation
    /// after the saturation's scaling), or `None` where both leave colours as they are.
    pub fn colour_matrix(&self) -> Option<[[f32; 3]; 3]> {
        if self.saturation == 1.0 && self.hue == 0.0 {
            return None;
        }
        let s = self.saturation;
        // Saturation: s · c + (1 − s) · luma(c) in every channel.
        let sat: [[f64; 3]; 3] = std::array::from_fn(|i| {
            std::array::from_fn(|j| (1.0 - s) * LUMA[j] + if i == j { s } else { 0.0 })
        });
        // Rodrigues' rotation about k = (1, 1, 1)/√3: cos θ I + sin θ [k]× + (1 − cos θ) k kᵀ.
        let (sin, cos) = (std::f64::consts::TAU * self.hue).sin_cos();
        let k = 1.0 / 3f64.sqrt();
        let cross = [[0.0, -k, k], [k, 0.0, -k], [-k, k, 0.0]];
        let rot: [[f64; 3]; 3] = std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                (if i == j { cos } else { 0.0 }) + sin * cross[i][j] + (1.0 - cos) / 3.0
            })
        });
        Some(std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..3).map(|m| rot[i][m] * sat[m][j]).sum::<f64>() as f32)
        }))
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
        let colour = aug.colour_matrix();
        for (i, frame) in item.frames.iter().enumerate() {
            assert_eq!(frame.len(), plane * 3, "frame of the wrong size");
            let base = (b * n + i) * 3 * plane;
            let (r, rest) = frames[base..base + 3 * plane].split_at_mut(plane);
            let (g, bl) = rest.split_at_mut(plane);
            for (p, px) in frame.chunks_exact(3).enumerate() {
                // Mirrored: column c of a row comes from column W - 1 - c.
                let p = if aug.flip {
                    p - p % width + (width - 1 - p % width)
                } else {
                    p
                };
                let v = [px[0], px[1], px[2]].map(|c| lut[c as usize]);
                let v = match colour {
                    Some(m) => {
                        m.map(|row| (row[0] * v[0] + row[1] * v[1] + row[2] * v[2]).clamp(0.0, 1.0))
                    }
                    None => v,
                };
                (r[p], g[p], bl[p]) = (v[0], v[1], v[2]);
            }
        }
        let mut k = item.intrinsics;
        if aug.flip {
            // Convention: integer pixel coordinates are centres (monoba_core::geometry), so
            // u' = W - 1 - u: the mirrored camera has fx' = fx (mirroring X, not f) and
            // cx' = W - 1 - cx; a skew term changes sign with the x axis.
            k[2] = (width - 1) as f64 - k[2];
            k[1] = -k[1];
        }
        intrinsics.extend(k.iter().map(|v| *v as f32));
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

/// The tensors of a host batch on `device`, for a network whose input is
/// `input_width x input_height`.
///
/// A host batch at the input size becomes the input frames alone. One at exactly twice the
/// input size (see [`loss_resolution_factor`]) becomes the loss frames of the batch, and the
/// input frames are their 2x2 means, with the intrinsics scaled to the input resolution
/// (`geometry::scale_intrinsics`, pixel-centre convention).
pub fn to_batch(
    host: &HostBatch,
    input_width: usize,
    input_height: usize,
    device: &Device,
) -> Batch {
    let HostBatch {
        batch: b,
        snippet_frames: n,
        height: h,
        width: w,
        ..
    } = *host;
    let frames = Tensor::<5>::from_data(
        TensorData::new(host.frames.clone(), [b, n, 3, h, w]),
        device,
    );
    let intrinsics = Tensor::from_data(TensorData::new(host.intrinsics.clone(), [b, 3, 3]), device);
    match loss_resolution_factor((w, h), (input_width, input_height)) {
        Some(1) => Batch::new(frames, intrinsics),
        Some(2) => {
            let (hi, wi) = (input_height, input_width);
            let input =
                downsample2(frames.clone().reshape([b * n, 3, h, w])).reshape([b, n, 3, hi, wi]);
            Batch {
                frames: input,
                intrinsics: scale_intrinsics(intrinsics, 0.5, 0.5),
                loss_frames: Some(frames),
            }
        }
        _ => panic!("to_batch: a {w}x{h} batch for a {input_width}x{input_height} network"),
    }
}

/// How many times the prepared frames' size `(width, height)` is the network's input size:
/// `Some(1)` (the frames are the input) or `Some(2)` (the frames are the loss frames at the
/// super-resolved size, the input their 2x2 means); `None` for anything else.
pub fn loss_resolution_factor(data: (usize, usize), input: (usize, usize)) -> Option<usize> {
    if data == input {
        Some(1)
    } else if data == (2 * input.0, 2 * input.1) {
        Some(2)
    } else {
        None
    }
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
            ..Augmentation::NONE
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
        let batch = to_batch(&host, 2, 1, &Device::flex());
        assert_eq!(batch.frames.dims(), [2, 2, 3, 1, 2]);
        assert_eq!(batch.intrinsics.dims(), [2, 3, 3]);
    }

    #[test]
    fn a_batch_at_twice_the_input_size_becomes_loss_frames_and_their_2x2_means() {
        // One 4x2 frame: columns 0..4 of row 0 are 0, 40, 80, 120 (grey), row 1 adds 200.
        let mut frame = vec![];
        for row in 0..2u8 {
            for col in 0..4u8 {
                frame.extend([col * 40 + row * 100; 3]);
            }
        }
        let item = SnippetItem {
            frames: vec![Arc::new(frame.clone()), Arc::new(frame)],
            intrinsics: [4.0, 0.0, 1.5, 0.0, 4.0, 0.5, 0.0, 0.0, 1.0],
        };
        let host = pack(&[(item, Augmentation::NONE)], 4, 2);
        let d = Device::flex();
        let batch = to_batch(&host, 2, 1, &d);
        assert_eq!(batch.frames.dims(), [1, 2, 3, 1, 2]);
        let loss = batch.loss_frames.clone().expect("loss frames");
        assert_eq!(loss.dims(), [1, 2, 3, 2, 4]);
        let input: Vec<f32> = batch.frames.into_data().try_to_vec().unwrap();
        // 2x2 means: (0 + 40 + 100 + 140) / 4 = 70, (80 + 120 + 180 + 220) / 4 = 150.
        for (i, v) in input.iter().enumerate() {
            let expect = if i % 2 == 0 { 70.0 } else { 150.0 } / 255.0;
            assert!((v - expect).abs() < 1e-6, "{i}: {v} vs {expect}");
        }
        // Intrinsics at the input size, pixel-centre convention: f/2, (c + 0.5)/2 − 0.5.
        let k: Vec<f32> = batch.intrinsics.into_data().try_to_vec().unwrap();
        assert_eq!([k[0], k[2], k[4], k[5]], [2.0, 0.5, 2.0, 0.0]);
        assert_eq!(loss_resolution_factor((4, 2), (2, 1)), Some(2));
        assert_eq!(loss_resolution_factor((2, 1), (2, 1)), Some(1));
        assert_eq!(loss_resolution_factor((6, 3), (2, 1)), None);
        assert_eq!(loss_resolution_factor((4, 1), (2, 1)), None);
    }

    #[test]
    fn augmentation_draws_stay_in_the_paper_ranges() {
        let mut ranges = AugmentRanges {
            contrast: (0.8, 1.2),
            brightness: 10.0,
            horizontal_flip: false,
            saturation: 0.0,
            hue: 0.0,
        };
        let mut rng = SplitMix64::keyed(&[3]);
        for _ in 0..1000 {
            let a = Augmentation::draw(&mut rng, &ranges);
            assert!((0.8..1.2).contains(&a.contrast));
            assert!((-10.0..10.0).contains(&a.brightness));
            assert!(!a.flip);
        }
        // With the flip: the same photometric draws, and about half the snippets mirrored.
        ranges.horizontal_flip = true;
        let (mut plain, mut flipping) = (SplitMix64::keyed(&[3]), SplitMix64::keyed(&[3]));
        let mut flips = 0;
        for _ in 0..1000 {
            let (a, b) = (
                Augmentation::draw(
                    &mut SplitMix64::keyed(&[plain.next_u64()]),
                    &AugmentRanges {
                        horizontal_flip: false,
                        ..ranges
                    },
                ),
                Augmentation::draw(&mut SplitMix64::keyed(&[flipping.next_u64()]), &ranges),
            );
            assert_eq!((a.contrast, a.brightness), (b.contrast, b.brightness));
            flips += usize::from(b.flip);
        }
        assert!((400..600).contains(&flips), "{flips} of 1000 mirrored");
    }

    #[test]
    fn saturation_scales_colour_towards_luma_and_hue_turns_it_about_the_grey_axis() {
        let frame = Arc::new(vec![200u8, 40, 10, 90, 90, 90]);
        let item = SnippetItem {
            frames: vec![frame],
            intrinsics: [1.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        };
        let plane = |aug: Augmentation| pack(&[(item.clone(), aug)], 2, 1).frames;
        let (r, g, b): (f64, f64, f64) = (200.0 / 255.0, 40.0 / 255.0, 10.0 / 255.0);
        let luma = 0.299 * r + 0.587 * g + 0.114 * b;
        // Saturation 0: every channel of the coloured pixel is its luma; grey stays grey.
        let grey = plane(Augmentation {
            saturation: 0.0,
            ..Augmentation::NONE
        });
        for c in 0..3 {
            assert!((grey[2 * c] - luma as f32).abs() < 1e-6, "{grey:?}");
            assert!((grey[2 * c + 1] - 90.0 / 255.0).abs() < 1e-6, "{grey:?}");
        }
        // Saturation 1.2: a fifth farther from the luma in every channel, and 1.5 clips at
        // white where the red would pass it.
        let vivid = plane(Augmentation {
            saturation: 1.2,
            ..Augmentation::NONE
        });
        for (c, v) in [(0, r), (1, g), (2, b)] {
            let want = (luma + 1.2 * (v - luma)).max(0.0) as f32;
            assert!((vivid[2 * c] - want).abs() < 1e-5, "{vivid:?}");
        }
        let clipped = plane(Augmentation {
            saturation: 1.5,
            ..Augmentation::NONE
        });
        assert_eq!(clipped[0], 1.0);
        // A third of a turn about (1, 1, 1) carries red to green, green to blue, blue to red.
        let turned = plane(Augmentation {
            hue: 1.0 / 3.0,
            ..Augmentation::NONE
        });
        for (c, want) in [(0, b), (1, r), (2, g)] {
            assert!((turned[2 * c] - want as f32).abs() < 1e-5, "{turned:?}");
            assert!(
                (turned[2 * c + 1] - 90.0 / 255.0).abs() < 1e-5,
                "grey moved: {turned:?}"
            );
        }
        // No draw leaves the values bit for bit, as before the colour jitter existed.
        assert!(Augmentation::NONE.colour_matrix().is_none());
        assert_eq!(
            plane(Augmentation::NONE),
            [200.0, 90.0, 40.0, 90.0, 10.0, 90.0].map(|v: f32| v / 255.0)
        );
    }

    #[test]
    fn colour_jitter_draws_follow_the_earlier_draws_within_their_ranges() {
        let plain = AugmentRanges {
            contrast: (0.8, 1.2),
            brightness: 10.0,
            horizontal_flip: true,
            saturation: 0.0,
            hue: 0.0,
        };
        let jitter = AugmentRanges {
            saturation: 0.2,
            hue: 0.1,
            ..plain
        };
        let (mut sat_seen, mut hue_seen) = ((f64::MAX, f64::MIN), (f64::MAX, f64::MIN));
        for k in 0..1000u64 {
            let a = Augmentation::draw(&mut SplitMix64::keyed(&[k]), &plain);
            let b = Augmentation::draw(&mut SplitMix64::keyed(&[k]), &jitter);
            assert_eq!(
                (a.contrast, a.brightness, a.flip),
                (b.contrast, b.brightness, b.flip)
            );
            assert_eq!((a.saturation, a.hue), (1.0, 0.0));
            assert!((0.8..1.2).contains(&b.saturation) && (-0.1..0.1).contains(&b.hue));
            sat_seen = (sat_seen.0.min(b.saturation), sat_seen.1.max(b.saturation));
            hue_seen = (hue_seen.0.min(b.hue), hue_seen.1.max(b.hue));
        }
        assert!(sat_seen.0 < 0.82 && sat_seen.1 > 1.18, "{sat_seen:?}");
        assert!(hue_seen.0 < -0.09 && hue_seen.1 > 0.09, "{hue_seen:?}");
    }

    #[test]
    fn a_mirrored_snippet_is_a_true_camera_of_the_mirrored_world() {
        // A 3x1 frame, pixels (1,1,1), (2,2,2), (3,3,3); K with fx 2, skew 0.25, cx 0.7.
        let frame = Arc::new(vec![1u8, 1, 1, 2, 2, 2, 3, 3, 3]);
        let k = [2.0, 0.25, 0.7, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0];
        let item = SnippetItem {
            frames: vec![frame.clone(), frame],
            intrinsics: k,
        };
        let flip = Augmentation {
            flip: true,
            ..Augmentation::NONE
        };
        let host = pack(&[(item, flip)], 3, 1);
        let red: Vec<f32> = host.frames[0..3].iter().map(|v| v * 255.0).collect();
        assert_eq!(red, [3.0, 2.0, 1.0]);
        let m: Vec<f64> = host.intrinsics.iter().map(|v| *v as f64).collect();
        // A point (X, Y, Z) seen at u through K is seen at W - 1 - u (centre convention)
        // through the mirrored K when the world is mirrored, X -> -X.
        let (x, y, z) = (0.3, -0.2, 1.7);
        let u = (k[0] * x + k[1] * y) / z + k[2];
        let u_mirrored = (m[0] * -x + m[1] * y) / z + m[2];
        assert!(
            (u_mirrored - (3.0 - 1.0 - u)).abs() < 1e-6,
            "{u_mirrored} vs {}",
            2.0 - u
        );
        assert_eq!([m[4], m[5], m[8]], [2.0, 0.0, 1.0]);
    }
}
