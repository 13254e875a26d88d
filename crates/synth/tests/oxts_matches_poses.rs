//! The oxts records, converted to poses the pykitti way, reproduce the true
//! camera-2 trajectory (`truth/<drive>/poses_cam2.txt`) to under 1 cm.
//!
//! The conversion is done twice: by a local transcription of pykitti
//! (`utils.pose_from_oxts_packet` / `poses_from_oxts`), and by the project's
//! reader `monoba_kitti::oxts`.

mod common;

use monoba_kitti::calib::Calibration;
use monoba_kitti::oxts::{world_from_camera, OxtsPacket};
use monoba_synth::{generate, SYNTH_DATE};
use nalgebra::{Matrix3, Matrix4, Vector3};

/// pykitti: er = 6378137, scale = cos(lat0), tx = scale*lon*pi*er/180,
/// ty = scale*er*log(tan((90+lat)*pi/360)), tz = alt, R = Rz(yaw) Ry(pitch) Rx(roll),
/// translations relative to the first packet's.
fn pykitti_world_from_imu(packets: &[[f64; 30]]) -> Vec<Matrix4<f64>> {
    let er = 6_378_137.0;
    let pi = std::f64::consts::PI;
    let scale = (packets[0][0] * pi / 180.0).cos();
    let t = |p: &[f64; 30]| {
        Vector3::new(
            scale * p[1] * pi * er / 180.0,
            scale * er * ((90.0 + p[0]) * pi / 360.0).tan().ln(),
            p[2],
        )
    };
    let origin = t(&packets[0]);
    packets
        .iter()
        .map(|p| {
            let (roll, pitch, yaw) = (p[3], p[4], p[5]);
            let rx = Matrix3::new(
                1.0,
                0.0,
                0.0,
                0.0,
                roll.cos(),
                -roll.sin(),
                0.0,
                roll.sin(),
                roll.cos(),
            );
            let ry = Matrix3::new(
                pitch.cos(),
                0.0,
                pitch.sin(),
                0.0,
                1.0,
                0.0,
                -pitch.sin(),
                0.0,
                pitch.cos(),
            );
            let rz = Matrix3::new(
                yaw.cos(),
                -yaw.sin(),
                0.0,
                yaw.sin(),
                yaw.cos(),
                0.0,
                0.0,
                0.0,
                1.0,
            );
            let mut m = Matrix4::identity();
            m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(rz * ry * rx));
            m.fixed_view_mut::<3, 1>(0, 3).copy_from(&(t(p) - origin));
            m
        })
        .collect()
}

/// Largest translation error (m) and rotation-matrix entry error between
/// `world_from_cam2` (made relative to its first frame) and the truth.
fn compare(world_from_cam2: &[Matrix4<f64>], truth: &[Matrix4<f64>]) -> (f64, f64) {
    let first_inv = world_from_cam2[0].try_inverse().expect("invertible");
    let mut worst = (0.0f64, 0.0f64);
    for (w, t) in world_from_cam2.iter().zip(truth) {
        let rel = first_inv * w;
        let dt = (rel.fixed_view::<3, 1>(0, 3) - t.fixed_view::<3, 1>(0, 3)).norm();
        let dr = (rel.fixed_view::<3, 3>(0, 0) - t.fixed_view::<3, 3>(0, 0)).amax();
        worst = (worst.0.max(dt), worst.1.max(dr));
    }
    worst
}

#[test]
fn oxts_poses_reproduce_the_true_trajectory() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("synth");
    let cfg = monoba_synth::SynthConfig {
        lidar: false,
        supersample: false,
        ..common::small(48, 32, 2, 40)
    };
    generate(&cfg, &out).expect("generate");
    let calib = Calibration::from_date_dir(&out.join(SYNTH_DATE)).expect("calibration");
    let imu = calib
        .imu_to_velo
        .as_ref()
        .expect("calib_imu_to_velo.txt is written");
    let cam2_from_imu = calib.rect_cam_from_velo(2) * imu.velo_from_imu();
    let imu_from_cam2 = cam2_from_imu.try_inverse().expect("invertible");

    for d in 0..cfg.drives {
        let truth = common::read_poses(&common::truth_dir(&out, d).join("poses_cam2.txt"));
        assert_eq!(truth.len(), cfg.frames_per_drive);
        let identity_err = (truth[0] - Matrix4::identity()).amax();
        assert!(
            identity_err < 1e-9,
            "first pose is not the identity: {identity_err}"
        );
        let travelled = truth.last().expect("poses").fixed_view::<3, 1>(0, 3).norm();
        assert!(travelled > 30.0, "drive {d} only travels {travelled} m");

        let paths: Vec<_> = (0..cfg.frames_per_drive)
            .map(|k| common::drive_dir(&out, d).join(format!("oxts/data/{}.txt", common::frame(k))))
            .collect();
        let records: Vec<[f64; 30]> = paths
            .iter()
            .map(|p| {
                let v: Vec<f64> = std::fs::read_to_string(p)
                    .expect("oxts")
                    .split_whitespace()
                    .map(|s| s.parse().expect("number"))
                    .collect();
                v.try_into().expect("30 values per oxts line")
            })
            .collect();
        let local: Vec<_> = pykitti_world_from_imu(&records)
            .into_iter()
            .map(|w| w * imu_from_cam2)
            .collect();
        let (dt, dr) = compare(&local, &truth);
        println!("drive {d}: pykitti oxts poses vs truth over {travelled:.1} m: max translation error {:.2e} m, max rotation entry error {dr:.2e}", dt);
        assert!(
            dt < 0.01,
            "drive {d}: pykitti translation error {dt} m >= 1 cm"
        );
        assert!(dr < 1e-4, "drive {d}: rotation error {dr}");

        let packets: Vec<OxtsPacket> = paths
            .iter()
            .map(|p| OxtsPacket::read(p).expect("packet"))
            .collect();
        let imu_path = out.join(SYNTH_DATE).join("calib_imu_to_velo.txt");
        let via_kitti = world_from_camera(&packets, &calib, 2, &imu_path).expect("poses");
        let (dt, dr) = compare(&via_kitti, &truth);
        assert!(
            dt < 0.01 && dr < 1e-4,
            "drive {d}: monoba-kitti oxts poses off by {dt} m, {dr}"
        );
    }
}
