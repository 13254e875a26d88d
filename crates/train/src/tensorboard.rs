//! TensorBoard event files of a run (`RUN/tensorboard/events.out.tfevents.*`): the run log's
//! numbers as scalars and the validation samples as images, for `tensorboard --logdir RUN`.
//!
//! The format is TensorFlow's: a file of TFRecords (`u64` length, its masked CRC-32C, the
//! data, the data's masked CRC-32C; `tensorflow/core/lib/io/record_writer.cc`), each an `Event`
//! protobuf (`tensorflow/core/util/event.proto`, `framework/summary.proto`). Only the messages
//! written here are declared, with prost (as `monoba_core::onnx` declares ONNX's); every tag is
//! those files' field number. The one Rust crate for it, `tensorboard-rs`, is no longer kept
//! (its repository says so) and brings protobuf 2 with it; the CRC-32C is the `crc32c`
//! crate's.
//!
//! A resumed run opens a new file that starts with `SessionLog.START` at its first step: on
//! reading, TensorBoard drops what an earlier file logged from that step on (the interrupted
//! session's steps after its last checkpoint), so each step keeps one value.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use prost::Message;

use crate::{Result, TrainError};

/// The run folder's subfolder of event files.
pub const FOLDER: &str = "tensorboard";

/// `Event.file_version` of the current format (`tensorflow/core/util/events_writer.cc`).
const FILE_VERSION: &str = "brain.Event:2";

/// `SessionLog.SessionStatus.START`.
const SESSION_START: i32 = 1;

#[derive(Clone, PartialEq, prost::Message)]
struct Event {
    #[prost(double, tag = "1")]
    wall_time: f64,
    #[prost(int64, tag = "2")]
    step: i64,
    #[prost(string, optional, tag = "3")]
    file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    summary: Option<Summary>,
    #[prost(message, optional, tag = "7")]
    session_log: Option<SessionLog>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct SessionLog {
    #[prost(int32, tag = "1")]
    status: i32,
}

#[derive(Clone, PartialEq, prost::Message)]
struct Summary {
    #[prost(message, repeated, tag = "1")]
    value: Vec<Value>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct Value {
    #[prost(string, tag = "1")]
    tag: String,
    #[prost(float, optional, tag = "2")]
    simple_value: Option<f32>,
    #[prost(message, optional, tag = "4")]
    image: Option<Image>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct Image {
    #[prost(int32, tag = "1")]
    height: i32,
    #[prost(int32, tag = "2")]
    width: i32,
    /// 3: RGB.
    #[prost(int32, tag = "3")]
    colorspace: i32,
    #[prost(bytes = "vec", tag = "4")]
    encoded_image_string: Vec<u8>,
}

/// TFRecord's masked CRC-32C (`tensorflow/core/lib/hash/crc32c.h`, `Mask`): a CRC of data
/// that holds CRCs is rotated and offset so that it is not itself a CRC of them.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// `data` framed as one TFRecord.
pub fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

/// The records of a TFRecord file's bytes, each checked against its CRCs (for tests and for
/// reading a run's events back).
pub fn read_records(bytes: &[u8]) -> std::result::Result<Vec<Vec<u8>>, String> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let header = bytes
            .get(at..at + 12)
            .ok_or_else(|| format!("record at byte {at}: header cut short"))?;
        let (len, crc) = header.split_at(8);
        if masked_crc32c(len).to_le_bytes() != crc {
            return Err(format!(
                "record at byte {at}: the length's CRC does not match"
            ));
        }
        let n = u64::from_le_bytes(len.try_into().expect("8 bytes")) as usize;
        let data = bytes
            .get(at + 12..at + 12 + n)
            .ok_or_else(|| format!("record at byte {at}: {n} bytes of data cut short"))?;
        let crc = bytes
            .get(at + 12 + n..at + 16 + n)
            .ok_or_else(|| format!("record at byte {at}: the data's CRC is cut short"))?;
        if masked_crc32c(data).to_le_bytes() != crc {
            return Err(format!(
                "record at byte {at}: the data's CRC does not match"
            ));
        }
        out.push(data.to_vec());
        at += 16 + n;
    }
    Ok(out)
}

/// One run session's event file.
pub struct EventWriter {
    path: PathBuf,
    file: BufWriter<File>,
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl EventWriter {
    /// Starts a new event file in `RUN/tensorboard/`. `resumed_at`: the first step this
    /// session logs, when it continues a run (see the module docs).
    pub fn create(run: &Path, resumed_at: Option<usize>) -> Result<Self> {
        let dir = run.join(FOLDER);
        std::fs::create_dir_all(&dir).map_err(|e| TrainError::io("create", &dir, e))?;
        let wall = now();
        let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "monoba".to_string());
        // TensorBoard reads a folder's files in name order: the time, then the process, keep
        // a later session's file after an earlier one's.
        let name = format!(
            "events.out.tfevents.{:010}.{host}.{}.{}",
            wall as u64,
            std::process::id(),
            resumed_at.unwrap_or(0)
        );
        let path = dir.join(name);
        let file = File::create(&path).map_err(|e| TrainError::io("create", &path, e))?;
        let mut w = Self {
            path,
            file: BufWriter::new(file),
        };
        w.write(Event {
            wall_time: wall,
            step: 0,
            file_version: Some(FILE_VERSION.to_string()),
            ..Event::default()
        })?;
        if let Some(step) = resumed_at {
            w.write(Event {
                wall_time: wall,
                step: step as i64,
                session_log: Some(SessionLog {
                    status: SESSION_START,
                }),
                ..Event::default()
            })?;
        }
        w.flush()?;
        Ok(w)
    }

    fn write(&mut self, event: Event) -> Result<()> {
        self.file
            .write_all(&record(&event.encode_to_vec()))
            .map_err(|e| TrainError::io("append to", &self.path, e))
    }

    /// Scalars `(tag, value)` at `step`, in one event.
    pub fn scalars(&mut self, step: usize, values: &[(String, f64)]) -> Result<()> {
        let value = values
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|(tag, v)| Value {
                tag: tag.clone(),
                simple_value: Some(*v as f32),
                image: None,
            })
            .collect();
        self.write(Event {
            wall_time: now(),
            step: step as i64,
            summary: Some(Summary { value }),
            ..Event::default()
        })
    }

    /// A PNG image (`png`, `width x height`, RGB) under `tag` at `step`.
    pub fn image(
        &mut self,
        step: usize,
        tag: &str,
        png: Vec<u8>,
        width: u32,
        height: u32,
    ) -> Result<()> {
        self.write(Event {
            wall_time: now(),
            step: step as i64,
            summary: Some(Summary {
                value: vec![Value {
                    tag: tag.to_string(),
                    simple_value: None,
                    image: Some(Image {
                        height: height as i32,
                        width: width as i32,
                        colorspace: 3,
                        encoded_image_string: png,
                    }),
                }],
            }),
            ..Event::default()
        })
    }

    /// Pushes what is written to the file (each log record ends with it, so a crash loses no
    /// more than the run log does).
    pub fn flush(&mut self) -> Result<()> {
        self.file
            .flush()
            .map_err(|e| TrainError::io("append to", &self.path, e))
    }
}

/// The scalars of a run-log record's JSON: every number, nested ones by their path, under
/// `prefix/` (`train/loss`, `validation/metrics/abs_rel`), and abs_rel by depth range as
/// `prefix/abs_rel_by_depth/<min>-<max> m`; the step itself left out.
pub fn scalars_of(prefix: &str, json: &serde_json::Value) -> Vec<(String, f64)> {
    fn walk(at: &str, v: &serde_json::Value, out: &mut Vec<(String, f64)>) {
        match v {
            serde_json::Value::Number(n) => {
                if let Some(x) = n.as_f64() {
                    out.push((at.to_string(), x));
                }
            }
            serde_json::Value::Object(o) => {
                for (k, v) in o {
                    if k == "step" || k == "kind" {
                        continue;
                    }
                    walk(&format!("{at}/{k}"), v, out);
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(prefix, json, &mut out);
    // The by-range list (`by_range`, an array) is tagged by its ranges, not its indices.
    for r in json["by_range"].as_array().into_iter().flatten() {
        if let (Some(min), Some(max), Some(v)) =
            (r["min"].as_f64(), r["max"].as_f64(), r["abs_rel"].as_f64())
        {
            out.push((format!("{prefix}/abs_rel_by_depth/{min}-{max} m"), v));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_and_its_mask_are_tensorflows() {
        // CRC-32C check value of "123456789" (RFC 3720, B.4): 0xE3069283.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        // TensorFlow's Mask, ((crc >> 15) | (crc << 17)) + 0xa282ead8, worked by hand.
        assert_eq!(masked_crc32c(b"123456789"), 0xC78A_B0E5);
    }

    #[test]
    fn records_read_back_and_a_flipped_bit_is_caught() {
        let mut bytes = record(b"first");
        bytes.extend(record(b""));
        bytes.extend(record(&[7u8; 300]));
        let back = read_records(&bytes).unwrap();
        assert_eq!(back, vec![b"first".to_vec(), vec![], vec![7u8; 300]]);
        let mut bad = bytes.clone();
        bad[14] ^= 1;
        assert!(read_records(&bad).unwrap_err().contains("data's CRC"));
        assert!(read_records(&bytes[..bytes.len() - 1]).is_err());
    }

    #[test]
    fn a_run_session_writes_its_version_scalars_images_and_a_restart() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(dir.path(), Some(7)).unwrap();
        w.scalars(
            7,
            &[("train/loss".into(), 0.5), ("train/nan".into(), f64::NAN)],
        )
        .unwrap();
        w.image(7, "validation/sample", vec![1, 2, 3], 4, 2)
            .unwrap();
        w.flush().unwrap();
        let files: Vec<_> = std::fs::read_dir(dir.path().join(FOLDER))
            .unwrap()
            .collect();
        assert_eq!(files.len(), 1);
        let bytes = std::fs::read(files[0].as_ref().unwrap().path()).unwrap();
        let events: Vec<Event> = read_records(&bytes)
            .unwrap()
            .iter()
            .map(|r| Event::decode(r.as_slice()).unwrap())
            .collect();
        assert_eq!(events.len(), 4);
        assert_eq!(events[0].file_version.as_deref(), Some(FILE_VERSION));
        assert_eq!(
            (
                events[1].step,
                events[1].session_log.as_ref().unwrap().status
            ),
            (7, 1)
        );
        let scalars = &events[2].summary.as_ref().unwrap().value;
        assert_eq!(scalars.len(), 1, "a non-finite value is left out");
        assert_eq!(
            (scalars[0].tag.as_str(), scalars[0].simple_value),
            ("train/loss", Some(0.5))
        );
        let image = events[3].summary.as_ref().unwrap().value[0]
            .image
            .clone()
            .unwrap();
        assert_eq!(
            (image.width, image.height, image.encoded_image_string),
            (4, 2, vec![1, 2, 3])
        );
    }

    #[test]
    fn a_records_numbers_become_scalars_by_their_path() {
        let v = serde_json::json!({"step": 3, "kind": "validation", "val_loss": 0.25,
            "metrics": {"abs_rel": 0.1, "a1": 0.9}, "images": 4, "note": "x",
            "by_range": [{"min": 5.0, "max": 10.0, "abs_rel": 0.2, "share": 0.5},
                         {"min": 10.0, "max": 20.0, "abs_rel": null, "share": 0.0}]});
        let mut s = scalars_of("validation", &v);
        s.sort_by(|a, b| a.0.cmp(&b.0));
        assert_eq!(
            s,
            vec![
                ("validation/abs_rel_by_depth/5-10 m".to_string(), 0.2),
                ("validation/images".to_string(), 4.0),
                ("validation/metrics/a1".to_string(), 0.9),
                ("validation/metrics/abs_rel".to_string(), 0.1),
                ("validation/val_loss".to_string(), 0.25),
            ]
        );
    }
}
