//! Generation speed at the default 416x128 and at KITTI's 1242x375.
//!
//! `cargo run --release -p monoba-synth --example synth_speed [KITTI_FRAMES] [KEEP_DIR]`
//!
//! Generates the full default dataset (`SynthConfig::default()`: 4 drives x
//! 60 frames at 416x128, lidar and moving cars on), then KITTI_FRAMES
//! (default 20, in 2 drives) at 1242x375 (`SynthConfig::kitti_size()`), and
//! prints frames/s for each. With KEEP_DIR the outputs are kept under it.

use monoba_synth::{generate, SynthConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let kitti_frames: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(20);
    let keep = args.next().map(std::path::PathBuf::from);
    let tmp = tempfile::tempdir()?;
    let root = keep.unwrap_or_else(|| tmp.path().to_path_buf());
    println!("rayon threads: {}", rayon::current_num_threads());
    let kitti = SynthConfig {
        drives: 2,
        frames_per_drive: kitti_frames.div_ceil(2).max(3),
        ..SynthConfig::kitti_size()
    };
    for (name, cfg) in [("416x128", SynthConfig::default()), ("1242x375", kitti)] {
        let cfg = SynthConfig { force: true, ..cfg };
        let cpu0 = cpu_seconds();
        let summary = generate(&cfg, &root.join(name))?;
        let cpu = cpu_seconds().zip(cpu0).map(|(a, b)| a - b);
        println!("{name}: {summary}");
        match cpu {
            Some(c) => println!(
                "{name}: {:.2} frames/s wall, {:.3} CPU-s per frame",
                summary.frames_per_second(),
                c / summary.frames as f64
            ),
            None => println!("{name}: {:.2} frames/s wall", summary.frames_per_second()),
        }
    }
    Ok(())
}

/// User + system CPU seconds of this process (Linux `/proc/self/stat`,
/// fields 14 and 15, in clock ticks of 1/100 s).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}
