//! `monoba demo --kitti-raw ROOT --drive NAME`: the own-clip job on one real KITTI raw drive a
//! user downloaded. It trains on the clip's own frames without labels (the own-clip protocol,
//! docs/protocols.md), then scores every frame that has a velodyne scan. Each step runs the very
//! subcommand it prints, as the synthetic demo does.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use monoba_kitti::layout::Drive;
use monoba_train::log::{read, Record, ValidationRecord};

use super::demo::{argv, clear_run, metrics_row, planned, s, step, time_limit};

/// KITTI raw's camera rate, frames per second (Geiger et al. 2013, "Vision meets robotics":
/// the cameras are triggered at 10 Hz by the velodyne).
const KITTI_FRAME_RATE: &str = "10";

/// The left colour camera: the one KITTI's depth protocols score.
const CAMERA: usize = 2;

/// What the demo found in the drive before any long work starts.
#[derive(Debug)]
pub struct Clip {
    pub drive: Drive,
    /// Frame numbers of `image_02/data`.
    pub frames: Vec<u32>,
    /// Those of them with a velodyne scan, when the calibration to project it exists.
    pub scanned: Vec<u32>,
    /// Why there is no ground truth, when there is none.
    pub no_truth: Option<String>,
    pub has_oxts: bool,
}

fn names_under(dir: &Path, keep: impl Fn(&Path) -> bool) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_dir() && keep(p))
                .filter_map(|p| Some(p.file_name()?.to_string_lossy().to_string()))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Finds `drive` under the KITTI raw root `root` (`<root>/<date>/<drive>`) and checks that it
/// can be trained on: the calibration, at least `snippet_frames` images of the left colour
/// camera; and whether its velodyne scans can be scored.
pub fn find_clip(root: &Path, drive: &str, snippet_frames: usize) -> Result<Clip> {
    if !root.is_dir() {
        bail!(
            "--kitti-raw {}: no such folder (a KITTI raw root: <date>/<drive>/image_02/data)",
            root.display()
        );
    }
    let dates = names_under(root, |p| p.join("calib_cam_to_cam.txt").is_file());
    let date = names_under(root, |p| p.join(drive).is_dir())
        .into_iter()
        .next()
        .with_context(|| {
            let found: Vec<String> = names_under(root, |_| true)
                .iter()
                .flat_map(|d| names_under(&root.join(d), |_| true))
                .filter(|n| n.contains("_drive_"))
                .collect();
            format!(
                "--drive {drive}: no <date>/{drive} folder under {} (drives found: {})",
                root.display(),
                if found.is_empty() {
                    "none".to_string()
                } else {
                    found.join(", ")
                }
            )
        })?;
    let drive = Drive::new(root, &date, drive);
    let calib = drive.date_dir().join("calib_cam_to_cam.txt");
    if !dates.contains(&date) {
        bail!(
            "{}: missing; the drive's date folder needs KITTI raw's calibration files \
             (calib_cam_to_cam.txt, and calib_velo_to_cam.txt for the velodyne)",
            calib.display()
        );
    }
    let images = drive.dir().join(format!("image_{CAMERA:02}")).join("data");
    if !images.is_dir() {
        bail!(
            "{}: missing; the demo trains on the left colour camera's frames",
            images.display()
        );
    }
    let frames = drive.frames(&format!("image_{CAMERA:02}"))?;
    if frames.len() < snippet_frames {
        bail!(
            "{}: {} frames; a training snippet needs {snippet_frames} consecutive frames",
            images.display(),
            frames.len()
        );
    }
    let velo_calib = drive.date_dir().join("calib_velo_to_cam.txt");
    let scans: Vec<u32> = drive.frames("velodyne_points").unwrap_or_default();
    let scanned: Vec<u32> = frames
        .iter()
        .copied()
        .filter(|f| scans.binary_search(f).is_ok())
        .collect();
    let no_truth = if scanned.is_empty() {
        Some(format!(
            "no velodyne scans of these frames in {}",
            drive.dir().join("velodyne_points/data").display()
        ))
    } else if !velo_calib.is_file() {
        Some(format!(
            "{} is missing, so the scans cannot be projected",
            velo_calib.display()
        ))
    } else {
        None
    };
    let has_oxts = !drive.frames("oxts").unwrap_or_default().is_empty();
    Ok(Clip {
        scanned: if no_truth.is_some() {
            Vec::new()
        } else {
            scanned
        },
        drive,
        frames,
        no_truth,
        has_oxts,
    })
}

/// The left-camera frames of `clip`'s drive that the split list `split` names (e.g. the Eigen
/// test files), each of which must have a velodyne scan.
fn frames_of_split(split: &Path, clip: &Clip) -> Result<Vec<u32>> {
    let list = monoba_kitti::splits::SplitList::read(split)?;
    let mut frames: Vec<u32> = list
        .entries
        .iter()
        .filter(|e| e.drive == clip.drive.drive && e.side == monoba_kitti::splits::Side::Left)
        .map(|e| e.frame)
        .collect();
    frames.sort_unstable();
    frames.dedup();
    if frames.is_empty() {
        bail!(
            "--split {}: names no left-camera frame of {}",
            split.display(),
            clip.drive.drive
        );
    }
    if let Some(why) = &clip.no_truth {
        bail!("--split {}: nothing to score: {why}", split.display());
    }
    if let Some(f) = frames
        .iter()
        .find(|f| clip.scanned.binary_search(f).is_err())
    {
        bail!(
            "--split {}: frame {f} of {} has no image and velodyne scan to score",
            split.display(),
            clip.drive.drive
        );
    }
    Ok(frames)
}

/// A split list of `frames` of the drive, left camera (the monodepth2 grammar).
fn split_text(drive: &Drive, frames: &[u32]) -> String {
    frames
        .iter()
        .map(|f| format!("{}/{} {f:010} l\n", drive.date, drive.drive))
        .collect()
}

/// Mean metrics and abs_rel by depth range of an `eval --json` report.
struct Scored {
    row: [f64; 7],
    by_range: Vec<(f64, f64, Option<f64>, f64)>,
}

fn read_scored(path: &Path) -> Result<Scored> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let m = &v["mean"];
    let get = |k: &str| m[k].as_f64().unwrap_or(f64::NAN);
    let row = [
        get("abs_rel"),
        get("sq_rel"),
        get("rmse"),
        get("rmse_log"),
        get("a1"),
        get("a2"),
        get("a3"),
    ];
    let by_range = v["by_range"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|r| {
                    (
                        r["min"].as_f64().unwrap_or(0.0),
                        r["max"].as_f64().unwrap_or(0.0),
                        r["abs_rel"].as_f64(),
                        r["share"].as_f64().unwrap_or(0.0),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    Ok(Scored { row, by_range })
}

fn scored_row(label: &str, step: &str, sc: &Scored) -> String {
    let r = sc.row;
    format!(
        "| {label:<22} | {step:>6} | {:.4} | {:.4} | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} |",
        r[0], r[1], r[2], r[3], r[4], r[5], r[6]
    )
}

/// A depth range as `eval` prints it: `< 5 m` for the first, `5-10 m` after.
fn range_label(min: f64, max: f64) -> String {
    if min < 1.0 {
        format!("< {max} m")
    } else {
        format!("{min}-{max} m")
    }
}

fn ffmpeg_answers() -> bool {
    std::process::Command::new("ffmpeg")
        .arg("-version")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// The options of the real-clip demo that the synthetic one shares.
pub struct ClipRun<'a> {
    pub root: &'a Path,
    pub drive: &'a str,
    pub out: &'a Path,
    /// Training steps; `None`: the own-clip preset's epochs decide.
    pub steps: Option<usize>,
    pub minutes: Option<f64>,
    /// Training input size; `None`: the own-clip preset's.
    pub width: Option<usize>,
    pub height: Option<usize>,
    pub seed: u64,
    /// Score only the frames of this split list that belong to the drive.
    pub split: Option<&'a Path>,
}

pub fn run(a: ClipRun<'_>) -> Result<()> {
    let planned = planned(
        monoba_train::TrainConfig::own_clip(),
        (a.width, a.height),
        a.steps,
        a.minutes,
    )?;
    let (width, height) = (planned.model.input.width, planned.model.input.height);
    let snippet_frames = monoba_data::prepare::PrepareConfig::default().snippet_frames;
    let mut clip = find_clip(a.root, a.drive, snippet_frames)?;
    if let Some(split) = a.split {
        clip.scanned = frames_of_split(split, &clip)?;
    }
    let start = Instant::now();
    let out = a.out.join(a.drive);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let (gt, prepared, run_dir) = (out.join("gt.npz"), out.join("prepared"), out.join("run"));
    let (scored_dir, video_dir) = (out.join("predictions"), out.join("video"));
    let all_split = out.join("frames.txt");
    let scan_split = out.join("scanned.txt");
    std::fs::write(&all_split, split_text(&clip.drive, &clip.frames))
        .with_context(|| format!("writing {}", all_split.display()))?;
    println!(
        "== 1. the clip: {} ({} frames of image_{CAMERA:02}; {}; static frames found by {})",
        clip.drive.dir().display(),
        clip.frames.len(),
        match &clip.no_truth {
            None => format!("{} with a velodyne scan, scored", clip.scanned.len()),
            Some(why) => format!("no metrics: {why}"),
        },
        if clip.has_oxts {
            "the oxts speed"
        } else {
            "the image change (no oxts)"
        }
    );
    let root = s(a.root);
    let truth = clip.no_truth.is_none();
    if truth {
        std::fs::write(&scan_split, split_text(&clip.drive, &clip.scanned))
            .with_context(|| format!("writing {}", scan_split.display()))?;
        step::<super::export_gt::Args>(
            "2. Eigen-protocol ground truth of the scanned frames, from their velodyne scans",
            "export-gt",
            argv(&[
                "--kitti-raw",
                &root,
                "--split",
                &s(&scan_split),
                "--out",
                &s(&gt),
            ]),
            super::export_gt::run,
        )?;
    } else {
        println!(
            "\n== 2. no ground truth: metrics are skipped; the depth video still shows the result"
        );
    }
    let (w, h) = (width.to_string(), height.to_string());
    step::<super::prepare::Args>(
        "3. training snippets of the clip (its own frames, no labels)",
        "prepare",
        argv(&[
            "--kitti-raw",
            &root,
            "--drive",
            a.drive,
            "--out",
            &s(&prepared),
            "--width",
            &w,
            "--height",
            &h,
            "--force",
        ]),
        super::prepare::run,
    )?;
    clear_run(&run_dir)?;
    let time_limit = time_limit(a.minutes);
    let seed = a.seed.to_string();
    let mut train = argv(&[
        "--data",
        &s(&prepared),
        "--run",
        &s(&run_dir),
        "--preset",
        "own-clip",
        "--width",
        &w,
        "--height",
        &h,
        &time_limit[0],
        &time_limit[1],
        "--seed",
        &seed,
    ]);
    if let Some(n) = a.steps {
        train.extend(argv(&["--max-steps", &n.to_string()]));
    }
    if truth {
        train.extend(argv(&[
            "--eval-kitti-raw",
            &root,
            "--eval-split",
            &s(&scan_split),
            "--eval-gt",
            &s(&gt),
        ]));
    }
    step::<super::train::Args>(
        "4. training on the clip (own-clip preset, docs/training.md)",
        "train",
        train,
        super::train::run,
    )?;
    let mut scores: Option<(Scored, Scored)> = None;
    if truth {
        step::<super::predict::Args>(
            "5. depth for the scanned frames",
            "predict",
            argv(&[
                "--checkpoint",
                &s(&run_dir),
                "--split",
                &s(&scan_split),
                "--kitti-raw",
                &root,
                "--out",
                &s(&scored_dir),
                "--png",
                "false",
                "--npy",
                "false",
            ]),
            super::predict::run,
        )?;
        let disparities = scored_dir.join("disparities.npy");
        let (trained_json, constant_json) = (out.join("trained.json"), out.join("constant.json"));
        step::<super::eval::Args>(
            "6. Eigen-protocol evaluation of the scanned frames",
            "eval",
            argv(&[
                "--gt",
                &s(&gt),
                "--pred",
                &s(&disparities),
                "--json",
                &s(&trained_json),
            ]),
            super::eval::run,
        )?;
        // The floor any depth model must beat: one depth everywhere, median-scaled per image.
        let constant = out.join("constant_disparities.npy");
        write_constant_like(&disparities, &constant)?;
        step::<super::eval::Args>(
            "7. the same evaluation of a constant depth",
            "eval",
            argv(&[
                "--gt",
                &s(&gt),
                "--pred",
                &s(&constant),
                "--json",
                &s(&constant_json),
            ]),
            super::eval::run,
        )?;
        scores = Some((read_scored(&trained_json)?, read_scored(&constant_json)?));
    }
    let video = ffmpeg_answers();
    if video {
        step::<super::predict::Args>(
            "8. a depth video of the whole clip (each frame beside its inverse depth)",
            "predict",
            argv(&[
                "--checkpoint",
                &s(&run_dir),
                "--split",
                &s(&all_split),
                "--kitti-raw",
                &root,
                "--out",
                &s(&video_dir),
                "--frame-rate",
                KITTI_FRAME_RATE,
                "--png",
                "false",
                "--npy",
                "false",
                "--stack",
                "false",
            ]),
            super::predict::run,
        )?;
    } else {
        println!("\n== 8. no depth video: the `ffmpeg` program is not on PATH (e.g. `apt install ffmpeg`)");
    }

    match scores {
        Some((trained, constant)) => {
            let records = read(&run_dir.join(monoba_train::log::LOG_FILE))?;
            let vals: Vec<ValidationRecord> = records
                .into_iter()
                .filter_map(|r| match r {
                    Record::Validation(v) => Some(v),
                    _ => None,
                })
                .collect();
            let last_step = vals.last().map_or("-".to_string(), |v| v.step.to_string());
            println!(
                "\n== result: Eigen protocol on the clip's {} scanned frames (trained on the clip, no labels)",
                clip.scanned.len()
            );
            println!("| model                  |  step  | abs_rel | sq_rel | rmse  | rmse_log |  a1    |  a2    |  a3    |");
            println!("|------------------------|--------|---------|--------|-------|----------|--------|--------|--------|");
            if let Some(v) = vals.first() {
                println!("{}", metrics_row("untrained", v));
            }
            println!("{}", scored_row("constant depth", "-", &constant));
            println!("{}", scored_row("trained (the demo)", &last_step, &trained));
            let ranges: Vec<String> = trained
                .by_range
                .iter()
                .zip(&constant.by_range)
                .filter_map(|(t, c)| {
                    Some(format!(
                        "{} ({:.0} %): {:.3} vs {:.3}",
                        range_label(t.0, t.1),
                        100.0 * t.3,
                        t.2?,
                        c.2?
                    ))
                })
                .collect();
            println!(
                "abs_rel by depth, trained vs constant: {}",
                ranges.join(" | ")
            );
        }
        None => println!(
            "\n== result: no metrics ({}); see the depth video",
            clip.no_truth.as_deref().unwrap_or("no ground truth")
        ),
    }
    println!(
        "\nrun folder {}; {}demo took {:.1} min",
        run_dir.display(),
        if video {
            format!("depth video {}; ", video_dir.join("depth.mp4").display())
        } else {
            String::new()
        },
        start.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}

/// Writes an `[N, h, w]` stack of ones shaped like the stack at `like`.
fn write_constant_like(like: &Path, out: &PathBuf) -> Result<()> {
    let maps = monoba_eval::arrays::read_maps(like)?;
    let (n, h, w) = (
        maps.len(),
        maps.first().map_or(0, |m| m.height),
        maps.first().map_or(0, |m| m.width),
    );
    let ones = ndarray::Array3::<f32>::ones((n, h, w));
    ndarray_npy::write_npy(out, &ones).with_context(|| format!("writing {}", out.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tree(frames: usize, scans: usize, calib: bool) -> tempfile::TempDir {
        let t = tempfile::tempdir().unwrap();
        let date = t.path().join("2011_09_26");
        let drive = date.join("2011_09_26_drive_0001_sync");
        std::fs::create_dir_all(drive.join("image_02/data")).unwrap();
        std::fs::create_dir_all(drive.join("velodyne_points/data")).unwrap();
        if calib {
            std::fs::write(date.join("calib_cam_to_cam.txt"), "").unwrap();
            std::fs::write(date.join("calib_velo_to_cam.txt"), "").unwrap();
        }
        for i in 0..frames {
            std::fs::write(drive.join(format!("image_02/data/{i:010}.png")), "").unwrap();
        }
        for i in 0..scans {
            std::fs::write(drive.join(format!("velodyne_points/data/{i:010}.bin")), "").unwrap();
        }
        t
    }

    #[test]
    fn a_clip_is_found_with_its_scans() {
        let t = tree(5, 3, true);
        let c = find_clip(t.path(), "2011_09_26_drive_0001_sync", 3).unwrap();
        assert_eq!(c.frames, vec![0, 1, 2, 3, 4]);
        assert_eq!(c.scanned, vec![0, 1, 2]);
        assert!(c.no_truth.is_none() && !c.has_oxts);
        assert_eq!(
            split_text(&c.drive, &c.scanned[..1]),
            "2011_09_26/2011_09_26_drive_0001_sync 0000000000 l\n"
        );
    }

    #[test]
    fn a_split_picks_the_drives_scanned_frames_it_names() {
        let t = tree(5, 3, true);
        let c = find_clip(t.path(), "2011_09_26_drive_0001_sync", 3).unwrap();
        let split = t.path().join("split.txt");
        let write = |text: &str| std::fs::write(&split, text).unwrap();
        write("2011_09_26/2011_09_26_drive_0001_sync 2 l\n2011_09_26/2011_09_26_drive_0001_sync 1 l\n2011_09_26/2011_09_26_drive_0009_sync 1 l\n");
        assert_eq!(frames_of_split(&split, &c).unwrap(), vec![1, 2]);
        write("2011_09_26/2011_09_26_drive_0001_sync 4 l\n");
        let e = frames_of_split(&split, &c).unwrap_err().to_string();
        assert!(
            e.contains("frame 4") && e.contains("no image and velodyne scan"),
            "{e}"
        );
        write("2011_09_26/2011_09_26_drive_0009_sync 1 l\n");
        let e = frames_of_split(&split, &c).unwrap_err().to_string();
        assert!(e.contains("names no left-camera frame"), "{e}");
    }

    #[test]
    fn bad_clips_are_refused_naming_what_is_wrong() {
        let t = tree(5, 0, true);
        let e = find_clip(&t.path().join("nope"), "x", 3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no such folder"), "{e}");
        let e = find_clip(t.path(), "2011_09_26_drive_0099_sync", 3)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("drives found: 2011_09_26_drive_0001_sync"),
            "{e}"
        );
        let c = find_clip(t.path(), "2011_09_26_drive_0001_sync", 3).unwrap();
        assert!(c.no_truth.unwrap().contains("no velodyne scans"));
        let t = tree(2, 2, true);
        let e = find_clip(t.path(), "2011_09_26_drive_0001_sync", 3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 frames; a training snippet needs 3"), "{e}");
        let t = tree(5, 5, false);
        let e = find_clip(t.path(), "2011_09_26_drive_0001_sync", 3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("calib_cam_to_cam.txt: missing"), "{e}");
    }
}
