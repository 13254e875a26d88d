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
        }
    }

    /// From a checkpoint on `device`.
    pub fn from_checkpoint(checkpoint: &Checkpoint, device: &Device) -> Result<Self> {
        let model = checkpoint.model(device)?;
        Ok(Self::new(&model.depth, checkpoint.config.model.clone()))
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
            let disp = normalize_inverse_depth(self.net.forward(x).disparities[0].clone());
            let [b, _, dh, dw] = disp.dims();
            let values: Vec<f32> = disp
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .expect("f32 data");
            for i in 0..b {
                out.push(Map::new(
                    dh,
                    dw,
                    values[i * dh * dw..(i + 1) * dh * dw].to_vec(),
                ));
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

    /// From a checkpoint on `device`.
    pub fn from_checkpoint(checkpoint: &Checkpoint, device: &Device) -> Result<Self> {
        let model = checkpoint.model(device)?;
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
