//! `monoba prepare`: sequences → N-frame training snippets at the training resolution.
//!
//! Output layout:
//!
//! ```text
//! OUT/<sequence>/0000000000.png ...   frames resized to width x height (RGB8)
//! OUT/<sequence>/intrinsics.txt       3x3 row-major intrinsics at that size
//! OUT/train.txt, OUT/val.txt          one snippet a line: `<sequence> <id_0> ... <id_N-1>`
//! OUT/prepare.json                    the options and counts (marks the folder as ours)
//! ```
//!
//! Static frames are removed before snippets are formed, as SfMLearner does: a snippet is N
//! frames that are consecutive among the kept frames of one sequence. Drives of the test
//! scenes, or named by an excluded split, are skipped entirely.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use image::imageops::FilterType;
use monoba_kitti::splits::{StaticFrames, TestScenes};
use rayon::prelude::*;
use serde::Serialize;

use crate::sources::{Frame, Sequence};
use crate::{DataError, Result};

/// The file that marks a folder as a `monoba prepare` output.
pub const MARKER_FILE: &str = "prepare.json";
/// Written first into a new output folder and removed once [`MARKER_FILE`] is: the folder of a
/// `prepare` that stopped half-way (an unreadable frame, a full disk, a kill) is still known
/// as ours, so `--force` may replace it.
pub const PARTIAL_MARKER: &str = ".prepare-partial";

/// How static frames are found, in order of preference.
#[derive(Debug, Clone, Default)]
pub struct StaticRule {
    /// SfMLearner's `static_frames.txt` (KITTI drives only).
    pub list: Option<StaticFrames>,
    /// With oxts and no list: a frame is static below this ground speed, m/s. Default 0.5 m/s,
    /// our choice: below walking pace the camera baseline between 10 Hz frames is < 5 cm.
    pub min_speed_mps: f64,
    /// With neither: a frame is static when the mean absolute grey-level change (0..1) from the
    /// previous kept frame, measured on 1/8 thumbnails of the frame at
    /// [`crate::sources::CHANGE_ANALYSIS_SIZE`] whatever the training size, is below this.
    /// Default [`DEFAULT_MIN_IMAGE_CHANGE`].
    pub min_image_change: f64,
}

/// The default static-frame threshold of the image-change rule, our choice: a third of KITTI's
/// median change from one frame to the next at the analysis size
/// ([`crate::sources::KITTI_FRAME_CHANGE`]), so a moving car stays above it, while a still
/// camera's frames (sensor noise averaged over the thumbnails' 8x8 blocks) fall below it
/// (experiments/2026-12-18-video-prepare.md).
pub const DEFAULT_MIN_IMAGE_CHANGE: f64 = 0.003;

/// Options of [`prepare`]. Defaults: 416x128 (the paper's), 3-frame snippets, 10 % val.
#[derive(Debug, Clone)]
pub struct PrepareConfig {
    pub width: u32,
    pub height: u32,
    /// Frames per snippet, N ≥ 2 (the paper uses 3).
    pub snippet_frames: usize,
    pub static_rule: StaticRule,
    /// SfMLearner's `test_scenes_eigen.txt`: drives never used for training.
    pub test_scenes: Option<TestScenes>,
    /// Further drive folders to exclude (e.g. every drive named by a test split).
    pub excluded_drives: HashSet<String>,
    /// Percentage of snippets for validation, chosen by a seeded hash of the snippet.
    pub val_percent: u32,
    pub seed: u64,
    /// Write JPEG (quality 95) instead of PNG: 5x smaller, lossy.
    pub jpeg: bool,
    /// Replace an earlier `monoba prepare` output in the folder.
    pub force: bool,
}

impl Default for PrepareConfig {
    fn default() -> Self {
        Self {
            width: 416,
            height: 128,
            snippet_frames: 3,
            static_rule: StaticRule {
                list: None,
                min_speed_mps: 0.5,
                min_image_change: DEFAULT_MIN_IMAGE_CHANGE,
            },
            test_scenes: None,
            excluded_drives: HashSet::new(),
            val_percent: 10,
            seed: 0,
            jpeg: false,
            force: false,
        }
    }
}

impl PrepareConfig {
    /// Checks every option once, before any work.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: String, reason: &str| {
            Err(DataError::BadOption {
                name,
                value,
                reason: reason.to_string(),
            })
        };
        if !(16..=4096).contains(&self.width) {
            return bad("width", self.width.to_string(), "must be in 16..=4096");
        }
        if !(16..=4096).contains(&self.height) {
            return bad("height", self.height.to_string(), "must be in 16..=4096");
        }
        if !(2..=16).contains(&self.snippet_frames) {
            return bad(
                "snippet frames",
                self.snippet_frames.to_string(),
                "must be in 2..=16",
            );
        }
        if self.val_percent > 50 {
            return bad(
                "val percent",
                self.val_percent.to_string(),
                "must be at most 50",
            );
        }
        let r = &self.static_rule;
        if !(r.min_speed_mps.is_finite() && r.min_speed_mps >= 0.0) {
            return bad(
                "min speed",
                r.min_speed_mps.to_string(),
                "must be a non-negative number",
            );
        }
        if !(r.min_image_change.is_finite() && (0.0..1.0).contains(&r.min_image_change)) {
            return bad(
                "min image change",
                r.min_image_change.to_string(),
                "must be in [0, 1)",
            );
        }
        Ok(())
    }
}

/// A training item: N frame ids of one sequence, plain data.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize)]
pub struct Snippet {
    pub sequence: String,
    pub frames: Vec<u32>,
}

impl Snippet {
    pub fn to_line(&self) -> String {
        let ids: Vec<String> = self.frames.iter().map(|f| format!("{f:010}")).collect();
        format!("{} {}", self.sequence, ids.join(" "))
    }
}

/// Reads `train.txt` / `val.txt`.
pub fn read_snippets(path: &Path) -> Result<Vec<Snippet>> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io("read", path, e))?;
    parse_snippets(path, &text)
}

/// [`read_snippets`] of `text`, the contents of `path` (named in errors).
pub fn parse_snippets(path: &Path, text: &str) -> Result<Vec<Snippet>> {
    monoba_kitti::without_bom(text)
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let mut tokens = l.split_whitespace();
            let sequence = tokens.next().unwrap_or_default().to_string();
            let frames = tokens
                .map(|t| t.parse::<u32>())
                .collect::<std::result::Result<Vec<_>, _>>()
                .ok()
                .filter(|f| f.len() >= 2)
                .ok_or_else(|| DataError::BadInput {
                    path: path.to_path_buf(),
                    message: format!(
                        "line {}: expected `<sequence> <frame> <frame> ...`, found `{l}`",
                        i + 1
                    ),
                })?;
            Ok(Snippet { sequence, frames })
        })
        .collect()
}

/// Intrinsics for an image resized from `from` to `to` (width, height).
///
/// Convention: pixel centres at integer coordinates (0-based, OpenCV), so a resize by `s` maps
/// `x ↦ (x + 0.5) s − 0.5`: `fx' = s fx`, `cx' = s (cx + 0.5) − 0.5`, and the same for y.
pub fn scale_intrinsics(k: &[f64; 9], from: (u32, u32), to: (u32, u32)) -> [f64; 9] {
    let sx = to.0 as f64 / from.0 as f64;
    let sy = to.1 as f64 / from.1 as f64;
    let mut out = *k;
    out[0] *= sx;
    out[1] *= sx;
    out[2] = sx * (k[2] + 0.5) - 0.5;
    out[3] *= sy;
    out[4] *= sy;
    out[5] = sy * (k[5] + 0.5) - 0.5;
    out
}

/// What [`prepare`] did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PrepareSummary {
    pub sequences: usize,
    pub excluded_sequences: Vec<String>,
    pub frames_written: usize,
    pub static_frames_removed: usize,
    pub train_snippets: usize,
    pub val_snippets: usize,
    /// Frames missing mid-sequence (`<sequence>: frames 41-44 missing`); no snippet spans one.
    pub gaps: Vec<String>,
    pub seconds: f64,
}

/// The runs of consecutive frame ids in `frames` (index ranges), and one line per gap between
/// them. A frame folder's ids are its names' order, so it has no gaps by construction.
fn consecutive_runs(name: &str, frames: &[Frame]) -> (Vec<std::ops::Range<usize>>, Vec<String>) {
    let mut runs = Vec::new();
    let mut gaps = Vec::new();
    let mut start = 0;
    for i in 1..=frames.len() {
        if i == frames.len() || frames[i].id != frames[i - 1].id + 1 {
            runs.push(start..i);
            if i < frames.len() {
                let (a, b) = (frames[i - 1].id + 1, frames[i].id - 1);
                gaps.push(if a == b {
                    format!("{name}: frame {a} missing")
                } else {
                    format!("{name}: frames {a}-{b} missing")
                });
            }
            start = i;
        }
    }
    (runs, gaps)
}

/// The lock of one `prepare` writing `out`: a file beside it (`.<name>.prepare-lock`, since
/// `--force` clears `out` itself), held for the whole write and removed after.
struct OutputLock {
    path: PathBuf,
    _file: std::fs::File,
}

impl OutputLock {
    fn take(out: &Path) -> Result<Self> {
        let name = out.file_name().unwrap_or_default().to_string_lossy();
        let path = out.with_file_name(format!(".{name}.prepare-lock"));
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| DataError::io("create", parent, e))?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|e| DataError::io("open", &path, e))?;
        match file.try_lock() {
            Ok(()) => Ok(Self { path, _file: file }),
            Err(std::fs::TryLockError::WouldBlock) => Err(DataError::BadInput {
                path: out.to_path_buf(),
                message: format!(
                    "another `monoba prepare` is writing this folder (it holds {}); wait for \
                     it to end (nothing was changed)",
                    path.display()
                ),
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(DataError::io("lock", &path, e)),
        }
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn check_output(out: &Path, force: bool) -> Result<()> {
    if out.exists() {
        let non_empty = std::fs::read_dir(out)
            .map_err(|e| DataError::io("read", out, e))?
            .next()
            .is_some();
        if non_empty {
            if !out.join(MARKER_FILE).is_file() && !out.join(PARTIAL_MARKER).is_file() {
                return Err(DataError::NotPrepareOutput {
                    path: out.to_path_buf(),
                });
            }
            if !force {
                return Err(DataError::OutputNotEmpty {
                    path: out.to_path_buf(),
                });
            }
            std::fs::remove_dir_all(out).map_err(|e| DataError::io("clear", out, e))?;
        }
    }
    std::fs::create_dir_all(out).map_err(|e| DataError::io("create", out, e))?;
    let partial = out.join(PARTIAL_MARKER);
    std::fs::write(&partial, "monoba prepare is writing this folder\n")
        .map_err(|e| DataError::io("write", &partial, e))
}

/// 64-bit FNV-1a, for a seeded, platform-independent val assignment.
fn fnv1a(bytes: &[u8], seed: u64) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64 ^ seed;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Grey thumbnail at 1/8 size (for the image-change static rule).
/// Rows a frame is resized to before the top `h` are kept, for a sequence keeping the top
/// `keep_top` of each frame (SfMLearner's Cityscapes: 128 / 0.75 → 171).
fn full_height(h: u32, keep_top: f64) -> u32 {
    if keep_top >= 1.0 {
        h
    } else {
        (h as f64 / keep_top).round() as u32
    }
}

pub(crate) fn thumbnail(img: &image::RgbImage) -> Vec<f32> {
    let small = image::imageops::resize(
        img,
        (img.width() / 8).max(1),
        (img.height() / 8).max(1),
        FilterType::Triangle,
    );
    small
        .pixels()
        .map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / (3.0 * 255.0))
        .collect()
}

struct Written {
    /// Only when the image-change rule decides this sequence's static frames.
    thumb: Option<Vec<f32>>,
    path: PathBuf,
}

/// Which rule finds the static frames of one sequence (see [`StaticRule`]).
enum StaticBy<'a> {
    List(&'a StaticFrames, &'a str),
    Speed,
    ImageChange,
}

/// Prepares `sequences` into `out`; `on_frame` is called once per frame written.
pub fn prepare(
    sequences: &[Sequence],
    config: &PrepareConfig,
    out: &Path,
    on_frame: &(dyn Fn() + Sync),
) -> Result<PrepareSummary> {
    config.validate()?;
    let start = Instant::now();
    let mut summary = PrepareSummary::default();
    let (kept, excluded): (Vec<&Sequence>, Vec<&Sequence>) = sequences.iter().partition(|s| {
        s.drive.as_deref().is_none_or(|d| {
            !config.excluded_drives.contains(d)
                && !config.test_scenes.as_ref().is_some_and(|t| t.contains(d))
        })
    });
    summary.excluded_sequences = excluded.iter().map(|s| s.name.clone()).collect();
    if kept.is_empty() {
        return Err(DataError::NoSnippets(format!(
            "all {} sequences are excluded (test scenes or excluded splits)",
            sequences.len()
        )));
    }
    let _lock = OutputLock::take(out)?;
    check_output(out, config.force)?;
    let (w, h) = (config.width, config.height);
    let ext = if config.jpeg { "jpg" } else { "png" };
    let mut train = Vec::new();
    let mut val = Vec::new();
    for seq in kept {
        let dir = out.join(&seq.name);
        std::fs::create_dir_all(&dir).map_err(|e| DataError::io("create", &dir, e))?;
        // Cut from the bottom, so the resized frame's intrinsics hold for the crop.
        let k = scale_intrinsics(
            &seq.intrinsics,
            (seq.width, seq.height),
            (w, full_height(h, seq.keep_top)),
        );
        let k_text: Vec<String> = k.iter().map(|v| format!("{v:.9e}")).collect();
        let k_path = dir.join("intrinsics.txt");
        std::fs::write(&k_path, k_text.join(" ") + "\n")
            .map_err(|e| DataError::io("write", &k_path, e))?;
        let rule = &config.static_rule;
        let static_by = match (&rule.list, &seq.drive) {
            (Some(list), Some(drive)) => StaticBy::List(list, drive),
            _ if !seq.frames.is_empty() && seq.frames.iter().all(|f| f.speed_mps.is_some()) => {
                StaticBy::Speed
            }
            _ => StaticBy::ImageChange,
        };
        let keep_thumbnails = matches!(static_by, StaticBy::ImageChange);
        // Decode, resize and write every frame in parallel; keep a thumbnail when the
        // image-change rule needs one.
        let written: Vec<Written> = seq
            .frames
            .par_iter()
            .map(|f| {
                let img = crate::image_file::open_image(&f.image)
                    .map_err(|e| DataError::Image {
                        path: f.image.clone(),
                        message: e.to_string(),
                    })?
                    .to_rgb8();
                if (img.width(), img.height()) != (seq.width, seq.height) {
                    return Err(DataError::BadInput {
                        path: f.image.clone(),
                        message: format!(
                            "{}x{} image in a sequence calibrated for {}x{}",
                            img.width(),
                            img.height(),
                            seq.width,
                            seq.height
                        ),
                    });
                }
                let img = match &seq.distortion {
                    Some(d) => crate::calibration::undistort(&img, &seq.intrinsics, d),
                    None => img,
                };
                let full_h = full_height(h, seq.keep_top);
                let resized = if (img.width(), img.height()) == (w, full_h) {
                    img
                } else {
                    image::imageops::resize(&img, w, full_h, FilterType::Triangle)
                };
                let resized = if full_h == h {
                    resized
                } else {
                    image::imageops::crop_imm(&resized, 0, 0, w, h).to_image()
                };
                let path = dir.join(format!("{:010}.{ext}", f.id));
                // Encoded in memory, then written in one call whose every error is seen (a
                // buffered encoder's last flush, where a full disk shows, can pass unseen).
                let mut bytes = Vec::new();
                let encoded = if config.jpeg {
                    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 95)
                        .encode_image(&resized)
                } else {
                    resized.write_to(
                        &mut std::io::Cursor::new(&mut bytes),
                        image::ImageFormat::Png,
                    )
                };
                let saved = encoded
                    .map_err(|e| e.to_string())
                    .and_then(|()| std::fs::write(&path, &bytes).map_err(|e| e.to_string()));
                if let Err(message) = saved {
                    // No half frame is left under its name (the folder stays marked partial).
                    let _ = std::fs::remove_file(&path);
                    return Err(DataError::Write {
                        path: path.clone(),
                        message,
                    });
                }
                on_frame();
                Ok(Written {
                    thumb: keep_thumbnails.then(|| {
                        let (aw, ah) = crate::sources::CHANGE_ANALYSIS_SIZE;
                        thumbnail(&image::imageops::resize(
                            &resized,
                            aw,
                            ah,
                            FilterType::Triangle,
                        ))
                    }),
                    path,
                })
            })
            .collect::<Result<_>>()?;
        // Static frames, by the most reliable rule available for this sequence.
        let mut keep = vec![true; seq.frames.len()];
        match static_by {
            StaticBy::List(list, drive) => {
                for (i, f) in seq.frames.iter().enumerate() {
                    keep[i] = !list.contains(drive, f.id);
                }
            }
            StaticBy::Speed => {
                for (i, f) in seq.frames.iter().enumerate() {
                    keep[i] = f.speed_mps.unwrap_or(0.0) >= rule.min_speed_mps;
                }
            }
            StaticBy::ImageChange => {
                let thumbs: Vec<&[f32]> = written
                    .iter()
                    .map(|w| w.thumb.as_deref().expect("thumbnails kept for this rule"))
                    .collect();
                let mut last: Option<usize> = None;
                for i in 0..thumbs.len() {
                    if let Some(j) = last {
                        let (a, b) = (thumbs[i], thumbs[j]);
                        let change = a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f32>()
                            / a.len() as f32;
                        keep[i] = change as f64 >= rule.min_image_change;
                    }
                    if keep[i] {
                        last = Some(i);
                    }
                }
            }
        }
        for (i, wr) in written.iter().enumerate() {
            if keep[i] {
                summary.frames_written += 1;
            } else {
                std::fs::remove_file(&wr.path).map_err(|e| DataError::io("remove", &wr.path, e))?;
                summary.static_frames_removed += 1;
            }
        }
        // Snippets span removed static frames (the camera stood still) but never a frame
        // missing from the source, where the motion between neighbours is unknown.
        let (runs, gaps) = consecutive_runs(&seq.name, &seq.frames);
        summary.gaps.extend(gaps);
        for run in runs {
            let ids: Vec<u32> = seq.frames[run.clone()]
                .iter()
                .zip(&keep[run])
                .filter(|(_, k)| **k)
                .map(|(f, _)| f.id)
                .collect();
            for window in ids.windows(config.snippet_frames) {
                let snippet = Snippet {
                    sequence: seq.name.clone(),
                    frames: window.to_vec(),
                };
                let line = snippet.to_line();
                if fnv1a(line.as_bytes(), config.seed) % 100 < config.val_percent as u64 {
                    val.push(line);
                } else {
                    train.push(line);
                }
            }
        }
        summary.sequences += 1;
    }
    if train.is_empty() {
        return Err(DataError::NoSnippets(format!(
            "{} frames kept but no {}-frame snippet left for training",
            summary.frames_written, config.snippet_frames
        )));
    }
    summary.train_snippets = train.len();
    summary.val_snippets = val.len();
    for (name, lines) in [("train.txt", &train), ("val.txt", &val)] {
        let p = out.join(name);
        let mut text = lines.join("\n");
        text.push('\n');
        std::fs::write(&p, text).map_err(|e| DataError::io("write", &p, e))?;
    }
    summary.seconds = start.elapsed().as_secs_f64();
    let marker = serde_json::json!({
        "tool": "monoba prepare",
        "width": w,
        "height": h,
        "snippet_frames": config.snippet_frames,
        "val_percent": config.val_percent,
        "seed": config.seed,
        "image_format": ext,
        "summary": summary,
    });
    let p = out.join(MARKER_FILE);
    std::fs::write(
        &p,
        serde_json::to_string_pretty(&marker).expect("serialisable"),
    )
    .map_err(|e| DataError::io("write", &p, e))?;
    let partial = out.join(PARTIAL_MARKER);
    std::fs::remove_file(&partial).map_err(|e| DataError::io("remove", &partial, e))?;
    Ok(summary)
}
