//! Camera calibration files with lens distortion (OpenCV's and ROS's YAML), and undistortion.
//!
//! Model: OpenCV's radial-tangential ("plumb_bob" in ROS, Brown–Conrady) with coefficients
//! `(k1, k2, p1, p2[, k3])`. A point `(x, y)` of the ideal (undistorted) normalised image plane
//! appears at
//! `x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)`,
//! `y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y`, `r² = x² + y²`
//! (OpenCV's `projectPoints`). Undistortion keeps the calibration's intrinsics `K` for the
//! output (OpenCV's `initUndistortRectifyMap` with `newCameraMatrix = K`), so the intrinsics
//! of the file hold for the undistorted frames.
//!
//! Convention: pixel centres at integer coordinates (OpenCV), `u` the column, `v` the row.

use std::path::Path;

use image::RgbImage;

use crate::{DataError, Result};

/// Radial-tangential distortion coefficients (OpenCV's order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
}

impl Distortion {
    /// Whether every coefficient is zero (nothing to undistort).
    pub fn is_zero(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
            .iter()
            .all(|c| *c == 0.0)
    }

    /// Where the ideal normalised point `(x, y)` appears in the distorted image (see the module
    /// note).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }
}

/// A calibration file's intrinsics (row-major 3x3, at the calibrated image size) and
/// distortion (none when absent or all zero).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    pub intrinsics: [f64; 9],
    pub distortion: Option<Distortion>,
    /// The image size a YAML calibration states (`image_width`, `image_height`), which the
    /// frames must have; `None` when it states none.
    pub image_size: Option<(u32, u32)>,
}

impl Calibration {
    /// Refuses frames of another size than the one the calibration states (`path` is the
    /// calibration, for the message): its intrinsics would be another image's.
    pub fn check_frame_size(&self, path: &Path, width: u32, height: u32) -> Result<()> {
        match self.image_size {
            Some((w, h)) if (w, h) != (width, height) => Err(bad(
                path,
                format!(
                    "calibrated for {w}x{h} images, and the frames are {width}x{height}: \
                     calibrate at the frames' size, or resize the frames to {w}x{h}"
                ),
            )),
            _ => Ok(()),
        }
    }
}

/// Whether `text` is a YAML calibration (OpenCV's FileStorage or ROS's camera_info) rather
/// than a plain list of numbers.
pub fn is_yaml_calibration(text: &str) -> bool {
    // OpenCV's header, or a key that OpenCV's calibration sample and ROS's camera_info write
    // (a KITTI `P_rect_02:` line is a list of numbers, not one of these).
    const KEYS: [&str; 7] = [
        "camera_matrix:",
        "image_width:",
        "image_height:",
        "camera_name:",
        "distortion_model:",
        "distortion_coefficients:",
        "projection_matrix:",
    ];
    text.lines().any(|l| {
        let l = l.trim_start();
        l.starts_with("%YAML") || KEYS.iter().any(|k| l.starts_with(k))
    })
}

fn bad(path: &Path, message: String) -> DataError {
    DataError::BadInput {
        path: path.to_path_buf(),
        message,
    }
}

/// The numbers of the `data: [...]` list of the block that starts at `key:` (a line of its
/// own, as both OpenCV and ROS write it); `None` when there is no such key.
fn block_data(path: &Path, text: &str, key: &str) -> Result<Option<Vec<f64>>> {
    let mut lines = text.lines().enumerate();
    let Some((start, _)) = lines.find(|(_, l)| {
        let t = l.trim_start();
        t.strip_prefix(key)
            .is_some_and(|rest| rest.trim_start().starts_with(':'))
    }) else {
        return Ok(None);
    };
    // The block's own lines, up to the next key at the block's indentation or less.
    let rest: String = text
        .lines()
        .skip(start + 1)
        .take_while(|l| l.is_empty() || l.starts_with([' ', '\t']) || l.starts_with(['[', ']']))
        .collect::<Vec<_>>()
        .join("\n");
    let Some(at) = rest.find("data:") else {
        return Err(bad(
            path,
            format!("line {}: `{key}` has no `data: [...]` list", start + 1),
        ));
    };
    let after = &rest[at + "data:".len()..];
    let (Some(open), Some(close)) = (after.find('['), after.find(']')) else {
        return Err(bad(
            path,
            format!("line {}: `{key}`'s data is not a `[...]` list", start + 1),
        ));
    };
    if close < open {
        return Err(bad(
            path,
            format!("line {}: `{key}`'s data list is malformed", start + 1),
        ));
    }
    after[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(path, format!("`{key}`: `{t}` is not a finite number")))
        })
        .collect::<Result<Vec<f64>>>()
        .map(Some)
}

/// The value of a `key: value` line, if any.
fn scalar<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find_map(|l| {
        l.trim_start()
            .strip_prefix(key)?
            .trim_start()
            .strip_prefix(':')
            .map(|v| v.trim().trim_matches('"'))
    })
}

/// Parses an OpenCV FileStorage YAML (`camera_matrix: !!opencv-matrix`, `distortion_coefficients`)
/// or a ROS `camera_info` YAML (`camera_matrix`, `distortion_model`, `distortion_coefficients`).
/// Only the radial-tangential model is read; another model, or coefficients past `k3` that are
/// not zero, are an error naming them.
pub fn parse_yaml_calibration(path: &Path, text: &str) -> Result<Calibration> {
    let k = block_data(path, text, "camera_matrix")?
        .ok_or_else(|| bad(path, "no `camera_matrix`".into()))?;
    let k: [f64; 9] = k.as_slice().try_into().map_err(|_| {
        bad(
            path,
            format!("`camera_matrix` has {} numbers, expected 9", k.len()),
        )
    })?;
    if !(k[0] > 0.0 && k[4] > 0.0) {
        return Err(bad(
            path,
            format!(
                "focal lengths must be positive, got fx = {}, fy = {}",
                k[0], k[4]
            ),
        ));
    }
    if let Some(model) = scalar(text, "distortion_model") {
        if !["plumb_bob", "radtan", "radial-tangential"].contains(&model) {
            return Err(bad(
                path,
                format!(
                    "distortion_model `{model}`: only the radial-tangential model (plumb_bob: \
                     k1 k2 p1 p2 k3) is supported; undistort the frames first"
                ),
            ));
        }
    }
    let distortion = match block_data(path, text, "distortion_coefficients")? {
        None => None,
        Some(d) => {
            if !(d.len() == 4 || d.len() >= 5) {
                return Err(bad(
                    path,
                    format!(
                        "`distortion_coefficients` has {} numbers, expected k1 k2 p1 p2 [k3]",
                        d.len()
                    ),
                ));
            }
            if d.iter().skip(5).any(|c| *c != 0.0) {
                return Err(bad(
                    path,
                    format!(
                        "`distortion_coefficients` has {} numbers with non-zero terms past k3 \
                         (OpenCV's rational or thin-prism model): only k1 k2 p1 p2 k3 are \
                         supported",
                        d.len()
                    ),
                ));
            }
            let c = Distortion {
                k1: d[0],
                k2: d[1],
                p1: d[2],
                p2: d[3],
                k3: d.get(4).copied().unwrap_or(0.0),
            };
            (!c.is_zero()).then_some(c)
        }
    };
    let size = |key: &str| -> Result<Option<u32>> {
        scalar(text, key)
            .map(|v| {
                v.parse::<u32>().ok().filter(|&n| n > 0).ok_or_else(|| {
                    bad(path, format!("`{key}: {v}` is not an image size in pixels"))
                })
            })
            .transpose()
    };
    let image_size = match (size("image_width")?, size("image_height")?) {
        (Some(w), Some(h)) => Some((w, h)),
        _ => None,
    };
    Ok(Calibration {
        intrinsics: k,
        distortion,
        image_size,
    })
}

/// `img` undistorted: each output pixel takes the input at the distorted position of its ideal
/// ray (bilinear; black outside the image), with `k` the intrinsics of both.
pub fn undistort(img: &RgbImage, k: &[f64; 9], d: &Distortion) -> RgbImage {
    let (w, h) = img.dimensions();
    let (fx, fy, cx, cy, skew) = (k[0], k[4], k[2], k[5], k[1]);
    let mut out = RgbImage::new(w, h);
    for (u, v, px) in out.enumerate_pixels_mut() {
        let y = (v as f64 - cy) / fy;
        let x = (u as f64 - cx - skew * y) / fx;
        let (xd, yd) = d.distort(x, y);
        let (su, sv) = (fx * xd + skew * yd + cx, fy * yd + cy);
        *px = bilinear(img, su, sv);
    }
    out
}

/// `img` at `(u, v)`, bilinear, black outside the pixel grid.
fn bilinear(img: &RgbImage, u: f64, v: f64) -> image::Rgb<u8> {
    let (w, h) = img.dimensions();
    if !(u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64) {
        return image::Rgb([0, 0, 0]);
    }
    let (u0, v0) = (u.floor() as u32, v.floor() as u32);
    let (u1, v1) = ((u0 + 1).min(w - 1), (v0 + 1).min(h - 1));
    let (a, b) = (u - u0 as f64, v - v0 as f64);
    let p = |x, y| img.get_pixel(x, y).0;
    let (p00, p10, p01, p11) = (p(u0, v0), p(u1, v0), p(u0, v1), p(u1, v1));
    let mut c = [0u8; 3];
    for i in 0..3 {
        let top = p00[i] as f64 * (1.0 - a) + p10[i] as f64 * a;
        let bottom = p01[i] as f64 * (1.0 - a) + p11[i] as f64 * a;
        c[i] = (top * (1.0 - b) + bottom * b).round().clamp(0.0, 255.0) as u8;
    }
    image::Rgb(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPENCV: &str = "%YAML:1.0\n---\nimage_width: 200\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1.2e+02, 0., 9.95e+01, 0.,\n       1.2e+02, 7.45e+01, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -2.0e-01, 5.0e-02, 1.0e-03, -2.0e-03, 0. ]\n";
    const ROS: &str = "image_width: 200\nimage_height: 150\ncamera_name: front\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [120, 0, 99.5, 0, 120, 74.5, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.2, 0.05, 0.001, -0.002, 0]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n";

    #[test]
    fn opencv_and_ros_yaml_give_the_same_calibration() {
        let p = Path::new("camera.yaml");
        assert!(is_yaml_calibration(OPENCV) && is_yaml_calibration(ROS));
        let a = parse_yaml_calibration(p, OPENCV).unwrap();
        let b = parse_yaml_calibration(p, ROS).unwrap();
        assert_eq!((a.intrinsics, a.distortion), (b.intrinsics, b.distortion));
        // The size is kept where both sides of it are stated (ROS); OpenCV's sample gives one.
        assert_eq!((a.image_size, b.image_size), (None, Some((200, 150))));
        assert_eq!(
            a.intrinsics,
            [120.0, 0.0, 99.5, 0.0, 120.0, 74.5, 0.0, 0.0, 1.0]
        );
        let d = a.distortion.unwrap();
        assert_eq!(
            (d.k1, d.k2, d.p1, d.p2, d.k3),
            (-0.2, 0.05, 0.001, -0.002, 0.0)
        );
        // Zero coefficients are no distortion.
        let zero = ROS.replace("[-0.2, 0.05, 0.001, -0.002, 0]", "[0, 0, 0, 0, 0]");
        assert_eq!(parse_yaml_calibration(p, &zero).unwrap().distortion, None);
    }

    #[test]
    fn unsupported_models_and_damaged_blocks_are_named() {
        let p = Path::new("camera.yaml");
        for (text, expected) in [
            (ROS.replace("plumb_bob", "equidistant"), "equidistant"),
            (
                ROS.replace(
                    "[-0.2, 0.05, 0.001, -0.002, 0]",
                    "[-0.2, 0.05, 0, 0, 0, 0.3, 0, 0]",
                ),
                "past k3",
            ),
            (ROS.replace("[120, 0, 99.5,", "[120, 0,"), "8 numbers"),
            (ROS.replace("99.5", "nan"), "`nan` is not a finite number"),
            (ROS.replace("0.05", "x"), "`x`"),
            (
                ROS.replace("[120, 0, 99.5, 0, 120,", "[-120, 0, 99.5, 0, 120,"),
                "focal",
            ),
        ] {
            let err = parse_yaml_calibration(p, &text).unwrap_err().to_string();
            assert!(
                err.contains(expected) && err.contains("camera.yaml"),
                "{err}"
            );
        }
    }

    #[test]
    fn undistortion_samples_each_pixel_at_its_distorted_position() {
        let k = [120.0, 0.0, 99.5, 0.0, 120.0, 74.5, 0.0, 0.0, 1.0];
        let d = Distortion {
            k1: -0.2,
            k2: 0.05,
            p1: 0.001,
            p2: -0.002,
            k3: 0.0,
        };
        // An image that stores its own coordinates: red = column, green = row.
        let coords = RgbImage::from_fn(200, 150, |u, v| image::Rgb([u as u8, v as u8, 0]));
        let out = undistort(&coords, &k, &d);
        let mut checked = 0;
        for (u, v, px) in out.enumerate_pixels() {
            let (x, y) = ((u as f64 - 99.5) / 120.0, (v as f64 - 74.5) / 120.0);
            let (xd, yd) = d.distort(x, y);
            let (su, sv) = (120.0 * xd + 99.5, 120.0 * yd + 74.5);
            if su < 0.0 || sv < 0.0 || su > 199.0 || sv > 149.0 {
                assert_eq!(px.0, [0, 0, 0]);
                continue;
            }
            assert!(
                (px.0[0] as f64 - su).abs() <= 0.51,
                "({u}, {v}): {px:?} vs {su}"
            );
            assert!(
                (px.0[1] as f64 - sv).abs() <= 0.51,
                "({u}, {v}): {px:?} vs {sv}"
            );
            checked += 1;
        }
        assert!(checked > 20_000);
        // Barrel distortion (k1 < 0) pulls the corners in: the output's corner reads from
        // inside the input.
        assert_ne!(out.get_pixel(0, 0).0, coords.get_pixel(0, 0).0);
        // Zero distortion is the identity.
        let none = Distortion {
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        assert_eq!(undistort(&coords, &k, &none), coords);
    }
}
