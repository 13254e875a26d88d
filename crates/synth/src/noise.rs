//! Deterministic randomness: a SplitMix64 stream for layouts and a stateless
//! integer hash for per-ray noise and world-anchored value noise.
//!
//! Nothing here depends on thread scheduling, so a parallel render is
//! bit-identical to a serial one.

/// SplitMix64 (Steele, Lea, Flood 2014): a tiny, well-mixed 64-bit generator.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// A generator for a named sub-stream, so adding draws to one part of the
    /// layout does not shift another.
    pub fn stream(seed: u64, a: u64, b: u64) -> Self {
        Self::new(hash64(
            seed ^ hash64(a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ hash64(b)),
        ))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.state)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in [lo, hi] (inclusive).
    pub fn int(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next_u64() % (hi - lo + 1)
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// Standard normal by Box-Muller.
    pub fn normal(&mut self) -> f64 {
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A stateless 64-bit hash (the SplitMix64 finaliser).
pub fn hash64(x: u64) -> u64 {
    mix64(x.wrapping_add(0x9E37_79B9_7F4A_7C15))
}

/// Hash of an integer lattice point to [0, 1).
#[inline]
fn lattice(seed: u32, x: i32, y: i32, z: i32) -> f32 {
    // Murmur3-style 32-bit mixing of the three coordinates: cheap and good
    // enough for texture noise.
    let mut h = seed
        ^ (x as u32).wrapping_mul(0x8DA6_B343)
        ^ (y as u32).wrapping_mul(0xD816_3841)
        ^ (z as u32).wrapping_mul(0xCB1A_B31F);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7FEB_352D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846C_A68B);
    h ^= h >> 16;
    (h >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// Uniform hash of an integer cell in 2D to [0, 1) (per-tile, per-window
/// variation).
pub fn cell_hash(seed: u32, x: i32, y: i32) -> f32 {
    lattice(seed ^ 0x5bd1_e995, x, y, 0x1234)
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// 3D value noise in [0, 1]: hashed lattice values, smoothstep-trilinear.
pub fn value_noise(seed: u32, p: [f32; 3]) -> f32 {
    let fx = p[0].floor();
    let fy = p[1].floor();
    let fz = p[2].floor();
    let (ix, iy, iz) = (fx as i32, fy as i32, fz as i32);
    let (tx, ty, tz) = (smooth(p[0] - fx), smooth(p[1] - fy), smooth(p[2] - fz));
    let l = |dx: i32, dy: i32, dz: i32| lattice(seed, ix + dx, iy + dy, iz + dz);
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(l(0, 0, 0), l(1, 0, 0), tx);
    let x10 = lerp(l(0, 1, 0), l(1, 1, 0), tx);
    let x01 = lerp(l(0, 0, 1), l(1, 0, 1), tx);
    let x11 = lerp(l(0, 1, 1), l(1, 1, 1), tx);
    lerp(lerp(x00, x10, ty), lerp(x01, x11, ty), tz)
}

/// Multi-octave value noise (fractional Brownian motion) in about [0, 1],
/// band-limited to the pixel footprint.
///
/// `p` is a surface point in metres (world or object frame), `base_freq` the
/// lowest frequency in cycles per metre, each octave doubling the frequency
/// and halving the amplitude. Octaves whose wavelength is below two
/// footprints (`footprint`: metres one pixel covers on the surface) fade out
/// and are replaced by their mean, 0.5: a cheap mip-map, so distant surfaces
/// do not alias and look the same from neighbouring frames.
pub fn fbm(seed: u32, p: [f32; 3], base_freq: f32, octaves: u32, footprint: f32) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut norm = 0.0;
    let mut freq = base_freq;
    for o in 0..octaves {
        let wavelength = 1.0 / freq;
        // weight 1 above 4 footprints, 0 below 2 footprints.
        let w = ((wavelength / footprint.max(1e-6) - 2.0) * 0.5).clamp(0.0, 1.0);
        let n = if w > 0.0 {
            let q = [p[0] * freq, p[1] * freq, p[2] * freq];
            value_noise(seed.wrapping_add(o * 0x9E37), q)
        } else {
            0.5
        };
        sum += amp * (0.5 + w * (n - 0.5));
        norm += amp;
        amp *= 0.5;
        freq *= 2.0;
    }
    sum / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rng_is_deterministic_and_uniformish() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let xs: Vec<f64> = (0..1000).map(|_| a.unit()).collect();
        let ys: Vec<f64> = (0..1000).map(|_| b.unit()).collect();
        assert_eq!(xs, ys);
        let mean = xs.iter().sum::<f64>() / 1000.0;
        assert!((mean - 0.5).abs() < 0.05, "mean {mean}");
    }

    #[test]
    fn noise_is_continuous_and_bounded() {
        for i in 0..200 {
            let p = [i as f32 * 0.137, 1.3, -2.1];
            let n = value_noise(3, p);
            assert!((0.0..=1.0).contains(&n));
            let q = [p[0] + 1e-4, p[1], p[2]];
            assert!((value_noise(3, q) - n).abs() < 1e-2);
        }
    }

    #[test]
    fn fbm_fades_to_mean_for_huge_footprint() {
        let v = fbm(1, [0.3, 0.7, 0.1], 1.0, 5, 1e6);
        assert!((v - 0.5).abs() < 1e-6, "{v}");
    }
}
