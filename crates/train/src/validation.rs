//! Validation during training: Eigen-protocol metrics of the depth network on an evaluation
//! split with ground truth, and the objective on held-out snippets.
//!
//! The metrics are exactly `monoba eval`'s (monodepth2's protocol: Garg crop, depth in
//! (1e-3, 80) m, per-image median scaling, prediction resized to the ground truth with OpenCV's
//! bilinear rule), so the curve's last point equals what `monoba eval` reports for the same
//! checkpoint.

use std::path::{Path, PathBuf};

use burn::module::Module;
use image::RgbImage;
use monoba_core::{objective, MonobaModel};
use monoba_eval::arrays::read_maps;
use monoba_eval::depth::{evaluate, DepthEvalOptions, DepthReport};
use monoba_eval::map::Map;
use monoba_eval::DepthMap;
use monoba_kitti::splits::SplitList;

use crate::batcher::{pack, to_batch, Augmentation};
use crate::dataset::SnippetDataset;
use crate::infer::DepthPredictor;
use crate::visual::colorize_inverse_depth;
use crate::{Result, TrainConfig, TrainError};

/// Frames of a split with their ground truth, decoded once.
pub struct EvalSet {
    pub split: PathBuf,
    pub images: Vec<RgbImage>,
    pub gt: Vec<DepthMap>,
}

impl EvalSet {
    /// Reads the frames of `split` (monodepth2 or SfMLearner grammar) under the KITTI raw
    /// tree `root` and the ground truth `gt` (`monoba export-gt` output, in split order).
    pub fn open(root: &Path, split: &Path, gt: &Path) -> Result<Self> {
        let list = SplitList::read(split)?;
        let gt_maps = read_maps(gt)?;
        if gt_maps.len() != list.entries.len() {
            return Err(TrainError::bad_input(
                gt,
                format!(
                    "holds {} ground-truth maps, the split {} lists {} frames",
                    gt_maps.len(),
                    split.display(),
                    list.entries.len()
                ),
            ));
        }
        let mut images = Vec::with_capacity(list.entries.len());
        for e in &list.entries {
            let path = e.drive_in(root).image(e.side.camera(), e.frame)?;
            let img = monoba_data::image_file::open_image(&path)
                .map_err(|err| TrainError::bad_input(&path, format!("cannot decode: {err}")))?
                .to_rgb8();
            images.push(img);
        }
        Ok(Self {
            split: split.to_path_buf(),
            images,
            gt: gt_maps,
        })
    }

    /// Keeps every `stride`-th frame (a quicker periodic validation).
    pub fn subsample(mut self, stride: usize) -> Self {
        let stride = stride.max(1);
        self.images = self.images.into_iter().step_by(stride).collect();
        self.gt = self.gt.into_iter().step_by(stride).collect();
        self
    }

    pub fn len(&self) -> usize {
        self.images.len()
    }

    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// The Eigen-protocol report of `predictor` on this set.
    pub fn evaluate(&self, predictor: &DepthPredictor) -> Result<DepthReport> {
        let pred: Vec<DepthMap> = predictor
            .inverse_depth(&self.images, 8)
            .into_iter()
            .map(Map::into_grid)
            .collect();
        // The default options read the predictions as inverse depth (`PredKind::Disparity`).
        Ok(evaluate(&self.gt, &pred, &DepthEvalOptions::default())?)
    }
}

/// A validation sample as written: its file and its PNG bytes.
pub struct Sample {
    pub path: PathBuf,
    pub png: Vec<u8>,
    pub width: u32,
    pub height: u32,
}

/// Writes the inverse depth of the set's first image as `DIR/step-NNNNNNNN.png` (magma),
/// through a temporary name, so a full disk leaves no half image under the step's name.
pub fn write_sample(
    predictor: &DepthPredictor,
    set: &EvalSet,
    dir: &Path,
    step: usize,
) -> Result<Sample> {
    std::fs::create_dir_all(dir).map_err(|err| TrainError::io("create", dir, err))?;
    let disp = predictor.inverse_depth(&set.images[..1], 1);
    let path = dir.join(format!("step-{step:08}.png"));
    let image = colorize_inverse_depth(&disp[0]);
    let mut png = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|err| TrainError::bad_input(&path, format!("encoding PNG: {err}")))?;
    crate::checkpoint::write_atomic(&path, &png)?;
    Ok(Sample {
        path,
        png,
        width: image.width(),
        height: image.height(),
    })
}

/// Mean objective of `config` over the first `count` snippets of `dataset` (no augmentation,
/// no gradient), a training batch at a time.
pub fn validation_loss(
    model: &MonobaModel,
    config: &TrainConfig,
    dataset: &SnippetDataset,
    count: usize,
) -> Result<Option<f64>> {
    let batch = config.batch_size;
    let input = &config.model.input;
    let count = count.min(dataset.len());
    if count == 0 {
        return Ok(None);
    }
    let model = model.valid();
    let device = model
        .devices()
        .into_iter()
        .next()
        .expect("a model lives on a device");
    let (w, h) = dataset.size();
    let mut sum = 0.0;
    let mut i = 0;
    while i < count {
        let end = (i + batch).min(count);
        let items = (i..end)
            .map(|j| Ok((dataset.get(j)?, Augmentation::NONE)))
            .collect::<Result<Vec<_>>>()?;
        let host = pack(&items, w as usize, h as usize);
        let b = to_batch(&host, input.width, input.height, &device);
        let (_, bd) = objective(&model, &b, &config.objective);
        sum += bd.total * (end - i) as f64;
        i = end;
    }
    Ok(Some(sum / count as f64))
}
