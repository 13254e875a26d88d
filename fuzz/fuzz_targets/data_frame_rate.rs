//! Fuzzes the frame rate ffprobe prints: any text gives a positive finite rate or `None`.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Some(rate) = monoba_data::video::parse_frame_rate(text) {
        assert!(rate.is_finite() && rate > 0.0);
    }
});
