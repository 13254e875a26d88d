//! `monoba check`: every missing frame, calibration file or scan of a KITTI raw tree, reported
//! at once, before any long work starts.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use monoba_kitti::calib::{CamToCam, ImuToVelo, VeloToCam};
use monoba_kitti::layout::Drive;

use crate::{DataError, Result};

/// Sensor folders of a KITTI raw drive.
pub const SENSORS: [&str; 6] = [
    "image_00",
    "image_01",
    "image_02",
    "image_03",
    "velodyne_points",
    "oxts",
];

/// What a check found.
#[derive(Debug, Clone, Default)]
pub struct CheckReport {
    pub dates: usize,
    pub drives: usize,
    /// Distinct frame numbers over all drives.
    pub frames: usize,
    /// Things that break preparation, training or evaluation.
    pub problems: Vec<String>,
    /// Absent optional parts (a sensor never recorded, `timestamps.txt`), with what they limit.
    pub notes: Vec<String>,
}

impl CheckReport {
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }
}

fn list(ids: &[u32]) -> String {
    const SHOWN: usize = 10;
    let head: Vec<String> = ids.iter().take(SHOWN).map(|i| format!("{i:010}")).collect();
    if ids.len() > SHOWN {
        format!("{} … ({} in all)", head.join(", "), ids.len())
    } else {
        head.join(", ")
    }
}

/// A drive folder: named `*_drive_*` and holding at least one sensor folder (this tells it
/// from, e.g., the synthetic world's `truth/<drive>`).
fn is_drive(path: &Path) -> bool {
    path.is_dir()
        && path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().contains("_drive_"))
        && SENSORS.iter().any(|s| path.join(s).is_dir())
}

/// Checks a KITTI raw tree (or a `monoba synth` output).
pub fn check_kitti_tree(root: &Path) -> Result<CheckReport> {
    let mut report = CheckReport::default();
    let mut dates: Vec<_> = std::fs::read_dir(root)
        .map_err(|e| DataError::io("read", root, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.read_dir()
                    .is_ok_and(|mut d| d.any(|e| e.is_ok_and(|e| is_drive(&e.path()))))
        })
        .collect();
    dates.sort();
    if dates.is_empty() {
        report.problems.push(format!(
            "{}: no date folder with `*_drive_*` drives: not a KITTI raw tree",
            root.display()
        ));
    }
    for date_dir in dates {
        report.dates += 1;
        let date = date_dir
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        let cam = date_dir.join("calib_cam_to_cam.txt");
        if let Err(e) = CamToCam::from_file(&cam) {
            report.problems.push(e.to_string());
        }
        if let Err(e) = VeloToCam::from_file(&date_dir.join("calib_velo_to_cam.txt")) {
            report.problems.push(e.to_string());
        }
        let imu = date_dir.join("calib_imu_to_velo.txt");
        if imu.exists() {
            if let Err(e) = ImuToVelo::from_file(&imu) {
                report.problems.push(e.to_string());
            }
        } else {
            report.notes.push(format!(
                "{}: absent: oxts poses cannot be computed",
                imu.display()
            ));
        }
        let mut drives: Vec<_> = std::fs::read_dir(&date_dir)
            .map_err(|e| DataError::io("read", &date_dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| is_drive(p))
            .collect();
        drives.sort();
        for drive_dir in drives {
            report.drives += 1;
            let name = drive_dir
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string();
            let drive = Drive::new(root, &date, &name);
            let mut per_sensor = Vec::new();
            for sensor in SENSORS {
                if drive_dir.join(sensor).join("data").is_dir() {
                    per_sensor.push((sensor, drive.frames(sensor)?));
                } else if sensor != "image_00" && sensor != "image_01" {
                    report.notes.push(format!("{name}: no {sensor}"));
                }
            }
            let all: BTreeSet<u32> = per_sensor
                .iter()
                .flat_map(|(_, f)| f.iter().copied())
                .collect();
            report.frames += all.len();
            let Some(&last) = all.iter().next_back() else {
                report.problems.push(format!(
                    "{}: no frames in any sensor folder",
                    drive_dir.display()
                ));
                continue;
            };
            for (sensor, frames) in &per_sensor {
                let have: BTreeSet<u32> = frames.iter().copied().collect();
                let missing: Vec<u32> = (0..=last).filter(|i| !have.contains(i)).collect();
                if !missing.is_empty() {
                    report.problems.push(format!(
                        "{name}/{sensor}: {} missing frames: {}",
                        missing.len(),
                        list(&missing)
                    ));
                }
                let stamps = drive.timestamps(sensor);
                match std::fs::read_to_string(&stamps) {
                    Ok(text) => {
                        let n = text.lines().filter(|l| !l.trim().is_empty()).count();
                        if n != frames.len() {
                            report.problems.push(format!(
                                "{}: {n} timestamps for {} frames",
                                stamps.display(),
                                frames.len()
                            ));
                        }
                    }
                    Err(_) => report
                        .notes
                        .push(format!("{name}/{sensor}: no timestamps.txt")),
                }
                let dir = drive_dir.join(sensor).join("data");
                report.problems.extend(frame_file_problems(&dir, sensor));
            }
        }
    }
    Ok(report)
}

/// What would stop a later command at the frame files in `dir`, a sensor's `data` folder:
/// links that point nowhere, folders where files belong, scans that do not read as finite
/// points or hold none, images that do not decode (the whole image, so a truncated file is
/// found), and oxts packets that do not parse. One line per file, in file order.
fn frame_file_problems(dir: &Path, sensor: &str) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return vec![];
    };
    let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    paths
        .par_iter()
        .filter_map(|p| frame_file_problem(p, sensor).map(|m| format!("{}: {m}", p.display())))
        .collect()
}

fn frame_file_problem(path: &Path, sensor: &str) -> Option<String> {
    if let Some(e) = monoba_kitti::KittiError::not_a_file(path) {
        return Some(strip_path(&e.to_string(), path));
    }
    if sensor == "velodyne_points" {
        return match monoba_kitti::velodyne::read_scan(path) {
            Ok(points) if points.is_empty() => Some("an empty scan (no points)".to_string()),
            Ok(_) => None,
            Err(e) => Some(strip_path(&e.to_string(), path)),
        };
    }
    if sensor == "oxts" {
        return monoba_kitti::oxts::OxtsPacket::read(path)
            .err()
            .map(|e| strip_path(&e.to_string(), path));
    }
    if sensor.starts_with("image_") {
        return crate::image_file::open_image(path)
            .err()
            .map(|e| format!("an image that does not decode: {e}"));
    }
    None
}

/// A reader's message without its leading `PATH: ` (the report line names the file once).
fn strip_path(message: &str, path: &Path) -> String {
    let prefix = format!("{}: ", path.display());
    message.strip_prefix(&prefix).unwrap_or(message).to_string()
}
