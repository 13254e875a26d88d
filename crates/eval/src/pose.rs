//! Pose evaluation by the two published protocols.
//!
//! - SfMLearner (`kitti_eval/eval_pose.py`): trajectories cut into 5-frame snippets, each
//!   expressed relative to its first frame; per snippet, align the first positions, fit one
//!   scale by least squares `s = Σ(gt·pred) / Σ(pred²)`, and report
//!   `√(Σ‖s·pred − gt‖²) / N`. **This is not a root-mean-square error**: the square root is taken
//!   of the *sum* and divided by N (=5), so it is `RMSE / √N`. Published numbers (e.g.
//!   0.0071 ± 0.0053 on sequence 09 for Zhou et al.) use it; so do we.
//! - monodepth2 (`evaluate_pose.py`): pairwise poses chained into tracks of 5 positions
//!   starting at every frame (tracks near the end are shorter, as in its code), then the same
//!   `compute_ate`.
//!
//! Poses are 4x4 `world_from_camera` matrices (KITTI odometry files: 12 numbers a line, the
//! row-major 3x4 `[R|t]` of camera-0 in the first frame's coordinates).

use std::path::Path;

use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::{EvalError, Result};

/// Snippet length of both protocols (SfMLearner `seq_length = 5`, monodepth2 `track_length = 5`).
pub const SNIPPET_LENGTH: usize = 5;

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| EvalError::Read {
        path: path.to_path_buf(),
        message: match e.kind() {
            // A binary file where a text trajectory belongs: say what was expected.
            std::io::ErrorKind::InvalidData => format!(
                "not a text trajectory ({e}): the pose protocols read KITTI odometry poses \
                 (12 numbers a line) or TUM lines (`t tx ty tz qx qy qz qw`), as \
                 `monoba odometry` writes them; a .npy of poses is not one"
            ),
            _ => e.to_string(),
        },
    })
}

fn bad_line(path: &Path, line: usize, message: String) -> EvalError {
    EvalError::Kitti(monoba_kitti::KittiError::BadLine {
        path: path.to_path_buf(),
        line,
        message,
    })
}

fn numbers(path: &Path, line_no: usize, line: &str, expected: usize) -> Result<Vec<f64>> {
    let values: Vec<f64> = line
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| bad_line(path, line_no, format!("`{t}` is not a number")))
        })
        .collect::<Result<_>>()?;
    if values.len() != expected {
        return Err(bad_line(
            path,
            line_no,
            format!("{} numbers, expected {expected}", values.len()),
        ));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(bad_line(
            path,
            line_no,
            format!("number {} is {}, not a finite value", i + 1, values[i]),
        ));
    }
    Ok(values)
}

/// Smallest |det| of a pose's 3x3 part taken as invertible: a rotation's is 1, a similarity's
/// the cube of its scale, so only a degenerate matrix comes near.
const MIN_POSE_DETERMINANT: f64 = 1e-12;

/// Why `pose` cannot be a camera pose (non-finite, or a singular 3x3 part), if it cannot.
pub fn pose_problem(pose: &Matrix4<f64>) -> Option<String> {
    // nalgebra stores column-major: element k is row k % 4, column k / 4.
    if let Some(k) = pose.iter().position(|v| !v.is_finite()) {
        return Some(format!(
            "non-finite value {} at row {}, column {}",
            pose[k],
            k % 4,
            k / 4
        ));
    }
    let det = pose.fixed_view::<3, 3>(0, 0).determinant();
    if det.abs() <= MIN_POSE_DETERMINANT || pose.try_inverse().is_none() {
        return Some(format!(
            "singular pose (its 3x3 part has determinant {det:e}): not a rotation"
        ));
    }
    None
}

/// `poses` if every one is a valid pose, else an error naming the first bad one (`what`
/// says whose poses they are).
fn check_poses(poses: &[Matrix4<f64>], what: &str) -> Result<()> {
    for (i, p) in poses.iter().enumerate() {
        if let Some(problem) = pose_problem(p) {
            return Err(EvalError::Mismatch(format!("{what} pose {i}: {problem}")));
        }
    }
    Ok(())
}

/// Reads a KITTI odometry pose file: one row-major 3x4 `[R|t]` per line. A singular or
/// non-finite pose is an error naming its line.
pub fn read_kitti_poses(path: &Path) -> Result<Vec<Matrix4<f64>>> {
    parse_kitti_poses(path, &read_text(path)?)
}

/// [`read_kitti_poses`] of `text`, the contents of `path` (named in errors).
pub fn parse_kitti_poses(path: &Path, text: &str) -> Result<Vec<Matrix4<f64>>> {
    monoba_kitti::without_bom(text)
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let v = numbers(path, i + 1, l, 12)?;
            let mut m = Matrix4::identity();
            for r in 0..3 {
                for c in 0..4 {
                    m[(r, c)] = v[r * 4 + c];
                }
            }
            match pose_problem(&m) {
                Some(problem) => Err(bad_line(path, i + 1, problem)),
                None => Ok(m),
            }
        })
        .collect()
}

/// Reads poses from a `[N, 4, 4]` float `.npy` (f64 or f32), each checked as
/// [`read_kitti_poses`] checks a line (the error names the pose's index).
pub fn read_pose_npy(path: &Path) -> Result<Vec<Matrix4<f64>>> {
    poses_of_array(path, crate::arrays::read_npy_f64(path)?)
}

/// [`read_pose_npy`] of `bytes`, the contents of `path` (named in errors).
pub fn parse_pose_npy(path: &Path, bytes: &[u8]) -> Result<Vec<Matrix4<f64>>> {
    poses_of_array(path, crate::arrays::parse_npy_f64(path, bytes)?)
}

fn poses_of_array(path: &Path, array: ndarray::ArrayD<f64>) -> Result<Vec<Matrix4<f64>>> {
    if array.ndim() != 3 || array.shape()[1..] != [4, 4] {
        return Err(EvalError::BadArray {
            path: path.to_path_buf(),
            message: format!("shape {:?}, expected [N, 4, 4]", array.shape()),
        });
    }
    let poses: Vec<Matrix4<f64>> = array
        .outer_iter()
        .map(|m| Matrix4::from_fn(|r, c| m[[r, c]]))
        .collect();
    for (i, p) in poses.iter().enumerate() {
        if let Some(problem) = pose_problem(p) {
            return Err(EvalError::BadArray {
                path: path.to_path_buf(),
                message: format!("pose {i}: {problem}"),
            });
        }
    }
    Ok(poses)
}

/// Writes poses in the KITTI odometry format.
pub fn format_kitti_poses(poses: &[Matrix4<f64>]) -> String {
    let mut s = String::new();
    for p in poses {
        let row: Vec<String> = (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| format!("{:e}", p[(r, c)]))
            .collect();
        s.push_str(&row.join(" "));
        s.push('\n');
    }
    s
}

/// One TUM line: `timestamp tx ty tz qx qy qz qw` (the format of SfMLearner's snippet files).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TumPose {
    pub timestamp: f64,
    pub pose: Matrix4<f64>,
}

/// Reads a TUM trajectory (`#` comments allowed).
pub fn read_tum(path: &Path) -> Result<Vec<TumPose>> {
    parse_tum(path, &read_text(path)?)
}

/// [`read_tum`] of `text`, the contents of `path` (named in errors).
pub fn parse_tum(path: &Path, text: &str) -> Result<Vec<TumPose>> {
    monoba_kitti::without_bom(text)
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, l)| {
            let v = numbers(path, i + 1, l, 8)?;
            let raw = Quaternion::new(v[7], v[4], v[5], v[6]);
            if raw.norm() <= 1e-12 {
                return Err(bad_line(
                    path,
                    i + 1,
                    "zero quaternion: not a rotation".to_string(),
                ));
            }
            let q = UnitQuaternion::from_quaternion(raw);
            let mut m = q.to_homogeneous();
            m.fixed_view_mut::<3, 1>(0, 3)
                .copy_from(&Vector3::new(v[1], v[2], v[3]));
            Ok(TumPose {
                timestamp: v[0],
                pose: m,
            })
        })
        .collect()
}

/// Reads frame timestamps (KITTI's `times.txt`: one time in seconds per line).
pub fn read_times(path: &Path) -> Result<Vec<f64>> {
    parse_times(path, &read_text(path)?)
}

/// [`read_times`] of `text`, the contents of `path`: one finite time per line, each after the
/// one before (`#` comments and blank lines skipped); errors name the line.
pub fn parse_times(path: &Path, text: &str) -> Result<Vec<f64>> {
    let mut times: Vec<f64> = Vec::new();
    for (i, line) in monoba_kitti::without_bom(text).lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let t: f64 = line
            .parse()
            .map_err(|_| bad_line(path, i + 1, format!("{line:?} is not a time in seconds")))?;
        if !t.is_finite() {
            return Err(bad_line(path, i + 1, format!("time {t} is not finite")));
        }
        if let Some(&last) = times.last() {
            if t <= last {
                return Err(bad_line(
                    path,
                    i + 1,
                    format!("time {t} does not come after {last}"),
                ));
            }
        }
        times.push(t);
    }
    Ok(times)
}

/// Formats TUM lines.
pub fn format_tum(poses: &[TumPose]) -> String {
    poses
        .iter()
        .map(|p| {
            let r = p.pose.fixed_view::<3, 3>(0, 0).into_owned();
            let q = UnitQuaternion::from_matrix(&r);
            format!(
                "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}\n",
                p.timestamp,
                p.pose[(0, 3)],
                p.pose[(1, 3)],
                p.pose[(2, 3)],
                q.i,
                q.j,
                q.k,
                q.w
            )
        })
        .collect()
}

/// SfMLearner / monodepth2 `compute_ate` on positions: align the first positions, fit the scale
/// by least squares, `√(Σ err²) / N` (not an RMSE: see the module docs).
pub fn compute_ate(gt: &[Vector3<f64>], pred: &[Vector3<f64>]) -> f64 {
    assert_eq!(
        gt.len(),
        pred.len(),
        "compute_ate: {} gt vs {} pred positions",
        gt.len(),
        pred.len()
    );
    assert!(!gt.is_empty(), "compute_ate: empty snippet");
    let offset = gt[0] - pred[0];
    let aligned: Vec<Vector3<f64>> = pred.iter().map(|p| p + offset).collect();
    let num: f64 = gt.iter().zip(&aligned).map(|(g, p)| g.dot(p)).sum();
    let den: f64 = aligned.iter().map(|p| p.norm_squared()).sum();
    // All-zero predicted motion: numpy gives NaN (0/0); a zero scale is the limit that keeps the
    // error finite and honest (the error is then the GT path length).
    let scale = if den > 0.0 { num / den } else { 0.0 };
    let sq: f64 = gt
        .iter()
        .zip(&aligned)
        .map(|(g, p)| (p * scale - g).norm_squared())
        .sum();
    sq.sqrt() / gt.len() as f64
}

/// Mean and (population) standard deviation of per-snippet errors, as both scripts print.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AteReport {
    pub protocol: &'static str,
    pub snippets: usize,
    pub mean: f64,
    pub std: f64,
    pub per_snippet: Vec<f64>,
}

impl AteReport {
    fn new(protocol: &'static str, per_snippet: Vec<f64>) -> Self {
        let n = per_snippet.len() as f64;
        let mean = per_snippet.iter().sum::<f64>() / n;
        let std = (per_snippet.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
        Self {
            protocol,
            snippets: per_snippet.len(),
            mean,
            std,
            per_snippet,
        }
    }

    pub fn summary(&self) -> String {
        format!(
            "{}: ATE {:.4} ± {:.4} over {} snippets",
            self.protocol, self.mean, self.std, self.snippets
        )
    }
}

/// Positions of the 5-frame snippet starting at `start`, relative to its first frame:
/// `inv(world_from_first) · world_from_frame`; an error if the first pose is singular.
pub fn snippet_positions(
    world_from_camera: &[Matrix4<f64>],
    start: usize,
    len: usize,
) -> Result<Vec<Vector3<f64>>> {
    let first_from_world = world_from_camera[start].try_inverse().ok_or_else(|| {
        EvalError::Mismatch(format!("pose {start} is singular: not a camera pose"))
    })?;
    Ok(world_from_camera[start..start + len]
        .iter()
        .map(|p| (first_from_world * p).fixed_view::<3, 1>(0, 3).into_owned())
        .collect())
}

fn check_lengths(gt: usize, pred: usize) -> Result<()> {
    if gt != pred {
        return Err(EvalError::Mismatch(format!(
            "{pred} predicted poses for {gt} ground-truth poses: the trajectories must have one pose per frame"
        )));
    }
    if gt < SNIPPET_LENGTH {
        return Err(EvalError::Mismatch(format!(
            "{gt} poses: at least {SNIPPET_LENGTH} are needed for one snippet"
        )));
    }
    Ok(())
}

/// SfMLearner's protocol on two full trajectories (`world_from_camera`, one per frame): every
/// 5-frame window is a snippet.
pub fn sfmlearner_ate(gt: &[Matrix4<f64>], pred: &[Matrix4<f64>]) -> Result<AteReport> {
    check_lengths(gt.len(), pred.len())?;
    check_poses(gt, "ground-truth")?;
    check_poses(pred, "predicted")?;
    let errors = (0..=gt.len() - SNIPPET_LENGTH)
        .map(|s| {
            Ok(compute_ate(
                &snippet_positions(gt, s, SNIPPET_LENGTH)?,
                &snippet_positions(pred, s, SNIPPET_LENGTH)?,
            ))
        })
        .collect::<Result<_>>()?;
    Ok(AteReport::new("sfmlearner-snippet", errors))
}

/// SfMLearner's protocol on snippet files: each pair is (gt, pred) TUM snippets matched by
/// name; poses are matched by timestamp (within `max_dt` seconds, `associate` in its script).
pub fn sfmlearner_ate_snippets(
    pairs: &[(Vec<TumPose>, Vec<TumPose>)],
    max_dt: f64,
) -> Result<AteReport> {
    let mut errors = Vec::with_capacity(pairs.len());
    for (i, (gt, pred)) in pairs.iter().enumerate() {
        let mut g = Vec::new();
        let mut p = Vec::new();
        for gp in gt {
            if let Some(pp) = pred
                .iter()
                .find(|pp| (pp.timestamp - gp.timestamp).abs() <= max_dt)
            {
                g.push(gp.pose.fixed_view::<3, 1>(0, 3).into_owned());
                p.push(pp.pose.fixed_view::<3, 1>(0, 3).into_owned());
            }
        }
        if g.is_empty() {
            return Err(EvalError::Mismatch(format!(
                "snippet {i}: no predicted pose matches a ground-truth timestamp"
            )));
        }
        errors.push(compute_ate(&g, &p));
    }
    if errors.is_empty() {
        return Err(EvalError::Mismatch("no snippets to evaluate".to_string()));
    }
    Ok(AteReport::new("sfmlearner-snippet", errors))
}

/// monodepth2's `dump_xyz`: chain `source_to_target` transforms from the identity and collect
/// the translations.
pub fn dump_xyz(transforms: &[Matrix4<f64>]) -> Vec<Vector3<f64>> {
    let mut cam_to_world = Matrix4::identity();
    let mut xyz = vec![Vector3::zeros()];
    for t in transforms {
        cam_to_world *= t;
        xyz.push(cam_to_world.fixed_view::<3, 1>(0, 3).into_owned());
    }
    xyz
}

/// monodepth2's pairwise convention from a global trajectory: pose `i` is
/// `inv(inv(T_i) · T_{i+1})` (its `gt_local_poses`), for `i` in `0..N-1`; an error naming
/// the first singular pose.
pub fn pairwise_from_global(world_from_camera: &[Matrix4<f64>]) -> Result<Vec<Matrix4<f64>>> {
    check_poses(world_from_camera, "ground-truth")?;
    world_from_camera
        .windows(2)
        .enumerate()
        .map(|(i, w)| {
            w[0].try_inverse()
                .map(|first| first * w[1])
                .and_then(|local| local.try_inverse())
                .ok_or_else(|| EvalError::Mismatch(format!("poses {i} and {}: singular", i + 1)))
        })
        .collect()
}

/// monodepth2's protocol: `pred_pairwise[i]` is the predicted transform between frames i and
/// i+1 in its convention; the ground truth comes from the global trajectory.
pub fn monodepth2_ate(
    gt_world_from_camera: &[Matrix4<f64>],
    pred_pairwise: &[Matrix4<f64>],
) -> Result<AteReport> {
    let gt_local = pairwise_from_global(gt_world_from_camera)?;
    check_poses(pred_pairwise, "predicted pairwise")?;
    if gt_local.len() != pred_pairwise.len() {
        return Err(EvalError::Mismatch(format!(
            "{} pairwise predictions for {} ground-truth poses: expected {}",
            pred_pairwise.len(),
            gt_world_from_camera.len(),
            gt_local.len()
        )));
    }
    if gt_local.is_empty() {
        return Err(EvalError::Mismatch(
            "fewer than two ground-truth poses".to_string(),
        ));
    }
    // `for i in range(0, num_frames - 1)` with slices `[i:i + track_length - 1]`.
    let errors = (0..gt_local.len())
        .map(|i| {
            let end = (i + SNIPPET_LENGTH - 1).min(gt_local.len());
            compute_ate(
                &dump_xyz(&gt_local[i..end]),
                &dump_xyz(&pred_pairwise[i..end]),
            )
        })
        .collect();
    Ok(AteReport::new("monodepth2-track", errors))
}

/// A trajectory from pairwise motions: `next_from_current[i]` is `T(i+1 ← i)` (it maps points
/// of camera `i` into camera `i+1`, the pose network's `b_from_a`); returns `world_from_camera`
/// of every frame, the first camera being the world (`T_0 = I`,
/// `T_{i+1} = T_i · inv(T(i+1 ← i))`). An error names the first singular motion.
pub fn chain_pairwise(next_from_current: &[Matrix4<f64>]) -> Result<Vec<Matrix4<f64>>> {
    let mut world_from_camera = Vec::with_capacity(next_from_current.len() + 1);
    world_from_camera.push(Matrix4::identity());
    for (i, m) in next_from_current.iter().enumerate() {
        if let Some(problem) = pose_problem(m) {
            return Err(EvalError::Mismatch(format!(
                "motion from frame {i} to {}: {problem}",
                i + 1
            )));
        }
        let current_from_next = m.try_inverse().ok_or_else(|| {
            EvalError::Mismatch(format!("motion from frame {i} to {}: singular", i + 1))
        })?;
        let last = *world_from_camera.last().expect("starts with the identity");
        world_from_camera.push(last * current_from_next);
    }
    Ok(world_from_camera)
}

/// SfMLearner's snippet files of a trajectory: for every window of [`SNIPPET_LENGTH`] frames,
/// the poses of its frames relative to its first (`inv(T_first) · T_frame`, so the first is
/// the identity) with their timestamps; `(first frame index, poses)`, as its
/// `test_kitti_pose.py` writes them (one `%06d.txt` per window, TUM lines).
pub fn snippet_files(
    world_from_camera: &[Matrix4<f64>],
    timestamps: &[f64],
) -> Result<Vec<(usize, Vec<TumPose>)>> {
    if timestamps.len() != world_from_camera.len() {
        return Err(EvalError::Mismatch(format!(
            "{} timestamps for {} poses",
            timestamps.len(),
            world_from_camera.len()
        )));
    }
    check_poses(world_from_camera, "trajectory")?;
    if world_from_camera.len() < SNIPPET_LENGTH {
        return Ok(Vec::new());
    }
    (0..=world_from_camera.len() - SNIPPET_LENGTH)
        .map(|start| {
            let first_from_world = world_from_camera[start]
                .try_inverse()
                .ok_or_else(|| EvalError::Mismatch(format!("pose {start} is singular")))?;
            let poses = (start..start + SNIPPET_LENGTH)
                .map(|i| TumPose {
                    timestamp: timestamps[i],
                    pose: first_from_world * world_from_camera[i],
                })
                .collect();
            Ok((start, poses))
        })
        .collect()
}
