//! Fuzzes `timestamps.txt`: any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = monoba_kitti::oxts::parse_timestamps(Path::new("timestamps.txt"), text);
});
