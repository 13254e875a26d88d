//! The sensor rig: KITTI-like calibration, written in the KITTI devkit text
//! format, and the frame chain derived from exactly the printed values.
//!
//! Every value used for rendering goes through [`kitti_round`] first, so a
//! reader that parses the calibration files sees the very numbers the images
//! were rendered with.

use crate::math::{Affine, Mat3, Vec3};

/// KITTI raw image size of the rectified colour cameras (2011_09_26 drives).
pub const KITTI_WIDTH: u32 = 1242;
/// KITTI raw image size of the rectified colour cameras (2011_09_26 drives).
pub const KITTI_HEIGHT: u32 = 375;

/// Focal length of P_rect_02 in 2011_09_26/calib_cam_to_cam.txt, pixels at 1242x375.
pub const KITTI_FOCAL: f64 = 7.215377e+02;
/// Principal point u of P_rect_02 in 2011_09_26/calib_cam_to_cam.txt, at 1242x375.
pub const KITTI_CX: f64 = 6.095593e+02;
/// Principal point v of P_rect_02 in 2011_09_26/calib_cam_to_cam.txt, at 1242x375.
pub const KITTI_CY: f64 = 1.728540e+02;

/// R_rect_00 of 2011_09_26/calib_cam_to_cam.txt (row-major).
pub const KITTI_R_RECT_00: [f64; 9] = [
    9.999239e-01,
    9.837760e-03,
    -7.445048e-03,
    -9.869795e-03,
    9.999421e-01,
    -4.278459e-03,
    7.402527e-03,
    4.351614e-03,
    9.999631e-01,
];

/// R of 2011_09_26/calib_velo_to_cam.txt (velodyne -> unrectified camera 0).
pub const KITTI_VELO_TO_CAM_R: [f64; 9] = [
    7.533745e-03,
    -9.999714e-01,
    -6.166020e-04,
    1.480249e-02,
    7.280733e-04,
    -9.998902e-01,
    9.998621e-01,
    7.523790e-03,
    1.480755e-02,
];
/// T of 2011_09_26/calib_velo_to_cam.txt, metres.
pub const KITTI_VELO_TO_CAM_T: [f64; 3] = [-4.069766e-03, -7.631618e-02, -2.717806e-01];

/// R of 2011_09_26/calib_imu_to_velo.txt (IMU/GPS -> velodyne).
pub const KITTI_IMU_TO_VELO_R: [f64; 9] = [
    9.999976e-01,
    7.553071e-04,
    -2.035826e-03,
    -7.854027e-04,
    9.998898e-01,
    -1.482298e-02,
    2.024406e-03,
    1.482454e-02,
    9.998881e-01,
];
/// T of 2011_09_26/calib_imu_to_velo.txt, metres.
pub const KITTI_IMU_TO_VELO_T: [f64; 3] = [-8.086759e-01, 3.195559e-01, -7.997231e-01];

/// Offset of camera 2 from camera 0 along the rectified x axis, metres: the
/// KITTI P_rect_02[0,3] = fx * 0.06 (KITTI setup: colour camera 2 sits 6 cm
/// left of grey camera 0; the brief rounds 0.0622 to 0.06).
pub const CAM2_X_OFFSET: f64 = 0.06;
/// Stereo baseline between cameras 0/1 and 2/3, metres (KITTI setup page: 0.54 m).
pub const STEREO_BASELINE: f64 = 0.54;
/// Velodyne height above the road, metres (KITTI setup page: 1.73 m).
pub const VELODYNE_HEIGHT: f64 = 1.73;

/// The `calib_time:` lines of the real 2011_09_26 files.
const CAM_CALIB_TIME: &str = "09-Jan-2012 13:57:47";
const VELO_CALIB_TIME: &str = "15-Mar-2012 11:37:16";
const IMU_CALIB_TIME: &str = "25-May-2012 16:47:16";

/// Formats a number the way the KITTI devkit files do: `7.215377e+02`.
pub fn kitti_sci(x: f64) -> String {
    let s = format!("{:.6e}", if x == 0.0 { 0.0 } else { x });
    let (mant, exp) = s.split_once('e').expect("{:e} always has an exponent");
    let exp: i32 = exp.parse().expect("{:e} exponent is an integer");
    let sign = if exp < 0 { '-' } else { '+' };
    format!("{mant}e{sign}{:02}", exp.abs())
}

/// `x` rounded to what [`kitti_sci`] prints.
pub fn kitti_round(x: f64) -> f64 {
    kitti_sci(x)
        .parse()
        .expect("kitti_sci prints a valid float")
}

fn round_all<const N: usize>(v: [f64; N]) -> [f64; N] {
    v.map(kitti_round)
}

fn line(key: &str, vals: &[f64]) -> String {
    let v: Vec<String> = vals.iter().map(|&x| kitti_sci(x)).collect();
    format!("{key}: {}\n", v.join(" "))
}

/// The camera/lidar/IMU rig at one image size.
#[derive(Debug, Clone)]
pub struct Rig {
    pub width: u32,
    pub height: u32,
    /// fx, fy, cx, cy of every rectified camera, as printed.
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// P_rect_00..03, row-major 3x4, as printed.
    pub p_rect: [[f64; 12]; 4],
    /// R_rect_00, as printed.
    pub r_rect_00: Mat3,
    /// `[R|T]` of calib_velo_to_cam.txt.
    pub cam0_from_velodyne: Affine,
    /// `[R|T]` of calib_imu_to_velo.txt.
    pub velodyne_from_imu: Affine,
    /// The camera-2 rectified frame (x right, y down, z forward), in which
    /// images are rendered: translate(P_rect_02[0,3]/fx, 0, 0) ∘ R_rect_00 ∘
    /// velo_to_cam.
    pub cam2_from_velodyne: Affine,
    /// The camera-3 rectified frame, 0.54 m right of camera 2.
    pub cam3_from_velodyne: Affine,
}

impl Rig {
    /// The rig at `width` x `height`: KITTI intrinsics scaled linearly by
    /// width/1242 and height/375 (as monodepth2 scales K when it resizes).
    pub fn new(width: u32, height: u32) -> Self {
        let sx = f64::from(width) / f64::from(KITTI_WIDTH);
        let sy = f64::from(height) / f64::from(KITTI_HEIGHT);
        let fx = kitti_round(KITTI_FOCAL * sx);
        let fy = kitti_round(KITTI_FOCAL * sy);
        let cx = kitti_round(KITTI_CX * sx);
        let cy = kitti_round(KITTI_CY * sy);
        // Camera xx sits at x = -offset in the rectified camera-0 frame, so
        // P_rect_xx[0,3] = fx * offset (KITTI convention, P = K [I | t]).
        let offsets = [
            0.0,
            -STEREO_BASELINE,
            CAM2_X_OFFSET,
            CAM2_X_OFFSET - STEREO_BASELINE,
        ];
        let p_rect =
            offsets.map(|o| round_all([fx, 0.0, cx, fx * o, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]));
        let r_rect_00 = Mat3::from_row_major(&round_all(KITTI_R_RECT_00));
        let cam0_from_velodyne = Affine::new(
            Mat3::from_row_major(&round_all(KITTI_VELO_TO_CAM_R)),
            vec3(round_all(KITTI_VELO_TO_CAM_T)),
        );
        let velodyne_from_imu = Affine::new(
            Mat3::from_row_major(&round_all(KITTI_IMU_TO_VELO_R)),
            vec3(round_all(KITTI_IMU_TO_VELO_T)),
        );
        let rect0_from_velodyne =
            Affine::new(r_rect_00, Vec3::default()).compose(&cam0_from_velodyne);
        let cam_from_velo = |p: &[f64; 12]| {
            Affine::translation(Vec3::new(p[3] / fx, 0.0, 0.0)).compose(&rect0_from_velodyne)
        };
        Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            cam2_from_velodyne: cam_from_velo(&p_rect[2]),
            cam3_from_velodyne: cam_from_velo(&p_rect[3]),
            p_rect,
            r_rect_00,
            cam0_from_velodyne,
            velodyne_from_imu,
        }
    }

    /// Height of the IMU origin above the road such that the velodyne sits
    /// at [`VELODYNE_HEIGHT`] (with the IMU level).
    pub fn imu_height(&self) -> f64 {
        let velo_in_imu = self.velodyne_from_imu.inverse().translation;
        VELODYNE_HEIGHT - velo_in_imu.z
    }

    /// Text of `calib_cam_to_cam.txt`. The images are already rectified and
    /// undistorted, so S_xx = S_rect_xx = the image size, K_xx is the
    /// rectified K, D_xx = 0, R_xx = I, T_xx the camera offset and
    /// R_rect_xx = R_rect_00 for every camera.
    pub fn cam_to_cam_text(&self) -> String {
        let size = [f64::from(self.width), f64::from(self.height)];
        let k = [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0];
        let r_rect = self.r_rect_00.to_row_major();
        let identity = Mat3::IDENTITY.to_row_major();
        let mut s = format!("calib_time: {CAM_CALIB_TIME}\n");
        s += &line("corner_dist", &[9.95e-2]);
        for (i, p) in self.p_rect.iter().enumerate() {
            let id = format!("{i:02}");
            // T_xx: X_xx = R_xx X_00 + T_xx, i.e. T_xx[0] = P_rect_xx[0,3] / fx.
            let t = [p[3] / self.fx, 0.0, 0.0];
            s += &line(&format!("S_{id}"), &size);
            s += &line(&format!("K_{id}"), &k);
            s += &line(&format!("D_{id}"), &[0.0; 5]);
            s += &line(&format!("R_{id}"), &identity);
            s += &line(&format!("T_{id}"), &t);
            s += &line(&format!("S_rect_{id}"), &size);
            s += &line(&format!("R_rect_{id}"), &r_rect);
            s += &line(&format!("P_rect_{id}"), p);
        }
        s
    }

    /// Text of `calib_velo_to_cam.txt`.
    pub fn velo_to_cam_text(&self) -> String {
        let mut s = format!("calib_time: {VELO_CALIB_TIME}\n");
        s += &line("R", &self.cam0_from_velodyne.linear.to_row_major());
        let t = self.cam0_from_velodyne.translation;
        s += &line("T", &[t.x, t.y, t.z]);
        s += &line("delta_f", &[0.0, 0.0]);
        s += &line("delta_c", &[0.0, 0.0]);
        s
    }

    /// Text of `calib_imu_to_velo.txt`.
    pub fn imu_to_velo_text(&self) -> String {
        let mut s = format!("calib_time: {IMU_CALIB_TIME}\n");
        s += &line("R", &self.velodyne_from_imu.linear.to_row_major());
        let t = self.velodyne_from_imu.translation;
        s += &line("T", &[t.x, t.y, t.z]);
        s
    }
}

fn vec3(v: [f64; 3]) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_sci_matches_devkit_style() {
        assert_eq!(kitti_sci(721.5377), "7.215377e+02");
        assert_eq!(kitti_sci(-4.069766e-3), "-4.069766e-03");
        assert_eq!(kitti_sci(0.0), "0.000000e+00");
        assert_eq!(kitti_sci(1242.0), "1.242000e+03");
        assert_eq!(kitti_sci(fx_times(0.06)), "4.329226e+01");
    }

    fn fx_times(x: f64) -> f64 {
        KITTI_FOCAL * x
    }

    #[test]
    fn full_size_p_rect_02_has_kitti_translation() {
        let rig = Rig::new(KITTI_WIDTH, KITTI_HEIGHT);
        assert_eq!(rig.fx, 721.5377);
        assert!((rig.p_rect[2][3] - 721.5377 * 0.06).abs() < 1e-4);
        assert!((rig.p_rect[3][3] - 721.5377 * -0.48).abs() < 1e-3);
    }

    #[test]
    fn cameras_sit_about_1_65_m_up_and_forward_of_velodyne() {
        let rig = Rig::new(416, 128);
        let c2_in_velo = rig.cam2_from_velodyne.inverse().translation;
        let c3_in_velo = rig.cam3_from_velodyne.inverse().translation;
        // KITTI setup: cameras 0.27 m ahead of the velodyne, 1.65 m above the road.
        assert!((c2_in_velo.x - 0.27).abs() < 0.01, "{c2_in_velo:?}");
        assert!(
            (VELODYNE_HEIGHT + c2_in_velo.z - 1.65).abs() < 0.02,
            "{c2_in_velo:?}"
        );
        // camera 3 is 0.54 m to the right (velodyne -y) of camera 2.
        let d = c3_in_velo - c2_in_velo;
        assert!((d.norm() - 0.54).abs() < 1e-6 && d.y < -0.53, "{d:?}");
    }
}
