//! Writes policy models in the contract's format (docs/src/model-contract.md): one input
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

    /// Adds `tensor` as an initializer as it is (any type, values in any
    /// field), named afresh if it has no name; returns its name.
    pub fn initializer(&mut self, mut tensor: TensorProto) -> String {
        if tensor.name.is_empty() {
            tensor.name = self.fresh("init");
        }
        let name = tensor.name.clone();
        self.initializers.push(tensor);
        name
    }

    /// Adds a node with several outputs (`Loop`, ...) and returns their
    /// names.
    pub fn node_with_outputs(
        &mut self,
        op: &str,
        inputs: &[&str],
        outputs: usize,
        attributes: Vec<AttributeProto>,
    ) -> Vec<String> {
        let name = self.fresh(&op.to_lowercase());
        let outs: Vec<String> = (0..outputs).map(|i| format!("{name}_out{i}")).collect();
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: outs.clone(),
            name,
            op_type: op.to_string(),
            attribute: attributes,
        });
        outs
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
                ..GraphProto::default()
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
            ..ModelProto::default()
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

/// Width of the scalar-field encoder's output per channel (the paper's SFE).
pub const SFE_WIDTH: usize = 32;
/// Width of the hidden layers of the MLP after the encoder.
pub const SFE_MLP_HIDDEN: usize = 256;

/// Weights of the paper's policy: a scalar-field encoder (SFE) that maps each
/// of the `C` channels (an `H × W` scalar field, flattened) to
/// [`SFE_WIDTH`] features with its own dense layer and a ReLU, then an MLP
/// over the `C · SFE_WIDTH` features: `→ 256 → 256 → 3`, ReLU between the
/// layers, none after the last.
///
/// Lengths must match the input shape the model is written for (as
/// [`SfeMlpWeights::random`] makes them); a model written from mismatched
/// weights is refused by ONNX Runtime when it is loaded.
#[derive(Debug, Clone, PartialEq)]
pub struct SfeMlpWeights {
    /// Encoder features per channel (the paper: [`SFE_WIDTH`]).
    pub encoder_width: usize,
    /// Encoder weights `[C][H·W][encoder_width]`, row-major: feature `k` of
    /// channel `c` is `Σ_p x[c][p] · encoder[c][p][k] + encoder_bias[c][k]`.
    pub encoder: Vec<f32>,
    /// Encoder biases `[C][encoder_width]`.
    pub encoder_bias: Vec<f32>,
    /// The MLP: `(weight [out][in], bias [out])` per layer; the first takes
    /// the `C · encoder_width` features in channel-major order, the last has
    /// three outputs.
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
}

impl SfeMlpWeights {
    /// Deterministic random weights for `input_shape` `[C, H, W]` from
    /// `seed` (ChaCha8): uniform with variance `1 / fan_in` (LeCun) so
    /// activations keep their scale through the layers, small biases, and
    /// the last layer scaled down by 10 so velocities come out at the scale
    /// of centimetres per second for shear fields of a few pixels.
    pub fn random(input_shape: [usize; 3], seed: u64) -> Self {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let [c, h, w] = input_shape;
        let plane = h * w;
        let mut uniform = |n: usize, bound: f32| -> Vec<f32> {
            if bound > 0.0 {
                (0..n).map(|_| rng.random_range(-bound..bound)).collect()
            } else {
                vec![0.0; n]
            }
        };
        let lecun = |fan_in: usize| (3.0 / fan_in.max(1) as f32).sqrt();
        let width = SFE_WIDTH;
        let encoder = uniform(c * plane * width, lecun(plane));
        let encoder_bias = uniform(c * width, 0.01);
        let sizes = [c * width, SFE_MLP_HIDDEN, SFE_MLP_HIDDEN, 3];
        let mut layers = Vec::with_capacity(3);
        for (i, io) in sizes.windows(2).enumerate() {
            let (fan_in, fan_out) = (io[0], io[1]);
            let last = i + 2 == sizes.len();
            let scale = if last { 0.1 } else { 1.0 };
            let weight = uniform(fan_out * fan_in, scale * lecun(fan_in));
            let bias = uniform(fan_out, if last { 0.001 } else { 0.01 });
            layers.push((weight, bias));
        }
        SfeMlpWeights {
            encoder_width: width,
            encoder,
            encoder_bias,
            layers,
        }
    }
}

/// The paper's SFE+MLP policy as a contract model taking `[N, C, H, W]`.
///
/// The per-channel encoder is one batched matrix product: the input is
/// reshaped to `[N, C, 1, H·W]`, multiplied by the `[C, H·W, width]`
/// encoder weights (`MatMul` broadcasts over `N` and pairs channels),
/// biased by `[C, 1, width]`, passed through ReLU and reshaped to
/// `[N, C · width]`; the MLP follows as `Gemm` layers.
pub fn sfe_mlp_model(
    input_shape: [usize; 3],
    metadata: &ModelMetadata,
    weights: &SfeMlpWeights,
) -> Vec<u8> {
    let [c, h, w] = input_shape;
    let plane = h * w;
    let width = weights.encoder_width;
    let mut b = ModelBuilder::new(input_shape, metadata);
    let mut x = b.input();
    x = b.reshape(&x, &[0, c as i64, 1, plane as i64]);
    let enc = b.constant(&[c, plane, width], &weights.encoder);
    x = b.node("MatMul", &[&x, &enc], vec![]);
    let bias = b.constant(&[c, 1, width], &weights.encoder_bias);
    x = b.node("Add", &[&x, &bias], vec![]);
    x = b.relu(&x);
    x = b.reshape(&x, &[0, (c * width) as i64]);
    for (i, (wt, bias)) in weights.layers.iter().enumerate() {
        x = b.dense(&x, wt, bias);
        if i + 1 < weights.layers.len() {
            x = b.relu(&x);
        }
    }
    b.finish(&x)
}
