//! The limits every image decode in monoba runs under (the frame readers in `monoba-data` and
//! the depth-benchmark PNG reader here): the image crate's default allocation limit and a cap
//! on the declared size, so a small damaged or hostile file that declares a huge picture is
//! refused at once instead of decoding for seconds.

use image::Limits;

/// The largest width or height an image may declare. KITTI's frames and depth maps are
/// 1242x375, Cityscapes' 2048x1024 and 8K video's 7680x4320; past this a file is not a camera
/// frame.
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// The crate's default allocation limit (512 MiB) and [`MAX_IMAGE_SIDE`].
pub fn limits() -> Limits {
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits
}
