//! The flat `config.json` of monoba 0.1 (a flat `model` of 24 fields and 25 run fields),
//! converted to the nested [`crate::TrainConfig`] tree so that its runs still resume and its
//! checkpoints still predict. A switch that no longer exists is accepted only at its old
//! default (off), so a run is never silently trained differently from what its file says.

use serde_json::{Map, Value};

/// Where each flat `model` field of 0.1 lives now (a field may feed several places).
const MODEL_FIELDS: &[(&str, &[&str])] = &[
    ("height", &["model.input.height"]),
    ("width", &["model.input.width"]),
    ("snippet_frames", &["model.input.snippet_frames"]),
    ("super_resolution", &["model.depth_net.super_resolution"]),
    (
        "channel_divisor",
        &[
            "model.depth_net.channel_divisor",
            "model.pose_net.channel_divisor",
        ],
    ),
    (
        "min_channels",
        &[
            "model.depth_net.min_channels",
            "model.pose_net.min_channels",
        ],
    ),
    ("pose_output_scale", &["model.pose_net.output_scale"]),
    (
        "pose_initial_forward",
        &["model.pose_net.initial_forward_translation"],
    ),
    ("backward_sequence", &["objective.backward_sequence"]),
    ("depth_consistency", &["objective.depth_consistency"]),
    ("clip_loss", &["objective.clip_loss"]),
    ("clip_percentile", &["objective.clip_percentile"]),
    (
        "depth_consistency_weight",
        &["objective.depth_consistency_weight"],
    ),
    ("smoothness_weight", &["objective.smoothness_weight"]),
    ("ssim_weight", &["objective.ssim_weight"]),
    (
        "normalize_over_snippet",
        &["objective.normalize_over_snippet"],
    ),
    ("auto_mask", &["objective.extensions.auto_mask"]),
    ("learning_rate", &["schedule.learning_rate"]),
];

/// Where each flat run field of 0.1 lives now.
const RUN_FIELDS: &[(&str, &str)] = &[
    ("batch_size", "batch_size"),
    ("seed", "seed"),
    ("epochs", "budget.epochs"),
    ("max_steps", "budget.max_steps"),
    ("max_minutes", "budget.max_minutes"),
    ("decay_epoch", "schedule.decay_epoch"),
    ("decayed_learning_rate", "schedule.decayed_learning_rate"),
    ("decay_at_fraction", "schedule.decay_at_fraction"),
    ("adam_beta1", "optimizer.beta_1"),
    ("adam_beta2", "optimizer.beta_2"),
    ("adam_epsilon", "optimizer.epsilon"),
    ("augment", "augment.enabled"),
    ("contrast_min", "augment.contrast_min"),
    ("contrast_max", "augment.contrast_max"),
    ("brightness", "augment.brightness"),
    ("checkpoint_every_steps", "checkpoints.every_steps"),
    ("checkpoint_every_minutes", "checkpoints.every_minutes"),
    ("keep_checkpoints", "checkpoints.keep"),
    ("validate_every_steps", "validation.every_steps"),
    ("val_snippets", "validation.snippets"),
    ("prefetch_batches", "system.prefetch_batches"),
    ("cache_mib", "system.cache_mib"),
    ("step_threads", "system.step_threads"),
];

/// `config` (nested) with `objective.normalized_inverse_depth_mean` set to 1 where its
/// `objective` does not name it: every run written before the field existed normalised to a
/// mean inverse depth of 1, and must resume and predict as it trained. A config without an
/// `objective` at all (a hand-written partial file) takes the default.
pub fn pin_normalized_inverse_depth_mean(mut config: Value) -> Value {
    const KEY: &str = "normalized_inverse_depth_mean";
    if let Some(objective) = config.get_mut("objective").and_then(Value::as_object_mut) {
        if !objective.contains_key(KEY) {
            objective.insert(KEY.into(), 1.0.into());
        }
    }
    config
}

/// Whether `config` is a 0.1 file: its `model` holds the flat fields, or the run fields sit at
/// the top.
pub fn is_flat(config: &Value) -> bool {
    let model_flat = config
        .get("model")
        .and_then(Value::as_object)
        .is_some_and(|m| m.contains_key("height") || m.contains_key("learning_rate"));
    model_flat || config.get("epochs").is_some() || config.get("adam_beta1").is_some()
}

/// `config` in the nested layout: unchanged if already nested, converted if flat. A field
/// 0.1 did not have, or a removed switch that is on, is an error naming it.
pub fn upgrade(config: Value) -> Result<Value, String> {
    if !is_flat(&config) {
        return Ok(config);
    }
    let Value::Object(mut top) = config else {
        return Err("a config must be a JSON object".into());
    };
    let mut out = Value::Object(Map::new());
    let model = match top.remove("model") {
        Some(Value::Object(m)) => m,
        Some(other) => return Err(format!("`model` must be an object, not {other}")),
        None => Map::new(),
    };
    let mut scale_limit_weight = 0.0;
    let mut scale_limit = None;
    for (key, value) in model {
        match key.as_str() {
            "he_init" | "mean_over_all_pixels" => refuse_if_on(&format!("model.{key}"), &value)?,
            "scale_limit_weight" => scale_limit_weight = number(&key, &value)?,
            "scale_limit" => scale_limit = Some(number(&key, &value)?),
            _ => {
                let targets = MODEL_FIELDS
                    .iter()
                    .find(|(old, _)| *old == key)
                    .map(|(_, new)| *new)
                    .ok_or_else(|| format!("unknown setting `model.{key}`"))?;
                for target in targets {
                    put(&mut out, target, value.clone());
                }
            }
        }
    }
    if scale_limit_weight > 0.0 {
        let mut limit = Map::new();
        limit.insert("weight".into(), scale_limit_weight.into());
        limit.insert("limit".into(), scale_limit.unwrap_or(2.0).into());
        put(
            &mut out,
            "objective.extensions.scale_limit",
            Value::Object(limit),
        );
    }
    for (key, value) in top {
        if key == "warmup_steps" {
            if value.as_u64() != Some(0) {
                return Err(format!(
                    "`warmup_steps` = {value}: the learning-rate warm-up was removed; a run that \
                     used it cannot be continued by this version"
                ));
            }
            continue;
        }
        let target = RUN_FIELDS
            .iter()
            .find(|(old, _)| *old == key)
            .map(|(_, new)| *new)
            .ok_or_else(|| format!("unknown setting `{key}`"))?;
        put(&mut out, target, value);
    }
    Ok(out)
}

fn refuse_if_on(key: &str, value: &Value) -> Result<(), String> {
    match value {
        Value::Bool(false) => Ok(()),
        _ => Err(format!(
            "`{key}` = {value}: this switch was removed; a run that used it cannot be continued \
             by this version"
        )),
    }
}

fn number(key: &str, value: &Value) -> Result<f64, String> {
    value
        .as_f64()
        .ok_or_else(|| format!("`model.{key}` must be a number, not {value}"))
}

/// Sets `path` (dotted) in `tree`, creating the groups on the way.
fn put(tree: &mut Value, path: &str, value: Value) {
    let mut slot = tree;
    for key in path.split('.') {
        if !slot.is_object() {
            *slot = Value::Object(Map::new());
        }
        slot = slot
            .as_object_mut()
            .expect("made an object above")
            .entry(key.to_string())
            .or_insert(Value::Null);
    }
    *slot = value;
}
