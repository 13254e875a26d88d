//! The depth and pose networks trained together.

use burn::module::Module;

use crate::config::ModelConfig;
use crate::nets::{DispNet, PoseNet};

/// Depth and pose networks trained together.
#[derive(Module, Debug)]
pub struct MonobaModel {
    /// Depth network.
    pub depth: DispNet,
    /// Pose network.
    pub pose: PoseNet,
}

impl MonobaModel {
    /// Builds both networks from `config`.
    pub fn new(config: &ModelConfig, device: &burn::tensor::Device) -> Self {
        Self {
            depth: config.depth_net.init(device),
            pose: config.pose_net.init(device),
        }
    }
}
