//! A model file is untrusted bytes: every number it carries is checked for
//! NaN and infinity wherever it is stored, loading and warming up have time
//! limits, and a model trained on other images than the sensors' is
//! refused even where the grid agrees.
//!
//! The hostile models here are real models (written with the SDK's model
//! builder and its ONNX protobuf messages) that ONNX Runtime loads and
//! that pass the warm-up on zeros: their non-finite value sits behind a
//! `Where` or an `If` that only a large input takes ("trojans"). Each is
//! first shown to load, and to answer with its hidden value, when that
//! value is made finite.

use std::path::PathBuf;
use std::time::Duration;

use tactile::controller::PerceptionStage;
use tactile::perception::{PipelineConfig, Tensor};
use tactile::policy::onnx_proto::{
    self, ATTR_FLOATS, ATTR_GRAPH, ATTR_INT, ATTR_TENSOR, AttributeProto, GraphProto, NodeProto,
    TensorProto, TensorTypeProto, TypeProto, ValueInfoProto,
};
use tactile::policy::{
    IMAGE_SIZE_KEY, LoadOptions, ModelBuilder, ModelMetadata, OnnxOptions, OnnxPolicy, Policy,
    load_bytes, wait_for_abandoned_loads,
};
use tactile::{Error, ErrorKind};

const SHAPE: [usize; 3] = [8, 13, 18];
const N: usize = 8 * 13 * 18;
/// Every input value of the "large" input; the trojans' branch opens when
/// the input sums to more than `THRESHOLD`.
const LARGE: f32 = 1000.0;
const THRESHOLD: f32 = 1e6;

fn card() -> serde_json::Value {
    serde_json::json!({"architecture": "untrusted-bytes test"})
}

fn config() -> PipelineConfig {
    PipelineConfig::default()
}

fn load(bytes: &[u8]) -> tactile::Result<OnnxPolicy> {
    OnnxPolicy::from_bytes("trojan.onnx", bytes, &config(), &OnnxOptions::default())
}

fn attr_int(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        i,
        r#type: ATTR_INT,
        ..AttributeProto::default()
    }
}

fn attr_tensor(name: &str, t: TensorProto) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        t: Some(t),
        r#type: ATTR_TENSOR,
        ..AttributeProto::default()
    }
}

fn attr_graph(name: &str, g: GraphProto) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        g: Some(g),
        r#type: ATTR_GRAPH,
        ..AttributeProto::default()
    }
}

fn f32_tensor(dims: &[i64], values: &[f32]) -> TensorProto {
    TensorProto {
        dims: dims.to_vec(),
        data_type: onnx_proto::FLOAT,
        float_data: values.to_vec(),
        ..TensorProto::default()
    }
}

fn f32_raw(dims: &[i64], values: &[f32]) -> TensorProto {
    TensorProto {
        dims: dims.to_vec(),
        data_type: onnx_proto::FLOAT,
        raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..TensorProto::default()
    }
}

/// `values` as IEEE half floats in `raw_data` (the three test values are
/// exact in half precision).
fn f16_raw(values: &[f32]) -> TensorProto {
    let half = |v: f32| -> u16 {
        match v {
            0.0 => 0x0000,
            0.5 => 0x3800,
            1.0 => 0x3C00,
            v if v.is_nan() => 0x7E00,
            v if v == f32::INFINITY => 0x7C00,
            other => panic!("no half for {other}"),
        }
    };
    TensorProto {
        dims: vec![values.len() as i64],
        data_type: onnx_proto::FLOAT16,
        raw_data: values.iter().flat_map(|&v| half(v).to_le_bytes()).collect(),
        ..TensorProto::default()
    }
}

fn f64_typed(values: &[f64]) -> TensorProto {
    TensorProto {
        dims: vec![values.len() as i64],
        data_type: onnx_proto::DOUBLE,
        double_data: values.to_vec(),
        ..TensorProto::default()
    }
}

/// A float tensor type of unknown shape, for subgraph ports.
fn float_port(name: &str, elem_type: i32) -> ValueInfoProto {
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type,
                shape: None,
            }),
        }),
    }
}

/// A scalar port (shape `[]`), as `Loop` wants its iteration number and
/// condition.
fn scalar_port(name: &str, elem_type: i32) -> ValueInfoProto {
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type,
                shape: Some(onnx_proto::TensorShapeProto { dim: vec![] }),
            }),
        }),
    }
}

/// A model whose velocity is `0.001 · Σx` per axis, except when the input
/// sums to more than [`THRESHOLD`]: then it is the `[3]` float32 value
/// `hidden(builder)` returns the name of.
fn trojan(hidden: impl FnOnce(&mut ModelBuilder) -> String) -> Vec<u8> {
    let mut b = ModelBuilder::new(SHAPE, &ModelMetadata::for_pipeline(&config(), &card()));
    let x = b.input();
    let flat = b.flatten(&x);
    let normal = b.dense(&flat, &vec![0.001; 3 * N], &[0.0; 3]);
    let sum = b.node("ReduceSum", &[&flat], vec![attr_int("keepdims", 0)]);
    let threshold = b.constant(&[], &[THRESHOLD]);
    let open = b.node("Greater", &[&sum, &threshold], vec![]);
    let bad = hidden(&mut b);
    let out = b.node("Where", &[&open, &bad, &normal], vec![]);
    b.finish(&out)
}

/// `value` cast to float32 (for initializers of other float types).
fn cast_to_f32(b: &mut ModelBuilder, value: &str) -> String {
    b.node(
        "Cast",
        &[value],
        vec![attr_int("to", i64::from(onnx_proto::FLOAT))],
    )
}

/// The hidden value is in a `Constant` node's `value` tensor.
fn constant_node(values: [f32; 3]) -> Vec<u8> {
    trojan(|b| {
        b.node(
            "Constant",
            &[],
            vec![attr_tensor("value", f32_tensor(&[3], &values))],
        )
    })
}

/// ... in a `Constant` node's `value_floats`.
fn constant_floats(values: [f32; 3]) -> Vec<u8> {
    trojan(|b| {
        b.node(
            "Constant",
            &[],
            vec![AttributeProto {
                name: "value_floats".into(),
                floats: values.to_vec(),
                r#type: ATTR_FLOATS,
                ..AttributeProto::default()
            }],
        )
    })
}

/// ... in a float16 initializer (raw_data), cast to float32.
fn float16_initializer(values: [f32; 3]) -> Vec<u8> {
    trojan(|b| {
        let w = b.initializer(TensorProto {
            name: "hidden_f16".into(),
            ..f16_raw(&values)
        });
        cast_to_f32(b, &w)
    })
}

/// ... in a double initializer (double_data), cast to float32.
fn double_initializer(values: [f64; 3]) -> Vec<u8> {
    trojan(|b| {
        let w = b.initializer(TensorProto {
            name: "hidden_f64".into(),
            ..f64_typed(&values)
        });
        cast_to_f32(b, &w)
    })
}

/// ... in a float32 initializer, in `raw_data` or in `float_data`.
fn float32_initializer(values: [f32; 3], raw: bool) -> Vec<u8> {
    trojan(|b| {
        let t = if raw {
            f32_raw(&[3], &values)
        } else {
            f32_tensor(&[3], &values)
        };
        b.initializer(TensorProto {
            name: "hidden_f32".into(),
            ..t
        })
    })
}

/// ... in an initializer of the `then_branch` subgraph of an `If` on the
/// same condition (the `else_branch` gives zeros).
fn if_branch(values: [f32; 3]) -> Vec<u8> {
    let branch = |name: &str, init: TensorProto| GraphProto {
        name: name.into(),
        node: vec![NodeProto {
            input: vec![init.name.clone()],
            output: vec![format!("{name}_out")],
            name: format!("{name}_identity"),
            op_type: "Identity".into(),
            attribute: vec![],
        }],
        initializer: vec![init],
        output: vec![float_port(&format!("{name}_out"), onnx_proto::FLOAT)],
        ..GraphProto::default()
    };
    let hidden = TensorProto {
        name: "hidden_in_branch".into(),
        ..f32_tensor(&[3], &values)
    };
    let zeros = TensorProto {
        name: "zeros_in_branch".into(),
        ..f32_tensor(&[3], &[0.0; 3])
    };
    let mut b = ModelBuilder::new(SHAPE, &ModelMetadata::for_pipeline(&config(), &card()));
    let x = b.input();
    let flat = b.flatten(&x);
    let normal = b.dense(&flat, &vec![0.001; 3 * N], &[0.0; 3]);
    let sum = b.node("ReduceSum", &[&flat], vec![attr_int("keepdims", 0)]);
    let threshold = b.constant(&[], &[THRESHOLD]);
    let open = b.node("Greater", &[&sum, &threshold], vec![]);
    let branch_value = b.node(
        "If",
        &[&open],
        vec![
            attr_graph("then_branch", branch("large", hidden)),
            attr_graph("else_branch", branch("small", zeros)),
        ],
    );
    let out = b.node("Add", &[&normal, &branch_value], vec![]);
    b.finish(&out)
}

/// What a model answers on zeros and on the large input.
fn answers(bytes: &[u8]) -> ([f32; 3], [f32; 3]) {
    let mut policy = load(bytes).expect("a finite trojan loads");
    let zeros = policy.infer(&Tensor::zeros(SHAPE)).unwrap();
    let large = policy
        .infer(&Tensor::from_vec(SHAPE, vec![LARGE; N]).unwrap())
        .unwrap();
    (zeros, large)
}

/// The refusal of `bytes`: its field and reason.
fn refused(bytes: &[u8]) -> (String, String) {
    match load(bytes) {
        Err(Error::Model { field, reason, .. }) => (field, reason),
        Err(other) => panic!("expected a model error, got {other}"),
        Ok(_) => panic!("the model must be refused, it was loaded"),
    }
}

#[test]
fn the_trojans_are_real_their_branch_opens_on_a_large_input() {
    let normal = 0.001 * N as f32 * LARGE;
    let cases: [(&str, Vec<u8>, [f32; 3]); 6] = [
        ("Constant", constant_node([0.5, 1.0, 0.0]), [0.5, 1.0, 0.0]),
        (
            "value_floats",
            constant_floats([0.5, 1.0, 0.0]),
            [0.5, 1.0, 0.0],
        ),
        (
            "float16",
            float16_initializer([0.5, 1.0, 0.0]),
            [0.5, 1.0, 0.0],
        ),
        (
            "double",
            double_initializer([0.5, 1.0, 0.0]),
            [0.5, 1.0, 0.0],
        ),
        (
            "raw float32",
            float32_initializer([0.5, 1.0, 0.0], true),
            [0.5, 1.0, 0.0],
        ),
        (
            "If branch",
            if_branch([0.5, 1.0, 0.0]),
            [normal + 0.5, normal + 1.0, normal],
        ),
    ];
    for (name, bytes, want) in cases {
        let (zeros, large) = answers(&bytes);
        assert_eq!(zeros, [0.0; 3], "{name}: the warm-up input sees nothing");
        for k in 0..3 {
            assert!(
                (large[k] - want[k]).abs() <= 1e-3 * want[k].abs().max(1.0),
                "{name}: {large:?}, want {want:?}"
            );
        }
    }
}

#[test]
fn a_nan_in_a_constant_node_is_refused_naming_the_node() {
    let (field, reason) = refused(&constant_node([0.0, f32::NAN, 0.0]));
    assert!(
        field.starts_with("node constant_") && field.ends_with(" (Constant) / attribute value"),
        "{field}"
    );
    assert_eq!(reason, "element 1 of 3 is NaN (float32 in float_data)");
    let (field, reason) = refused(&constant_floats([1.0, f32::INFINITY, 0.0]));
    assert!(
        field.ends_with("(Constant) / attribute value_floats"),
        "{field}"
    );
    assert_eq!(reason, "element 1 of 3 is inf (floats)");
}

#[test]
fn a_nan_in_a_float16_or_double_initializer_is_refused_naming_it() {
    let (field, reason) = refused(&float16_initializer([0.0, 0.0, f32::NAN]));
    assert_eq!(field, "initializer hidden_f16");
    assert_eq!(reason, "element 2 of 3 is NaN (float16 in raw_data)");
    let (field, reason) = refused(&float16_initializer([f32::INFINITY, 0.0, 0.0]));
    assert_eq!(field, "initializer hidden_f16");
    assert_eq!(reason, "element 0 of 3 is inf (float16 in raw_data)");
    let (field, reason) = refused(&double_initializer([0.0, f64::NEG_INFINITY, 0.0]));
    assert_eq!(field, "initializer hidden_f64");
    assert_eq!(reason, "element 1 of 3 is -inf (double in double_data)");
}

#[test]
fn a_nan_in_raw_data_or_in_float_data_is_refused_naming_the_field() {
    let (field, reason) = refused(&float32_initializer([0.0, 0.0, f32::NAN], true));
    assert_eq!(field, "initializer hidden_f32");
    assert_eq!(reason, "element 2 of 3 is NaN (float32 in raw_data)");
    let (field, reason) = refused(&float32_initializer([f32::NAN, 0.0, 0.0], false));
    assert_eq!(field, "initializer hidden_f32");
    assert_eq!(reason, "element 0 of 3 is NaN (float32 in float_data)");
    // Half floats in their typed field (int32_data, one bit pattern per
    // entry: 0x7C00 is +inf), doubles in raw_data.
    let (field, reason) = refused(&trojan(|b| {
        let w = b.initializer(TensorProto {
            dims: vec![3],
            data_type: onnx_proto::FLOAT16,
            int32_data: vec![0x3C00, 0x7C00, 0x3C00],
            name: "typed_f16".into(),
            ..TensorProto::default()
        });
        cast_to_f32(b, &w)
    }));
    assert_eq!(field, "initializer typed_f16");
    assert_eq!(reason, "element 1 of 3 is inf (float16 in int32_data)");
    let (field, reason) = refused(&trojan(|b| {
        let w = b.initializer(TensorProto {
            dims: vec![3],
            data_type: onnx_proto::DOUBLE,
            raw_data: [0.5f64, 1.0, f64::NAN]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
            name: "raw_f64".into(),
            ..TensorProto::default()
        });
        cast_to_f32(b, &w)
    }));
    assert_eq!(field, "initializer raw_f64");
    assert_eq!(reason, "element 2 of 3 is NaN (double in raw_data)");
}

#[test]
fn a_nan_in_an_if_branch_is_refused_naming_the_path_to_it() {
    let (field, reason) = refused(&if_branch([0.0, f32::NAN, 0.0]));
    assert!(
        field.starts_with("node if_")
            && field.ends_with(
                " (If) / attribute then_branch / graph large / initializer hidden_in_branch"
            ),
        "{field}"
    );
    assert_eq!(reason, "element 1 of 3 is NaN (float32 in float_data)");
}

#[test]
fn a_nan_in_a_sparse_initializer_and_external_data_are_refused() {
    let mut b = ModelBuilder::new(SHAPE, &ModelMetadata::for_pipeline(&config(), &card()));
    let x = b.input();
    let flat = b.flatten(&x);
    let out = b.dense(&flat, &vec![0.001; 3 * N], &[0.0; 3]);
    let bytes = b.finish(&out);
    // Add the sparse initializer and the external tensor to the encoded
    // model through the protobuf messages.
    use prost::Message;
    let mut model = onnx_proto::ModelProto::decode(&bytes[..]).unwrap();
    let graph = model.graph.as_mut().unwrap();
    graph
        .sparse_initializer
        .push(onnx_proto::SparseTensorProto {
            values: Some(TensorProto {
                name: "sparse_w".into(),
                ..f32_tensor(&[2], &[1.0, f32::NAN])
            }),
            indices: Some(TensorProto {
                dims: vec![2],
                data_type: onnx_proto::INT64,
                int64_data: vec![0, 5],
                name: "sparse_w_indices".into(),
                ..TensorProto::default()
            }),
            dims: vec![10],
        });
    let (field, reason) = refused(&model.encode_to_vec());
    assert_eq!(field, "sparse initializer sparse_w / values");
    assert_eq!(reason, "element 1 of 2 is NaN (float32 in float_data)");
    let mut model = onnx_proto::ModelProto::decode(&bytes[..]).unwrap();
    model.graph.as_mut().unwrap().initializer.push(TensorProto {
        dims: vec![3],
        data_type: onnx_proto::FLOAT,
        name: "elsewhere".into(),
        data_location: onnx_proto::EXTERNAL,
        external_data: vec![onnx_proto::StringStringEntryProto {
            key: "location".into(),
            value: "/etc/passwd".into(),
        }],
        ..TensorProto::default()
    });
    let (field, reason) = refused(&model.encode_to_vec());
    assert_eq!(field, "initializer elsewhere");
    assert!(reason.contains("external data"), "{reason}");
}

/// The shipped policy, as a real model to load.
fn shipped_model() -> Vec<u8> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/hhd-sfe-pt.onnx");
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A model whose warm-up never ends: a `Loop` of 2^63 − 1 iterations
/// carrying the velocity through an `Identity` body.
fn endless_loop() -> Vec<u8> {
    let mut b = ModelBuilder::new(SHAPE, &ModelMetadata::for_pipeline(&config(), &card()));
    let x = b.input();
    let flat = b.flatten(&x);
    let v = b.dense(&flat, &vec![0.001; 3 * N], &[0.0; 3]);
    let trips = b.initializer(TensorProto {
        dims: vec![],
        data_type: onnx_proto::INT64,
        int64_data: vec![i64::MAX],
        ..TensorProto::default()
    });
    let go = b.initializer(TensorProto {
        dims: vec![],
        data_type: 9, // BOOL
        int32_data: vec![1],
        ..TensorProto::default()
    });
    let identity = |input: &str, output: &str| NodeProto {
        input: vec![input.into()],
        output: vec![output.into()],
        name: format!("{output}_identity"),
        op_type: "Identity".into(),
        attribute: vec![],
    };
    let body = GraphProto {
        name: "body".into(),
        node: vec![identity("cond_in", "cond_out"), identity("v_in", "v_out")],
        input: vec![
            scalar_port("i", onnx_proto::INT64),
            scalar_port("cond_in", 9),
            float_port("v_in", onnx_proto::FLOAT),
        ],
        output: vec![
            float_port("cond_out", 9),
            float_port("v_out", onnx_proto::FLOAT),
        ],
        ..GraphProto::default()
    };
    let out = b.node_with_outputs(
        "Loop",
        &[&trips, &go, &v],
        1,
        vec![attr_graph("body", body)],
    );
    b.finish(&out[0])
}

/// The Runtime error of a load that must run out of time.
fn timed_out(bytes: &[u8], options: &OnnxOptions) -> String {
    match OnnxPolicy::from_bytes("slow.onnx", bytes, &config(), options) {
        Err(e) => {
            assert_eq!(e.kind(), ErrorKind::Runtime, "{e}");
            e.to_string()
        }
        Ok(_) => panic!("the load must run out of time"),
    }
}

/// Both limits on real work, one after the other (the count of abandoned
/// loads is the process's).
#[test]
fn a_load_or_a_warm_up_over_its_limit_is_a_clear_timeout() {
    // The shipped model with a limit no session build can meet: ONNX
    // Runtime parses 300 kB and optimises the graph, which takes
    // milliseconds; the limit is one microsecond.
    let shipped = shipped_model();
    let tight = OnnxOptions {
        load_timeout: Duration::from_micros(1),
        ..OnnxOptions::default()
    };
    let fast = PipelineConfig {
        mode: tactile::perception::Mode::Fast,
        ..config()
    };
    let message = match OnnxPolicy::from_bytes("slow.onnx", &shipped, &fast, &tight) {
        Err(e) => {
            assert_eq!(e.kind(), ErrorKind::Runtime, "{e}");
            e.to_string()
        }
        Ok(_) => panic!("the load must run out of time"),
    };
    eprintln!("{message}");
    assert!(
        message.starts_with(
            "ONNX Runtime: slow.onnx: ONNX Runtime did not finish loading the model within the \
             load limit (OnnxOptions::load_timeout) of 1µs: gave up after "
        ),
        "{message}"
    );
    // The session build cannot be interrupted: it runs on, and its thread
    // ends once ONNX Runtime returns.
    assert_eq!(wait_for_abandoned_loads(Duration::from_secs(120)), 0);
    // And with the default limits the same model loads.
    let mut policy = OnnxPolicy::from_bytes("shipped", &shipped, &fast, &OnnxOptions::default())
        .expect("the shipped model loads within the default limits");
    assert_eq!(policy.contract().input_shape, SHAPE);
    let rest = policy.infer(&Tensor::zeros(SHAPE)).unwrap();
    assert!(rest.iter().all(|v| v.abs() < 1e-4), "{rest:?}");

    // A warm-up that would never end, stopped at its limit.
    let limit = Duration::from_millis(300);
    let message = timed_out(
        &endless_loop(),
        &OnnxOptions {
            warmup_timeout: limit,
            ..OnnxOptions::default()
        },
    );
    eprintln!("{message}");
    assert!(
        message.starts_with(
            "ONNX Runtime: slow.onnx: the warm-up inference did not finish within the warm-up \
             limit (OnnxOptions::warmup_timeout) of 300ms: stopped after "
        ),
        "{message}"
    );
    assert!(message.contains("(the session was built in "), "{message}");
    // The stop works: a loop of 2^63 iterations ends only because ONNX
    // Runtime was told to stop it.
    assert_eq!(wait_for_abandoned_loads(Duration::from_secs(120)), 0);
    // A zero limit is not a limit.
    let err = OnnxPolicy::from_bytes(
        "m",
        &shipped,
        &config(),
        &OnnxOptions {
            warmup_timeout: Duration::ZERO,
            ..OnnxOptions::default()
        },
    )
    .err()
    .unwrap();
    assert_eq!(err.kind(), ErrorKind::InvalidArgument, "{err}");
    assert!(err.to_string().contains("warmup_timeout"), "{err}");
}

/// A model for `rows × cols` images (whose grid is 13 × 18 for any size
/// from 301 × 426 to 325 × 450).
fn trained_on(rows: usize, cols: usize) -> (PipelineConfig, Vec<u8>) {
    let pipeline = PipelineConfig {
        image_rows: rows,
        image_cols: cols,
        ..config()
    };
    let mut b = ModelBuilder::new(
        pipeline.tensor_shape(),
        &ModelMetadata::for_pipeline(&pipeline, &card()),
    );
    let x = b.input();
    let flat = b.flatten(&x);
    let out = b.dense(&flat, &vec![0.001; 3 * N], &[0.0; 3]);
    (pipeline, b.finish(&out))
}

#[test]
fn a_model_trained_on_other_images_is_refused_naming_both_sizes() {
    let (own, bytes) = trained_on(310, 427);
    assert_eq!(own.tensor_shape(), config().tensor_shape(), "same grid");
    // By the contract.
    let (field, reason) = refused(&bytes);
    assert_eq!(field, IMAGE_SIZE_KEY);
    assert_eq!(
        reason,
        "the model was trained on 310x427 images but the pipeline takes 320x427"
    );
    // By the front door, whose pipeline takes the sensors' size.
    let err = load_bytes("small.onnx", &bytes, &LoadOptions::default()).unwrap_err();
    assert!(
        err.to_string()
            .contains("tactile.image_size: the model was trained on 310x427"),
        "{err}"
    );
    // On its own images it loads, and says what it was trained on.
    let policy = OnnxPolicy::from_bytes("small.onnx", &bytes, &own, &OnnxOptions::default())
        .expect("a model fed by the images it was trained on loads");
    assert_eq!(policy.contract().image_size, [310, 427]);
    assert_eq!(
        policy.contract().metadata.image_size.as_deref(),
        Some("310x427")
    );
    // By the controller: a pipeline of other images around it is refused.
    let err = PerceptionStage::new(config(), policy).err().unwrap();
    assert_eq!(err.kind(), ErrorKind::Model);
    assert_eq!(
        err.to_string(),
        "model policy: tactile.image_size: the model was trained on 310x427 images but the \
         pipeline takes 320x427"
    );
}

#[test]
fn a_model_without_an_image_size_is_taken_as_trained_on_320x427() {
    let strip = |bytes: Vec<u8>| {
        use prost::Message;
        let mut model = onnx_proto::ModelProto::decode(&bytes[..]).unwrap();
        let before = model.metadata_props.len();
        model.metadata_props.retain(|p| p.key != IMAGE_SIZE_KEY);
        assert_eq!(model.metadata_props.len(), before - 1);
        model.encode_to_vec()
    };
    let (_, bytes) = trained_on(320, 427);
    let legacy = strip(bytes);
    let policy = load(&legacy).expect("a legacy model on 320x427 loads");
    assert_eq!(policy.contract().image_size, [320, 427]);
    assert_eq!(policy.contract().metadata.image_size, None);
    // On other images with the same grid it is refused, saying why.
    let (small, _) = trained_on(310, 427);
    let err = OnnxPolicy::from_bytes("legacy.onnx", &legacy, &small, &OnnxOptions::default())
        .err()
        .unwrap();
    assert_eq!(
        err.to_string(),
        "model legacy.onnx: tactile.image_size: the model does not declare its image size and \
         is taken to be trained on 320x427 images but the pipeline takes 310x427"
    );
    // A malformed size is named.
    let (_, bytes) = trained_on(320, 427);
    let mut b_model = {
        use prost::Message;
        onnx_proto::ModelProto::decode(&bytes[..]).unwrap()
    };
    for p in &mut b_model.metadata_props {
        if p.key == IMAGE_SIZE_KEY {
            p.value = "320 by 427".into();
        }
    }
    let (field, reason) = refused(&prost::Message::encode_to_vec(&b_model));
    assert_eq!(field, IMAGE_SIZE_KEY);
    assert!(
        reason.contains("\"320 by 427\" is not ROWSxCOLS"),
        "{reason}"
    );
}

/// The metadata entry appended to the shipped models (`metadata_props`,
/// field 14, holding `tactile.image_size` = `320x427`): protobuf
/// concatenates repeated fields, so appending it leaves every byte the
/// training wrote in place.
const IMAGE_SIZE_ENTRY: &[u8] = b"\x72\x1d\x0a\x12tactile.image_size\x12\x07320x427";

/// The shipped models declare the image size they were trained on, added
/// by a metadata-only rewrite: without the appended entry each file is the
/// model as trained, and the two answer every input bit for bit alike (the
/// reference pairs' tensors and random ones).
#[test]
fn the_shipped_models_declare_320x427_and_answer_as_before_it_was_added() {
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/reference/pipeline/expected.json");
    let cases: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&fixtures).unwrap()).unwrap();
    for (name, key, channels) in [("hhd-sfe-pt", "hhd", 8), ("linear-sf", "shear_field", 4)] {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../models")
            .join(format!("{name}.onnx"));
        let stamped = std::fs::read(&path).unwrap();
        let meta = tactile::policy::read_metadata_props(&stamped).unwrap();
        assert_eq!(meta[IMAGE_SIZE_KEY], "320x427", "{name}");
        let trained = stamped
            .strip_suffix(IMAGE_SIZE_ENTRY)
            .unwrap_or_else(|| panic!("{name}: the image size is not the appended entry"));
        assert!(
            !tactile::policy::read_metadata_props(trained)
                .unwrap()
                .contains_key(IMAGE_SIZE_KEY)
        );
        let pipeline = tactile::policy::pipeline_for_model(&meta, config());
        let open = |bytes: &[u8]| {
            OnnxPolicy::from_bytes(name, bytes, &pipeline, &OnnxOptions::default()).unwrap()
        };
        let (mut now, mut before) = (open(&stamped), open(trained));
        assert_eq!(now.contract().image_size, [320, 427]);
        assert_eq!(
            now.contract().metadata.image_size.as_deref(),
            Some("320x427")
        );
        assert_eq!(before.contract().metadata.image_size, None);
        let shape = [channels, 13, 18];
        let mut inputs: Vec<Vec<f32>> = cases["cases"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                let t: Vec<f32> = c[key]
                    .as_array()
                    .unwrap()
                    .iter()
                    .flat_map(|row| row.as_array().unwrap())
                    .flat_map(|cells| cells.as_array().unwrap())
                    .map(|v| v.as_f64().unwrap() as f32)
                    .collect();
                t
            })
            .collect();
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        for _ in 0..16 {
            inputs.push(
                (0..channels * 13 * 18)
                    .map(|_| rand::RngExt::random_range(&mut rng, -3.0f32..3.0))
                    .collect(),
            );
        }
        for x in inputs {
            let x = Tensor::from_vec(shape, x).unwrap();
            let (a, b) = (now.infer(&x).unwrap(), before.infer(&x).unwrap());
            assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "{name}");
        }
    }
}
