//! Where `predict` and `odometry` read frames from: image files or a split list (decoded a
//! batch at a time), or a video (decoded by the `ffmpeg` program as it is read).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use image::RgbImage;
use monoba_data::sources::is_frame_image;
use monoba_data::video;
use monoba_kitti::splits::SplitList;

/// One input frame: its output name, where it came from (for messages) and its pixels.
pub struct Frame {
    pub name: String,
    pub source: String,
    pub image: RgbImage,
}

/// Where the frames come from: image files (decoded a batch at a time) or a video.
pub enum Frames {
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
    /// The frames of `input` (an image, a folder of images, or a video) or of a split list
    /// under `kitti_raw`.
    pub fn open(
        input: Option<&Path>,
        split: Option<&Path>,
        kitti_raw: Option<&Path>,
    ) -> Result<Self> {
        Ok(match input.filter(|p| video::is_video(p)) {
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
                files: inputs(input, split, kitti_raw)?,
                next: 0,
            },
        })
    }

    /// Up to `n` next frames; empty at the end.
    pub fn next_batch(&mut self, n: usize) -> Result<Vec<Frame>> {
        match self {
            Frames::Files { files, next } => {
                let end = (*next + n).min(files.len());
                let chunk = files[*next..end]
                    .iter()
                    .map(|(name, p)| {
                        let image = open_image(p)?;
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

/// The image inputs as (output name, path): the frames of a split list under `kitti_raw`, the
/// images of a folder in name order, or one image.
fn inputs(
    input: Option<&Path>,
    split: Option<&Path>,
    kitti_raw: Option<&Path>,
) -> Result<Vec<(String, PathBuf)>> {
    if let Some(split) = split {
        let root = kitti_raw.context("--split needs --kitti-raw")?;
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
    let input = input.context("no input: give --input or --split")?;
    if input.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(input)
            .with_context(|| format!("reading {}", input.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_frame_image(p))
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
        input.to_path_buf(),
    )])
}

/// One image file decoded as RGB8; the error names the file.
pub fn open_image(path: &Path) -> Result<RgbImage> {
    Ok(monoba_data::image_file::open_image(path)
        .with_context(|| format!("{}: cannot decode the image", path.display()))?
        .to_rgb8())
}
