//! Procedural, surface-anchored textures (albedo and lidar reflectance) and the sky.

use super::material::Kind;
use super::shapes::Hit;
use super::street::LANE_WIDTH;
use crate::math::Vec3;
use crate::noise::{cell_hash, fbm};

/// Albedo and lidar reflectance at a hit.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceSample {
    pub albedo: [f32; 3],
    pub reflectance: f32,
}

fn p32(v: Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn scale(c: [f32; 3], s: f32) -> [f32; 3] {
    c.map(|v| v * s)
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn gray(v: f32) -> [f32; 3] {
    [v, v, v]
}

/// Fraction of a pixel footprint `fp` that resolves a pattern of period
/// `period`: 1 = sharp, 0 = replace by the average.
fn resolve(fp: f32, period: f32) -> f32 {
    (1.0 - (fp / period - 0.25) * 2.0).clamp(0.0, 1.0)
}

/// The surface's albedo and reflectance. `fp` is the pixel footprint on the
/// surface in metres (see [`fbm`]).
pub fn sample_surface(hit: &Hit, fp: f32) -> SurfaceSample {
    let m = &hit.mat;
    let p = p32(hit.point);
    let l = p32(hit.local);
    let seed = m.seed;
    let (albedo, reflectance) = match m.kind {
        Kind::Road => {
            let patches = fbm(seed, [p[0], p[1], 0.0], 0.15, 3, fp);
            let grain = fbm(seed.wrapping_add(11), p, 3.0, 6, fp);
            let v = (0.17 + 0.14 * patches) * (0.6 + 0.8 * grain) * m.b;
            let (x, y) = (hit.point.x, hit.point.y.abs());
            // Markings 0.12 m wide: dashed centre line 3 m on / 3 m off
            // (German urban "Leitlinie"), lane lines between the lanes of one direction 3 m
            // on / 6 m off (RMS 1980), solid lane edge at the parking strip or shoulder.
            let lanes = m.a.max(1.0) as usize;
            let centre = y < 0.06 && x.rem_euclid(6.0) < 3.0;
            let lane_line = x.rem_euclid(9.0) < 3.0
                && (1..lanes).any(|k| (y - k as f64 * LANE_WIDTH).abs() < 0.06);
            let edge = (y - lanes as f64 * LANE_WIDTH).abs() < 0.06;
            if centre || lane_line || edge {
                (gray(0.70 + 0.15 * grain), 0.75)
            } else {
                ([v, v, v * 1.04], 0.10 + 0.1 * grain)
            }
        }
        Kind::Sidewalk => {
            // 0.3 m paving slabs with 1.5 cm joints.
            let tile = 0.3;
            let (u, w) = (hit.point.x / tile, hit.point.y / tile);
            let (iu, iw) = (u.floor(), w.floor());
            let (fu, fw) = ((u - iu) as f32, (w - iw) as f32);
            let tone = 0.42 + 0.16 * (cell_hash(seed, iu as i32, iw as i32) - 0.5);
            let fine = fbm(seed.wrapping_add(3), p, 4.0, 5, fp);
            let joint_frac = 0.05;
            let grout = 0.26;
            let sharp = if fu < joint_frac || fw < joint_frac {
                grout
            } else {
                tone
            };
            let avg = tone + (grout - tone) * (2.0 * joint_frac);
            let r = resolve(fp, tile as f32);
            let v = (avg + (sharp - avg) * r) * (0.75 + 0.5 * fine);
            ([v * 1.03, v * 0.98, v * 0.92], 0.3)
        }
        Kind::Kerb => {
            let v = 0.55 * (0.7 + 0.6 * fbm(seed.wrapping_add(5), p, 3.0, 5, fp));
            (gray(v), 0.35)
        }
        Kind::Verge => {
            let g = fbm(seed.wrapping_add(7), p, 1.5, 6, fp);
            let soil = fbm(seed.wrapping_add(8), p, 0.2, 2, fp);
            let c = mix(
                [0.20, 0.32, 0.11],
                [0.36, 0.29, 0.20],
                ((soil - 0.45) * 4.0).clamp(0.0, 1.0),
            );
            (scale(c, 0.5 + g), 0.2)
        }
        Kind::Facade => facade(hit, p, fp),
        Kind::CarBody => car_body(hit, l, fp),
        Kind::CarCabin => car_cabin(hit, l, fp),
        Kind::Cargo => cargo(hit, l, fp),
        Kind::Concrete => {
            // Cast concrete with formwork joints every 1.2 m.
            let n = fbm(seed, p, 1.0, 5, fp);
            let joint = (p[0].rem_euclid(1.2) < 0.03 || p[2].rem_euclid(1.2) < 0.03) as u8 as f32;
            let sharp = 1.0 - 0.25 * joint * resolve(fp, 1.2);
            (scale(m.color, (0.75 + 0.5 * n) * sharp), 0.3)
        }
        Kind::Metal => {
            let n = fbm(seed, p, 1.5, 4, fp);
            (scale(m.color, 0.8 + 0.4 * n), 0.5)
        }
        Kind::Trunk => {
            // Bark: stretched along the trunk.
            let q = [p[0] * 6.0, p[1] * 6.0, p[2]];
            let n = fbm(seed, q, 1.0, 5, fp * 6.0);
            (scale(m.color, 0.55 + 0.9 * n), 0.2)
        }
        Kind::Foliage => {
            let g = fbm(seed, p, 1.5, 6, fp);
            let y = fbm(seed.wrapping_add(1), p, 0.5, 2, fp);
            (
                scale(mix(m.color, [0.35, 0.38, 0.10], y * 0.5), 0.3 + 1.3 * g),
                0.25,
            )
        }
    };
    SurfaceSample {
        albedo,
        reflectance: reflectance.clamp(0.0, 1.0),
    }
}

fn facade(hit: &Hit, p: [f32; 3], fp: f32) -> ([f32; 3], f32) {
    let m = &hit.mat;
    let seed = m.seed;
    let ln = hit.local_normal;
    if ln.z.abs() > 0.5 {
        let v = 0.28 * (0.7 + 0.6 * fbm(seed, p, 1.0, 4, fp));
        return (gray(v), 0.2);
    }
    // Coordinates on the face: `h` along it from the box corner, `z` up.
    let (h, face_len) = if ln.y.abs() > 0.5 {
        (hit.local.x + hit.half.x, 2.0 * hit.half.x)
    } else {
        (hit.local.y + hit.half.y, 2.0 * hit.half.y)
    };
    let (h, face_len, z) = (h as f32, face_len as f32, p[2]);
    let dirt = 0.8 + 0.4 * fbm(seed.wrapping_add(1), p, 0.4, 3, fp);
    let grain = 0.85 + 0.3 * fbm(seed.wrapping_add(2), p, 6.0, 4, fp);
    let mut wall = scale(m.color, dirt * grain);
    if m.style == 1 {
        // Brick: 0.24 x 0.075 m courses, half-bond, light mortar.
        let row = (z / 0.075).floor();
        let off = if (row as i32) % 2 == 0 { 0.0 } else { 0.12 };
        let col = ((h + off) / 0.24).floor();
        let fz = z / 0.075 - row;
        let fh = (h + off) / 0.24 - col;
        let tone = 0.85 + 0.3 * cell_hash(seed, col as i32, row as i32);
        let mortar = [0.78, 0.75, 0.70];
        let brick = scale(wall, tone);
        let sharp = if fz < 0.15 || fh < 0.05 {
            mortar
        } else {
            brick
        };
        let avg = mix(scale(wall, 1.0), mortar, 0.2);
        wall = mix(avg, sharp, resolve(fp, 0.075));
    }
    let (sx, fh) = (m.a, m.b);
    let floor_i = (z / fh).floor();
    let cz = z - floor_i * fh;
    let col_i = (h / sx).floor();
    let cu = h - col_i * sx - sx / 2.0;
    let (half_w, half_h) = if floor_i < 1.0 {
        (sx * 0.36, fh * 0.33)
    } else {
        (sx * 0.22, fh * 0.25)
    };
    let in_face = h > 0.6 && h < face_len - 0.6;
    if in_face && cu.abs() < half_w && (cz - fh * 0.55).abs() < half_h {
        let frame = 0.07;
        if cu.abs() > half_w - frame || (cz - fh * 0.55).abs() > half_h - frame {
            return ([0.86, 0.85, 0.82], 0.4);
        }
        let tone = cell_hash(seed ^ 0x77, col_i as i32, floor_i as i32);
        let glass = if tone > 0.85 {
            [0.55, 0.50, 0.36]
        } else {
            [0.10, 0.13, 0.18]
        };
        let curtain = 0.6 + 0.8 * fbm(seed.wrapping_add(3), p, 2.0, 3, fp);
        return (scale(glass, curtain * (0.8 + 0.4 * tone)), 0.05);
    }
    if floor_i >= 1.0 && cz < 0.18 {
        wall = scale(wall, 0.75);
    }
    (wall, 0.3)
}

fn car_body(hit: &Hit, l: [f32; 3], fp: f32) -> ([f32; 3], f32) {
    let m = &hit.mat;
    let ln = hit.local_normal;
    let (hx, hy, hz) = (hit.half.x as f32, hit.half.y as f32, hit.half.z as f32);
    let paint = scale(m.color, 0.75 + 0.5 * fbm(m.seed, l, 1.5, 5, fp));
    if l[2] < -hz + 0.12 {
        return (gray(0.07), 0.1);
    }
    if ln.x.abs() > 0.5 {
        let ay = l[1].abs();
        if ay > hy - 0.45 && ay < hy - 0.1 && l[2] > 0.05 && l[2] < 0.2 {
            let light = if ln.x > 0.0 {
                [0.95, 0.92, 0.75]
            } else {
                [0.8, 0.08, 0.05]
            };
            return (light, 0.9);
        }
        if ay < 0.26 && l[2] > -0.17 && l[2] < -0.05 {
            return ([0.92, 0.92, 0.9], 0.95);
        }
    } else if ln.y.abs() > 0.5 {
        // Tyres under the wheel arches, door seams.
        for wx in [-0.62 * hx, 0.62 * hx] {
            let (dx, dz) = (l[0] - wx, l[2] + hz);
            if dx * dx + dz * dz < 0.38 * 0.38 {
                return (gray(0.05), 0.05);
            }
        }
        if (l[0] - 0.05 * hx).abs() < 0.015 || (l[0] + 0.4 * hx).abs() < 0.015 {
            return (scale(paint, 0.5), 0.4);
        }
    }
    (paint, 0.5)
}

fn car_cabin(hit: &Hit, l: [f32; 3], fp: f32) -> ([f32; 3], f32) {
    let m = &hit.mat;
    let ln = hit.local_normal;
    let (hx, hy, hz) = (hit.half.x as f32, hit.half.y as f32, hit.half.z as f32);
    let paint = scale(m.color, 0.8 + 0.4 * fbm(m.seed, l, 1.5, 4, fp));
    let glass_here = if ln.y.abs() > 0.5 {
        l[0].abs() < hx - 0.12 && l[2] > -hz + 0.04
    } else if ln.x.abs() > 0.5 {
        l[1].abs() < hy - 0.1 && l[2] > -hz + 0.04
    } else {
        false
    };
    if glass_here {
        let sheen = 0.7 + 0.6 * fbm(m.seed.wrapping_add(9), l, 1.0, 3, fp);
        return (scale([0.09, 0.11, 0.14], sheen), 0.05);
    }
    (paint, 0.5)
}

fn cargo(hit: &Hit, l: [f32; 3], fp: f32) -> ([f32; 3], f32) {
    let m = &hit.mat;
    let ln = hit.local_normal;
    let paint = scale(m.color, 0.8 + 0.4 * fbm(m.seed, l, 0.8, 4, fp));
    if ln.z.abs() > 0.5 {
        return (scale(paint, 0.8), 0.4);
    }
    // Vertical ribs every 0.45 m along the side faces, a dark rail along the bottom.
    let along = if ln.y.abs() > 0.5 { l[0] } else { l[1] };
    if l[2] < -(hit.half.z as f32) + 0.1 {
        return (gray(0.12), 0.2);
    }
    let rib = (along.rem_euclid(0.45) < 0.05) as u8 as f32 * resolve(fp, 0.45);
    let grime = 0.85 + 0.3 * fbm(m.seed.wrapping_add(4), l, 0.3, 3, fp);
    (scale(paint, (1.0 - 0.3 * rib) * grime), 0.6)
}

/// Sky colour for a unit direction (world frame): a horizon-to-zenith
/// gradient with clouds. Depends on the direction only, like a sky at infinity.
pub fn sky(seed: u32, d: Vec3) -> [f32; 3] {
    let e = d.z as f32;
    let t = (e / 0.5).clamp(0.0, 1.0);
    let base = mix(
        [0.78, 0.84, 0.92],
        [0.38, 0.56, 0.86],
        t * t * (3.0 - 2.0 * t),
    );
    if d.z <= 0.02 {
        return base;
    }
    let q = [(d.x / d.z) as f32 * 0.8, (d.y / d.z) as f32 * 0.8, 0.0];
    let c = fbm(seed, q, 0.5, 5, 1e-3);
    let cloud = ((c - 0.5) * 4.0).clamp(0.0, 1.0);
    mix(base, [0.95, 0.95, 0.96], cloud * 0.8)
}
