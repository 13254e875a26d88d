//! What the CLI's integration tests share: the `monoba` binary as a command, and running it
//! to success.

#![allow(dead_code)]

use std::path::Path;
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
