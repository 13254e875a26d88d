//! Helpers shared by the integration tests: small configs and file readers
//! that do not go through the generator's own code.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use monoba_synth::{SynthConfig, SYNTH_DATE};
use nalgebra::Matrix4;

/// A small, fast config (tests run in debug).
pub fn small(width: u32, height: u32, drives: usize, frames: usize) -> SynthConfig {
    SynthConfig {
        drives,
        frames_per_drive: frames,
        width,
        height,
        ..SynthConfig::default()
    }
}

pub fn drive_dir(out: &Path, drive: usize) -> PathBuf {
    out.join(SYNTH_DATE)
        .join(format!("{SYNTH_DATE}_drive_{:04}_sync", drive + 1))
}

pub fn truth_dir(out: &Path, drive: usize) -> PathBuf {
    out.join("truth")
        .join(format!("{SYNTH_DATE}_drive_{:04}_sync", drive + 1))
}

pub fn frame(k: usize) -> String {
    format!("{k:010}")
}

/// An RGB8 PNG as (width, height, bytes).
pub fn read_rgb(path: &Path) -> (usize, usize, Vec<u8>) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    (img.width() as usize, img.height() as usize, img.into_raw())
}

pub fn read_gray(path: &Path) -> Vec<u8> {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_luma8()
        .into_raw()
}

/// KITTI odometry poses: 12 row-major numbers per line -> 4x4.
pub fn read_poses(path: &Path) -> Vec<Matrix4<f64>> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|s| s.parse().expect("pose number"))
                .collect();
            assert_eq!(v.len(), 12, "pose line {l:?}");
            let mut m = Matrix4::identity();
            for r in 0..3 {
                for c in 0..4 {
                    m[(r, c)] = v[4 * r + c];
                }
            }
            m
        })
        .collect()
}

/// Median of a non-empty slice.
pub fn median(v: &mut [f64]) -> f64 {
    assert!(!v.is_empty(), "median of nothing");
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
