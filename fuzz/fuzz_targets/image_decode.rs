//! Fuzzes frame decoding as the readers configure it (`monoba_data::image_file`: PNG and JPEG,
//! the crate's default allocation limit and a cap on the declared size), to RGB8: any bytes give
//! `Ok` or a typed error, never a panic, an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::io::Cursor;

use image::ImageFormat;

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
    // `open_image` = read the file, then `decode_image` with the format from the extension.
    if let Ok(img) = monoba_data::image_file::decode_image(Cursor::new(bytes), format) {
        let _ = img.to_rgb8();
    }
});
