//! ONNX export in the model contract of docs/src/model-contract.md: one input `tactile`
//! `[N, C, H, W]`, one output `velocity` `[N, 3]` in m/s (tool frame), the
//! six metadata properties, normalisation inside the graph, batch dynamic.
//!
//! The model is built from the ONNX schema's own message types, generated
//! from `onnx.proto` by prost (the `candle-onnx` crate), and encoded with
//! prost: no hand-written protobuf.

use candle_core::{Tensor, Var};
use candle_onnx::onnx::{
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto,
    TensorProto, TensorShapeProto, TypeProto, ValueInfoProto, attribute_proto, tensor_proto,
    tensor_shape_proto, type_proto,
};
use prost::Message;
use tactile::perception::PipelineConfig;
use tactile::policy::{INPUT_NAME, ModelMetadata, OUTPUT_NAME};

use crate::error::{Error, Result};
use crate::nets::PolicyNet;

/// The ONNX operator set the graphs use.
pub const OPSET: i64 = 17;

/// A graph under construction: nodes, initializers, fresh names.
pub struct Graph {
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
    next: usize,
}

impl Default for Graph {
    fn default() -> Self {
        Self::new()
    }
}

fn values(t: &Tensor) -> Result<(Vec<i64>, Vec<f32>)> {
    let dims = t.dims().iter().map(|&d| d as i64).collect();
    Ok((dims, t.flatten_all()?.to_vec1::<f32>()?))
}

fn attr_int(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        i,
        r#type: attribute_proto::AttributeType::Int as i32,
        ..AttributeProto::default()
    }
}

fn attr_ints(name: &str, ints: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        ints: ints.to_vec(),
        r#type: attribute_proto::AttributeType::Ints as i32,
        ..AttributeProto::default()
    }
}

impl Graph {
    /// An empty graph.
    pub fn new() -> Self {
        Graph {
            nodes: Vec::new(),
            initializers: Vec::new(),
            next: 0,
        }
    }

    /// The graph input's name.
    pub fn input(&self) -> &'static str {
        INPUT_NAME
    }

    fn fresh(&mut self, stem: &str) -> String {
        self.next += 1;
        format!("{stem}_{}", self.next)
    }

    /// An f32 initializer.
    pub fn constant(&mut self, dims: &[i64], data: &[f32]) -> String {
        let name = self.fresh("const");
        self.initializers.push(TensorProto {
            dims: dims.to_vec(),
            data_type: tensor_proto::DataType::Float as i32,
            float_data: data.to_vec(),
            name: name.clone(),
            ..TensorProto::default()
        });
        name
    }

    fn constant_i64(&mut self, data: &[i64]) -> String {
        let name = self.fresh("shape");
        self.initializers.push(TensorProto {
            dims: vec![data.len() as i64],
            data_type: tensor_proto::DataType::Int64 as i32,
            int64_data: data.to_vec(),
            name: name.clone(),
            ..TensorProto::default()
        });
        name
    }

    fn tensor(&mut self, t: &Tensor) -> Result<String> {
        let (dims, data) = values(t)?;
        Ok(self.constant(&dims, &data))
    }

    /// A node with one output; returns the output's name.
    pub fn node(&mut self, op: &str, inputs: &[&str], attribute: Vec<AttributeProto>) -> String {
        let out = self.fresh(&op.to_lowercase());
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            name: out.clone(),
            op_type: op.into(),
            attribute,
            ..NodeProto::default()
        });
        out
    }

    /// `x Wᵀ + b` for `w` `[out, in]`.
    pub fn gemm(&mut self, x: &str, w: &Var, b: &Var) -> Result<String> {
        let w = self.tensor(w.as_tensor())?;
        let b = self.tensor(b.as_tensor())?;
        Ok(self.node("Gemm", &[x, &w, &b], vec![attr_int("transB", 1)]))
    }

    /// A convolution with square kernel, symmetric padding.
    pub fn conv(
        &mut self,
        x: &str,
        w: &Tensor,
        b: &Tensor,
        stride: usize,
        pad: usize,
    ) -> Result<String> {
        let k = w.dim(2)? as i64;
        let w = self.tensor(w)?;
        let b = self.tensor(b)?;
        let (s, p) = (stride as i64, pad as i64);
        Ok(self.node(
            "Conv",
            &[x, &w, &b],
            vec![
                attr_ints("kernel_shape", &[k, k]),
                attr_ints("strides", &[s, s]),
                attr_ints("pads", &[p, p, p, p]),
            ],
        ))
    }

    /// Max pooling, square window.
    pub fn max_pool(&mut self, x: &str, k: usize, stride: usize, pad: usize) -> String {
        let (k, s, p) = (k as i64, stride as i64, pad as i64);
        self.node(
            "MaxPool",
            &[x],
            vec![
                attr_ints("kernel_shape", &[k, k]),
                attr_ints("strides", &[s, s]),
                attr_ints("pads", &[p, p, p, p]),
            ],
        )
    }

    /// ReLU.
    pub fn relu(&mut self, x: &str) -> String {
        self.node("Relu", &[x], vec![])
    }

    /// Flattens all but the batch axis.
    pub fn flatten(&mut self, x: &str) -> String {
        self.node("Flatten", &[x], vec![attr_int("axis", 1)])
    }

    /// Reshape (`-1` for the dynamic axis).
    pub fn reshape(&mut self, x: &str, shape: &[i64]) -> Result<String> {
        let s = self.constant_i64(shape);
        Ok(self.node("Reshape", &[x, &s], vec![]))
    }

    /// The encoded model: `output` named `velocity`, the input `[N, C, H,
    /// W]`, the contract's metadata.
    pub fn finish(mut self, output: &str, shape: [usize; 3], metadata: &ModelMetadata) -> Vec<u8> {
        self.nodes.push(NodeProto {
            input: vec![output.to_string()],
            output: vec![OUTPUT_NAME.to_string()],
            name: "velocity_out".into(),
            op_type: "Identity".into(),
            ..NodeProto::default()
        });
        let dim_param = |s: &str| tensor_shape_proto::Dimension {
            value: Some(tensor_shape_proto::dimension::Value::DimParam(s.into())),
            ..Default::default()
        };
        let dim = |v: usize| tensor_shape_proto::Dimension {
            value: Some(tensor_shape_proto::dimension::Value::DimValue(v as i64)),
            ..Default::default()
        };
        let info = |name: &str, dims: Vec<tensor_shape_proto::Dimension>| ValueInfoProto {
            name: name.into(),
            r#type: Some(TypeProto {
                value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                    elem_type: tensor_proto::DataType::Float as i32,
                    shape: Some(TensorShapeProto { dim: dims }),
                })),
                ..Default::default()
            }),
            ..Default::default()
        };
        let [c, h, w] = shape;
        let model = ModelProto {
            ir_version: 8,
            opset_import: vec![OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            producer_name: "tactile-train".into(),
            producer_version: env!("CARGO_PKG_VERSION").into(),
            graph: Some(GraphProto {
                node: self.nodes,
                name: "tactile_policy".into(),
                initializer: self.initializers,
                input: vec![info(
                    INPUT_NAME,
                    vec![dim_param("N"), dim(c), dim(h), dim(w)],
                )],
                output: vec![info(OUTPUT_NAME, vec![dim_param("N"), dim(3)])],
                ..Default::default()
            }),
            metadata_props: metadata
                .to_pairs()
                .into_iter()
                .map(|(key, value)| StringStringEntryProto { key, value })
                .collect(),
            ..Default::default()
        };
        model.encode_to_vec()
    }
}

/// The ONNX bytes of the mean of `nets` (one net: that net alone), fed by
/// a pipeline `pipeline`, carrying `model_card`. The members must read the
/// same input shape.
pub fn export(
    nets: &[PolicyNet],
    pipeline: &PipelineConfig,
    model_card: &serde_json::Value,
) -> Result<Vec<u8>> {
    let Some(first) = nets.first() else {
        return Err(Error::invalid("ensemble", "has no members"));
    };
    if nets.iter().any(|n| n.shape != first.shape) {
        return Err(Error::invalid("ensemble", "members read different shapes"));
    }
    let mut g = Graph::new();
    let outs = nets
        .iter()
        .map(|n| n.export(&mut g))
        .collect::<Result<Vec<_>>>()?;
    let out = match outs.as_slice() {
        [one] => one.clone(),
        many => {
            let names: Vec<&str> = many.iter().map(String::as_str).collect();
            let sum = g.node("Sum", &names, vec![]);
            let share = g.constant(&[1], &[1.0 / many.len() as f32]);
            g.node("Mul", &[&sum, &share], vec![])
        }
    };
    let metadata = ModelMetadata::for_pipeline(pipeline, model_card);
    Ok(g.finish(&out, first.shape, &metadata))
}
