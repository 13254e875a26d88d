//! Fuzzes pose `.npy` files (`[N, 4, 4]`): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(poses) = monoba_eval::pose::parse_pose_npy(Path::new("poses.npy"), data) {
        let _ = monoba_eval::pose::monodepth2_ate(&poses, &poses[1.min(poses.len())..]);
    }
});
