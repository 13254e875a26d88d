//! Stacks of 2-D maps in numpy's `.npy` / `.npz`, the formats predictions and ground truth are
//! exchanged in.
//!
//! Ground truth (`monoba export-gt`): an `.npz` with `data`, float32 `[N, H, W]`, one map per
//! split line. When the split mixes image sizes (the Eigen split has five: 375x1242, 370x1224,
//! 374x1238, 376x1241, 375x1241), maps are zero-padded at the bottom and right to the largest
//! size and `shapes`, int32 `[N, 2]` = (height, width), gives each true size: numpy reads map
//! `i` as `data[i, :h, :w]`, and 0 means "no ground truth" there anyway. (monodepth2 writes a
//! ragged object array instead, which numpy can only read with `allow_pickle=True`.)
//!
//! Predictions: `.npy` or `.npz`, float32 or float64, `[N, H, W]`, `[N, 1, H, W]` or one `[H, W]`;
//! in an `.npz` the array named `data`, `pred`, `disp` or `depth`, or the only array.

use std::fs::File;
use std::io::{BufWriter, Cursor, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use ndarray::{s, Array2, Array3, ArrayD, IxDyn};
use ndarray_npy::{NpzReader, NpzWriter, ReadNpyExt, WriteNpyExt};

use crate::{DepthMap, EvalError, Result};

/// Names an `.npz` may give its stack of maps, in the order they are looked for.
pub const ARRAY_NAMES: [&str; 4] = ["data", "pred", "disp", "depth"];

fn bad(path: &Path, message: impl Into<String>) -> EvalError {
    EvalError::BadArray {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn read_err(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Splits an `[N, H, W]`, `[N, 1, H, W]` or `[H, W]` array into maps.
fn to_maps(path: &Path, array: ArrayD<f32>) -> Result<Vec<DepthMap>> {
    let shape = array.shape().to_vec();
    let (n, h, w) = match shape.as_slice() {
        [h, w] => (1, *h, *w),
        [n, h, w] => (*n, *h, *w),
        [n, 1, h, w] => (*n, *h, *w),
        other => {
            return Err(bad(
                path,
                format!("expected shape [N, H, W], [N, 1, H, W] or [H, W], found {other:?}"),
            ))
        }
    };
    if h == 0 || w == 0 {
        return Err(bad(path, format!("empty maps of shape {shape:?}")));
    }
    let flat = array
        .to_shape(IxDyn(&[n, h, w]))
        .map_err(|e| bad(path, e.to_string()))?
        .to_owned();
    Ok((0..n)
        .map(|i| DepthMap {
            height: h,
            width: w,
            data: flat.slice(s![i, .., ..]).iter().copied().collect(),
        })
        .collect())
}

/// What an `.npy` header declares: the bytes its data needs, and where the data starts.
#[derive(Debug, Clone, PartialEq)]
struct NpyHeader {
    shape: Vec<usize>,
    /// `None` when the shape's byte count overflows.
    data_bytes: Option<u64>,
    data_offset: u64,
}

/// The longest `.npy` header read (numpy writes a few hundred bytes at most).
const MAX_NPY_HEADER: usize = 1 << 16;

/// Parses the header at the start of an `.npy` (format versions 1 to 3) from `r`, reading no
/// further than the header itself. Only a plain numeric `descr` (`<f4`, `|u1`, ...) gives a
/// byte count; the array reader names any other.
fn npy_header(r: &mut impl Read) -> std::result::Result<NpyHeader, String> {
    let mut lead = [0u8; 8];
    r.read_exact(&mut lead)
        .map_err(|e| format!("too short for an .npy header ({e})"))?;
    if &lead[..6] != b"\x93NUMPY" {
        return Err("not an .npy file (no \\x93NUMPY magic)".into());
    }
    let (len_bytes, major) = match lead[6] {
        1 => (2, 1),
        2 | 3 => (4, lead[6]),
        v => return Err(format!("unknown .npy format version {v}")),
    };
    let mut len = [0u8; 4];
    r.read_exact(&mut len[..len_bytes])
        .map_err(|e| format!("header length cut short ({e})"))?;
    let header_len = u32::from_le_bytes(len) as usize;
    if header_len > MAX_NPY_HEADER {
        return Err(format!(
            "header of {header_len} bytes (format {major}): not an array header"
        ));
    }
    let mut text = vec![0u8; header_len];
    r.read_exact(&mut text)
        .map_err(|e| format!("header cut short ({e})"))?;
    let text = String::from_utf8_lossy(&text);
    let after = |key: &str| text.find(key).map(|i| &text[i + key.len()..]);
    let shape_text = after("'shape':")
        .and_then(|t| {
            let open = t.find('(')?;
            let close = t[open..].find(')')? + open;
            Some(&t[open + 1..close])
        })
        .ok_or_else(|| format!("header without a shape: {text}"))?;
    let shape = shape_text
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| {
            d.parse::<usize>()
                .map_err(|_| format!("shape dimension `{d}`"))
        })
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let item_size = after("'descr':")
        .and_then(|t| t.trim_start().strip_prefix('\''))
        .and_then(|t| t.split('\'').next())
        .and_then(|d| d.get(2..).and_then(|n| n.parse::<u64>().ok()));
    let elements = shape
        .iter()
        .try_fold(1u64, |acc, &d| acc.checked_mul(d as u64));
    let data_bytes = match item_size {
        Some(size) => elements.and_then(|n| n.checked_mul(size)),
        None => Some(0),
    };
    Ok(NpyHeader {
        shape,
        data_bytes,
        data_offset: (6 + 2 + len_bytes + header_len) as u64,
    })
}

/// Refuses an array whose header declares more data than `available` bytes after the header
/// (a damaged or hostile header would otherwise make the reader allocate it all).
fn check_declared_size(path: &Path, what: &str, header: &NpyHeader, available: u64) -> Result<()> {
    match header.data_bytes {
        Some(n) if n <= available => Ok(()),
        declared => Err(bad(
            path,
            format!(
                "{what} declares shape {:?} ({}) but holds only {available} bytes of data: \
                 truncated or damaged",
                header.shape,
                declared.map_or("more bytes than can be counted".to_string(), |n| format!(
                    "{n} bytes"
                ))
            ),
        )),
    }
}

/// Checks the header of the `.npy` in `r` (the contents of `path`) against its size before
/// any array is allocated; leaves `r` at its start.
fn check_npy(path: &Path, r: &mut (impl Read + Seek)) -> Result<()> {
    let size = r.seek(SeekFrom::End(0)).map_err(|e| read_err(path, e))?;
    r.rewind().map_err(|e| read_err(path, e))?;
    let header =
        npy_header(r).map_err(|e| bad(path, format!("not a float32/float64 .npy array: {e}")))?;
    r.rewind().map_err(|e| read_err(path, e))?;
    check_declared_size(
        path,
        "the array",
        &header,
        size.saturating_sub(header.data_offset),
    )
}

/// Deflate's largest expansion (zlib's technical details: 1032:1), bounding what an `.npz`
/// entry's declared size may be.
const MAX_DEFLATE_RATIO: u64 = 1032;

/// Checks each named entry of the `.npz` in `r` (the contents of `path`): its declared size
/// against its compressed size, and its array header against its declared size, before any
/// array is allocated.
fn check_npz_entries(path: &Path, r: &mut (impl Read + Seek), names: &[&str]) -> Result<()> {
    let mut zip =
        zip::ZipArchive::new(r).map_err(|e| bad(path, format!("not an .npz archive: {e}")))?;
    for name in names {
        // The entry the array reader opens: `name.npy`, or else `name` itself. One that is
        // absent is the reader's to report; one present but unopenable here must not reach it.
        let with_suffix = format!("{name}.npy");
        let entry_name = if zip.index_for_name(&with_suffix).is_some() {
            with_suffix
        } else {
            name.to_string()
        };
        let mut entry = match zip.by_name(&entry_name) {
            Ok(e) => e,
            Err(zip::result::ZipError::FileNotFound) => continue,
            Err(e) => return Err(bad(path, format!("entry `{entry_name}`: {e}"))),
        };
        let (size, packed) = (entry.size(), entry.compressed_size());
        let bound = match entry.compression() {
            zip::CompressionMethod::Stored => packed,
            _ => packed
                .saturating_mul(MAX_DEFLATE_RATIO)
                .saturating_add(1024),
        };
        if size > bound {
            return Err(bad(
                path,
                format!(
                    "entry `{entry_name}` declares {size} bytes from {packed} compressed: damaged"
                ),
            ));
        }
        let header =
            npy_header(&mut entry).map_err(|e| bad(path, format!("entry `{entry_name}`: {e}")))?;
        check_declared_size(
            path,
            &format!("entry `{entry_name}`"),
            &header,
            size.saturating_sub(header.data_offset),
        )?;
    }
    Ok(())
}

/// A float `.npy` array as `T` from `r` (the contents of `path`), its header checked against
/// the size first: read as `T`, or else as the other float type `U` and converted.
fn read_float_npy<T, U, R>(path: &Path, mut r: R, convert: impl Fn(U) -> T) -> Result<ArrayD<T>>
where
    T: ndarray_npy::ReadableElement + Clone,
    U: ndarray_npy::ReadableElement + Clone,
    R: Read + Seek,
{
    check_npy(path, &mut r)?;
    match ArrayD::<T>::read_npy(&mut r) {
        Ok(a) => Ok(a),
        Err(first) => {
            r.rewind().map_err(|e| read_err(path, e))?;
            match ArrayD::<U>::read_npy(&mut r) {
                Ok(a) => Ok(a.mapv(convert)),
                Err(_) => Err(bad(
                    path,
                    format!("not a float32/float64 .npy array: {first}"),
                )),
            }
        }
    }
}

fn open(path: &Path) -> Result<File> {
    File::open(path).map_err(|e| read_err(path, e))
}

fn npy_any(path: &Path, r: impl Read + Seek) -> Result<ArrayD<f32>> {
    read_float_npy(path, r, |v: f64| v as f32)
}

/// A float64 or float32 `.npy` array as f64, its header checked against the file first.
pub fn read_npy_f64(path: &Path) -> Result<ArrayD<f64>> {
    parse_npy_f64_from(path, open(path)?)
}

/// [`read_npy_f64`] of `bytes`, the contents of `path` (named in errors).
pub fn parse_npy_f64(path: &Path, bytes: &[u8]) -> Result<ArrayD<f64>> {
    parse_npy_f64_from(path, Cursor::new(bytes))
}

fn parse_npy_f64_from(path: &Path, r: impl Read + Seek) -> Result<ArrayD<f64>> {
    read_float_npy(path, r, |v: f32| f64::from(v))
}

fn npz_array<R: Read + Seek>(
    path: &Path,
    npz: &mut NpzReader<R>,
    name: &str,
) -> Result<ArrayD<f32>> {
    match npz.by_name::<ndarray::OwnedRepr<f32>, IxDyn>(name) {
        Ok(a) => Ok(a),
        Err(e32) => match npz.by_name::<ndarray::OwnedRepr<f64>, IxDyn>(name) {
            Ok(a) => Ok(a.mapv(|v| v as f32)),
            Err(_) => Err(bad(
                path,
                format!(
                    "array `{name}` is not a float32/float64 array ({e32}); an object array of \
                     ragged maps (monodepth2's gt_depths.npz) cannot be read: re-export the \
                     ground truth with `monoba export-gt`"
                ),
            )),
        },
    }
}

/// Reads a stack of maps from `.npy` or `.npz` (module docs); honours `shapes` in an `.npz`.
/// A directory is read as its `.npy` files in name order (one or more maps each), as
/// `monoba predict` and the synthetic world's truth write them.
pub fn read_maps(path: &Path) -> Result<Vec<DepthMap>> {
    if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| read_err(path, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "npy"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(bad(path, "a directory of predictions holds no .npy file"));
        }
        let mut maps = Vec::new();
        for f in &files {
            maps.extend(to_maps(f, npy_any(f, open(f)?)?)?);
        }
        return Ok(maps);
    }
    let format = map_format(path)?;
    maps_from(path, format, open(path)?)
}

/// [`read_maps`] of `bytes`, the contents of the `.npy` or `.npz` file `path` (its extension
/// says which; named in errors).
pub fn parse_maps(path: &Path, bytes: &[u8]) -> Result<Vec<DepthMap>> {
    let format = map_format(path)?;
    maps_from(path, format, Cursor::new(bytes))
}

#[derive(Debug, Clone, Copy)]
enum MapFormat {
    Npy,
    Npz,
}

fn map_format(path: &Path) -> Result<MapFormat> {
    match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "npy" => Ok(MapFormat::Npy),
        "npz" => Ok(MapFormat::Npz),
        other => Err(bad(
            path,
            format!("expected a .npy or .npz file, found extension `{other}`"),
        )),
    }
}

fn maps_from<R: Read + Seek>(path: &Path, format: MapFormat, mut r: R) -> Result<Vec<DepthMap>> {
    if let MapFormat::Npy = format {
        return to_maps(path, npy_any(path, r)?);
    }
    let names: Vec<String> = NpzReader::new(&mut r)
        .map_err(|e| bad(path, format!("not an .npz archive: {e}")))?
        .names()
        .map_err(|e| bad(path, e.to_string()))?
        .into_iter()
        .map(|n| n.trim_end_matches(".npy").to_string())
        .collect();
    let name = ARRAY_NAMES
        .iter()
        .find(|n| names.iter().any(|m| m == *n))
        .map(|n| n.to_string())
        .or_else(|| (names.len() == 1).then(|| names[0].clone()))
        .ok_or_else(|| {
            bad(
                path,
                format!(
                    "no array named {ARRAY_NAMES:?} and not exactly one array: found {names:?}"
                ),
            )
        })?;
    check_npz_entries(path, &mut r, &[&name, "shapes"])?;
    let mut npz =
        NpzReader::new(&mut r).map_err(|e| bad(path, format!("not an .npz archive: {e}")))?;
    let mut maps = to_maps(path, npz_array(path, &mut npz, &name)?)?;
    if names.iter().any(|n| n == "shapes") {
        let shapes: ArrayD<i32> = npz
            .by_name("shapes")
            .map_err(|e| bad(path, format!("`shapes` is not int32: {e}")))?;
        if shapes.shape() != [maps.len(), 2] {
            return Err(bad(
                path,
                format!(
                    "`shapes` has shape {:?}, expected [{}, 2]",
                    shapes.shape(),
                    maps.len()
                ),
            ));
        }
        for (i, map) in maps.iter_mut().enumerate() {
            let (h, w) = (shapes[[i, 0]], shapes[[i, 1]]);
            if h <= 0 || w <= 0 || h as usize > map.height || w as usize > map.width {
                return Err(bad(
                    path,
                    format!(
                        "`shapes[{i}]` = ({h}, {w}) does not fit the {}x{} data",
                        map.height, map.width
                    ),
                ));
            }
            *map = crop_top_left(map, h as usize, w as usize);
        }
    }
    Ok(maps)
}

fn crop_top_left(map: &DepthMap, height: usize, width: usize) -> DepthMap {
    if map.height == height && map.width == width {
        return map.clone();
    }
    let mut data = Vec::with_capacity(height * width);
    for r in 0..height {
        data.extend_from_slice(&map.data[r * map.width..r * map.width + width]);
    }
    DepthMap {
        height,
        width,
        data,
    }
}

/// A sibling temporary path, so a write is atomic by rename and an existing file survives a
/// failed write.
pub fn temp_path_for(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

fn write_atomically(
    path: &Path,
    write: impl FnOnce(&Path) -> std::result::Result<(), String>,
) -> Result<()> {
    let tmp = temp_path_for(path);
    let result = write(&tmp).and_then(|()| std::fs::rename(&tmp, path).map_err(|e| e.to_string()));
    if let Err(message) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(EvalError::Write {
            path: path.to_path_buf(),
            message,
        });
    }
    Ok(())
}

/// Stacks maps into `[N, Hmax, Wmax]`, zero-padded, with their true shapes.
fn stack(maps: &[DepthMap]) -> (Array3<f32>, Array2<i32>) {
    let h = maps.iter().map(|m| m.height).max().unwrap_or(0);
    let w = maps.iter().map(|m| m.width).max().unwrap_or(0);
    let mut data = Array3::<f32>::zeros((maps.len(), h, w));
    let mut shapes = Array2::<i32>::zeros((maps.len(), 2));
    for (i, m) in maps.iter().enumerate() {
        let view = ndarray::ArrayView2::from_shape((m.height, m.width), &m.data)
            .expect("map data matches its size");
        data.slice_mut(s![i, ..m.height, ..m.width]).assign(&view);
        shapes[[i, 0]] = m.height as i32;
        shapes[[i, 1]] = m.width as i32;
    }
    (data, shapes)
}

/// Writes ground truth as a compressed `.npz` (`data`, and `shapes` when sizes differ),
/// atomically.
pub fn write_gt_npz(path: &Path, maps: &[DepthMap]) -> Result<()> {
    let (data, shapes) = stack(maps);
    let ragged = maps
        .iter()
        .any(|m| m.height != data.dim().1 || m.width != data.dim().2);
    // Compressed in memory first: a zip writer that fails on the file (a full disk) prints
    // its own raw error when dropped; the file write below reports the OS error instead.
    let compressed = npz_bytes(&data, ragged.then_some(&shapes)).map_err(|e| EvalError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    write_atomically(path, |tmp| {
        let mut file = BufWriter::new(File::create(tmp).map_err(|e| e.to_string())?);
        file.write_all(&compressed)
            .and_then(|()| file.flush())
            .map_err(|e| e.to_string())
    })
}

/// A compressed `.npz` of `data` (and `shapes`), in memory.
fn npz_bytes(
    data: &Array3<f32>,
    shapes: Option<&Array2<i32>>,
) -> std::result::Result<Vec<u8>, ndarray_npy::WriteNpzError> {
    let mut npz = NpzWriter::new_compressed(Cursor::new(Vec::new()));
    npz.add_array("data", data)?;
    if let Some(shapes) = shapes {
        npz.add_array("shapes", shapes)?;
    }
    Ok(npz.finish()?.into_inner())
}

/// Writes maps of one size as a float32 `[N, H, W]` `.npy`, atomically.
pub fn write_maps_npy(path: &Path, maps: &[DepthMap]) -> Result<()> {
    let (data, _) = stack(maps);
    if maps
        .iter()
        .any(|m| m.height != data.dim().1 || m.width != data.dim().2)
    {
        return Err(EvalError::Write {
            path: path.to_path_buf(),
            message: "maps of different sizes cannot share one .npy; use .npz".to_string(),
        });
    }
    write_atomically(path, |tmp| {
        let file = File::create(tmp).map_err(|e| e.to_string())?;
        data.write_npy(BufWriter::new(file))
            .map_err(|e| e.to_string())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(h: usize, w: usize, start: f32) -> DepthMap {
        DepthMap {
            height: h,
            width: w,
            data: (0..h * w).map(|i| start + i as f32).collect(),
        }
    }

    /// A `shapes` entry larger than the stored maps (or not positive) is refused, naming the
    /// entry and the data's size, instead of cropping past the data.
    #[test]
    fn shapes_that_do_not_fit_the_stored_maps_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gt.npz");
        let (data, _) = stack(&[m(2, 3, 1.0), m(2, 3, 5.0)]);
        for (entry, bad_shape) in [(1, [3, 3]), (0, [2, 4]), (1, [0, 2]), (0, [-1, 3])] {
            let mut shapes = Array2::<i32>::from_elem((2, 2), 2);
            shapes[[entry, 0]] = bad_shape[0];
            shapes[[entry, 1]] = bad_shape[1];
            std::fs::write(&path, npz_bytes(&data, Some(&shapes)).unwrap()).unwrap();
            let msg = read_maps(&path).unwrap_err().to_string();
            assert!(
                msg.contains("gt.npz")
                    && msg.contains(&format!("shapes[{entry}]"))
                    && msg.contains("does not fit the 2x3 data"),
                "{bad_shape:?}: {msg}"
            );
        }
        // Shapes inside the data crop it.
        let shapes = Array2::<i32>::from_shape_vec((2, 2), vec![2, 3, 1, 2]).unwrap();
        std::fs::write(&path, npz_bytes(&data, Some(&shapes)).unwrap()).unwrap();
        let maps = read_maps(&path).unwrap();
        assert_eq!((maps[1].height, maps[1].width), (1, 2));
    }

    #[test]
    fn ragged_ground_truth_round_trips_through_npz() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gt.npz");
        let maps = vec![m(2, 3, 1.0), m(3, 2, 10.0), m(3, 3, 20.0)];
        write_gt_npz(&path, &maps).unwrap();
        assert_eq!(read_maps(&path).unwrap(), maps);
        // Uniform sizes: no `shapes` needed, and an .npy works as well.
        let same = vec![m(2, 3, 1.0), m(2, 3, 7.0)];
        write_gt_npz(&path, &same).unwrap();
        assert_eq!(read_maps(&path).unwrap(), same);
        let npy = dir.path().join("pred.npy");
        write_maps_npy(&npy, &same).unwrap();
        assert_eq!(read_maps(&npy).unwrap(), same);
        // A directory of one-map files, in name order.
        let per_frame = dir.path().join("frames");
        std::fs::create_dir(&per_frame).unwrap();
        write_maps_npy(&per_frame.join("0000000001.npy"), &same[1..]).unwrap();
        write_maps_npy(&per_frame.join("0000000000.npy"), &same[..1]).unwrap();
        assert_eq!(read_maps(&per_frame).unwrap(), same);
        assert!(write_maps_npy(&npy, &maps).is_err());
    }

    #[test]
    fn wrong_rank_and_corrupt_files_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pred.npy");
        ndarray::Array1::<f32>::zeros(5)
            .write_npy(File::create(&path).unwrap())
            .unwrap();
        let msg = read_maps(&path).unwrap_err().to_string();
        assert!(msg.contains("pred.npy") && msg.contains("[5]"), "{msg}");
        ndarray::Array4::<f32>::zeros((2, 3, 4, 5))
            .write_npy(File::create(&path).unwrap())
            .unwrap();
        let msg = read_maps(&path).unwrap_err().to_string();
        assert!(msg.contains("[2, 3, 4, 5]"), "{msg}");
        std::fs::write(&path, b"garbage").unwrap();
        let msg = read_maps(&path).unwrap_err().to_string();
        assert!(msg.contains("pred.npy") && msg.contains("float32"), "{msg}");
        let npz = dir.path().join("pred.npz");
        std::fs::write(&npz, b"PK garbage").unwrap();
        assert!(read_maps(&npz)
            .unwrap_err()
            .to_string()
            .contains("not an .npz"));
        let txt = dir.path().join("pred.txt");
        assert!(read_maps(&txt).unwrap_err().to_string().contains("`txt`"));
    }

    use monoba_testkit::npy_f4_bytes as npy_with_header;

    #[test]
    fn a_header_declaring_more_data_than_the_file_holds_is_refused_before_allocating() {
        let dir = tempfile::tempdir().unwrap();
        // 144 bytes on disk declaring ~4 PB: read as is, it aborts the process.
        let huge = npy_with_header("(99999999, 99999, 99)", &[0; 16]);
        let path = dir.path().join("pred.npy");
        std::fs::write(&path, &huge).unwrap();
        let msg = read_maps(&path).unwrap_err().to_string();
        assert!(
            msg.contains("pred.npy") && msg.contains("99999999") && msg.contains("16 bytes"),
            "{msg}"
        );
        assert!(read_npy_f64(&path).is_err());
        // A byte count that overflows u64 is refused as well.
        let overflow = npy_with_header("(18446744073709551615, 4)", &[]);
        std::fs::write(&path, &overflow).unwrap();
        assert!(read_maps(&path)
            .unwrap_err()
            .to_string()
            .contains("damaged"));
        // One value short: truncated.
        std::fs::write(&path, npy_with_header("(1, 2, 2)", &[0; 12])).unwrap();
        assert!(read_maps(&path)
            .unwrap_err()
            .to_string()
            .contains("truncated"));
        // The same lie inside an .npz, stored and deflated.
        for method in [
            zip::CompressionMethod::Stored,
            zip::CompressionMethod::Deflated,
        ] {
            let npz = dir.path().join("gt.npz");
            let mut w = zip::ZipWriter::new(File::create(&npz).unwrap());
            let options = zip::write::SimpleFileOptions::default().compression_method(method);
            w.start_file("gt_depths.npy", options).unwrap();
            std::io::Write::write_all(&mut w, &huge).unwrap();
            w.finish().unwrap();
            let msg = read_maps(&npz).unwrap_err().to_string();
            assert!(
                msg.contains("gt.npz") && msg.contains("gt_depths.npy") && msg.contains("99999999"),
                "{method:?}: {msg}"
            );
        }
        // An honest file still reads.
        let ok: Vec<u8> = [1.0f32, 2.0, 3.0, 4.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(&path, npy_with_header("(1, 2, 2)", &ok)).unwrap();
        assert_eq!(read_maps(&path).unwrap()[0].data, vec![1.0, 2.0, 3.0, 4.0]);
    }

    /// Overwrites the uncompressed size of every entry of the zip archive `bytes`, in its local
    /// headers and its central directory (APPNOTE 4.3.7 and 4.3.12: offsets 22 and 24).
    fn declare_uncompressed_size(bytes: &mut [u8], size: u32) {
        let mut i = 0;
        while i + 4 <= bytes.len() {
            let offset = match &bytes[i..i + 4] {
                [0x50, 0x4b, 0x03, 0x04] => Some(22),
                [0x50, 0x4b, 0x01, 0x02] => Some(24),
                _ => None,
            };
            if let Some(o) = offset {
                bytes[i + o..i + o + 4].copy_from_slice(&size.to_le_bytes());
            }
            i += 1;
        }
    }

    #[test]
    fn an_npz_entry_declaring_more_than_its_compressed_bytes_can_hold_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let maps = vec![m(4, 6, 1.0), m(4, 6, 2.0)];
        for (method, declared) in [
            // Stored: the entry holds exactly its declared size.
            (zip::CompressionMethod::Stored, 1 << 30),
            // Deflated: no stream of this size inflates past 1032 times its length.
            (zip::CompressionMethod::Deflated, u32::MAX),
        ] {
            let npz = dir.path().join("gt.npz");
            let mut w = zip::ZipWriter::new(File::create(&npz).unwrap());
            let options = zip::write::SimpleFileOptions::default().compression_method(method);
            w.start_file("gt_depths.npy", options).unwrap();
            write_maps_npy(&dir.path().join("one.npy"), &maps).unwrap();
            let npy = std::fs::read(dir.path().join("one.npy")).unwrap();
            std::io::Write::write_all(&mut w, &npy).unwrap();
            w.finish().unwrap();
            assert_eq!(
                read_maps(&npz).unwrap(),
                maps,
                "{method:?}: the honest archive"
            );
            let mut bytes = std::fs::read(&npz).unwrap();
            declare_uncompressed_size(&mut bytes, declared);
            std::fs::write(&npz, &bytes).unwrap();
            let msg = read_maps(&npz).unwrap_err().to_string();
            assert!(
                msg.contains("gt.npz")
                    && msg.contains("gt_depths.npy")
                    && msg.contains(&format!("declares {declared} bytes from"))
                    && msg.contains("damaged"),
                "{method:?}: {msg}"
            );
        }
    }

    #[test]
    fn f64_and_nchw_predictions_are_accepted() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pred.npy");
        let a = ndarray::Array4::<f64>::from_shape_fn((2, 1, 2, 2), |(n, _, y, x)| {
            (n * 4 + y * 2 + x) as f64
        });
        a.write_npy(File::create(&path).unwrap()).unwrap();
        let maps = read_maps(&path).unwrap();
        assert_eq!(maps.len(), 2);
        assert_eq!(maps[1].data, vec![4.0, 5.0, 6.0, 7.0]);
    }
}
