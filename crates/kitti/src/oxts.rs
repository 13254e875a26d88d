//! OXTS GPS/IMU packets, `timestamps.txt`, and poses exactly as the KITTI devkit
//! (`convertOxtsToPose.m`) and pykitti (`utils.poses_from_oxts`) compute them.

use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Vector3};

use crate::calib::Calibration;
use crate::{KittiError, Result};

/// The 30 fields of an oxts packet, in file order (KITTI devkit `dataformat.txt`).
pub const OXTS_FIELDS: [&str; 30] = [
    "lat",
    "lon",
    "alt",
    "roll",
    "pitch",
    "yaw",
    "vn",
    "ve",
    "vf",
    "vl",
    "vu",
    "ax",
    "ay",
    "az",
    "af",
    "al",
    "au",
    "wx",
    "wy",
    "wz",
    "wf",
    "wl",
    "wu",
    "pos_accuracy",
    "vel_accuracy",
    "navstat",
    "numsats",
    "posmode",
    "velmode",
    "orimode",
];

/// Earth radius of the devkit's Mercator projection, metres (`convertOxtsToPose.m`).
pub const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// One oxts packet. Angles in radians, lat/lon in degrees, altitude in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OxtsPacket {
    pub values: [f64; 30],
}

impl OxtsPacket {
    pub fn lat(&self) -> f64 {
        self.values[0]
    }
    pub fn lon(&self) -> f64 {
        self.values[1]
    }
    pub fn alt(&self) -> f64 {
        self.values[2]
    }
    pub fn roll(&self) -> f64 {
        self.values[3]
    }
    pub fn pitch(&self) -> f64 {
        self.values[4]
    }
    pub fn yaw(&self) -> f64 {
        self.values[5]
    }

    /// Parses the one line of an oxts file read from `path`.
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let text = crate::without_bom(text);
        let line = text.lines().next().unwrap_or("");
        let tokens: Vec<&str> = line.split_whitespace().collect();
        if tokens.len() != 30 {
            return Err(KittiError::WrongCount {
                path: path.to_path_buf(),
                line: 1,
                key: "oxts packet".to_string(),
                found: tokens.len(),
                expected: 30,
            });
        }
        let mut values = [0.0f64; 30];
        for (i, token) in tokens.iter().enumerate() {
            values[i] = token.parse().map_err(|_| KittiError::BadNumber {
                path: path.to_path_buf(),
                line: 1,
                key: OXTS_FIELDS[i].to_string(),
                value: token.to_string(),
            })?;
            if !values[i].is_finite() {
                return Err(KittiError::NonFinite {
                    path: path.to_path_buf(),
                    line: 1,
                    key: OXTS_FIELDS[i].to_string(),
                    value: token.to_string(),
                });
            }
        }
        Ok(Self { values })
    }

    /// Reads an oxts `.txt` file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| KittiError::io(path, e))?;
        Self::parse(path, &text)
    }
}

fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}
fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}
fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Mercator position of a packet with the scale of the first frame (pykitti `pose_from_oxts_packet`):
/// `tx = s·lon·π·er/180`, `ty = s·er·ln(tan((90+lat)·π/360))`, `tz = alt`, `s = cos(lat0·π/180)`.
pub fn mercator(packet: &OxtsPacket, scale: f64) -> Vector3<f64> {
    let tx = scale * packet.lon() * std::f64::consts::PI * EARTH_RADIUS_M / 180.0;
    let ty = scale
        * EARTH_RADIUS_M
        * ((90.0 + packet.lat()) * std::f64::consts::PI / 360.0)
            .tan()
            .ln();
    Vector3::new(tx, ty, packet.alt())
}

/// `world_from_imu` for every packet: rotation `Rz(yaw)·Ry(pitch)·Rx(roll)`, translation the
/// Mercator position minus that of the first packet (pykitti `poses_from_oxts`). The world frame
/// is east-north-up at the first packet's position.
pub fn world_from_imu(packets: &[OxtsPacket]) -> Vec<Matrix4<f64>> {
    let Some(first) = packets.first() else {
        return Vec::new();
    };
    let scale = (first.lat() * std::f64::consts::PI / 180.0).cos();
    let origin = mercator(first, scale);
    packets
        .iter()
        .map(|p| {
            let r = rot_z(p.yaw()) * rot_y(p.pitch()) * rot_x(p.roll());
            let t = mercator(p, scale) - origin;
            let mut m = Matrix4::identity();
            m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
            m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
            m
        })
        .collect()
}

/// `world_from_rect_cam` of `camera` for every packet: `world_from_imu · inv(rect_cam_from_imu)`,
/// `rect_cam_from_imu = rect_cam_from_velo · velo_from_imu` (pykitti `T_camN_imu`).
/// Needs `calib_imu_to_velo.txt`.
pub fn world_from_camera(
    packets: &[OxtsPacket],
    calibration: &Calibration,
    camera: usize,
    imu_calib_path: &Path,
) -> Result<Vec<Matrix4<f64>>> {
    let imu = calibration
        .imu_to_velo
        .as_ref()
        .ok_or_else(|| KittiError::MissingFile {
            path: imu_calib_path.to_path_buf(),
            context: Some("oxts poses need the IMU-to-velodyne calibration".to_string()),
        })?;
    let cam_from_imu = calibration.rect_cam_from_velo(camera) * imu.velo_from_imu();
    let imu_from_cam = cam_from_imu
        .try_inverse()
        .expect("a rigid calibration transform is invertible");
    Ok(world_from_imu(packets)
        .into_iter()
        .map(|w| w * imu_from_cam)
        .collect())
}

/// Reads `timestamps.txt` (`2011-09-26 13:02:25.964389445` a line) as seconds since the Unix
/// epoch (UTC, as KITTI writes them), keeping nanosecond digits.
pub fn read_timestamps(path: &Path) -> Result<Vec<f64>> {
    let text = std::fs::read_to_string(path).map_err(|e| KittiError::io(path, e))?;
    parse_timestamps(path, &text)
}

/// Parses `text`, the contents of the `timestamps.txt` at `path` (see [`read_timestamps`]).
pub fn parse_timestamps(path: &Path, text: &str) -> Result<Vec<f64>> {
    let text = crate::without_bom(text);
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            parse_timestamp(l.trim()).ok_or_else(|| KittiError::BadLine {
                path: path.to_path_buf(),
                line: i + 1,
                message: format!(
                    "expected `YYYY-MM-DD hh:mm:ss.fffffffff`, found `{}`",
                    l.trim()
                ),
            })
        })
        .collect()
}

/// Parses `YYYY-MM-DD hh:mm:ss[.fraction]` into seconds since 1970-01-01 00:00:00; a year
/// outside 0..=9999 (four digits) or a negative field is `None`.
pub fn parse_timestamp(text: &str) -> Option<f64> {
    let (date, time) = text.split_once(' ')?;
    let mut d = date.split('-').map(|s| s.parse::<i64>().ok());
    let (y, mo, da) = (d.next()??, d.next()??, d.next()??);
    let mut t = time.trim().split(':');
    let h: i64 = t.next()?.parse().ok()?;
    let mi: i64 = t.next()?.parse().ok()?;
    let s: f64 = t.next()?.parse().ok()?;
    // The year bound also keeps `days_from_civil` far from i64 overflow.
    if !(0..=9999).contains(&y)
        || !(1..=12).contains(&mo)
        || !(1..=31).contains(&da)
        || !(0..=23).contains(&h)
        || !(0..=59).contains(&mi)
        || !(0.0..61.0).contains(&s)
    {
        return None;
    }
    Some((days_from_civil(y, mo, da) * 86_400 + h * 3_600 + mi * 60) as f64 + s)
}

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's `days_from_civil`).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (m + if m > 2 { -3 } else { 9 }) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}
