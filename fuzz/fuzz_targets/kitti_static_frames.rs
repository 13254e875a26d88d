//! Fuzzes SfMLearner's `static_frames.txt`: any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

use monoba_kitti::splits::StaticFrames;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(frames) = StaticFrames::parse(Path::new("static_frames.txt"), text) {
        let _ = frames.contains("2011_09_26_drive_0009_sync", 386);
    }
});
