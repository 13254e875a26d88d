//! What to generate: the config, its presets, its defaults and the accepted ranges.

use crate::calib::{KITTI_HEIGHT, KITTI_WIDTH};
use crate::error::SynthError;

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

/// The kind of street each drive follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WorldStyle {
    /// A city canyon: one lane each way, parking strips, facades at the sidewalk.
    #[default]
    City,
    /// An arterial road: 2–3 lanes each way, queued cars, vans and trucks in the lanes beside
    /// the ego car, buildings set back or open verges with tree rows, overpasses.
    Arterial,
    /// Each drive is a city street or an arterial road, by the seed, half and half.
    Mixed,
}

impl std::str::FromStr for WorldStyle {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "city" => Ok(Self::City),
            "arterial" => Ok(Self::Arterial),
            "mixed" => Ok(Self::Mixed),
            other => Err(format!(
                "unknown world style `{other}` (city, arterial or mixed)"
            )),
        }
    }
}

/// What to generate. Build it from a preset ([`SynthConfig::default`],
/// [`SynthConfig::kitti_size`]), change fields, then [`SynthConfig::validate`]
/// (which [`generate`](crate::generate) also calls).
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
    /// see [`render::render_camera`](crate::render::render_camera)); depth
    /// always comes from the centre ray.
    pub supersample: bool,
    /// Lidar azimuth resolution, degrees.
    pub lidar_azimuth_step_deg: f64,
    /// Largest relative global brightness change of a frame (0.02 = ±2 %).
    pub brightness_jitter: f64,
    /// The street layout of the drives.
    pub style: WorldStyle,
    /// Domain randomisation per drive, by the seed: surface colours, road tone, sun direction
    /// and lighting, and the camera's height above the road. Off: every drive looks alike
    /// (and the output is what earlier versions wrote).
    pub randomize: bool,
    /// Cast shadows: a surface that a primitive hides from the sun gets the ambient light
    /// only. Off: every version before it, with Lambertian light and no shadows.
    pub shadows: bool,
    /// Share of the drives in congested traffic (see `DriveStyle::congested`), drawn per
    /// drive by the seed. 0: none, and the worlds of every version before it.
    pub congestion: f64,
    /// The camera's exposure: every pixel's linear value is scaled by it before clipping to
    /// white. 1: the worlds of every version before it. Above 1 the sky and bright surfaces
    /// saturate as in KITTI's frames (whose spread per image is 0.31 of full scale against the
    /// default world's 0.17-0.25: experiments/2026-12-22-world-look-and-standardised-input.md).
    pub exposure: f64,
    /// Vehicles painted in the shares of real cars' colours, mostly white, grey, black and
    /// silver (`DriveStyle::survey_paint`). Off: the palette's even draw of every version
    /// before it.
    pub survey_paint: bool,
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
            style: WorldStyle::City,
            randomize: false,
            shadows: false,
            congestion: 0.0,
            exposure: 1.0,
            survey_paint: false,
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
        let e = self.exposure;
        if !(e.is_finite() && (0.25..=4.0).contains(&e)) {
            return bad(
                "exposure",
                e.to_string(),
                "must be 0.25 to 4 (two stops either way)".into(),
            );
        }
        let c = self.congestion;
        if !(c.is_finite() && (0.0..=1.0).contains(&c)) {
            return bad(
                "congestion",
                c.to_string(),
                "must be a share of the drives, 0 to 1".into(),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_styles_parse_by_name_and_an_unknown_one_is_named() {
        assert_eq!("city".parse(), Ok(WorldStyle::City));
        assert_eq!("arterial".parse(), Ok(WorldStyle::Arterial));
        assert_eq!("mixed".parse(), Ok(WorldStyle::Mixed));
        let err = "highway".parse::<WorldStyle>().unwrap_err();
        assert!(
            err.contains("`highway`") && err.contains("city, arterial or mixed"),
            "{err}"
        );
    }
}
