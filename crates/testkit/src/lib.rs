//! monoba-testkit: what several crates' tests need alike, written once (a dev-dependency
//! only; nothing here ships).
//!
//! - [`shared_data_dir`]: the project's shared real data, or `None` so a test can skip with a
//!   printed reason.
//! - [`tiny_world`]: a small synthetic world in KITTI raw layout, fast enough for any test.
//! - [`SplitMix64`]: a seeded generator for test inputs.
//! - [`mat_v5_bytes`]: a minimal MATLAB v5 writer, for the Make3D ground truth.
//! - [`npy_f4_bytes`]: a float32 `.npy` with any header, for readers tested on lies.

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

/// A MATLAB v5 file holding one double array `name` of size `dims` (any `dims`, negative ones
/// too, so readers can be tested on lies), `data` column-major. The layout is MathWorks'
/// "MAT-File Format", Level 5: a 128-byte header, then a miMATRIX element with array flags,
/// dimensions, name and real part, each sub-element padded to 8 bytes; if `compressed`, the
/// matrix sits inside a zlib-compressed element (`miCOMPRESSED`, as MATLAB's `save -v7` writes).
pub fn mat_v5_bytes(name: &str, dims: &[i32], data: &[f64], compressed: bool) -> Vec<u8> {
    fn element(kind: u32, payload: &[u8]) -> Vec<u8> {
        let mut v = Vec::new();
        v.extend_from_slice(&kind.to_le_bytes());
        v.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        v.extend_from_slice(payload);
        while v.len() % 8 != 0 {
            v.push(0);
        }
        v
    }
    const MI_INT8: u32 = 1;
    const MI_INT32: u32 = 5;
    const MI_UINT32: u32 = 6;
    const MI_DOUBLE: u32 = 9;
    const MI_MATRIX: u32 = 14;
    const MI_COMPRESSED: u32 = 15;
    const MX_DOUBLE_CLASS: u32 = 6;
    let mut body = Vec::new();
    let flags: Vec<u8> = [MX_DOUBLE_CLASS, 0]
        .iter()
        .flat_map(|v: &u32| v.to_le_bytes())
        .collect();
    body.extend(element(MI_UINT32, &flags));
    let d: Vec<u8> = dims.iter().flat_map(|&v| v.to_le_bytes()).collect();
    body.extend(element(MI_INT32, &d));
    body.extend(element(MI_INT8, name.as_bytes()));
    let r: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
    body.extend(element(MI_DOUBLE, &r));
    let mut file = vec![b' '; 116];
    let text = b"MATLAB 5.0 MAT-file, written by monoba tests";
    file[..text.len()].copy_from_slice(text);
    file.extend_from_slice(&[0u8; 8]);
    file.extend_from_slice(&0x0100u16.to_le_bytes());
    file.extend_from_slice(b"IM");
    let matrix = element(MI_MATRIX, &body);
    if compressed {
        file.extend_from_slice(&MI_COMPRESSED.to_le_bytes());
        let packed = zlib(&matrix);
        file.extend_from_slice(&(packed.len() as u32).to_le_bytes());
        file.extend(packed);
    } else {
        file.extend(matrix);
    }
    file
}

/// `bytes` as a zlib stream.
pub fn zlib(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    z.write_all(bytes).expect("writing to memory");
    z.finish().expect("writing to memory")
}

/// A float32 `.npy` (format 1.0) whose header declares `shape` (Python tuple syntax, e.g.
/// `"(2, 3)"`, whatever `data` holds), then `data` as the array's bytes: the header padded with
/// spaces to a 64-byte boundary and ended by a newline, as numpy writes it.
pub fn npy_f4_bytes(shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(data);
    bytes
}
