use std::collections::HashSet;
use std::path::PathBuf;

use anyhow::{Context, Result};
use monoba_data::prepare::{prepare, PrepareConfig, StaticRule};
use monoba_data::sources::{
    cityscapes_sequences, folder_sequence_with, kitti_sequences, read_calibration, video_sequence,
    Camera, FrameStep, KITTI_FRAME_CHANGE,
};
use monoba_kitti::splits::{SplitList, StaticFrames, TestScenes};

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["kitti_raw", "frames", "video", "cityscapes"])))]
#[command(group(clap::ArgGroup::new("camera").args(["intrinsics", "horizontal_fov"])))]
pub struct Args {
    /// KITTI raw root (or a `monoba synth` output): every drive x colour camera is a sequence.
    #[arg(long)]
    kitti_raw: Option<PathBuf>,
    /// Only this drive of --kitti-raw (its folder name, e.g. `2011_09_26_drive_0013_sync`;
    /// repeatable): one clip of a larger download.
    #[arg(long, requires = "kitti_raw")]
    drive: Vec<String>,
    /// A folder of video frames (PNG/JPEG, name order), with --intrinsics.
    #[arg(long, requires = "camera")]
    frames: Option<PathBuf>,
    /// A Cityscapes root (`leftImg8bit_sequence/` and `camera/`), prepared as SfMLearner does:
    /// frames two apart, the bottom quarter (the car's bonnet) cut off.
    #[arg(long)]
    cityscapes: Option<PathBuf>,
    /// The Cityscapes split to read.
    #[arg(long, default_value = "train")]
    cityscapes_split: String,
    /// A video (decoded by the `ffmpeg` program a frame at a time), with --intrinsics.
    #[arg(long, requires = "camera")]
    video: Option<PathBuf>,
    /// Intrinsics of --frames or --video at their size: `fx fy cx cy`, a 3x3 matrix or a 3x4
    /// projection.
    #[arg(long)]
    intrinsics: Option<PathBuf>,
    /// Or an approximation: square pixels, the principal point at the centre, and this
    /// horizontal field of view in degrees (a printed warning says so).
    #[arg(long)]
    horizontal_fov: Option<f64>,
    /// Keep every N-th frame of --video; without it, the smallest step whose image change
    /// between kept frames reaches KITTI's from one frame to the next (printed).
    #[arg(long)]
    frame_step: Option<usize>,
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
    #[arg(long, default_value_t = monoba_data::prepare::DEFAULT_MIN_IMAGE_CHANGE)]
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

/// The sequences of `drives` (all of them when none is named); a name with no sequence is an
/// error that lists the drives found.
fn only_drives(
    all: Vec<monoba_data::sources::Sequence>,
    drives: &[String],
    root: &std::path::Path,
) -> Result<Vec<monoba_data::sources::Sequence>> {
    if drives.is_empty() {
        return Ok(all);
    }
    let found: Vec<&str> = all.iter().filter_map(|s| s.drive.as_deref()).collect();
    for d in drives {
        if !found.contains(&d.as_str()) {
            let mut names: Vec<&str> = found.clone();
            names.dedup();
            anyhow::bail!(
                "--drive {d}: no such drive with images under {} (drives found: {})",
                root.display(),
                if names.is_empty() {
                    "none".to_string()
                } else {
                    names.join(", ")
                }
            );
        }
    }
    Ok(all
        .into_iter()
        .filter(|s| s.drive.as_ref().is_some_and(|d| drives.contains(d)))
        .collect())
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
    if args.frame_step == Some(0) {
        anyhow::bail!("--frame-step 0: keep at least every frame (1)");
    }
    if let Some(fov) = args.horizontal_fov {
        // A pinhole camera cannot see 180°, and past 170° its focal length is under 5 % of the
        // frame's width (w / 2 / tan 85°): a lens that wide is a fisheye, which needs its
        // calibration; below 1° no dashcam or phone lens.
        anyhow::ensure!(
            fov.is_finite() && (1.0..=170.0).contains(&fov),
            "--horizontal-fov {fov}: a pinhole camera's field of view, 1 to 170 degrees (a wider \
             lens is a fisheye: give its calibration with --intrinsics)"
        );
    }
    // A video's frames are staged at the training size beside --out, then removed.
    let staging = args.out.with_file_name(format!(
        ".{}.video-frames",
        args.out.file_name().unwrap_or_default().to_string_lossy()
    ));
    let sequences = if let Some(root) = &args.kitti_raw {
        let all = kitti_sequences(root).with_context(|| format!("reading {}", root.display()))?;
        only_drives(all, &args.drive, root)?
    } else if let Some(root) = &args.cityscapes {
        cityscapes_sequences(root, &args.cityscapes_split)
            .with_context(|| format!("reading Cityscapes under {}", root.display()))?
    } else {
        let calibration = args
            .intrinsics
            .as_deref()
            .map(read_calibration)
            .transpose()?;
        let camera = match (&calibration, args.horizontal_fov) {
            (Some(c), _) => Camera::from(*c),
            (None, Some(fov)) => Camera::HorizontalFov(fov),
            (None, None) => unreachable!("clap requires --intrinsics or --horizontal-fov"),
        };
        let custom = match (&args.frames, &args.video) {
            (Some(frames), _) => {
                let seq = folder_sequence_with(frames, &camera)?;
                if let (Some(c), Some(k)) = (&calibration, &args.intrinsics) {
                    c.check_frame_size(k, seq.width, seq.height)?;
                }
                vec![seq]
            }
            (None, Some(video)) => {
                let step = args
                    .frame_step
                    .map_or(FrameStep::FromMotion, FrameStep::Every);
                let (seq, report) =
                    video_sequence(video, &camera, &staging, (args.width, args.height), step)?;
                let changes: Vec<String> = report
                    .change_by_step
                    .iter()
                    .take(4)
                    .map(|c| c.map_or("-".into(), |c| format!("{c:.3}")))
                    .collect();
                println!(
                    "video: {} frames decoded; frame step {}{} (median image change at steps \
                     1-4: {}; KITTI from one frame to the next: {KITTI_FRAME_CHANGE}); {} \
                     frames kept",
                    report.decoded,
                    report.step,
                    if args.frame_step.is_some() {
                        " (--frame-step)"
                    } else {
                        " (from the motion)"
                    },
                    changes.join(" "),
                    report.kept
                );
                vec![seq]
            }
            _ => unreachable!("clap requires an input"),
        };
        if let Some(d) = camera.distortion() {
            println!(
                "undistorting every frame: radial-tangential model (OpenCV, ROS plumb_bob), \
                 k1 {} k2 {} p1 {} p2 {} k3 {}; the intrinsics hold for the undistorted frames",
                d.k1, d.k2, d.p1, d.p2, d.k3
            );
        }
        if let Camera::HorizontalFov(fov) = camera {
            for seq in &custom {
                println!(
                    "warning: intrinsics approximated from a {fov}° horizontal field of view \
                     (fx = fy = {:.1} at {}x{}, principal point at the centre); depth and \
                     motion are only as right as this guess",
                    seq.intrinsics[0], seq.width, seq.height
                );
            }
        }
        custom
    };
    anyhow::ensure!(
        !sequences.is_empty(),
        "no sequences found (no image_02/image_03 folders)"
    );
    let total: usize = sequences.iter().map(|s| s.frames.len()).sum();
    let bar = crate::progress::progress(total as u64, "prepare");
    let summary = prepare(&sequences, &config, &args.out, &|| bar.inc(1));
    if args.video.is_some() {
        let _ = std::fs::remove_dir_all(&staging);
    }
    let summary = summary?;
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
    if summary.val_snippets == 0 && config.val_percent > 0 {
        println!(
            "note: --val-percent {} drew no validation snippet from {} snippets: training will \
             report no validation loss (validation on ground truth, --eval-*, is unaffected)",
            config.val_percent, summary.train_snippets
        );
    }
    Ok(())
}
