//! What a surface is made of: the kind and texture parameters of a primitive.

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
    /// A van's or truck's cargo box: painted panels with vertical ribs.
    Cargo,
    /// Bridge decks and piers.
    Concrete,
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
    /// Kind-specific sizes: facades use (window spacing, floor height), the road (lanes each
    /// way, asphalt tone).
    pub a: f32,
    pub b: f32,
    /// Kind-specific style: facades 0 = plaster, 1 = brick.
    pub style: u8,
}

impl Material {
    pub(super) fn new(kind: Kind, color: [f32; 3], seed: u32) -> Self {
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
