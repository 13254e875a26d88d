//! Writing a dataset: directory handling, per-frame rendering jobs and the
//! KITTI text files.

use std::fs;
use std::path::Path;
use std::time::Instant;

use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder};
use rayon::prelude::*;

use crate::calib::Rig;
use crate::math::Affine;
use crate::noise::{value_noise, Rng};
use crate::render::{render_camera, scan_lidar, LidarModel, PinholeCamera};
use crate::scene::{DriveStyle, World};
use crate::trajectory::{oxts_line, timestamp, Trajectory, FRAME_DT, OXTS_DATAFORMAT};
use crate::{SynthConfig, SynthError, SynthSummary};

/// The recording date of every synthetic drive (KITTI's 2011_09_26, the date
/// of most Eigen-split test drives).
pub const SYNTH_DATE: &str = "2011_09_26";
const SYNTH_DATE_DASHED: &str = "2011-09-26";
/// Marker written at the root of an output; `force` only deletes outputs that carry it.
pub const MARKER_FILE: &str = "monoba-synth.txt";
/// First frame of drive 1: 13:02:25.964389445 (drive 2011_09_26_0001's first timestamp).
const START_NANOS: u64 = (13 * 3600 + 2 * 60 + 25) * 1_000_000_000 + 964_389_445;
/// Drives start 10 minutes apart.
const DRIVE_SPACING_NANOS: u64 = 600 * 1_000_000_000;
const FRAME_NANOS: u64 = 100_000_000;
/// Street extent before the first and after the last ego position, metres:
/// beyond the lidar's 120 m so that far frames still look down a street.
const STREET_BEHIND: f64 = 30.0;
const STREET_AHEAD: f64 = 150.0;
/// Every k-th training-drive frame goes to the validation list.
const VAL_EVERY: usize = 10;

fn drive_name(d: usize) -> String {
    format!("{SYNTH_DATE}_drive_{:04}_sync", d + 1)
}

/// One line of a drive's drawn style for the marker file, e.g. `arterial, 3 lanes each way,
/// ego lane 1, randomised look, congested`.
fn describe(style: &DriveStyle) -> String {
    let mut parts = vec![if style.arterial {
        format!(
            "arterial, {} lanes each way, ego lane {}",
            style.lanes, style.ego_lane
        )
    } else {
        "city".to_string()
    }];
    if style.appearance.is_some() {
        parts.push("randomised look".into());
    }
    if style.congested {
        parts.push("congested".into());
    }
    if style.survey_paint {
        parts.push("survey paint".into());
    }
    parts.join(", ")
}

fn frame_name(k: usize) -> String {
    format!("{k:010}")
}

/// One drive: its world and trajectory.
struct Drive {
    name: String,
    index: usize,
    style: DriveStyle,
    traj: Trajectory,
    world: World,
}

impl Drive {
    fn new(cfg: &SynthConfig, rig: &Rig, index: usize) -> Self {
        let mut style = DriveStyle::draw(
            &mut Rng::stream(cfg.seed, 3, index as u64),
            cfg.style,
            cfg.randomize,
        );
        // Its own stream, so a world without congestion draws what earlier versions drew.
        style.congested =
            cfg.congestion > 0.0 && Rng::stream(cfg.seed, 4, index as u64).chance(cfg.congestion);
        style.survey_paint = cfg.survey_paint;
        let height_offset = style.appearance.as_ref().map_or(0.0, |a| a.height_offset);
        let mut rng = Rng::stream(cfg.seed, 1, index as u64);
        let traj = Trajectory::random(
            &mut rng,
            rig.imu_height() + height_offset,
            style.ego_lane_centre(),
        );
        let t_end = (cfg.frames_per_drive - 1) as f64 * FRAME_DT;
        let x_end = traj.x_at(t_end);
        let ego_speed = x_end / t_end.max(FRAME_DT);
        let mut world_rng = Rng::stream(cfg.seed, 2, index as u64);
        let mut world = World::generate(
            &mut world_rng,
            -STREET_BEHIND,
            x_end + STREET_AHEAD,
            ego_speed,
            cfg.moving_cars,
            &style,
        );
        world.shadows = cfg.shadows;
        Self {
            name: drive_name(index),
            index,
            style,
            traj,
            world,
        }
    }

    fn world_from_velodyne(&self, rig: &Rig, t: f64) -> Affine {
        self.traj
            .world_from_imu(t)
            .compose(&rig.velodyne_from_imu.inverse())
    }
}

#[derive(Default)]
struct Tally {
    files: usize,
    bytes: u64,
    points: u64,
}

impl Tally {
    fn add(&mut self, o: Tally) {
        self.files += o.files;
        self.bytes += o.bytes;
        self.points += o.points;
    }
}

fn write(path: &Path, bytes: &[u8], tally: &mut Tally) -> Result<(), SynthError> {
    fs::write(path, bytes).map_err(SynthError::io("write", path))?;
    tally.files += 1;
    tally.bytes += bytes.len() as u64;
    Ok(())
}

fn write_png(
    path: &Path,
    w: usize,
    h: usize,
    data: &[u8],
    color: ExtendedColorType,
    tally: &mut Tally,
) -> Result<(), SynthError> {
    let mut buf = Vec::new();
    PngEncoder::new(&mut buf)
        .write_image(data, w as u32, h as u32, color)
        .map_err(|source| SynthError::Png {
            path: path.to_path_buf(),
            source,
        })?;
    write(path, &buf, tally)
}

fn mkdir(path: &Path) -> Result<(), SynthError> {
    fs::create_dir_all(path).map_err(SynthError::io("create directory", path))
}

/// Makes `out` an empty-enough directory: refuses a non-empty one unless
/// `force`, and with `force` deletes only what a previous run wrote (the
/// date directory, `truth/`, `splits/`, the marker), and only if the marker
/// is there. Other files in `out` are left alone.
fn prepare_output(out: &Path, force: bool) -> Result<(), SynthError> {
    if out.exists() {
        if !out.is_dir() {
            return Err(SynthError::NotADirectory {
                path: out.to_path_buf(),
            });
        }
        let non_empty = fs::read_dir(out)
            .map_err(SynthError::io("read directory", out))?
            .next()
            .is_some();
        if non_empty {
            if !force {
                return Err(SynthError::OutputNotEmpty {
                    path: out.to_path_buf(),
                });
            }
            let owned = [SYNTH_DATE, "truth", "splits"].map(|n| out.join(n));
            let marker = out.join(MARKER_FILE);
            if !marker.exists() {
                if let Some(p) = owned.iter().find(|p| p.exists()) {
                    return Err(SynthError::NotSynthOutput {
                        path: p.clone(),
                        dir: out.to_path_buf(),
                    });
                }
            }
            for p in owned.iter().filter(|p| p.exists()) {
                fs::remove_dir_all(p).map_err(SynthError::io("remove", p))?;
            }
            if marker.exists() {
                fs::remove_file(&marker).map_err(SynthError::io("remove", &marker))?;
            }
        }
    }
    mkdir(out)
}

/// Generates the dataset described by `cfg` into `out` (see the crate docs
/// for the layout). Frames render and write in parallel (rayon); the output
/// depends only on `cfg`, never on the thread count.
pub fn generate(cfg: &SynthConfig, out: &Path) -> Result<SynthSummary, SynthError> {
    let start = Instant::now();
    cfg.validate()?;
    prepare_output(out, cfg.force)?;
    let mut tally = Tally::default();
    let rig = Rig::new(cfg.width, cfg.height);
    let drives: Vec<Drive> = (0..cfg.drives)
        .into_par_iter()
        .map(|d| Drive::new(cfg, &rig, d))
        .collect();
    // The marker goes first so that a run that fails half-way can be forced over. It names
    // each drive's drawn style, which the config alone does not show.
    let recorded = SynthConfig {
        force: false,
        ..cfg.clone()
    };
    let styles: String = drives
        .iter()
        .map(|d| format!("{}: {}\n", d.name, describe(&d.style)))
        .collect();
    write(
        &out.join(MARKER_FILE),
        format!(
            "monoba-synth {}\n{recorded:#?}\ndrives:\n{styles}",
            env!("CARGO_PKG_VERSION")
        )
        .as_bytes(),
        &mut tally,
    )?;

    let date_dir = out.join(SYNTH_DATE);
    mkdir(&date_dir)?;
    write(
        &date_dir.join("calib_cam_to_cam.txt"),
        rig.cam_to_cam_text().as_bytes(),
        &mut tally,
    )?;
    write(
        &date_dir.join("calib_velo_to_cam.txt"),
        rig.velo_to_cam_text().as_bytes(),
        &mut tally,
    )?;
    write(
        &date_dir.join("calib_imu_to_velo.txt"),
        rig.imu_to_velo_text().as_bytes(),
        &mut tally,
    )?;

    for drive in &drives {
        tally.add(write_drive_text(cfg, &rig, drive, out)?);
    }

    let lidar = LidarModel::hdl64(cfg.lidar_azimuth_step_deg);
    let jobs: Vec<(usize, usize)> = (0..cfg.drives)
        .flat_map(|d| (0..cfg.frames_per_drive).map(move |k| (d, k)))
        .collect();
    let frame_tallies = jobs
        .par_iter()
        .map(|&(d, k)| write_frame(cfg, &rig, &lidar, &drives[d], k, out))
        .collect::<Result<Vec<_>, _>>()?;
    for t in frame_tallies {
        tally.add(t);
    }

    let (train, val, test) = splits(cfg);
    let splits_dir = out.join("splits");
    mkdir(&splits_dir)?;
    for (name, lines) in [
        ("train_files.txt", &train),
        ("val_files.txt", &val),
        ("test_files.txt", &test),
    ] {
        write(
            &splits_dir.join(name),
            lines.concat().as_bytes(),
            &mut tally,
        )?;
    }

    Ok(SynthSummary {
        out_dir: out.to_path_buf(),
        drives: drives.iter().map(|d| d.name.clone()).collect(),
        frames: jobs.len(),
        files: tally.files,
        bytes: tally.bytes,
        lidar_points: tally.points,
        train_lines: train.len(),
        val_lines: val.len(),
        test_lines: test.len(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Split lines in the monodepth2 grammar, `<date>/<drive> <10-digit frame> l`.
///
/// The last drive is the test drive (all its frames). With a single drive,
/// its last fifth is the test part. Training candidates are the frames of the
/// other drives (or part) with both neighbours inside it; every
/// [`VAL_EVERY`]-th candidate goes to validation. No test frame is a
/// training or validation frame or neighbour.
fn splits(cfg: &SynthConfig) -> (Vec<String>, Vec<String>, Vec<String>) {
    let n = cfg.frames_per_drive;
    let line = |d: usize, k: usize| format!("{SYNTH_DATE}/{} {} l\n", drive_name(d), frame_name(k));
    let (train_drives, train_frames, test_drive, test_frames) = if cfg.drives == 1 {
        let n_test = (n / 5).max(1);
        (1, n - n_test, 0, (n - n_test)..n)
    } else {
        (cfg.drives - 1, n, cfg.drives - 1, 0..n)
    };
    let mut train = Vec::new();
    let mut val = Vec::new();
    let mut i = 0;
    for d in 0..train_drives {
        for k in 1..train_frames - 1 {
            if i % VAL_EVERY == VAL_EVERY - 1 {
                val.push(line(d, k));
            } else {
                train.push(line(d, k));
            }
            i += 1;
        }
    }
    let test = test_frames.map(|k| line(test_drive, k)).collect();
    (train, val, test)
}

fn world_from_cam2(rig: &Rig, drive: &Drive, t: f64) -> Affine {
    drive
        .world_from_velodyne(rig, t)
        .compose(&rig.cam2_from_velodyne.inverse())
}

/// Timestamps, oxts records and poses of one drive, and its directories.
fn write_drive_text(
    cfg: &SynthConfig,
    rig: &Rig,
    drive: &Drive,
    out: &Path,
) -> Result<Tally, SynthError> {
    let mut tally = Tally::default();
    let base = out.join(SYNTH_DATE).join(&drive.name);
    let truth = out.join("truth").join(&drive.name);
    let n = cfg.frames_per_drive;
    let t0 = START_NANOS + drive.index as u64 * DRIVE_SPACING_NANOS;
    let stamps = |offset: i64| -> String {
        (0..n)
            .map(|k| {
                timestamp(
                    SYNTH_DATE_DASHED,
                    (t0 as i64 + k as i64 * FRAME_NANOS as i64 + offset) as u64,
                ) + "\n"
            })
            .collect()
    };
    let mut sensors = vec!["image_02", "image_03", "oxts"];
    if cfg.lidar {
        sensors.push("velodyne_points");
    }
    for s in &sensors {
        mkdir(&base.join(s).join("data"))?;
        write(
            &base.join(s).join("timestamps.txt"),
            stamps(0).as_bytes(),
            &mut tally,
        )?;
    }
    if cfg.lidar {
        // A sweep takes one frame interval, centred on the frame time.
        let half = FRAME_NANOS as i64 / 2;
        write(
            &base.join("velodyne_points/timestamps_start.txt"),
            stamps(-half).as_bytes(),
            &mut tally,
        )?;
        write(
            &base.join("velodyne_points/timestamps_end.txt"),
            stamps(half).as_bytes(),
            &mut tally,
        )?;
    }
    write(
        &base.join("oxts/dataformat.txt"),
        OXTS_DATAFORMAT.as_bytes(),
        &mut tally,
    )?;
    let origin = drive.traj.imu_state(0.0).0;
    for k in 0..n {
        let rec = drive.traj.oxts(k as f64 * FRAME_DT, origin);
        let path = base
            .join("oxts/data")
            .join(format!("{}.txt", frame_name(k)));
        write(&path, oxts_line(&rec).as_bytes(), &mut tally)?;
    }

    mkdir(&truth.join("depth"))?;
    mkdir(&truth.join("moving"))?;
    let first_from_world = world_from_cam2(rig, drive, 0.0).inverse();
    let poses: String = (0..n)
        .map(|k| {
            let pose = first_from_world.compose(&world_from_cam2(rig, drive, k as f64 * FRAME_DT));
            let v: Vec<String> = pose.to_3x4_row_major().iter().map(|&x| sci9(x)).collect();
            v.join(" ") + "\n"
        })
        .collect();
    write(&truth.join("poses_cam2.txt"), poses.as_bytes(), &mut tally)?;
    Ok(tally)
}

/// `%.9e` with a signed two-digit exponent (KITTI odometry poses use `%e`;
/// three more digits keep sub-millimetre positions).
fn sci9(x: f64) -> String {
    let s = format!("{:.9e}", if x == 0.0 { 0.0 } else { x });
    let (m, e) = s.split_once('e').expect("{:e} has an exponent");
    let e: i32 = e.parse().expect("integer exponent");
    format!("{m}e{}{:02}", if e < 0 { '-' } else { '+' }, e.abs())
}

/// Renders and writes frame `k` of `drive`.
fn write_frame(
    cfg: &SynthConfig,
    rig: &Rig,
    lidar: &LidarModel,
    drive: &Drive,
    k: usize,
    out: &Path,
) -> Result<Tally, SynthError> {
    let mut tally = Tally::default();
    let t = k as f64 * FRAME_DT;
    let world = &drive.world;
    let moving = world.moving_prims(t);
    let world_from_velo = drive.world_from_velodyne(rig, t);
    let camera = |cam_from_velo: &Affine| PinholeCamera {
        world_from_camera: world_from_velo.compose(&cam_from_velo.inverse()),
        fx: rig.fx,
        fy: rig.fy,
        cx: rig.cx,
        cy: rig.cy,
        width: rig.width as usize,
        height: rig.height as usize,
    };
    // Smooth global brightness drift, within ±brightness_jitter.
    let n = value_noise(
        (cfg.seed as u32) ^ 0xB417,
        [k as f32 * 0.35, drive.index as f32 * 17.0, 0.5],
    );
    let gain = (cfg.exposure * (1.0 + cfg.brightness_jitter * (2.0 * f64::from(n) - 1.0))) as f32;
    let (w, h) = (rig.width as usize, rig.height as usize);
    let name = frame_name(k);
    let base = out.join(SYNTH_DATE).join(&drive.name);
    let truth = out.join("truth").join(&drive.name);

    let cam2 = render_camera(
        world,
        &moving,
        &camera(&rig.cam2_from_velodyne),
        cfg.supersample,
        gain,
    );
    write_png(
        &base.join("image_02/data").join(format!("{name}.png")),
        w,
        h,
        &cam2.rgb,
        ExtendedColorType::Rgb8,
        &mut tally,
    )?;
    write(
        &truth.join("depth").join(format!("{name}.npy")),
        &crate::npy::f32_2d_bytes(h, w, &cam2.depth),
        &mut tally,
    )?;
    write_png(
        &truth.join("moving").join(format!("{name}.png")),
        w,
        h,
        &cam2.moving,
        ExtendedColorType::L8,
        &mut tally,
    )?;
    drop(cam2);

    let cam3 = render_camera(
        world,
        &moving,
        &camera(&rig.cam3_from_velodyne),
        cfg.supersample,
        gain,
    );
    write_png(
        &base.join("image_03/data").join(format!("{name}.png")),
        w,
        h,
        &cam3.rgb,
        ExtendedColorType::Rgb8,
        &mut tally,
    )?;
    drop(cam3);

    if cfg.lidar {
        let key = cfg.seed ^ ((drive.index as u64) << 32) ^ (k as u64) ^ 0x11DA_4000_0000_0000;
        let points = scan_lidar(world, &moving, &world_from_velo, lidar, key);
        let bytes: Vec<u8> = points
            .iter()
            .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
            .collect();
        write(
            &base
                .join("velodyne_points/data")
                .join(format!("{name}.bin")),
            &bytes,
            &mut tally,
        )?;
        tally.points += points.len() as u64;
    }
    Ok(tally)
}

/// The camera-2 position in the world at time `t`.
#[cfg(test)]
fn cam2_position(rig: &Rig, drive: &Drive, t: f64) -> crate::math::Vec3 {
    world_from_cam2(rig, drive, t).translation
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_rides_1_65_m_above_the_road() {
        let cfg = SynthConfig::default();
        let rig = Rig::new(cfg.width, cfg.height);
        let drive = Drive::new(&cfg, &rig, 0);
        for k in [0, 30, 59] {
            let p = cam2_position(&rig, &drive, k as f64 * FRAME_DT);
            assert!((p.z - 1.65).abs() < 0.02, "frame {k}: {p:?}");
        }
        let step = cam2_position(&rig, &drive, 1.0).x - cam2_position(&rig, &drive, 0.0).x;
        assert!((7.5..12.5).contains(&step), "10 frames travel {step} m");
    }

    #[test]
    fn splits_hold_out_the_last_drive() {
        let cfg = SynthConfig {
            drives: 3,
            frames_per_drive: 12,
            ..SynthConfig::default()
        };
        let (train, val, test) = splits(&cfg);
        assert_eq!(test.len(), 12);
        assert_eq!(train.len() + val.len(), 2 * 10);
        assert!(test.iter().all(|l| l.contains("drive_0003")));
        assert!(train.iter().chain(&val).all(|l| !l.contains("drive_0003")));
        assert_eq!(
            test[0],
            "2011_09_26/2011_09_26_drive_0003_sync 0000000000 l\n"
        );
    }

    #[test]
    fn single_drive_splits_are_disjoint_with_neighbours() {
        let cfg = SynthConfig {
            drives: 1,
            frames_per_drive: 20,
            ..SynthConfig::default()
        };
        let (train, val, test) = splits(&cfg);
        let frame = |l: &String| {
            l.split(' ')
                .nth(1)
                .and_then(|s| s.parse::<usize>().ok())
                .expect("frame")
        };
        let first_test = test.iter().map(frame).min().expect("test frames");
        assert_eq!(first_test, 16);
        // Training frames and their +-1 neighbours stay before the test part.
        assert!(train.iter().chain(&val).all(|l| frame(l) + 1 < first_test));
    }

    #[test]
    fn sci9_format() {
        assert_eq!(sci9(1.0), "1.000000000e+00");
        assert_eq!(sci9(-0.00123), "-1.230000000e-03");
    }
}
