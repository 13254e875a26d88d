//! The snippets of a `monoba prepare` folder as plain data.
//!
//! A [`SnippetDataset`] holds the snippet list and, per frame, its file; [`SnippetDataset::get`]
//! returns decoded RGB8 frames and the intrinsics at the prepared size. Frames are decoded
//! once and kept when the whole set fits in the configured cache; larger sets (all of KITTI)
//! are decoded on every use, by the loader's worker threads.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use monoba_data::prepare::{read_snippets, MARKER_FILE};
use monoba_data::sources::read_intrinsics;

use crate::{Result, TrainError};

/// One decoded frame: `height x width` RGB8, row-major.
pub type Frame = Arc<Vec<u8>>;

/// One training sample: N frames in time order and the intrinsics at their size.
#[derive(Debug, Clone)]
pub struct SnippetItem {
    pub frames: Vec<Frame>,
    /// 3x3 row-major, pixel-centre convention (see `monoba_data::prepare::scale_intrinsics`).
    pub intrinsics: [f64; 9],
}

struct FrameSlot {
    path: PathBuf,
    cached: OnceLock<Frame>,
}

/// The snippets of one list (`train.txt` or `val.txt`) of a prepared folder.
pub struct SnippetDataset {
    root: PathBuf,
    width: u32,
    height: u32,
    snippet_frames: usize,
    frames: Vec<FrameSlot>,
    /// Frame indices of each snippet, and its sequence's intrinsics index.
    snippets: Vec<(Vec<usize>, usize)>,
    intrinsics: Vec<[f64; 9]>,
    cache: bool,
}

/// The size and snippet length a prepared folder was made with (from `prepare.json`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PreparedShape {
    pub width: u32,
    pub height: u32,
    pub snippet_frames: usize,
}

/// Reads `prepare.json` of a prepared folder.
pub fn prepared_shape(root: &Path) -> Result<PreparedShape> {
    let path = root.join(MARKER_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        TrainError::bad_input(
            &path,
            format!("not a `monoba prepare` output (no readable {MARKER_FILE}: {e})"),
        )
    })?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| TrainError::bad_input(&path, format!("corrupt: {e}")))?;
    let field = |name: &str| {
        v.pointer(&format!("/options/{name}"))
            .or_else(|| v.get(name))
            .and_then(|x| x.as_u64())
            .ok_or_else(|| TrainError::bad_input(&path, format!("has no `{name}`")))
    };
    let size = |name: &str| {
        let v = field(name)?;
        u32::try_from(v)
            .ok()
            .filter(|&v| v > 0)
            .ok_or_else(|| TrainError::bad_input(&path, format!("`{name}` = {v} is not a size")))
    };
    Ok(PreparedShape {
        width: size("width")?,
        height: size("height")?,
        snippet_frames: size("snippet_frames")? as usize,
    })
}

impl SnippetDataset {
    /// Opens `root/<list>` (e.g. `train.txt`). Every frame file and intrinsics file is checked
    /// to exist now, so a broken folder fails before training starts. `cache_mib` bounds the
    /// memory of decoded frames (the cache is off when the set is larger).
    pub fn open(root: &Path, list: &str, cache_mib: usize) -> Result<Self> {
        let shape = prepared_shape(root)?;
        let snippets = read_snippets(&root.join(list))?;
        if snippets.is_empty() {
            return Err(TrainError::bad_input(
                &root.join(list),
                match list {
                    "val.txt" => "holds no snippet: `prepare --val-percent` drew none from these frames",
                    _ => "holds no snippet (too few moving frames, or all of them drawn for validation?)",
                },
            ));
        }
        let mut frame_index: HashMap<(String, u32), usize> = HashMap::new();
        let mut seq_index: HashMap<String, usize> = HashMap::new();
        let mut frames = Vec::new();
        let mut intrinsics = Vec::new();
        let mut items = Vec::with_capacity(snippets.len());
        for s in &snippets {
            if s.frames.len() != shape.snippet_frames {
                return Err(TrainError::bad_input(
                    &root.join(list),
                    format!(
                        "snippet `{}` has {} frames, prepare.json says {}",
                        s.to_line(),
                        s.frames.len(),
                        shape.snippet_frames
                    ),
                ));
            }
            let seq = match seq_index.get(&s.sequence) {
                Some(i) => *i,
                None => {
                    let k_path = root.join(&s.sequence).join("intrinsics.txt");
                    let k = read_intrinsics(&k_path)?;
                    check_intrinsics(&k_path, &k, shape)?;
                    intrinsics.push(k);
                    seq_index.insert(s.sequence.clone(), intrinsics.len() - 1);
                    intrinsics.len() - 1
                }
            };
            let mut ids = Vec::with_capacity(s.frames.len());
            for f in &s.frames {
                let key = (s.sequence.clone(), *f);
                let i = match frame_index.get(&key) {
                    Some(i) => *i,
                    None => {
                        let path = find_frame(&root.join(&s.sequence), *f)?;
                        frames.push(FrameSlot {
                            path,
                            cached: OnceLock::new(),
                        });
                        frame_index.insert(key, frames.len() - 1);
                        frames.len() - 1
                    }
                };
                ids.push(i);
            }
            items.push((ids, seq));
        }
        let bytes = frames.len() as u64 * shape.width as u64 * shape.height as u64 * 3;
        Ok(Self {
            root: root.to_path_buf(),
            width: shape.width,
            height: shape.height,
            snippet_frames: shape.snippet_frames,
            frames,
            snippets: items,
            intrinsics,
            cache: bytes <= cache_mib as u64 * 1024 * 1024,
        })
    }

    pub fn len(&self) -> usize {
        self.snippets.len()
    }

    pub fn is_empty(&self) -> bool {
        self.snippets.is_empty()
    }

    /// `(width, height)` of every frame.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    pub fn snippet_frames(&self) -> usize {
        self.snippet_frames
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Whether decoded frames are kept in memory.
    pub fn caches_frames(&self) -> bool {
        self.cache
    }

    /// Snippet `index`, decoded (from the cache when it holds the frame).
    pub fn get(&self, index: usize) -> Result<SnippetItem> {
        let (ids, seq) = &self.snippets[index];
        let frames = ids
            .iter()
            .map(|i| self.frame(*i))
            .collect::<Result<Vec<_>>>()?;
        Ok(SnippetItem {
            frames,
            intrinsics: self.intrinsics[*seq],
        })
    }

    fn frame(&self, i: usize) -> Result<Frame> {
        let slot = &self.frames[i];
        if let Some(f) = slot.cached.get() {
            return Ok(f.clone());
        }
        let frame = Arc::new(decode_rgb(&slot.path, self.width, self.height)?);
        if self.cache {
            let _ = slot.cached.set(frame.clone());
        }
        Ok(frame)
    }
}

/// Rejects intrinsics no camera of this size has: focal lengths outside
/// `[1e-3, 1e6]` pixels (K would be near-singular or project everything off the image).
fn check_intrinsics(path: &Path, k: &[f64; 9], shape: PreparedShape) -> Result<()> {
    let ok = |f: f64| (1e-3..=1e6).contains(&f);
    if !(ok(k[0]) && ok(k[4])) || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(TrainError::bad_input(
            path,
            format!(
                "implausible intrinsics for {}x{} frames: fx = {}, fy = {}, last row {:?} \
                 (expected focal lengths of 1e-3..1e6 px and a last row 0 0 1)",
                shape.width,
                shape.height,
                k[0],
                k[4],
                &k[6..]
            ),
        ));
    }
    Ok(())
}

/// The frame file `<id>.png` or `<id>.jpg` of a prepared sequence folder.
fn find_frame(dir: &Path, id: u32) -> Result<PathBuf> {
    for ext in ["png", "jpg"] {
        let p = dir.join(format!("{id:010}.{ext}"));
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(TrainError::bad_input(
        &dir.join(format!("{id:010}.png")),
        "frame listed by the snippet list is missing",
    ))
}

/// Decodes an image file to RGB8 and checks its size.
pub fn decode_rgb(path: &Path, width: u32, height: u32) -> Result<Vec<u8>> {
    let img = monoba_data::image_file::open_image(path)
        .map_err(|e| TrainError::bad_input(path, format!("cannot decode image: {e}")))?
        .to_rgb8();
    if (img.width(), img.height()) != (width, height) {
        return Err(TrainError::bad_input(
            path,
            format!(
                "{}x{} image in a folder prepared at {width}x{height}",
                img.width(),
                img.height()
            ),
        ));
    }
    Ok(img.into_raw())
}
