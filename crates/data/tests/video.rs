//! Decoding a video through a stand-in for `ffmpeg`: a decoder that writes megabytes of
//! complaints to stderr must end in an error carrying their tail, not a hang (both processes
//! waiting on each other once the stderr pipe is full).

#![cfg(unix)]

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

use monoba_data::video::VideoFrames;

/// An executable shell script at `path`.
fn script(path: &Path, body: &str) {
    std::fs::write(path, format!("#!/bin/sh\n{body}\n")).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

/// Runs `f` on a thread and fails the test if it takes longer than a minute.
fn within_a_minute<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(Duration::from_secs(60))
        .expect("video decoding hung")
}

#[test]
fn a_decoder_flooding_stderr_ends_in_an_error_with_its_last_words() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("clip.mp4");
    std::fs::write(&video, b"not really a video").unwrap();
    let fake = dir.path().join("ffmpeg");
    // 8 MB of complaints (far beyond a pipe's 64 KiB), a last line, then failure.
    script(
        &fake,
        "head -c 8000000 /dev/zero | tr '\\0' x >&2; echo '' >&2; echo 'moov atom not found' >&2; exit 1",
    );
    let video2 = video.clone();
    let err = within_a_minute(move || {
        let mut frames = VideoFrames::open_with(&fake, &video2).unwrap();
        frames.next_frame().unwrap_err().to_string()
    });
    assert!(err.contains("clip.mp4"), "{err}");
    assert!(err.contains("moov atom not found"), "{err}");
    assert!(
        err.len() < 10_000,
        "keeps only the tail: {} bytes",
        err.len()
    );
}

#[test]
fn frames_are_read_while_the_decoder_keeps_talking() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("clip.mp4");
    std::fs::write(&video, b"stand-in").unwrap();
    let fake = dir.path().join("ffmpeg");
    // Two 2x1 frames on stdout, with a megabyte of chatter on stderr before each.
    script(
        &fake,
        "for v in 1 2; do head -c 1000000 /dev/zero | tr '\\0' y >&2; \
         printf 'P6\\n2 1\\n255\\n'; printf '\\001\\002\\003\\004\\005\\006'; done; exit 0",
    );
    let frames = within_a_minute(move || {
        let mut frames = VideoFrames::open_with(&fake, &video).unwrap();
        let mut n = Vec::new();
        while let Some(f) = frames.next_frame().unwrap() {
            n.push((f.width(), f.height(), f.get_pixel(1, 0)[2]));
        }
        n
    });
    assert_eq!(frames, vec![(2, 1, 6), (2, 1, 6)]);
}
