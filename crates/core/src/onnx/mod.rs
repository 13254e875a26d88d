//! ONNX export of the trained networks: the graph is written from the networks' own
//! structure (burn has no ONNX exporter for transposed convolutions), one ONNX node per op of
//! their `forward`, weights as initializers, serialised with `prost`.
//!
//! Opset 13 (ONNX 1.8, IR version 7): every op used here (Conv, ConvTranspose, Relu, Sigmoid,
//! Concat, Slice, Resize, ReduceMean, GlobalAveragePool, Flatten, Mul, Add, Div, Reciprocal)
//! has had its current form since then, so ONNX Runtime, TensorRT and OpenVINO releases of
//! the last years read it. Shapes are static except the batch (`batch`), since the decoder's
//! crops depend on the input size.

pub mod proto;

mod nets;

pub use nets::{depth_model, pose_model, DEPTH_INPUT, DEPTH_OUTPUTS, POSE_INPUTS, POSE_OUTPUT};

use prost::Message;
use proto::{
    attribute_type, AttributeProto, Dimension, DimensionValue, GraphProto, ModelProto, NodeProto,
    OperatorSetIdProto, StringStringEntryProto, TensorProto, TensorShapeProto, TypeProto,
    TypeProtoTensor, ValueInfoProto,
};

/// The ONNX operator set the graphs are written in.
pub const OPSET: i64 = 13;
/// The IR version that goes with [`OPSET`] (ONNX's versioning table: opset 13 ↔ IR 7).
pub const IR_VERSION: i64 = 7;
/// The symbolic name of the batch dimension of every input and output.
pub const BATCH: &str = "batch";

/// Why a network could not be exported.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExportError {
    /// The input size is one the network cannot take.
    #[error("input size {height}x{width}: {reason}")]
    InputSize {
        height: usize,
        width: usize,
        reason: String,
    },
    /// A layer has a setting the exporter does not write.
    #[error("layer {layer}: {reason}")]
    Layer { layer: String, reason: String },
}

/// A tensor of the graph being built: its name and its shape after the batch dimension.
#[derive(Debug, Clone)]
pub(crate) struct Value {
    pub name: String,
    pub channels: usize,
    pub height: usize,
    pub width: usize,
}

/// An ONNX graph being written, nodes in topological order (the order they are added).
#[derive(Default)]
pub(crate) struct Graph {
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
    used: std::collections::HashSet<String>,
}

pub(crate) fn ints(name: &str, values: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: attribute_type::INTS,
        ints: values.to_vec(),
        ..Default::default()
    }
}

pub(crate) fn int(name: &str, value: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: attribute_type::INT,
        i: value,
        ..Default::default()
    }
}

pub(crate) fn string(name: &str, value: &str) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: attribute_type::STRING,
        s: value.as_bytes().to_vec(),
        ..Default::default()
    }
}

impl Graph {
    /// `prefix` if no tensor has that name yet, else `prefix_2`, `prefix_3`, …
    fn unique(&mut self, prefix: &str) -> String {
        let mut name = prefix.to_string();
        let mut n = 1;
        while self.used.contains(&name) {
            n += 1;
            name = format!("{prefix}_{n}");
        }
        self.used.insert(name.clone());
        name
    }

    /// Reserves a graph input's name.
    pub fn input(&mut self, name: &str) -> String {
        self.unique(name)
    }

    /// An f32 initializer of shape `dims` (row-major `data`); returns its name.
    pub fn weight(&mut self, name: &str, dims: &[usize], data: &[f32]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        let name = self.unique(name);
        self.initializers.push(TensorProto {
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: proto::FLOAT,
            name: name.clone(),
            raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        });
        name
    }

    /// An f32 scalar initializer.
    pub fn scalar(&mut self, name: &str, value: f32) -> String {
        self.weight(name, &[], &[value])
    }

    /// An int64 vector initializer (Slice's starts/ends/axes).
    pub fn int64s(&mut self, name: &str, values: &[i64]) -> String {
        let name = self.unique(name);
        self.initializers.push(TensorProto {
            dims: vec![values.len() as i64],
            data_type: proto::INT64,
            name: name.clone(),
            raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        });
        name
    }

    /// Adds an `op` node on `inputs` (an empty name is an omitted optional input); returns
    /// its output, named `output`.
    pub fn node(
        &mut self,
        op: &str,
        inputs: &[&str],
        attribute: Vec<AttributeProto>,
        output: &str,
    ) -> String {
        let output = self.unique(output);
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.clone()],
            name: output.clone(),
            op_type: op.into(),
            attribute,
            ..Default::default()
        });
        output
    }

    /// Renames the output of the node that produced `from` to `to` (a graph output's name).
    pub fn rename_output(&mut self, from: &str, to: &str) {
        for node in &mut self.nodes {
            for out in &mut node.output {
                if out == from {
                    *out = to.to_string();
                }
            }
            for input in &mut node.input {
                if input == from {
                    *input = to.to_string();
                }
            }
        }
        self.used.insert(to.to_string());
    }

    /// The finished model: `inputs`/`outputs` are (name, shape after the batch dimension).
    pub fn finish(
        self,
        name: &str,
        inputs: &[(&str, [usize; 3])],
        outputs: &[(&str, Vec<usize>)],
        metadata: &[(&str, String)],
    ) -> ModelProto {
        let info = |name: &str, rest: &[usize]| ValueInfoProto {
            name: name.into(),
            r#type: Some(TypeProto {
                tensor_type: Some(TypeProtoTensor {
                    elem_type: proto::FLOAT,
                    shape: Some(TensorShapeProto {
                        dim: std::iter::once(DimensionValue::DimParam(BATCH.into()))
                            .chain(rest.iter().map(|&d| DimensionValue::DimValue(d as i64)))
                            .map(|v| Dimension { value: Some(v) })
                            .collect(),
                    }),
                }),
            }),
            doc_string: String::new(),
        };
        ModelProto {
            ir_version: IR_VERSION,
            opset_import: vec![OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            producer_name: "monoba".into(),
            producer_version: env!("CARGO_PKG_VERSION").into(),
            domain: String::new(),
            model_version: 1,
            doc_string: String::new(),
            graph: Some(GraphProto {
                node: self.nodes,
                name: name.into(),
                initializer: self.initializers,
                doc_string: String::new(),
                input: inputs.iter().map(|(n, s)| info(n, s)).collect(),
                output: outputs.iter().map(|(n, s)| info(n, s)).collect(),
                value_info: Vec::new(),
            }),
            metadata_props: metadata
                .iter()
                .map(|(k, v)| StringStringEntryProto {
                    key: (*k).into(),
                    value: v.clone(),
                })
                .collect(),
        }
    }
}

/// The model's bytes, as an `.onnx` file holds them.
pub fn to_bytes(model: &ModelProto) -> Vec<u8> {
    model.encode_to_vec()
}
