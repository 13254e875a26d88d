//! monoba-testkit: what several crates' tests need alike, written once (a dev-dependency
//! only; nothing here ships).
//!
//! - [`shared_data_dir`]: the project's shared real data, or `None` so a test can skip with a
//!   printed reason.
//! - [`tiny_world`]: a small synthetic world in KITTI raw layout, fast enough for any test.
//! - [`SplitMix64`]: a seeded generator for test inputs.

use std::path::{Path, PathBuf};

use monoba_synth::SynthConfig;

/// The project's shared test data (`../shared/data` beside the repository, or
/// `$MONOBA_SHARED_DATA`), if present. Tests that need it skip with a printed reason otherwise.
pub fn shared_data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("MONOBA_SHARED_DATA") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
    };
    dir.is_dir().then_some(dir)
}

/// The tiny synthetic world of the tests: 2 drives of 8 frames at 128x40, a 2° lidar (fast in
/// a debug build, and enough for a split, snippets and ground truth).
pub fn tiny_world_config() -> SynthConfig {
    SynthConfig {
        drives: 2,
        frames_per_drive: 8,
        width: 128,
        height: 40,
        lidar_azimuth_step_deg: 2.0,
        ..SynthConfig::default()
    }
}

/// Writes [`tiny_world_config`]'s world into `dir`.
///
/// # Panics
/// If the world cannot be written (a fixture: failing loudly is the point).
pub fn tiny_world(dir: &Path) {
    monoba_synth::generate(&tiny_world_config(), dir).expect("the tiny synthetic world is written");
}

/// SplitMix64 (Steele, Lea & Flood 2014): a seeded, portable generator of test inputs.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` (53 bits).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// `n` values uniform in `[lo, hi)`.
    pub fn vec(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }
}
