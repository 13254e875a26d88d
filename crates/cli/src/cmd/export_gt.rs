use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::ValueEnum;
use monoba_kitti::gt_depth::{export_split, DepthSource, DuplicateRule, GtDepthOptions, GtSource};
use monoba_kitti::splits::SplitList;

#[derive(Clone, Copy, ValueEnum)]
pub enum Source {
    /// Project the velodyne scans (Eigen protocol).
    Velodyne,
    /// Read the KITTI depth-benchmark PNGs (proj_depth/groundtruth).
    Benchmark,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Depth {
    /// Velodyne x: the published protocol.
    LidarX,
    /// Camera z (third homogeneous coordinate of the projection).
    CameraZ,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Duplicates {
    /// monodepth2's off-by-one duplicate rule (its issue #506): the published protocol.
    Monodepth2,
    /// Nearest point per pixel.
    Nearest,
}

#[derive(clap::Args)]
pub struct Args {
    /// KITTI raw root (holding `2011_09_26/...`).
    #[arg(long)]
    kitti_raw: PathBuf,
    /// Split list, monodepth2 or SfMLearner grammar.
    #[arg(long)]
    split: PathBuf,
    /// Output `.npz` (`data`: one float32 map per split line, full resolution).
    #[arg(long)]
    out: PathBuf,
    #[arg(long, value_enum, default_value = "velodyne")]
    source: Source,
    #[arg(long, value_enum, default_value = "lidar-x")]
    depth: Depth,
    #[arg(long, value_enum, default_value = "monodepth2")]
    duplicates: Duplicates,
}

pub fn run(args: Args) -> Result<()> {
    let split = SplitList::read(&args.split)?;
    anyhow::ensure!(
        !split.entries.is_empty(),
        "{}: the split is empty",
        args.split.display()
    );
    let options = GtDepthOptions {
        camera: 2,
        depth: match args.depth {
            Depth::LidarX => DepthSource::LidarX,
            Depth::CameraZ => DepthSource::CameraZ,
        },
        duplicates: match args.duplicates {
            Duplicates::Monodepth2 => DuplicateRule::Monodepth2,
            Duplicates::Nearest => DuplicateRule::Nearest,
        },
    };
    let source = match args.source {
        Source::Velodyne => GtSource::Velodyne,
        Source::Benchmark => GtSource::Benchmark,
    };
    let start = Instant::now();
    let bar = crate::progress::progress(split.entries.len() as u64, "ground truth");
    let maps = export_split(&args.kitti_raw, &split, source, &options, &|| bar.inc(1))?;
    bar.finish_and_clear();
    monoba_eval::arrays::write_gt_npz(&args.out, &maps)
        .with_context(|| format!("writing the ground truth of {}", args.split.display()))?;
    let empty: Vec<String> = maps
        .iter()
        .zip(&split.entries)
        .enumerate()
        .filter(|(_, (m, _))| m.valid_count() == 0)
        .map(|(i, (_, e))| format!("line {} ({} {})", i + 1, e.drive, e.frame))
        .collect();
    if !empty.is_empty() {
        println!(
            "note: {} of {} maps have no valid pixel (an empty scan, or no point in view); \
             `monoba eval` refuses such a map (an empty mask): {}",
            empty.len(),
            maps.len(),
            empty.join(", ")
        );
    }
    let valid: usize = maps.iter().map(|m| m.valid_count()).sum();
    println!(
        "wrote {} ground-truth maps to {} ({} valid pixels, {:.1} per map; {:.2} s)",
        maps.len(),
        args.out.display(),
        valid,
        valid as f64 / maps.len() as f64,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
