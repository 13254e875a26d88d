//! Fuzzes calibration files (`calib_cam_to_cam.txt`, `calib_velo_to_cam.txt`, `calib_imu_to_velo.txt`): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

use monoba_kitti::calib::{CalibFile, CamToCam, RigidCalib};

fuzz_target!(|data: &[u8]| {
    // `CalibFile::read` refuses text that is not UTF-8 before parsing.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(file) = CalibFile::parse(Path::new("calib_cam_to_cam.txt"), text) else {
        return;
    };
    if let Ok(cams) = CamToCam::from_calib(&file) {
        for camera in 0..4 {
            let c = cams.camera(camera);
            let _ = (
                c.rect_height_width(),
                c.rect_from_rect0(),
                c.rect_projection_line(),
            );
        }
        let _ = cams.rect0_from_cam0();
    }
    if let Ok(rigid) = RigidCalib::from_calib(&file) {
        let _ = rigid.to_matrix();
    }
    let _ = file.values("calib_time");
});
