use std::collections::HashSet;
use std::path::PathBuf;

use anyhow::{Context, Result};
use monoba_data::prepare::{prepare, PrepareConfig, StaticRule};
use monoba_data::sources::{folder_sequence, kitti_sequences};
use monoba_kitti::splits::{SplitList, StaticFrames, TestScenes};

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["kitti_raw", "frames"])))]
pub struct Args {
    /// KITTI raw root (or a `monoba synth` output): every drive x colour camera is a sequence.
    #[arg(long)]
    kitti_raw: Option<PathBuf>,
    /// A folder of video frames (PNG/JPEG, name order), with --intrinsics.
    #[arg(long, requires = "intrinsics")]
    frames: Option<PathBuf>,
    /// Intrinsics of --frames at their size: `fx fy cx cy`, a 3x3 matrix or a 3x4 projection.
    #[arg(long)]
    intrinsics: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 416)]
    width: u32,
    #[arg(long, default_value_t = 128)]
    height: u32,
    /// Frames per training snippet (the paper: 3).
    #[arg(long, default_value_t = 3)]
    snippet_frames: usize,
    /// SfMLearner's static_frames.txt; without it, oxts speed or image change decides.
    #[arg(long)]
    static_frames: Option<PathBuf>,
    /// Ground speed below which a frame is static (m/s), when oxts exist and no list is given.
    #[arg(long, default_value_t = 0.5)]
    min_speed: f64,
    /// Mean grey-level change (0..1) below which a frame is static, when nothing else is known.
    #[arg(long, default_value_t = 0.01)]
    min_image_change: f64,
    /// SfMLearner's test_scenes_eigen.txt: these drives are never used.
    #[arg(long)]
    test_scenes: Option<PathBuf>,
    /// Exclude every drive named in this split list (repeatable). A `monoba synth` output's own
    /// splits/test_files.txt is excluded by default.
    #[arg(long)]
    exclude_split: Vec<PathBuf>,
    #[arg(long, default_value_t = 10)]
    val_percent: u32,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// JPEG (quality 95) instead of PNG.
    #[arg(long)]
    jpeg: bool,
    /// Replace an earlier `monoba prepare` output in --out.
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args) -> Result<()> {
    let mut excluded_drives = HashSet::new();
    let mut exclude = args.exclude_split.clone();
    if let Some(root) = &args.kitti_raw {
        let own_test = root.join("splits/test_files.txt");
        if exclude.is_empty()
            && root.join(monoba_synth::MARKER_FILE).is_file()
            && own_test.is_file()
        {
            println!(
                "synthetic world: excluding the drives of {}",
                own_test.display()
            );
            exclude.push(own_test);
        }
    }
    for split in &exclude {
        for e in SplitList::read(split)?.entries {
            excluded_drives.insert(e.drive);
        }
    }
    let config = PrepareConfig {
        width: args.width,
        height: args.height,
        snippet_frames: args.snippet_frames,
        static_rule: StaticRule {
            list: args
                .static_frames
                .as_deref()
                .map(StaticFrames::read)
                .transpose()?,
            min_speed_mps: args.min_speed,
            min_image_change: args.min_image_change,
        },
        test_scenes: args
            .test_scenes
            .as_deref()
            .map(TestScenes::read)
            .transpose()?,
        excluded_drives,
        val_percent: args.val_percent,
        seed: args.seed,
        jpeg: args.jpeg,
        force: args.force,
    };
    config.validate()?;
    let sequences = match (&args.kitti_raw, &args.frames, &args.intrinsics) {
        (Some(root), _, _) => {
            kitti_sequences(root).with_context(|| format!("reading {}", root.display()))?
        }
        (None, Some(frames), Some(k)) => vec![folder_sequence(frames, k)?],
        _ => unreachable!("clap requires --kitti-raw or --frames with --intrinsics"),
    };
    anyhow::ensure!(
        !sequences.is_empty(),
        "no sequences found (no image_02/image_03 folders)"
    );
    let total: usize = sequences.iter().map(|s| s.frames.len()).sum();
    let bar = crate::progress::progress(total as u64, "prepare");
    let summary = prepare(&sequences, &config, &args.out, &|| bar.inc(1))?;
    bar.finish_and_clear();
    println!(
        "prepared {} sequences ({} excluded) into {}: {} frames written, {} static removed, {} train / {} val snippets of {} frames, {:.1} s",
        summary.sequences,
        summary.excluded_sequences.len(),
        args.out.display(),
        summary.frames_written,
        summary.static_frames_removed,
        summary.train_snippets,
        summary.val_snippets,
        config.snippet_frames,
        summary.seconds
    );
    for gap in &summary.gaps {
        println!("gap: {gap}; no snippet spans it");
    }
    Ok(())
}
