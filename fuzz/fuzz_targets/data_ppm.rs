//! Fuzzes PPM frames on the video pipe (`ffmpeg -vcodec ppm`): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::io::BufReader;

fuzz_target!(|data: &[u8]| {
    // A stream of frames: read until the end, an error, or a bounded number of frames.
    let mut r = BufReader::new(data);
    for _ in 0..64 {
        match monoba_data::video::read_ppm(&mut r) {
            Ok(Some(_)) => {}
            Ok(None) | Err(_) => break,
        }
    }
});
