use std::path::PathBuf;

use anyhow::Result;
use monoba_synth::{SynthConfig, KITTI_LIDAR_AZIMUTH_STEP_DEG};

#[derive(clap::Args)]
pub struct Args {
    /// Output folder (KITTI raw layout, truth and splits beside it).
    #[arg(long)]
    out: PathBuf,
    /// Scene and noise seed: the same seed gives byte-identical files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = monoba_synth::DEFAULT_DRIVES)]
    drives: usize,
    /// Frames per drive (10 Hz, about 1 m apart).
    #[arg(long, default_value_t = monoba_synth::DEFAULT_FRAMES_PER_DRIVE)]
    frames: usize,
    #[arg(long, default_value_t = monoba_synth::DEFAULT_WIDTH)]
    width: u32,
    #[arg(long, default_value_t = monoba_synth::DEFAULT_HEIGHT)]
    height: u32,
    /// KITTI's full size, 1242x375, with the HDL-64E's 0.2° azimuth step.
    #[arg(long, conflicts_with_all = ["width", "height"])]
    kitti_size: bool,
    /// Cars that drive on their own (they break the static-scene assumption, as in KITTI).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    moving_cars: bool,
    /// Write velodyne scans.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    lidar: bool,
    /// Street layout: `city` (one lane each way between facades), `arterial` (2-3 lanes each
    /// way, trucks and vans beside the ego car, open verges, overpasses) or `mixed` (each drive
    /// one or the other).
    #[arg(long, default_value = "city")]
    style: monoba_synth::WorldStyle,
    /// Domain randomisation per drive: surface colours, road tone, sun and lighting, camera
    /// height.
    #[arg(long)]
    randomize: bool,
    /// Cast shadows from the sun (buildings, vehicles, trees and lamps shade what lies
    /// behind them).
    #[arg(long)]
    shadows: bool,
    /// Share of the drives in congested traffic (0 to 1): a queue a few metres ahead in the
    /// ego lane and, on arterial roads, nearly gapless queues in the other lanes.
    #[arg(long, default_value_t = 0.0)]
    congestion: f64,
    /// The camera's exposure: linear pixel values are scaled by it before clipping (above 1 the
    /// sky and bright surfaces saturate, as in KITTI's frames).
    #[arg(long, default_value_t = 1.0)]
    exposure: f64,
    /// Paint vehicles in the shares of real cars' colours (four in five white, grey, black or
    /// silver) instead of an even draw from the palette.
    #[arg(long)]
    survey_paint: bool,
    /// Replace an earlier `monoba synth` output in --out (other folders are never touched).
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args) -> Result<()> {
    let base = if args.kitti_size {
        SynthConfig::kitti_size()
    } else {
        SynthConfig {
            width: args.width,
            height: args.height,
            ..SynthConfig::default()
        }
    };
    let config = SynthConfig {
        seed: args.seed,
        drives: args.drives,
        frames_per_drive: args.frames,
        moving_cars: args.moving_cars,
        lidar: args.lidar,
        force: args.force,
        style: args.style,
        randomize: args.randomize,
        shadows: args.shadows,
        congestion: args.congestion,
        exposure: args.exposure,
        survey_paint: args.survey_paint,
        lidar_azimuth_step_deg: if args.kitti_size {
            KITTI_LIDAR_AZIMUTH_STEP_DEG
        } else {
            base.lidar_azimuth_step_deg
        },
        ..base
    };
    config.validate()?;
    let summary = monoba_synth::generate(&config, &args.out)?;
    println!("{summary}");
    Ok(())
}
