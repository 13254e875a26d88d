use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::ValueEnum;
use monoba_eval::pose::{
    monodepth2_ate, read_kitti_poses, read_pose_npy, read_tum, sfmlearner_ate,
    sfmlearner_ate_snippets,
};
use nalgebra::Matrix4;

#[derive(Clone, Copy, ValueEnum)]
pub enum Protocol {
    /// 5-frame snippets of a global trajectory, each relative to its first frame.
    Sfmlearner,
    /// Pairwise poses chained into 5-frame tracks (monodepth2 evaluate_pose.py).
    Monodepth2,
}

#[derive(clap::Args)]
pub struct Args {
    /// Ground-truth trajectory (KITTI odometry format), or with --snippets a folder of TUM files.
    #[arg(long)]
    gt: PathBuf,
    /// Predictions: a global trajectory (sfmlearner), pairwise poses (monodepth2; KITTI text
    /// with N-1 lines or a `[N-1, 4, 4]` .npy), or with --snippets a folder of TUM files.
    #[arg(long)]
    pred: PathBuf,
    #[arg(long, value_enum, default_value = "sfmlearner")]
    protocol: Protocol,
    /// --gt and --pred are folders of TUM snippet files matched by name (SfMLearner's layout).
    #[arg(long)]
    snippets: bool,
}

fn read_pairwise(path: &Path) -> Result<Vec<Matrix4<f64>>> {
    if path.extension().is_some_and(|e| e == "npy") {
        Ok(read_pose_npy(path)?)
    } else {
        Ok(read_kitti_poses(path)?)
    }
}

fn snippet_pairs(
    gt_dir: &Path,
    pred_dir: &Path,
) -> Result<
    Vec<(
        Vec<monoba_eval::pose::TumPose>,
        Vec<monoba_eval::pose::TumPose>,
    )>,
> {
    let mut names: Vec<PathBuf> = std::fs::read_dir(gt_dir)
        .with_context(|| format!("reading {}", gt_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "txt"))
        .collect();
    names.sort();
    names
        .iter()
        .map(|g| {
            let p = pred_dir.join(g.file_name().expect("a file"));
            anyhow::ensure!(
                p.is_file(),
                "{}: missing prediction for {}",
                p.display(),
                g.display()
            );
            Ok((read_tum(g)?, read_tum(&p)?))
        })
        .collect()
}

/// SfMLearner's `associate` tolerance between timestamps, seconds.
const MAX_TIME_DIFFERENCE: f64 = 0.01;

pub fn run(args: Args) -> Result<()> {
    let report = if args.snippets {
        sfmlearner_ate_snippets(&snippet_pairs(&args.gt, &args.pred)?, MAX_TIME_DIFFERENCE)?
    } else {
        let gt = read_kitti_poses(&args.gt)?;
        match args.protocol {
            Protocol::Sfmlearner => sfmlearner_ate(&gt, &read_kitti_poses(&args.pred)?)?,
            Protocol::Monodepth2 => monodepth2_ate(&gt, &read_pairwise(&args.pred)?)?,
        }
    };
    println!("{}", report.summary());
    println!(
        "JSON: {}",
        serde_json::json!({"protocol": report.protocol, "snippets": report.snippets, "ate_mean": report.mean, "ate_std": report.std})
    );
    Ok(())
}
