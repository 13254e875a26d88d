//! Fuzzes SfMLearner's `test_scenes_eigen.txt`: any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use monoba_kitti::splits::TestScenes;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let scenes = TestScenes::parse(text);
    let _ = scenes.contains("2011_09_26_drive_0117_sync");
});
