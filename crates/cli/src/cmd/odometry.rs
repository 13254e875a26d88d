//! `monoba odometry`: the pose network's motion between consecutive frames, chained into the
//! camera's trajectory, in the formats the pose protocols read.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use image::RgbImage;
use monoba_eval::pose::{
    chain_pairwise, format_kitti_poses, format_tum, read_times, snippet_files, TumPose,
    SNIPPET_LENGTH,
};
use monoba_kitti::splits::SplitList;
use monoba_train::checkpoint::Checkpoint;
use monoba_train::infer::PosePredictor;
use nalgebra::Matrix4;

use super::create_parent;
use super::frames::Frames;
use crate::device::{describe, device, DeviceArg};

/// KITTI's camera rate, Hz (its raw and odometry sequences are recorded at 10 frames/s).
const KITTI_FPS: f64 = 10.0;

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["input", "split"])))]
pub struct Args {
    /// A run folder (its latest checkpoint), a checkpoint folder, or its model.bpk.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// A folder of images (PNG/JPEG, name order: one unbroken sequence) or a video (decoded
    /// by the `ffmpeg` program).
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Or the frames of a split list under --kitti-raw: consecutive frames of one drive.
    #[arg(long, requires = "kitti_raw")]
    pub split: Option<PathBuf>,
    #[arg(long)]
    pub kitti_raw: Option<PathBuf>,
    /// The trajectory, KITTI odometry format: one row-major 3x4 camera-to-world pose per
    /// frame, the first camera being the world. Monocular: the scale is the network's own.
    #[arg(long)]
    pub out: PathBuf,
    /// Also the trajectory as TUM lines (`timestamp tx ty tz qx qy qz qw`).
    #[arg(long)]
    pub tum: Option<PathBuf>,
    /// Also the pairwise motions as a `[N-1, 4, 4]` float64 .npy, monodepth2's convention
    /// (what `eval-pose --protocol monodepth2` reads).
    #[arg(long)]
    pub pairwise: Option<PathBuf>,
    /// Also SfMLearner's 5-frame snippet files into this folder (`%06d.txt` by first frame,
    /// TUM lines relative to the snippet's first frame; `eval-pose --snippets` reads them).
    #[arg(long)]
    pub snippets: Option<PathBuf>,
    /// Frame timestamps for the TUM outputs: a file of one time in seconds per line (KITTI's
    /// times.txt); without it frame i is at i / --fps.
    #[arg(long)]
    pub times: Option<PathBuf>,
    /// Frame rate for the timestamps when there is no --times file (KITTI records at 10).
    #[arg(long, default_value_t = KITTI_FPS)]
    pub fps: f64,
    /// Frame pairs per forward pass.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    #[arg(long, value_enum, default_value = "auto")]
    pub device: DeviceArg,
}

/// The split's entries must be consecutive frames of one drive and camera: a gap or a jump
/// to another drive would be chained as one motion that never happened.
fn check_unbroken(split: &Path) -> Result<()> {
    let list = SplitList::read(split)?;
    for (i, pair) in list.entries.windows(2).enumerate() {
        let (a, b) = (&pair[0], &pair[1]);
        if a.drive != b.drive || a.side != b.side || b.frame != a.frame + 1 {
            bail!(
                "{}: line {}: {} frame {} does not follow {} frame {}: odometry needs one \
                 unbroken sequence of consecutive frames",
                split.display(),
                i + 2,
                b.drive,
                b.frame,
                a.drive,
                a.frame
            );
        }
    }
    Ok(())
}

fn write(path: &Path, text: &str) -> Result<()> {
    create_parent(path)?;
    super::replace_file(path, |tmp| Ok(std::fs::write(tmp, text)?))
}

pub fn run(args: Args) -> Result<()> {
    if args.batch == 0 {
        bail!("--batch 0: at least one frame pair per forward pass");
    }
    if !(args.fps.is_finite() && args.fps > 0.0) {
        bail!(
            "--fps {}: the frame rate must be a positive number",
            args.fps
        );
    }
    if let Some(split) = &args.split {
        check_unbroken(split)?;
    }
    let times = args.times.as_deref().map(read_times).transpose()?;
    let device = device(args.device)?;
    println!("{}", describe(&device));
    let checkpoint = Checkpoint::resolve(&args.checkpoint, false)?;
    let predictor = PosePredictor::from_checkpoint(&checkpoint, &device)?;
    let mut frames = Frames::open(
        args.input.as_deref(),
        args.split.as_deref(),
        args.kitti_raw.as_deref(),
    )?;
    let start = Instant::now();
    let bar = indicatif::ProgressBar::new_spinner().with_message("odometry");
    // Frames stream through a batch at a time; the last one of a batch starts the next.
    let mut last: Option<RgbImage> = None;
    let mut count = 0usize;
    let mut next_from_current: Vec<Matrix4<f64>> = Vec::new();
    loop {
        let chunk = frames.next_batch(args.batch)?;
        if chunk.is_empty() {
            break;
        }
        count += chunk.len();
        let mut images: Vec<RgbImage> = last.take().into_iter().collect();
        images.extend(chunk.into_iter().map(|f| f.image));
        for m in predictor.next_from_current(&images, args.batch) {
            next_from_current.push(Matrix4::from_row_slice(&m));
        }
        last = images.pop();
        bar.set_position(count as u64);
    }
    bar.finish_and_clear();
    if count < 2 {
        bail!("{count} frame(s): odometry needs at least two");
    }
    let world_from_camera = chain_pairwise(&next_from_current)?;
    let timestamps: Vec<f64> = match &times {
        Some(t) if t.len() != count => bail!(
            "{}: {} times for {count} frames",
            args.times.as_ref().expect("read").display(),
            t.len()
        ),
        Some(t) => t.clone(),
        None => (0..count).map(|i| i as f64 / args.fps).collect(),
    };
    write(&args.out, &format_kitti_poses(&world_from_camera))?;
    let mut wrote = vec![args.out.display().to_string()];
    if let Some(p) = &args.tum {
        let tum: Vec<TumPose> = world_from_camera
            .iter()
            .zip(&timestamps)
            .map(|(pose, &timestamp)| TumPose {
                timestamp,
                pose: *pose,
            })
            .collect();
        write(p, &format_tum(&tum))?;
        wrote.push(p.display().to_string());
    }
    if let Some(p) = &args.pairwise {
        let values: Vec<f64> = next_from_current
            .iter()
            .flat_map(|m| (0..4).flat_map(move |r| (0..4).map(move |c| m[(r, c)])))
            .collect();
        let arr = ndarray::Array3::from_shape_vec((next_from_current.len(), 4, 4), values)
            .expect("N-1 x 4 x 4 values");
        create_parent(p)?;
        super::replace_file(p, |tmp| Ok(ndarray_npy::write_npy(tmp, &arr)?))?;
        wrote.push(p.display().to_string());
    }
    if let Some(dir) = &args.snippets {
        let files = snippet_files(&world_from_camera, &timestamps)?;
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (first, poses) in &files {
            write(&dir.join(format!("{first:06}.txt")), &format_tum(poses))?;
        }
        wrote.push(format!(
            "{} ({} snippets of {SNIPPET_LENGTH} frames)",
            dir.display(),
            files.len()
        ));
    }
    let path_length: f64 = world_from_camera
        .windows(2)
        .map(|w| (w[1].fixed_view::<3, 1>(0, 3) - w[0].fixed_view::<3, 1>(0, 3)).norm())
        .sum();
    println!(
        "odometry of {count} frames with {} in {:.2} s: path length {path_length:.3} in the \
         network's scale; wrote {}",
        checkpoint.dir.display(),
        start.elapsed().as_secs_f64(),
        wrote.join(", ")
    );
    Ok(())
}
