//! The ONNX graphs of [`DispNet`] and [`PoseNet`], node for node as their `forward`.

use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::PaddingConfig2d;
use burn::tensor::Tensor;

use super::proto::ModelProto;
use super::{int, ints, string, ExportError, Graph, Value};
use crate::nets::{
    DispNet, PoseNet, UpLayer, DISP_SCALING, FLAT_IMAGE_STD, MIN_DISP, STANDARD_INPUT_MEAN,
    STANDARD_INPUT_SPREAD,
};

/// The depth model's input: RGB in `[0, 1]`, `[batch, 3, H, W]`, as `monoba predict` feeds it.
pub const DEPTH_INPUT: &str = "image";
/// The depth model's outputs, each `[batch, 1, h, w]` at the network's finest size (2x the
/// input with super-resolution): the network's inverse depth, the same divided by its
/// per-image mean (DDVO, what `predict` writes), and the reciprocal of that (relative depth).
pub const DEPTH_OUTPUTS: [&str; 3] = ["disparity", "inverse_depth", "depth"];
/// The pose model's inputs: two frames, each as [`DEPTH_INPUT`].
pub const POSE_INPUTS: [&str; 2] = ["frame_a", "frame_b"];
/// The pose model's output, `[batch, 6]`: `(tx, ty, tz, rx, ry, rz)` of `b_from_a`
/// (`geometry::pose_vector_to_transform` turns it into a rigid transform).
pub const POSE_OUTPUT: &str = "pose";

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 data")
}

fn check_size(height: usize, width: usize) -> Result<(), ExportError> {
    if height == 0 || width == 0 || height > 8192 || width > 8192 {
        return Err(ExportError::InputSize {
            height,
            width,
            reason: "each side must be in 1..=8192".into(),
        });
    }
    Ok(())
}

/// Refuses grouped or dilated layers (the nets have none, and the exporter writes neither).
fn check_plain(layer: &str, groups: usize, dilation: [usize; 2]) -> Result<(), ExportError> {
    if groups != 1 || dilation != [1, 1] {
        return Err(ExportError::Layer {
            layer: layer.into(),
            reason: "groups and dilation other than 1 are not exported".into(),
        });
    }
    Ok(())
}

/// The node inputs of a layer: `x`, its weight and its bias (`bias_len` values) as
/// initializers named after `layer`.
fn layer_inputs(
    g: &mut Graph,
    x: &Value,
    layer: &str,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    bias_len: usize,
) -> Vec<String> {
    let dims = weight.dims();
    let w = g.weight(&format!("{layer}.weight"), &dims, &values(weight));
    let mut inputs = vec![x.name.clone(), w];
    if let Some(b) = bias {
        inputs.push(g.weight(&format!("{layer}.bias"), &[bias_len], &values(b)));
    }
    inputs
}

/// `Conv` of `conv` on `x` (with its bias), `layer` naming its weights.
fn conv(g: &mut Graph, conv: &Conv2d, x: &Value, layer: &str) -> Result<Value, ExportError> {
    let PaddingConfig2d::Explicit(top, left, bottom, right) = conv.padding else {
        return Err(ExportError::Layer {
            layer: layer.into(),
            reason: format!("padding {:?} is not explicit", conv.padding),
        });
    };
    check_plain(layer, conv.groups, conv.dilation)?;
    let [cout, _, kh, kw] = conv.weight.val().dims();
    let bias = conv.bias.as_ref().map(|b| b.val());
    let inputs = layer_inputs(g, x, layer, conv.weight.val(), bias, cout);
    let inputs: Vec<&str> = inputs.iter().map(String::as_str).collect();
    let [sh, sw] = conv.stride;
    let name = g.node(
        "Conv",
        &inputs,
        vec![
            ints("kernel_shape", &[kh as i64, kw as i64]),
            ints("strides", &[sh as i64, sw as i64]),
            ints(
                "pads",
                &[top as i64, left as i64, bottom as i64, right as i64],
            ),
        ],
        layer,
    );
    Ok(Value {
        name,
        channels: cout,
        height: (x.height + top + bottom - kh) / sh + 1,
        width: (x.width + left + right - kw) / sw + 1,
    })
}

/// `ConvTranspose` of `upconv` on `x` (with its bias).
fn conv_transpose(
    g: &mut Graph,
    upconv: &ConvTranspose2d,
    x: &Value,
    layer: &str,
) -> Result<Value, ExportError> {
    check_plain(layer, upconv.groups, upconv.dilation)?;
    // burn's (and ONNX's) transposed-conv weight: [C_in, C_out, kH, kW].
    let [_, cout, kh, kw] = upconv.weight.val().dims();
    let bias = upconv.bias.as_ref().map(|b| b.val());
    let inputs = layer_inputs(g, x, layer, upconv.weight.val(), bias, cout);
    let inputs: Vec<&str> = inputs.iter().map(String::as_str).collect();
    let ([sh, sw], [ph, pw], [oh, ow]) = (upconv.stride, upconv.padding, upconv.padding_out);
    let name = g.node(
        "ConvTranspose",
        &inputs,
        vec![
            ints("kernel_shape", &[kh as i64, kw as i64]),
            ints("strides", &[sh as i64, sw as i64]),
            ints("pads", &[ph as i64, pw as i64, ph as i64, pw as i64]),
            ints("output_padding", &[oh as i64, ow as i64]),
        ],
        layer,
    );
    Ok(Value {
        name,
        channels: cout,
        height: (x.height - 1) * sh + kh + oh - 2 * ph,
        width: (x.width - 1) * sw + kw + ow - 2 * pw,
    })
}

fn unary(g: &mut Graph, op: &str, x: &Value, output: &str) -> Value {
    Value {
        name: g.node(op, &[&x.name], vec![], output),
        ..x.clone()
    }
}

/// Top-left crop to `height x width`, as `nets::crop_to`.
fn crop(g: &mut Graph, x: Value, height: usize, width: usize) -> Value {
    if (x.height, x.width) == (height, width) {
        return x;
    }
    let starts = g.int64s("crop.starts", &[0, 0]);
    let ends = g.int64s("crop.ends", &[height as i64, width as i64]);
    let axes = g.int64s("crop.axes", &[2, 3]);
    let name = g.node(
        "Slice",
        &[&x.name, &starts, &ends, &axes],
        vec![],
        &format!("{}.crop", x.name),
    );
    Value {
        name,
        height,
        width,
        ..x
    }
}

fn concat(g: &mut Graph, parts: &[Value], output: &str) -> Value {
    let names: Vec<&str> = parts.iter().map(|p| p.name.as_str()).collect();
    Value {
        name: g.node("Concat", &names, vec![int("axis", 1)], output),
        channels: parts.iter().map(|p| p.channels).sum(),
        height: parts[0].height,
        width: parts[0].width,
    }
}

/// `nets::disp_head`: `DISP_SCALING · sigmoid(x) + MIN_DISP`.
fn disp_head(g: &mut Graph, x: &Value, output: &str) -> Value {
    let s = unary(g, "Sigmoid", x, &format!("{output}.sigmoid"));
    let scale = g.scalar("disp_scaling", DISP_SCALING as f32);
    let min = g.scalar("min_disp", MIN_DISP as f32);
    let scaled = g.node(
        "Mul",
        &[&s.name, &scale],
        vec![],
        &format!("{output}.scaled"),
    );
    Value {
        name: g.node("Add", &[&scaled, &min], vec![], output),
        ..s
    }
}

/// `DispNet::forward`'s standardisation: each image minus its mean over channels and pixels,
/// divided by their standard deviation (at least `FLAT_IMAGE_STD`), then scaled to
/// `STANDARD_INPUT_SPREAD` about `STANDARD_INPUT_MEAN`.
fn standardized(g: &mut Graph, x: &Value) -> Value {
    let all = || vec![ints("axes", &[1, 2, 3]), int("keepdims", 1)];
    let mean = g.node("ReduceMean", &[&x.name], all(), "standardize.mean");
    let centred = g.node("Sub", &[&x.name, &mean], vec![], "standardize.centred");
    let square = g.node("Mul", &[&centred, &centred], vec![], "standardize.square");
    let var = g.node("ReduceMean", &[&square], all(), "standardize.variance");
    let std = g.node("Sqrt", &[&var], vec![], "standardize.std");
    let floor = g.scalar("standardize.flat_std", FLAT_IMAGE_STD as f32);
    let std = g.node("Max", &[&std, &floor], vec![], "standardize.std_floor");
    let unit = g.node("Div", &[&centred, &std], vec![], "standardize.unit");
    let spread = g.scalar("standardize.spread", STANDARD_INPUT_SPREAD as f32);
    let mean = g.scalar("standardize.mean", STANDARD_INPUT_MEAN as f32);
    let scaled = g.node("Mul", &[&unit, &spread], vec![], "standardize.scaled");
    Value {
        name: g.node("Add", &[&scaled, &mean], vec![], "standardize"),
        ..x.clone()
    }
}

/// `nets::upsample2_to`: 2x bilinear with half-pixel centres (PyTorch's and burn's
/// `align_corners = false` is ONNX's `half_pixel`), then the crop.
fn upsample2_to(g: &mut Graph, x: &Value, height: usize, width: usize) -> Value {
    let scales = g.weight("upsample.scales", &[4], &[1.0, 1.0, 2.0, 2.0]);
    let name = g.node(
        "Resize",
        &[&x.name, "", &scales],
        vec![
            string("mode", "linear"),
            string("coordinate_transformation_mode", "half_pixel"),
        ],
        &format!("{}.up", x.name),
    );
    let up = Value {
        name,
        height: 2 * x.height,
        width: 2 * x.width,
        ..x.clone()
    };
    crop(g, up, height, width)
}

/// A decoder up-sampling layer ([`UpLayer`]): the transposed convolution, or nearest 2x
/// (`Resize` nearest, `asymmetric`, `floor`: each pixel a 2x2 block, as burn's) and the
/// convolution.
fn up_layer(g: &mut Graph, layer: UpLayer, x: &Value, name: &str) -> Result<Value, ExportError> {
    match layer {
        UpLayer::Transposed(up) => conv_transpose(g, up, x, name),
        UpLayer::Resize(c) => {
            let scales = g.weight("nearest.scales", &[4], &[1.0, 1.0, 2.0, 2.0]);
            let up = g.node(
                "Resize",
                &[&x.name, "", &scales],
                vec![
                    string("mode", "nearest"),
                    string("coordinate_transformation_mode", "asymmetric"),
                    string("nearest_mode", "floor"),
                ],
                &format!("{name}.nearest"),
            );
            let up = Value {
                name: up,
                height: 2 * x.height,
                width: 2 * x.width,
                ..x.clone()
            };
            conv(g, c, &up, name)
        }
    }
}

/// The depth network as an ONNX model for `height x width` inputs (see [`DEPTH_INPUT`],
/// [`DEPTH_OUTPUTS`]); `metadata` goes into the model's `metadata_props`.
pub fn depth_model(
    net: &DispNet,
    height: usize,
    width: usize,
    metadata: &[(&str, String)],
) -> Result<ModelProto, ExportError> {
    check_size(height, width)?;
    let mut g = Graph::default();
    let image = Value {
        name: g.input(DEPTH_INPUT),
        channels: 3,
        height,
        width,
    };
    let image = if net.standardize_input {
        standardized(&mut g, &image)
    } else {
        image
    };
    let mut x = image.clone();
    let mut skips = Vec::with_capacity(net.encoder.len());
    for (i, block) in net.encoder.iter().enumerate() {
        let down = conv(&mut g, &block.down, &x, &format!("cnv{}", i + 1))?;
        let down = unary(&mut g, "Relu", &down, &format!("cnv{}.relu", i + 1));
        let same = conv(&mut g, &block.same, &down, &format!("cnv{}b", i + 1))?;
        x = unary(&mut g, "Relu", &same, &format!("cnv{}b.relu", i + 1));
        skips.push(x.clone());
    }
    let levels = net.levels();
    let mut coarse: Option<Value> = None;
    let mut finest_head: Option<Value> = None;
    for level in 0..levels {
        let n = levels - level; // SfMLearner's layer number: upcnv7 .. upcnv1
        let skip = (level + 1 < levels).then(|| skips[levels - 2 - level].clone());
        let (th, tw) = skip
            .as_ref()
            .map_or((height, width), |s| (s.height, s.width));
        let up = up_layer(&mut g, net.up_layer(level), &x, &format!("upcnv{n}"))?;
        let up = unary(&mut g, "Relu", &up, &format!("upcnv{n}.relu"));
        let mut parts = vec![crop(&mut g, up, th, tw)];
        parts.extend(skip);
        if let Some(d) = coarse.take() {
            parts.push(upsample2_to(&mut g, &d, th, tw));
        }
        let cat = concat(&mut g, &parts, &format!("concat{n}"));
        let icnv = conv(&mut g, &net.iconvs[level], &cat, &format!("icnv{n}"))?;
        x = unary(&mut g, "Relu", &icnv, &format!("icnv{n}.relu"));
        if level >= 3 && level - 3 < net.heads.len() {
            let raw = conv(&mut g, &net.heads[level - 3], &x, &format!("disp{n}.conv"))?;
            let disp = disp_head(&mut g, &raw, &format!("disp{n}"));
            coarse = Some(disp.clone());
            finest_head = Some(disp);
        }
    }
    let finest = match net.super_resolution_layer() {
        Some(sr) => {
            let cat = concat(&mut g, &[image, x], "concat_sr");
            let raw = up_layer(&mut g, sr, &cat, "super_resolution")?;
            disp_head(&mut g, &raw, "disp_sr")
        }
        None => finest_head.ok_or_else(|| ExportError::Layer {
            layer: "disp1".into(),
            reason: "the network has no inverse-depth head".into(),
        })?,
    };
    let [disparity, inverse_depth, depth] = DEPTH_OUTPUTS;
    g.rename_output(&finest.name, disparity);
    let mean = g.node(
        "ReduceMean",
        &[disparity],
        vec![ints("axes", &[1, 2, 3]), int("keepdims", 1)],
        "disparity.mean",
    );
    g.node("Div", &[disparity, &mean], vec![], inverse_depth);
    g.node("Reciprocal", &[inverse_depth], vec![], depth);
    let out = vec![1, finest.height, finest.width];
    Ok(g.finish(
        "monoba_depth",
        &[(DEPTH_INPUT, [3, height, width])],
        &[
            (disparity, out.clone()),
            (inverse_depth, out.clone()),
            (depth, out),
        ],
        metadata,
    ))
}

/// The pose network as an ONNX model for pairs of `height x width` frames (see
/// [`POSE_INPUTS`], [`POSE_OUTPUT`]).
pub fn pose_model(
    net: &PoseNet,
    height: usize,
    width: usize,
    metadata: &[(&str, String)],
) -> Result<ModelProto, ExportError> {
    check_size(height, width)?;
    let mut g = Graph::default();
    let frames = POSE_INPUTS.map(|name| Value {
        name: g.input(name),
        channels: 3,
        height,
        width,
    });
    let mut x = concat(&mut g, &frames, "pair");
    for (i, c) in net.convs.iter().enumerate() {
        let y = conv(&mut g, c, &x, &format!("cnv{}", i + 1))?;
        x = unary(&mut g, "Relu", &y, &format!("cnv{}.relu", i + 1));
    }
    let y = conv(&mut g, &net.pose_pred, &x, "pose_pred")?;
    let avg = g.node("GlobalAveragePool", &[&y.name], vec![], "pose_pred.mean");
    let flat = g.node("Flatten", &[&avg], vec![int("axis", 1)], "pose_pred.flat");
    let scale = g.scalar("pose_output_scale", net.pose_output_scale as f32);
    g.node("Mul", &[&flat, &scale], vec![], POSE_OUTPUT);
    Ok(g.finish(
        "monoba_pose",
        &[
            (POSE_INPUTS[0], [3, height, width]),
            (POSE_INPUTS[1], [3, height, width]),
        ],
        &[(POSE_OUTPUT, vec![6])],
        metadata,
    ))
}
