use std::path::PathBuf;

use anyhow::{Context, Result};
use monoba_eval::arrays::read_maps;
use monoba_eval::make3d::{evaluate, read_make3d_depth, Make3dMetrics};

#[derive(clap::Args)]
pub struct Args {
    /// Folder of `depth_sph_corr-*.mat` (Make3D `Gridlaser`), taken in name order unless
    /// `--files` lists them.
    #[arg(long)]
    gt_dir: PathBuf,
    /// Optional list of test names (`make3d_test_files.txt`: one `<name>` per line, read as
    /// `depth_sph_corr-<name>.mat`).
    #[arg(long)]
    files: Option<PathBuf>,
    /// Predicted depth `[N, H, W]` for the 2:1 crops (image rows 710:1562), in the same order.
    #[arg(long)]
    pred: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let paths: Vec<PathBuf> = match &args.files {
        Some(list) => monoba_kitti::without_bom(
            &std::fs::read_to_string(list)
                .with_context(|| format!("reading {}", list.display()))?,
        )
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(|name| args.gt_dir.join(format!("depth_sph_corr-{name}.mat")))
        .collect(),
        None => {
            let mut v: Vec<PathBuf> = std::fs::read_dir(&args.gt_dir)
                .with_context(|| format!("reading {}", args.gt_dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "mat"))
                .collect();
            v.sort();
            v
        }
    };
    anyhow::ensure!(
        !paths.is_empty(),
        "{}: no .mat files",
        args.gt_dir.display()
    );
    let gt = paths
        .iter()
        .map(|p| read_make3d_depth(p))
        .collect::<Result<Vec<_>, _>>()?;
    let pred = read_maps(&args.pred)?;
    let m = evaluate(&gt, &pred).with_context(|| {
        format!(
            "evaluating {} against the Make3D grids of {}",
            args.pred.display(),
            args.gt_dir.display()
        )
    })?;
    for name in Make3dMetrics::NAMES {
        print!("{name:>10} | ");
    }
    println!();
    for v in m.values() {
        print!("{v:>10.3} | ");
    }
    println!("\nJSON: {}", serde_json::to_string(&m)?);
    Ok(())
}
