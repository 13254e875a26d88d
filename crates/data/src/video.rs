//! Video input and output through the `ffmpeg` program: frames decoded and streamed as PPM
//! (`monoba predict`), and frames encoded from raw RGB on a pipe (`predict`'s depth video).
//!
//! Why a subprocess rather than linking libav*: the binary keeps building and running without
//! FFmpeg's development libraries; a user who has `ffmpeg` on `PATH` (every distribution
//! packages it) gets video input, anyone else a clear error. Frames are read one at a time
//! from the pipe (`-f image2pipe -vcodec ppm`), so memory does not grow with the video.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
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

/// What `ffmpeg` said on stderr (the drained tail, trimmed), once it has ended.
fn last_words(tail: &mut Option<JoinHandle<String>>) -> String {
    tail.take()
        .and_then(|t| t.join().ok())
        .unwrap_or_default()
        .trim()
        .to_string()
}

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
                let err = last_words(&mut self.stderr);
                if !status.success() || self.decoded == 0 {
                    return Err(video_error(
                        &self.path,
                        format!(
                            "ffmpeg could not decode the video ({status}, {} frames): {err}",
                            self.decoded,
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

/// The frame rate of `path`'s first video stream as `ffprobe` reports it (`30000/1001`, say),
/// for an output video that plays at the input's speed.
pub fn frame_rate(path: &Path) -> Result<String> {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .args([
            "stream=avg_frame_rate",
            "-of",
            "default=noprint_wrappers=1:nokey=1",
        ])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            video_error(
                path,
                format!("reading the frame rate needs the `ffprobe` program (part of ffmpeg): {e}"),
            )
        })?;
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    if !out.status.success() || parse_frame_rate(&text).is_none() {
        return Err(video_error(
            path,
            format!(
                "ffprobe gave no frame rate ({:?}): {}",
                text,
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        ));
    }
    Ok(text)
}

/// Frames per second of an ffprobe rate (`30000/1001`, `25`, `12.5`): `None` unless it is a
/// positive finite number or a ratio of two (ffprobe prints `0/0` for a stream without one).
pub fn parse_frame_rate(text: &str) -> Option<f64> {
    let positive = |t: &str| t.parse::<f64>().ok().filter(|v| v.is_finite() && *v > 0.0);
    let rate = match text.split_once('/') {
        Some((n, d)) => positive(n)? / positive(d)?,
        None => positive(text)?,
    };
    (rate.is_finite() && rate > 0.0).then_some(rate)
}

/// The number of video packets (frames) `ffprobe` reads back from `path`'s first video stream.
fn packets_in(path: &Path) -> std::result::Result<usize, String> {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_packets"])
        .args(["-show_entries", "stream=nb_read_packets", "-of", "csv=p=0"])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            format!("reading it back needs the `ffprobe` program (part of ffmpeg): {e}")
        })?;
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    if !out.status.success() {
        return Err(format!(
            "ffprobe cannot read it: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    text.parse()
        .map_err(|_| format!("ffprobe counted {text:?} frames"))
}

/// A video written frame by frame: raw RGB8 frames piped into `ffmpeg`, encoded as H.264
/// (yuv420p, so every player reads it). The file appears under its name only once `ffmpeg`
/// has finished it; until then it is written next to it under a temporary name.
pub struct VideoWriter {
    path: PathBuf,
    partial: PathBuf,
    child: Child,
    stdin: Option<ChildStdin>,
    stderr: Option<JoinHandle<String>>,
    size: (u32, u32),
    written: usize,
}

impl VideoWriter {
    /// Starts `ffmpeg` encoding `width x height` frames at `rate` (frames per second, a number
    /// or a ratio such as `30000/1001`) into `path`.
    pub fn create(path: &Path, width: u32, height: u32, rate: &str) -> Result<Self> {
        let name = path
            .file_name()
            .ok_or_else(|| video_error(path, "not a file name"))?
            .to_string_lossy();
        let partial = path.with_file_name(format!(".{name}.partial"));
        let mut child = Command::new("ffmpeg")
            .args([
                "-nostdin", "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
            ])
            .args(["-s", &format!("{width}x{height}"), "-r", rate, "-i", "-"])
            // yuv420p needs even sizes: pad by a black row or column where odd.
            .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
            .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4"])
            .arg(&partial)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                video_error(
                    path,
                    format!(
                        "writing a video needs the `ffmpeg` program on PATH ({e}); install it \
                         (e.g. `apt install ffmpeg`)"
                    ),
                )
            })?;
        let stdin = child.stdin.take();
        let stderr = child.stderr.take().map(drain_tail);
        Ok(Self {
            path: path.to_path_buf(),
            partial,
            child,
            stdin,
            stderr,
            size: (width, height),
            written: 0,
        })
    }

    /// Appends one frame (of the size given to [`VideoWriter::create`]).
    pub fn write_frame(&mut self, frame: &RgbImage) -> Result<()> {
        if frame.dimensions() != self.size {
            return Err(video_error(
                &self.path,
                format!(
                    "frame {} is {:?}, the video {:?}",
                    self.written,
                    frame.dimensions(),
                    self.size
                ),
            ));
        }
        let stdin = self.stdin.as_mut().expect("open until finish");
        if let Err(e) = stdin.write_all(frame.as_raw()) {
            // ffmpeg has stopped reading: its own words say why.
            let said = self.stop();
            return Err(video_error(
                &self.path,
                format!("ffmpeg stopped at frame {} ({e}): {said}", self.written),
            ));
        }
        self.written += 1;
        Ok(())
    }

    /// Closes the pipe, waits for `ffmpeg` and moves the finished file into place; returns
    /// the number of frames.
    pub fn finish(mut self) -> Result<usize> {
        drop(self.stdin.take());
        let status = self
            .child
            .wait()
            .map_err(|e| DataError::io("wait for ffmpeg on", &self.path, e))?;
        let said = last_words(&mut self.stderr);
        if !status.success() {
            let _ = std::fs::remove_file(&self.partial);
            return Err(video_error(
                &self.path,
                format!("ffmpeg could not encode the video ({status}): {said}"),
            ));
        }
        // ffmpeg can exit 0 after its writes failed (a full disk leaves an mp4 without its
        // index): the file replaces an older one only once it reads back whole, and is on disk.
        let check = packets_in(&self.partial).and_then(|n| {
            if n == self.written {
                std::fs::File::open(&self.partial)
                    .and_then(|f| f.sync_all())
                    .map_err(|e| format!("syncing it: {e}"))
            } else {
                Err(format!(
                    "it reads back {n} of the {} frames written",
                    self.written
                ))
            }
        });
        if let Err(why) = check {
            let _ = std::fs::remove_file(&self.partial);
            return Err(video_error(
                &self.path,
                format!(
                    "the encoded video is unusable ({why}; a full disk?); an earlier file of \
                     this name is left as it was. ffmpeg said: {}",
                    if said.is_empty() { "nothing" } else { &said }
                ),
            ));
        }
        std::fs::rename(&self.partial, &self.path)
            .map_err(|e| DataError::io("move into place", &self.path, e))?;
        Ok(self.written)
    }

    /// Ends `ffmpeg` and removes the unfinished file; what it said.
    fn stop(&mut self) -> String {
        drop(self.stdin.take());
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.partial);
        last_words(&mut self.stderr)
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if self.stdin.is_some() {
            self.stop();
        }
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

    #[test]
    fn frame_rates_are_positive_finite_numbers_or_ratios() {
        assert_eq!(parse_frame_rate("30000/1001"), Some(30000.0 / 1001.0));
        assert_eq!(parse_frame_rate("25"), Some(25.0));
        assert_eq!(parse_frame_rate("12.5/1"), Some(12.5));
        for bad in [
            "0/0",
            "inf",
            "inf/1",
            "1/inf",
            "NaN",
            "-25",
            "1/0",
            "",
            "25/",
            "a/b",
            "1e308/1e-308",
        ] {
            assert_eq!(parse_frame_rate(bad), None, "{bad:?}");
        }
    }
}
