//! Fuzzes frame decoding as the readers configure it (`image::open`: PNG and JPEG, the crate's default limits), to RGB8: any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::io::Cursor;

use image::{ImageFormat, ImageReader};

fuzz_target!(|data: &[u8]| {
    // The first byte picks the extension `image::open` would see; the rest is the file.
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    let format = if pick & 1 == 0 {
        ImageFormat::Png
    } else {
        ImageFormat::Jpeg
    };
    // `image::open` = `ImageReader::open(path)?.decode()`: format from the extension,
    // default `Limits`.
    let reader = ImageReader::with_format(Cursor::new(bytes), format);
    if let Ok(img) = reader.decode() {
        let _ = img.to_rgb8();
    }
});
