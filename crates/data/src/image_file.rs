//! Every image file monoba reads goes through [`open_image`]: the image crate's decoders with
//! its default allocation limit and a cap on the declared size, so a small damaged or hostile
//! file that declares a huge picture is refused at once instead of decoding for seconds.

use std::io::{BufRead, Seek};
use std::path::Path;

use image::{DynamicImage, ImageFormat, ImageReader, ImageResult};

pub use monoba_kitti::image_limits::{limits, MAX_IMAGE_SIDE};

/// Decodes the image file at `path` (format from its extension, as `image::open` does) under
/// [`limits`].
pub fn open_image(path: &Path) -> ImageResult<DynamicImage> {
    let mut reader = ImageReader::open(path)?;
    reader.limits(limits());
    reader.decode()
}

/// Decodes `bytes` as `format` under [`limits`] (what [`open_image`] does after reading).
pub fn decode_image<R: BufRead + Seek>(bytes: R, format: ImageFormat) -> ImageResult<DynamicImage> {
    let mut reader = ImageReader::with_format(bytes, format);
    reader.limits(limits());
    reader.decode()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fuzzer's slow input: a 1.5 KB JPEG that declares 1536x65290 pixels.
    #[test]
    fn a_small_file_declaring_a_huge_picture_is_refused_at_once() {
        let data = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/image_decode-timeout-4e10d524.jpg"
        ))
        .unwrap();
        let t0 = std::time::Instant::now();
        let err = decode_image(std::io::Cursor::new(&data), ImageFormat::Jpeg).unwrap_err();
        assert!(matches!(err, image::ImageError::Limits(_)), "{err}");
        assert!(t0.elapsed().as_secs_f64() < 1.0, "{:?}", t0.elapsed());
    }

    #[test]
    fn a_frame_within_the_limits_decodes() {
        let img = image::RgbImage::from_pixel(1242, 375, image::Rgb([10, 20, 30]));
        let mut png = std::io::Cursor::new(Vec::new());
        img.write_to(&mut png, ImageFormat::Png).unwrap();
        png.set_position(0);
        let back = decode_image(png, ImageFormat::Png).unwrap().to_rgb8();
        assert_eq!(back, img);
    }
}
