//! Inputs the fuzz targets (`fuzz/`, docs/fuzzing.md) found to crash a reader, each now a
//! typed error.

use std::path::Path;

use monoba_synth::npy::parse_f32_2d;

/// A version-1 `.npy` of `header` (padded as numpy pads it) followed by `data`.
fn npy(header: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header.to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(h.len() as u16).to_le_bytes());
    bytes.extend_from_slice(h.as_bytes());
    bytes.extend_from_slice(data);
    bytes
}

/// Found by `synth_npy`: `height * width * 4` overflowed (a panic in a debug build).
#[test]
fn a_shape_whose_byte_count_overflows_is_an_error() {
    let bytes = npy(
        "{'descr': '<f4', 'fortran_order': False, 'shape': (4, 4611686018427387904), }",
        &[0; 16],
    );
    let err = parse_f32_2d(Path::new("depth/0000000000.npy"), &bytes).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("0000000000.npy") && msg.contains("4611686018427387904"),
        "{msg}"
    );
    let short = npy(
        "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }",
        &[0; 20],
    );
    let msg = parse_f32_2d(Path::new("d.npy"), &short)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("data length 20") && msg.contains("24 bytes"),
        "{msg}"
    );
}
