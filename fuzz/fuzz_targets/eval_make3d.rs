//! Fuzzes Make3D `.mat` files (MATLAB v5): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(grid) =
        monoba_eval::make3d::parse_make3d_depth(Path::new("depth_sph_corr-1.mat"), data)
    {
        let _ = monoba_eval::make3d::crop_ground_truth(&grid);
    }
});
