//! Video input (`monoba predict` today, `prepare` later): frames decoded by the `ffmpeg`
//! program, streamed as PPM.
//!
//! Why a subprocess rather than linking libav*: the binary keeps building and running without
//! FFmpeg's development libraries; a user who has `ffmpeg` on `PATH` (every distribution
//! packages it) gets video input, anyone else a clear error. Frames are read one at a time
//! from the pipe (`-f image2pipe -vcodec ppm`), so memory does not grow with the video.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::thread::JoinHandle;

use image::RgbImage;

use crate::{DataError, Result};

/// A video error naming the file.
fn video_error(path: &Path, message: impl Into<String>) -> DataError {
    DataError::BadInput {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// File extensions taken as video (anything else is an image).
pub const VIDEO_EXTENSIONS: [&str; 7] = ["mp4", "mkv", "avi", "mov", "webm", "m4v", "mpg"];

pub fn is_video(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// The frames of a video, in order, as RGB8 images.
pub struct VideoFrames {
    path: PathBuf,
    child: Child,
    stdout: BufReader<ChildStdout>,
    /// Drains ffmpeg's stderr while frames are read (a full stderr pipe would stall ffmpeg,
    /// and so the frames); yields the last [`STDERR_TAIL`] bytes.
    stderr: Option<JoinHandle<String>>,
    decoded: usize,
}

/// How much of ffmpeg's last words an error keeps.
const STDERR_TAIL: usize = 4096;

/// Reads `r` to its end on a thread, keeping its last [`STDERR_TAIL`] bytes.
fn drain_tail(mut r: impl Read + Send + 'static) -> JoinHandle<String> {
    std::thread::spawn(move || {
        let mut tail: Vec<u8> = Vec::new();
        let mut buf = [0u8; 8192];
        while let Ok(n) = r.read(&mut buf) {
            if n == 0 {
                break;
            }
            tail.extend_from_slice(&buf[..n]);
            if tail.len() > 2 * STDERR_TAIL {
                tail.drain(..tail.len() - STDERR_TAIL);
            }
        }
        let start = tail.len().saturating_sub(STDERR_TAIL);
        String::from_utf8_lossy(&tail[start..]).into_owned()
    })
}

impl VideoFrames {
    /// Starts `ffmpeg` on `path`.
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_with(Path::new("ffmpeg"), path)
    }

    /// Starts `program` (an `ffmpeg`, or a stand-in in tests) on `path`.
    pub fn open_with(program: &Path, path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(video_error(path, "no such video file"));
        }
        let mut child = Command::new(program)
            .args(["-nostdin", "-v", "error", "-i"])
            .arg(path)
            .args([
                "-f",
                "image2pipe",
                "-vcodec",
                "ppm",
                "-pix_fmt",
                "rgb24",
                "-",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                video_error(
                    path,
                    format!(
                        "decoding a video needs the `ffmpeg` program on PATH ({e}); install it \
                         (e.g. `apt install ffmpeg`) or pass a folder of extracted frames"
                    ),
                )
            })?;
        let stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
        let stderr = child.stderr.take().map(drain_tail);
        Ok(Self {
            path: path.to_path_buf(),
            child,
            stdout,
            stderr,
            decoded: 0,
        })
    }

    /// The next frame, or `None` at the end of the video. An `ffmpeg` failure (unreadable or
    /// corrupt file) is an error naming the file, with what `ffmpeg` said.
    pub fn next_frame(&mut self) -> Result<Option<RgbImage>> {
        let frame = read_ppm(&mut self.stdout).map_err(|e| {
            video_error(
                &self.path,
                format!("frame {} from ffmpeg: {e}", self.decoded),
            )
        })?;
        match frame {
            Some(frame) => {
                self.decoded += 1;
                Ok(Some(frame))
            }
            None => {
                let status = self
                    .child
                    .wait()
                    .map_err(|e| DataError::io("wait for ffmpeg on", &self.path, e))?;
                let err = self
                    .stderr
                    .take()
                    .and_then(|t| t.join().ok())
                    .unwrap_or_default();
                if !status.success() || self.decoded == 0 {
                    return Err(video_error(
                        &self.path,
                        format!(
                            "ffmpeg could not decode the video ({status}, {} frames): {}",
                            self.decoded,
                            err.trim()
                        ),
                    ));
                }
                Ok(None)
            }
        }
    }
}

impl Drop for VideoFrames {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Reads one binary PPM (`P6`, maxval 255) from `r`, as `ffmpeg -vcodec ppm` writes them on
/// a pipe; `None` at a clean end of stream.
pub fn read_ppm(r: &mut impl BufRead) -> std::result::Result<Option<RgbImage>, String> {
    let io = |what: &str, e: std::io::Error| format!("{what}: {e}");
    if r.fill_buf().map_err(|e| io("read", e))?.is_empty() {
        return Ok(None);
    }
    let mut fields = Vec::with_capacity(4);
    while fields.len() < 4 {
        let mut token = Vec::new();
        loop {
            let mut byte = [0u8];
            r.read_exact(&mut byte)
                .map_err(|e| io("PPM header cut short", e))?;
            match byte[0] {
                b'#' if token.is_empty() => {
                    let mut comment = Vec::new();
                    r.read_until(b'\n', &mut comment)
                        .map_err(|e| io("PPM comment", e))?;
                }
                c if c.is_ascii_whitespace() => {
                    if !token.is_empty() {
                        break;
                    }
                }
                c => token.push(c),
            }
        }
        fields.push(String::from_utf8_lossy(&token).into_owned());
    }
    if fields[0] != "P6" {
        return Err(format!("not a binary PPM frame (magic {:?})", fields[0]));
    }
    let num = |i: usize, what: &str| -> std::result::Result<u32, String> {
        fields[i]
            .parse()
            .map_err(|_| format!("PPM {what} {:?}", fields[i]))
    };
    let (w, h, max) = (num(1, "width")?, num(2, "height")?, num(3, "maxval")?);
    if max != 255 || w == 0 || h == 0 {
        return Err(format!("unsupported PPM frame {w}x{h}, maxval {max}"));
    }
    let bytes = u64::from(w) * u64::from(h) * 3;
    if bytes > MAX_FRAME_BYTES {
        return Err(format!(
            "PPM frame {w}x{h} needs {bytes} bytes, more than the {MAX_FRAME_BYTES} an image may take"
        ));
    }
    // Read as the bytes arrive, so a header that lies about its size allocates no more than
    // the stream holds.
    let mut data = Vec::with_capacity(bytes.min(1 << 20) as usize);
    r.take(bytes)
        .read_to_end(&mut data)
        .map_err(|e| io("PPM pixels", e))?;
    if data.len() as u64 != bytes {
        return Err(format!(
            "PPM pixels cut short: {} of the {bytes} bytes of a {w}x{h} frame",
            data.len()
        ));
    }
    Ok(Some(
        RgbImage::from_raw(w, h, data).expect("w x h x 3 bytes"),
    ))
}

/// The largest frame read from the pipe: the image crate's default allocation limit
/// (`image::Limits::default().max_alloc`, 512 MiB), which every image decode here runs under.
pub const MAX_FRAME_BYTES: u64 = 512 * 1024 * 1024;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ppm_stream_frames_are_read_in_order_and_a_cut_frame_is_an_error() {
        let mut stream = Vec::new();
        for v in [10u8, 200] {
            stream.extend_from_slice(b"P6\n# a comment\n2 1\n255\n");
            stream.extend_from_slice(&[v, v, v, v, v, v]);
        }
        let mut r = BufReader::new(&stream[..]);
        let a = read_ppm(&mut r).unwrap().unwrap();
        let b = read_ppm(&mut r).unwrap().unwrap();
        assert_eq!((a.width(), a.height(), a.get_pixel(1, 0)[0]), (2, 1, 10));
        assert_eq!(b.get_pixel(0, 0)[2], 200);
        assert!(read_ppm(&mut r).unwrap().is_none());
        let cut = &stream[..stream.len() - 2];
        let mut r = BufReader::new(cut);
        read_ppm(&mut r).unwrap().unwrap();
        assert!(read_ppm(&mut r).is_err());
        assert!(is_video(Path::new("a/B.MP4")) && !is_video(Path::new("a.png")));
    }
}
