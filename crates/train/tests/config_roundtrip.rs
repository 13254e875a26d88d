//! Property test: a `TrainConfig` written as JSON (`config.json` beside the weights) reads
//! back as the same config.

use monoba_train::TrainConfig;
use proptest::prelude::*;

/// A preset with some settings of every part changed through `--set` paths.
fn config() -> impl Strategy<Value = TrainConfig> {
    (
        0usize..3,
        1usize..=256,
        any::<u64>(),
        (1e-7f64..1.0, 1e-8f64..1.0),
        (any::<bool>(), any::<bool>(), any::<bool>()),
        (0.0f64..1.0, 0.0f64..0.1, 1usize..10_000),
    )
        .prop_map(
            |(preset, batch, seed, (lr, decayed), (clip, sr, mask), (alpha, beta, every))| {
                let mut c = match preset {
                    0 => TrainConfig::paper_128x416(),
                    1 => TrainConfig::paper_192x640(),
                    _ => TrainConfig::cpu_demo(),
                };
                c.batch_size = batch;
                c.seed = seed;
                for (path, value) in [
                    ("schedule.learning_rate", lr.to_string()),
                    ("schedule.decayed_learning_rate", decayed.to_string()),
                    ("objective.clip_loss", clip.to_string()),
                    ("model.depth_net.super_resolution", sr.to_string()),
                    ("objective.extensions.auto_mask", mask.to_string()),
                    ("objective.depth_consistency_weight", alpha.to_string()),
                    ("objective.smoothness_weight", beta.to_string()),
                    ("checkpoints.every_steps", every.to_string()),
                ] {
                    c.set(path, &value).expect("a setting of the config tree");
                }
                c
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn config_json_reads_back_as_written(c in config()) {
        let text = c.to_json();
        let back = TrainConfig::from_json(&text).unwrap();
        prop_assert!(c.differences(&back).is_empty(), "{:?}", c.differences(&back));
        prop_assert_eq!(back.to_json(), text);
    }
}
