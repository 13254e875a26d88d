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
//! - `paper_probe`: a preset trained from scratch with each objective term's depth gradient,
//!   the depth's spread and the poses measured on the way (where a run loses its depth).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use monoba_train::validation::EvalSet;

/// The arguments the training probes share: `PREPARED TRUTH STEPS EVAL_ROOT EVAL_SPLIT
/// EVAL_GT`, then any others in `rest`.
pub struct ProbeArgs {
    /// A `monoba prepare` folder of a `monoba synth` world.
    pub prepared: PathBuf,
    /// The world's `truth/` folder.
    pub truth: PathBuf,
    /// Training steps.
    pub steps: usize,
    /// The evaluation split (`monoba train`'s `--eval-*` arguments).
    pub eval: EvalSet,
    /// The arguments after the first six.
    pub rest: Vec<String>,
}

/// Reads [`ProbeArgs`] from the command line; `usage` is the error when any is missing.
pub fn probe_args(usage: &str) -> Result<ProbeArgs> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 6 {
        bail!("usage: {usage}");
    }
    let steps = args[2]
        .parse()
        .with_context(|| format!("STEPS `{}` is not a number of steps", args[2]))?;
    let eval = EvalSet::open(
        &PathBuf::from(&args[3]),
        &PathBuf::from(&args[4]),
        &PathBuf::from(&args[5]),
    )?;
    Ok(ProbeArgs {
        prepared: PathBuf::from(&args[0]),
        truth: PathBuf::from(&args[1]),
        steps,
        eval,
        rest: args[6..].to_vec(),
    })
}
