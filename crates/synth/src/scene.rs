//! The street world: analytic primitives, a bounding-volume hierarchy over
//! the static ones, the per-drive layout and world-anchored textures.
//!
//! World frame: x along the street, y to the left, z up, road at z = 0.
//! Textures are functions of a point on the surface in a frame fixed to the
//! surface (the world for static things, the car body for moving cars), so a
//! surface point has the same colour from every frame.

use crate::math::Vec3;
use crate::noise::{cell_hash, fbm, Rng};

/// Lane width, metres (German urban lanes, RASt 06: 3.25-3.5 m).
pub const LANE_WIDTH: f64 = 3.5;
/// Kerb upstand, metres (typical German kerb: 0.10-0.15 m).
pub const KERB_HEIGHT: f64 = 0.15;
/// Camera rays that hit nothing closer than this see sky, metres. Far
/// enough that the road reaches the horizon band, near enough for f32 depth.
pub const MAX_CAMERA_DEPTH: f64 = 1000.0;
/// Nearest accepted hit along a ray (self-intersection guard), metres.
const T_MIN: f64 = 1e-4;

/// What a surface is made of; selects its texture and lidar reflectance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Road,
    Kerb,
    Sidewalk,
    Verge,
    Facade,
    CarBody,
    CarCabin,
    Metal,
    Trunk,
    Foliage,
}

/// Texture parameters of a primitive.
#[derive(Debug, Clone, Copy)]
pub struct Material {
    pub kind: Kind,
    pub color: [f32; 3],
    pub seed: u32,
    /// Kind-specific sizes: facades use (window spacing, floor height).
    pub a: f32,
    pub b: f32,
    /// Kind-specific style: facades 0 = plaster, 1 = brick.
    pub style: u8,
}

impl Material {
    fn new(kind: Kind, color: [f32; 3], seed: u32) -> Self {
        Self {
            kind,
            color,
            seed,
            a: 0.0,
            b: 0.0,
            style: 0,
        }
    }
}

/// An analytic primitive.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// A box yawed about +z: `half` extents in its own frame, rotation
    /// (cos, sin) of the yaw.
    Box {
        center: Vec3,
        half: Vec3,
        cos: f64,
        sin: f64,
    },
    /// A vertical cylinder with a top cap.
    Cylinder {
        cx: f64,
        cy: f64,
        r: f64,
        z0: f64,
        z1: f64,
    },
    Sphere {
        center: Vec3,
        r: f64,
    },
}

#[derive(Debug, Clone, Copy)]
pub struct Prim {
    pub shape: Shape,
    pub mat: Material,
    pub moving: bool,
}

/// A nearest hit with everything shading needs.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// Ray parameter: the hit is `origin + t * dir` (dir need not be unit).
    pub t: f64,
    pub point: Vec3,
    /// Unit outward normal, world frame.
    pub normal: Vec3,
    /// The hit in the primitive's own frame (box/cylinder/sphere centre).
    pub local: Vec3,
    pub local_normal: Vec3,
    /// Box half extents (zero for other shapes).
    pub half: Vec3,
    pub mat: Material,
    pub moving: bool,
}

fn yaw_box(center: Vec3, half: Vec3, yaw: f64) -> Shape {
    let (sin, cos) = yaw.sin_cos();
    Shape::Box {
        center,
        half,
        cos,
        sin,
    }
}

impl Shape {
    fn aabb(&self) -> ([f64; 3], [f64; 3]) {
        match *self {
            Shape::Box {
                center,
                half,
                cos,
                sin,
            } => {
                let ex = cos.abs() * half.x + sin.abs() * half.y;
                let ey = sin.abs() * half.x + cos.abs() * half.y;
                (
                    [center.x - ex, center.y - ey, center.z - half.z],
                    [center.x + ex, center.y + ey, center.z + half.z],
                )
            }
            Shape::Cylinder { cx, cy, r, z0, z1 } => ([cx - r, cy - r, z0], [cx + r, cy + r, z1]),
            Shape::Sphere { center, r } => (
                [center.x - r, center.y - r, center.z - r],
                [center.x + r, center.y + r, center.z + r],
            ),
        }
    }

    /// Nearest entry `t` in (T_MIN, t_max) and the local-frame normal.
    fn intersect(&self, o: Vec3, d: Vec3, t_max: f64) -> Option<(f64, Vec3)> {
        match *self {
            Shape::Box {
                center,
                half,
                cos,
                sin,
            } => {
                let q = o - center;
                let ol = [cos * q.x + sin * q.y, -sin * q.x + cos * q.y, q.z];
                let dl = [cos * d.x + sin * d.y, -sin * d.x + cos * d.y, d.z];
                let h = [half.x, half.y, half.z];
                let mut t_near = f64::NEG_INFINITY;
                let mut t_far = f64::INFINITY;
                let mut axis = 0;
                let mut sign = 1.0;
                for i in 0..3 {
                    if dl[i].abs() < 1e-300 {
                        if ol[i].abs() > h[i] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / dl[i];
                    let t1 = (-h[i] - ol[i]) * inv;
                    let t2 = (h[i] - ol[i]) * inv;
                    let (lo, hi, s) = if t1 < t2 {
                        (t1, t2, -1.0)
                    } else {
                        (t2, t1, 1.0)
                    };
                    if lo > t_near {
                        t_near = lo;
                        axis = i;
                        sign = s;
                    }
                    t_far = t_far.min(hi);
                }
                if t_near > t_far || t_near <= T_MIN || t_near >= t_max {
                    return None;
                }
                let mut n = [0.0; 3];
                n[axis] = sign;
                Some((t_near, Vec3::new(n[0], n[1], n[2])))
            }
            Shape::Cylinder { cx, cy, r, z0, z1 } => {
                let mut best: Option<(f64, Vec3)> = None;
                let (qx, qy) = (o.x - cx, o.y - cy);
                let a = d.x * d.x + d.y * d.y;
                if a > 1e-300 {
                    let b = qx * d.x + qy * d.y;
                    let c = qx * qx + qy * qy - r * r;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        let z = o.z + t * d.z;
                        if t > T_MIN && t < t_max && z >= z0 && z <= z1 {
                            let n = Vec3::new(qx + t * d.x, qy + t * d.y, 0.0) * (1.0 / r);
                            best = Some((t, n));
                        }
                    }
                }
                if d.z < 0.0 && o.z > z1 {
                    let t = (z1 - o.z) / d.z;
                    let (px, py) = (qx + t * d.x, qy + t * d.y);
                    if t > T_MIN && t < best.map_or(t_max, |b| b.0) && px * px + py * py <= r * r {
                        best = Some((t, Vec3::new(0.0, 0.0, 1.0)));
                    }
                }
                best
            }
            Shape::Sphere { center, r } => {
                let q = o - center;
                let a = d.dot(d);
                let b = q.dot(d);
                let c = q.dot(q) - r * r;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                if t <= T_MIN || t >= t_max {
                    return None;
                }
                Some((t, (q + d * t) * (1.0 / r)))
            }
        }
    }

    /// Completes a hit: world point, world normal and local coordinates.
    fn hit(&self, o: Vec3, d: Vec3, t: f64, ln: Vec3, prim: &Prim) -> Hit {
        let point = o + d * t;
        let (local, normal, half) = match *self {
            Shape::Box {
                center,
                half,
                cos,
                sin,
            } => {
                let q = point - center;
                let local = Vec3::new(cos * q.x + sin * q.y, -sin * q.x + cos * q.y, q.z);
                let normal = Vec3::new(cos * ln.x - sin * ln.y, sin * ln.x + cos * ln.y, ln.z);
                (local, normal, half)
            }
            Shape::Cylinder { cx, cy, .. } => (point - Vec3::new(cx, cy, 0.0), ln, Vec3::default()),
            Shape::Sphere { center, .. } => (point - center, ln, Vec3::default()),
        };
        Hit {
            t,
            point,
            normal,
            local,
            local_normal: ln,
            half,
            mat: prim.mat,
            moving: prim.moving,
        }
    }
}

/// A BVH node: internal nodes have `count == 0`, children `index + 1` and `right`.
#[derive(Debug, Clone)]
struct Node {
    min: [f64; 3],
    max: [f64; 3],
    start: u32,
    count: u32,
    right: u32,
}

/// A bounding-volume hierarchy (median split on the widest centroid axis).
#[derive(Debug, Clone, Default)]
struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
}

const LEAF_SIZE: usize = 2;

impl Bvh {
    fn build(prims: &[Prim]) -> Self {
        let boxes: Vec<_> = prims.iter().map(|p| p.shape.aabb()).collect();
        let mut order: Vec<u32> = (0..prims.len() as u32).collect();
        let mut nodes = Vec::new();
        if !prims.is_empty() {
            Self::build_node(&boxes, &mut order, 0, &mut nodes);
        }
        Self { nodes, order }
    }

    fn build_node(
        boxes: &[([f64; 3], [f64; 3])],
        order: &mut [u32],
        start: usize,
        nodes: &mut Vec<Node>,
    ) -> usize {
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        let mut cmin = [f64::INFINITY; 3];
        let mut cmax = [f64::NEG_INFINITY; 3];
        for &i in order.iter() {
            let (lo, hi) = boxes[i as usize];
            for k in 0..3 {
                min[k] = min[k].min(lo[k]);
                max[k] = max[k].max(hi[k]);
                let c = 0.5 * (lo[k] + hi[k]);
                cmin[k] = cmin[k].min(c);
                cmax[k] = cmax[k].max(c);
            }
        }
        let index = nodes.len();
        nodes.push(Node {
            min,
            max,
            start: start as u32,
            count: order.len() as u32,
            right: 0,
        });
        if order.len() <= LEAF_SIZE {
            return index;
        }
        let axis = (0..3)
            .max_by(|&a, &b| (cmax[a] - cmin[a]).total_cmp(&(cmax[b] - cmin[b])))
            .unwrap_or(0);
        order.sort_by(|&a, &b| {
            let ca = boxes[a as usize].0[axis] + boxes[a as usize].1[axis];
            let cb = boxes[b as usize].0[axis] + boxes[b as usize].1[axis];
            ca.total_cmp(&cb).then(a.cmp(&b))
        });
        let mid = order.len() / 2;
        let (left, right) = order.split_at_mut(mid);
        nodes[index].count = 0;
        Self::build_node(boxes, left, start, nodes);
        let r = Self::build_node(boxes, right, start + mid, nodes);
        nodes[index].right = r as u32;
        index
    }

    /// Nearest hit among `prims`: (t, prim index, local normal).
    fn trace(&self, prims: &[Prim], o: Vec3, d: Vec3, t_max: f64) -> Option<(f64, usize, Vec3)> {
        if self.nodes.is_empty() {
            return None;
        }
        let inv = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
        let oa = [o.x, o.y, o.z];
        let mut best: Option<(f64, usize, Vec3)> = None;
        let mut best_t = t_max;
        slab(&self.nodes[0].min, &self.nodes[0].max, &oa, &inv, best_t)?;
        // Stack of (node, entry t); children are visited nearest first.
        let mut stack = [(0u32, 0f64); 64];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let (ni, t_entry) = stack[sp];
            if t_entry > best_t {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let s = node.start as usize;
                for &pi in &self.order[s..s + node.count as usize] {
                    let pi = pi as usize;
                    if let Some((t, n)) = prims[pi].shape.intersect(o, d, best_t) {
                        best_t = t;
                        best = Some((t, pi, n));
                    }
                }
            } else {
                let (a, b) = (ni + 1, node.right);
                let ta = slab(
                    &self.nodes[a as usize].min,
                    &self.nodes[a as usize].max,
                    &oa,
                    &inv,
                    best_t,
                );
                let tb = slab(
                    &self.nodes[b as usize].min,
                    &self.nodes[b as usize].max,
                    &oa,
                    &inv,
                    best_t,
                );
                match (ta, tb) {
                    (Some(ta), Some(tb)) => {
                        let (near, far) = if ta <= tb {
                            ((a, ta), (b, tb))
                        } else {
                            ((b, tb), (a, ta))
                        };
                        stack[sp] = far;
                        stack[sp + 1] = near;
                        sp += 2;
                    }
                    (Some(ta), None) => {
                        stack[sp] = (a, ta);
                        sp += 1;
                    }
                    (None, Some(tb)) => {
                        stack[sp] = (b, tb);
                        sp += 1;
                    }
                    (None, None) => {}
                }
            }
        }
        best
    }
}

/// Ray / axis-aligned box overlap on (0, t_max): the entry parameter.
#[inline]
fn slab(min: &[f64; 3], max: &[f64; 3], o: &[f64; 3], inv: &[f64; 3], t_max: f64) -> Option<f64> {
    let mut t0 = 0.0f64;
    let mut t1 = t_max;
    for k in 0..3 {
        let a = (min[k] - o[k]) * inv[k];
        let b = (max[k] - o[k]) * inv[k];
        // f64::min/max drop a NaN (0 * inf on a face), keeping the other bound.
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 <= t1).then_some(t0)
}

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
    bvh: Bvh,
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
            let v = (0.17 + 0.14 * patches) * (0.6 + 0.8 * grain);
            let (x, y) = (hit.point.x, hit.point.y.abs());
            // Markings 0.12 m wide: dashed centre line 3 m on / 3 m off
            // (German urban "Leitlinie"), solid lane edge at the parking strip.
            let centre = y < 0.06 && x.rem_euclid(6.0) < 3.0;
            let edge = (y - LANE_WIDTH).abs() < 0.06;
            if centre || edge {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_hit_from_outside_reports_entry_face() {
        let b = yaw_box(Vec3::new(10.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 1.0), 0.0);
        let (t, n) = b
            .intersect(Vec3::default(), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .expect("hits");
        assert!((t - 9.0).abs() < 1e-12);
        assert_eq!(n, Vec3::new(-1.0, 0.0, 0.0));
    }

    #[test]
    fn yawed_box_is_rotated() {
        // A thin slab rotated 90° about z becomes a wall across the x axis.
        let b = yaw_box(
            Vec3::new(5.0, 0.0, 0.0),
            Vec3::new(2.0, 0.1, 1.0),
            std::f64::consts::FRAC_PI_2,
        );
        let (t, _) = b
            .intersect(Vec3::default(), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .expect("hits");
        assert!((t - 4.9).abs() < 1e-9, "{t}");
        assert!(b
            .intersect(Vec3::new(0.0, 1.0, 0.0), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .is_some());
        assert!(b
            .intersect(Vec3::new(0.0, 2.5, 0.0), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .is_none());
    }

    #[test]
    fn cylinder_and_sphere_distances() {
        let c = Shape::Cylinder {
            cx: 5.0,
            cy: 0.0,
            r: 1.0,
            z0: 0.0,
            z1: 3.0,
        };
        let (t, _) = c
            .intersect(Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .expect("hits");
        assert!((t - 4.0).abs() < 1e-12);
        assert!(c
            .intersect(Vec3::new(0.0, 0.0, 4.0), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .is_none());
        let s = Shape::Sphere {
            center: Vec3::new(0.0, 0.0, 10.0),
            r: 2.0,
        };
        let (t, _) = s
            .intersect(Vec3::default(), Vec3::new(0.0, 0.0, 2.0), 100.0)
            .expect("hits");
        assert!(
            (t - 4.0).abs() < 1e-12,
            "unnormalised direction: t in units of |d|"
        );
    }

    #[test]
    fn bvh_agrees_with_brute_force() {
        let mut rng = Rng::new(5);
        let w = World::generate(&mut rng, 0.0, 80.0, 10.0, true);
        let mut r = Rng::new(9);
        for _ in 0..500 {
            let o = Vec3::new(r.range(0.0, 80.0), r.range(-1.5, 1.5), r.range(0.5, 2.0));
            let d = Vec3::new(r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-0.5, 0.5));
            let fast = w.bvh.trace(&w.prims, o, d, 200.0).map(|h| h.0);
            let slow = w
                .prims
                .iter()
                .filter_map(|p| p.shape.intersect(o, d, 200.0).map(|h| h.0))
                .min_by(f64::total_cmp);
            assert_eq!(fast, slow, "ray {o:?} {d:?}");
        }
    }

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
