//! Ray casting the world into pinhole images, dense depth and lidar scans.

use rayon::prelude::*;

use crate::math::{Affine, Vec3};
use crate::noise::Rng;
use crate::scene::{sample_surface, sky, Hit, Prim, World, MAX_CAMERA_DEPTH};

/// Where pixel centres sit in P_rect coordinates.
///
/// Convention: pixel column `c` (0-based index into the PNG / depth array) is
/// rendered through the ray with `u = c + PIXEL_CENTRE`, row `r` through
/// `v = r + PIXEL_CENTRE`, where `(u, v)` are the coordinates that P_rect_02
/// produces (`u = (P·X)_0 / (P·X)_2`). With `PIXEL_CENTRE = 1.0` the pixel at
/// index `c` covers `u ∈ [c + 0.5, c + 1.5)`, which is exactly the set of
/// points the KITTI / monodepth2 ground-truth protocol stores at index
/// `round(u) - 1` (the MATLAB 1-based devkit convention). So the published
/// protocol lands every lidar point on the pixel whose ray passes nearest to
/// it, and its GT agrees with these images without any shift. The usual
/// OpenCV centre (`u = c + 0.5`) would put the protocol's GT half a pixel off.
pub const PIXEL_CENTRE: f64 = 1.0;

/// A rectified pinhole camera placed in the world.
#[derive(Debug, Clone)]
pub struct PinholeCamera {
    pub world_from_camera: Affine,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: usize,
    pub height: usize,
}

impl PinholeCamera {
    /// The world-frame ray through P coordinates `(u, v)`: origin and a
    /// direction whose camera-frame z component is 1, so a hit at parameter
    /// `t` has camera depth z = t.
    ///
    /// Convention: `(u, v)` are P_rect coordinates; pixel index `c` is
    /// `u = c + PIXEL_CENTRE` (see [`PIXEL_CENTRE`]).
    pub fn ray(&self, u: f64, v: f64) -> (Vec3, Vec3) {
        let d = Vec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0);
        (
            self.world_from_camera.translation,
            self.world_from_camera.apply_vector(d),
        )
    }
}

/// One rendered camera frame, row-major, `height x width`.
#[derive(Debug, Clone)]
pub struct CameraFrame {
    /// RGB8, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Camera z of the centre ray's hit, metres; 0 = sky (no hit within
    /// [`MAX_CAMERA_DEPTH`]).
    pub depth: Vec<f32>,
    /// 255 where the centre ray hits an independently moving car, else 0.
    pub moving: Vec<u8>,
}

fn shade(
    world: &World,
    moving: &[Prim],
    hit: Option<Hit>,
    dir: Vec3,
    pixel_angle: f64,
) -> [f32; 3] {
    match hit {
        None => sky(world.sky_seed, dir.normalized()),
        Some(h) => {
            let len = dir.norm();
            let cos = (h.normal.dot(dir) / len).abs().max(0.15);
            let footprint = (h.t * len * pixel_angle / cos) as f32;
            let s = sample_surface(&h, footprint);
            let lit = (h.normal.dot(world.sun) as f32).max(0.0);
            let sun = if lit > 0.0 && world.shadows && world.in_shadow(moving, h.point, h.normal) {
                0.0
            } else {
                lit
            };
            let light = world.ambient + world.sun_strength * sun;
            s.albedo.map(|a| a * light)
        }
    }
}

/// Renders `cam` with the frame's moving cars; `gain` scales brightness.
///
/// Convention: pixel `(c, r)` is centred on `(u, v) = (c + PIXEL_CENTRE,
/// r + PIXEL_CENTRE)`. Depth and the moving mask come from the centre ray.
/// With `supersample`, the colour is a 5-tap anti-aliasing filter: half the
/// centre ray plus an eighth of each of the four pixel-corner rays at
/// (±0.5, ±0.5) px, corners shared with the neighbours (2 rays per pixel
/// instead of 4 for a 2x2 grid, with similar smoothing).
pub fn render_camera(
    world: &World,
    moving: &[Prim],
    cam: &PinholeCamera,
    supersample: bool,
    gain: f32,
) -> CameraFrame {
    let (w, h) = (cam.width, cam.height);
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![0f32; w * h];
    let mut mask = vec![0u8; w * h];
    let pixel_angle = if supersample { 0.5 } else { 1.0 } / cam.fx;
    let colour_at = |u: f64, v: f64| {
        let (o, d) = cam.ray(u, v);
        shade(
            world,
            moving,
            world.trace(moving, o, d, MAX_CAMERA_DEPTH),
            d,
            pixel_angle,
        )
    };
    // Corner colours, (h + 1) x (w + 1): corner (i, j) sits at
    // (u, v) = (j - 0.5 + PIXEL_CENTRE, i - 0.5 + PIXEL_CENTRE).
    let corners: Vec<[f32; 3]> = if supersample {
        (0..=h)
            .into_par_iter()
            .flat_map_iter(|i| {
                let v = i as f64 - 0.5 + PIXEL_CENTRE;
                (0..=w).map(move |j| colour_at(j as f64 - 0.5 + PIXEL_CENTRE, v))
            })
            .collect()
    } else {
        Vec::new()
    };
    rgb.par_chunks_mut(w * 3)
        .zip(depth.par_chunks_mut(w))
        .zip(mask.par_chunks_mut(w))
        .enumerate()
        .for_each(|(r, ((rgb_row, depth_row), mask_row))| {
            let v = r as f64 + PIXEL_CENTRE;
            for c in 0..w {
                let u = c as f64 + PIXEL_CENTRE;
                let (o, d) = cam.ray(u, v);
                let hit = world.trace(moving, o, d, MAX_CAMERA_DEPTH);
                if let Some(hh) = hit {
                    depth_row[c] = hh.t as f32;
                    mask_row[c] = if hh.moving { 255 } else { 0 };
                }
                let mut color = shade(world, moving, hit, d, pixel_angle);
                if supersample {
                    let at = |i: usize, j: usize| corners[i * (w + 1) + j];
                    let (a, b, e, f) = (at(r, c), at(r, c + 1), at(r + 1, c), at(r + 1, c + 1));
                    for k in 0..3 {
                        color[k] = 0.5 * color[k] + 0.125 * (a[k] + b[k] + e[k] + f[k]);
                    }
                }
                for k in 0..3 {
                    rgb_row[3 * c + k] = ((color[k] * gain).clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        });
    CameraFrame {
        rgb,
        depth,
        moving: mask,
    }
}

/// A Velodyne HDL-64E-like spinning lidar.
#[derive(Debug, Clone)]
pub struct LidarModel {
    /// Number of lasers (HDL-64E: 64).
    pub beams: usize,
    /// Elevation of the lowest and highest beam, degrees (HDL-64E S2
    /// datasheet: vertical field of view +2.0° .. -24.9°).
    pub elevation_min_deg: f64,
    pub elevation_max_deg: f64,
    /// Azimuth step, degrees (HDL-64E at 10 Hz: about 0.17°).
    pub azimuth_step_deg: f64,
    /// Maximum range, metres (HDL-64E datasheet: 120 m).
    pub max_range: f64,
    /// Gaussian range noise, metres (datasheet: accuracy < 2 cm; 1 cm σ here).
    pub range_sigma: f64,
}

impl LidarModel {
    pub fn hdl64(azimuth_step_deg: f64) -> Self {
        Self {
            beams: 64,
            elevation_min_deg: -24.9,
            elevation_max_deg: 2.0,
            azimuth_step_deg,
            max_range: 120.0,
            range_sigma: 0.01,
        }
    }

    pub fn azimuth_count(&self) -> usize {
        (360.0 / self.azimuth_step_deg).round().max(1.0) as usize
    }

    /// Unit direction of beam `i` (0 = lowest) at azimuth index `j`, velodyne
    /// frame (x forward, y left, z up; azimuth counter-clockwise from +x).
    pub fn direction(&self, i: usize, j: usize) -> Vec3 {
        let span = self.elevation_max_deg - self.elevation_min_deg;
        let e = (self.elevation_min_deg + span * i as f64 / (self.beams - 1).max(1) as f64)
            .to_radians();
        let a = (360.0 * j as f64 / self.azimuth_count() as f64).to_radians();
        Vec3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin())
    }
}

/// One lidar sweep (instantaneous: the scene is frozen at the frame time).
/// Returns `[x, y, z, reflectance]` in the velodyne frame, azimuth-major,
/// lowest beam first; rays with no return within range give no point.
/// `noise_key` seeds the range noise.
pub fn scan_lidar(
    world: &World,
    moving: &[Prim],
    world_from_velodyne: &Affine,
    model: &LidarModel,
    noise_key: u64,
) -> Vec<[f32; 4]> {
    let n_az = model.azimuth_count();
    let origin = world_from_velodyne.translation;
    (0..n_az)
        .into_par_iter()
        .flat_map_iter(|j| {
            (0..model.beams).filter_map(move |i| {
                let dv = model.direction(i, j);
                let dw = world_from_velodyne.apply_vector(dv);
                let hit = world.trace(moving, origin, dw, model.max_range)?;
                let noise = Rng::stream(noise_key, j as u64, i as u64).normal() * model.range_sigma;
                let r = hit.t + noise;
                let p = dv * r;
                let refl = sample_surface(&hit, 0.05).reflectance;
                Some([p.x as f32, p.y as f32, p.z as f32, refl])
            })
        })
        .collect()
}
