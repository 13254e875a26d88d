//! The Make3D protocol on `.mat` files written here by a minimal MATLAB v5 writer.

use std::path::Path;

use monoba_eval::make3d::{evaluate, parse_make3d_depth, read_make3d_depth, GRID_SHAPE, GT_ROWS};
use monoba_eval::DepthMap;
use monoba_testkit::{mat_v5_bytes as mat_bytes, zlib};

/// Writes a MATLAB v5 file with one uncompressed double array (MAT-File Format, MathWorks,
/// "Level 5 MAT-File Format": 128-byte header, then a miMATRIX element with array flags,
/// dimensions, name and real part, each sub-element padded to 8 bytes). `data` is column-major.
fn write_mat(path: &Path, name: &str, dims: &[usize], data: &[f64]) {
    let dims: Vec<i32> = dims.iter().map(|&d| d as i32).collect();
    std::fs::write(path, mat_bytes(name, &dims, data, false)).unwrap();
}

/// A 55x305x4 grid whose plane 3 (depth) is `depth(r, c)`, column-major.
fn grid(depth: impl Fn(usize, usize) -> f64) -> Vec<f64> {
    let (rows, cols) = GRID_SHAPE;
    let mut v = vec![0.0; rows * cols * 4];
    for c in 0..cols {
        for r in 0..rows {
            v[3 * rows * cols + c * rows + r] = depth(r, c);
            v[c * rows + r] = -1.0; // planes 0..2 hold x, y, z: never read
        }
    }
    v
}

fn depth_fn(r: usize, c: usize) -> f64 {
    // 0 and >= 70 appear and must be masked out.
    match (r + c) % 50 {
        0 => 0.0,
        1 => 75.0,
        k => 2.0 + k as f64,
    }
}

#[test]
fn position3dgrid_plane_3_is_read_row_major() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("depth_sph_corr-10.21op2-p-015t000.mat");
    write_mat(&path, "Position3DGrid", &[55, 305, 4], &grid(depth_fn));
    let map = read_make3d_depth(&path).unwrap();
    assert_eq!((map.height, map.width), (55, 305));
    for (r, c) in [(0, 0), (17, 3), (54, 304), (30, 100)] {
        assert_eq!(map.get(r, c) as f64, depth_fn(r, c), "({r}, {c})");
    }
}

#[test]
fn exact_prediction_scores_zero_and_constant_scores_its_derived_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.mat");
    write_mat(&path, "Position3DGrid", &[55, 305, 4], &grid(depth_fn));
    let gt = read_make3d_depth(&path).unwrap();
    // A prediction at 2x the cropped size, 3x the depth: nearest resizing picks rows 2y,
    // cols 2x, median scaling removes the 3.
    let (h, w) = (21 * 2, 305 * 2);
    let pred = DepthMap {
        height: h,
        width: w,
        data: (0..h * w)
            .map(|i| 3.0 * depth_fn(GT_ROWS.start + (i / w) / 2, (i % w) / 2) as f32)
            .collect(),
    };
    let m = evaluate(std::slice::from_ref(&gt), &[pred]).unwrap();
    assert!(
        m.abs_rel < 1e-6 && m.rmse < 1e-4 && m.rmse_log10 < 1e-6,
        "{m:?}"
    );
    // Constant prediction: after scaling it equals median(gt) on the masked pixels.
    let constant = DepthMap {
        height: 5,
        width: 5,
        data: vec![1.0; 25],
    };
    let m = evaluate(std::slice::from_ref(&gt), &[constant]).unwrap();
    let mut g: Vec<f64> = GT_ROWS
        .flat_map(|r| (0..305).map(move |c| depth_fn(r, c)))
        .filter(|&d| d > 0.0 && d < 70.0)
        .collect();
    g.sort_by(f64::total_cmp);
    let n = g.len();
    let med = if n % 2 == 1 {
        g[n / 2]
    } else {
        0.5 * (g[n / 2 - 1] + g[n / 2])
    };
    let abs_rel = g.iter().map(|d| (d - med).abs() / d).sum::<f64>() / n as f64;
    let rmse_log10 = (g
        .iter()
        .map(|d| (d.log10() - med.log10()).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    assert!(
        (m.abs_rel - abs_rel).abs() < 1e-6,
        "{} vs {abs_rel}",
        m.abs_rel
    );
    assert!((m.rmse_log10 - rmse_log10).abs() < 1e-6);
    // A non-finite or zero prediction where the mask evaluates is an error, not a NaN metric.
    for bad in [f32::NAN, f32::INFINITY, 0.0] {
        let mut data = vec![1.0; 25];
        data[12] = bad;
        let pred = DepthMap {
            height: 5,
            width: 5,
            data,
        };
        let e = evaluate(std::slice::from_ref(&gt), &[pred])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("non-finite or non-positive depth")
                && e.contains(&format!("the first is {}", bad as f64))
                && e.contains("image 0"),
            "{bad}: {e}"
        );
    }
}

#[test]
fn corrupt_or_wrong_mat_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.mat");
    std::fs::write(&path, b"MATLAB 5.0 MAT-file, but truncated").unwrap();
    let msg = read_make3d_depth(&path).unwrap_err().to_string();
    assert!(msg.contains("broken.mat") && msg.contains(".mat"), "{msg}");
    write_mat(&path, "Other", &[2, 2], &[1.0, 2.0, 3.0, 4.0]);
    let msg = read_make3d_depth(&path).unwrap_err().to_string();
    assert!(msg.contains("Position3DGrid"), "{msg}");
    write_mat(&path, "Position3DGrid", &[2, 2], &[1.0, 2.0, 3.0, 4.0]);
    let msg = read_make3d_depth(&path).unwrap_err().to_string();
    assert!(
        msg.contains("[2, 2]") && msg.contains("broken.mat"),
        "{msg}"
    );
    // A whole grid of another size is refused too, not cropped and compared.
    for dims in [[55, 300, 4], [54, 305, 4], [55, 305, 5]] {
        let values = vec![1.0; dims.iter().product()];
        write_mat(&path, "Position3DGrid", &dims, &values);
        let msg = read_make3d_depth(&path).unwrap_err().to_string();
        assert!(
            msg.contains("broken.mat")
                && msg.contains(&format!("{dims:?}"))
                && msg.contains("expected [55, 305, 4]"),
            "{msg}"
        );
    }
    let msg = read_make3d_depth(&dir.path().join("missing.mat"))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("missing.mat"), "{msg}");
    // A real grid cut short is damage, not a file without the array.
    write_mat(&path, "Position3DGrid", &[55, 305, 4], &grid(depth_fn));
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let msg = read_make3d_depth(&path).unwrap_err().to_string();
    assert!(
        msg.contains("broken.mat") && msg.contains("damaged") && !msg.contains("no array named"),
        "{msg}"
    );
}

/// The error of parsing `bytes` as `fuzz.mat`.
fn mat_error(bytes: &[u8]) -> String {
    parse_make3d_depth(Path::new("fuzz.mat"), bytes)
        .unwrap_err()
        .to_string()
}

/// Found by the `eval_make3d` fuzz target: `matfile` multiplies the dimensions in `i32` (a
/// panic in a debug build; in a release build 65536 x 65536 wraps to 0 and an empty array
/// passes its check, then the plane slice is out of range), and takes `-1 x -1 x 4` for 4
/// elements.
#[test]
fn dimensions_that_overflow_or_are_negative_are_refused() {
    let msg = mat_error(&mat_bytes("Position3DGrid", &[65536, 65536, 4], &[], false));
    assert!(
        msg.contains("fuzz.mat") && msg.contains("[65536, 65536, 4]"),
        "{msg}"
    );
    // Found second: a last dimension of 0 makes the product 0, but matfile overflows on the
    // way there.
    let msg = mat_error(&mat_bytes(
        "Position3DGrid",
        &[67108867, 1024, 0],
        &[],
        false,
    ));
    assert!(msg.contains("[67108867, 1024, 0]"), "{msg}");
    let msg = mat_error(&mat_bytes("Position3DGrid", &[-1, -1, 4], &[1.0; 4], false));
    assert!(
        msg.contains("[-1, -1, 4]") && msg.contains("negative"),
        "{msg}"
    );
    let msg = mat_error(&mat_bytes("Position3DGrid", &[-1, -1, 4], &[1.0; 4], true));
    assert!(msg.contains("[-1, -1, 4]"), "compressed: {msg}");
}

#[test]
fn an_element_longer_than_the_file_and_a_zlib_bomb_are_refused() {
    let whole = mat_bytes("Position3DGrid", &[3, 4, 4], &[1.0; 48], false);
    let msg = mat_error(&whole[..whole.len() - 16]);
    assert!(
        msg.contains("fuzz.mat") && msg.contains("declares"),
        "{msg}"
    );
    // 65 MiB of zeros in ~64 kB: refused at the bound instead of inflated whole.
    let mut bomb = whole[..128].to_vec();
    let packed = zlib(&vec![0u8; 65 << 20]);
    bomb.extend_from_slice(&15u32.to_le_bytes());
    bomb.extend_from_slice(&(packed.len() as u32).to_le_bytes());
    bomb.extend(packed);
    let msg = mat_error(&bomb);
    assert!(msg.contains("inflates past"), "{msg}");
}

#[test]
fn a_compressed_grid_reads_like_an_uncompressed_one() {
    let data = grid(depth_fn);
    let dims = [55, 305, 4];
    let plain = parse_make3d_depth(
        Path::new("a.mat"),
        &mat_bytes("Position3DGrid", &dims, &data, false),
    );
    let packed = parse_make3d_depth(
        Path::new("a.mat"),
        &mat_bytes("Position3DGrid", &dims, &data, true),
    );
    assert_eq!(plain.unwrap(), packed.unwrap());
}

/// A compressed element whose zlib stream is damaged says so, naming the file, instead of
/// printing the decoder's raw `Custom { kind: InvalidData, .. }`.
#[test]
fn a_damaged_zlib_stream_in_a_compressed_mat_is_named_as_such() {
    let dims = [55, 305, 4];
    let whole = mat_bytes("Position3DGrid", &dims, &grid(depth_fn), true);
    // The compressed payload starts after the 128-byte header and its 8-byte tag.
    let mut wrong_header = whole.clone();
    wrong_header[136..138].copy_from_slice(b"ZZ");
    let mut wrong_checksum = whole.clone();
    let end = wrong_checksum.len();
    for b in &mut wrong_checksum[end - 4..] {
        *b ^= 0xFF;
    }
    let mut cut_short = whole.clone();
    // The stream loses its second half; the tag still declares the whole length.
    let half = 136 + (whole.len() - 136) / 2;
    cut_short.truncate(half);
    let declared = (half - 136) as u32;
    cut_short[132..136].copy_from_slice(&declared.to_le_bytes());
    for (what, bytes) in [
        ("a wrong zlib header", wrong_header),
        ("a wrong checksum", wrong_checksum),
        ("a stream cut short", cut_short),
    ] {
        let msg = mat_error(&bytes);
        assert!(
            msg.contains("fuzz.mat")
                && msg.contains("not a zlib stream")
                && !msg.contains("Custom {")
                && !msg.contains("kind:"),
            "{what}: {msg}"
        );
    }
}
