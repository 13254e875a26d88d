//! `monoba`: unsupervised monocular depth and ego-motion, from data preparation to evaluation.
//!
//! A thin layer over the libraries: each subcommand module turns flags into library options,
//! calls the library, and prints. Errors carry context (anyhow) and exit with status 1; usage
//! errors exit with 2 (clap).

mod cmd;
mod device;
mod progress;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "monoba",
    version,
    about = "Unsupervised monocular depth and ego-motion (Zhou et al. 2018), in Rust"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The whole job on the built-in synthetic world: synth, ground truth, prepare, train,
    /// predict, evaluate (the training budget is --steps; --minutes adds a time limit); or, with
    /// --kitti-raw and --drive, on a real KITTI raw drive, trained on its own frames.
    Demo(cmd::demo::Args),
    /// Generate the built-in synthetic street world in KITTI raw layout (exact depth and pose truth).
    Synth(cmd::synth::Args),
    /// Check a KITTI raw tree: every missing frame, calibration file or scan, before long work.
    Check(cmd::check::Args),
    /// Prepare training snippets from KITTI raw, the synthetic world or a folder of frames.
    Prepare(cmd::prepare::Args),
    /// Project velodyne scans (or read benchmark PNGs) into ground-truth depth for a split.
    ExportGt(cmd::export_gt::Args),
    /// Evaluate depth predictions on the KITTI Eigen split protocol.
    Eval(cmd::eval::Args),
    /// Evaluate depth predictions on Make3D (the protocol of monodepth2 issue #89).
    EvalMake3d(cmd::eval_make3d::Args),
    /// Evaluate poses: SfMLearner's 5-frame snippet ATE or monodepth2's chained tracks.
    EvalPose(cmd::eval_pose::Args),
    /// Train depth and pose networks on prepared snippets (progress, log, curves, checkpoints).
    Train(Box<cmd::train::Args>),
    /// Depth for images, a folder or a split: colour-mapped PNG, .npy, PLY point clouds.
    Predict(cmd::predict::Args),
    /// Camera trajectory of a video, a folder of frames or a split: the pose network's motions
    /// chained, written in KITTI odometry, TUM and SfMLearner snippet formats.
    Odometry(cmd::odometry::Args),
    /// The trained depth and pose networks as ONNX models (opset 13).
    Export(cmd::export::Args),
}

/// Rust ignores SIGPIPE, so printing into a closed pipe (`monoba eval-pose … | head -1`)
/// panics; the default action ends the process quietly, as it ends any Unix tool.
fn quiet_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: resetting a signal's disposition to its default, before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() {
    // A negative value is read as a value (`--learning-rate -1`), to be refused by its meaning
    // as `--learning-rate=-1` is, not as an unknown flag.
    let command = Cli::command().mut_subcommands(|c| c.allow_negative_numbers(true));
    let cli = Cli::from_arg_matches(&command.get_matches()).unwrap_or_else(|e| e.exit());
    // The commands that pipe frames into ffmpeg keep SIGPIPE ignored: an encoder that stops
    // reading (a full disk) is then an error that quotes it, not a silent death by signal.
    if !matches!(cli.command, Command::Predict(_) | Command::Demo(_)) {
        quiet_on_closed_pipe();
    }
    monoba_core::kernels::memory::keep_freed_memory();
    let result = match cli.command {
        Command::Synth(a) => cmd::synth::run(a),
        Command::Check(a) => cmd::check::run(a),
        Command::Prepare(a) => cmd::prepare::run(a),
        Command::ExportGt(a) => cmd::export_gt::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::EvalMake3d(a) => cmd::eval_make3d::run(a),
        Command::EvalPose(a) => cmd::eval_pose::run(a),
        Command::Train(a) => cmd::train::run(*a),
        Command::Predict(a) => cmd::predict::run(a),
        Command::Odometry(a) => cmd::odometry::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::Demo(a) => cmd::demo::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {}", message(&e));
        std::process::exit(1);
    }
}

/// The error and its causes joined by ": ", each cause left out when the text before it
/// already says it (the libraries' errors quote their source, e.g. the OS error, in their own
/// message, and anyhow's chain would repeat it).
fn message(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::message;

    #[test]
    fn an_os_error_quoted_by_its_wrapper_is_printed_once() {
        let os = std::io::Error::from_raw_os_error(2);
        let os_text = os.to_string();
        let wrapped = monoba_data::DataError::Io {
            action: "read",
            path: "frames/0001.png".into(),
            source: os,
        };
        let e = anyhow::Error::new(wrapped).context("preparing frames");
        let text = message(&e);
        assert_eq!(text.matches(&os_text).count(), 1, "{text}");
        assert!(
            text.starts_with("preparing frames: cannot read frames/0001.png"),
            "{text}"
        );
        // A cause the message does not quote is kept.
        let plain = anyhow::anyhow!("disk full").context("writing gt.npz");
        assert_eq!(message(&plain), "writing gt.npz: disk full");
    }
}
