use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};

use super::replace_file;
use image::RgbImage;
use monoba_data::prepare::scale_intrinsics;
use monoba_data::sources::read_intrinsics;
use monoba_train::checkpoint::Checkpoint;
use monoba_train::infer::{depth_at, DepthPredictor, PosePredictor};
use monoba_train::visual::{colorize_inverse_depth, write_ply};
use ndarray::Array3;

use monoba_eval::ground::{fit_ground, GroundOptions};
use monoba_eval::speed_scale::{speed_scale, MIN_TRAVEL};
use monoba_kitti::oxts::{world_from_imu, OxtsPacket};
use monoba_kitti::splits::SplitList;

use monoba_data::video;

use super::frames::{open_image, Frames};
use crate::device::{describe, device, DeviceArg};

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["input", "split"])))]
pub struct Args {
    /// A run folder (its latest checkpoint), a checkpoint folder, or its model.bpk.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// An image, a folder of images (PNG/JPEG, name order), or a video (mp4, mkv, avi, mov,
    /// webm, m4v, mpg; decoded by the `ffmpeg` program, frames named `<video>_<index>`).
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Or the frames of a split list (monodepth2/SfMLearner grammar) under --kitti-raw.
    #[arg(long, requires = "kitti_raw")]
    pub split: Option<PathBuf>,
    #[arg(long)]
    pub kitti_raw: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Images per forward pass.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Blend each image's inverse depth with that of its mirror image, flipped back
    /// (monodepth's post-processing: the mean in the middle, each border from the pass that
    /// saw it with content beside it). Twice the network's work.
    #[arg(long, default_value_t = false, action = clap::ArgAction::Set)]
    pub flip_average: bool,
    /// Colour-mapped inverse depth, `<name>_disp.png` (magma, vmax at the 95th percentile).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub png: bool,
    /// Depth at the input image's size, `<name>_depth.npy` (float32; relative unless --scale).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub npy: bool,
    /// All normalised inverse depths at the network's output size as one `[N, h, w]` stack,
    /// `disparities.npy`, in input order: what `monoba eval --pred` reads.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub stack: bool,
    /// For a video input: `<video>_depth.mp4`, each frame beside its colour-mapped inverse
    /// depth, at the input's frame rate (encoded by the `ffmpeg` program as it goes).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub depth_video: bool,
    /// For a folder or a split of frames: also `depth.mp4`, each frame beside its colour-mapped
    /// inverse depth, at this many frames per second (KITTI raw: 10); for a video input, its
    /// depth video's rate instead of the input's.
    #[arg(long)]
    pub frame_rate: Option<f64>,
    /// Coloured point cloud `<name>.ply` (needs --intrinsics).
    #[arg(long, requires = "intrinsics")]
    pub ply: bool,
    /// Intrinsics at the input images' size (`fx fy cx cy`, 3x3 or 3x4), for --ply and
    /// --camera-height.
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    /// Depth scale: monocular depth is relative (mean inverse depth 1); multiply by this.
    #[arg(long, default_value_t = 1.0, conflicts_with = "camera_height")]
    pub scale: f32,
    /// Metric depth from the camera's height above the road, metres (KITTI: 1.65): the
    /// ground plane is fitted in each predicted point cloud and the depth scaled so the
    /// camera sits this high above it. Needs --intrinsics; writes `depths.npy` (metric, the
    /// network's output size) and `scales.txt`.
    #[arg(long, requires = "intrinsics")]
    pub camera_height: Option<f64>,
    /// Metric depth from the car's motion, for a --split of KITTI raw drives with oxts: per
    /// drive, the median over its frames of the distance travelled to the next frame (oxts
    /// positions) over the pose network's translation for that pair. Writes `depths.npy` and
    /// `scales.txt` as --camera-height does.
    #[arg(
        long,
        requires_all = ["split", "kitti_raw"],
        conflicts_with_all = ["camera_height", "scale"]
    )]
    pub scale_from_oxts: bool,
    #[arg(long, value_enum, default_value = "auto")]
    pub device: DeviceArg,
}

/// The metric scale of every entry of `split` from its drive's motion (see
/// `Args::scale_from_oxts`), with the lines for `scales.txt` per drive.
fn oxts_scales(
    split: &Path,
    root: &Path,
    checkpoint: &Checkpoint,
    device: &burn::tensor::Device,
) -> Result<(Vec<f32>, String)> {
    let list = SplitList::read(split)?;
    let poses = PosePredictor::from_checkpoint(checkpoint, device)?;
    // Per drive and camera: (distance travelled, predicted translation) of each entry's pair.
    let mut pairs: BTreeMap<(String, usize), Vec<(f64, f64)>> = BTreeMap::new();
    let mut last: Option<(PathBuf, RgbImage)> = None;
    for entry in &list.entries {
        let drive = entry.drive_in(root);
        let camera = entry.side.camera();
        let oxts_dir = drive.dir().join("oxts/data");
        if !oxts_dir.is_dir() {
            bail!(
                "--scale-from-oxts: {} has no oxts ({} is missing); give --camera-height or \
                 --scale instead",
                entry.drive,
                oxts_dir.display()
            );
        }
        let next = entry.frame + 1;
        let (a, b) = if drive.image(camera, next).is_ok() && drive.oxts(next).is_file() {
            (entry.frame, next)
        } else if entry.frame > 0 {
            (entry.frame - 1, entry.frame)
        } else {
            bail!(
                "{}: frame {} has no neighbour frame for its motion",
                entry.drive,
                entry.frame
            );
        };
        let packets = [a, b]
            .map(|f| OxtsPacket::read(&drive.oxts(f)))
            .into_iter()
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let world = world_from_imu(&packets);
        let travelled =
            (world[1].fixed_view::<3, 1>(0, 3) - world[0].fixed_view::<3, 1>(0, 3)).norm();
        // Consecutive entries share a frame: the last pair's second image is the next one's first.
        let (path_a, path_b) = (drive.image(camera, a)?, drive.image(camera, b)?);
        let first = match last.take() {
            Some((path, image)) if path == path_a => image,
            _ => open_image(&path_a)?,
        };
        let images = [first, open_image(&path_b)?];
        let t = poses.next_from_current(&images, 1)[0];
        let [_, second] = images;
        last = Some((path_b, second));
        let predicted = (t[3] * t[3] + t[7] * t[7] + t[11] * t[11]).sqrt();
        pairs
            .entry((entry.drive.clone(), camera))
            .or_default()
            .push((travelled, predicted));
    }
    let mut by_drive = BTreeMap::new();
    let mut lines = String::from("# drive camera scale pairs_used pairs spread\n");
    for ((drive, camera), p) in &pairs {
        let s = speed_scale(p).with_context(|| {
            format!(
                "{drive}: no pair of frames moved at least {MIN_TRAVEL} m by its oxts, so its \
                 motion gives no scale"
            )
        })?;
        lines.push_str(&format!(
            "{drive} {camera} {:.6} {} {} {:.4}\n",
            s.scale, s.used, s.pairs, s.spread
        ));
        by_drive.insert((drive.clone(), *camera), s.scale as f32);
    }
    let scales = list
        .entries
        .iter()
        .map(|e| by_drive[&(e.drive.clone(), e.side.camera())])
        .collect();
    Ok((scales, lines))
}

/// `fx fy cx cy` of the 3x3 `k` given at the image size `from`, at the size `to`.
fn intrinsics_at(k: &[f64; 9], from: (usize, usize), to: (usize, usize)) -> [f64; 4] {
    let k = scale_intrinsics(
        k,
        (from.0 as u32, from.1 as u32),
        (to.0 as u32, to.1 as u32),
    );
    [k[0], k[4], k[2], k[5]]
}

pub fn run(args: Args) -> Result<()> {
    if args.batch == 0 {
        bail!("--batch 0: at least one image per forward pass");
    }
    if !(args.scale.is_finite() && args.scale > 0.0) {
        bail!(
            "--scale {}: the depth scale must be a positive number",
            args.scale
        );
    }
    if let Some(h) = args.camera_height {
        if !(h.is_finite() && h > 0.0) {
            bail!("--camera-height {h}: the height must be a positive number of metres");
        }
    }
    if let Some(r) = args.frame_rate {
        if !(r.is_finite() && r > 0.0) {
            bail!("--frame-rate {r}: frames per second must be a positive number");
        }
    }
    let device = device(args.device)?;
    println!("{}", describe(&device));
    let checkpoint = Checkpoint::resolve(&args.checkpoint, false)?;
    let predictor =
        DepthPredictor::from_checkpoint(&checkpoint, &device)?.with_flip_average(args.flip_average);
    let k = args
        .intrinsics
        .as_deref()
        .map(read_intrinsics)
        .transpose()?;
    let oxts = if args.scale_from_oxts {
        let (split, root) = (args.split.as_deref(), args.kitti_raw.as_deref());
        let (split, root) = (
            split.expect("clap requires it"),
            root.expect("clap requires it"),
        );
        Some(oxts_scales(split, root, &checkpoint, &device)?)
    } else {
        None
    };
    let mut frames = Frames::open(
        args.input.as_deref(),
        args.split.as_deref(),
        args.kitti_raw.as_deref(),
    )?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let start = Instant::now();
    let bar = match &frames {
        Frames::Files { files, .. } => crate::progress::progress(files.len() as u64, "predict"),
        Frames::Video { .. } => indicatif::ProgressBar::new_spinner().with_message("predict"),
    };
    // The depth video of a video input, or of frames given a rate, opened at its first frame
    // (its size is known then, and a video's rate is read once it has decoded): its path, and
    // the rate unless the input video's own.
    let video_out: Option<(PathBuf, Option<String>)> = match args.input.as_deref() {
        Some(input) if video::is_video(input) && args.depth_video => {
            let stem = input.file_stem().unwrap_or_default().to_string_lossy();
            Some((
                args.out.join(format!("{stem}_depth.mp4")),
                args.frame_rate.map(|r| r.to_string()),
            ))
        }
        _ => args
            .frame_rate
            .filter(|_| args.depth_video)
            .map(|r| (args.out.join("depth.mp4"), Some(r.to_string()))),
    };
    let mut depth_video: Option<video::VideoWriter> = None;
    let mut stack: Vec<monoba_eval::map::Map<monoba_eval::map::InverseDepth>> = Vec::new();
    let mut metric: Vec<monoba_eval::map::Map<monoba_eval::map::Depth>> = Vec::new();
    let mut scales = String::from("# name scale ground_inliers searched\n");
    let mut points = 0usize;
    let mut count = 0usize;
    loop {
        let chunk = frames.next_batch(args.batch.max(1))?;
        if chunk.is_empty() {
            break;
        }
        let (labels, images): (Vec<_>, Vec<RgbImage>) = chunk
            .into_iter()
            .map(|f| ((f.name, f.source), f.image))
            .unzip();
        let disps = predictor.inverse_depth(&images, args.batch);
        for (((name, source), img), disp) in labels.iter().zip(&images).zip(disps) {
            let (w, h) = (img.width() as usize, img.height() as usize);
            if let (Some(k), Some(path)) = (&k, &args.intrinsics) {
                monoba_data::sources::check_principal_point(path, k, w as u32, h as u32)
                    .with_context(|| format!("the intrinsics for {source}"))?;
            }
            let scale = match args.camera_height {
                Some(camera_height) => {
                    let k = k.as_ref().expect("clap requires --intrinsics");
                    let relative = disp.to_depth(disp.height, disp.width, 1.0);
                    let fit = fit_ground(
                        &relative,
                        intrinsics_at(k, (w, h), (disp.width, disp.height)),
                        &GroundOptions::default(),
                    )
                    .with_context(|| {
                        format!("{source}: no metric scale from the camera height (give --scale instead)")
                    })?;
                    let scale = fit.scale_for(camera_height);
                    scales.push_str(&format!(
                        "{name} {scale:.6} {} {}\n",
                        fit.inliers, fit.searched
                    ));
                    metric.push(disp.to_depth(disp.height, disp.width, scale as f32));
                    scale as f32
                }
                None => match &oxts {
                    Some((per_entry, _)) => {
                        let scale = per_entry[count];
                        metric.push(disp.to_depth(disp.height, disp.width, scale));
                        scale
                    }
                    None => args.scale,
                },
            };
            if args.png || video_out.is_some() {
                let colours = colorize_inverse_depth(&disp.resized(h, w));
                if args.png {
                    let p = args.out.join(format!("{name}_disp.png"));
                    // Encoded in memory, so that the file write's every error is seen.
                    let mut png = Vec::new();
                    colours
                        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
                    replace_file(&p, |tmp| Ok(std::fs::write(tmp, &png)?))?;
                }
                if let Some((out, rate)) = &video_out {
                    if depth_video.is_none() {
                        let rate = match (rate, args.input.as_deref()) {
                            (Some(r), _) => r.clone(),
                            (None, Some(input)) => video::frame_rate(input)?,
                            (None, None) => unreachable!("a rate or a video input"),
                        };
                        depth_video = Some(video::VideoWriter::create(
                            out,
                            2 * w as u32,
                            h as u32,
                            &rate,
                        )?);
                    }
                    let mut side_by_side = RgbImage::new(2 * w as u32, h as u32);
                    image::imageops::replace(&mut side_by_side, img, 0, 0);
                    image::imageops::replace(&mut side_by_side, &colours, w as i64, 0);
                    depth_video
                        .as_mut()
                        .expect("opened above")
                        .write_frame(&side_by_side)?;
                }
            }
            let depth = depth_at(&disp, h, w, scale);
            if args.npy {
                let p = args.out.join(format!("{name}_depth.npy"));
                let arr = ndarray::Array2::from_shape_vec((h, w), depth.data.clone())
                    .expect("h x w values");
                replace_file(&p, |tmp| Ok(ndarray_npy::write_npy(tmp, &arr)?))?;
            }
            if args.ply {
                let k = k.as_ref().expect("clap requires --intrinsics");
                let p = args.out.join(format!("{name}.ply"));
                points += replace_file(&p, |tmp| Ok(write_ply(tmp, &depth, img, k)?))
                    .with_context(|| format!("point cloud of {source}"))?;
            }
            if args.stack {
                stack.push(disp);
            }
            count += 1;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let video_note = match depth_video {
        Some(writer) => {
            let frames = writer.finish()?;
            format!(", a depth video of {frames} frames")
        }
        None => String::new(),
    };
    if args.stack && !stack.is_empty() {
        let (h, w) = (stack[0].height, stack[0].width);
        let data: Vec<f32> = stack.iter().flat_map(|m| m.data.iter().copied()).collect();
        let arr = Array3::from_shape_vec((stack.len(), h, w), data).expect("N x h x w values");
        let p = args.out.join("disparities.npy");
        replace_file(&p, |tmp| Ok(ndarray_npy::write_npy(tmp, &arr)?))?;
    }
    if !metric.is_empty() {
        let (h, w) = (metric[0].height, metric[0].width);
        let data: Vec<f32> = metric.iter().flat_map(|m| m.data.iter().copied()).collect();
        let arr = Array3::from_shape_vec((metric.len(), h, w), data).expect("N x h x w values");
        let p = args.out.join("depths.npy");
        replace_file(&p, |tmp| Ok(ndarray_npy::write_npy(tmp, &arr)?))?;
        let p = args.out.join("scales.txt");
        let lines = oxts.as_ref().map_or(&scales, |(_, lines)| lines);
        replace_file(&p, |tmp| Ok(std::fs::write(tmp, lines)?))?;
    }
    println!(
        "predicted {} images with {} into {} in {:.2} s{video_note}{}",
        count,
        checkpoint.dir.display(),
        args.out.display(),
        start.elapsed().as_secs_f64(),
        if args.ply {
            format!(" ({points} points in PLY files)")
        } else {
            String::new()
        }
    );
    Ok(())
}
