//! The best fixed layout: how far a depth map that ignores the image can go on a split.
//!
//! Takes the per-pixel median of the true depth over every frame of the training drives and
//! scores that one map, unchanged, as the prediction for every test frame with the Eigen
//! protocol (Garg crop, 1e-3..80 m, per-image median scaling). A network that has learned only
//! "where in the image things usually are" scores about this; beating it needs the image.
//!
//! Usage: `cargo run --release -p monoba-lab --bin layout_template -- GT.npz
//! TRUTH_DEPTH_DIR...` where each `TRUTH_DEPTH_DIR` holds one `.npy` depth map per frame
//! (`monoba synth`'s `truth/<drive>/depth`; 0 = no surface, the sky) and `GT.npz` is
//! `monoba export-gt`'s ground truth of the test frames.

use std::path::PathBuf;

use monoba_eval::arrays::read_maps;
use monoba_eval::depth::{evaluate, DepthEvalOptions, PredKind};
use monoba_eval::DepthMap;

/// Depth given to a pixel that is sky in every training frame (it is then almost never in the
/// lidar ground truth either); metres, the synthetic world's far plane order.
const NO_SURFACE_DEPTH: f32 = 1000.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    if args.len() < 2 {
        return Err("usage: layout_template GT.npz TRUTH_DEPTH_DIR...".into());
    }
    let gt = read_maps(&args[0])?;
    let mut frames: Vec<DepthMap> = Vec::new();
    for dir in &args[1..] {
        frames.extend(read_maps(dir)?);
    }
    let first = frames.first().ok_or("no training frames read")?;
    let (h, w) = (first.height, first.width);
    if let Some(bad) = frames.iter().find(|f| (f.height, f.width) != (h, w)) {
        return Err(format!(
            "training maps differ in size: {}x{} and {}x{}",
            w, h, bad.width, bad.height
        )
        .into());
    }
    let mut template = DepthMap::zeros(h, w);
    let mut column: Vec<f32> = Vec::with_capacity(frames.len());
    for p in 0..h * w {
        column.clear();
        column.extend(frames.iter().map(|f| f.data[p]).filter(|d| *d > 0.0));
        template.data[p] = if column.is_empty() {
            NO_SURFACE_DEPTH
        } else {
            column.sort_by(f32::total_cmp);
            column[column.len() / 2]
        };
    }
    let options = DepthEvalOptions {
        pred_kind: PredKind::Depth,
        ..DepthEvalOptions::default()
    };
    let predictions = vec![template; gt.len()];
    let report = evaluate(&gt, &predictions, &options)?;
    println!(
        "layout template: per-pixel median of {} training frames ({w}x{h}), scored on {} test frames",
        frames.len(),
        gt.len()
    );
    print!("{}", report.table());
    Ok(())
}
