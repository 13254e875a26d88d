//! `monoba export`: the trained networks as ONNX models, for ONNX Runtime, TensorRT, OpenVINO.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use burn::tensor::Device;
use monoba_core::onnx::{self, DEPTH_INPUT, DEPTH_OUTPUTS, OPSET, POSE_INPUTS, POSE_OUTPUT};
use monoba_train::checkpoint::{write_atomic, Checkpoint};

use super::create_parent;

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("model").required(true).multiple(true).args(["onnx", "pose_onnx"])))]
pub struct Args {
    /// A run folder (its latest checkpoint), a checkpoint folder, or its model.bpk.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The depth network as an ONNX file: input `image` [batch, 3, H, W] RGB in [0, 1];
    /// outputs `disparity`, `inverse_depth` (divided by its mean, as `predict` writes) and
    /// `depth` (its reciprocal, relative), each [batch, 1, h, w] at the network's finest size.
    #[arg(long)]
    pub onnx: Option<PathBuf>,
    /// The pose network as an ONNX file: inputs `frame_a`, `frame_b`; output `pose`
    /// [batch, 6], (tx, ty, tz, rx, ry, rz) mapping camera a's points into camera b.
    #[arg(long)]
    pub pose_onnx: Option<PathBuf>,
    /// Input height (default: the size the model was trained at).
    #[arg(long)]
    pub height: Option<usize>,
    /// Input width (default: the size the model was trained at).
    #[arg(long)]
    pub width: Option<usize>,
}

/// Writes `bytes` to `path` through a temporary file, so an existing file is replaced only by
/// a complete one.
fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    create_parent(path)?;
    write_atomic(path, bytes)?;
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    for (flag, value) in [("--height", args.height), ("--width", args.width)] {
        if value == Some(0) {
            bail!("{flag} 0: the input must have at least one pixel");
        }
    }
    let checkpoint = Checkpoint::resolve(&args.checkpoint, false)?;
    let model_config = &checkpoint.config.model;
    let height = args.height.unwrap_or(model_config.input.height);
    let width = args.width.unwrap_or(model_config.input.width);
    let model = checkpoint.prediction_model(&Device::flex())?;
    let metadata = [
        ("monoba.checkpoint", checkpoint.dir.display().to_string()),
        ("monoba.step", checkpoint.state.step.to_string()),
        (
            "monoba.model_config",
            serde_json::to_string(model_config).context("model config as JSON")?,
        ),
        (
            "monoba.input",
            format!("RGB in [0, 1], NCHW, {height}x{width} (resize bilinear before)"),
        ),
    ];
    if let Some(path) = &args.onnx {
        let m = onnx::depth_model(&model.depth, height, width, &metadata)?;
        write(path, &onnx::to_bytes(&m))?;
        println!(
            "wrote {} (opset {OPSET}): {DEPTH_INPUT} [batch, 3, {height}, {width}] → {}",
            path.display(),
            DEPTH_OUTPUTS.join(", ")
        );
    }
    if let Some(path) = &args.pose_onnx {
        let m = onnx::pose_model(&model.pose, height, width, &metadata)?;
        write(path, &onnx::to_bytes(&m))?;
        println!(
            "wrote {} (opset {OPSET}): {} [batch, 3, {height}, {width}] → {POSE_OUTPUT} [batch, 6]",
            path.display(),
            POSE_INPUTS.join(", ")
        );
    }
    Ok(())
}
