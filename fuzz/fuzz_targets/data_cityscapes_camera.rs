//! Fuzzes Cityscapes `*_camera.json` files: any bytes give intrinsics or a typed error, never a
//! panic, an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(k) = monoba_data::sources::parse_cityscapes_camera(Path::new("camera.json"), text) {
        assert!(k.iter().all(|v| v.is_finite()) && k[0] > 0.0 && k[4] > 0.0);
    }
});
