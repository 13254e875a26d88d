//! Depth and camera motion for images with trained networks.
//!
//! Images of any size are resized (bilinear, `image`'s triangle filter) to the network's input
//! size, run through the depth network in batches, and the finest output inverse depth is
//! normalised by its mean (DDVO, as in training). Depth is its reciprocal: monocular depth is
//! known up to one scale per image, so it is relative (mean inverse depth 1) until a scale is
//! supplied (median scaling against ground truth in evaluation, `--scale` in `predict`).

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use image::imageops::FilterType;
use image::RgbImage;
use monoba_core::geometry::pose_vector_to_transform;
use monoba_core::nets::{normalize_inverse_depth, DispNet, PoseNet};
use monoba_core::ModelConfig;
use monoba_eval::map::{Depth, InverseDepth, Map};

use crate::checkpoint::Checkpoint;
use crate::Result;

/// The device a network's parameters live on (Flex for one without parameters).
fn device_of<M: Module>(net: &M) -> Device {
    net.devices()
        .into_iter()
        .next()
        .unwrap_or_else(Device::flex)
}

/// One image as the network's `[1, 3, h, w]` input: resized (bilinear, `image`'s triangle
/// filter) to `(w, h)` unless it is that size already.
fn network_input(img: &RgbImage, (w, h): (u32, u32), device: &Device) -> Tensor<4> {
    let resized;
    let img = if img.dimensions() == (w, h) {
        img
    } else {
        resized = image::imageops::resize(img, w, h, FilterType::Triangle);
        &resized
    };
    image_tensor(img.as_raw(), w as usize, h as usize, device)
}

/// `(width, height)` a model of `config` sees.
fn input_size(config: &ModelConfig) -> (u32, u32) {
    (config.input.width as u32, config.input.height as u32)
}

/// A depth network ready for inference.
pub struct DepthPredictor {
    net: DispNet,
    config: ModelConfig,
    device: Device,
    flip_average: bool,
}

/// The share of the width, at each side, where [`blend_with_mirror`] takes one prediction
/// alone, and the share over which it then ramps to the mean of the two (monodepth's
/// post-processing, Godard et al. 2017, Sec. 4: 5 % each).
const MIRROR_EDGE: f32 = 0.05;

/// Blends the inverse depth `direct` of an image with `mirrored`, the inverse depth of its
/// mirror image flipped back, both `[h, w]` row-major: the mean of the two in the middle of
/// the frame; at the left edge the mirrored image's (whose right edge it was), at the right
/// edge the direct one, so that each border takes the prediction that saw it with image
/// content beside it; linear ramps between.
///
/// Convention: column `x` of `w` sits at `u = x / (w − 1)` in [0, 1].
fn blend_with_mirror(direct: &[f32], mirrored: &[f32], w: usize) -> Vec<f32> {
    let ramp = |u: f32| 1.0 - ((u - MIRROR_EDGE) / MIRROR_EDGE).clamp(0.0, 1.0);
    let weights: Vec<(f32, f32)> = (0..w)
        .map(|x| {
            let u = if w > 1 {
                x as f32 / (w - 1) as f32
            } else {
                0.5
            };
            // Weight of the mirrored prediction alone, and of the direct one alone.
            (ramp(u), ramp(1.0 - u))
        })
        .collect();
    direct
        .iter()
        .zip(mirrored)
        .enumerate()
        .map(|(i, (&d, &m))| {
            let (wm, wd) = weights[i % w];
            wd * d + wm * m + (1.0 - wm - wd) * 0.5 * (d + m)
        })
        .collect()
}

impl DepthPredictor {
    /// From a network (any device, autodiff or not: it is switched to inference).
    pub fn new(net: &DispNet, config: ModelConfig) -> Self {
        let net = net.valid();
        let device = device_of(&net);
        Self {
            net,
            config,
            device,
            flip_average: false,
        }
    }

    /// From a checkpoint on `device` (its weights' average, if the run keeps one).
    pub fn from_checkpoint(checkpoint: &Checkpoint, device: &Device) -> Result<Self> {
        let model = checkpoint.prediction_model(device)?;
        Ok(Self::new(&model.depth, checkpoint.config.model.clone()))
    }

    /// With `on`, each image's inverse depth is blended with that of its mirror image
    /// (monodepth's post-processing, [`blend_with_mirror`]): twice the network's work, and
    /// less of one pass's noise and border artefacts.
    pub fn with_flip_average(mut self, on: bool) -> Self {
        self.flip_average = on;
        self
    }

    /// `(width, height)` the network sees.
    pub fn input_size(&self) -> (u32, u32) {
        input_size(&self.config)
    }

    /// Normalised inverse depth (mean 1) of each image at the network's finest output size
    /// (2x the input with super-resolution), `batch` images per forward pass.
    pub fn inverse_depth(&self, images: &[RgbImage], batch: usize) -> Vec<Map<InverseDepth>> {
        let size = self.input_size();
        let mut out = Vec::with_capacity(images.len());
        for chunk in images.chunks(batch.max(1)) {
            let tensors: Vec<Tensor<4>> = chunk
                .iter()
                .map(|img| network_input(img, size, &self.device))
                .collect();
            let x = Tensor::cat(tensors, 0);
            let b = chunk.len();
            let x = match self.flip_average {
                true => Tensor::cat(vec![x.clone(), x.flip([3])], 0),
                false => x,
            };
            let disp = normalize_inverse_depth(self.net.forward(x).disparities[0].clone());
            let disp = match self.flip_average {
                // The mirror images' maps, flipped back to the images' orientation.
                true => Tensor::cat(
                    vec![disp.clone().narrow(0, 0, b), disp.narrow(0, b, b).flip([3])],
                    0,
                ),
                false => disp,
            };
            let [_, _, dh, dw] = disp.dims();
            let values: Vec<f32> = disp
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .expect("f32 data");
            let plane = dh * dw;
            for i in 0..b {
                let direct = &values[i * plane..(i + 1) * plane];
                let map = match self.flip_average {
                    true => {
                        let mirrored = &values[(b + i) * plane..(b + i + 1) * plane];
                        let mut blended = blend_with_mirror(direct, mirrored, dw);
                        // Mean 1 again, as every map this returns.
                        let mean = blended.iter().map(|&v| v as f64).sum::<f64>() / plane as f64;
                        blended
                            .iter_mut()
                            .for_each(|v| *v = (*v as f64 / mean) as f32);
                        blended
                    }
                    false => direct.to_vec(),
                };
                out.push(Map::new(dh, dw, map));
            }
        }
        out
    }
}

/// A pose network ready for inference: the motion between consecutive frames.
pub struct PosePredictor {
    net: PoseNet,
    config: ModelConfig,
    device: Device,
}

impl PosePredictor {
    /// From a network (any device, autodiff or not: it is switched to inference).
    pub fn new(net: &PoseNet, config: ModelConfig) -> Self {
        let net = net.valid();
        let device = device_of(&net);
        Self {
            net,
            config,
            device,
        }
    }

    /// From a checkpoint on `device` (its weights' average, if the run keeps one).
    pub fn from_checkpoint(checkpoint: &Checkpoint, device: &Device) -> Result<Self> {
        let model = checkpoint.prediction_model(device)?;
        Ok(Self::new(&model.pose, checkpoint.config.model.clone()))
    }

    /// `T(i+1 ← i)` for each consecutive pair of `frames` (`frames.len() − 1` motions), each a
    /// row-major 4x4 rigid transform mapping points of camera `i` into camera `i+1`, with the
    /// translation in the network's own (unknown) scale; `batch` pairs per forward pass.
    /// Frames are resized to the network's input size as in training.
    pub fn next_from_current(&self, frames: &[RgbImage], batch: usize) -> Vec<[f64; 16]> {
        let size = input_size(&self.config);
        let tensors: Vec<Tensor<4>> = frames
            .iter()
            .map(|img| network_input(img, size, &self.device))
            .collect();
        let pairs = tensors.len().saturating_sub(1);
        let mut out = Vec::with_capacity(pairs);
        let mut first = 0;
        while first < pairs {
            let end = (first + batch.max(1)).min(pairs);
            let a = Tensor::cat(tensors[first..end].to_vec(), 0);
            let b = Tensor::cat(tensors[first + 1..end + 1].to_vec(), 0);
            let transform = pose_vector_to_transform(self.net.forward(a, b));
            let values: Vec<f32> = transform
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .expect("f32 data");
            for m in values.chunks_exact(16) {
                let mut t = [0f64; 16];
                t.iter_mut().zip(m).for_each(|(d, v)| *d = *v as f64);
                out.push(t);
            }
            first = end;
        }
        out
    }
}

/// Depth (`1 / inverse depth`) times `scale`, the inverse depth resized (OpenCV bilinear, as
/// evaluation) to `height x width` first.
pub fn depth_at(
    inverse_depth: &Map<InverseDepth>,
    height: usize,
    width: usize,
    scale: f32,
) -> Map<Depth> {
    inverse_depth.to_depth(height, width, scale)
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
    use monoba_core::MonobaModel;

    #[test]
    fn the_blend_takes_each_border_from_one_prediction_and_the_mean_between() {
        let w = 41;
        let direct: Vec<f32> = (0..2 * w).map(|i| 1.0 + (i % w) as f32).collect();
        let mirrored: Vec<f32> = (0..2 * w).map(|i| 100.0 + (i % w) as f32).collect();
        let b = blend_with_mirror(&direct, &mirrored, w);
        for row in 0..2 {
            let at = |x: usize| b[row * w + x];
            // u = x / 40: the mirrored alone up to u = 0.05 (x <= 2), the direct alone from
            // u = 0.95 (x >= 38), the mean for 0.1 <= u <= 0.9 (x in 4..=36).
            let near = |a: f32, b: f32| assert!((a - b).abs() < 1e-4, "{a} vs {b}");
            near(at(0), mirrored[0]);
            near(at(2), mirrored[2]);
            near(at(40), direct[40]);
            near(at(38), direct[38]);
            for x in 4..=36 {
                assert!(
                    (at(x) - 0.5 * (direct[x] + mirrored[x])).abs() < 1e-4,
                    "{x}"
                );
            }
            // The ramp: x = 3 (u = 0.075) is halfway between the mirrored and the mean.
            let half = 0.5 * (mirrored[3] + 0.5 * (direct[3] + mirrored[3]));
            assert!((at(3) - half).abs() < 1e-4, "{} vs {half}", at(3));
        }
    }

    #[test]
    fn flip_averaging_commutes_with_mirroring_the_image() {
        let config = ModelConfig::new().at_size(16, 48).narrowed(4, 4);
        let model = MonobaModel::new(&config, &Device::flex());
        let predictor = DepthPredictor::new(&model.depth, config.clone()).with_flip_average(true);
        let image = RgbImage::from_fn(48, 16, |x, y| {
            image::Rgb([(x * 5) as u8, (y * 13) as u8, ((x * y) % 251) as u8])
        });
        let mirror = image::imageops::flip_horizontal(&image);
        let maps = predictor.inverse_depth(&[image.clone(), mirror], 2);
        let (h, w) = (maps[0].height, maps[0].width);
        // The averaged map of the mirror image, mirrored, is the averaged map of the image:
        // each is the same two passes, blended with mirrored weights.
        for y in 0..h {
            for x in 0..w {
                let a = maps[0].data[y * w + x];
                let b = maps[1].data[y * w + (w - 1 - x)];
                assert!((a - b).abs() <= 1e-5 * a.abs(), "({y}, {x}): {a} vs {b}");
            }
        }
        // Not the single pass: the network is not mirror-symmetric.
        let plain = DepthPredictor::new(&model.depth, config).inverse_depth(&[image], 1);
        assert!(plain[0].data != maps[0].data);
        let mean = maps[0].data.iter().map(|&v| v as f64).sum::<f64>() / (h * w) as f64;
        assert!((mean - 1.0).abs() < 1e-5, "mean {mean}");
    }
}
