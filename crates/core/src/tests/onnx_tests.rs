//! The exported ONNX models against the networks' own forward pass, run by ONNX Runtime
//! (`scripts/onnx_run.py`; skipped with a printed reason where Python lacks `onnxruntime`).

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::tensor::{Device, Tensor, TensorData};
use monoba_testkit::SplitMix64;
use prost::Message;

use crate::nets::{DispNetConfig, PoseNetConfig};
use crate::onnx::{self, proto::ModelProto, DEPTH_INPUT, DEPTH_OUTPUTS, POSE_INPUTS, POSE_OUTPUT};

/// Largest difference allowed, relative to the output's size (f32 on both sides, different
/// summation orders).
const TOLERANCE: f32 = 1e-4;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/onnx_run.py")
}

/// Why ONNX Runtime cannot run here, if it cannot.
fn runtime_missing() -> Option<String> {
    match Command::new("python3")
        .args(["-c", "import onnxruntime, numpy"])
        .output()
    {
        Err(e) => Some(format!("python3 not runnable: {e}")),
        Ok(o) if !o.status.success() => Some(format!(
            "python3 cannot import onnxruntime/numpy: {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        )),
        Ok(_) => None,
    }
}

fn random_images(rng: &mut SplitMix64, shape: [usize; 4]) -> Vec<f32> {
    rng.vec(shape.iter().product(), 0.0, 1.0)
        .into_iter()
        .map(|v| v as f32)
        .collect()
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// Runs `model` in ONNX Runtime on `inputs` (name, shape, values); returns each output by
/// name with its shape.
fn run_onnx(
    model: &ModelProto,
    inputs: &[(&str, [usize; 4], &[f32])],
) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.onnx");
    std::fs::write(&path, onnx::to_bytes(model)).unwrap();
    // The bytes decode back to the same model: the schema round-trips.
    let decoded = ModelProto::decode(std::fs::read(&path).unwrap().as_slice()).unwrap();
    assert_eq!(&decoded, model);
    let mut cmd = Command::new("python3");
    cmd.arg(script()).arg(&path).arg(dir.path());
    for (name, shape, data) in inputs {
        let file = dir.path().join(format!("{name}.in"));
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&file, bytes).unwrap();
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        cmd.arg(format!("{name}={}:{}", file.display(), dims.join("x")));
    }
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "onnx_run.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let graph = model.graph.as_ref().unwrap();
    graph
        .output
        .iter()
        .map(|o| {
            let raw = std::fs::read(dir.path().join(format!("{}.f32", o.name))).unwrap();
            let shape = std::fs::read_to_string(dir.path().join(format!("{}.shape", o.name)))
                .unwrap()
                .split('x')
                .map(|d| d.parse().unwrap())
                .collect();
            let v = raw
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                .collect();
            (o.name.clone(), shape, v)
        })
        .collect()
}

/// Largest `|a − b|` over the largest `|b|`.
fn max_relative_difference(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(f32::MIN_POSITIVE, |m, v| m.max(v.abs()));
    a.iter().zip(b).fold(0f32, |m, (x, y)| m.max((x - y).abs())) / scale
}

/// The spread of `v`: a check that the compared output is not a constant any graph gives.
fn spread(v: &[f32]) -> f32 {
    let (lo, hi) = v
        .iter()
        .fold((f32::MAX, f32::MIN), |(lo, hi), x| (lo.min(*x), hi.max(*x)));
    hi - lo
}

fn check_depth(super_resolution: bool, divisor: usize, size: (usize, usize)) {
    check_depth_with(
        DispNetConfig::new().with_super_resolution(super_resolution),
        divisor,
        size,
    );
}

fn check_depth_with(config: DispNetConfig, divisor: usize, (h, w): (usize, usize)) {
    let device = Device::flex();
    let super_resolution = config.super_resolution;
    let net = config.with_channel_divisor(divisor).init(&device);
    let shape = [2, 3, h, w];
    let images = random_images(&mut SplitMix64(h as u64 * 31 + w as u64), shape);
    let x = Tensor::<4>::from_data(TensorData::new(images.clone(), shape), &device);
    let disp = net.forward(x).disparities[0].clone();
    let expected_shape = disp.dims().to_vec();
    let normalised = crate::nets::normalize_inverse_depth(disp.clone());
    let expected = [
        values(disp),
        values(normalised.clone()),
        values(normalised.recip()),
    ];
    let model = onnx::depth_model(&net, h, w, &[]).unwrap();
    let outputs = run_onnx(&model, &[(DEPTH_INPUT, shape, &images)]);
    assert_eq!(outputs.len(), 3);
    for ((name, shape, got), (want_name, want)) in
        outputs.iter().zip(DEPTH_OUTPUTS.iter().zip(&expected))
    {
        assert_eq!(name, want_name);
        assert_eq!(shape, &expected_shape, "{name}");
        assert!(
            spread(want) > 1e-3,
            "{name}: the network's output is constant"
        );
        let d = max_relative_difference(got, want);
        println!("depth sr={super_resolution} {h}x{w} /{divisor} {name}: max difference {d:.2e}");
        assert!(d <= TOLERANCE, "{name}: ONNX differs from monoba by {d}");
    }
}

#[test]
fn exported_depth_network_with_super_resolution_equals_monoba() {
    if let Some(why) = runtime_missing() {
        println!("skipped: {why}");
        return;
    }
    // The CPU presets' narrow network at a size that needs every decoder crop.
    check_depth(true, 8, (37, 90));
}

#[test]
fn exported_depth_network_with_resize_convolutions_equals_monoba() {
    if let Some(why) = runtime_missing() {
        println!("skipped: {why}");
        return;
    }
    check_depth_with(
        DispNetConfig::new().with_resize_convolution(true),
        8,
        (37, 90),
    );
}

#[test]
fn exported_depth_network_that_standardises_its_input_equals_monoba() {
    if let Some(why) = runtime_missing() {
        println!("skipped: {why}");
        return;
    }
    check_depth_with(
        DispNetConfig::new()
            .with_resize_convolution(true)
            .with_standardize_input(true),
        8,
        (37, 90),
    );
}

#[test]
fn exported_depth_network_without_super_resolution_equals_monoba() {
    if let Some(why) = runtime_missing() {
        println!("skipped: {why}");
        return;
    }
    check_depth(false, 4, (64, 128));
}

#[test]
fn exported_pose_network_equals_monoba() {
    if let Some(why) = runtime_missing() {
        println!("skipped: {why}");
        return;
    }
    let device = Device::flex();
    let net = PoseNetConfig::new()
        .with_channel_divisor(4)
        .with_initial_forward_translation(0.01)
        .init(&device);
    let (h, w) = (45, 150);
    let shape = [3, 3, h, w];
    let mut rng = SplitMix64(7);
    let a = random_images(&mut rng, shape);
    let b = random_images(&mut rng, shape);
    let t = |v: &[f32]| Tensor::<4>::from_data(TensorData::new(v.to_vec(), shape), &device);
    let want = values(net.forward(t(&a), t(&b)));
    let model = onnx::pose_model(&net, h, w, &[]).unwrap();
    let outputs = run_onnx(
        &model,
        &[(POSE_INPUTS[0], shape, &a), (POSE_INPUTS[1], shape, &b)],
    );
    let (name, got_shape, got) = &outputs[0];
    assert_eq!(name, POSE_OUTPUT);
    assert_eq!(got_shape, &[3, 6]);
    assert!(spread(&want) > 1e-4, "the pose output is constant");
    let d = max_relative_difference(got, &want);
    println!("pose {h}x{w}: max difference {d:.2e}");
    assert!(d <= TOLERANCE, "pose: ONNX differs from monoba by {d}");
}

#[test]
fn export_refuses_an_empty_input_size() {
    let net = DispNetConfig::new()
        .with_channel_divisor(8)
        .init(&Device::flex());
    let err = onnx::depth_model(&net, 0, 416, &[]).unwrap_err();
    assert!(err.to_string().contains("0x416"), "{err}");
}
