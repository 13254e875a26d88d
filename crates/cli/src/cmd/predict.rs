use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use image::RgbImage;
use monoba_data::sources::read_intrinsics;
use monoba_kitti::splits::SplitList;
use monoba_train::checkpoint::Checkpoint;
use monoba_train::infer::{depth_at, DepthPredictor};
use monoba_train::visual::{colorize_inverse_depth, write_ply};
use ndarray::Array3;

use crate::device::{describe, device, DeviceArg};
use monoba_data::video;

/// One input frame: its output name, where it came from (for messages) and its pixels.
struct Frame {
    name: String,
    source: String,
    image: RgbImage,
}

/// Where the frames come from: image files (decoded a batch at a time) or a video.
enum Frames {
    Files {
        files: Vec<(String, PathBuf)>,
        next: usize,
    },
    Video {
        stem: String,
        frames: video::VideoFrames,
        next: usize,
    },
}

impl Frames {
    /// Up to `n` next frames; empty at the end.
    fn next_batch(&mut self, n: usize) -> Result<Vec<Frame>> {
        match self {
            Frames::Files { files, next } => {
                let end = (*next + n).min(files.len());
                let chunk = files[*next..end]
                    .iter()
                    .map(|(name, p)| {
                        let image = image::open(p)
                            .with_context(|| format!("{}: cannot decode the image", p.display()))?
                            .to_rgb8();
                        Ok(Frame {
                            name: name.clone(),
                            source: p.display().to_string(),
                            image,
                        })
                    })
                    .collect::<Result<_>>()?;
                *next = end;
                Ok(chunk)
            }
            Frames::Video { stem, frames, next } => {
                let mut chunk = Vec::with_capacity(n);
                while chunk.len() < n {
                    let Some(image) = frames.next_frame()? else {
                        break;
                    };
                    chunk.push(Frame {
                        name: format!("{stem}_{:06}", *next),
                        source: format!("frame {} of {stem}", *next),
                        image,
                    });
                    *next += 1;
                }
                Ok(chunk)
            }
        }
    }
}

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
    /// Coloured point cloud `<name>.ply` (needs --intrinsics).
    #[arg(long, requires = "intrinsics")]
    pub ply: bool,
    /// Intrinsics at the input images' size (`fx fy cx cy`, 3x3 or 3x4), for --ply.
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    /// Depth scale: monocular depth is relative (mean inverse depth 1); multiply by this.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
    #[arg(long, value_enum, default_value = "auto")]
    pub device: DeviceArg,
}

fn is_image(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// The inputs as (output name, path).
fn inputs(args: &Args) -> Result<Vec<(String, PathBuf)>> {
    if let Some(split) = &args.split {
        let root = args.kitti_raw.as_ref().expect("clap requires --kitti-raw");
        let list = SplitList::read(split)?;
        return list
            .entries
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let path = e.drive_in(root).image(e.side.camera(), e.frame)?;
                Ok((
                    format!("{i:05}_{}_{:010}_{}", e.drive, e.frame, e.side.letter()),
                    path,
                ))
            })
            .collect();
    }
    let input = args.input.as_ref().expect("clap requires a source");
    if input.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(input)
            .with_context(|| format!("reading {}", input.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_image(p))
            .collect();
        files.sort();
        if files.is_empty() {
            bail!("{}: no PNG or JPEG image in the folder", input.display());
        }
        return Ok(files
            .into_iter()
            .map(|p| (p.file_stem().unwrap().to_string_lossy().into_owned(), p))
            .collect());
    }
    if !input.is_file() {
        bail!("{}: no such image, folder or video", input.display());
    }
    Ok(vec![(
        input
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned(),
        input.clone(),
    )])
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
    let device = device(args.device)?;
    println!("{}", describe(&device));
    let checkpoint = Checkpoint::resolve(&args.checkpoint, false)?;
    let predictor = DepthPredictor::from_checkpoint(&checkpoint, &device)?;
    let k = args
        .intrinsics
        .as_deref()
        .map(read_intrinsics)
        .transpose()?;
    let mut frames = match args.input.as_deref().filter(|p| video::is_video(p)) {
        Some(path) => Frames::Video {
            stem: path
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned(),
            frames: video::VideoFrames::open(path)?,
            next: 0,
        },
        None => Frames::Files {
            files: inputs(&args)?,
            next: 0,
        },
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let start = Instant::now();
    let bar = match &frames {
        Frames::Files { files, .. } => crate::progress::progress(files.len() as u64, "predict"),
        Frames::Video { .. } => indicatif::ProgressBar::new_spinner().with_message("predict"),
    };
    let mut stack: Vec<monoba_eval::map::Map<monoba_eval::map::InverseDepth>> = Vec::new();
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
            if args.png {
                let up = disp.resized(h, w);
                let p = args.out.join(format!("{name}_disp.png"));
                colorize_inverse_depth(&up)
                    .save(&p)
                    .with_context(|| format!("writing {}", p.display()))?;
            }
            let depth = depth_at(&disp, h, w, args.scale);
            if args.npy {
                let p = args.out.join(format!("{name}_depth.npy"));
                let arr = ndarray::Array2::from_shape_vec((h, w), depth.data.clone())
                    .expect("h x w values");
                ndarray_npy::write_npy(&p, &arr)
                    .with_context(|| format!("writing {}", p.display()))?;
            }
            if args.ply {
                let k = k.as_ref().expect("clap requires --intrinsics");
                let p = args.out.join(format!("{name}.ply"));
                points += write_ply(&p, &depth, img, k)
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
    if args.stack && !stack.is_empty() {
        let (h, w) = (stack[0].height, stack[0].width);
        let data: Vec<f32> = stack.iter().flat_map(|m| m.data.iter().copied()).collect();
        let arr = Array3::from_shape_vec((stack.len(), h, w), data).expect("N x h x w values");
        let p = args.out.join("disparities.npy");
        ndarray_npy::write_npy(&p, &arr).with_context(|| format!("writing {}", p.display()))?;
    }
    println!(
        "predicted {} images with {} into {} in {:.2} s{}",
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
