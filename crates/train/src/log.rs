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
    /// Seconds in the group's collectives, waiting for slower ranks included (0 on its own).
    #[serde(default)]
    pub communication_s: f64,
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
    /// abs_rel by ground-truth depth range (absent without ground truth, and in logs written
    /// before it was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub by_range: Option<Vec<monoba_eval::depth::RangeResult>>,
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
    /// The TensorBoard event file each record also goes to, when the run keeps one.
    events: Option<crate::tensorboard::EventWriter>,
}

impl RunLog {
    /// Opens `RUN/log.jsonl` for appending. With `keep_up_to = Some(step)` (a resume), records
    /// after that step, written by the interrupted run after its last checkpoint, are dropped
    /// first (atomically), so the log matches the state training continues from. A damaged
    /// log does not block the resume: its readable prefix is kept, the rest is moved to
    /// `RUN/log.jsonl.damaged` (never deleted), and the returned line says so.
    pub fn open(run: &Path, keep_up_to: Option<usize>) -> Result<(Self, Option<String>)> {
        let path = run.join(LOG_FILE);
        let mut note = None;
        if let Some(step) = keep_up_to {
            if path.is_file() {
                let bytes = std::fs::read(&path).map_err(|e| TrainError::io("read", &path, e))?;
                let (records, damage) = parse_prefix(&bytes);
                if let Some(damage) = damage {
                    let aside = free_name(run, &format!("{LOG_FILE}.damaged"));
                    write_atomic(&aside, &bytes[damage.offset..])?;
                    note = Some(format!(
                        "{}: line {} is not a log record ({}); kept the {} records before it, \
                         moved the rest ({} bytes) to {}",
                        path.display(),
                        damage.line,
                        damage.reason,
                        records.len(),
                        bytes.len() - damage.offset,
                        aside.display()
                    ));
                }
                let kept: Vec<String> = records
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
        Ok((
            Self {
                path,
                file,
                events: None,
            },
            note,
        ))
    }

    /// Also writes every record, and the images given to [`Self::image`], as TensorBoard
    /// events in `RUN/tensorboard/` (a new file for this session; `resumed_at`: the first step
    /// a resumed session logs, from which an earlier file's records are superseded).
    pub fn with_tensorboard(mut self, run: &Path, resumed_at: Option<usize>) -> Result<Self> {
        self.events = Some(crate::tensorboard::EventWriter::create(run, resumed_at)?);
        Ok(self)
    }

    /// A PNG image (RGB, `width x height`) for TensorBoard at `step`; nothing without it.
    pub fn image(
        &mut self,
        step: usize,
        tag: &str,
        png: Vec<u8>,
        width: u32,
        height: u32,
    ) -> Result<()> {
        match &mut self.events {
            Some(e) => {
                e.image(step, tag, png, width, height)?;
                e.flush()
            }
            None => Ok(()),
        }
    }

    pub fn write(&mut self, record: &Record) -> Result<()> {
        let mut line = serde_json::to_string(record).expect("serialisable");
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|e| TrainError::io("append to", &self.path, e))?;
        if let Some(events) = &mut self.events {
            let (prefix, step) = match record {
                Record::Step(r) => ("train", r.step),
                Record::Validation(r) => ("validation", r.step),
            };
            let json = serde_json::to_value(record).expect("serialisable");
            events.scalars(step, &crate::tensorboard::scalars_of(prefix, &json))?;
            events.flush()?;
        }
        Ok(())
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Where a log stops being readable.
struct Damage {
    /// 1-based number of the first unreadable line.
    line: usize,
    /// Byte offset of that line.
    offset: usize,
    reason: String,
}

/// The records of a log up to its first unreadable line (a torn final line, from a crash
/// mid-write, is not damage), and where that line is.
fn parse_prefix(bytes: &[u8]) -> (Vec<Record>, Option<Damage>) {
    let mut records = Vec::new();
    let mut offset = 0;
    let lines: Vec<&[u8]> = bytes.split_inclusive(|&b| b == b'\n').collect();
    for (i, raw) in lines.iter().enumerate() {
        let start = offset;
        offset += raw.len();
        let text = match std::str::from_utf8(raw) {
            Ok(t) => t.trim(),
            Err(e) => {
                let reason = format!("not UTF-8: {e}");
                return (
                    records,
                    Some(Damage {
                        line: i + 1,
                        offset: start,
                        reason,
                    }),
                );
            }
        };
        if text.is_empty() {
            continue;
        }
        match serde_json::from_str::<Record>(text) {
            Ok(r) => records.push(r),
            Err(_) if i + 1 == lines.len() && !raw.ends_with(b"\n") => {} // torn final line
            Err(e) => {
                let reason = e.to_string();
                return (
                    records,
                    Some(Damage {
                        line: i + 1,
                        offset: start,
                        reason,
                    }),
                );
            }
        }
    }
    (records, None)
}

/// `dir/name`, or `dir/name-2`, `-3`, ... if taken.
fn free_name(dir: &Path, name: &str) -> PathBuf {
    let mut path = dir.join(name);
    let mut n = 1;
    while path.exists() {
        n += 1;
        path = dir.join(format!("{name}-{n}"));
    }
    path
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
