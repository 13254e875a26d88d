//! Fuzzes `.npy` predictions and f64 arrays: any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = monoba_eval::arrays::parse_maps(Path::new("disparities.npy"), data);
    let _ = monoba_eval::arrays::parse_npy_f64(Path::new("poses.npy"), data);
});
