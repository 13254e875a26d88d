//! One module per subcommand: flags, then glue.

pub mod check;
pub mod demo;
pub mod demo_clip;
pub mod eval;
pub mod eval_make3d;
pub mod eval_pose;
pub mod export;
pub mod export_gt;
pub mod frames;
pub mod odometry;
pub mod predict;
pub mod prepare;
pub mod synth;
pub mod train;

use std::path::Path;

use anyhow::{Context, Result};

/// Creates the folder `path` will be written into.
pub fn create_parent(path: &Path) -> Result<()> {
    match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
        }
        None => Ok(()),
    }
}
