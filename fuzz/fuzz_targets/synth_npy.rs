//! Fuzzes the synthetic world's depth `.npy` files: any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = monoba_synth::npy::parse_f32_2d(Path::new("0000000000.npy"), data);
});
