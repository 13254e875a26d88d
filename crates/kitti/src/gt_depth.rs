//! Ground-truth depth maps from velodyne scans, exactly as the published Eigen protocol
//! (monodepth2 `kitti_utils.generate_depth_map`, itself from Godard et al.'s monodepth), and the
//! KITTI depth-benchmark PNGs.
//!
//! Convention: a point `X` (velodyne frame, homogeneous) goes to pixels by
//! `[u w, v w, w] = P_rect_0N · R_rect_00 · [R|T] · X`; it is stored at column `round(u) − 1`,
//! row `round(v) − 1`, with NumPy's round-half-to-even. The `− 1` is the protocol's (it treats
//! KITTI's projection as 1-based); we keep it because every published Eigen number uses it. The
//! map size is `S_rect_0N` (width, height). Points with velodyne `x < 0` (behind the sensor) are
//! dropped before projection.

use std::path::Path;

use crate::calib::Calibration;
use crate::{KittiError, Result};

/// A dense row-major `f32` map; 0 means "no measurement".
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub height: usize,
    pub width: usize,
    pub data: Vec<f32>,
}

impl DepthMap {
    pub fn zeros(height: usize, width: usize) -> Self {
        Self {
            height,
            width,
            data: vec![0.0; height * width],
        }
    }

    pub fn get(&self, row: usize, col: usize) -> f32 {
        self.data[row * self.width + col]
    }

    /// Number of pixels with a measurement (> 0).
    pub fn valid_count(&self) -> usize {
        self.data.iter().filter(|&&d| d > 0.0).count()
    }
}

/// What a ground-truth pixel holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DepthSource {
    /// The velodyne `x` coordinate: monodepth2's `vel_depth=True`, used by every published Eigen
    /// number (`export_gt_depth.py`).
    #[default]
    LidarX,
    /// The third homogeneous coordinate of `P_rect · R_rect_00 · [R|T] · X`: rectified camera z
    /// plus `P_rect[2, 3]` (2.7 mm for KITTI's camera 2).
    CameraZ,
}

/// How several points landing on one pixel are resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DuplicateRule {
    /// Bit-compatible with monodepth2: every pixel first takes the *last* point written to it;
    /// then points are grouped by the linear index `row · (W − 1) + col − 1` (its `sub2ind`,
    /// off by one: monodepth2 issue #506) and, for every group of two or more, the pixel of the
    /// group's first point takes the group's minimum depth. Since `(r, W−1)` and `(r+1, 0)` share
    /// that index, a few pixels on the image border get a neighbour's depth.
    #[default]
    Monodepth2,
    /// The nearest point per pixel (index `row · W + col`), the rule monodepth2 meant.
    Nearest,
}

/// Options of [`lidar_depth_map`]; the defaults reproduce the published protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GtDepthOptions {
    /// The colour camera: 2 (left) or 3 (right).
    pub camera: usize,
    pub depth: DepthSource,
    pub duplicates: DuplicateRule,
}

impl Default for GtDepthOptions {
    fn default() -> Self {
        Self {
            camera: 2,
            depth: DepthSource::LidarX,
            duplicates: DuplicateRule::Monodepth2,
        }
    }
}

/// NumPy's `np.round`: to the nearest integer, ties to even. Same result as
/// `f64::round_ties_even`, without the libm call it becomes on baseline x86-64 (no SSE4.1):
/// adding and subtracting 2^52 rounds in the FPU's default ties-to-even mode, exactly, for
/// |x| < 2^52; larger magnitudes are integers already; NaN stays NaN.
#[inline]
fn round_half_even(x: f64) -> f64 {
    const TWO_POW_52: f64 = 4_503_599_627_370_496.0;
    if x.abs() < TWO_POW_52 {
        ((x.abs() + TWO_POW_52) - TWO_POW_52).copysign(x)
    } else {
        x
    }
}

thread_local! {
    /// `first[key]` of the monodepth2 duplicate rule, kept all-zero between calls.
    static FIRST_HIT: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A point that passed the protocol's filters, in file order.
#[derive(Debug, Clone, Copy)]
struct Hit {
    row: usize,
    col: usize,
    depth: f64,
}

/// Projects a scan into a depth map of the size `S_rect_0N`, by the published protocol (module
/// docs). Arithmetic in f64, as NumPy does after `np.dot` with the float64 calibration.
pub fn lidar_depth_map(
    calibration: &Calibration,
    points: &[[f32; 4]],
    options: &GtDepthOptions,
) -> DepthMap {
    let (height, width) = calibration
        .cam_to_cam
        .camera(options.camera)
        .rect_height_width();
    let p = calibration.image_from_velo(options.camera);
    // The coefficients as plain locals: nalgebra's checked indexing in the loop costs more than
    // the arithmetic.
    let [p00, p01, p02, p03] = [p[(0, 0)], p[(0, 1)], p[(0, 2)], p[(0, 3)]];
    let [p10, p11, p12, p13] = [p[(1, 0)], p[(1, 1)], p[(1, 2)], p[(1, 3)]];
    let [p20, p21, p22, p23] = [p[(2, 0)], p[(2, 1)], p[(2, 2)], p[(2, 3)]];
    let (width_f, height_f) = (width as f64, height as f64);
    let hits = points.iter().filter_map(|pt| {
        let (x, y, z) = (pt[0] as f64, pt[1] as f64, pt[2] as f64);
        // `velo[velo[:, 0] >= 0, :]`
        if x.is_nan() || x < 0.0 {
            return None;
        }
        let uw = p00 * x + p01 * y + p02 * z + p03;
        let vw = p10 * x + p11 * y + p12 * z + p13;
        let w = p20 * x + p21 * y + p22 * z + p23;
        // Cheap rejection, before the divisions, of points in front of the camera that land two
        // or more pixels outside the image (most of a 360° scan): the exact test below could not
        // accept them whatever the rounding. Others (w <= 0, NaN) take the exact path.
        if w > 0.0
            && (uw < -2.0 * w
                || uw > (width_f + 2.0) * w
                || vw < -2.0 * w
                || vw > (height_f + 2.0) * w)
        {
            return None;
        }
        let col = round_half_even(uw / w) - 1.0;
        let row = round_half_even(vw / w) - 1.0;
        // Comparisons with NaN are false, as in NumPy, so a point with w = 0 is dropped.
        if col >= 0.0 && row >= 0.0 && col < width_f && row < height_f {
            let depth = match options.depth {
                DepthSource::LidarX => x,
                DepthSource::CameraZ => w,
            };
            Some(Hit {
                row: row as usize,
                col: col as usize,
                depth,
            })
        } else {
            None
        }
    });
    let mut map = DepthMap::zeros(height, width);
    match options.duplicates {
        DuplicateRule::Nearest => {
            let mut best = vec![f64::INFINITY; height * width];
            for h in hits {
                let i = h.row * width + h.col;
                best[i] = best[i].min(h.depth);
            }
            for (d, b) in map.data.iter_mut().zip(best) {
                if b.is_finite() {
                    *d = b as f32;
                }
            }
        }
        DuplicateRule::Monodepth2 => {
            let hits: Vec<Hit> = hits.collect();
            // `sub2ind` = row * (W - 1) + col - 1 ranges over -1 ..= H * (W - 1) - 1: shifted by
            // one it indexes H * (W - 1) + 1 slots. `first[key]` is the first hit with that key
            // (index + 1; 0 = none). A group's minimum is kept at its first hit's index in
            // `group_min`; `grouped` marks the firsts of groups of two or more.
            let slots = height * (width.max(1) - 1) + 1;
            let mut group_min: Vec<f64> = hits.iter().map(|h| h.depth).collect();
            let mut grouped = vec![false; hits.len()];
            FIRST_HIT.with_borrow_mut(|first| {
                // A per-thread buffer, all zeros between calls: a fresh 2 MB allocation per
                // frame costs more in page faults than the whole projection.
                if first.len() < slots {
                    first.resize(slots, 0);
                }
                for (n, h) in hits.iter().enumerate() {
                    // `depth[rows, cols] = values`: the last write wins.
                    map.data[h.row * width + h.col] = h.depth as f32;
                    let key = h.row * (width - 1) + h.col; // sub2ind + 1
                    match first[key] {
                        0 => first[key] = n as u32 + 1,
                        f => {
                            let f = f as usize - 1;
                            group_min[f] = group_min[f].min(h.depth);
                            grouped[f] = true;
                        }
                    }
                }
                for h in &hits {
                    first[h.row * (width - 1) + h.col] = 0;
                }
            });
            // The pixel of each group's first point takes the group minimum.
            for (i, h) in hits.iter().enumerate() {
                if grouped[i] {
                    map.data[h.row * width + h.col] = group_min[i] as f32;
                }
            }
        }
    }
    // `depth[depth < 0] = 0` (lidar x is never negative after the `x >= 0` filter).
    if options.depth == DepthSource::CameraZ {
        for d in &mut map.data {
            if *d < 0.0 {
                *d = 0.0;
            }
        }
    }
    map
}

#[cfg(test)]
mod tests {
    #[test]
    fn round_half_even_matches_the_standard_library() {
        for x in [
            -3.5,
            -2.5,
            -1.5,
            -0.5,
            -0.49,
            0.0,
            0.5,
            1.5,
            2.5,
            2.4999,
            2.5001,
            1241.5,
            1242.5,
            3e15,
            -7.5e15,
            1e300,
            f64::INFINITY,
            -f64::INFINITY,
        ] {
            assert_eq!(super::round_half_even(x), x.round_ties_even(), "{x}");
        }
        for i in 0..100_000 {
            let x = (i as f64 - 50_000.0) * 0.0137;
            assert_eq!(super::round_half_even(x), x.round_ties_even(), "{x}");
        }
        assert!(super::round_half_even(f64::NAN).is_nan());
    }
}

/// Depth-benchmark scale: a uint16 PNG value of 256 is one metre (KITTI depth devkit
/// `readme.txt`); 0 means no measurement.
pub const BENCHMARK_DEPTH_SCALE: f32 = 256.0;

/// Reads a KITTI depth-benchmark ground-truth PNG (`proj_depth/groundtruth/image_02/*.png`,
/// uint16 / 256).
pub fn read_benchmark_depth(path: &Path) -> Result<DepthMap> {
    let mut reader = image::ImageReader::open(path).map_err(|e| KittiError::io(path, e))?;
    reader.limits(crate::image_limits::limits());
    benchmark_depth(path, reader.decode())
}

/// Decodes `bytes`, the contents of the depth-benchmark PNG at `path` (see
/// [`read_benchmark_depth`]).
pub fn parse_benchmark_depth(path: &Path, bytes: &[u8]) -> Result<DepthMap> {
    let mut reader =
        image::ImageReader::with_format(std::io::Cursor::new(bytes), image::ImageFormat::Png);
    reader.limits(crate::image_limits::limits());
    benchmark_depth(path, reader.decode())
}

fn benchmark_depth(
    path: &Path,
    decoded: image::ImageResult<image::DynamicImage>,
) -> Result<DepthMap> {
    let img = decoded.map_err(|e| KittiError::BadImage {
        path: path.to_path_buf(),
        message: format!("cannot decode: {e}"),
    })?;
    let image::DynamicImage::ImageLuma16(img) = img else {
        return Err(KittiError::BadImage {
            path: path.to_path_buf(),
            message: format!(
                "expected a 16-bit greyscale PNG (KITTI depth benchmark), found {:?}",
                img.color()
            ),
        });
    };
    Ok(DepthMap {
        height: img.height() as usize,
        width: img.width() as usize,
        data: img
            .as_raw()
            .iter()
            .map(|&v| v as f32 / BENCHMARK_DEPTH_SCALE)
            .collect(),
    })
}

/// Where the ground truth of a split comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GtSource {
    /// Velodyne scans projected by [`lidar_depth_map`] (the Eigen protocol).
    #[default]
    Velodyne,
    /// The KITTI depth-benchmark PNGs (`eigen_benchmark` split), merged into the raw tree.
    Benchmark,
}

/// One ground-truth map per split line, in order, from a KITTI raw tree at `root`. Every input
/// file is checked before any work, so a missing scan is reported (with its split line) at once.
/// Each line's own camera is used (`l` → 2, `r` → 3; monodepth2 always uses 2, which is the same
/// for the Eigen split, whose lines are all `l`). Parallel over frames; `on_frame` is called
/// once per finished frame (for a progress bar).
pub fn export_split(
    root: &Path,
    split: &crate::splits::SplitList,
    source: GtSource,
    options: &GtDepthOptions,
    on_frame: &(dyn Fn() + Sync),
) -> Result<Vec<DepthMap>> {
    use rayon::prelude::*;
    use std::collections::HashMap;

    let files = split.check_files(|e| {
        let drive = e.drive_in(root);
        Ok(match source {
            GtSource::Velodyne => drive.velodyne(e.frame),
            GtSource::Benchmark => drive.benchmark_depth(e.side.camera(), e.frame),
        })
    })?;
    let mut calibrations: HashMap<String, Calibration> = HashMap::new();
    if source == GtSource::Velodyne {
        for e in &split.entries {
            if !calibrations.contains_key(&e.date) {
                let calib = Calibration::from_date_dir(&root.join(&e.date))?;
                calibrations.insert(e.date.clone(), calib);
            }
        }
    }
    split
        .entries
        .par_iter()
        .zip(files.par_iter())
        .map(|(entry, file)| {
            let map = match source {
                GtSource::Velodyne => {
                    let points = crate::velodyne::read_scan(file)?;
                    let opts = GtDepthOptions {
                        camera: entry.side.camera(),
                        ..*options
                    };
                    lidar_depth_map(&calibrations[&entry.date], &points, &opts)
                }
                GtSource::Benchmark => read_benchmark_depth(file)?,
            };
            on_frame();
            Ok(map)
        })
        .collect()
}
