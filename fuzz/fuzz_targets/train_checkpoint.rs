//! Fuzzes checkpoint `state.json` and `config.json` (`Checkpoint::read`): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::sync::OnceLock;

use monoba_train::checkpoint::{Checkpoint, CONFIG_FILE, STATE_FILE};
use monoba_train::TrainConfig;

/// One checkpoint folder on a tmpfs, reused by every input: the API reads a folder.
fn folder() -> &'static tempfile::TempDir {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let shm = std::path::Path::new("/dev/shm");
        if shm.is_dir() {
            tempfile::tempdir_in(shm)
        } else {
            tempfile::tempdir()
        }
        .expect("a temporary folder")
    })
}

fuzz_target!(|data: &[u8]| {
    // `state.json`, then (after a NUL, which JSON cannot hold) `config.json`; without a NUL
    // the config is the paper's.
    let (state, config) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], data[i + 1..].to_vec()),
        None => (data, TrainConfig::paper_128x416().to_json().into_bytes()),
    };
    let dir = folder().path();
    std::fs::write(dir.join(STATE_FILE), state).expect("write state.json");
    std::fs::write(dir.join(CONFIG_FILE), config).expect("write config.json");
    let _ = Checkpoint::read(dir, false);
});
