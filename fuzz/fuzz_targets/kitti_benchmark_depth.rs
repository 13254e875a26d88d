//! Fuzzes KITTI depth-benchmark PNGs (uint16 / 256): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = monoba_kitti::gt_depth::parse_benchmark_depth(Path::new("0000000005.png"), data);
});
