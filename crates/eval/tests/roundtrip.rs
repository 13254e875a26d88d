//! Property tests: what monoba writes, monoba reads back unchanged (`.npy` and `.npz` maps,
//! KITTI and TUM pose files, pose `.npy`).

use std::path::Path;

use monoba_eval::arrays::{parse_maps, read_maps, write_gt_npz, write_maps_npy};
use monoba_eval::pose::{
    format_kitti_poses, format_tum, parse_kitti_poses, parse_pose_npy, parse_tum, TumPose,
};
use monoba_eval::DepthMap;
use nalgebra::{Matrix4, Rotation3, Vector3};
use ndarray_npy::WriteNpyExt;
use proptest::prelude::*;

fn map(h: usize, w: usize) -> impl Strategy<Value = DepthMap> {
    prop::collection::vec(-1e6f32..1e6, h * w).prop_map(move |data| DepthMap {
        height: h,
        width: w,
        data,
    })
}

/// `n` maps of one size.
fn same_size_maps() -> impl Strategy<Value = Vec<DepthMap>> {
    (1usize..4, 1usize..7, 1usize..7).prop_flat_map(|(n, h, w)| prop::collection::vec(map(h, w), n))
}

/// Up to 4 maps of any sizes (the Eigen split's ragged ground truth).
fn ragged_maps() -> impl Strategy<Value = Vec<DepthMap>> {
    prop::collection::vec(
        (1usize..7, 1usize..7).prop_flat_map(|(h, w)| map(h, w)),
        1..4,
    )
}

/// A rigid `world_from_camera`: any rotation (axis-angle), translation within 1 km.
fn pose() -> impl Strategy<Value = Matrix4<f64>> {
    (
        prop::array::uniform3(-3.1f64..3.1),
        prop::array::uniform3(-1e3f64..1e3),
    )
        .prop_map(|(r, t)| {
            let mut m = Rotation3::new(Vector3::from(r)).to_homogeneous();
            m.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::from(t));
            m
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn npy_maps_read_back_as_written(maps in same_size_maps()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pred.npy");
        write_maps_npy(&path, &maps).unwrap();
        prop_assert_eq!(&read_maps(&path).unwrap(), &maps);
        let bytes = std::fs::read(&path).unwrap();
        prop_assert_eq!(&parse_maps(&path, &bytes).unwrap(), &maps);
    }

    #[test]
    fn npz_ground_truth_reads_back_as_written(maps in ragged_maps()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gt.npz");
        write_gt_npz(&path, &maps).unwrap();
        prop_assert_eq!(&read_maps(&path).unwrap(), &maps);
    }

    /// `{:e}` prints the shortest text that parses back to the same f64: exact.
    #[test]
    fn kitti_pose_files_read_back_exactly(poses in prop::collection::vec(pose(), 0..6)) {
        let text = format_kitti_poses(&poses);
        prop_assert_eq!(parse_kitti_poses(Path::new("00.txt"), &text).unwrap(), poses);
    }

    /// TUM lines keep 9 decimals and a unit quaternion: equal within what that keeps.
    #[test]
    fn tum_files_read_back_within_their_precision(
        poses in prop::collection::vec((0.0f64..1e5, pose()), 0..6),
    ) {
        let poses: Vec<TumPose> =
            poses.into_iter().map(|(timestamp, pose)| TumPose { timestamp, pose }).collect();
        let back = parse_tum(Path::new("snippet.txt"), &format_tum(&poses)).unwrap();
        prop_assert_eq!(back.len(), poses.len());
        for (a, b) in poses.iter().zip(&back) {
            prop_assert!((a.timestamp - b.timestamp).abs() <= 1e-6);
            prop_assert!((a.pose - b.pose).abs().max() <= 1e-8, "{} vs {}", a.pose, b.pose);
        }
    }

    #[test]
    fn pose_npy_reads_back_exactly(poses in prop::collection::vec(pose(), 0..6), f32s: bool) {
        let stack = ndarray::Array3::from_shape_fn((poses.len(), 4, 4), |(i, r, c)| poses[i][(r, c)]);
        let mut bytes = Vec::new();
        if f32s {
            stack.mapv(|v| v as f32).write_npy(&mut bytes).unwrap();
        } else {
            stack.write_npy(&mut bytes).unwrap();
        }
        let back = parse_pose_npy(Path::new("poses.npy"), &bytes).unwrap();
        let expected: Vec<Matrix4<f64>> = if f32s {
            poses.iter().map(|p| p.map(|v| f64::from(v as f32))).collect()
        } else {
            poses
        };
        prop_assert_eq!(back, expected);
    }
}

#[test]
fn a_byte_order_mark_does_not_spoil_the_first_pose() {
    let line = "1 0 0 0 0 1 0 0 0 0 1 0";
    let poses = parse_kitti_poses(Path::new("00.txt"), &format!("\u{feff}{line}\n")).unwrap();
    assert_eq!(poses, vec![Matrix4::identity()]);
    let tum = parse_tum(Path::new("t.txt"), "\u{feff}0.5 1 2 3 0 0 0 1\n").unwrap();
    assert_eq!(tum.len(), 1);
}
