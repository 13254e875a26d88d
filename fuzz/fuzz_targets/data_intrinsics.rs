//! Fuzzes intrinsics files (`fx fy cx cy`, 3x3, 3x4, OpenCV / ROS YAML with distortion): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = monoba_data::sources::parse_intrinsics(Path::new("intrinsics.txt"), text);
    if let Ok(c) = monoba_data::sources::parse_calibration(Path::new("camera.yaml"), text) {
        assert!(c.intrinsics.iter().all(|v| v.is_finite()));
    }
});
