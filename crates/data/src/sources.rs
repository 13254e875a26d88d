//! Where training frames come from: the sequences of a KITTI raw tree, or one folder of frames.

use std::path::{Path, PathBuf};

use monoba_kitti::calib::CamToCam;
use monoba_kitti::layout::Drive;
use monoba_kitti::oxts::OxtsPacket;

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
/// whitespace), or a KITTI-style `P: ...` 3x4 line (12 numbers).
pub fn read_intrinsics(path: &Path) -> Result<[f64; 9]> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io("read", path, e))?;
    parse_intrinsics(path, &text)
}

/// [`read_intrinsics`] of `text`, the contents of `path` (named in errors).
pub fn parse_intrinsics(path: &Path, text: &str) -> Result<[f64; 9]> {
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
    if !(k[0] > 0.0 && k[4] > 0.0) {
        return Err(DataError::BadInput {
            path: path.to_path_buf(),
            message: format!(
                "focal lengths must be positive, got fx = {}, fy = {}",
                k[0], k[4]
            ),
        });
    }
    Ok(k)
}

/// Image extensions of a custom frame folder.
const FRAME_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// A custom folder of video frames (PNG or JPEG, taken in name order) with its intrinsics.
pub fn folder_sequence(dir: &Path, intrinsics: &Path) -> Result<Sequence> {
    let mut images: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DataError::io("read", dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| FRAME_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        })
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
        name: dir
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string(),
        drive: None,
        intrinsics: read_intrinsics(intrinsics)?,
        width,
        height,
        frames: images
            .into_iter()
            .enumerate()
            .map(|(i, image)| Frame {
                id: i as u32,
                image,
                speed_mps: None,
            })
            .collect(),
    })
}
