//! What people look at: colour-mapped inverse depth and point clouds.

use std::io::Write;
use std::path::Path;

use image::RgbImage;
use monoba_eval::map::{Depth, InverseDepth, Map};

use crate::{Result, TrainError};

/// Colour-maps an inverse-depth map as monodepth2's `test_simple.py` does: magma, from the
/// map's minimum to its 95th percentile (`vmax = np.percentile(disp, 95)`), clipped above.
pub fn colorize_inverse_depth(inverse_depth: &Map<InverseDepth>) -> RgbImage {
    let mut sorted: Vec<f32> = inverse_depth
        .data
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let (vmin, vmax) = match sorted.len() {
        0 => (0.0, 1.0),
        _ => (sorted[0], percentile_sorted(&sorted, 95.0)),
    };
    let span = (vmax - vmin).max(f32::MIN_POSITIVE);
    let mut img = RgbImage::new(inverse_depth.width as u32, inverse_depth.height as u32);
    for (px, v) in img.pixels_mut().zip(&inverse_depth.data) {
        let t = ((v - vmin) / span).clamp(0.0, 1.0);
        let c = colorous::MAGMA.eval_continuous(t as f64);
        *px = image::Rgb([c.r, c.g, c.b]);
    }
    img
}

/// numpy's default (linear) percentile of sorted values.
fn percentile_sorted(sorted: &[f32], q: f64) -> f32 {
    let pos = q / 100.0 * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    let w = (pos - lo as f64) as f32;
    sorted[lo] * (1.0 - w) + sorted[hi] * w
}

/// Writes a binary little-endian PLY point cloud: every pixel of `depth` with a finite positive
/// depth, back-projected with `intrinsics` (3x3 row-major, at the depth map's size, pixel-
/// centre convention: pixel `(c, r)` is the ray through `(c, r)`), coloured by `image` (same
/// size). Points are in the camera frame (x right, y down, z forward), in the depth's unit.
pub fn write_ply(
    path: &Path,
    depth: &Map<Depth>,
    image: &RgbImage,
    intrinsics: &[f64; 9],
) -> Result<usize> {
    if (image.width() as usize, image.height() as usize) != (depth.width, depth.height) {
        return Err(TrainError::bad_input(
            path,
            format!(
                "colour image {}x{} differs from the depth map {}x{}",
                image.width(),
                image.height(),
                depth.width,
                depth.height
            ),
        ));
    }
    let (fx, cx, fy, cy) = (intrinsics[0], intrinsics[2], intrinsics[4], intrinsics[5]);
    let mut body = Vec::with_capacity(depth.data.len() * 15);
    let mut count = 0usize;
    for r in 0..depth.height {
        for c in 0..depth.width {
            let z = depth.data[r * depth.width + c] as f64;
            if !(z.is_finite() && z > 0.0) {
                continue;
            }
            let x = (c as f64 - cx) / fx * z;
            let y = (r as f64 - cy) / fy * z;
            for v in [x as f32, y as f32, z as f32] {
                body.extend_from_slice(&v.to_le_bytes());
            }
            body.extend_from_slice(&image.get_pixel(c as u32, r as u32).0);
            count += 1;
        }
    }
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment monoba predict\nelement vertex {count}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    );
    let mut bytes = header.into_bytes();
    bytes.extend_from_slice(&body);
    let mut f = std::fs::File::create(path).map_err(|e| TrainError::io("create", path, e))?;
    f.write_all(&bytes)
        .map_err(|e| TrainError::io("write", path, e))?;
    Ok(count)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_map_spans_magma_from_min_to_the_95th_percentile() {
        // 0..=99: vmin 0, vmax = 94.05; values above it saturate.
        let map = Map::<InverseDepth>::new(1, 100, (0..100).map(|v| v as f32).collect());
        let img = colorize_inverse_depth(&map);
        let first = colorous::MAGMA.eval_continuous(0.0);
        let last = colorous::MAGMA.eval_continuous(1.0);
        assert_eq!(img.get_pixel(0, 0).0, [first.r, first.g, first.b]);
        assert_eq!(img.get_pixel(99, 0).0, [last.r, last.g, last.b]);
        assert_eq!(img.get_pixel(95, 0).0, [last.r, last.g, last.b]);
        assert_ne!(img.get_pixel(90, 0).0, [last.r, last.g, last.b]);
        assert!((percentile_sorted(&map.data, 95.0) - 94.05).abs() < 1e-4);
    }

    #[test]
    fn point_cloud_back_projects_through_the_intrinsics() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.ply");
        let depth = Map::<Depth>::new(2, 3, vec![2.0, 0.0, 2.0, 4.0, f32::NAN, 4.0]);
        let image = RgbImage::from_pixel(3, 2, image::Rgb([9, 8, 7]));
        let k = [2.0, 0.0, 1.0, 0.0, 2.0, 0.5, 0.0, 0.0, 1.0];
        let n = write_ply(&path, &depth, &image, &k).unwrap();
        assert_eq!(n, 4);
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("element vertex 4"));
        let body = &bytes[bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11..];
        assert_eq!(body.len(), 4 * 15);
        let f = |o: usize| f32::from_le_bytes(body[o..o + 4].try_into().unwrap());
        // Pixel (0, 0), z = 2: x = (0 - 1) / 2 * 2 = -1, y = (0 - 0.5) / 2 * 2 = -0.5.
        assert_eq!((f(0), f(4), f(8)), (-1.0, -0.5, 2.0));
        assert_eq!(&body[12..15], &[9, 8, 7]);
        // Last point: pixel (2, 1), z = 4: x = 2, y = 1.
        assert_eq!((f(45), f(49), f(53)), (2.0, 1.0, 4.0));
        let bad = write_ply(&path, &depth, &RgbImage::new(2, 2), &k).unwrap_err();
        assert!(bad.to_string().contains("c.ply"), "{bad}");
    }
}
