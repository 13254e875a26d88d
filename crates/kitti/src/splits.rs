//! Split lists in the two grammars in use, static frames and test scenes.
//!
//! - monodepth2: `2011_09_26/2011_09_26_drive_0002_sync 0000000069 l` (frame zero-padded or not,
//!   side `l` = camera 2, `r` = camera 3).
//! - SfMLearner: `2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png`.
//! - `static_frames.txt` (SfMLearner): `2011_09_26 2011_09_26_drive_0009_sync 0000000386`.
//! - `test_scenes_eigen.txt` (SfMLearner): `2011_09_26_drive_0117`.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use crate::layout::Drive;
use crate::{KittiError, Result};

/// Which colour camera a split line means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// `l`: camera 2 (`image_02`).
    Left,
    /// `r`: camera 3 (`image_03`).
    Right,
}

impl Side {
    /// KITTI camera index: 2 for left, 3 for right.
    pub fn camera(self) -> usize {
        match self {
            Side::Left => 2,
            Side::Right => 3,
        }
    }

    /// The monodepth2 letter.
    pub fn letter(self) -> char {
        match self {
            Side::Left => 'l',
            Side::Right => 'r',
        }
    }
}

/// One frame of a split list.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SplitEntry {
    /// `2011_09_26`.
    pub date: String,
    /// `2011_09_26_drive_0002_sync`.
    pub drive: String,
    pub frame: u32,
    pub side: Side,
}

impl SplitEntry {
    /// The drive this frame belongs to, under a KITTI raw root.
    pub fn drive_in(&self, root: &Path) -> Drive {
        Drive::new(root, &self.date, &self.drive)
    }

    /// The line in the monodepth2 grammar, frame zero-padded as in `splits/eigen`.
    pub fn to_monodepth2_line(&self) -> String {
        format!(
            "{}/{} {:010} {}",
            self.date,
            self.drive,
            self.frame,
            self.side.letter()
        )
    }
}

/// A split list with the file it came from.
#[derive(Debug, Clone)]
pub struct SplitList {
    pub path: PathBuf,
    pub entries: Vec<SplitEntry>,
}

impl SplitList {
    /// Reads a split file in either grammar (detected per line).
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| KittiError::io(path, e))?;
        Self::parse(path, &text)
    }

    /// Parses `text`, the contents of `path`.
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let text = crate::without_bom(text);
        let entries = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| {
                parse_split_line(l.trim()).map_err(|message| KittiError::BadLine {
                    path: path.to_path_buf(),
                    line: i + 1,
                    message,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            path: path.to_path_buf(),
            entries,
        })
    }

    /// Checks that the file `file_of(entry)` exists for every entry; the first missing one (or
    /// a folder or dangling link in its place) is an error naming the split line and the file.
    pub fn check_files(
        &self,
        file_of: impl Fn(&SplitEntry) -> Result<PathBuf>,
    ) -> Result<Vec<PathBuf>> {
        self.entries
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let path = file_of(e)?;
                if path.is_file() {
                    return Ok(path);
                }
                let context = format!(
                    "named by line {} of {}: `{}`",
                    i + 1,
                    self.path.display(),
                    e.to_monodepth2_line()
                );
                // A folder or a dangling link is not "missing": say what is there.
                if let Some(KittiError::NotAFile { path, message }) = KittiError::not_a_file(&path)
                {
                    return Err(KittiError::NotAFile {
                        path,
                        message: format!("{message} ({context})"),
                    });
                }
                Err(KittiError::MissingFile {
                    path,
                    context: Some(context),
                })
            })
            .collect()
    }
}

fn parse_frame(token: &str) -> std::result::Result<u32, String> {
    if token.is_empty() || !token.bytes().all(|b| b.is_ascii_digit()) {
        return Err(format!("frame id `{token}` is not a non-negative integer"));
    }
    token
        .parse()
        .map_err(|_| format!("frame id `{token}` is out of range"))
}

fn split_drive_folder(folder: &str) -> std::result::Result<(String, String), String> {
    let (date, drive) = folder
        .split_once('/')
        .ok_or_else(|| format!("expected `<date>/<drive>`, found `{folder}`"))?;
    if date.is_empty() || drive.is_empty() || drive.contains('/') {
        return Err(format!("expected `<date>/<drive>`, found `{folder}`"));
    }
    Ok((date.to_string(), drive.to_string()))
}

/// Parses one line of either grammar.
pub fn parse_split_line(line: &str) -> std::result::Result<SplitEntry, String> {
    let tokens: Vec<&str> = line.split_whitespace().collect();
    match tokens.as_slice() {
        [path] => parse_sfmlearner_path(path),
        [folder, frame] | [folder, frame, _] => {
            let (date, drive) = split_drive_folder(folder)?;
            let side = match tokens.get(2) {
                None | Some(&"l") => Side::Left,
                Some(&"r") => Side::Right,
                Some(other) => return Err(format!("side `{other}` is neither `l` nor `r`")),
            };
            Ok(SplitEntry {
                date,
                drive,
                frame: parse_frame(frame)?,
                side,
            })
        }
        _ => Err(format!(
            "expected `<date>/<drive> <frame> <l|r>` or `<date>/<drive>/image_0N/data/<frame>.png`, found `{line}`"
        )),
    }
}

fn parse_sfmlearner_path(path: &str) -> std::result::Result<SplitEntry, String> {
    let parts: Vec<&str> = path.split('/').collect();
    let [date, drive, image, "data", file] = parts.as_slice() else {
        return Err(format!(
            "expected `<date>/<drive>/image_0N/data/<frame>.png`, found `{path}`"
        ));
    };
    let side = match *image {
        "image_02" => Side::Left,
        "image_03" => Side::Right,
        other => {
            return Err(format!(
                "camera folder `{other}` is neither image_02 nor image_03"
            ))
        }
    };
    let stem = Path::new(file)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("");
    Ok(SplitEntry {
        date: date.to_string(),
        drive: drive.to_string(),
        frame: parse_frame(stem)?,
        side,
    })
}

/// `static_frames.txt`: frames where the car stands still, as (drive, frame).
#[derive(Debug, Clone, Default)]
pub struct StaticFrames {
    frames: HashSet<(String, u32)>,
}

impl StaticFrames {
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| KittiError::io(path, e))?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let text = crate::without_bom(text);
        let mut frames = HashSet::new();
        for (i, line) in text.lines().enumerate() {
            let tokens: Vec<&str> = line.split_whitespace().collect();
            match tokens.as_slice() {
                [] => {}
                [_date, drive, frame] => {
                    let frame = parse_frame(frame).map_err(|message| KittiError::BadLine {
                        path: path.to_path_buf(),
                        line: i + 1,
                        message,
                    })?;
                    frames.insert((drive.to_string(), frame));
                }
                _ => {
                    return Err(KittiError::BadLine {
                        path: path.to_path_buf(),
                        line: i + 1,
                        message: format!("expected `<date> <drive> <frame>`, found `{line}`"),
                    })
                }
            }
        }
        Ok(Self { frames })
    }

    pub fn contains(&self, drive: &str, frame: u32) -> bool {
        self.frames.contains(&(drive.to_string(), frame))
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

/// `test_scenes_eigen.txt`: drives that must never be trained on (`2011_09_26_drive_0117`).
#[derive(Debug, Clone, Default)]
pub struct TestScenes {
    scenes: HashSet<String>,
}

impl TestScenes {
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| KittiError::io(path, e))?;
        Ok(Self::parse(&text))
    }

    pub fn parse(text: &str) -> Self {
        let text = crate::without_bom(text);
        Self {
            scenes: text
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .map(str::to_string)
                .collect(),
        }
    }

    /// Whether a drive folder (`2011_09_26_drive_0117_sync`, with or without `_sync`) is a test
    /// scene.
    pub fn contains(&self, drive: &str) -> bool {
        self.scenes
            .contains(drive.strip_suffix("_sync").unwrap_or(drive))
    }

    pub fn len(&self) -> usize {
        self.scenes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.scenes.is_empty()
    }
}
