//! Pose protocols on the real KITTI odometry trajectories in `../shared/data/kitti_odometry_poses`.

use monoba_eval::pose::{
    chain_pairwise, compute_ate, monodepth2_ate, pairwise_from_global, read_kitti_poses,
    sfmlearner_ate, sfmlearner_ate_snippets, snippet_files, snippet_positions, SNIPPET_LENGTH,
};
use nalgebra::{Matrix4, Vector3};

fn trajectory(seq: &str) -> Option<Vec<Matrix4<f64>>> {
    let Some(dir) = monoba_testkit::shared_data_dir() else {
        eprintln!("SKIP: ../shared/data not found (set MONOBA_SHARED_DATA)");
        return None;
    };
    Some(read_kitti_poses(&dir.join("kitti_odometry_poses").join(format!("{seq}.txt"))).unwrap())
}

fn scale_translation(poses: &[Matrix4<f64>], k: f64) -> Vec<Matrix4<f64>> {
    poses
        .iter()
        .map(|p| {
            let mut q = *p;
            for r in 0..3 {
                q[(r, 3)] *= k;
            }
            q
        })
        .collect()
}

#[test]
fn ground_truth_against_itself_and_scaled_is_zero() {
    let Some(gt) = trajectory("09") else { return };
    assert_eq!(gt.len(), 1591);
    let r = sfmlearner_ate(&gt, &gt).unwrap();
    assert_eq!(r.snippets, 1591 - 4);
    assert!(r.mean < 1e-12, "{}", r.mean);
    for k in [0.1, 3.7] {
        let r = sfmlearner_ate(&gt, &scale_translation(&gt, k)).unwrap();
        assert!(r.mean < 1e-9, "k = {k}: {}", r.mean);
        let pairwise = pairwise_from_global(&scale_translation(&gt, k)).unwrap();
        let r = monodepth2_ate(&gt, &pairwise).unwrap();
        assert_eq!(r.snippets, 1590);
        assert!(r.mean < 1e-9, "k = {k}: {}", r.mean);
    }
    // A real error is not zero: sequence 10's motion scored against sequence 09's.
    let Some(other) = trajectory("10") else {
        return;
    };
    let n = other.len().min(gt.len());
    let r = sfmlearner_ate(&gt[..n], &other[..n]).unwrap();
    assert!(r.mean > 0.01, "{}", r.mean);
}

#[test]
fn a_known_perturbation_gives_its_known_error() {
    // Perturb the last position of every snippet by e ⟂ g_4, |e| = eps. With g_0 = 0 the
    // offset is zero; Σ g·p = G (= Σ|g|²) since g_4·e = 0, Σ|p|² = G + E (E = eps²), so
    // s = G / (G + E) and the error vector is (s − 1) g + s e, whose squared sum is
    // E²G/(G+E)² + G²E/(G+E)² = GE/(G+E). ATE = √(GE/(G+E)) / 5.
    let Some(gt) = trajectory("09") else { return };
    let eps = 0.05;
    let mut checked = 0;
    for start in (0..=gt.len() - SNIPPET_LENGTH).step_by(7) {
        let g = snippet_positions(&gt, start, SNIPPET_LENGTH).unwrap();
        let last = g[4];
        if last.norm() < 0.5 {
            continue; // the car stands still: no perpendicular direction worth testing
        }
        let e = last.cross(&Vector3::y()).normalize() * eps;
        let mut p = g.clone();
        p[4] += e;
        let big_g: f64 = g.iter().map(|v| v.norm_squared()).sum();
        let big_e = eps * eps;
        let expected = (big_g * big_e / (big_g + big_e)).sqrt() / 5.0;
        let ate = compute_ate(&g, &p);
        assert!(
            (ate - expected).abs() < 1e-12,
            "snippet {start}: {ate} vs {expected}"
        );
        checked += 1;
    }
    assert!(checked > 100, "{checked}");
}

#[test]
fn ate_is_not_an_rmse() {
    // gt = (0,0,0), (1,0,0); pred = (0,0,0), (0,1,0): s = 0 / 1 = 0, errors = (0, (−1, 0, 0)),
    // √(Σ err²) / N = 1 / 2, whereas an RMSE would be √(1/2).
    let gt = [Vector3::zeros(), Vector3::x()];
    let pred = [Vector3::zeros(), Vector3::y()];
    assert_eq!(compute_ate(&gt, &pred), 0.5);
}

#[test]
fn mismatched_lengths_are_errors() {
    let Some(gt) = trajectory("04") else { return };
    let msg = sfmlearner_ate(&gt, &gt[..10]).unwrap_err().to_string();
    assert!(msg.contains("10 predicted poses"), "{msg}");
    let msg = monodepth2_ate(&gt, &pairwise_from_global(&gt[..20]).unwrap())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("19 pairwise"), "{msg}");
}

#[test]
fn bad_pose_files_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pred.txt");
    std::fs::write(&path, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n").unwrap();
    let msg = read_kitti_poses(&path).unwrap_err().to_string();
    assert!(
        msg.contains("pred.txt:2") && msg.contains("11 numbers"),
        "{msg}"
    );
    std::fs::write(&path, "1 0 0 0 0 1 0 0 0 0 1 nan\n").unwrap();
    let msg = read_kitti_poses(&path).unwrap_err().to_string();
    assert!(
        msg.contains("pred.txt:1") && msg.contains("number 12 is NaN"),
        "{msg}"
    );
    std::fs::write(&path, "0.1 1 2 3 0 0 0 x\n").unwrap();
    let msg = monoba_eval::pose::read_tum(&path).unwrap_err().to_string();
    assert!(msg.contains("`x`"), "{msg}");
}

#[test]
fn tum_snippets_round_trip() {
    use monoba_eval::pose::{format_tum, read_tum, sfmlearner_ate_snippets, TumPose};
    let Some(gt) = trajectory("09") else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("000100.txt");
    let first_inv = gt[100].try_inverse().unwrap();
    let poses: Vec<TumPose> = (0..5)
        .map(|j| TumPose {
            timestamp: 10.0 + 0.1 * j as f64,
            pose: first_inv * gt[100 + j],
        })
        .collect();
    std::fs::write(&path, format_tum(&poses)).unwrap();
    let back = read_tum(&path).unwrap();
    for (a, b) in poses.iter().zip(&back) {
        assert!((a.pose - b.pose).abs().max() < 1e-6);
    }
    let r = sfmlearner_ate_snippets(&[(back.clone(), back)], 0.01).unwrap();
    assert!(r.mean < 1e-12);
}

/// A singular (e.g. all-zero) or non-finite pose, in the prediction or the ground truth, is an
/// error naming the file and line (or the pose's index), in both protocols: never a panic.
#[test]
fn singular_poses_are_errors_naming_where_they_are_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let identity = "1 0 0 0 0 1 0 0 0 0 1 0\n";
    let zero = "0 0 0 0 0 0 0 0 0 0 0 0\n";
    let good = dir.path().join("good.txt");
    std::fs::write(&good, identity.repeat(6)).unwrap();
    let bad = dir.path().join("bad.txt");
    std::fs::write(
        &bad,
        format!("{}{zero}{}", identity.repeat(2), identity.repeat(3)),
    )
    .unwrap();
    let err = read_kitti_poses(&bad).unwrap_err().to_string();
    assert!(
        err.contains("bad.txt:3") && err.contains("singular"),
        "{err}"
    );
    // The math itself refuses a singular pose given directly, in either trajectory.
    let gt = read_kitti_poses(&good).unwrap();
    let mut singular = gt.clone();
    singular[2] = Matrix4::zeros();
    for (g, p) in [(&gt, &singular), (&singular, &gt)] {
        let e = sfmlearner_ate(g, p).unwrap_err().to_string();
        assert!(e.contains("pose 2") && e.contains("singular"), "{e}");
    }
    let e = monodepth2_ate(&singular, &gt[..5]).unwrap_err().to_string();
    assert!(e.contains("pose 2"), "{e}");
    let e = monodepth2_ate(&gt, &singular[..5]).unwrap_err().to_string();
    assert!(e.contains("pose 2"), "{e}");
    // A [N, 4, 4] .npy of pairwise poses: the bad one named by index.
    let npy = dir.path().join("pairwise.npy");
    let mut stack = ndarray::Array3::<f64>::zeros((3, 4, 4));
    for i in [0, 2] {
        for d in 0..4 {
            stack[[i, d, d]] = 1.0;
        }
    }
    ndarray_npy::write_npy(&npy, &stack).unwrap();
    let e = monoba_eval::pose::read_pose_npy(&npy)
        .unwrap_err()
        .to_string();
    assert!(e.contains("pairwise.npy") && e.contains("pose 1"), "{e}");
    // A NaN or an infinity in an otherwise valid pose is named by its index too.
    for bad in [f64::NAN, f64::INFINITY] {
        let mut finite = stack.clone();
        finite[[1, 1, 1]] = 1.0;
        finite[[1, 0, 0]] = 1.0;
        finite[[1, 2, 2]] = 1.0;
        finite[[1, 3, 3]] = 1.0;
        finite[[2, 0, 3]] = bad;
        ndarray_npy::write_npy(&npy, &finite).unwrap();
        let e = monoba_eval::pose::read_pose_npy(&npy)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("pairwise.npy")
                && e.contains("pose 2")
                && e.contains(&format!("non-finite value {bad} at row 0, column 3")),
            "{bad}: {e}"
        );
    }
    // A zero quaternion in a TUM file.
    let tum = dir.path().join("snippet.txt");
    std::fs::write(&tum, "0.0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 0\n").unwrap();
    let e = monoba_eval::pose::read_tum(&tum).unwrap_err().to_string();
    assert!(
        e.contains("snippet.txt:2") && e.contains("quaternion"),
        "{e}"
    );
}

#[test]
fn pairwise_motions_chain_back_into_the_trajectory_they_came_from() {
    let Some(gt) = trajectory("09") else { return };
    let gt = &gt[..200];
    // monodepth2's pairwise convention is T(i+1 <- i), the pose network's `b_from_a`.
    let pairwise = pairwise_from_global(gt).unwrap();
    let chained = chain_pairwise(&pairwise).unwrap();
    assert_eq!(chained.len(), gt.len());
    let first_from_world = gt[0].try_inverse().unwrap();
    for (i, (c, g)) in chained.iter().zip(gt).enumerate() {
        let expected = first_from_world * g;
        let err = (c - expected).abs().max();
        assert!(err < 1e-9, "pose {i}: chained differs by {err}");
    }
    // A straight drive at 1 m per frame: camera z forward, so T(i+1 <- i) moves points back.
    let mut back = Matrix4::identity();
    back[(2, 3)] = -1.0;
    let straight = chain_pairwise(&vec![back; 4]).unwrap();
    for (i, p) in straight.iter().enumerate() {
        assert!((p[(2, 3)] - i as f64).abs() < 1e-12, "frame {i}: {p}");
    }
    let mut singular = back;
    singular[(0, 0)] = 0.0;
    let err = chain_pairwise(&[back, singular]).unwrap_err().to_string();
    assert!(err.contains("frame 1 to 2"), "{err}");
}

#[test]
fn snippet_files_score_as_the_trajectory_they_came_from() {
    let Some(gt) = trajectory("10") else { return };
    let gt = &gt[..60];
    let times: Vec<f64> = (0..gt.len()).map(|i| i as f64 * 0.1).collect();
    let gt_files = snippet_files(gt, &times).unwrap();
    assert_eq!(gt_files.len(), gt.len() - SNIPPET_LENGTH + 1);
    for (start, poses) in &gt_files {
        assert_eq!(poses.len(), SNIPPET_LENGTH);
        assert!((poses[0].pose - Matrix4::identity()).abs().max() < 1e-9);
        let positions = snippet_positions(gt, *start, SNIPPET_LENGTH).unwrap();
        for (p, q) in poses.iter().zip(&positions) {
            assert!((p.pose.fixed_view::<3, 1>(0, 3) - q).norm() < 1e-9);
        }
    }
    // A perturbed prediction scores the same through its snippet files as through the
    // trajectory protocol.
    let pred: Vec<Matrix4<f64>> = gt
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut q = *p;
            q[(0, 3)] += 0.05 * (i as f64 * 0.7).sin();
            q
        })
        .collect();
    let pred_files = snippet_files(&pred, &times).unwrap();
    let pairs: Vec<_> = gt_files
        .into_iter()
        .zip(pred_files)
        .map(|((_, g), (_, p))| (g, p))
        .collect();
    let from_files = sfmlearner_ate_snippets(&pairs, 0.01).unwrap();
    let direct = sfmlearner_ate(gt, &pred).unwrap();
    assert!(
        direct.mean > 1e-3,
        "the perturbation shows: {}",
        direct.mean
    );
    assert!(
        (from_files.mean - direct.mean).abs() < 1e-9,
        "{} against {}",
        from_files.mean,
        direct.mean
    );
    assert!(snippet_files(gt, &times[1..]).is_err());
}
