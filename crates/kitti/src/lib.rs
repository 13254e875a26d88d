//! KITTI raw data formats and the published lidar ground-truth protocol.
//!
//! Plain Rust, no tensors: everything here is testable in milliseconds.
//!
//! - [`calib`]: `calib_cam_to_cam.txt`, `calib_velo_to_cam.txt`, `calib_imu_to_velo.txt`.
//! - [`velodyne`]: HDL-64E scans (`N x 4` float32).
//! - [`oxts`]: GPS/IMU packets, `timestamps.txt`, and poses exactly as the KITTI devkit / pykitti.
//! - [`layout`]: where images, scans and packets live inside a drive folder.
//! - [`splits`]: split lists in both grammars in use (monodepth2 and SfMLearner), static frames,
//!   test scenes.
//! - [`gt_depth`]: depth maps from velodyne scans, bit-for-bit the monodepth2 / Eigen protocol,
//!   and the KITTI depth-benchmark PNGs.

pub mod calib;
pub mod error;
pub mod gt_depth;
pub mod image_limits;
pub mod layout;
pub mod oxts;
pub mod splits;
pub mod velodyne;

pub use error::KittiError;

/// Result type of this crate.
pub type Result<T, E = KittiError> = std::result::Result<T, E>;

/// `text` without a leading UTF-8 byte-order mark, which Windows editors write and which would
/// otherwise become part of the first key or path.
pub fn without_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}
