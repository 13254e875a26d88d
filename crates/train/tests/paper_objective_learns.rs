//! The paper preset's objective learns depth: a short run of it on a small synthetic world,
//! scored against the world's lidar ground truth. A run that leaves the depth flat (as the
//! paper preset did while it normalised depth to a mean inverse depth of 1 against SfMLearner's
//! pose scale) fails here; "the loss went down" is not the check.

mod common;

use burn::tensor::Device;
use monoba_data::prepare::{prepare, PrepareConfig};
use monoba_data::sources::kitti_sequences;
use monoba_eval::depth::{evaluate, DepthEvalOptions};
use monoba_kitti::gt_depth::DepthMap;
use monoba_synth::SynthConfig;
use monoba_train::infer::DepthPredictor;
use monoba_train::trainer::{Run, Silent};
use monoba_train::validation::EvalSet;
use monoba_train::TrainConfig;

/// Steps of the check: enough for the paper's objective to leave a constant depth behind at
/// this size (see experiments/2026-12-24-paper-preset-learning.md).
const STEPS: usize = 300;

/// Mean over images of the standard deviation of log depth: 0 for a constant depth.
fn spread(maps: &[DepthMap]) -> f64 {
    let per_image: Vec<f64> = maps
        .iter()
        .map(|m| {
            let logs: Vec<f64> = m.data.iter().map(|d| -(*d as f64).ln()).collect();
            let mean = logs.iter().sum::<f64>() / logs.len() as f64;
            (logs.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / logs.len() as f64).sqrt()
        })
        .collect();
    per_image.iter().sum::<f64>() / per_image.len() as f64
}

#[test]
fn the_paper_objective_learns_depth_beyond_a_constant() {
    let tmp = tempfile::tempdir().unwrap();
    let world = tmp.path().join("world");
    // Three short drives at twice the input size (the demo world's streets, lidar at 1°).
    let synth = SynthConfig {
        drives: 3,
        frames_per_drive: 24,
        width: 208,
        height: 64,
        lidar_azimuth_step_deg: 1.0,
        ..SynthConfig::default()
    };
    monoba_synth::generate(&synth, &world).unwrap();
    let gt = tmp.path().join("gt.npz");
    let split = common::export_test_gt(&world, &gt);
    let prepared = tmp.path().join("prepared");
    let prep = PrepareConfig {
        width: 104,
        height: 32,
        excluded_drives: split.entries.iter().map(|e| e.drive.clone()).collect(),
        val_percent: 10,
        ..Default::default()
    };
    prepare(&kitti_sequences(&world).unwrap(), &prep, &prepared, &|| {}).unwrap();

    // The paper preset's objective, pose network and normalisation, on the CPU demo's input
    // size and narrow network, at the CPU demo's learning rate (the paper's 1e-4 needs
    // thousands of steps at this size).
    let mut config = TrainConfig::paper_128x416();
    config.model = config.model.at_size(32, 104).narrowed(4, 4);
    config.schedule.learning_rate = 1e-3;
    config.budget.max_steps = Some(STEPS);
    config.validation.every_steps = STEPS;
    config.validation.snippets = 4;
    config.checkpoints.every_steps = STEPS;
    let paper = TrainConfig::paper_128x416();
    assert_eq!(
        serde_json::to_value(&config.objective).unwrap(),
        serde_json::to_value(&paper.objective).unwrap()
    );
    let (pose, paper_pose) = (&config.model.pose_net, &paper.model.pose_net);
    assert_eq!(pose.output_scale, paper_pose.output_scale);
    assert_eq!(
        pose.initial_forward_translation,
        paper_pose.initial_forward_translation
    );

    let eval = EvalSet::open(&world, &world.join("splits/test_files.txt"), &gt).unwrap();
    let device = Device::flex().autodiff();
    let run = Run::new(
        &config,
        &prepared,
        &tmp.path().join("run"),
        Some(&eval),
        &device,
    )
    .unwrap()
    .train(&mut Silent)
    .unwrap();
    assert_eq!(run.steps, STEPS);

    let checkpoint =
        monoba_train::checkpoint::Checkpoint::resolve(&tmp.path().join("run"), false).unwrap();
    let model = checkpoint.prediction_model(&Device::flex()).unwrap();
    let predictor = DepthPredictor::new(&model.depth, checkpoint.config.model.clone());
    let pred: Vec<DepthMap> = predictor
        .inverse_depth(&eval.images, 8)
        .into_iter()
        .map(|m| m.into_grid())
        .collect();
    let options = DepthEvalOptions::default();
    let trained = evaluate(&eval.gt, &pred, &options).unwrap().mean.abs_rel;
    let constant: Vec<DepthMap> = pred
        .iter()
        .map(|m| DepthMap {
            height: m.height,
            width: m.width,
            data: vec![1.0; m.data.len()],
        })
        .collect();
    let flat = evaluate(&eval.gt, &constant, &options)
        .unwrap()
        .mean
        .abs_rel;
    let s = spread(&pred);
    println!("abs_rel {trained:.4} (a constant depth: {flat:.4}), spread of log depth {s:.3}");
    assert!(
        trained < 0.8 * flat,
        "after {STEPS} steps abs_rel {trained:.4} is not 20 % below a constant depth's {flat:.4}"
    );
    assert!(
        s > 0.1,
        "the depth stays nearly flat: spread of log depth {s:.3}"
    );
}
