//! monoba-lab: the diagnostics behind the studies in `experiments/`, as small binaries
//! (`cargo run --release -p monoba-lab --bin NAME -- ARGS`):
//!
//! - `objective_at_truth`: the objective on the synthetic world's true depth and poses
//!   against a trained model's outputs (is the remaining error the objective's or the
//!   optimiser's?).
//! - `supervised_probe`: the depth network trained on the true depth (what the network and
//!   budget reach without the self-supervised signal).
//! - `layout_template`: the best fixed depth map of the training drives (what a model that
//!   ignores the image scores).
