//! `monoba demo`: the whole job on the built-in synthetic world, no download (or, with
//! `--kitti-raw` and `--drive`, on a real clip: `demo_clip`). Each step runs
//! the very subcommand it prints, so every line can be re-run by hand.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::FromArgMatches;
use monoba_train::log::{read, Record, ValidationRecord};

#[derive(clap::Args)]
pub struct Args {
    /// Output folder (world, ground truth, snippets, run, predictions).
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Training steps (batch 4) [default: 2600, where the validation curve on the synthetic
    /// world's test drive levels off (experiments/, the demo's learning curve); on a real clip,
    /// the own-clip preset's epochs].
    #[arg(long)]
    steps: Option<usize>,
    /// A time limit on training, in minutes, whichever of it and --steps comes first. Without
    /// it the steps alone decide, so the result does not depend on the machine's speed (the
    /// run prints its expected length after its first steps).
    #[arg(long)]
    minutes: Option<f64>,
    /// Training input width and height [default: the preset's: cpu-demo's 104x32 on the
    /// built-in world, own-clip's on a real clip].
    #[arg(long)]
    width: Option<usize>,
    #[arg(long)]
    height: Option<usize>,
    /// Seed of the world and of training.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Keep a synthetic world already generated in --out (same seed) instead of regenerating it.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    reuse_world: bool,
    /// A real KITTI raw root you downloaded (`<date>/<drive>/image_02/data`, the date's
    /// calibration): with --drive, the job runs on that clip instead of the synthetic world,
    /// trained on its own frames and scored on those with a velodyne scan.
    #[arg(long, requires = "drive")]
    kitti_raw: Option<PathBuf>,
    /// The drive of --kitti-raw, e.g. `2011_09_26_drive_0013_sync`.
    #[arg(long, requires = "kitti_raw")]
    drive: Option<String>,
    /// With --kitti-raw: score only the drive's frames in this split list (e.g. the Eigen
    /// split's test files) instead of every frame with a velodyne scan.
    #[arg(long, requires = "kitti_raw")]
    split: Option<PathBuf>,
}

/// The synthetic demo's steps: where the validation curve on the world's test drive levels off
/// (experiments/2026-12-15-demo-2600-steps.md).
const SYNTHETIC_STEPS: usize = 2600;

/// `preset` at the demo's input size (`(width, height)`, the preset's own where not given) and
/// budget, checked before the minutes of the long steps.
pub(super) fn planned(
    preset: monoba_train::TrainConfig,
    (width, height): (Option<usize>, Option<usize>),
    steps: Option<usize>,
    minutes: Option<f64>,
) -> Result<monoba_train::TrainConfig> {
    let mut c = preset;
    let input = &c.model.input;
    let (w, h) = (width.unwrap_or(input.width), height.unwrap_or(input.height));
    c.model = c.model.at_size(h, w);
    c.budget.max_steps = steps;
    c.budget.max_minutes = minutes;
    c.validate()
        .context("demo: bad --steps, --minutes, --width or --height")?;
    Ok(c)
}

/// Removes the demo's previous run in `run_dir`: the run folder is the demo's own, a fresh run
/// each time.
pub(super) fn clear_run(run_dir: &Path) -> Result<()> {
    if run_dir.join("config.json").is_file() {
        std::fs::remove_dir_all(run_dir)
            .with_context(|| format!("clearing the previous demo run {}", run_dir.display()))?;
    }
    Ok(())
}

/// The train flags of the time limit: `--minutes`, or without it the preset's own limit
/// lifted, so that the steps decide.
pub(super) fn time_limit(minutes: Option<f64>) -> [String; 2] {
    match minutes {
        Some(m) => ["--max-minutes".to_string(), m.to_string()],
        None => ["--set".to_string(), "budget.max_minutes=null".to_string()],
    }
}

/// Parses `argv` as the flags of one subcommand.
pub(super) fn parse<A: clap::Args + FromArgMatches>(
    name: &'static str,
    argv: &[String],
) -> Result<A> {
    let cmd = A::augment_args(clap::Command::new(name).no_binary_name(true));
    let matches = cmd
        .try_get_matches_from(argv)
        .with_context(|| format!("demo: bad flags for `{name}`"))?;
    Ok(A::from_arg_matches(&matches)?)
}

pub(super) fn step<A: clap::Args + FromArgMatches>(
    title: &str,
    name: &'static str,
    argv: Vec<String>,
    run: impl FnOnce(A) -> Result<()>,
) -> Result<()> {
    println!("\n== {title}\n$ monoba {name} {}", argv.join(" "));
    let t0 = Instant::now();
    run(parse::<A>(name, &argv)?).with_context(|| format!("demo step `monoba {name}`"))?;
    println!("({:.1} s)", t0.elapsed().as_secs_f64());
    Ok(())
}

pub(super) fn s(p: &Path) -> String {
    p.display().to_string()
}

pub(super) fn argv(parts: &[&str]) -> Vec<String> {
    parts.iter().map(|p| p.to_string()).collect()
}

/// Whether a `monoba synth` marker file records seed `seed`: its `seed: N,` line (or, in a
/// JSON marker, `"seed": N,`), whole, so that seed 1 does not match a world of seed 10.
fn marker_has_seed(marker: &str, seed: u64) -> bool {
    let (debug, json) = (format!("seed: {seed},"), format!("\"seed\": {seed},"));
    marker
        .lines()
        .any(|l| l.trim() == debug || l.trim() == json)
}

pub(super) fn metrics_row(label: &str, v: &ValidationRecord) -> String {
    match &v.metrics {
        Some(m) => format!(
            "| {label:<22} | {:>6} | {:.4} | {:.4} | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} |",
            v.step, m.abs_rel, m.sq_rel, m.rmse, m.rmse_log, m.a1, m.a2, m.a3
        ),
        None => format!("| {label:<22} | {:>6} | (no ground truth) |", v.step),
    }
}

pub fn run(args: Args) -> Result<()> {
    if let (Some(root), Some(drive)) = (&args.kitti_raw, &args.drive) {
        return super::demo_clip::run(super::demo_clip::ClipRun {
            root,
            drive,
            out: &args.out,
            steps: args.steps,
            minutes: args.minutes,
            width: args.width,
            height: args.height,
            seed: args.seed,
            split: args.split.as_deref(),
        });
    }
    // The training flags are checked before the minutes of synthesis and preparation.
    let steps = args.steps.unwrap_or(SYNTHETIC_STEPS);
    let planned = planned(
        monoba_train::TrainConfig::cpu_demo(),
        (args.width, args.height),
        Some(steps),
        args.minutes,
    )?;
    let (width, height) = (planned.model.input.width, planned.model.input.height);
    let start = Instant::now();
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let world = out.join("synth");
    let gt = out.join("test_gt.npz");
    let prepared = out.join("prepared");
    let run_dir = out.join("run");
    let predictions = out.join("predictions");
    let split = world.join("splits/test_files.txt");
    let seed = args.seed.to_string();

    let marker = world.join(monoba_synth::MARKER_FILE);
    let same_seed = std::fs::read_to_string(&marker)
        .map(|t| marker_has_seed(&t, args.seed))
        .unwrap_or(false);
    if args.reuse_world && same_seed {
        println!("== 1. synthetic world: reusing {}", world.display());
    } else {
        step::<super::synth::Args>(
            "1. synthetic street world (KITTI raw layout, exact depth and pose truth)",
            "synth",
            argv(&["--out", &s(&world), "--seed", &seed, "--force"]),
            super::synth::run,
        )?;
    }
    step::<super::export_gt::Args>(
        "2. Eigen-protocol ground truth of its test drive, from its velodyne scans",
        "export-gt",
        argv(&[
            "--kitti-raw",
            &s(&world),
            "--split",
            &s(&split),
            "--out",
            &s(&gt),
        ]),
        super::export_gt::run,
    )?;
    let (w, h) = (width.to_string(), height.to_string());
    step::<super::prepare::Args>(
        "3. training snippets (test drive excluded)",
        "prepare",
        argv(&[
            "--kitti-raw",
            &s(&world),
            "--out",
            &s(&prepared),
            "--width",
            &w,
            "--height",
            &h,
            "--force",
        ]),
        super::prepare::run,
    )?;
    clear_run(&run_dir)?;
    let time_limit = time_limit(args.minutes);
    let steps = steps.to_string();
    step::<super::train::Args>(
        "4. training (cpu-demo preset: the paper's objective with auto-masking, a forward start and α = 0.1, narrow network with resize-convolutions)",
        "train",
        argv(&[
            "--data",
            &s(&prepared),
            "--run",
            &s(&run_dir),
            "--preset",
            "cpu-demo",
            "--width",
            &w,
            "--height",
            &h,
            "--max-steps",
            &steps,
            &time_limit[0],
            &time_limit[1],
            "--seed",
            &seed,
            "--eval-kitti-raw",
            &s(&world),
            "--eval-split",
            &s(&split),
            "--eval-gt",
            &s(&gt),
        ]),
        super::train::run,
    )?;
    step::<super::predict::Args>(
        "5. depth for the test frames",
        "predict",
        argv(&[
            "--checkpoint",
            &s(&run_dir),
            "--split",
            &s(&split),
            "--kitti-raw",
            &s(&world),
            "--out",
            &s(&predictions),
            "--npy",
            "false",
        ]),
        super::predict::run,
    )?;
    step::<super::eval::Args>(
        "6. Eigen-protocol evaluation of the test frames",
        "eval",
        argv(&[
            "--gt",
            &s(&gt),
            "--pred",
            &s(&predictions.join("disparities.npy")),
        ]),
        super::eval::run,
    )?;
    // One frame as a coloured point cloud, with the camera's rectified projection.
    let first = std::fs::read_to_string(&split)?;
    let entry = monoba_kitti::splits::parse_split_line(first.lines().next().unwrap_or(""))
        .map_err(|e| anyhow::anyhow!("{}: {e}", split.display()))?;
    let drive = entry.drive_in(&world);
    let cam =
        monoba_kitti::calib::CamToCam::from_file(&drive.date_dir().join("calib_cam_to_cam.txt"))?;
    let k_path = out.join("cam02_projection.txt");
    std::fs::write(&k_path, cam.camera(2).rect_projection_line())?;
    let image = drive.image(2, entry.frame)?;
    step::<super::predict::Args>(
        "7. one frame as colour-mapped depth, .npy and a PLY point cloud",
        "predict",
        argv(&[
            "--checkpoint",
            &s(&run_dir),
            "--input",
            &s(&image),
            "--out",
            &s(&predictions.join("cloud")),
            "--ply",
            "--intrinsics",
            &s(&k_path),
            "--stack",
            "false",
        ]),
        super::predict::run,
    )?;

    let records = read(&run_dir.join(monoba_train::log::LOG_FILE))?;
    let vals: Vec<&ValidationRecord> = records
        .iter()
        .filter_map(|r| match r {
            Record::Validation(v) => Some(v),
            _ => None,
        })
        .collect();
    println!(
        "\n== result: Eigen protocol on the synthetic test drive ({} frames)",
        vals.last().map_or(0, |v| v.images)
    );
    println!("| model                  |  step  | abs_rel | sq_rel | rmse  | rmse_log |  a1    |  a2    |  a3    |");
    println!("|------------------------|--------|---------|--------|-------|----------|--------|--------|--------|");
    if let (Some(first), Some(last)) = (vals.first(), vals.last()) {
        println!("{}", metrics_row("untrained", first));
        println!("{}", metrics_row("trained", last));
        if let (Some(a), Some(b)) = (&first.metrics, &last.metrics) {
            println!(
                "abs_rel {:.4} -> {:.4}: {:.2} of the untrained value",
                a.abs_rel,
                b.abs_rel,
                b.abs_rel / a.abs_rel
            );
        }
    }
    println!(
        "\nrun folder {} (log.jsonl, curves.png, samples/, checkpoints/); predictions in {}; \
         demo took {:.1} min",
        run_dir.display(),
        predictions.display(),
        start.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::marker_has_seed;

    #[test]
    fn a_marker_matches_its_own_seed_only() {
        let marker = "monoba-synth 0.1.0\nSynthConfig {\n    seed: 10,\n    drives: 4,\n}\n";
        assert!(marker_has_seed(marker, 10));
        assert!(!marker_has_seed(marker, 1));
        assert!(!marker_has_seed(marker, 0));
        assert!(!marker_has_seed("not a marker", 10));
        assert!(marker_has_seed("{\n  \"seed\": 3,\n}", 3));
    }
}
