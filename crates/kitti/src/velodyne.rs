//! Velodyne HDL-64E scans: `N x 4` little-endian float32 (x, y, z, reflectance), velodyne frame
//! (x forward, y left, z up, metres), as the KITTI devkit `readme.txt` describes.

use std::path::Path;

use crate::{KittiError, Result};

/// Bytes per point: four float32.
pub const POINT_BYTES: usize = 16;

/// Reads a `.bin` scan; a size that is not a multiple of 16 bytes is an error.
///
/// The file is read straight into the point buffer (one copy, no decoding pass) and byte-swapped
/// only on a big-endian host.
pub fn read_scan(path: &Path) -> Result<Vec<[f32; 4]>> {
    use std::io::Read;
    if let Some(e) = KittiError::not_a_file(path) {
        return Err(e);
    }
    let mut file = std::fs::File::open(path).map_err(|e| KittiError::io(path, e))?;
    let len = file.metadata().map_err(|e| KittiError::io(path, e))?.len();
    if !len.is_multiple_of(POINT_BYTES as u64) {
        return Err(KittiError::TruncatedScan {
            path: path.to_path_buf(),
            len,
        });
    }
    let mut points = vec![[0.0f32; 4]; (len / POINT_BYTES as u64) as usize];
    file.read_exact(bytemuck::cast_slice_mut(&mut points))
        .map_err(|e| KittiError::io(path, e))?;
    if cfg!(target_endian = "big") {
        for v in points.iter_mut().flatten() {
            *v = f32::from_bits(u32::from_le(v.to_bits()));
        }
    }
    check_finite(path, &points)?;
    Ok(points)
}

/// A NaN or infinite point would reach the depth maps and the metrics as a number, so it is
/// refused, naming the point.
fn check_finite(path: &Path, points: &[[f32; 4]]) -> Result<()> {
    const FIELDS: [&str; 4] = ["x", "y", "z", "reflectance"];
    for (index, p) in points.iter().enumerate() {
        if let Some(i) = p.iter().position(|v| !v.is_finite()) {
            return Err(KittiError::NonFinitePoint {
                path: path.to_path_buf(),
                index,
                field: FIELDS[i],
                value: p[i],
            });
        }
    }
    Ok(())
}

/// Decodes the bytes of a scan read from `path`.
pub fn parse_scan(path: &Path, bytes: &[u8]) -> Result<Vec<[f32; 4]>> {
    if !bytes.len().is_multiple_of(POINT_BYTES) {
        return Err(KittiError::TruncatedScan {
            path: path.to_path_buf(),
            len: bytes.len() as u64,
        });
    }
    let mut points = Vec::with_capacity(bytes.len() / POINT_BYTES);
    for p in bytes.chunks_exact(POINT_BYTES) {
        let p: &[u8; POINT_BYTES] = p.try_into().expect("chunks_exact yields 16 bytes");
        let f = |i: usize| f32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]);
        points.push([f(0), f(4), f(8), f(12)]);
    }
    check_finite(path, &points)?;
    Ok(points)
}

/// Encodes a scan in the `.bin` layout (used by the synthetic world and by tests).
pub fn encode_scan(points: &[[f32; 4]]) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect()
}
