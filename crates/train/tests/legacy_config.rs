//! The flat `config.json` that monoba 0.1 wrote beside every checkpoint loads as the same run
//! in the nested layout; a removed switch that was on is refused, naming it.

use std::path::PathBuf;

use monoba_train::TrainConfig;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

#[test]
fn flat_configs_of_version_0_1_load_as_the_same_presets() {
    // The cpu-demo preset of 0.1 had the transposed-convolution decoder: a field its files
    // lack takes its default, which is what those runs trained.
    // Every run of 0.1 normalised its inverse depth to a mean of 1, not the paper presets'
    // DDVO mean of 10, and loads as it trained.
    let mut cpu_demo_0_1 = TrainConfig::cpu_demo();
    cpu_demo_0_1.model.depth_net.resize_convolution = false;
    // The paper presets of 0.1 had neither auto-masking, the scale limit nor the forward start.
    let paper_0_1 = |mut c: TrainConfig| {
        c.objective.normalized_inverse_depth_mean = 1.0;
        c.objective.extensions.auto_mask = false;
        c.objective.extensions.scale_limit = None;
        c.model.pose_net.initial_forward_translation = 0.0;
        c
    };
    for (file, preset) in [
        ("config-0.1-cpu-demo.json", cpu_demo_0_1),
        (
            "config-0.1-paper.json",
            paper_0_1(TrainConfig::paper_128x416()),
        ),
        (
            "config-0.1-paper192x640.json",
            paper_0_1(TrainConfig::paper_192x640()),
        ),
    ] {
        let loaded = TrainConfig::read(&fixture(file)).unwrap();
        assert_eq!(
            loaded.differences(&preset),
            Vec::<String>::new(),
            "{file} differs from its preset"
        );
        assert_eq!(loaded.to_json(), preset.to_json(), "{file}");
    }
}

#[test]
fn a_removed_switch_that_was_on_is_refused_by_name() {
    let text = std::fs::read_to_string(fixture("config-0.1-cpu-demo.json")).unwrap();
    for (key, on) in [("he_init", "true"), ("mean_over_all_pixels", "true")] {
        let changed = text.replace(&format!("\"{key}\": false"), &format!("\"{key}\": {on}"));
        assert_ne!(changed, text, "the fixture holds {key}");
        let err = TrainConfig::from_json(&changed).unwrap_err();
        assert!(err.contains(key) && err.contains("removed"), "{err}");
    }
    let warm = text.replace("\"warmup_steps\": 0", "\"warmup_steps\": 100");
    assert_ne!(warm, text, "the fixture holds warmup_steps");
    let err = TrainConfig::from_json(&warm).unwrap_err();
    assert!(err.contains("warmup_steps"), "{err}");
    // A flat file with a key 0.1 never had is not silently read either.
    let typo = text.replace("\"keep_checkpoints\"", "\"keep_checkpoint\"");
    let err = TrainConfig::from_json(&typo).unwrap_err();
    assert!(err.contains("keep_checkpoint"), "{err}");
}

#[test]
fn a_flat_scale_limit_becomes_the_optional_extension() {
    let text = std::fs::read_to_string(fixture("config-0.1-cpu-demo.json")).unwrap();
    let on = text.replace("\"scale_limit_weight\": 0.0", "\"scale_limit_weight\": 0.5");
    assert_ne!(on, text, "the fixture holds scale_limit_weight");
    let c = TrainConfig::from_json(&on).unwrap();
    let limit = c
        .objective
        .extensions
        .scale_limit
        .expect("weight > 0 turns it on");
    assert_eq!((limit.weight, limit.limit), (0.5, 2.0));
    assert!(TrainConfig::from_json(&text)
        .unwrap()
        .objective
        .extensions
        .scale_limit
        .is_none());
}

#[test]
fn a_nested_config_written_before_the_normalised_mean_existed_keeps_a_mean_of_1() {
    // A paper-preset run saved by the previous version: its objective has no
    // normalized_inverse_depth_mean and trained at a mean of 1.
    let mut saved: serde_json::Value =
        serde_json::from_str(&TrainConfig::paper_128x416().to_json()).unwrap();
    saved["objective"]
        .as_object_mut()
        .unwrap()
        .remove("normalized_inverse_depth_mean")
        .expect("the field is saved");
    let loaded = TrainConfig::from_json(&saved.to_string()).unwrap();
    assert_eq!(loaded.objective.normalized_inverse_depth_mean, 1.0);
    assert_eq!(
        loaded.differences(&TrainConfig::paper_128x416()),
        vec!["objective.normalized_inverse_depth_mean".to_string()]
    );
    // Saved now, the field is there and comes back as written.
    let again = TrainConfig::from_json(&TrainConfig::paper_128x416().to_json()).unwrap();
    assert_eq!(again.objective.normalized_inverse_depth_mean, 10.0);
    // A partial file without an objective takes the paper's default.
    let partial = TrainConfig::from_json(r#"{"batch_size": 2}"#).unwrap();
    assert_eq!(partial.objective.normalized_inverse_depth_mean, 10.0);
}
