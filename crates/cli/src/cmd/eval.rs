use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::ValueEnum;
use monoba_eval::arrays::read_maps;
use monoba_eval::depth::{
    evaluate, Crop, DepthEvalOptions, PredKind, Scaling, KITTI_MAX_DEPTH, KITTI_MIN_DEPTH,
};

#[derive(Clone, Copy, ValueEnum)]
pub enum Kind {
    Disparity,
    Depth,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum CropArg {
    Garg,
    Eigen,
    Full,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ScalingArg {
    /// Per-image median(gt) / median(pred).
    Median,
    /// One factor for all images (--scale-factor).
    Fixed,
    /// Predictions are metric (`predict --camera-height` or `--scale-from-oxts` depths.npy;
    /// also spelt `camera-height`, `metric`).
    #[value(alias = "camera-height", alias = "metric")]
    None,
}

#[derive(clap::Args)]
pub struct Args {
    /// Ground truth `.npz` from `monoba export-gt` (or any `[N, H, W]` .npy/.npz).
    #[arg(long)]
    gt: PathBuf,
    /// Predictions `[N, H, W]` (or `[N, 1, H, W]`) `.npy`/`.npz`, any resolution, in split order.
    #[arg(long)]
    pred: PathBuf,
    #[arg(long, value_enum, default_value = "disparity")]
    pred_kind: Kind,
    #[arg(long, default_value_t = KITTI_MIN_DEPTH)]
    min_depth: f64,
    #[arg(long, default_value_t = KITTI_MAX_DEPTH)]
    max_depth: f64,
    #[arg(long, value_enum, default_value = "garg")]
    crop: CropArg,
    #[arg(long, value_enum, default_value = "median")]
    scaling: ScalingArg,
    /// The factor of `--scaling fixed` (5.4 for stereo-trained monodepth2 models).
    #[arg(long, default_value_t = 1.0)]
    scale_factor: f64,
    /// Also write the full report (options, means, per-image results) as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let options = DepthEvalOptions {
        pred_kind: match args.pred_kind {
            Kind::Disparity => PredKind::Disparity,
            Kind::Depth => PredKind::Depth,
        },
        min_depth: args.min_depth,
        max_depth: args.max_depth,
        crop: match args.crop {
            CropArg::Garg => Crop::Garg,
            CropArg::Eigen => Crop::Eigen,
            CropArg::Full => Crop::Full,
        },
        scaling: match args.scaling {
            ScalingArg::Median => Scaling::Median,
            ScalingArg::Fixed => Scaling::Fixed(args.scale_factor),
            ScalingArg::None => Scaling::None,
        },
    };
    options.validate()?;
    let gt = read_maps(&args.gt)?;
    let pred = read_maps(&args.pred)?;
    let report = evaluate(&gt, &pred, &options).with_context(|| {
        format!(
            "evaluating {} against {}",
            args.pred.display(),
            args.gt.display()
        )
    })?;
    print!("{}", report.table());
    println!("\nLaTeX: {}", report.latex_row());
    let means: serde_json::Value = serde_json::json!({
        "images": report.images,
        "metrics": report.mean,
        "ratio_median": report.ratio_median,
        "ratio_std": report.ratio_std,
        "by_range": report.by_range,
    });
    println!("JSON: {means}");
    if let Some(path) = &args.json {
        super::replace_file(path, |tmp| Ok(std::fs::write(tmp, report.to_json())?))?;
    }
    Ok(())
}
