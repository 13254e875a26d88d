//! KITTI calibration files, parsed into typed matrices.
//!
//! The text format (KITTI devkit `readme.txt`, "calib_cam_to_cam.txt"): one `KEY: v v v ...` per
//! line, row-major matrices. Keys are those of the devkit: `S_xx`, `K_xx`, `D_xx`, `R_xx`,
//! `T_xx`, `S_rect_xx`, `R_rect_xx`, `P_rect_xx` for cameras `xx = 00..03`, and `R`, `T` in the
//! velodyne and IMU files. Non-numeric entries such as `calib_time` are kept as text and only
//! fail when read as numbers.
//!
//! Frames are named in the transforms: `cam0_from_velo` maps velodyne coordinates into the
//! unrectified camera-0 frame, `rect0_from_cam0` is `R_rect_00`, `image2_from_rect0` is
//! `P_rect_02`.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Vector3};

use crate::{KittiError, Result};

/// A parsed `KEY: values` file with the line of every key, for error messages.
#[derive(Debug, Clone)]
pub struct CalibFile {
    path: PathBuf,
    entries: Vec<CalibEntry>,
}

#[derive(Debug, Clone)]
struct CalibEntry {
    key: String,
    line: usize,
    raw: String,
}

impl CalibFile {
    /// Reads and splits a calibration file into keys.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| KittiError::io(path, e))?;
        Self::parse(path, &text)
    }

    /// Splits `text` (the contents of `path`) into keys; a non-empty line without `:` is an error.
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let text = crate::without_bom(text);
        let mut entries = Vec::new();
        for (index, line) in text.lines().enumerate() {
            let trimmed = line.trim();
            if trimmed.is_empty() {
                continue;
            }
            let Some((key, raw)) = trimmed.split_once(':') else {
                return Err(KittiError::BadLine {
                    path: path.to_path_buf(),
                    line: index + 1,
                    message: format!("expected `KEY: values`, found `{trimmed}`"),
                });
            };
            let key = key.trim();
            // The devkit's readers keep the last of a repeated key, silently; a repeat is
            // more likely a bad merge than an intent, so it is refused.
            if let Some(first) = entries.iter().find(|e: &&CalibEntry| e.key == key) {
                return Err(KittiError::BadLine {
                    path: path.to_path_buf(),
                    line: index + 1,
                    message: format!("key `{key}` given again (first on line {})", first.line),
                });
            }
            entries.push(CalibEntry {
                key: key.to_string(),
                line: index + 1,
                raw: raw.trim().to_string(),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            entries,
        })
    }

    /// The file this was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether `key` is present.
    pub fn contains(&self, key: &str) -> bool {
        self.entries.iter().any(|e| e.key == key)
    }

    /// The raw text of `key`.
    pub fn text(&self, key: &str) -> Result<&str> {
        Ok(&self.entry(key)?.raw)
    }

    fn entry(&self, key: &str) -> Result<&CalibEntry> {
        self.entries
            .iter()
            .find(|e| e.key == key)
            .ok_or_else(|| KittiError::MissingKey {
                path: self.path.clone(),
                key: key.to_string(),
            })
    }

    /// All numbers of `key`, any count.
    pub fn values(&self, key: &str) -> Result<Vec<f64>> {
        let entry = self.entry(key)?;
        entry
            .raw
            .split_whitespace()
            .map(|token| match token.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                Ok(_) => Err(KittiError::NonFinite {
                    path: self.path.clone(),
                    line: entry.line,
                    key: key.to_string(),
                    value: token.to_string(),
                }),
                Err(_) => Err(KittiError::BadNumber {
                    path: self.path.clone(),
                    line: entry.line,
                    key: key.to_string(),
                    value: token.to_string(),
                }),
            })
            .collect()
    }

    /// Exactly `N` numbers of `key`.
    pub fn fixed<const N: usize>(&self, key: &str) -> Result<[f64; N]> {
        let values = self.values(key)?;
        values
            .try_into()
            .map_err(|v: Vec<f64>| KittiError::WrongCount {
                path: self.path.clone(),
                line: self
                    .entries
                    .iter()
                    .find(|e| e.key == key)
                    .map_or(0, |e| e.line),
                key: key.to_string(),
                found: v.len(),
                expected: N,
            })
    }

    /// A row-major 3x3 matrix.
    pub fn matrix3(&self, key: &str) -> Result<Matrix3<f64>> {
        Ok(Matrix3::from_row_slice(&self.fixed::<9>(key)?))
    }

    /// A row-major 3x4 matrix.
    pub fn matrix3x4(&self, key: &str) -> Result<Matrix3x4<f64>> {
        Ok(Matrix3x4::from_row_slice(&self.fixed::<12>(key)?))
    }

    /// A 3-vector.
    pub fn vector3(&self, key: &str) -> Result<Vector3<f64>> {
        Ok(Vector3::from_row_slice(&self.fixed::<3>(key)?))
    }
}

/// The calibration of one camera in `calib_cam_to_cam.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalib {
    /// `S_xx`: unrectified image size (width, height) in pixels.
    pub size: [f64; 2],
    /// `K_xx`: unrectified intrinsics.
    pub intrinsics: Matrix3<f64>,
    /// `D_xx`: distortion (k1, k2, p1, p2, k3).
    pub distortion: [f64; 5],
    /// `R_xx`: rotation from camera 0 to this camera (unrectified).
    pub rotation: Matrix3<f64>,
    /// `T_xx`: translation from camera 0 to this camera (unrectified), metres.
    pub translation: Vector3<f64>,
    /// `S_rect_xx`: rectified image size (width, height) in pixels.
    pub rect_size: [f64; 2],
    /// `R_rect_xx`: rectifying rotation of this camera.
    pub rect_rotation: Matrix3<f64>,
    /// `P_rect_xx`: projection from rectified camera-0 coordinates to this camera's pixels.
    pub rect_projection: Matrix3x4<f64>,
}

impl CameraCalib {
    /// Rectified image size as (height, width), as `S_rect_xx[::-1]` in the devkit.
    pub fn rect_height_width(&self) -> (usize, usize) {
        (self.rect_size[1] as usize, self.rect_size[0] as usize)
    }

    /// `P_rect_xx` as one line of 12 numbers, row-major: the KITTI-style projection that
    /// `monoba predict --intrinsics` (and `data::sources::read_intrinsics`) reads.
    pub fn rect_projection_line(&self) -> String {
        let p = &self.rect_projection;
        let numbers: Vec<String> = (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| format!("{:.9e}", p[(r, c)]))
            .collect();
        numbers.join(" ") + "\n"
    }

    /// Translation of this camera from the rectified camera-0 frame, along x: the devkit's
    /// `T[0, 3] = P_rect[0, 3] / P_rect[0, 0]` (pykitti `_load_calib_cam_to_cam`).
    pub fn rect_from_rect0(&self) -> Matrix4<f64> {
        let mut t = Matrix4::identity();
        t[(0, 3)] = self.rect_projection[(0, 3)] / self.rect_projection[(0, 0)];
        t
    }
}

/// `calib_cam_to_cam.txt`: the four cameras of the KITTI rig.
#[derive(Debug, Clone, PartialEq)]
pub struct CamToCam {
    /// Cameras 00 (left grey), 01 (right grey), 02 (left colour), 03 (right colour).
    pub cameras: [CameraCalib; 4],
}

impl CamToCam {
    /// Reads `calib_cam_to_cam.txt`; every devkit key of the four cameras must be present.
    pub fn from_file(path: &Path) -> Result<Self> {
        Self::from_calib(&CalibFile::read(path)?)
    }

    /// Interprets a parsed file.
    pub fn from_calib(file: &CalibFile) -> Result<Self> {
        let camera = |i: usize| -> Result<CameraCalib> {
            Ok(CameraCalib {
                size: file.fixed::<2>(&format!("S_{i:02}"))?,
                intrinsics: file.matrix3(&format!("K_{i:02}"))?,
                distortion: file.fixed::<5>(&format!("D_{i:02}"))?,
                rotation: file.matrix3(&format!("R_{i:02}"))?,
                translation: file.vector3(&format!("T_{i:02}"))?,
                rect_size: file.fixed::<2>(&format!("S_rect_{i:02}"))?,
                rect_rotation: file.matrix3(&format!("R_rect_{i:02}"))?,
                rect_projection: file.matrix3x4(&format!("P_rect_{i:02}"))?,
            })
        };
        Ok(Self {
            cameras: [camera(0)?, camera(1)?, camera(2)?, camera(3)?],
        })
    }

    /// `R_rect_00` as a 4x4: from unrectified to rectified camera-0 coordinates.
    pub fn rect0_from_cam0(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&self.cameras[0].rect_rotation);
        m
    }

    /// One camera; panics on an index above 3 (a programming error, not input).
    pub fn camera(&self, index: usize) -> &CameraCalib {
        assert!(index < 4, "KITTI has cameras 0..=3, asked for {index}");
        &self.cameras[index]
    }
}

/// A rigid transform stored as `R: ...` and `T: ...` (`calib_velo_to_cam.txt`,
/// `calib_imu_to_velo.txt`).
#[derive(Debug, Clone, PartialEq)]
pub struct RigidCalib {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl RigidCalib {
    /// Reads the `R` and `T` keys of `path`.
    pub fn from_file(path: &Path) -> Result<Self> {
        Self::from_calib(&CalibFile::read(path)?)
    }

    /// Interprets a parsed file.
    pub fn from_calib(file: &CalibFile) -> Result<Self> {
        Ok(Self {
            rotation: file.matrix3("R")?,
            translation: file.vector3("T")?,
        })
    }

    /// `[R | T; 0 0 0 1]`.
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
}

/// `calib_velo_to_cam.txt`: velodyne to unrectified camera 0.
#[derive(Debug, Clone, PartialEq)]
pub struct VeloToCam(pub RigidCalib);

impl VeloToCam {
    pub fn from_file(path: &Path) -> Result<Self> {
        RigidCalib::from_file(path).map(Self)
    }

    /// `[R | T]`: velodyne coordinates into the unrectified camera-0 frame.
    pub fn cam0_from_velo(&self) -> Matrix4<f64> {
        self.0.to_matrix()
    }
}

/// `calib_imu_to_velo.txt`: IMU to velodyne.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuToVelo(pub RigidCalib);

impl ImuToVelo {
    pub fn from_file(path: &Path) -> Result<Self> {
        RigidCalib::from_file(path).map(Self)
    }

    /// `[R | T]`: IMU coordinates into the velodyne frame.
    pub fn velo_from_imu(&self) -> Matrix4<f64> {
        self.0.to_matrix()
    }
}

/// All three calibration files of one recording date.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub cam_to_cam: CamToCam,
    pub velo_to_cam: VeloToCam,
    /// Absent in some copies of KITTI (e.g. the sample in `shared/`): only oxts poses need it.
    pub imu_to_velo: Option<ImuToVelo>,
}

impl Calibration {
    /// Reads the calibration of a date folder (`.../2011_09_26/`).
    pub fn from_date_dir(dir: &Path) -> Result<Self> {
        let imu = dir.join("calib_imu_to_velo.txt");
        Ok(Self {
            cam_to_cam: CamToCam::from_file(&dir.join("calib_cam_to_cam.txt"))?,
            velo_to_cam: VeloToCam::from_file(&dir.join("calib_velo_to_cam.txt"))?,
            imu_to_velo: if imu.exists() {
                Some(ImuToVelo::from_file(&imu)?)
            } else {
                None
            },
        })
    }

    /// Velodyne into the rectified frame of `camera` (0..=3), in metres:
    /// `T_rect_cam · R_rect_00 · [R|T]` (pykitti `T_camN_velo`).
    pub fn rect_cam_from_velo(&self, camera: usize) -> Matrix4<f64> {
        self.cam_to_cam.camera(camera).rect_from_rect0()
            * self.cam_to_cam.rect0_from_cam0()
            * self.velo_to_cam.cam0_from_velo()
    }

    /// Velodyne to the pixels of `camera`: `P_rect_0N · R_rect_00 · [R|T]`, the matrix of the
    /// published ground-truth protocol (monodepth2 `generate_depth_map`).
    pub fn image_from_velo(&self, camera: usize) -> Matrix3x4<f64> {
        self.cam_to_cam.camera(camera).rect_projection
            * self.cam_to_cam.rect0_from_cam0()
            * self.velo_to_cam.cam0_from_velo()
    }
}
