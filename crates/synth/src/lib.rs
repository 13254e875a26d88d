//! A built-in synthetic street world in the KITTI raw layout.
//!
//! [`generate`] writes a deterministic (by seed) set of drives through a
//! procedurally laid-out street (asphalt with lane markings, kerbs and
//! sidewalks, building facades with windows, parked and moving cars, street
//! lamps, trees, sky), exactly in the KITTI raw directory layout, with dense
//! ground truth beside it:
//!
//! ```text
//! DIR/2011_09_26/calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt
//! DIR/2011_09_26/2011_09_26_drive_XXXX_sync/
//!     image_02/{timestamps.txt, data/0000000000.png ...}   RGB8, camera 2 (left colour)
//!     image_03/{timestamps.txt, data/...}                  camera 3, 0.54 m to the right
//!     velodyne_points/{timestamps*.txt, data/0000000000.bin}  f32 LE x y z reflectance
//!     oxts/{timestamps.txt, dataformat.txt, data/0000000000.txt}  30 values per line
//! DIR/truth/2011_09_26_drive_XXXX_sync/
//!     depth/0000000000.npy     float32 [H, W], camera-2 z in metres, 0 = sky
//!     moving/0000000000.png    8-bit, 255 where an independently moving car is seen
//!     poses_cam2.txt           KITTI odometry format, camera-2-to-world, frame 0 = I
//! DIR/splits/{train,val,test}_files.txt   monodepth2 grammar
//! DIR/monoba-synth.txt       marker: the generator version and the config
//! ```
//!
//! # Geometry
//!
//! Calibration is KITTI's 2011_09_26 rig (R_rect_00, velodyne→camera,
//! IMU→velodyne) with the intrinsics scaled to the image size. Images are
//! rendered in the camera-2 rectified frame, placed by the KITTI chain
//! `translate(P_rect_02[0,3]/fx, 0, 0) ∘ R_rect_00 ∘ [R|T]_velo_to_cam`, so a
//! velodyne point `X` projects to camera-2 pixels by
//! `P_rect_02 · R_rect_00 · [R|T]_velo_to_cam · X` exactly as in the devkit.
//! Every number used for rendering is first rounded to what the text files
//! print.
//!
//! # Pixel convention
//!
//! Convention: the pixel with 0-based column index `c` and row index `r` is
//! rendered through P_rect coordinates `(u, v) = (c + 1, r + 1)` (see
//! [`render::PIXEL_CENTRE`]). This is the convention implied by the KITTI /
//! monodepth2 ground-truth protocol, which stores a lidar point at index
//! `round(u) - 1`: index `c` collects `u ∈ [c + 0.5, c + 1.5)`, centred on
//! `c + 1`. A test (`tests/lidar_agrees_with_truth.rs`) pins it: the
//! protocol's lidar depth agrees with the dense truth at the same index.
//! Code that back-projects the dense depth must use the same convention:
//! pixel `(c, r)` with depth `z` is the camera-2 point
//! `z · K⁻¹ · (c + 1, r + 1, 1)`.

pub mod calib;
pub mod math;
pub mod noise;
pub mod npy;
pub mod render;
pub mod scene;
pub mod trajectory;

mod output;

use std::path::{Path, PathBuf};

pub use calib::{Rig, KITTI_HEIGHT, KITTI_WIDTH};
pub use output::{generate, MARKER_FILE, SYNTH_DATE};

/// Default image width: the 416x128 of Zhou et al. 2018 and monodepth2's low-res KITTI runs.
pub const DEFAULT_WIDTH: u32 = 416;
/// Default image height (see [`DEFAULT_WIDTH`]).
pub const DEFAULT_HEIGHT: u32 = 128;
/// Default number of drives: 3 to train on and 1 held out for test.
pub const DEFAULT_DRIVES: usize = 4;
/// Default frames per drive: 6 s at 10 Hz; 240 frames train a few CPU minutes.
pub const DEFAULT_FRAMES_PER_DRIVE: usize = 60;
/// Lidar azimuth step at small sizes, degrees: about half HDL-64E's
/// resolution, keeping a scan near 1 MB.
pub const SMALL_LIDAR_AZIMUTH_STEP_DEG: f64 = 0.35;
/// Lidar azimuth step at KITTI size, degrees (HDL-64E at 10 Hz: ~0.17°;
/// KITTI scans hold ~120k points, 64 x ~1900 azimuths).
pub const KITTI_LIDAR_AZIMUTH_STEP_DEG: f64 = 0.2;
/// Smallest accepted image side, pixels (a depth network downsamples by 32).
pub const MIN_SIZE: u32 = 32;
/// Largest accepted image side, pixels.
pub const MAX_SIZE: u32 = 4096;
/// Largest accepted number of drives (drive names have 4 digits).
pub const MAX_DRIVES: usize = 9999;
/// Largest accepted number of frames per drive (about 28 minutes at 10 Hz).
pub const MAX_FRAMES_PER_DRIVE: usize = 16_384;
/// Default global brightness change between frames: ±2 %.
pub const DEFAULT_BRIGHTNESS_JITTER: f64 = 0.02;

/// What to generate. Build it from a preset ([`SynthConfig::default`],
/// [`SynthConfig::kitti_size`]), change fields, then [`SynthConfig::validate`]
/// (which [`generate`] also calls).
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Seed of every random choice: same seed, byte-identical output.
    pub seed: u64,
    pub drives: usize,
    pub frames_per_drive: usize,
    pub width: u32,
    pub height: u32,
    /// Add cars that drive independently (they violate the static-scene assumption).
    pub moving_cars: bool,
    /// Write velodyne scans.
    pub lidar: bool,
    /// Overwrite a previous monoba-synth output in a non-empty directory.
    pub force: bool,
    /// Anti-alias the images with a 5-tap filter (centre + 4 pixel corners;
    /// see [`render::render_camera`]); depth always comes from the centre ray.
    pub supersample: bool,
    /// Lidar azimuth resolution, degrees.
    pub lidar_azimuth_step_deg: f64,
    /// Largest relative global brightness change of a frame (0.02 = ±2 %).
    pub brightness_jitter: f64,
}

impl Default for SynthConfig {
    /// 4 drives x 60 frames at 416x128 with moving cars and lidar.
    fn default() -> Self {
        Self {
            seed: 0,
            drives: DEFAULT_DRIVES,
            frames_per_drive: DEFAULT_FRAMES_PER_DRIVE,
            width: DEFAULT_WIDTH,
            height: DEFAULT_HEIGHT,
            moving_cars: true,
            lidar: true,
            force: false,
            supersample: true,
            lidar_azimuth_step_deg: SMALL_LIDAR_AZIMUTH_STEP_DEG,
            brightness_jitter: DEFAULT_BRIGHTNESS_JITTER,
        }
    }
}

impl SynthConfig {
    /// The default dataset at KITTI's 1242x375 with a KITTI-like 0.2° lidar.
    pub fn kitti_size() -> Self {
        Self {
            width: KITTI_WIDTH,
            height: KITTI_HEIGHT,
            lidar_azimuth_step_deg: KITTI_LIDAR_AZIMUTH_STEP_DEG,
            ..Self::default()
        }
    }

    /// Checks every field; the error names the field and the value.
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |field: &'static str, value: String, reason: String| {
            Err(SynthError::InvalidConfig {
                field,
                value,
                reason,
            })
        };
        if self.drives == 0 || self.drives > MAX_DRIVES {
            return bad(
                "drives",
                self.drives.to_string(),
                format!("need 1 to {MAX_DRIVES} drives"),
            );
        }
        if self.frames_per_drive < 3 || self.frames_per_drive > MAX_FRAMES_PER_DRIVE {
            return bad(
                "frames_per_drive",
                self.frames_per_drive.to_string(),
                format!("need 3 to {MAX_FRAMES_PER_DRIVE} frames (a training frame needs both neighbours)"),
            );
        }
        if self.drives == 1 && self.frames_per_drive < 5 {
            return bad(
                "frames_per_drive",
                self.frames_per_drive.to_string(),
                "a single drive needs at least 5 frames to hold out test frames and keep a training frame with both neighbours".into(),
            );
        }
        for (field, v) in [("width", self.width), ("height", self.height)] {
            if !(MIN_SIZE..=MAX_SIZE).contains(&v) {
                return bad(
                    field,
                    v.to_string(),
                    format!("image sides must be {MIN_SIZE} to {MAX_SIZE} pixels"),
                );
            }
        }
        if self.width < self.height || self.width > 8 * self.height {
            return bad(
                "width x height",
                format!("{}x{}", self.width, self.height),
                "the aspect ratio must be between 1:1 and 8:1 (KITTI is 3.3:1)".into(),
            );
        }
        let step = self.lidar_azimuth_step_deg;
        if !(step.is_finite() && (0.05..=10.0).contains(&step)) {
            return bad(
                "lidar_azimuth_step_deg",
                step.to_string(),
                "must be 0.05 to 10 degrees".into(),
            );
        }
        let j = self.brightness_jitter;
        if !(j.is_finite() && (0.0..=0.2).contains(&j)) {
            return bad(
                "brightness_jitter",
                j.to_string(),
                "must be 0 to 0.2".into(),
            );
        }
        Ok(())
    }
}

/// Why generation failed. Messages name the bad value or the path.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("invalid {field} = {value}: {reason}")]
    InvalidConfig {
        field: &'static str,
        value: String,
        reason: String,
    },
    #[error("output directory {} is not empty (set force to overwrite a previous monoba-synth output)", .path.display())]
    OutputNotEmpty { path: PathBuf },
    #[error("refusing to overwrite {}: {} has no {MARKER_FILE}, so it is not a monoba-synth output", .path.display(), .dir.display())]
    NotSynthOutput { path: PathBuf, dir: PathBuf },
    #[error("output path {} exists and is not a directory", .path.display())]
    NotADirectory { path: PathBuf },
    #[error("cannot {action} {}", .path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot encode PNG {}", .path.display())]
    Png {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
}

impl SynthError {
    pub(crate) fn io(action: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.to_path_buf();
        move |source| Self::Io {
            action,
            path,
            source,
        }
    }
}

/// What [`generate`] wrote.
#[derive(Debug, Clone)]
pub struct SynthSummary {
    pub out_dir: PathBuf,
    /// Drive directory names, e.g. `2011_09_26_drive_0001_sync`; the last is the test drive
    /// (with one drive, its last fifth is the test part).
    pub drives: Vec<String>,
    /// Frames rendered (over all drives).
    pub frames: usize,
    pub files: usize,
    pub bytes: u64,
    pub lidar_points: u64,
    pub train_lines: usize,
    pub val_lines: usize,
    pub test_lines: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
}

impl SynthSummary {
    pub fn frames_per_second(&self) -> f64 {
        self.frames as f64 / self.seconds.max(1e-9)
    }
}

impl std::fmt::Display for SynthSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "wrote {} frames in {} drives to {} ({} files, {:.1} MB, {} lidar points; splits {}/{}/{} train/val/test) in {:.1} s ({:.1} frames/s)",
            self.frames,
            self.drives.len(),
            self.out_dir.display(),
            self.files,
            self.bytes as f64 / 1e6,
            self.lidar_points,
            self.train_lines,
            self.val_lines,
            self.test_lines,
            self.seconds,
            self.frames_per_second()
        )
    }
}
