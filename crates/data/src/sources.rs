//! Where training frames come from: the sequences of a KITTI raw tree, or one folder of frames.

use std::path::{Path, PathBuf};

use monoba_kitti::calib::CamToCam;
use monoba_kitti::layout::Drive;
use monoba_kitti::oxts::OxtsPacket;

use crate::calibration::{
    is_yaml_calibration, parse_yaml_calibration, undistort, Calibration, Distortion,
};
use crate::{DataError, Result};

/// One frame of a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Frame number (KITTI: the file name; a custom folder: the index in name order).
    pub id: u32,
    pub image: PathBuf,
    /// Ground speed from the oxts packet (m/s), when the tree has one.
    pub speed_mps: Option<f64>,
}

/// A run of frames from one camera, with its intrinsics at the images' own size.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// Unique name, used as the output folder: `<drive>_<camera:02>` or the folder name.
    pub name: String,
    /// The KITTI drive folder (`2011_09_26_drive_0001_sync`), for static-frame and test-scene
    /// look-ups; `None` for a custom folder.
    pub drive: Option<String>,
    /// Row-major 3x3 intrinsics at `width x height`.
    /// Convention: pixel coordinates of the camera's calibration (KITTI: `P_rect_0N[:, :3]`).
    pub intrinsics: [f64; 9],
    pub width: u32,
    pub height: u32,
    /// The top share of each frame that training sees (1: all of it). Below 1 the frame is
    /// resized to the training width and `height / keep_top` rows, then cut to the training
    /// height from the top (Cityscapes: 0.75 drops the car's bonnet). The crop leaves the
    /// intrinsics of the resized frame unchanged.
    pub keep_top: f64,
    /// Lens distortion of the frames at `width x height` with `intrinsics`: `prepare`
    /// undistorts each frame (keeping the intrinsics) before resizing it. `None`: none, or
    /// already removed.
    pub distortion: Option<Distortion>,
    pub frames: Vec<Frame>,
}

/// Colour cameras of KITTI used for training, when present: 2 (left) and 3 (right).
pub const KITTI_COLOUR_CAMERAS: [usize; 2] = [2, 3];

fn sorted_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DataError::io("read", dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

/// Ground speed `√(vf² + vl²)` of an oxts packet (fields 8 and 9, KITTI `dataformat.txt`).
pub fn oxts_speed(packet: &OxtsPacket) -> f64 {
    packet.values[8].hypot(packet.values[9])
}

/// Every (drive, colour camera) sequence of a KITTI raw tree: date folders hold
/// `calib_cam_to_cam.txt`, drives are their sub-folders with `image_0N/data`.
pub fn kitti_sequences(root: &Path) -> Result<Vec<Sequence>> {
    let mut sequences = Vec::new();
    for date_dir in sorted_dirs(root)? {
        let calib_path = date_dir.join("calib_cam_to_cam.txt");
        if !calib_path.is_file() {
            continue;
        }
        let calib = CamToCam::from_file(&calib_path)?;
        let date = date_dir
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        for drive_dir in sorted_dirs(&date_dir)? {
            let drive_name = drive_dir
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string();
            let drive = Drive::new(root, &date, &drive_name);
            let oxts_frames = drive.frames("oxts").unwrap_or_default();
            for camera in KITTI_COLOUR_CAMERAS {
                let sensor = format!("image_{camera:02}");
                if !drive_dir.join(&sensor).join("data").is_dir() {
                    continue;
                }
                let cam = calib.camera(camera);
                let p = cam.rect_projection;
                let mut frames = Vec::new();
                for id in drive.frames(&sensor)? {
                    let speed_mps = if oxts_frames.binary_search(&id).is_ok() {
                        Some(oxts_speed(&OxtsPacket::read(&drive.oxts(id))?))
                    } else {
                        None
                    };
                    frames.push(Frame {
                        id,
                        image: drive.image(camera, id)?,
                        speed_mps,
                    });
                }
                sequences.push(Sequence {
                    keep_top: 1.0,
                    distortion: None,
                    name: format!("{drive_name}_{camera:02}"),
                    drive: Some(drive_name.clone()),
                    intrinsics: [
                        p[(0, 0)],
                        p[(0, 1)],
                        p[(0, 2)],
                        p[(1, 0)],
                        p[(1, 1)],
                        p[(1, 2)],
                        p[(2, 0)],
                        p[(2, 1)],
                        p[(2, 2)],
                    ],
                    width: cam.rect_size[0] as u32,
                    height: cam.rect_size[1] as u32,
                    frames,
                });
            }
        }
    }
    Ok(sequences)
}

/// Reads an intrinsics file: `fx fy cx cy`, or a 3x3 matrix (9 numbers, row-major, any
/// whitespace), or a KITTI-style `P: ...` 3x4 line (12 numbers), or the camera matrix of an
/// OpenCV / ROS YAML calibration.
pub fn read_intrinsics(path: &Path) -> Result<[f64; 9]> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io("read", path, e))?;
    parse_intrinsics(path, &text)
}

/// Reads a calibration: an intrinsics file as [`read_intrinsics`] reads it (no distortion),
/// or an OpenCV / ROS YAML calibration with its distortion ([`crate::calibration`]).
pub fn read_calibration(path: &Path) -> Result<Calibration> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io("read", path, e))?;
    parse_calibration(path, &text)
}

/// [`read_calibration`] of `text`, the contents of `path` (named in errors).
pub fn parse_calibration(path: &Path, text: &str) -> Result<Calibration> {
    let text = monoba_kitti::without_bom(text);
    if is_yaml_calibration(text) {
        return parse_yaml_calibration(path, text);
    }
    Ok(Calibration {
        intrinsics: parse_intrinsics(path, text)?,
        distortion: None,
        image_size: None,
    })
}

/// [`read_intrinsics`] of `text`, the contents of `path` (named in errors). A YAML
/// calibration gives its camera matrix (its distortion is read by [`parse_calibration`]).
pub fn parse_intrinsics(path: &Path, text: &str) -> Result<[f64; 9]> {
    let text = monoba_kitti::without_bom(text);
    if is_yaml_calibration(text) {
        return Ok(parse_yaml_calibration(path, text)?.intrinsics);
    }
    let numbers: Vec<f64> = monoba_kitti::without_bom(text)
        .split_whitespace()
        .filter(|t| !t.ends_with(':'))
        .map(|t| {
            t.parse::<f64>().map_err(|_| DataError::BadInput {
                path: path.to_path_buf(),
                message: format!("`{t}` is not a number"),
            })
        })
        .collect::<Result<_>>()?;
    let k = match numbers.as_slice() {
        [fx, fy, cx, cy] => [*fx, 0.0, *cx, 0.0, *fy, *cy, 0.0, 0.0, 1.0],
        [a, b, c, d, e, f, g, h, i] => [*a, *b, *c, *d, *e, *f, *g, *h, *i],
        [a, b, c, _, e, f, g, _, i, j, k, _] => [*a, *b, *c, *e, *f, *g, *i, *j, *k],
        other => {
            return Err(DataError::BadInput {
                path: path.to_path_buf(),
                message: format!(
                    "{} numbers; expected `fx fy cx cy`, a 3x3 matrix or a 3x4 projection",
                    other.len()
                ),
            })
        }
    };
    const NAMES: [&str; 9] = ["fx", "k01", "cx", "k10", "fy", "cy", "k20", "k21", "k22"];
    if let Some(i) = k.iter().position(|v| !v.is_finite()) {
        return Err(DataError::BadInput {
            path: path.to_path_buf(),
            message: format!("{} = {} is not a finite number", NAMES[i], k[i]),
        });
    }
    let bad = |message: String| DataError::BadInput {
        path: path.to_path_buf(),
        message,
    };
    if !(k[0] > 0.0 && k[4] > 0.0) {
        return Err(bad(format!(
            "focal lengths must be positive, got fx = {}, fy = {}{}",
            k[0],
            k[4],
            if numbers.len() == 4 {
                " (4 numbers are read as `fx fy cx cy`)"
            } else {
                ""
            }
        )));
    }
    // A pinhole camera matrix's last row is (0, 0, 1) and its k10 is 0 (Hartley & Zisserman,
    // Sec. 6.1); anything else is another matrix, or one scaled as a whole.
    for (i, want) in [(3, 0.0), (6, 0.0), (7, 0.0), (8, 1.0)] {
        if (k[i] - want).abs() > 1e-9 {
            return Err(bad(format!(
                "{} = {} where a camera matrix has {want} (rows `fx s cx`, `0 fy cy`, `0 0 1`)",
                NAMES[i], k[i]
            )));
        }
    }
    Ok(k)
}

/// Refuses intrinsics whose principal point lies outside `width x height` frames: intrinsics
/// of another image size, most often (`path` is the calibration, for the message).
pub fn check_principal_point(path: &Path, k: &[f64; 9], width: u32, height: u32) -> Result<()> {
    let (cx, cy) = (k[2], k[5]);
    if !(cx > 0.0 && cx < width as f64 && cy > 0.0 && cy < height as f64) {
        return Err(DataError::BadInput {
            path: path.to_path_buf(),
            message: format!(
                "the principal point (cx, cy) = ({cx}, {cy}) lies outside the {width}x{height} \
                 frames: intrinsics of another image size? (give them at the frames' size)"
            ),
        });
    }
    Ok(())
}

/// Image extensions of a custom frame folder.
const FRAME_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// Whether `p` names a frame image (PNG or JPEG, by its extension).
pub fn is_frame_image(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| FRAME_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// What is known of a custom source's camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Camera {
    /// Row-major 3x3 intrinsics at the source's own frame size.
    Intrinsics([f64; 9]),
    /// Only the horizontal field of view, degrees: an approximation (see [`Camera::at`]).
    HorizontalFov(f64),
    /// Intrinsics at the source's own frame size and the lens distortion of its frames.
    Distorted([f64; 9], Distortion),
}

impl From<Calibration> for Camera {
    fn from(c: Calibration) -> Camera {
        match c.distortion {
            Some(d) => Camera::Distorted(c.intrinsics, d),
            None => Camera::Intrinsics(c.intrinsics),
        }
    }
}

impl Camera {
    /// The frames' lens distortion, if any.
    pub fn distortion(&self) -> Option<Distortion> {
        match *self {
            Camera::Distorted(_, d) => Some(d),
            _ => None,
        }
    }

    /// The intrinsics at `width x height`, the source's frame size. From a field of view:
    /// square pixels, `fx = fy = (W / 2) / tan(fov / 2)`, the principal point at the centre
    /// (pixel centres at integers: `(W − 1) / 2`).
    pub fn at(&self, width: u32, height: u32) -> [f64; 9] {
        match *self {
            Camera::Intrinsics(k) | Camera::Distorted(k, _) => k,
            Camera::HorizontalFov(fov) => {
                let f = (width as f64 / 2.0) / (fov.to_radians() / 2.0).tan();
                let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
                [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0]
            }
        }
    }
}

/// A custom folder of video frames (PNG or JPEG, taken in name order) with its calibration
/// (intrinsics, and the lens distortion of a YAML calibration: see [`read_calibration`]).
pub fn folder_sequence(dir: &Path, intrinsics: &Path) -> Result<Sequence> {
    folder_sequence_with(dir, &Camera::from(read_calibration(intrinsics)?))
}

/// [`folder_sequence`] with the camera given.
pub fn folder_sequence_with(dir: &Path, camera: &Camera) -> Result<Sequence> {
    let mut images: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DataError::io("read", dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_frame_image(p))
        .collect();
    images.sort();
    if let Some(e) = images
        .iter()
        .find_map(|p| monoba_kitti::KittiError::not_a_file(p))
    {
        return Err(e.into());
    }
    let first = images.first().ok_or_else(|| DataError::BadInput {
        path: dir.to_path_buf(),
        message: "no .png or .jpg frames".to_string(),
    })?;
    let (width, height) = image::image_dimensions(first).map_err(|e| DataError::Image {
        path: first.clone(),
        message: e.to_string(),
    })?;
    Ok(Sequence {
        keep_top: 1.0,
        distortion: camera.distortion(),
        name: dir
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string(),
        drive: None,
        intrinsics: {
            let k = camera.at(width, height);
            check_principal_point(dir, &k, width, height)?;
            k
        },
        width,
        height,
        frames: {
            let ids = numbered_ids(&images).unwrap_or_else(|| (0..images.len() as u32).collect());
            images
                .into_iter()
                .zip(ids)
                .map(|(image, id)| Frame {
                    id,
                    image,
                    speed_mps: None,
                })
                .collect()
        },
    })
}

/// The frames' numbers, when every name (sorted) ends in one and they count up by one with
/// gaps (`0000.png … 0009.png, 0013.png …`): a missing number is then a gap no snippet may
/// span, as in a KITTI drive. `None` (number them in name order) for names without numbers,
/// numbers out of name order, or frames numbered in steps (a folder of every other frame).
fn numbered_ids(images: &[PathBuf]) -> Option<Vec<u32>> {
    let ids: Vec<u32> = images
        .iter()
        .map(|p| {
            let stem = p.file_stem()?.to_str()?;
            let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
            stem[stem.len() - digits..].parse().ok()
        })
        .collect::<Option<_>>()?;
    let steps: Vec<u32> = ids
        .windows(2)
        .map(|w| w[1].checked_sub(w[0]))
        .collect::<Option<_>>()?;
    (steps.iter().all(|&d| d >= 1) && steps.iter().min().is_none_or(|&d| d == 1)).then_some(ids)
}

/// How `prepare --video` picks which decoded frames become the sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameStep {
    /// Every `n`-th frame.
    Every(usize),
    /// The step whose median image change between kept frames is nearest (by ratio) to
    /// KITTI's median change from one frame to the next, up to [`MAX_FRAME_STEP`].
    FromMotion,
}

/// The largest frame step [`FrameStep::FromMotion`] picks (a 60 fps video against KITTI's 10
/// is a step of 6; beyond 10 the motion between kept frames is rarely the camera's).
pub const MAX_FRAME_STEP: usize = 10;

/// The size frames are compared at for [`FrameStep::FromMotion`], whatever the training
/// size (the change measure grows with resolution): the cpu-demo's input.
pub const CHANGE_ANALYSIS_SIZE: (u32, u32) = (104, 32);

/// KITTI's median image change between consecutive frames (mean grey-level change of the
/// 1/8 thumbnails, `prepare`'s static-frame measure) at [`CHANGE_ANALYSIS_SIZE`], measured on
/// the 20 real frames of `../shared/data`, a city drive at 10 Hz
/// (experiments/2026-12-18-video-prepare.md).
pub const KITTI_FRAME_CHANGE: f64 = 0.010;

/// What [`video_sequence`] decoded and chose.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoReport {
    pub decoded: usize,
    pub step: usize,
    /// Median image change between frames `lag` apart, for `lag` in `1..=MAX_FRAME_STEP`
    /// (`None` where the video is too short for that lag).
    pub change_by_step: Vec<Option<f64>>,
    pub kept: usize,
}

/// A video as a [`Sequence`]: its frames decoded by `ffmpeg` one at a time, each resized to
/// `size` (the training size) and written as PNG into `staging` (created; the caller removes
/// it), then every `step`-th kept. Memory holds one frame and a few thumbnails, never the
/// video. `camera` describes the video's own frames; its intrinsics are scaled to `size`.
pub fn video_sequence(
    video: &Path,
    camera: &Camera,
    staging: &Path,
    size: (u32, u32),
    step: FrameStep,
) -> Result<(Sequence, VideoReport)> {
    if let FrameStep::Every(0) = step {
        return Err(DataError::BadInput {
            path: video.to_path_buf(),
            message: "frame step 0: at least 1".to_string(),
        });
    }
    std::fs::create_dir_all(staging).map_err(|e| DataError::io("create", staging, e))?;
    let mut frames = crate::video::VideoFrames::open(video)?;
    let mut source_size = None;
    let mut paths: Vec<PathBuf> = Vec::new();
    // The last MAX_FRAME_STEP thumbnails, and the changes at every lag.
    let mut recent: std::collections::VecDeque<Vec<f32>> = std::collections::VecDeque::new();
    let mut changes: Vec<Vec<f64>> = vec![Vec::new(); MAX_FRAME_STEP];
    while let Some(frame) = frames.next_frame()? {
        let dims = frame.dimensions();
        match source_size {
            None => source_size = Some(dims),
            Some(first) if first != dims => {
                return Err(DataError::BadInput {
                    path: video.to_path_buf(),
                    message: format!(
                        "frame {} is {}x{}, the first {}x{}: one size per video",
                        paths.len(),
                        dims.0,
                        dims.1,
                        first.0,
                        first.1
                    ),
                })
            }
            _ => {}
        }
        // Undistorted at the video's own size, where its calibration holds.
        let frame = match camera.distortion() {
            Some(d) => undistort(&frame, &camera.at(dims.0, dims.1), &d),
            None => frame,
        };
        let resized = image::imageops::resize(
            &frame,
            size.0,
            size.1,
            image::imageops::FilterType::Triangle,
        );
        let thumb = crate::prepare::thumbnail(&image::imageops::resize(
            &frame,
            CHANGE_ANALYSIS_SIZE.0,
            CHANGE_ANALYSIS_SIZE.1,
            image::imageops::FilterType::Triangle,
        ));
        for (lag, earlier) in recent.iter().rev().enumerate() {
            let change = thumb
                .iter()
                .zip(earlier)
                .map(|(a, b)| (a - b).abs())
                .sum::<f32>()
                / thumb.len().max(1) as f32;
            changes[lag].push(change as f64);
        }
        recent.push_back(thumb);
        if recent.len() > MAX_FRAME_STEP {
            recent.pop_front();
        }
        let path = staging.join(format!("{:010}.png", paths.len()));
        resized.save(&path).map_err(|e| DataError::Image {
            path: path.clone(),
            message: format!("cannot write: {e}"),
        })?;
        paths.push(path);
    }
    let (width, height) = source_size.expect("next_frame errs on a video without frames");
    let change_by_step: Vec<Option<f64>> = changes
        .into_iter()
        .map(|mut c| {
            (!c.is_empty()).then(|| {
                c.sort_by(f64::total_cmp);
                c[c.len() / 2]
            })
        })
        .collect();
    let step = match step {
        FrameStep::Every(n) => n,
        FrameStep::FromMotion => {
            // Distance in log ratio; a step with no change at all is as far as can be.
            let distance = |c: f64| {
                if c > 0.0 {
                    (c / KITTI_FRAME_CHANGE).ln().abs()
                } else {
                    f64::INFINITY
                }
            };
            change_by_step
                .iter()
                .enumerate()
                .filter_map(|(lag, c)| c.map(|c| (lag + 1, distance(c))))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map_or(1, |(step, _)| step)
        }
    };
    let decoded = paths.len();
    let mut kept = Vec::new();
    for (i, path) in paths.into_iter().enumerate() {
        if i % step == 0 {
            kept.push(Frame {
                id: (i / step) as u32,
                image: path,
                speed_mps: None,
            });
        } else {
            std::fs::remove_file(&path).map_err(|e| DataError::io("remove", &path, e))?;
        }
    }
    let report = VideoReport {
        decoded,
        step,
        change_by_step,
        kept: kept.len(),
    };
    check_principal_point(video, &camera.at(width, height), width, height)?;
    let k = crate::prepare::scale_intrinsics(&camera.at(width, height), (width, height), size);
    Ok((
        Sequence {
            keep_top: 1.0,
            distortion: None,
            name: video
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string(),
            drive: None,
            intrinsics: k,
            width: size.0,
            height: size.1,
            frames: kept,
        },
        report,
    ))
}

/// SfMLearner's Cityscapes preparation (`data/cityscapes/cityscapes_loader.py`): frames two
/// apart, to match KITTI's motion per frame at 10 Hz (Cityscapes records at 17 Hz).
pub const CITYSCAPES_FRAME_GAP: u32 = 2;

/// The share of a Cityscapes frame kept above the ego car's bonnet (SfMLearner crops the
/// bottom 25 %: its 171-row resize cut to 128 rows).
pub const CITYSCAPES_KEEP_TOP: f64 = 0.75;

/// The frame sequences of a Cityscapes `leftImg8bit_sequence` split: every
/// `<split>/<city>/<city>_<seq>_<frame>_leftImg8bit.png`, grouped by city and sequence and
/// taken [`CITYSCAPES_FRAME_GAP`] apart (one sequence per offset, so no frame is wasted), with
/// the intrinsics (`fx fy u0 v0`) of `camera/<split>/<city>/<city>_<seq>_*_camera.json`.
pub fn cityscapes_sequences(root: &Path, split: &str) -> Result<Vec<Sequence>> {
    let images = root.join("leftImg8bit_sequence").join(split);
    let bad = |path: &Path, message: String| DataError::BadInput {
        path: path.to_path_buf(),
        message,
    };
    let mut cities: Vec<PathBuf> = std::fs::read_dir(&images)
        .map_err(|e| DataError::io("read", &images, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    cities.sort();
    let mut sequences = Vec::new();
    for city_dir in cities {
        let city = city_dir
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        // (sequence, frame) → file.
        let mut frames: std::collections::BTreeMap<(String, u32), PathBuf> = Default::default();
        for entry in
            std::fs::read_dir(&city_dir).map_err(|e| DataError::io("read", &city_dir, e))?
        {
            let path = entry
                .map_err(|e| DataError::io("read", &city_dir, e))?
                .path();
            let name = path
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string();
            let Some(stem) = name.strip_suffix("_leftImg8bit.png") else {
                continue;
            };
            let parts: Vec<&str> = stem.split('_').collect();
            let parsed = match parts.as_slice() {
                [c, seq, frame] if *c == city && seq.len() == 6 && frame.len() == 6 => {
                    frame.parse::<u32>().ok().map(|f| (seq.to_string(), f))
                }
                _ => None,
            };
            let key = parsed.ok_or_else(|| {
                bad(
                    &path,
                    format!(
                        "not a Cityscapes frame name ({city}_<seq:6>_<frame:6>_leftImg8bit.png)"
                    ),
                )
            })?;
            if let Some(e) = monoba_kitti::KittiError::not_a_file(&path) {
                return Err(e.into());
            }
            frames.insert(key, path);
        }
        let mut by_sequence: std::collections::BTreeMap<String, Vec<(u32, PathBuf)>> =
            Default::default();
        for ((seq, frame), path) in frames {
            by_sequence.entry(seq).or_default().push((frame, path));
        }
        for (seq, files) in by_sequence {
            let camera = cityscapes_camera(root, split, &city, &seq)?;
            let first = &files[0].1;
            let (width, height) = image::image_dimensions(first).map_err(|e| DataError::Image {
                path: first.clone(),
                message: e.to_string(),
            })?;
            for offset in 0..CITYSCAPES_FRAME_GAP {
                let chosen: Vec<Frame> = files
                    .iter()
                    .filter(|(f, _)| f % CITYSCAPES_FRAME_GAP == offset)
                    .map(|(f, path)| Frame {
                        // Consecutive ids for frames a gap apart, so a missing one shows as a gap.
                        id: f / CITYSCAPES_FRAME_GAP,
                        image: path.clone(),
                        speed_mps: None,
                    })
                    .collect();
                if chosen.is_empty() {
                    continue;
                }
                sequences.push(Sequence {
                    name: format!("{city}_{seq}_{offset}"),
                    drive: None,
                    intrinsics: camera,
                    width,
                    height,
                    keep_top: CITYSCAPES_KEEP_TOP,
                    distortion: None,
                    frames: chosen,
                });
            }
        }
    }
    if sequences.is_empty() {
        return Err(bad(
            &images,
            "no Cityscapes frames (<city>/<city>_<seq>_<frame>_leftImg8bit.png)".into(),
        ));
    }
    Ok(sequences)
}

/// The intrinsics of a Cityscapes sequence from its first `camera/<split>/<city>/<city>_<seq>_*_camera.json`.
fn cityscapes_camera(root: &Path, split: &str, city: &str, seq: &str) -> Result<[f64; 9]> {
    let dir = root.join("camera").join(split).join(city);
    let prefix = format!("{city}_{seq}_");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| DataError::io("read", &dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().unwrap_or_default().to_string_lossy();
            n.starts_with(&prefix) && n.ends_with("_camera.json")
        })
        .collect();
    files.sort();
    let file = files.first().ok_or_else(|| DataError::BadInput {
        path: dir.clone(),
        message: format!("no {prefix}*_camera.json for sequence {seq} of {city}"),
    })?;
    let text = std::fs::read_to_string(file).map_err(|e| DataError::io("read", file, e))?;
    parse_cityscapes_camera(file, &text)
}

/// The pinhole intrinsics `[fx, 0, u0, 0, fy, v0, 0, 0, 1]` of a Cityscapes `*_camera.json`
/// text (`intrinsic.{fx, fy, u0, v0}`, pixels of the full frame); errors name `path` and the key.
pub fn parse_cityscapes_camera(path: &Path, text: &str) -> Result<[f64; 9]> {
    let file = path.to_path_buf();
    let json: serde_json::Value = serde_json::from_str(text).map_err(|e| DataError::BadInput {
        path: file.clone(),
        message: format!("not JSON: {e}"),
    })?;
    let get = |key: &str| -> Result<f64> {
        let v = json["intrinsic"][key]
            .as_f64()
            .ok_or_else(|| DataError::BadInput {
                path: file.clone(),
                message: format!("no number at intrinsic.{key}"),
            })?;
        if !v.is_finite() || ((key == "fx" || key == "fy") && v <= 0.0) {
            return Err(DataError::BadInput {
                path: file.clone(),
                message: format!("intrinsic.{key} = {v}: not a camera"),
            });
        }
        Ok(v)
    };
    let (fx, fy, u0, v0) = (get("fx")?, get("fy")?, get("u0")?, get("v0")?);
    Ok([fx, 0.0, u0, 0.0, fy, v0, 0.0, 0.0, 1.0])
}

#[cfg(test)]
mod tests {
    use super::numbered_ids;
    use std::path::PathBuf;

    fn names(n: &[&str]) -> Vec<PathBuf> {
        n.iter()
            .map(|s| PathBuf::from(format!("/f/{s}.png")))
            .collect()
    }

    #[test]
    fn intrinsics_that_cannot_be_a_camera_are_refused_naming_the_entry() {
        use super::{check_principal_point, parse_intrinsics};
        let p = std::path::Path::new("K.txt");
        let k = parse_intrinsics(p, "100 0 50 0 100 20 0 0 1").unwrap();
        check_principal_point(p, &k, 104, 32).unwrap();
        let scaled = parse_intrinsics(p, "200 0 100 0 200 40 0 0 2")
            .unwrap_err()
            .to_string();
        assert!(
            scaled.contains("k22 = 2") && scaled.contains("K.txt"),
            "{scaled}"
        );
        let row = parse_intrinsics(p, "100 0 50 0 100 20 0.1 0 1")
            .unwrap_err()
            .to_string();
        assert!(row.contains("k20 = 0.1"), "{row}");
        // A 2x2 matrix: four numbers, read as fx fy cx cy.
        let two = parse_intrinsics(p, "100 0\n0 100\n")
            .unwrap_err()
            .to_string();
        assert!(
            two.contains("fy = 0") && two.contains("read as `fx fy cx cy`"),
            "{two}"
        );
        // The principal point of a 1242x375 calibration on 104x32 frames.
        let kitti = parse_intrinsics(p, "721.5 721.5 609.6 172.9").unwrap();
        let off = check_principal_point(p, &kitti, 104, 32)
            .unwrap_err()
            .to_string();
        assert!(
            off.contains("(609.6, 172.9) lies outside the 104x32 frames"),
            "{off}"
        );
    }

    #[test]
    fn numbered_frames_keep_their_numbers_so_a_gap_shows() {
        let with_gap = names(&["frame_0008", "frame_0009", "frame_0013", "frame_0014"]);
        assert_eq!(numbered_ids(&with_gap), Some(vec![8, 9, 13, 14]));
        // Every other frame of a video, or names without numbers: numbered in name order.
        assert_eq!(numbered_ids(&names(&["0000", "0002", "0004"])), None);
        assert_eq!(numbered_ids(&names(&["a", "b"])), None);
        // Numbers out of name order (`10` sorts before `9`) are no frame order.
        assert_eq!(numbered_ids(&names(&["f10", "f9"])), None);
        assert_eq!(numbered_ids(&names(&["7"])), Some(vec![7]));
    }
}
