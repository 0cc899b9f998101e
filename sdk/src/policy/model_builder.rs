//! Writes policy models in the contract's format (DESIGN.md §3): one input
//! `tactile` `[N, C, H, W]`, one output `velocity` `[N, 3]`, the required
//! metadata. Used by the tests (models whose output is computable by hand)
//! and by the training tools' export.

use prost::Message;

use super::onnx_proto::*;
use super::{INPUT_NAME, ModelMetadata, OUTPUT_NAME};

/// Builds a graph node by node; names are generated.
pub struct ModelBuilder {
    input_shape: [usize; 3],
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
    metadata: Vec<(String, String)>,
    next: usize,
}

impl ModelBuilder {
    /// A model taking `[N, C, H, W]` = `[N, input_shape...]`, with the
    /// contract metadata of `metadata`.
    pub fn new(input_shape: [usize; 3], metadata: &ModelMetadata) -> Self {
        ModelBuilder {
            input_shape,
            nodes: Vec::new(),
            initializers: Vec::new(),
            metadata: metadata.to_pairs(),
            next: 0,
        }
    }

    /// The graph input's name.
    pub fn input(&self) -> String {
        INPUT_NAME.to_string()
    }

    /// Replaces (or adds, or with `None` removes) one metadata property.
    pub fn set_metadata(&mut self, key: &str, value: Option<&str>) -> &mut Self {
        self.metadata.retain(|(k, _)| k != key);
        if let Some(v) = value {
            self.metadata.push((key.to_string(), v.to_string()));
        }
        self
    }

    fn fresh(&mut self, what: &str) -> String {
        self.next += 1;
        format!("{what}_{}", self.next)
    }

    /// Adds a float constant and returns its name.
    pub fn constant(&mut self, dims: &[usize], data: &[f32]) -> String {
        let name = self.fresh("const");
        self.initializers.push(TensorProto {
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: FLOAT,
            float_data: data.to_vec(),
            name: name.clone(),
            ..TensorProto::default()
        });
        name
    }

    fn int_constant(&mut self, data: &[i64]) -> String {
        let name = self.fresh("shape");
        self.initializers.push(TensorProto {
            dims: vec![data.len() as i64],
            data_type: INT64,
            int64_data: data.to_vec(),
            name: name.clone(),
            ..TensorProto::default()
        });
        name
    }

    /// Adds a node and returns its (single) output's name.
    pub fn node(&mut self, op: &str, inputs: &[&str], attributes: Vec<AttributeProto>) -> String {
        let out = self.fresh(&op.to_lowercase());
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            name: out.clone(),
            op_type: op.to_string(),
            attribute: attributes,
        });
        out
    }

    /// `[N, ...]` → `[N, product]`.
    pub fn flatten(&mut self, x: &str) -> String {
        self.node("Flatten", &[x], vec![int_attr("axis", 1)])
    }

    /// Reshape to `shape` (`0` copies a dimension, `-1` infers one).
    pub fn reshape(&mut self, x: &str, shape: &[i64]) -> String {
        let s = self.int_constant(shape);
        self.node("Reshape", &[x, &s], vec![])
    }

    /// `y = x · Wᵀ + b`, `weight` row-major `[outputs][inputs]`.
    pub fn dense(&mut self, x: &str, weight: &[f32], bias: &[f32]) -> String {
        let outputs = bias.len();
        let inputs = weight.len() / outputs.max(1);
        let w = self.constant(&[outputs, inputs], weight);
        let b = self.constant(&[outputs], bias);
        self.node("Gemm", &[x, &w, &b], vec![int_attr("transB", 1)])
    }

    /// Element-wise ReLU.
    pub fn relu(&mut self, x: &str) -> String {
        self.node("Relu", &[x], vec![])
    }

    /// Writes the model with `output` as the `velocity` output.
    pub fn finish(mut self, output: &str) -> Vec<u8> {
        // Name the result `velocity` through an Identity node.
        self.nodes.push(NodeProto {
            input: vec![output.to_string()],
            output: vec![OUTPUT_NAME.to_string()],
            name: "velocity_out".into(),
            op_type: "Identity".into(),
            attribute: vec![],
        });
        let dims = |d: &[Dimension]| TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type: FLOAT,
                shape: Some(TensorShapeProto { dim: d.to_vec() }),
            }),
        };
        let batch = Dimension {
            dim_value: None,
            dim_param: Some("N".into()),
        };
        let fixed = |v: usize| Dimension {
            dim_value: Some(v as i64),
            dim_param: None,
        };
        let [c, h, w] = self.input_shape;
        let model = ModelProto {
            ir_version: 8,
            producer_name: "libtactile".into(),
            producer_version: env!("CARGO_PKG_VERSION").into(),
            doc_string: String::new(),
            graph: Some(GraphProto {
                node: self.nodes,
                name: "tactile_policy".into(),
                initializer: self.initializers,
                input: vec![ValueInfoProto {
                    name: INPUT_NAME.into(),
                    r#type: Some(dims(&[batch.clone(), fixed(c), fixed(h), fixed(w)])),
                }],
                output: vec![ValueInfoProto {
                    name: OUTPUT_NAME.into(),
                    r#type: Some(dims(&[batch, fixed(3)])),
                }],
            }),
            opset_import: vec![OperatorSetIdProto {
                domain: String::new(),
                version: 17,
            }],
            metadata_props: self
                .metadata
                .into_iter()
                .map(|(key, value)| StringStringEntryProto { key, value })
                .collect(),
        };
        model.encode_to_vec()
    }
}

fn int_attr(name: &str, value: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        i: value,
        r#type: ATTR_INT,
        ..AttributeProto::default()
    }
}

/// A plain MLP over the flattened input: `layers` of `(weight [out][in],
/// bias [out])`, ReLU between them, none after the last (which must have
/// three outputs).
pub fn mlp_model(
    input_shape: [usize; 3],
    metadata: &ModelMetadata,
    layers: &[(Vec<f32>, Vec<f32>)],
) -> Vec<u8> {
    let mut b = ModelBuilder::new(input_shape, metadata);
    let mut x = b.input();
    x = b.flatten(&x);
    for (i, (w, bias)) in layers.iter().enumerate() {
        x = b.dense(&x, w, bias);
        if i + 1 < layers.len() {
            x = b.relu(&x);
        }
    }
    b.finish(&x)
}
