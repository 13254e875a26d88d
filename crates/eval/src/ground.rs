//! Metric scale from a known camera height: fit the ground plane in a depth map's point cloud
//! and scale the depth so the camera sits at that height above it.
//!
//! Monocular depth is known up to one scale per image. A camera mounted at a known height over
//! a road fixes it: in the predicted point cloud the road is a plane, and its distance from the
//! camera centre is the camera height in the prediction's units (the approach of, e.g., Song &
//! Chandraker, "Robust scale estimation in real-time monocular SFM for autonomous driving",
//! CVPR 2014, and of the camera-height scaling in later self-supervised depth work).
//!
//! Convention: camera coordinates with x right, y down, z forward (KITTI's and OpenCV's);
//! pixel `(u, v)` is column `u`, row `v`, with its centre at integer coordinates, as the
//! intrinsics `fx fy cx cy` of the depth map's own resolution describe it.

use nalgebra::{Matrix3, Vector3};

use crate::map::{Depth, Map};
use crate::{EvalError, Result};

/// KITTI's camera height above the road, metres (Geiger et al., "Vision meets robotics: the
/// KITTI dataset", IJRR 2013, Fig. 3: the cameras are mounted 1.65 m above the ground).
pub const KITTI_CAMERA_HEIGHT: f64 = 1.65;

/// How the ground plane is searched for. The defaults suit a forward-looking road camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundOptions {
    /// Rows searched: from this fraction of the way between the principal point's row and
    /// the bottom of the image, to the bottom (the road fills the lower image; above the
    /// horizon there is none).
    pub start_below_horizon: f64,
    /// Columns searched: the middle fraction of the width (the kerbs and parked cars are at
    /// the sides).
    pub middle_width: f64,
    /// Largest angle between the plane's normal and the camera's down axis, degrees: the
    /// camera is mounted roughly level, so a steep plane is a wall or a car.
    pub max_tilt_degrees: f64,
    /// A point is on the plane if its distance to it is below this fraction of the camera
    /// height (scale-free, since the depth's own scale is unknown).
    pub inlier_fraction_of_height: f64,
    /// RANSAC hypotheses (3-point planes); deterministic: the sampler is seeded.
    pub iterations: usize,
    /// At most this many points enter the search (a regular subsample).
    pub max_points: usize,
    /// The fit is refused below this share of inliers among the searched points.
    pub min_inlier_share: f64,
}

impl Default for GroundOptions {
    fn default() -> Self {
        GroundOptions {
            start_below_horizon: 0.3,
            middle_width: 0.8,
            max_tilt_degrees: 30.0,
            inlier_fraction_of_height: 0.05,
            iterations: 300,
            max_points: 4000,
            min_inlier_share: 0.2,
        }
    }
}

/// A fitted ground plane: the points `X` with `normal · X = height` (`normal` unit length,
/// pointing down, so `height > 0` is the camera's height in the depth's units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundFit {
    pub normal: Vector3<f64>,
    pub height: f64,
    /// Inliers and the points searched.
    pub inliers: usize,
    pub searched: usize,
}

impl GroundFit {
    /// The factor that puts the camera at `camera_height` above this plane.
    pub fn scale_for(&self, camera_height: f64) -> f64 {
        camera_height / self.height
    }
}

/// A small deterministic generator (xorshift64*), so a fit does not depend on a global seed.
struct Sampler(u64);

impl Sampler {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 33) % n as u64) as usize
    }
}

/// The searched pixels of `depth` back-projected to camera coordinates.
fn ground_candidates(
    depth: &Map<Depth>,
    [fx, fy, cx, cy]: [f64; 4],
    o: &GroundOptions,
) -> Vec<Vector3<f64>> {
    let (h, w) = (depth.height, depth.width);
    let first_row = (cy + (h as f64 - cy).max(0.0) * o.start_below_horizon)
        .ceil()
        .clamp(0.0, h as f64) as usize;
    let margin = (w as f64 * (1.0 - o.middle_width) / 2.0).max(0.0) as usize;
    let (c0, c1) = (margin.min(w), w.saturating_sub(margin));
    let total = (h - first_row) * (c1 - c0);
    let step = (total as f64 / o.max_points.max(1) as f64)
        .sqrt()
        .ceil()
        .max(1.0) as usize;
    let mut points = Vec::new();
    for v in (first_row..h).step_by(step) {
        for u in (c0..c1).step_by(step) {
            let d = depth.data[v * w + u] as f64;
            if d.is_finite() && d > 0.0 {
                points.push(Vector3::new(
                    (u as f64 - cx) / fx * d,
                    (v as f64 - cy) / fy * d,
                    d,
                ));
            }
        }
    }
    points
}

/// The plane through three points as `(down normal, height)`, if it is level enough.
fn plane_through(
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
    cos_tilt: f64,
) -> Option<(Vector3<f64>, f64)> {
    let n = (b - a).cross(&(c - a));
    let len = n.norm();
    if len.is_nan() || len <= 0.0 {
        return None;
    }
    let mut n = n / len;
    if n.y < 0.0 {
        n = -n;
    }
    let height = n.dot(a);
    (n.y >= cos_tilt && height > 0.0).then_some((n, height))
}

/// The least-squares plane of `points` (the normal is the covariance's smallest eigenvector).
fn refine(points: &[Vector3<f64>]) -> Option<(Vector3<f64>, f64)> {
    let centroid = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    let eigen = cov.symmetric_eigen();
    let (i, _) = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut n: Vector3<f64> = eigen.eigenvectors.column(i).into_owned();
    if n.y < 0.0 {
        n = -n;
    }
    let height = n.dot(&centroid);
    (height > 0.0 && n.norm() > 0.5).then_some((n.normalize(), height))
}

/// Fits the road plane in `depth` (any scale) seen through `intrinsics` (`fx fy cx cy` at the
/// map's resolution): RANSAC over level 3-point planes, then least squares on the inliers.
/// An error when the lower image holds no plane with enough support.
pub fn fit_ground(
    depth: &Map<Depth>,
    intrinsics: [f64; 4],
    options: &GroundOptions,
) -> Result<GroundFit> {
    if intrinsics.iter().any(|v| !v.is_finite()) || intrinsics[0] <= 0.0 || intrinsics[1] <= 0.0 {
        return Err(EvalError::Mismatch(format!(
            "intrinsics {intrinsics:?}: fx and fy must be positive and all four finite"
        )));
    }
    let points = ground_candidates(depth, intrinsics, options);
    if points.len() < 3 {
        return Err(EvalError::Mismatch(format!(
            "{} valid depths in the lower {}x{} image: too few to find the ground",
            points.len(),
            depth.height,
            depth.width
        )));
    }
    let cos_tilt = options.max_tilt_degrees.to_radians().cos();
    let tolerance = options.inlier_fraction_of_height;
    let on_plane =
        |n: &Vector3<f64>, h: f64, p: &Vector3<f64>| (n.dot(p) - h).abs() < tolerance * h;
    let inliers_of = |n: &Vector3<f64>, h: f64| points.iter().filter(|p| on_plane(n, h, p)).count();
    let mut sampler = Sampler(0x9E37_79B9_7F4A_7C15);
    let mut best: Option<(Vector3<f64>, f64, usize)> = None;
    for _ in 0..options.iterations {
        let (i, j, k) = (
            sampler.below(points.len()),
            sampler.below(points.len()),
            sampler.below(points.len()),
        );
        if i == j || j == k || i == k {
            continue;
        }
        let Some((n, h)) = plane_through(&points[i], &points[j], &points[k], cos_tilt) else {
            continue;
        };
        let count = inliers_of(&n, h);
        if best.is_none_or(|(_, _, c)| count > c) {
            best = Some((n, h, count));
        }
    }
    let no_plane = || {
        EvalError::Mismatch(format!(
            "no level ground plane in the lower image ({} points searched)",
            points.len()
        ))
    };
    let (n, h, _) = best.ok_or_else(no_plane)?;
    let support: Vec<Vector3<f64>> = points
        .iter()
        .copied()
        .filter(|p| on_plane(&n, h, p))
        .collect();
    let (n, h) = refine(&support)
        .filter(|(n, _)| n.y >= cos_tilt)
        .unwrap_or((n, h));
    let inliers = inliers_of(&n, h);
    if (inliers as f64) < options.min_inlier_share * points.len() as f64 {
        return Err(EvalError::Mismatch(format!(
            "the best ground plane holds {inliers} of {} points (under {:.0} %): no road in view?",
            points.len(),
            100.0 * options.min_inlier_share
        )));
    }
    Ok(GroundFit {
        normal: n,
        height: h,
        inliers,
        searched: points.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// KITTI-like intrinsics at 104x32 (the cpu-demo's input).
    const K: [f64; 4] = [72.0, 72.0, 52.0, 14.0];

    /// Depth of a road `height` below a camera pitched down by `pitch` degrees, with a wall
    /// at `far` where the ray misses the road, and a car-sized box (nearer) in the lower
    /// image: the outliers a road scene has.
    fn scene(height: f64, pitch: f64, far: f64, with_car: bool) -> Map<Depth> {
        let (h, w) = (32usize, 104usize);
        let (s, c) = pitch.to_radians().sin_cos();
        // The road's down normal in camera coordinates (the camera tilted down by `pitch`).
        let n = Vector3::new(0.0, c, -s);
        let [fx, fy, cx, cy] = K;
        let mut data = vec![0f32; h * w];
        for v in 0..h {
            for u in 0..w {
                let ray = Vector3::new((u as f64 - cx) / fx, (v as f64 - cy) / fy, 1.0);
                let along = n.dot(&ray);
                let mut d = if along > 1e-6 {
                    (height / along).min(far)
                } else {
                    far
                };
                if with_car && (60..80).contains(&u) && (18..26).contains(&v) {
                    d = d.min(0.5 * far / 10.0);
                }
                data[v * w + u] = d as f32;
            }
        }
        Map::new(h, w, data)
    }

    #[test]
    fn the_road_gives_the_camera_height_at_any_scale() {
        for (scale, pitch) in [(1.0, 0.0), (0.137, 0.0), (3.0, 2.5), (0.5, -1.5)] {
            let depth = scene(1.65 * scale, pitch, 80.0 * scale, true);
            let fit = fit_ground(&depth, K, &GroundOptions::default()).unwrap();
            let recovered = fit.scale_for(KITTI_CAMERA_HEIGHT) * scale;
            assert!(
                (recovered - 1.0).abs() < 0.01,
                "scale {scale}, pitch {pitch}: recovered {recovered} ({fit:?})"
            );
            let tilt = fit.normal.y.acos().to_degrees();
            assert!(
                (tilt - pitch.abs()).abs() < 0.5,
                "pitch {pitch}: normal {}",
                fit.normal
            );
        }
    }

    #[test]
    fn noise_on_the_depth_moves_the_height_by_little() {
        let mut depth = scene(1.65, 0.0, 80.0, true).into_grid();
        let mut state = 7u64;
        for d in depth.data.iter_mut() {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            let r = (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
            *d *= 1.0 + 0.04 * r;
        }
        let depth = Map::<Depth>::new(depth.height, depth.width, depth.data);
        let fit = fit_ground(&depth, K, &GroundOptions::default()).unwrap();
        assert!((fit.height - 1.65).abs() < 0.03 * 1.65, "{fit:?}");
    }

    #[test]
    fn a_scene_without_a_road_is_an_error_not_a_scale() {
        // A wall facing the camera fills the view: no level plane below it.
        let wall = Map::<Depth>::new(32, 104, vec![5.0; 32 * 104]);
        let err = fit_ground(&wall, K, &GroundOptions::default()).unwrap_err();
        assert!(err.to_string().contains("ground plane"), "{err}");
        let empty = Map::<Depth>::new(32, 104, vec![f32::NAN; 32 * 104]);
        assert!(fit_ground(&empty, K, &GroundOptions::default()).is_err());
        let depth = scene(1.65, 0.0, 80.0, false);
        let err = fit_ground(&depth, [0.0, 72.0, 52.0, 14.0], &GroundOptions::default());
        assert!(err.unwrap_err().to_string().contains("fx and fy"));
    }
}
