//! The run log: one JSON object per line in `RUN/log.jsonl`, flushed after every record, so
//! it survives a crash up to its last line. Kinds: `step` (loss terms, learning rate, time
//! split into data wait and compute) and `validation` (Eigen metrics, val loss).

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::checkpoint::write_atomic;
use crate::{Result, TrainError};

pub const LOG_FILE: &str = "log.jsonl";

/// One optimiser step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: usize,
    pub epoch: usize,
    pub learning_rate: f64,
    /// The objective and its terms (the objective is the log's `loss`).
    #[serde(flatten)]
    pub terms: monoba_core::LossBreakdown,
    /// Seconds the training thread waited for the loader (0 when it kept ahead).
    pub data_wait_s: f64,
    /// Seconds the loader spent building this batch, on its own thread.
    pub data_load_s: f64,
    /// Seconds of forward, backward and Adam.
    pub compute_s: f64,
    /// Training seconds since the run began (over resumes).
    pub elapsed_s: f64,
}

/// One validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationRecord {
    pub step: usize,
    pub elapsed_s: f64,
    /// Eigen-protocol means on the evaluation split (absent without ground truth).
    pub metrics: Option<monoba_eval::depth::DepthMetrics>,
    pub images: usize,
    /// Mean objective over the validation snippets (absent without them).
    pub val_loss: Option<f64>,
    pub seconds: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Record {
    Step(StepRecord),
    Validation(ValidationRecord),
}

impl Record {
    pub fn step(&self) -> usize {
        match self {
            Record::Step(r) => r.step,
            Record::Validation(r) => r.step,
        }
    }
}

/// Appends records to a run's log.
pub struct RunLog {
    path: PathBuf,
    file: File,
}

impl RunLog {
    /// Opens `RUN/log.jsonl` for appending. With `keep_up_to = Some(step)` (a resume), records
    /// after that step, written by the interrupted run after its last checkpoint, are dropped
    /// first (atomically), so the log matches the state training continues from.
    pub fn open(run: &Path, keep_up_to: Option<usize>) -> Result<Self> {
        let path = run.join(LOG_FILE);
        if let Some(step) = keep_up_to {
            if path.is_file() {
                let kept: Vec<String> = read(&path)?
                    .into_iter()
                    .filter(|r| r.step() <= step)
                    .map(|r| serde_json::to_string(&r).expect("serialisable"))
                    .collect();
                let mut text = kept.join("\n");
                if !text.is_empty() {
                    text.push('\n');
                }
                write_atomic(&path, text.as_bytes())?;
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| TrainError::io("open", &path, e))?;
        Ok(Self { path, file })
    }

    pub fn write(&mut self, record: &Record) -> Result<()> {
        let mut line = serde_json::to_string(record).expect("serialisable");
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|e| TrainError::io("append to", &self.path, e))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Reads a log. A torn last line (a crash mid-write) is skipped; any other bad line is an
/// error naming its number.
pub fn read(path: &Path) -> Result<Vec<Record>> {
    let file = File::open(path).map_err(|e| TrainError::io("open", path, e))?;
    let lines: Vec<String> = BufReader::new(file)
        .lines()
        .collect::<std::io::Result<_>>()
        .map_err(|e| TrainError::io("read", path, e))?;
    let mut out = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<Record>(line) {
            Ok(r) => out.push(r),
            Err(_) if i + 1 == lines.len() => {} // torn final line
            Err(e) => {
                return Err(TrainError::bad_input(
                    path,
                    format!("line {}: not a log record: {e}", i + 1),
                ))
            }
        }
    }
    Ok(out)
}
