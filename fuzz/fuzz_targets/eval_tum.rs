//! Fuzzes TUM trajectories (SfMLearner's snippet files): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(poses) = monoba_eval::pose::parse_tum(Path::new("000000.txt"), text) {
        let _ = monoba_eval::pose::sfmlearner_ate_snippets(&[(poses.clone(), poses)], 0.01);
    }
});
