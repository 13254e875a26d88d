//! Writes the seed inputs of the fuzz targets into `OUT/<target>/`: files of the synthetic
//! world (a tiny one, as the tests use), its prepared snippets, arrays and poses written by
//! monoba's own writers, a MATLAB v5 grid, PPM frames, and small pieces of the real KITTI
//! sample when `../shared/data` (or `$MONOBA_SHARED_DATA`) is there. Run by
//! `scripts/fuzz_seeds.sh`; nothing it writes is committed.

use std::path::{Path, PathBuf};

use monoba_data::prepare::{prepare, PrepareConfig};
use monoba_data::sources::kitti_sequences;
use monoba_eval::arrays::{write_gt_npz, write_maps_npy};
use monoba_eval::pose::{format_kitti_poses, format_tum, parse_kitti_poses, TumPose};
use monoba_eval::DepthMap;
use ndarray_npy::WriteNpyExt;

type Result<T = ()> = std::result::Result<T, Box<dyn std::error::Error>>;

/// Seeds stay small: libFuzzer's `-max_len` defaults to the largest seed.
const MAX_SEED_BYTES: usize = 64 * 1024;

struct Seeds {
    out: PathBuf,
}

impl Seeds {
    fn put(&self, target: &str, name: &str, bytes: &[u8]) -> Result {
        let dir = self.out.join(target);
        std::fs::create_dir_all(&dir)?;
        let bytes = &bytes[..bytes.len().min(MAX_SEED_BYTES)];
        std::fs::write(dir.join(name), bytes)?;
        Ok(())
    }

    fn put_file(&self, target: &str, name: &str, file: &Path) -> Result {
        self.put(target, name, &std::fs::read(file)?)
    }

    /// The first `lines` lines of `file`.
    fn put_head(&self, target: &str, name: &str, file: &Path, lines: usize) -> Result {
        let text = std::fs::read_to_string(file)?;
        let head: Vec<&str> = text.lines().take(lines).collect();
        self.put(target, name, (head.join("\n") + "\n").as_bytes())
    }
}

fn files(dir: &Path, ext: &str) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    v.sort();
    Ok(v)
}

/// A MATLAB v5 file with one uncompressed double array (`monoba_testkit::mat_v5_bytes`, the
/// writer of the Make3D tests); `data` is column-major.
fn mat_file(name: &str, dims: &[usize], data: &[f64]) -> Vec<u8> {
    let dims: Vec<i32> = dims.iter().map(|&d| d as i32).collect();
    monoba_testkit::mat_v5_bytes(name, &dims, data, false)
}

fn ppm(width: u32, height: u32, fill: u8) -> Vec<u8> {
    let mut v = format!("P6\n# seed\n{width} {height}\n255\n").into_bytes();
    v.extend((0..width * height * 3).map(|i| fill.wrapping_add(i as u8)));
    v
}

fn synthetic(seeds: &Seeds, work: &Path) -> Result {
    let world = work.join("world");
    let config = monoba_synth::SynthConfig {
        drives: 2,
        frames_per_drive: 8,
        width: 128,
        height: 40,
        lidar_azimuth_step_deg: 2.0,
        ..monoba_synth::SynthConfig::default()
    };
    monoba_synth::generate(&config, &world)?;
    let date = world.join(monoba_synth::SYNTH_DATE);
    for f in files(&date, "txt")? {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        seeds.put_file("kitti_calib", &format!("synth_{name}"), &f)?;
    }
    let drive = std::fs::read_dir(&date)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .min()
        .ok_or("the synthetic world has no drive")?;
    let scans = files(&drive.join("velodyne_points/data"), "bin")?;
    seeds.put_file("kitti_velodyne", "synth.bin", &scans[0])?;
    let packets = files(&drive.join("oxts/data"), "txt")?;
    seeds.put_file("kitti_oxts", "synth_one.txt", &packets[0])?;
    let all: Vec<String> = packets
        .iter()
        .map(std::fs::read_to_string)
        .collect::<std::io::Result<_>>()?;
    seeds.put("kitti_oxts", "synth_all.txt", all.concat().as_bytes())?;
    for sensor in ["oxts", "image_02", "velodyne_points"] {
        let t = drive.join(sensor).join("timestamps.txt");
        if t.is_file() {
            seeds.put_file("kitti_timestamps", &format!("synth_{sensor}.txt"), &t)?;
        }
    }
    for f in files(&world.join("splits"), "txt").unwrap_or_default() {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        seeds.put_head("kitti_splits", &format!("synth_{name}"), &f, 40)?;
    }
    let images = files(&drive.join("image_02/data"), "png")?;
    let png = std::fs::read(&images[0])?;
    seeds.put("image_decode", "synth.png", &[&[0u8][..], &png].concat())?;
    // Dense truth as the synthetic world writes it.
    for dir in walk_dirs(&world.join("truth")) {
        if let Some(npy) = files(&dir, "npy")?.first() {
            let name = dir.file_name().unwrap().to_string_lossy().into_owned();
            seeds.put_file("synth_npy", &format!("{name}.npy"), npy)?;
        }
    }

    let prepared = work.join("prepared");
    for (jpeg, out) in [(false, prepared.clone()), (true, work.join("prepared-jpg"))] {
        let config = PrepareConfig {
            width: 32,
            height: 16,
            jpeg,
            ..PrepareConfig::default()
        };
        prepare(&kitti_sequences(&world)?, &config, &out, &|| {})?;
        let seq = std::fs::read_dir(&out)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir())
            .min()
            .ok_or("prepare wrote no sequence")?;
        let (ext, pick) = if jpeg { ("jpg", 1u8) } else { ("png", 0u8) };
        let frame = std::fs::read(&files(&seq, ext)?[0])?;
        seeds.put(
            "image_decode",
            &format!("prepared.{ext}"),
            &[&[pick][..], &frame].concat(),
        )?;
        if !jpeg {
            seeds.put_file(
                "data_intrinsics",
                "prepared.txt",
                &seq.join("intrinsics.txt"),
            )?;
            seeds.put_head("data_snippets", "train.txt", &out.join("train.txt"), 40)?;
            seeds.put_file("data_snippets", "val.txt", &out.join("val.txt"))?;
            seeds.put_file(
                "train_prepare_json",
                "prepare.json",
                &out.join("prepare.json"),
            )?;
        }
    }
    Ok(())
}

fn walk_dirs(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for p in entries.filter_map(|e| e.ok().map(|e| e.path())) {
            if p.is_dir() {
                out.push(p.clone());
                out.extend(walk_dirs(&p));
            }
        }
    }
    out.sort();
    out
}

fn arrays(seeds: &Seeds, work: &Path) -> Result {
    let map = |h: usize, w: usize, start: f32| DepthMap {
        height: h,
        width: w,
        data: (0..h * w).map(|i| start + i as f32 * 0.5).collect(),
    };
    let same = vec![map(2, 3, 1.0), map(2, 3, 7.0)];
    let ragged = vec![map(2, 3, 1.0), map(3, 2, 10.0)];
    let p = work.join("maps.npy");
    write_maps_npy(&p, &same)?;
    seeds.put_file("eval_npy", "maps_f32.npy", &p)?;
    let f64_nchw = ndarray::Array4::<f64>::from_shape_fn((2, 1, 2, 2), |(n, _, y, x)| {
        (n * 4 + y * 2 + x) as f64
    });
    let mut bytes = Vec::new();
    f64_nchw.write_npy(&mut bytes)?;
    seeds.put("eval_npy", "maps_f64_nchw.npy", &bytes)?;
    for (name, maps) in [("uniform", &same), ("ragged", &ragged)] {
        let p = work.join(format!("{name}.npz"));
        write_gt_npz(&p, maps)?;
        seeds.put_file("eval_npz", &format!("{name}.npz"), &p)?;
    }
    // Poses: a short real trajectory when the shared data is there, else a straight line.
    let text = match shared_dir() {
        Some(d) => std::fs::read_to_string(d.join("kitti_odometry_poses/09.txt"))?
            .lines()
            .take(8)
            .collect::<Vec<_>>()
            .join("\n"),
        None => (0..8)
            .map(|i| format!("1 0 0 0 0 1 0 0 0 0 1 {}", i as f64 * 0.8))
            .collect::<Vec<_>>()
            .join("\n"),
    };
    let poses = parse_kitti_poses(Path::new("09.txt"), &text)?;
    seeds.put(
        "eval_kitti_poses",
        "poses.txt",
        format_kitti_poses(&poses).as_bytes(),
    )?;
    let tum: Vec<TumPose> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| TumPose {
            timestamp: i as f64 * 0.1,
            pose: *p,
        })
        .collect();
    let tum_text = format!("# timestamp tx ty tz qx qy qz qw\n{}", format_tum(&tum));
    seeds.put("eval_tum", "snippet.txt", tum_text.as_bytes())?;
    let stack =
        ndarray::Array3::<f64>::from_shape_fn((poses.len(), 4, 4), |(i, r, c)| poses[i][(r, c)]);
    let mut bytes = Vec::new();
    stack.write_npy(&mut bytes)?;
    seeds.put("eval_pose_npy", "poses_f64.npy", &bytes)?;
    let mut bytes = Vec::new();
    stack.mapv(|v| v as f32).write_npy(&mut bytes)?;
    seeds.put("eval_pose_npy", "poses_f32.npy", &bytes)?;
    // Make3D: small grids (rows x cols x 4); one of the protocol's 55x305 would be 537 kB.
    for (name, rows, cols) in [("small", 3usize, 4usize), ("tall", 21, 8)] {
        let data: Vec<f64> = (0..rows * cols * 4)
            .map(|i| (i % 97) as f64 * 0.7)
            .collect();
        seeds.put(
            "eval_make3d",
            &format!("{name}.mat"),
            &mat_file("Position3DGrid", &[rows, cols, 4], &data),
        )?;
    }
    seeds.put(
        "data_intrinsics",
        "fx_fy_cx_cy.txt",
        b"721.5 721.5 609.6 172.9\n",
    )?;
    seeds.put(
        "data_intrinsics",
        "k3x3.txt",
        b"721.5 0 609.6\n0 721.5 172.9\n0 0 1\n",
    )?;
    seeds.put(
        "data_ppm",
        "two_frames.ppm",
        &[ppm(4, 2, 10), ppm(3, 3, 200)].concat(),
    )?;
    seeds.put("data_ppm", "one_frame.ppm", &ppm(16, 8, 0))?;
    Ok(())
}

fn shared_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MONOBA_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"));
    dir.is_dir().then_some(dir)
}

fn real(seeds: &Seeds) -> Result {
    let Some(shared) = shared_dir() else {
        println!("no shared data (../shared/data or $MONOBA_SHARED_DATA): synthetic seeds only");
        return Ok(());
    };
    let date = shared.join("kitti_raw_sample/2011_09_26");
    for f in files(&date, "txt")? {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        seeds.put_file("kitti_calib", &format!("real_{name}"), &f)?;
        if name == "calib_cam_to_cam.txt" {
            let p_rect = std::fs::read_to_string(&f)?
                .lines()
                .find(|l| l.starts_with("P_rect_02:"))
                .map(str::to_string)
                .ok_or("no P_rect_02")?;
            seeds.put("data_intrinsics", "real_p_rect_02.txt", p_rect.as_bytes())?;
        }
    }
    let drive = date.join("2011_09_26_drive_0000_sync");
    let scan = std::fs::read(drive.join("velodyne_points/data/0000000000.bin"))?;
    // The first 256 points of a real scan: real values, a seed of fuzzing size.
    seeds.put(
        "kitti_velodyne",
        "real_head.bin",
        &scan[..scan.len().min(256 * 16)],
    )?;
    // A 64x32 crop of a real frame, re-encoded (the full frame is ~900 kB).
    let img = image::open(drive.join("image_02/data/0000000000.png"))?.to_rgb8();
    let crop = image::imageops::crop_imm(&img, 600, 180, 64, 32).to_image();
    let mut png = Vec::new();
    crop.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
    seeds.put(
        "image_decode",
        "real_crop.png",
        &[&[0u8][..], &png].concat(),
    )?;
    let mut jpg = Vec::new();
    crop.write_to(
        &mut std::io::Cursor::new(&mut jpg),
        image::ImageFormat::Jpeg,
    )?;
    seeds.put(
        "image_decode",
        "real_crop.jpg",
        &[&[1u8][..], &jpg].concat(),
    )?;
    // A 16-bit depth PNG from the crop's grey levels (the benchmark's format).
    let depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(64, 32, |x, y| {
        image::Luma([crop.get_pixel(x, y)[0] as u16 * 64])
    });
    let mut png16 = Vec::new();
    depth.write_to(
        &mut std::io::Cursor::new(&mut png16),
        image::ImageFormat::Png,
    )?;
    seeds.put("kitti_benchmark_depth", "depth16.png", &png16)?;
    let mut ppm_frame = format!("P6\n{} {}\n255\n", crop.width(), crop.height()).into_bytes();
    ppm_frame.extend_from_slice(crop.as_raw());
    seeds.put("data_ppm", "real_crop.ppm", &ppm_frame)?;
    let splits = shared.join("splits");
    for (list, target) in [
        ("eigen/test_files.txt", "kitti_splits"),
        ("sfmlearner/test_files_eigen.txt", "kitti_splits"),
        ("eigen_zhou/train_files.txt", "kitti_splits"),
        ("eigen_benchmark/test_files.txt", "kitti_splits"),
        ("sfmlearner/static_frames.txt", "kitti_static_frames"),
        ("sfmlearner/test_scenes_eigen.txt", "kitti_test_scenes"),
    ] {
        let name = list.replace('/', "_");
        seeds.put_head(target, &name, &splits.join(list), 40)?;
    }
    for seq in ["00", "09"] {
        let p = shared.join(format!("kitti_odometry_poses/{seq}.txt"));
        seeds.put_head("eval_kitti_poses", &format!("real_{seq}.txt"), &p, 20)?;
    }
    Ok(())
}

fn main() -> Result {
    let out = PathBuf::from(std::env::args().nth(1).ok_or("usage: seeds OUT")?);
    let work = tempfile::tempdir()?;
    let seeds = Seeds { out };
    synthetic(&seeds, work.path())?;
    arrays(&seeds, work.path())?;
    real(&seeds)?;
    // A synthetic 16-bit depth PNG even without the shared data.
    let depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(8, 4, |x, y| {
        image::Luma([(x * 1000 + y * 10) as u16])
    });
    let mut png16 = Vec::new();
    depth.write_to(
        &mut std::io::Cursor::new(&mut png16),
        image::ImageFormat::Png,
    )?;
    seeds.put("kitti_benchmark_depth", "synth_depth16.png", &png16)?;
    seeds.put(
        "kitti_test_scenes",
        "synth.txt",
        b"2011_09_26_drive_0117\n2011_09_28_drive_0002\n",
    )?;
    seeds.put(
        "kitti_static_frames",
        "synth.txt",
        b"2011_09_26 2011_09_26_drive_0009_sync 0000000386\n",
    )?;
    println!("seeds written to {}", seeds.out.display());
    Ok(())
}
