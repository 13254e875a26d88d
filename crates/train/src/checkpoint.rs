//! Crash-safe checkpoints.
//!
//! Layout of a run folder:
//!
//! ```text
//! RUN/config.json                      the run's TrainConfig
//! RUN/checkpoints/step-00001200/       one checkpoint: model.bpk, optimizer.bpk (burnpack,
//!                                      data only), state.json, config.json, and average.bpk
//!                                      when the run averages its weights (predicted with)
//! RUN/checkpoints/latest               the name of the newest complete checkpoint
//! ```
//!
//! A checkpoint is written into a hidden temporary folder, every file flushed to disk
//! (`fsync`), then the folder renamed into place and `latest` replaced by a rename: a crash
//! (even `kill -9`) at any moment leaves the previous checkpoint and `latest` intact, never a
//! half-written one under a real name. `state.json` records each weight file's length and
//! FNV-1a 64 hash, checked on load, so disk-level damage is reported, not loaded.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device};
use monoba_core::MonobaModel;
use serde::{Deserialize, Serialize};

use crate::{Result, TrainConfig, TrainError};

pub const MODEL_FILE: &str = "model.bpk";
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";
pub const AVERAGE_FILE: &str = "average.bpk";
pub const STATE_FILE: &str = "state.json";
pub const CONFIG_FILE: &str = "config.json";
pub const LATEST_FILE: &str = "latest";
const FOLDER: &str = "checkpoints";

/// Where a run stands: enough to continue it exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimiser steps done.
    pub step: usize,
    /// The epoch and step within it of the next batch.
    pub epoch: usize,
    pub step_in_epoch: usize,
    /// Seed of the run's orders and augmentations (with epoch and step, its whole RNG state:
    /// see `crate::rng`).
    pub seed: u64,
    /// Training seconds so far, over all resumes.
    pub elapsed_seconds: f64,
    /// The objective of the last step (none before the first).
    pub last_loss: Option<f64>,
    /// The training snippets the run draws its batches from (checked on resume: another
    /// number changes the epochs' length and order); `None` in checkpoints written before
    /// it was kept.
    #[serde(default)]
    pub train_snippets: Option<usize>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct FileDigest {
    bytes: u64,
    fnv1a64: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct StateFile {
    state: TrainState,
    model: FileDigest,
    optimizer: FileDigest,
    /// The moving average of the weights, if the run keeps one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    average: Option<FileDigest>,
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn digest(bytes: &[u8]) -> FileDigest {
    FileDigest {
        bytes: bytes.len() as u64,
        fnv1a64: format!("{:016x}", fnv1a64(bytes)),
    }
}

/// Writes `bytes` to `path` and flushes them to disk.
fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = File::create(path).map_err(|e| TrainError::io("create", path, e))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .map_err(|e| TrainError::io("write", path, e))
}

fn sync_dir(path: &Path) -> Result<()> {
    File::open(path)
        .and_then(|d| d.sync_all())
        .map_err(|e| TrainError::io("sync", path, e))
}

/// Replaces `path` atomically with `bytes` (temp file in the same folder + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let written = write_synced(&tmp, bytes).and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|e| TrainError::io("rename into", path, e))
    });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// The checkpoints folder of a run.
pub fn checkpoints_dir(run: &Path) -> PathBuf {
    run.join(FOLDER)
}

/// The folder of `run`'s checkpoint at `step` (written or not).
pub fn step_dir(run: &Path, step: usize) -> PathBuf {
    checkpoints_dir(run).join(step_name(step))
}

fn step_name(step: usize) -> String {
    format!("step-{step:08}")
}

/// Saves a checkpoint of `model`, its moving `average` (if kept), `optimizer` and `state`,
/// then keeps only the newest `keep` checkpoints. Returns its folder.
pub fn save(
    run: &Path,
    model: &MonobaModel,
    average: Option<&MonobaModel>,
    optimizer: &ModuleOptimizer,
    state: &TrainState,
    config: &TrainConfig,
    keep: usize,
) -> Result<PathBuf> {
    let folder = checkpoints_dir(run);
    std::fs::create_dir_all(&folder).map_err(|e| TrainError::io("create", &folder, e))?;
    let name = step_name(state.step);
    let dir = step_dir(run, state.step);
    if dir.is_dir() {
        return Ok(dir); // this step is already saved (e.g. periodic and final coincide)
    }
    // An earlier write that failed (a full disk) or crashed left its temporary folder: it
    // holds the space this one needs.
    clear_leftovers(&folder)?;
    let tmp = folder.join(format!(".{name}.tmp"));
    std::fs::create_dir(&tmp).map_err(|e| TrainError::io("create", &tmp, e))?;
    let written = write_into(&tmp, &dir, model, average, optimizer, state, config);
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    written?;
    std::fs::rename(&tmp, &dir).map_err(|e| TrainError::io("rename into", &dir, e))?;
    write_atomic(&folder.join(LATEST_FILE), format!("{name}\n").as_bytes())?;
    sync_dir(&folder)?;
    prune(&folder, keep, &name)?;
    Ok(dir)
}

/// Removes what an unfinished save or deletion left in the checkpoints `folder`: temporary
/// `.step-*.tmp` folders and half-deleted `.trash-*` ones.
fn clear_leftovers(folder: &Path) -> Result<()> {
    for e in std::fs::read_dir(folder).map_err(|e| TrainError::io("read", folder, e))? {
        let path = e.map_err(|e| TrainError::io("read", folder, e))?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        if name.is_some_and(|n| {
            n.starts_with(".trash-") || (n.starts_with(".step-") && n.ends_with(".tmp"))
        }) {
            std::fs::remove_dir_all(&path).map_err(|e| TrainError::io("clear", &path, e))?;
        }
    }
    Ok(())
}

/// Writes a checkpoint's files into the temporary folder `tmp` (of the checkpoint `dir`).
fn write_into(
    tmp: &Path,
    dir: &Path,
    model: &MonobaModel,
    average: Option<&MonobaModel>,
    optimizer: &ModuleOptimizer,
    state: &TrainState,
    config: &TrainConfig,
) -> Result<()> {
    let model_bytes = weight_bytes(model, dir, "the model")?;
    let average_bytes = average
        .map(|a| weight_bytes(a, dir, "the weights' average"))
        .transpose()?;
    let optim_bytes = optimizer
        .into_bytes()
        .map_err(|e| TrainError::checkpoint(dir, format!("serialising the optimiser: {e}")))?;
    write_synced(&tmp.join(MODEL_FILE), &model_bytes)?;
    write_synced(&tmp.join(OPTIMIZER_FILE), &optim_bytes)?;
    if let Some(bytes) = &average_bytes {
        write_synced(&tmp.join(AVERAGE_FILE), bytes)?;
    }
    write_synced(&tmp.join(CONFIG_FILE), config.to_json().as_bytes())?;
    let state_file = StateFile {
        state: state.clone(),
        model: digest(&model_bytes),
        optimizer: digest(&optim_bytes),
        average: average_bytes.as_deref().map(digest),
    };
    write_synced(
        &tmp.join(STATE_FILE),
        serde_json::to_string_pretty(&state_file)
            .expect("serialisable")
            .as_bytes(),
    )?;
    sync_dir(tmp)
}

fn weight_bytes(model: &MonobaModel, dir: &Path, what: &str) -> Result<Bytes> {
    model
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| TrainError::checkpoint(dir, format!("serialising {what}: {e}")))
}

/// Complete checkpoint folders, oldest first.
pub fn list(run: &Path) -> Result<Vec<PathBuf>> {
    let folder = checkpoints_dir(run);
    if !folder.is_dir() {
        return Ok(vec![]);
    }
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&folder)
        .map_err(|e| TrainError::io("read", &folder, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("step-"))
        })
        .collect();
    dirs.sort();
    Ok(dirs)
}

/// The folder of a run's newest checkpoint (by `latest`, else the newest complete folder),
/// without reading it; `None` when the run has none.
pub fn latest_dir(run: &Path) -> Result<Option<PathBuf>> {
    let latest = checkpoints_dir(run).join(LATEST_FILE);
    Ok(match std::fs::read_to_string(&latest) {
        Ok(name) => {
            let name = name.trim();
            // Only a checkpoint of this run: one `step-*` folder name, no path that leaves it.
            let one_step_folder = name.starts_with("step-")
                && Path::new(name).components().count() == 1
                && !name.contains(['/', '\\']);
            if !one_step_folder {
                return Err(TrainError::checkpoint(
                    &latest,
                    format!(
                        "names `{name}`, not a `step-*` checkpoint folder of this run; write the \
                         newest step folder's name into it, or delete it to resume from the \
                         newest complete checkpoint"
                    ),
                ));
            }
            Some(checkpoints_dir(run).join(name))
        }
        Err(_) => list(run)?.pop(),
    })
}

/// Makes `dir`, a checkpoint folder of `run`, the run's latest: every newer checkpoint is
/// renamed out of the `step-*` namespace (to `set-aside-step-*`, never deleted, so nothing
/// written is lost) and `latest` names `dir`. Returns one line per folder moved.
pub fn rewind_to(run: &Path, dir: &Path) -> Result<Vec<String>> {
    let folder = checkpoints_dir(run);
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut moved = Vec::new();
    for newer in list(run)? {
        let Some(newer_name) = newer.file_name().map(|n| n.to_string_lossy().into_owned()) else {
            continue;
        };
        if newer_name <= name {
            continue;
        }
        let mut aside = folder.join(format!("set-aside-{newer_name}"));
        let mut n = 1;
        while aside.exists() {
            n += 1;
            aside = folder.join(format!("set-aside-{newer_name}-{n}"));
        }
        std::fs::rename(&newer, &aside).map_err(|e| TrainError::io("rename", &newer, e))?;
        moved.push(format!(
            "moved {} aside to {} (newer than the checkpoint resumed from)",
            newer.display(),
            aside.display()
        ));
    }
    write_atomic(&folder.join(LATEST_FILE), format!("{name}\n").as_bytes())?;
    sync_dir(&folder)?;
    Ok(moved)
}

fn prune(folder: &Path, keep: usize, newest: &str) -> Result<()> {
    let run = folder.parent().expect("checkpoints folder has a parent");
    let dirs = list(run)?;
    let excess = dirs.len().saturating_sub(keep);
    for d in dirs.into_iter().take(excess) {
        let Some(name) = d.file_name().map(|n| n.to_string_lossy().into_owned()) else {
            continue;
        };
        if name == newest {
            continue;
        }
        // Renamed out of the `step-*` namespace first (atomic), then deleted: a crash
        // mid-deletion leaves a hidden `.trash-*` folder, never a partial `step-*` one.
        let trash = folder.join(format!(".trash-{name}"));
        std::fs::rename(&d, &trash).map_err(|e| TrainError::io("rename", &d, e))?;
        std::fs::remove_dir_all(&trash).map_err(|e| TrainError::io("remove", &trash, e))?;
    }
    Ok(())
}

/// burn's record error of weights that do not fit the config's networks lists every tensor:
/// the count, the first, and what usually causes it.
fn misfit_summary(error: &str) -> String {
    let misfits: Vec<&str> = error
        .split("\", \"")
        .filter(|p| p.contains("mismatch") || p.contains("missing"))
        .collect();
    match misfits.first() {
        None => error.to_string(),
        Some(first) => {
            let first = first
                .trim_start_matches(|c: char| c != '"')
                .trim_matches(|c: char| c == '"' || c == '[' || c == ']');
            format!(
                "its weights do not fit the networks its config.json describes: {} tensors \
                 differ, the first {first}. Is the config.json beside them another model's?",
                misfits.len()
            )
        }
    }
}

/// A checkpoint read from disk, verified against its digests.
pub struct Checkpoint {
    pub dir: PathBuf,
    pub state: TrainState,
    pub config: TrainConfig,
    model: Vec<u8>,
    optimizer: Option<Vec<u8>>,
    average: Option<Vec<u8>>,
}

fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| TrainError::io("read", path, e))
}

fn verify(path: &Path, bytes: &[u8], expected: &FileDigest) -> Result<()> {
    let got = digest(bytes);
    if got.bytes != expected.bytes || got.fnv1a64 != expected.fnv1a64 {
        return Err(TrainError::checkpoint(
            path,
            format!(
                "damaged: {} bytes with hash {}, state.json recorded {} bytes with hash {}",
                got.bytes, got.fnv1a64, expected.bytes, expected.fnv1a64
            ),
        ));
    }
    Ok(())
}

impl Checkpoint {
    /// Reads the checkpoint folder `dir` (with its optimiser state if `with_optimizer`).
    pub fn read(dir: &Path, with_optimizer: bool) -> Result<Self> {
        let state_path = dir.join(STATE_FILE);
        let text = std::fs::read_to_string(&state_path)
            .map_err(|e| TrainError::io("read", &state_path, e))?;
        let sf: StateFile = serde_json::from_str(&text)
            .map_err(|e| TrainError::checkpoint(&state_path, format!("corrupt: {e}")))?;
        let config = TrainConfig::read(&dir.join(CONFIG_FILE))?;
        let model_path = dir.join(MODEL_FILE);
        let model = read_file(&model_path)?;
        verify(&model_path, &model, &sf.model)?;
        let optimizer = if with_optimizer {
            let p = dir.join(OPTIMIZER_FILE);
            let bytes = read_file(&p)?;
            verify(&p, &bytes, &sf.optimizer)?;
            Some(bytes)
        } else {
            None
        };
        let average = match &sf.average {
            Some(expected) => {
                let p = dir.join(AVERAGE_FILE);
                let bytes = read_file(&p)?;
                verify(&p, &bytes, expected)?;
                Some(bytes)
            }
            None => None,
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            state: sf.state,
            config,
            model,
            optimizer,
            average,
        })
    }

    /// The newest checkpoint of a run (by `latest`, else the newest complete folder), or
    /// `None` when the run has none.
    pub fn latest(run: &Path, with_optimizer: bool) -> Result<Option<Self>> {
        match latest_dir(run)? {
            Some(dir) => Self::read(&dir, with_optimizer).map(Some),
            None => Ok(None),
        }
    }

    /// The newest checkpoint of `run` that reads intact, skipping the folder `except` (the
    /// damaged latest), or `None`.
    pub fn newest_intact(run: &Path, except: &Path) -> Result<Option<Self>> {
        for dir in list(run)?.into_iter().rev() {
            if dir == except {
                continue;
            }
            if let Ok(c) = Self::read(&dir, true) {
                return Ok(Some(c));
            }
        }
        Ok(None)
    }

    /// Reads a checkpoint named by a run folder (its latest), a checkpoint folder, or a
    /// `model.bpk` file inside one.
    pub fn resolve(path: &Path, with_optimizer: bool) -> Result<Self> {
        const TAKES: &str =
            "expected a run folder with checkpoints/, a checkpoint folder, or its model.bpk";
        if path.is_file() {
            let dir = path.parent().unwrap_or(Path::new("."));
            if path.file_name().is_none_or(|n| n != MODEL_FILE) || !dir.join(STATE_FILE).is_file() {
                return Err(TrainError::checkpoint(
                    path,
                    format!("a file that is not a checkpoint's {MODEL_FILE}: {TAKES}"),
                ));
            }
            return Self::read(dir, with_optimizer);
        }
        if !path.exists() {
            return Err(TrainError::checkpoint(
                path,
                format!("does not exist: {TAKES}"),
            ));
        }
        if path.join(STATE_FILE).is_file() {
            return Self::read(path, with_optimizer);
        }
        if path.join(MODEL_FILE).is_file() {
            return Err(TrainError::checkpoint(
                path,
                format!(
                    "holds {MODEL_FILE} but not {STATE_FILE}, which records the weights' digests \
                     and the step: an incomplete or damaged checkpoint, whose weights cannot be \
                     verified (use another checkpoint of the run)"
                ),
            ));
        }
        Self::latest(path, with_optimizer)?
            .ok_or_else(|| TrainError::checkpoint(path, format!("no checkpoint here ({TAKES})")))
    }

    /// The weight file's bytes (burnpack), as verified on reading.
    pub fn model_bytes(&self) -> &[u8] {
        &self.model
    }

    /// The model of the checkpoint on `device`: the weights training goes on from.
    pub fn model(&self, device: &Device) -> Result<MonobaModel> {
        self.load(&self.model, MODEL_FILE, device)
    }

    /// The moving average of the weights on `device`, if the run keeps one.
    pub fn average(&self, device: &Device) -> Result<Option<MonobaModel>> {
        self.average
            .as_ref()
            .map(|bytes| self.load(bytes, AVERAGE_FILE, device))
            .transpose()
    }

    /// The weights to predict with: the moving average if the run keeps one (what it was
    /// validated with), else the model.
    pub fn prediction_model(&self, device: &Device) -> Result<MonobaModel> {
        match self.average(device)? {
            Some(average) => Ok(average),
            None => self.model(device),
        }
    }

    fn load(&self, bytes: &[u8], file: &str, device: &Device) -> Result<MonobaModel> {
        let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
            .map_err(|e| TrainError::checkpoint(&self.dir.join(file), e.to_string()))?;
        let fresh = MonobaModel::new(&self.config.model, device);
        fresh.try_load_record(record).map_err(|e| {
            TrainError::checkpoint(&self.dir.join(file), misfit_summary(&e.to_string()))
        })
    }

    /// `optimizer` with the checkpoint's state loaded.
    pub fn optimizer(&self, optimizer: ModuleOptimizer) -> Result<ModuleOptimizer> {
        let bytes = self
            .optimizer
            .clone()
            .ok_or_else(|| TrainError::checkpoint(&self.dir, "read without its optimiser state"))?;
        optimizer
            .from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| TrainError::checkpoint(&self.dir.join(OPTIMIZER_FILE), e.to_string()))
    }
}
