//! What a generation run wrote: frames, files, bytes, split sizes and wall-clock time.

use std::path::PathBuf;

/// What [`generate`](crate::generate) wrote.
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
