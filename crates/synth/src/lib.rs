//! A built-in synthetic street world in the KITTI raw layout.
//!
//! [`generate`] writes a deterministic (by seed) set of drives through a
//! procedurally laid-out street (asphalt with lane markings, kerbs and
//! sidewalks, building facades with windows, parked and moving cars, street
//! lamps, trees, sky), exactly in the KITTI raw directory layout, with dense
//! ground truth beside it:
//!
//! ```text
//! DIR/2011_09_26/calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt
//! DIR/2011_09_26/2011_09_26_drive_XXXX_sync/
//!     image_02/{timestamps.txt, data/0000000000.png ...}   RGB8, camera 2 (left colour)
//!     image_03/{timestamps.txt, data/...}                  camera 3, 0.54 m to the right
//!     velodyne_points/{timestamps*.txt, data/0000000000.bin}  f32 LE x y z reflectance
//!     oxts/{timestamps.txt, dataformat.txt, data/0000000000.txt}  30 values per line
//! DIR/truth/2011_09_26_drive_XXXX_sync/
//!     depth/0000000000.npy     float32 [H, W], camera-2 z in metres, 0 = sky
//!     moving/0000000000.png    8-bit, 255 where an independently moving car is seen
//!     poses_cam2.txt           KITTI odometry format, camera-2-to-world, frame 0 = I
//! DIR/splits/{train,val,test}_files.txt   monodepth2 grammar
//! DIR/monoba-synth.txt       marker: the generator version and the config
//! ```
//!
//! # Geometry
//!
//! Calibration is KITTI's 2011_09_26 rig (R_rect_00, velodyne→camera,
//! IMU→velodyne) with the intrinsics scaled to the image size. Images are
//! rendered in the camera-2 rectified frame, placed by the KITTI chain
//! `translate(P_rect_02[0,3]/fx, 0, 0) ∘ R_rect_00 ∘ [R|T]_velo_to_cam`, so a
//! velodyne point `X` projects to camera-2 pixels by
//! `P_rect_02 · R_rect_00 · [R|T]_velo_to_cam · X` exactly as in the devkit.
//! Every number used for rendering is first rounded to what the text files
//! print.
//!
//! # Pixel convention
//!
//! Convention: the pixel with 0-based column index `c` and row index `r` is
//! rendered through P_rect coordinates `(u, v) = (c + 1, r + 1)` (see
//! [`render::PIXEL_CENTRE`]). This is the convention implied by the KITTI /
//! monodepth2 ground-truth protocol, which stores a lidar point at index
//! `round(u) - 1`: index `c` collects `u ∈ [c + 0.5, c + 1.5)`, centred on
//! `c + 1`. A test (`tests/lidar_agrees_with_truth.rs`) pins it: the
//! protocol's lidar depth agrees with the dense truth at the same index.
//! Code that back-projects the dense depth must use the same convention:
//! pixel `(c, r)` with depth `z` is the camera-2 point
//! `z · K⁻¹ · (c + 1, r + 1, 1)`.

pub mod calib;
pub mod config;
pub mod error;
pub mod math;
pub mod noise;
pub mod npy;
pub mod render;
pub mod scene;
pub mod trajectory;

mod output;
mod summary;

pub use calib::{Rig, KITTI_HEIGHT, KITTI_WIDTH};
pub use config::{
    SynthConfig, WorldStyle, DEFAULT_BRIGHTNESS_JITTER, DEFAULT_DRIVES, DEFAULT_FRAMES_PER_DRIVE,
    DEFAULT_HEIGHT, DEFAULT_WIDTH, KITTI_LIDAR_AZIMUTH_STEP_DEG, MAX_DRIVES, MAX_FRAMES_PER_DRIVE,
    MAX_SIZE, MIN_SIZE, SMALL_LIDAR_AZIMUTH_STEP_DEG,
};
pub use error::SynthError;
pub use output::{generate, MARKER_FILE, SYNTH_DATE};
pub use summary::SynthSummary;
