//! One module per subcommand: flags, then glue.

pub mod check;
pub mod demo;
pub mod eval;
pub mod eval_make3d;
pub mod eval_pose;
pub mod export;
pub mod export_gt;
pub mod frames;
pub mod odometry;
pub mod predict;
pub mod prepare;
pub mod synth;
pub mod train;
