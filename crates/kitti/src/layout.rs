//! Where the files of a KITTI raw drive live.
//!
//! ```text
//! <root>/<date>/calib_{cam_to_cam,velo_to_cam,imu_to_velo}.txt
//! <root>/<date>/<drive>/image_0{0..3}/data/<frame:010>.png
//! <root>/<date>/<drive>/velodyne_points/data/<frame:010>.bin
//! <root>/<date>/<drive>/oxts/data/<frame:010>.txt
//! <root>/<date>/<drive>/<sensor>/timestamps.txt
//! <root>/<date>/<drive>/proj_depth/groundtruth/image_0{2,3}/<frame:010>.png   (depth benchmark)
//! ```

use std::path::{Path, PathBuf};

use crate::{KittiError, Result};

/// One drive of a KITTI raw tree, e.g. `2011_09_26` / `2011_09_26_drive_0002_sync`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Drive {
    pub root: PathBuf,
    pub date: String,
    pub drive: String,
}

/// Image file extensions tried in order: KITTI ships PNG; many converted copies use JPEG
/// (monodepth2 `--png` flag).
pub const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

impl Drive {
    pub fn new(root: &Path, date: &str, drive: &str) -> Self {
        Self {
            root: root.to_path_buf(),
            date: date.to_string(),
            drive: drive.to_string(),
        }
    }

    /// `<root>/<date>`: the folder with the calibration files.
    pub fn date_dir(&self) -> PathBuf {
        self.root.join(&self.date)
    }

    /// `<root>/<date>/<drive>`.
    pub fn dir(&self) -> PathBuf {
        self.date_dir().join(&self.drive)
    }

    /// The frame's image of `camera` (0..=3), PNG or JPEG, whichever exists.
    pub fn image(&self, camera: usize, frame: u32) -> Result<PathBuf> {
        let base = self
            .dir()
            .join(format!("image_{camera:02}"))
            .join("data")
            .join(format!("{frame:010}"));
        let candidates = IMAGE_EXTENSIONS.iter().map(|ext| base.with_extension(ext));
        if let Some(p) = candidates.clone().find(|p| p.is_file()) {
            return Ok(p);
        }
        if let Some(e) = candidates.clone().find_map(|p| KittiError::not_a_file(&p)) {
            return Err(e);
        }
        Err(KittiError::MissingFile {
            path: base.with_extension("png"),
            context: Some("nor .jpg".to_string()),
        })
    }

    /// The frame's velodyne scan (not checked for existence).
    pub fn velodyne(&self, frame: u32) -> PathBuf {
        self.dir()
            .join("velodyne_points")
            .join("data")
            .join(format!("{frame:010}.bin"))
    }

    /// The frame's oxts packet (not checked for existence).
    pub fn oxts(&self, frame: u32) -> PathBuf {
        self.dir()
            .join("oxts")
            .join("data")
            .join(format!("{frame:010}.txt"))
    }

    /// `timestamps.txt` of a sensor folder (`image_02`, `velodyne_points`, `oxts`).
    pub fn timestamps(&self, sensor: &str) -> PathBuf {
        self.dir().join(sensor).join("timestamps.txt")
    }

    /// The KITTI depth-benchmark ground truth of `camera` (2 or 3), as monodepth2 expects it
    /// merged into the raw tree.
    pub fn benchmark_depth(&self, camera: usize, frame: u32) -> PathBuf {
        self.dir()
            .join("proj_depth")
            .join("groundtruth")
            .join(format!("image_{camera:02}"))
            .join(format!("{frame:010}.png"))
    }

    /// Frame numbers present in a sensor's `data` folder, sorted.
    pub fn frames(&self, sensor: &str) -> Result<Vec<u32>> {
        let dir = self.dir().join(sensor).join("data");
        let entries = std::fs::read_dir(&dir).map_err(|e| KittiError::io(&dir, e))?;
        let mut frames: Vec<u32> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name();
                let stem = Path::new(&name).file_stem()?.to_str()?.to_string();
                stem.parse().ok()
            })
            .collect();
        frames.sort_unstable();
        frames.dedup();
        Ok(frames)
    }
}
