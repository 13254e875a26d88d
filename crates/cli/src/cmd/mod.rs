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

/// Writes `path` by `write` into a temporary sibling, then renames it into place: a write that
/// fails (a full disk) leaves an earlier file of that name as it was, nothing half-written
/// under it, and no temporary file.
pub fn replace_file<T>(path: &Path, write: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let tmp = monoba_eval::arrays::temp_path_for(path);
    let written = write(&tmp).and_then(|v| {
        std::fs::rename(&tmp, path).with_context(|| format!("renaming into {}", path.display()))?;
        Ok(v)
    });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written.with_context(|| format!("writing {}", path.display()))
}
