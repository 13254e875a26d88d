//! Inputs the fuzz targets (`fuzz/`, docs/fuzzing.md) found to crash a reader, each now a
//! typed error.

use std::path::Path;

use monoba_synth::npy::parse_f32_2d;
use monoba_testkit::npy_f4_bytes;

/// Found by `synth_npy`: `height * width * 4` overflowed (a panic in a debug build).
#[test]
fn a_shape_whose_byte_count_overflows_is_an_error() {
    let bytes = npy_f4_bytes("(4, 4611686018427387904)", &[0; 16]);
    let err = parse_f32_2d(Path::new("depth/0000000000.npy"), &bytes).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("0000000000.npy") && msg.contains("4611686018427387904"),
        "{msg}"
    );
    let short = npy_f4_bytes("(2, 3)", &[0; 20]);
    let msg = parse_f32_2d(Path::new("d.npy"), &short)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("data length 20") && msg.contains("24 bytes"),
        "{msg}"
    );
}
