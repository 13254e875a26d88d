//! Fuzzes KITTI odometry pose files: any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(poses) = monoba_eval::pose::parse_kitti_poses(Path::new("09.txt"), text) {
        // What `monoba eval-pose` does next with a ground-truth trajectory.
        let _ = monoba_eval::pose::sfmlearner_ate(&poses, &poses);
        let _ = monoba_eval::pose::pairwise_from_global(&poses);
    }
});
