//! What the CLI's integration tests share: the `monoba` binary as a command, and running it
//! to success.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The `monoba` binary of this build with `args`.
pub fn monoba(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_monoba"));
    c.args(args);
    c
}

/// Runs `c`, which must succeed; its standard output.
pub fn ok(mut c: Command) -> String {
    let out = c.output().expect("monoba runs");
    assert!(
        out.status.success(),
        "{:?} failed:\n{}\n{}",
        c,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}

/// A tiny synthetic world (2 drives x 8 frames, 128x40) in `root/world` and its snippets at
/// 48x16 in `root/prepared`: `(world, prepared)`.
pub fn tiny_world(root: &Path) -> (PathBuf, PathBuf) {
    let world = root.join("world");
    let prepared = root.join("prepared");
    ok(monoba(&[
        "synth",
        "--out",
        s(&world),
        "--drives",
        "2",
        "--frames",
        "8",
        "--width",
        "128",
        "--height",
        "40",
    ]));
    ok(monoba(&[
        "prepare",
        "--kitti-raw",
        s(&world),
        "--out",
        s(&prepared),
        "--width",
        "48",
        "--height",
        "16",
        "--val-percent",
        "20",
    ]));
    (world, prepared)
}

/// The step of a run folder's latest checkpoint (0 before the first).
pub fn latest_step(run: &Path) -> usize {
    std::fs::read_to_string(run.join("checkpoints/latest"))
        .ok()
        .and_then(|t| t.trim().strip_prefix("step-").and_then(|n| n.parse().ok()))
        .unwrap_or(0)
}

/// `monoba train` on a [`tiny_world`]'s snippets at 48x16, with narrow networks and batch 2,
/// for `steps`, then `extra` flags.
pub fn tiny_train(prepared: &Path, run: &Path, steps: &str, extra: &[&str]) -> Command {
    let mut c = monoba(&[
        "train",
        "--data",
        s(prepared),
        "--run",
        s(run),
        "--width",
        "48",
        "--height",
        "16",
        "--channel-divisor",
        "8",
        "--batch-size",
        "2",
        "--max-steps",
        steps,
    ]);
    c.args(extra);
    c
}

/// Whether the `ffmpeg` and `ffprobe` programs run here (the video tests skip, saying so,
/// without them).
pub fn has_ffmpeg() -> bool {
    ["ffmpeg", "ffprobe"].iter().all(|p| {
        Command::new(p)
            .arg("-version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// Why `python3` cannot run `import <modules>` here, if it cannot (the tests against Python
/// references skip, saying so).
pub fn python_missing(modules: &str) -> Option<String> {
    match Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
    {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(format!(
            "python3 cannot import {modules}: {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        )),
        Err(e) => Some(format!("python3 not runnable: {e}")),
    }
}
