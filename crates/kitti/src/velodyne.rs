//! Velodyne HDL-64E scans: `N x 4` little-endian float32 (x, y, z, reflectance), velodyne frame
//! (x forward, y left, z up, metres), as the KITTI devkit `readme.txt` describes.

use std::path::Path;

use crate::{KittiError, Result};

/// Bytes per point: four float32.
pub const POINT_BYTES: usize = 16;

/// Reads a `.bin` scan; a size that is not a multiple of 16 bytes is an error.
pub fn read_scan(path: &Path) -> Result<Vec<[f32; 4]>> {
    let bytes = std::fs::read(path).map_err(|e| KittiError::io(path, e))?;
    parse_scan(path, &bytes)
}

/// Decodes the bytes of a scan read from `path`.
pub fn parse_scan(path: &Path, bytes: &[u8]) -> Result<Vec<[f32; 4]>> {
    if bytes.len() % POINT_BYTES != 0 {
        return Err(KittiError::TruncatedScan {
            path: path.to_path_buf(),
            len: bytes.len() as u64,
        });
    }
    Ok(bytes
        .chunks_exact(POINT_BYTES)
        .map(|p| {
            let f = |i: usize| f32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]);
            [f(0), f(4), f(8), f(12)]
        })
        .collect())
}

/// Encodes a scan in the `.bin` layout (used by the synthetic world and by tests).
pub fn encode_scan(points: &[[f32; 4]]) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect()
}
