//! A minimal `.npy` (NumPy format version 1.0) writer and reader for 2-D
//! little-endian float32 arrays, C order.

use std::path::Path;

const MAGIC: &[u8] = b"\x93NUMPY";

/// The bytes of a `.npy` file holding `data` as a `[height, width]` float32 array.
pub fn f32_2d_bytes(height: usize, width: usize, data: &[f32]) -> Vec<u8> {
    assert_eq!(
        data.len(),
        height * width,
        "npy: {height}x{width} array needs {} values, got {}",
        height * width,
        data.len()
    );
    let dict =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({height}, {width}), }}");
    // magic(6) + version(2) + header_len(2) + dict + padding + '\n' is a multiple of 64.
    let unpadded = MAGIC.len() + 4 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let header_len = dict.len() + pad + 1;
    let mut out = Vec::with_capacity(10 + header_len + data.len() * 4);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header_len as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Reads a 2-D `<f4` C-order `.npy` written by [`f32_2d_bytes`] (or numpy):
/// returns `(height, width, data)`.
pub fn read_f32_2d(path: &Path) -> std::io::Result<(usize, usize, Vec<f32>)> {
    parse_f32_2d(path, &std::fs::read(path)?)
}

/// [`read_f32_2d`] of `bytes`, the contents of `path` (named in errors).
pub fn parse_f32_2d(path: &Path, bytes: &[u8]) -> std::io::Result<(usize, usize, Vec<f32>)> {
    let bad = |why: &str| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: {why}", path.display()),
        )
    };
    if bytes.len() < 10 || &bytes[..6] != MAGIC || bytes[6] != 1 {
        return Err(bad("not a version-1 .npy file"));
    }
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(
        bytes
            .get(10..10 + header_len)
            .ok_or_else(|| bad("truncated header"))?,
    )
    .map_err(|_| bad("header is not UTF-8"))?;
    if !header.contains("'descr': '<f4'") || !header.contains("'fortran_order': False") {
        return Err(bad("expected a little-endian float32 C-order array"));
    }
    let shape = header
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| bad("no shape"))?;
    let dims: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| bad("bad shape")))
        .collect::<Result<_, _>>()?;
    let [h, w] = dims[..] else {
        return Err(bad("expected a 2-D array"));
    };
    let body = &bytes[10 + header_len..];
    let expected = h
        .checked_mul(w)
        .and_then(|n| n.checked_mul(4))
        .ok_or_else(|| {
            bad(&format!(
                "shape ({h}, {w}) holds more bytes than can be counted"
            ))
        })?;
    if body.len() != expected {
        return Err(bad(&format!(
            "data length {} does not match shape ({h}, {w}), {expected} bytes",
            body.len()
        )));
    }
    let data = body
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok((h, w, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_alignment() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("a.npy");
        let data: Vec<f32> = (0..6).map(|i| i as f32 * 0.5).collect();
        let bytes = f32_2d_bytes(2, 3, &data);
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0);
        std::fs::write(&path, &bytes).expect("write");
        let (h, w, back) = read_f32_2d(&path).expect("read");
        assert_eq!((h, w), (2, 3));
        assert_eq!(back, data);
    }
}
