//! The street world: analytic primitives, a bounding-volume hierarchy over
//! the static ones, the per-drive layout and world-anchored textures.
//!
//! World frame: x along the street, y to the left, z up, road at z = 0.
//! Textures are functions of a point on the surface in a frame fixed to the
//! surface (the world for static things, the car body for moving cars), so a
//! surface point has the same colour from every frame.

mod bvh;
mod material;
mod shapes;
mod street;
mod textures;

pub use material::{Kind, Material};
pub use shapes::{Hit, Prim, Shape};
pub use street::{
    Appearance, DriveStyle, MovingCar, Street, Vehicle, World, KERB_HEIGHT, LANE_WIDTH,
    MAX_CAMERA_DEPTH,
};
pub use textures::{sample_surface, sky, SurfaceSample};
