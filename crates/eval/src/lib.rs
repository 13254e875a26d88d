//! The published evaluation protocols, reproduced exactly so numbers are comparable with papers.
//!
//! - [`depth`]: KITTI Eigen split (monodepth2 `evaluate_depth.py`): Garg crop, 1e-3 < d < 80 m,
//!   per-image median scaling, the seven standard metrics.
//! - [`make3d`]: Make3D (monodepth2 issue #89): 2:1 central crop, GT rows 17:38, < 70 m, log10.
//! - [`pose`]: SfMLearner's 5-frame snippet ATE and monodepth2's chained-track variant.
//! - [`arrays`]: `.npy` / `.npz` predictions and ground truth, as numpy writes and reads them.
//! - [`resize`]: OpenCV-compatible bilinear and nearest resizing.
//! - [`map`]: a map whose type says whether it holds depth or inverse depth.

pub mod arrays;
pub mod depth;
pub mod error;
pub mod ground;
pub mod make3d;
pub mod map;
pub mod pose;
pub mod resize;
pub mod speed_scale;

pub use error::EvalError;
pub use monoba_kitti::gt_depth::DepthMap;

/// Result type of this crate.
pub type Result<T, E = EvalError> = std::result::Result<T, E>;
