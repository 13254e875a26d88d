//! The street layout (road, kerbs, facades, cars, lamps, trees) and the world a drive traces.

use super::bvh::Bvh;
use super::material::{Kind, Material};
use super::shapes::{yaw_box, Hit, Prim, Shape, T_MIN};
use crate::math::Vec3;
use crate::noise::{hash64, Rng};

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
    /// Lanes each way: lane `j` of the ego's direction is centred at `y = −(j + ½) · LANE_WIDTH`.
    pub lanes: usize,
    /// Brightness factor of the asphalt (1: the city's).
    pub road_tone: f32,
}

/// A car driving along the street at constant speed.
#[derive(Debug, Clone)]
pub struct MovingCar {
    pub x0: f64,
    pub y: f64,
    /// Velocity along +x, m/s (negative: oncoming).
    pub speed: f64,
    pub vehicle: Vehicle,
    pub color: [f32; 3],
    pub seed: u32,
}

impl MovingCar {
    /// The car's primitives at time `t`.
    pub fn prims(&self, t: f64) -> Vec<Prim> {
        let yaw = if self.speed < 0.0 {
            std::f64::consts::PI
        } else {
            0.0
        };
        self.vehicle.prims(
            Vec3::new(self.x0 + self.speed * t, self.y, 0.0),
            yaw,
            self.color,
            self.seed,
            true,
        )
    }
}

/// A road vehicle's class and size, metres.
#[derive(Debug, Clone, Copy)]
pub enum Vehicle {
    Car {
        length: f64,
        width: f64,
    },
    /// A panel van: a car-height body, the cab in front, a cargo box over the rest.
    Van {
        length: f64,
        width: f64,
        height: f64,
    },
    /// A rigid truck: chassis, a tall cab, a cargo box behind it.
    Truck {
        length: f64,
        width: f64,
        height: f64,
    },
}

impl Vehicle {
    /// A car, van or truck (1 : 0.25 : 0.3 by weight `truck_share`), sized within the
    /// classes' usual ranges: compact car 3.8-4.8 x 1.7-1.9 m (VW Golf 4.26 x 1.80), panel
    /// van 4.8-5.9 x 1.9-2.05 x 2.2-2.7 m (Mercedes Sprinter), rigid truck 7-12 x 2.5 x 3.2-4
    /// m (EU limits: 2.55 m wide, 4 m high).
    pub fn draw(rng: &mut Rng, truck_share: f64) -> Self {
        let u = rng.unit();
        if u < truck_share {
            Self::Truck {
                length: rng.range(7.0, 12.0),
                width: rng.range(2.45, 2.55),
                height: rng.range(3.2, 4.0),
            }
        } else if u < truck_share * 1.8 {
            Self::Van {
                length: rng.range(4.8, 5.9),
                width: rng.range(1.9, 2.05),
                height: rng.range(2.2, 2.7),
            }
        } else {
            Self::Car {
                length: rng.range(3.8, 4.8),
                width: rng.range(1.7, 1.9),
            }
        }
    }

    pub fn length(&self) -> f64 {
        match *self {
            Self::Car { length, .. } | Self::Van { length, .. } | Self::Truck { length, .. } => {
                length
            }
        }
    }

    /// Primitives of the vehicle standing at `base` (road level, centre), heading `yaw`.
    pub fn prims(
        &self,
        base: Vec3,
        yaw: f64,
        color: [f32; 3],
        seed: u32,
        moving: bool,
    ) -> Vec<Prim> {
        let (s, c) = yaw.sin_cos();
        let along = |offset: f64, z: f64| base + Vec3::new(c * offset, s * offset, z);
        let part = |center: Vec3, half: Vec3, kind: Kind, seed: u32| Prim {
            shape: yaw_box(center, half, yaw),
            mat: Material::new(kind, color, seed),
            moving,
        };
        match *self {
            Self::Car { length, width } => {
                car_prims(base, length, width, yaw, color, seed, moving).to_vec()
            }
            Self::Van {
                length,
                width,
                height,
            } => {
                // Body 0.25..1.1 m; above it the cab (front third) and the cargo box.
                let cab = 0.32 * length;
                let top = (height - 1.1) / 2.0;
                vec![
                    part(
                        base + Vec3::new(0.0, 0.0, 0.675),
                        Vec3::new(length / 2.0, width / 2.0, 0.425),
                        Kind::CarBody,
                        seed,
                    ),
                    part(
                        along(length / 2.0 - cab / 2.0, 1.1 + top),
                        Vec3::new(cab / 2.0, width / 2.0 - 0.04, top),
                        Kind::CarCabin,
                        seed ^ 0xCAB1,
                    ),
                    part(
                        along(-cab / 2.0, 1.1 + top),
                        Vec3::new((length - cab) / 2.0, width / 2.0, top),
                        Kind::Cargo,
                        seed ^ 0xCA60,
                    ),
                ]
            }
            Self::Truck {
                length,
                width,
                height,
            } => {
                // Chassis 0.35..1.25 m; a 2.3 m cab up to 2.9 m; a 0.3 m gap; the cargo box.
                let cab = 2.3;
                let cargo = length - cab - 0.3;
                let cargo_half_z = (height - 1.25) / 2.0;
                vec![
                    part(
                        base + Vec3::new(0.0, 0.0, 0.8),
                        Vec3::new(length / 2.0, width / 2.0 - 0.1, 0.45),
                        Kind::CarBody,
                        seed,
                    ),
                    part(
                        along(length / 2.0 - cab / 2.0, 2.075),
                        Vec3::new(cab / 2.0, width / 2.0, 0.825),
                        Kind::CarCabin,
                        seed ^ 0xCAB1,
                    ),
                    part(
                        along(-length / 2.0 + cargo / 2.0, 1.25 + cargo_half_z),
                        Vec3::new(cargo / 2.0, width / 2.0, cargo_half_z),
                        Kind::Cargo,
                        seed ^ 0xCA60,
                    ),
                ]
            }
        }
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
    /// Shading: albedo times `ambient + sun_strength · max(0, n · sun)`.
    pub ambient: f32,
    pub sun_strength: f32,
    /// Whether a surface hidden from the sun by a primitive gets the ambient light only.
    pub shadows: bool,
}

/// How far a shadow ray looks for an occluder, metres: beyond the tallest building's
/// shadow on a low sun (30 m at 15° elevation reaches ~110 m).
pub const SHADOW_REACH: f64 = 150.0;

/// The city's Lambertian shading, ambient sky light plus sun (unitless, albedo scale; see
/// [`World::ambient`]).
pub const CITY_AMBIENT: f32 = 0.5;
pub const CITY_SUN_STRENGTH: f32 = 0.6;

/// What one drive's street is like, drawn per drive from the synth config's style and
/// randomisation ([`DriveStyle::draw`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DriveStyle {
    pub arterial: bool,
    /// Lanes each way (1 in a city street).
    pub lanes: usize,
    /// The ego car's lane, 0 = next to the centre line.
    pub ego_lane: usize,
    /// Domain randomisation; `None`: the city's look.
    pub appearance: Option<Appearance>,
    /// Congested traffic: a queue of cars, vans and trucks a few metres ahead in the ego
    /// lane, keeping the ego car's pace, and (on arterial roads) the other lanes' queues
    /// nearly gapless, as in KITTI's city drives in rush-hour traffic.
    pub congested: bool,
    /// Vehicles painted in the shares of real cars' colours ([`SURVEY_PAINT`]: four in five
    /// white, grey, black or silver) instead of the palette's even draw.
    pub survey_paint: bool,
}

/// A drive's randomised look (see [`DriveStyle::appearance`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Appearance {
    /// Seed of the per-surface colour changes.
    pub colour_seed: u64,
    pub road_tone: f32,
    pub ambient: f32,
    pub sun_strength: f32,
    /// Sun elevation, radians, and azimuth.
    pub sun_elevation: f64,
    pub sun_azimuth: f64,
    /// Added to the camera's (and every sensor's) height above the road, metres.
    pub height_offset: f64,
}

impl DriveStyle {
    /// The city street of every earlier version: one lane each way, the ego in it, no
    /// randomisation.
    pub fn city() -> Self {
        Self {
            arterial: false,
            lanes: 1,
            ego_lane: 0,
            appearance: None,
            congested: false,
            survey_paint: false,
        }
    }

    /// One drive's style: `style` picks the layout (`Mixed`: a fair coin), `randomize` draws
    /// an [`Appearance`]. Ranges: sun elevation 15-65° (midday to evening at Karlsruhe's
    /// latitude), ambient 0.3-0.6 and sun 0.4-0.9 (overcast to clear), asphalt tone ±35 %,
    /// sensor height −0.25..+0.2 m about KITTI's 1.65 m (saloon to van).
    pub fn draw(rng: &mut Rng, style: crate::WorldStyle, randomize: bool) -> Self {
        let arterial = match style {
            crate::WorldStyle::City => false,
            crate::WorldStyle::Arterial => true,
            crate::WorldStyle::Mixed => rng.chance(0.5),
        };
        let lanes = if arterial { rng.int(2, 3) as usize } else { 1 };
        let ego_lane = rng.int(0, lanes as u64 - 1) as usize;
        let appearance = randomize.then(|| Appearance {
            colour_seed: rng.next_u64(),
            road_tone: rng.range(0.65, 1.35) as f32,
            ambient: rng.range(0.3, 0.6) as f32,
            sun_strength: rng.range(0.4, 0.9) as f32,
            sun_elevation: rng.range(15f64, 65.0).to_radians(),
            sun_azimuth: rng.range(0.0, std::f64::consts::TAU),
            height_offset: rng.range(-0.25, 0.2),
        });
        Self {
            arterial,
            lanes,
            ego_lane,
            appearance,
            congested: false,
            survey_paint: false,
        }
    }

    /// The y of the ego lane's centre.
    pub fn ego_lane_centre(&self) -> f64 {
        lane_centre(self.ego_lane)
    }
}

/// The y of the centre of lane `j` of the ego's direction (`y < 0`).
fn lane_centre(j: usize) -> f64 {
    -(j as f64 + 0.5) * LANE_WIDTH
}

/// The kinds a vehicle's parts are made of (body, cabin, cargo box).
fn vehicle_part(kind: Kind) -> bool {
    matches!(kind, Kind::CarBody | Kind::CarCabin | Kind::Cargo)
}

/// Static kinds whose colour the appearance changes (not the textures fixed by their kind).
fn recolourable(kind: Kind) -> bool {
    matches!(
        kind,
        Kind::Facade
            | Kind::CarBody
            | Kind::CarCabin
            | Kind::Cargo
            | Kind::Trunk
            | Kind::Foliage
            | Kind::Metal
            | Kind::Concrete
    )
}

/// `c` with each channel scaled by 0.8-1.2 and the whole by 0.7-1.2, at most 1.
fn recolour(rng: &mut Rng, c: [f32; 3]) -> [f32; 3] {
    let gain = rng.range(0.7, 1.2);
    c.map(|v| (f64::from(v) * gain * rng.range(0.8, 1.2)).min(1.0) as f32)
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

/// Car paint by share of new cars in Europe, about four in five achromatic (the order and
/// rough shares of Axalta's annual Global Automotive Color Popularity Report: white, grey,
/// black and silver lead, then blue and red).
const SURVEY_PAINT: [([f32; 3], f64); 8] = [
    ([0.85, 0.85, 0.82], 0.25), // white
    ([0.33, 0.34, 0.36], 0.20), // grey
    ([0.05, 0.05, 0.06], 0.20), // black
    ([0.62, 0.63, 0.65], 0.13), // silver
    ([0.10, 0.20, 0.55], 0.10), // blue
    ([0.70, 0.08, 0.06], 0.07), // red
    ([0.35, 0.22, 0.12], 0.03), // brown
    ([0.15, 0.38, 0.18], 0.02), // green
];

/// The survey colour that replaces palette colour `c`, a function of `c` alone so that the
/// parts of one vehicle (which share its drawn colour) stay alike, and no random stream moves.
fn survey_colour(c: [f32; 3]) -> [f32; 3] {
    let bits = c
        .iter()
        .fold(0u64, |h, v| hash64(h ^ u64::from(v.to_bits())));
    let mut left = (bits >> 11) as f64 / (1u64 << 53) as f64;
    let mut paint = SURVEY_PAINT[SURVEY_PAINT.len() - 1].0;
    for (colour, share) in SURVEY_PAINT {
        if left < share {
            paint = colour;
            break;
        }
        left -= share;
    }
    // The palette's ±10 % lightness jitter, from other bits of the same hash.
    let j = 0.9 + 0.2 * (hash64(bits) >> 11) as f32 / (1u64 << 53) as f32;
    paint.map(|v| (v * j).min(1.0))
}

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

/// Unit vector towards a sun at elevation `el` and azimuth `az` (radians, from +x to +y).
fn sun_direction(el: f64, az: f64) -> Vec3 {
    Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

/// A facade: a wall colour, window spacing 2.2-3.5 m, floor height 2.9-3.6 m, plaster or
/// (40 %) brick.
fn facade_material(rng: &mut Rng) -> Material {
    let mut mat = Material::new(Kind::Facade, pick(rng, &WALL_COLORS), rng.next_u64() as u32);
    mat.a = rng.range(2.2, 3.5) as f32;
    mat.b = rng.range(2.9, 3.6) as f32;
    mat.style = u8::from(rng.chance(0.4));
    mat
}

fn pick(rng: &mut Rng, colors: &[[f32; 3]]) -> [f32; 3] {
    let c = colors[rng.int(0, colors.len() as u64 - 1) as usize];
    let j = rng.range(0.9, 1.1) as f32;
    c.map(|v| (v * j).min(1.0))
}

/// A static box aligned with the street.
fn static_box(center: Vec3, half: Vec3, mat: Material) -> Prim {
    Prim {
        shape: yaw_box(center, half, 0.0),
        mat,
        moving: false,
    }
}

/// A building from `x` to `x + len` along the street, its street face at `y_face` (the sign
/// gives the side), `depth` deep away from the street and `h` high.
fn building(x: f64, len: f64, y_face: f64, depth: f64, h: f64, mat: Material) -> Prim {
    let y = y_face + y_face.signum() * depth / 2.0;
    static_box(
        Vec3::new(x + len / 2.0, y, h / 2.0),
        Vec3::new(len / 2.0, depth / 2.0, h / 2.0),
        mat,
    )
}

/// The queue ahead of the ego car in congested traffic: 2-4 vehicles (a third of them vans
/// and trucks) at lane centre `y`, the first one's rear 6-10 m ahead of the camera (the
/// ego's bonnet reaches ~2 m ahead of it), bumper gaps of 2-6 m, all at one speed 0-1 m/s
/// above the ego's mean. The ego's own speed swings by at most ~1.3 m about its mean
/// ([`crate::trajectory::Trajectory`]), so the gap never closes.
fn ego_lane_queue(rng: &mut Rng, ego_speed: f64, y: f64) -> Vec<MovingCar> {
    let speed = ego_speed + rng.range(0.0, 1.0);
    let mut rear = rng.range(6.0, 10.0);
    (0..rng.int(2, 4))
        .map(|_| {
            let vehicle = Vehicle::draw(rng, 0.3);
            let len = vehicle.length();
            let car = MovingCar {
                x0: rear + len / 2.0,
                y: y + rng.range(-0.2, 0.2),
                speed,
                vehicle,
                color: pick(rng, &CAR_COLORS),
                seed: rng.next_u64() as u32,
            };
            rear += len + rng.range(2.0, 6.0);
            car
        })
        .collect()
}

/// Street lamps along `y = pole_y` (`s`: the side, ±1), every `spacing` metres: a pole, an arm
/// over the road, a head. Returns the poles' x.
fn street_lamps(
    rng: &mut Rng,
    prims: &mut Vec<Prim>,
    (x_min, x_max): (f64, f64),
    pole_y: f64,
    s: f64,
    spacing: (f64, f64),
) -> Vec<f64> {
    let metal = Material::new(Kind::Metal, [0.42, 0.44, 0.47], rng.next_u64() as u32);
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
        prims.push(static_box(
            Vec3::new(x, pole_y - s * 0.9, h - 0.1),
            Vec3::new(0.06, 0.95, 0.06),
            metal,
        ));
        prims.push(static_box(
            Vec3::new(x, pole_y - s * 1.75, h - 0.2),
            Vec3::new(0.25, 0.15, 0.08),
            metal,
        ));
        x += rng.range(spacing.0, spacing.1);
    }
    poles
}

/// Sizes and spacing of a row of trees, metres.
struct TreeRow {
    chance: f64,
    trunk_height: (f64, f64),
    crown: (f64, f64),
    spacing: (f64, f64),
}

impl TreeRow {
    /// Street trees on a sidewalk.
    const SIDEWALK: Self = Self {
        chance: 0.75,
        trunk_height: (2.2, 3.2),
        crown: (1.3, 2.1),
        spacing: (9.0, 18.0),
    };
    /// A denser row of larger trees on an open verge.
    const VERGE: Self = Self {
        chance: 0.8,
        trunk_height: (2.5, 4.5),
        crown: (2.0, 3.5),
        spacing: (5.0, 10.0),
    };
}

/// A row of trees along `y = tree_y`, clear of the lamp `poles`.
fn tree_row(
    rng: &mut Rng,
    prims: &mut Vec<Prim>,
    (x_min, x_max): (f64, f64),
    tree_y: f64,
    poles: &[f64],
    row: TreeRow,
) {
    let mut x = x_min + rng.range(0.0, 8.0);
    while x < x_max {
        if poles.iter().all(|&p| (p - x).abs() > 2.5) && rng.chance(row.chance) {
            let th = rng.range(row.trunk_height.0, row.trunk_height.1);
            let r = rng.range(row.crown.0, row.crown.1);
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
        x += rng.range(row.spacing.0, row.spacing.1);
    }
}

impl World {
    /// Lays out a street of `style` covering x in [x_min, x_max]. `ego_speed` (m/s) places
    /// same-direction traffic ahead of the ego car, in its lane.
    pub fn generate(
        rng: &mut Rng,
        x_min: f64,
        x_max: f64,
        ego_speed: f64,
        moving_cars: bool,
        style: &DriveStyle,
    ) -> Self {
        let mut world = if style.arterial {
            Self::arterial(rng, x_min, x_max, ego_speed, moving_cars, style)
        } else {
            Self::city(rng, x_min, x_max, ego_speed, moving_cars, style.congested)
        };
        if style.survey_paint {
            world.repaint_vehicles();
        }
        if let Some(a) = &style.appearance {
            world.apply(a);
        }
        world
    }

    /// Every vehicle (parked or moving) in its [`survey_colour`].
    fn repaint_vehicles(&mut self) {
        for p in self.prims.iter_mut().filter(|p| vehicle_part(p.mat.kind)) {
            p.mat.color = survey_colour(p.mat.color);
        }
        for car in &mut self.cars {
            car.color = survey_colour(car.color);
        }
    }

    /// Applies a randomised look: surface colours, asphalt tone, lighting and the sun.
    fn apply(&mut self, a: &Appearance) {
        let mut rng = Rng::new(a.colour_seed);
        for p in self.prims.iter_mut().filter(|p| recolourable(p.mat.kind)) {
            p.mat.color = recolour(&mut rng, p.mat.color);
        }
        for car in &mut self.cars {
            car.color = recolour(&mut rng, car.color);
        }
        self.street.road_tone = a.road_tone;
        self.ambient = a.ambient;
        self.sun_strength = a.sun_strength;
        self.sun = sun_direction(a.sun_elevation, a.sun_azimuth);
    }

    /// The city street: one lane each way, parking strips, facades at the sidewalks.
    fn city(
        rng: &mut Rng,
        x_min: f64,
        x_max: f64,
        ego_speed: f64,
        moving_cars: bool,
        congested: bool,
    ) -> Self {
        // Carriageway: two lanes plus a parking strip each side (2.0-2.4 m, RASt 06).
        let parking = rng.range(2.0, 2.4);
        let road_half = LANE_WIDTH + parking;
        let street = Street {
            road_half,
            sidewalk: [rng.range(2.5, 4.0), rng.range(2.5, 4.0)],
            seed: rng.next_u64() as u32,
            lanes: 1,
            road_tone: 1.0,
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
                    let mat = facade_material(rng);
                    prims.push(building(x, len, s * y0, depth, h, mat));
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
            let poles = street_lamps(
                rng,
                &mut prims,
                (x_min, x_max),
                s * (road_half + 0.45),
                s,
                (20.0, 32.0),
            );
            // Trees on the sidewalk, clear of the lamps.
            let tree_y = s * (road_half + street.sidewalk[side] * 0.55);
            tree_row(
                rng,
                &mut prims,
                (x_min, x_max),
                tree_y,
                &poles,
                TreeRow::SIDEWALK,
            );
        }
        let mut cars = Vec::new();
        if moving_cars {
            // Oncoming convoy in the left lane, one shared speed so they never overlap.
            let v_on = -rng.range(6.0, 12.0);
            let mut x = rng.range(15.0, 40.0);
            for _ in 0..rng.int(1, 3) {
                let (length, width) = (rng.range(3.9, 4.8), rng.range(1.7, 1.9));
                cars.push(MovingCar {
                    x0: x,
                    y: LANE_WIDTH / 2.0,
                    speed: v_on,
                    vehicle: Vehicle::Car { length, width },
                    color: pick(rng, &CAR_COLORS),
                    seed: rng.next_u64() as u32,
                });
                x += rng.range(15.0, 60.0);
            }
            if congested {
                cars.extend(ego_lane_queue(rng, ego_speed, -LANE_WIDTH / 2.0));
            } else {
                // Faster traffic ahead in the ego lane: it pulls away, never collides.
                let v_ahead = ego_speed + rng.range(1.5, 4.0);
                let mut x = rng.range(12.0, 25.0);
                for _ in 0..rng.int(0, 2) {
                    let (length, width) = (rng.range(3.9, 4.8), rng.range(1.7, 1.9));
                    cars.push(MovingCar {
                        x0: x,
                        y: -LANE_WIDTH / 2.0,
                        speed: v_ahead,
                        vehicle: Vehicle::Car { length, width },
                        color: pick(rng, &CAR_COLORS),
                        seed: rng.next_u64() as u32,
                    });
                    x += rng.range(12.0, 30.0);
                }
            }
        }
        Self::finish(rng, street, prims, cars)
    }

    /// An arterial road: `style.lanes` lanes each way and a shoulder; queues of stopped cars,
    /// vans and trucks in the ego direction's other lanes; oncoming traffic; buildings set
    /// 3-30 m back (or none: an open verge with tree rows); lamps; an overpass half the time.
    fn arterial(
        rng: &mut Rng,
        x_min: f64,
        x_max: f64,
        ego_speed: f64,
        moving_cars: bool,
        style: &DriveStyle,
    ) -> Self {
        let lanes = style.lanes;
        let road_half = lanes as f64 * LANE_WIDTH + rng.range(0.3, 1.2);
        let street = Street {
            road_half,
            sidewalk: [rng.range(2.0, 6.0), rng.range(2.0, 6.0)],
            seed: rng.next_u64() as u32,
            lanes,
            road_tone: 1.0,
        };
        let mut prims = Vec::new();
        for side in 0..2 {
            let s = if side == 0 { -1.0 } else { 1.0 };
            let edge = road_half + street.sidewalk[side];
            let setback = rng.range(3.0, 30.0);
            if rng.chance(0.65) {
                let mut x = x_min - 20.0;
                while x < x_max {
                    if rng.chance(0.35) {
                        x += rng.range(4.0, 20.0);
                    }
                    let len = rng.range(10.0, 40.0);
                    let depth = rng.range(10.0, 20.0);
                    let h = rng.range(4.0, 22.0);
                    let mat = facade_material(rng);
                    prims.push(building(x, len, s * (edge + setback), depth, h, mat));
                    x += len;
                }
            }
            let poles = street_lamps(
                rng,
                &mut prims,
                (x_min, x_max),
                s * (road_half + 0.45),
                s,
                (25.0, 40.0),
            );
            tree_row(
                rng,
                &mut prims,
                (x_min, x_max),
                s * (road_half + street.sidewalk[side] * 0.5),
                &poles,
                TreeRow::SIDEWALK,
            );
            if setback > 8.0 {
                let y = s * (edge + rng.range(2.0, setback - 4.0));
                tree_row(rng, &mut prims, (x_min, x_max), y, &[], TreeRow::VERGE);
            }
        }
        // Queues of stopped vehicles in the ego direction's other lanes (static: the ego
        // passes them, as in slow traffic).
        for lane in (0..lanes).filter(|&j| j != style.ego_lane) {
            if !rng.chance(0.75) && !style.congested {
                continue;
            }
            let y = lane_centre(lane);
            let mut x = x_min + rng.range(0.0, 15.0);
            let gap_share = if style.congested { 0.08 } else { 0.25 };
            while x < x_max {
                if rng.chance(gap_share) {
                    x += rng.range(8.0, 40.0);
                }
                let vehicle = Vehicle::draw(rng, 0.3);
                let len = vehicle.length();
                let base = Vec3::new(x + len / 2.0, y + rng.range(-0.3, 0.3), 0.0);
                let color = pick(rng, &CAR_COLORS);
                prims.extend(vehicle.prims(
                    base,
                    rng.range(-0.02, 0.02),
                    color,
                    rng.next_u64() as u32,
                    false,
                ));
                x += len + rng.range(1.5, 6.0);
            }
        }
        // An overpass: a deck 5-6.5 m above the road (German road bridges keep at least 4.7 m,
        // RAA 2008) on piers beside it.
        if rng.chance(0.5) {
            let x = rng.range(x_min + 40.0, x_max - 20.0);
            let clearance = rng.range(5.0, 6.5);
            let half_x = rng.range(5.0, 9.0);
            let span = road_half + street.sidewalk[0].max(street.sidewalk[1]) + 30.0;
            let concrete = Material::new(Kind::Concrete, [0.62, 0.61, 0.58], rng.next_u64() as u32);
            prims.push(static_box(
                Vec3::new(x, 0.0, clearance + 0.6),
                Vec3::new(half_x, span, 0.6),
                concrete,
            ));
            for s in [-1.0, 1.0] {
                prims.push(static_box(
                    Vec3::new(x, s * (road_half + 1.2), clearance / 2.0),
                    Vec3::new(0.6, 0.6, clearance / 2.0),
                    concrete,
                ));
            }
        }
        let mut cars = Vec::new();
        if moving_cars {
            // Oncoming lanes: each its own speed, so the vehicles of a lane never overlap.
            for lane in 0..lanes {
                let speed = -rng.range(6.0, 14.0);
                let mut x = rng.range(10.0, 50.0);
                for _ in 0..rng.int(0, 2) {
                    let vehicle = Vehicle::draw(rng, 0.2);
                    let len = vehicle.length();
                    cars.push(MovingCar {
                        x0: x,
                        y: -lane_centre(lane),
                        speed,
                        vehicle,
                        color: pick(rng, &CAR_COLORS),
                        seed: rng.next_u64() as u32,
                    });
                    x += len + rng.range(15.0, 60.0);
                }
            }
            if style.congested {
                cars.extend(ego_lane_queue(rng, ego_speed, style.ego_lane_centre()));
            } else {
                // Faster traffic ahead in the ego lane.
                let speed = ego_speed + rng.range(1.5, 4.0);
                let mut x = rng.range(12.0, 25.0);
                for _ in 0..rng.int(0, 2) {
                    let vehicle = Vehicle::draw(rng, 0.2);
                    let len = vehicle.length();
                    cars.push(MovingCar {
                        x0: x,
                        y: style.ego_lane_centre(),
                        speed,
                        vehicle,
                        color: pick(rng, &CAR_COLORS),
                        seed: rng.next_u64() as u32,
                    });
                    x += len + rng.range(12.0, 30.0);
                }
            }
        }
        Self::finish(rng, street, prims, cars)
    }

    /// The world of a layout: the sun (azimuth free, elevation 35-55°), the bounding-volume
    /// hierarchy, the sky's seed and the city's lighting.
    fn finish(rng: &mut Rng, street: Street, prims: Vec<Prim>, cars: Vec<MovingCar>) -> Self {
        let az = rng.range(0.0, std::f64::consts::TAU);
        let el = rng.range(35f64, 55.0).to_radians();
        let bvh = Bvh::build(&prims);
        Self {
            street,
            prims,
            bvh,
            cars,
            sun: sun_direction(el, az),
            sky_seed: rng.next_u64() as u32,
            ambient: CITY_AMBIENT,
            sun_strength: CITY_SUN_STRENGTH,
            shadows: false,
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

    /// Whether a primitive (static or in `moving`) lies between `point` and the sun. The
    /// ground is left out: it cannot cover a ray that climbs.
    pub fn in_shadow(&self, moving: &[Prim], point: Vec3, normal: Vec3) -> bool {
        // Lifted off the surface along its normal, so the ray does not hit where it starts.
        let o = point + normal * 1e-4;
        let d = self.sun;
        self.bvh.trace(&self.prims, o, d, SHADOW_REACH).is_some()
            || moving
                .iter()
                .any(|p| p.shape.intersect(o, d, SHADOW_REACH).is_some())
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
                mat: Material {
                    a: self.street.lanes as f32,
                    b: self.street.road_tone,
                    ..Material::new(kind, [0.0; 3], self.street.seed)
                },
                moving: false,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arterial(lanes: usize, ego_lane: usize) -> DriveStyle {
        DriveStyle {
            arterial: true,
            lanes,
            ego_lane,
            appearance: None,
            congested: false,
            survey_paint: false,
        }
    }

    #[test]
    fn arterial_roads_keep_the_ego_lane_clear_and_fill_the_others() {
        let (mut stopped, mut trucks) = (0, 0);
        for seed in 0..40 {
            let style = arterial(2 + seed as usize % 2, seed as usize % 2);
            let w = World::generate(&mut Rng::new(seed), -30.0, 200.0, 10.0, true, &style);
            assert_eq!(w.street.lanes, style.lanes);
            assert!(w.street.road_half > style.lanes as f64 * LANE_WIDTH);
            // The ego car (1.8 m wide, weaving ±0.5 m) passes below 2.5 m.
            let y = style.ego_lane_centre();
            for p in &w.prims {
                let (lo, hi) = p.shape.aabb();
                let overlaps = lo[1] < y + 1.4 && hi[1] > y - 1.4 && lo[2] < 2.5;
                assert!(
                    !overlaps,
                    "seed {seed}: {:?} blocks the ego lane at y {y}",
                    p.shape
                );
            }
            stopped += w
                .prims
                .iter()
                .filter(|p| p.mat.kind == Kind::CarBody)
                .count();
            trucks += w.prims.iter().filter(|p| p.mat.kind == Kind::Cargo).count();
            for car in &w.cars {
                assert!(
                    car.y > 0.0 || (car.y - y).abs() < 1e-9,
                    "a car drives in {}",
                    car.y
                );
            }
        }
        assert!(
            stopped > 100 && trucks > 20,
            "{stopped} vehicles, {trucks} vans and trucks"
        );
    }

    #[test]
    fn survey_paint_makes_most_vehicles_achromatic_and_keeps_each_vehicle_one_colour() {
        let achromatic = |c: [f32; 3]| {
            let (lo, hi) = c
                .iter()
                .fold((1f32, 0f32), |(l, h), &v| (l.min(v), h.max(v)));
            hi - lo < 0.06
        };
        let share = |survey_paint: bool| {
            let (mut grey, mut all) = (0usize, 0usize);
            for seed in 0..20 {
                let style = DriveStyle {
                    survey_paint,
                    ..arterial(3, 1)
                };
                let plain = World::generate(
                    &mut Rng::new(seed),
                    -30.0,
                    200.0,
                    10.0,
                    true,
                    &arterial(3, 1),
                );
                let w = World::generate(&mut Rng::new(seed), -30.0, 200.0, 10.0, true, &style);
                assert_eq!(plain.prims.len(), w.prims.len());
                let mut paint_of = std::collections::HashMap::new();
                for (a, b) in plain.prims.iter().zip(&w.prims) {
                    assert_eq!(a.shape.aabb(), b.shape.aabb(), "the layout moved");
                    if vehicle_part(b.mat.kind) {
                        // Parts that shared a colour still share one.
                        let key = a.mat.color.map(f32::to_bits);
                        assert_eq!(*paint_of.entry(key).or_insert(b.mat.color), b.mat.color);
                        grey += usize::from(achromatic(b.mat.color));
                        all += 1;
                    }
                }
                for car in &w.cars {
                    grey += usize::from(achromatic(car.color));
                    all += 1;
                }
            }
            grey as f64 / all as f64
        };
        let (palette, survey) = (share(false), share(true));
        // White, grey, black and silver: 3 of the palette's 8 colours, 78 % of the survey's.
        assert!((0.25..0.5).contains(&palette), "palette: {palette}");
        assert!((0.68..0.88).contains(&survey), "survey: {survey}");
    }

    #[test]
    fn randomisation_changes_the_look_not_the_layout() {
        let mut style = DriveStyle::draw(&mut Rng::new(3), crate::WorldStyle::City, true);
        assert_eq!((style.arterial, style.lanes, style.ego_lane), (false, 1, 0));
        let plain = World::generate(
            &mut Rng::new(7),
            0.0,
            100.0,
            10.0,
            true,
            &DriveStyle::city(),
        );
        let varied = World::generate(&mut Rng::new(7), 0.0, 100.0, 10.0, true, &style);
        assert_eq!(plain.prims.len(), varied.prims.len());
        let mut recoloured = 0;
        for (a, b) in plain.prims.iter().zip(&varied.prims) {
            assert_eq!(a.shape.aabb(), b.shape.aabb());
            recoloured += usize::from(a.mat.color != b.mat.color);
        }
        assert!(
            recoloured > plain.prims.len() / 2,
            "{recoloured} recoloured"
        );
        assert_ne!(plain.sun, varied.sun);
        assert_ne!(
            (plain.ambient, plain.street.road_tone),
            (varied.ambient, varied.street.road_tone)
        );
        // Without randomisation the city style is the earlier world, draw for draw.
        style.appearance = None;
        assert_eq!(style, DriveStyle::city());
    }

    #[test]
    fn ground_levels() {
        let w = World::generate(
            &mut Rng::new(1),
            0.0,
            10.0,
            10.0,
            false,
            &DriveStyle::city(),
        );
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

    #[test]
    fn a_box_shades_the_road_below_it_only_towards_the_sun() {
        let mut street_rng = Rng::new(1);
        let base = World::generate(&mut street_rng, 0.0, 10.0, 10.0, false, &DriveStyle::city());
        // One 2 m box, 3-4 m above the road at x = 50 (the city's prims end before x = 40).
        let roof = static_box(
            Vec3::new(50.0, 0.0, 3.5),
            Vec3::new(1.0, 1.0, 0.5),
            Material::new(Kind::Concrete, [0.6; 3], 1),
        );
        let mut w = World::finish(
            &mut Rng::new(2),
            base.street.clone(),
            vec![roof],
            Vec::new(),
        );
        let up = Vec3::new(0.0, 0.0, 1.0);
        let under = Vec3::new(50.0, 0.0, 0.0);
        let beside = Vec3::new(55.0, 0.0, 0.0);
        w.sun = up;
        assert!(w.in_shadow(&[], under, up));
        assert!(!w.in_shadow(&[], beside, up));
        // A sun low in +x: the shadow falls 3.5-4 m per metre of height towards −x.
        w.sun = Vec3::new(1.0, 0.0, 1.0).normalized();
        assert!(!w.in_shadow(&[], under, up));
        assert!(w.in_shadow(&[], Vec3::new(46.5, 0.0, 0.0), up));
        // A moving primitive casts a shadow as a static one does.
        let empty = World::finish(&mut Rng::new(2), base.street, Vec::new(), Vec::new());
        let (mut lit, moving) = (empty, vec![roof]);
        lit.sun = up;
        assert!(!lit.in_shadow(&[], under, up));
        assert!(lit.in_shadow(&moving, under, up));
    }

    #[test]
    fn congested_traffic_queues_ahead_of_the_ego_car_at_its_pace_and_fills_the_other_lanes() {
        let ego_speed = 10.0;
        let (mut free_stopped, mut congested_stopped) = (0, 0);
        for seed in 0..20 {
            let mut style = if seed % 2 == 0 {
                DriveStyle::city()
            } else {
                arterial(3, 1)
            };
            let free = World::generate(&mut Rng::new(seed), -30.0, 200.0, ego_speed, true, &style);
            style.congested = true;
            let w = World::generate(&mut Rng::new(seed), -30.0, 200.0, ego_speed, true, &style);
            let y = style.ego_lane_centre();
            let mut queue: Vec<&MovingCar> =
                w.cars.iter().filter(|c| (c.y - y).abs() < 0.5).collect();
            queue.sort_by(|a, b| a.x0.total_cmp(&b.x0));
            assert!(
                (2..=4).contains(&queue.len()),
                "seed {seed}: {} ahead",
                queue.len()
            );
            let rear = |c: &MovingCar| c.x0 - c.vehicle.length() / 2.0;
            let front = |c: &MovingCar| c.x0 + c.vehicle.length() / 2.0;
            assert!(
                (6.0..=10.0).contains(&rear(queue[0])),
                "seed {seed}: first rear {}",
                rear(queue[0])
            );
            for pair in queue.windows(2) {
                assert_eq!(pair[0].speed, pair[1].speed, "seed {seed}: one pace");
                let gap = rear(pair[1]) - front(pair[0]);
                assert!((2.0..=6.0).contains(&gap), "seed {seed}: gap {gap}");
            }
            assert!((ego_speed..=ego_speed + 1.0).contains(&queue[0].speed));
            let stopped = |w: &World| {
                w.prims
                    .iter()
                    .filter(|p| p.mat.kind == Kind::CarBody)
                    .count()
            };
            free_stopped += stopped(&free);
            congested_stopped += stopped(&w);
        }
        assert!(
            congested_stopped as f64 > 1.2 * free_stopped as f64,
            "{congested_stopped} stopped vehicles congested, {free_stopped} free"
        );
    }
}
