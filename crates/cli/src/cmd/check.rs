use std::path::PathBuf;

use anyhow::{bail, Result};

#[derive(clap::Args)]
pub struct Args {
    /// KITTI raw root (or a `monoba synth` output).
    dir: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let report = monoba_data::check::check_kitti_tree(&args.dir)?;
    for n in &report.notes {
        println!("note: {n}");
    }
    for p in &report.problems {
        println!("problem: {p}");
    }
    println!(
        "{}: {} dates, {} drives, {} frames; {} problems",
        args.dir.display(),
        report.dates,
        report.drives,
        report.frames,
        report.problems.len()
    );
    if !report.is_ok() {
        bail!(
            "{} problems in {}",
            report.problems.len(),
            args.dir.display()
        );
    }
    Ok(())
}
