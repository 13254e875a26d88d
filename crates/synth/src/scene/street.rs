//! The street layout (road, kerbs, facades, cars, lamps, trees) and the world a drive traces.

use super::bvh::Bvh;
use super::material::{Kind, Material};
use super::shapes::{yaw_box, Hit, Prim, Shape, T_MIN};
use crate::math::Vec3;
use crate::noise::Rng;

/// Lane width, metres (German urban lanes, RASt 06: 3.25-3.5 m).
pub const LANE_WIDTH: f64 = 3.5;
/// Kerb upstand, metres (typical German kerb: 0.10-0.15 m).
pub const KERB_HEIGHT: f64 = 0.15;
/// Camera rays that hit nothing closer than this see sky, metres. Far
/// enough that the road reaches the horizon band, near enough for f32 depth.
pub const MAX_CAMERA_DEPTH: f64 = 1000.0;

/// Street cross-section (symmetric road, per-side sidewalks).
#[derive(Debug, Clone)]
pub struct Street {
    /// Half width of the carriageway, kerb to kerb, metres.
    pub road_half: f64,
    /// Sidewalk widths, [right (y < 0), left (y > 0)], metres.
    pub sidewalk: [f64; 2],
    pub seed: u32,
}

/// A car driving along the street at constant speed.
#[derive(Debug, Clone)]
pub struct MovingCar {
    pub x0: f64,
    pub y: f64,
    /// Velocity along +x, m/s (negative: oncoming).
    pub speed: f64,
    pub length: f64,
    pub width: f64,
    pub color: [f32; 3],
    pub seed: u32,
}

impl MovingCar {
    /// The car's primitives at time `t`.
    pub fn prims(&self, t: f64) -> [Prim; 2] {
        let yaw = if self.speed < 0.0 {
            std::f64::consts::PI
        } else {
            0.0
        };
        car_prims(
            Vec3::new(self.x0 + self.speed * t, self.y, 0.0),
            self.length,
            self.width,
            yaw,
            self.color,
            self.seed,
            true,
        )
    }
}

/// Body and cabin boxes of a car standing on the road at `base`.
fn car_prims(
    base: Vec3,
    len: f64,
    width: f64,
    yaw: f64,
    color: [f32; 3],
    seed: u32,
    moving: bool,
) -> [Prim; 2] {
    // Body 0.18..1.0 m, cabin 1.0..1.45 m: a compact car (VW Golf: 4.26 x 1.80 x 1.45 m).
    let (s, c) = yaw.sin_cos();
    let cabin_off = -0.08 * len;
    let body = Prim {
        shape: yaw_box(
            base + Vec3::new(0.0, 0.0, 0.59),
            Vec3::new(len / 2.0, width / 2.0, 0.41),
            yaw,
        ),
        mat: Material::new(Kind::CarBody, color, seed),
        moving,
    };
    let cabin = Prim {
        shape: yaw_box(
            base + Vec3::new(c * cabin_off, s * cabin_off, 1.225),
            Vec3::new(0.28 * len, width / 2.0 - 0.06, 0.225),
            yaw,
        ),
        mat: Material::new(Kind::CarCabin, color, seed ^ 0xCAB1),
        moving,
    };
    [body, cabin]
}

/// One drive's world.
#[derive(Debug, Clone)]
pub struct World {
    pub street: Street,
    pub prims: Vec<Prim>,
    pub(super) bvh: Bvh,
    pub cars: Vec<MovingCar>,
    /// Unit vector towards the sun.
    pub sun: Vec3,
    pub sky_seed: u32,
}

const CAR_COLORS: [[f32; 3]; 8] = [
    [0.75, 0.08, 0.06],
    [0.10, 0.20, 0.55],
    [0.85, 0.85, 0.82],
    [0.12, 0.12, 0.13],
    [0.55, 0.57, 0.60],
    [0.15, 0.38, 0.18],
    [0.80, 0.55, 0.10],
    [0.35, 0.22, 0.12],
];

const WALL_COLORS: [[f32; 3]; 8] = [
    [0.82, 0.76, 0.62],
    [0.70, 0.45, 0.32],
    [0.85, 0.84, 0.80],
    [0.60, 0.62, 0.66],
    [0.78, 0.62, 0.45],
    [0.55, 0.30, 0.22],
    [0.88, 0.80, 0.70],
    [0.66, 0.70, 0.60],
];

fn pick(rng: &mut Rng, colors: &[[f32; 3]]) -> [f32; 3] {
    let c = colors[rng.int(0, colors.len() as u64 - 1) as usize];
    let j = rng.range(0.9, 1.1) as f32;
    c.map(|v| (v * j).min(1.0))
}

impl World {
    /// Lays out a street covering x in [x_min, x_max]. `ego_speed` (m/s) and
    /// `ego_y` place same-direction traffic ahead of the ego car.
    pub fn generate(
        rng: &mut Rng,
        x_min: f64,
        x_max: f64,
        ego_speed: f64,
        moving_cars: bool,
    ) -> Self {
        // Carriageway: two lanes plus a parking strip each side (2.0-2.4 m, RASt 06).
        let parking = rng.range(2.0, 2.4);
        let road_half = LANE_WIDTH + parking;
        let street = Street {
            road_half,
            sidewalk: [rng.range(2.5, 4.0), rng.range(2.5, 4.0)],
            seed: rng.next_u64() as u32,
        };
        let mut prims = Vec::new();
        for side in 0..2 {
            let s = if side == 0 { -1.0 } else { 1.0 };
            let facade = road_half + street.sidewalk[side];
            // Street-front buildings, then a back row filling the gaps.
            for (offset, len_range, h_range, gap_p) in [
                (0.0, (7.0, 24.0), (6.0, 20.0), 0.3),
                (rng.range(16.0, 24.0), (15.0, 40.0), (10.0, 30.0), 0.15),
            ] {
                let mut x = x_min - 20.0;
                while x < x_max {
                    if rng.chance(gap_p) {
                        x += rng.range(2.0, 8.0);
                    }
                    let len = rng.range(len_range.0, len_range.1);
                    let setback = if rng.chance(0.3) {
                        rng.range(0.3, 2.0)
                    } else {
                        0.0
                    };
                    let depth = rng.range(8.0, 14.0);
                    let h = rng.range(h_range.0, h_range.1);
                    let y0 = facade + offset + setback;
                    let mut mat =
                        Material::new(Kind::Facade, pick(rng, &WALL_COLORS), rng.next_u64() as u32);
                    mat.a = rng.range(2.2, 3.5) as f32;
                    mat.b = rng.range(2.9, 3.6) as f32;
                    mat.style = u8::from(rng.chance(0.4));
                    prims.push(Prim {
                        shape: yaw_box(
                            Vec3::new(x + len / 2.0, s * (y0 + depth / 2.0), h / 2.0),
                            Vec3::new(len / 2.0, depth / 2.0, h / 2.0),
                            0.0,
                        ),
                        mat,
                        moving: false,
                    });
                    x += len;
                }
            }
            // Parked cars in the parking strip.
            let mut x = x_min + rng.range(0.0, 5.0);
            while x < x_max {
                if rng.chance(0.3) {
                    x += rng.range(5.0, 20.0);
                }
                let len = rng.range(3.8, 4.8);
                let width = rng.range(1.7, 1.9);
                let yaw = rng.range(-0.03, 0.03)
                    + if rng.chance(0.5) {
                        std::f64::consts::PI
                    } else {
                        0.0
                    };
                let color = pick(rng, &CAR_COLORS);
                let base = Vec3::new(x + len / 2.0, s * (LANE_WIDTH + parking / 2.0), 0.0);
                prims.extend(car_prims(
                    base,
                    len,
                    width,
                    yaw,
                    color,
                    rng.next_u64() as u32,
                    false,
                ));
                x += len + rng.range(0.6, 3.0);
            }
            // Street lamps at the kerb: a pole, an arm over the road, a head.
            let metal = Material::new(Kind::Metal, [0.42, 0.44, 0.47], rng.next_u64() as u32);
            let pole_y = s * (road_half + 0.45);
            let mut poles = Vec::new();
            let mut x = x_min + rng.range(0.0, 10.0);
            while x < x_max {
                let h = rng.range(6.5, 8.0);
                poles.push(x);
                prims.push(Prim {
                    shape: Shape::Cylinder {
                        cx: x,
                        cy: pole_y,
                        r: 0.09,
                        z0: 0.0,
                        z1: h,
                    },
                    mat: metal,
                    moving: false,
                });
                prims.push(Prim {
                    shape: yaw_box(
                        Vec3::new(x, pole_y - s * 0.9, h - 0.1),
                        Vec3::new(0.06, 0.95, 0.06),
                        0.0,
                    ),
                    mat: metal,
                    moving: false,
                });
                prims.push(Prim {
                    shape: yaw_box(
                        Vec3::new(x, pole_y - s * 1.75, h - 0.2),
                        Vec3::new(0.25, 0.15, 0.08),
                        0.0,
                    ),
                    mat: metal,
                    moving: false,
                });
                x += rng.range(20.0, 32.0);
            }
            // Trees on the sidewalk, clear of the lamps.
            let tree_y = s * (road_half + street.sidewalk[side] * 0.55);
            let mut x = x_min + rng.range(0.0, 8.0);
            while x < x_max {
                if poles.iter().all(|&p| (p - x).abs() > 2.5) && rng.chance(0.75) {
                    let th = rng.range(2.2, 3.2);
                    let r = rng.range(1.3, 2.1);
                    prims.push(Prim {
                        shape: Shape::Cylinder {
                            cx: x,
                            cy: tree_y,
                            r: rng.range(0.12, 0.22),
                            z0: 0.0,
                            z1: th + 0.5 * r,
                        },
                        mat: Material::new(Kind::Trunk, [0.30, 0.22, 0.14], rng.next_u64() as u32),
                        moving: false,
                    });
                    prims.push(Prim {
                        shape: Shape::Sphere {
                            center: Vec3::new(x, tree_y, th + 0.7 * r),
                            r,
                        },
                        mat: Material::new(
                            Kind::Foliage,
                            pick(
                                rng,
                                &[[0.16, 0.33, 0.10], [0.22, 0.36, 0.12], [0.14, 0.28, 0.12]],
                            ),
                            rng.next_u64() as u32,
                        ),
                        moving: false,
                    });
                }
                x += rng.range(9.0, 18.0);
            }
        }
        let mut cars = Vec::new();
        if moving_cars {
            // Oncoming convoy in the left lane, one shared speed so they never overlap.
            let v_on = -rng.range(6.0, 12.0);
            let mut x = rng.range(15.0, 40.0);
            for _ in 0..rng.int(1, 3) {
                cars.push(MovingCar {
                    x0: x,
                    y: LANE_WIDTH / 2.0,
                    speed: v_on,
                    length: rng.range(3.9, 4.8),
                    width: rng.range(1.7, 1.9),
                    color: pick(rng, &CAR_COLORS),
                    seed: rng.next_u64() as u32,
                });
                x += rng.range(15.0, 60.0);
            }
            // Faster traffic ahead in the ego lane: it pulls away, never collides.
            let v_ahead = ego_speed + rng.range(1.5, 4.0);
            let mut x = rng.range(12.0, 25.0);
            for _ in 0..rng.int(0, 2) {
                cars.push(MovingCar {
                    x0: x,
                    y: -LANE_WIDTH / 2.0,
                    speed: v_ahead,
                    length: rng.range(3.9, 4.8),
                    width: rng.range(1.7, 1.9),
                    color: pick(rng, &CAR_COLORS),
                    seed: rng.next_u64() as u32,
                });
                x += rng.range(12.0, 30.0);
            }
        }
        let az = rng.range(0.0, std::f64::consts::TAU);
        let el = rng.range(35f64, 55.0).to_radians();
        let sun = Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let bvh = Bvh::build(&prims);
        Self {
            street,
            prims,
            bvh,
            cars,
            sun,
            sky_seed: rng.next_u64() as u32,
        }
    }

    /// The moving cars' primitives at time `t`.
    pub fn moving_prims(&self, t: f64) -> Vec<Prim> {
        self.cars.iter().flat_map(|c| c.prims(t)).collect()
    }

    /// Nearest hit along `o + t d`, t in (0, t_max), against the ground, the
    /// static primitives and `moving` (this frame's cars).
    pub fn trace(&self, moving: &[Prim], o: Vec3, d: Vec3, t_max: f64) -> Option<Hit> {
        let mut best: Option<Hit> = self.ground(o, d, t_max);
        let mut t_best = best.map_or(t_max, |h| h.t);
        if let Some((t, i, n)) = self.bvh.trace(&self.prims, o, d, t_best) {
            let p = &self.prims[i];
            best = Some(p.shape.hit(o, d, t, n, p));
            t_best = t;
        }
        for p in moving {
            if let Some((t, n)) = p.shape.intersect(o, d, t_best) {
                best = Some(p.shape.hit(o, d, t, n, p));
                t_best = t;
            }
        }
        best
    }

    /// Road (z = 0, |y| < road_half), kerb faces and the raised ground beyond.
    fn ground(&self, o: Vec3, d: Vec3, t_max: f64) -> Option<Hit> {
        let w = self.street.road_half;
        let mut best: Option<(f64, Kind, Vec3)> = None;
        let mut consider = |t: f64, kind: Kind, n: Vec3| {
            if t > T_MIN && t < best.map_or(t_max, |b| b.0) {
                best = Some((t, kind, n));
            }
        };
        let up = Vec3::new(0.0, 0.0, 1.0);
        if d.z < 0.0 {
            let t = -o.z / d.z;
            if (o.y + t * d.y).abs() <= w {
                consider(t, Kind::Road, up);
            }
            if o.z > KERB_HEIGHT {
                let t = (KERB_HEIGHT - o.z) / d.z;
                let y = o.y + t * d.y;
                if y.abs() >= w {
                    let side = usize::from(y > 0.0);
                    let kind = if y.abs() <= w + self.street.sidewalk[side] {
                        Kind::Sidewalk
                    } else {
                        Kind::Verge
                    };
                    consider(t, kind, up);
                }
            }
        }
        if o.y.abs() < w {
            for s in [-1.0, 1.0] {
                if d.y * s > 0.0 {
                    let t = (s * w - o.y) / d.y;
                    let z = o.z + t * d.z;
                    if (0.0..=KERB_HEIGHT).contains(&z) {
                        consider(t, Kind::Kerb, Vec3::new(0.0, -s, 0.0));
                    }
                }
            }
        }
        best.map(|(t, kind, normal)| {
            let point = o + d * t;
            Hit {
                t,
                point,
                normal,
                local: point,
                local_normal: normal,
                half: Vec3::default(),
                mat: Material::new(kind, [0.0; 3], self.street.seed),
                moving: false,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_levels() {
        let w = World::generate(&mut Rng::new(1), 0.0, 10.0, 10.0, false);
        let o = Vec3::new(0.0, 0.0, 1.65);
        let h = w.ground(o, Vec3::new(1.0, 0.0, -0.1), 1e9).expect("road");
        assert_eq!(h.mat.kind, Kind::Road);
        assert!((h.t - 16.5).abs() < 1e-9);
        let y = w.street.road_half + 1.0;
        let h = w
            .ground(o, Vec3::new(0.0, y, -(1.65 - KERB_HEIGHT)), 1e9)
            .expect("sidewalk");
        assert_eq!(h.mat.kind, Kind::Sidewalk);
        assert!((h.t - 1.0).abs() < 1e-9);
    }
}
