//! The ONNX Runtime policy, through `ort` with the library loaded at run
//! time (the setup script puts it in `.deps/`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::{HasSelectedOutputs, OutputSelector, RunOptions, Session};
use ort::value::{Tensor as OrtTensor, TensorElementType, TensorRef, ValueType};
use prost::Message;

use super::contract::{ModelContract, Port};
use super::onnx_proto::{FLOAT, ModelProto};
use super::{Policy, Velocity};
use crate::error::{Error, Result};
use crate::perception::{PipelineConfig, Tensor};

/// Where the setup script installs the library, in a checkout.
const SETUP_LIBRARY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../.deps/onnxruntime/lib/libonnxruntime.so"
);

/// How to run a model.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OnnxOptions {
    /// The ONNX Runtime shared library (it must exist: no other is tried);
    /// `None` looks in `ORT_DYLIB_PATH`, then in the folder the setup
    /// script fills.
    pub library: Option<PathBuf>,
    /// Threads inside one operator. 1 keeps the control path predictable.
    pub intra_threads: usize,
}

impl Default for OnnxOptions {
    fn default() -> Self {
        OnnxOptions {
            library: None,
            intra_threads: 1,
        }
    }
}

/// Finds the ONNX Runtime library: `configured` if given (and only it),
/// else `ORT_DYLIB_PATH`, then the setup script's folder.
///
/// Errors: a configured library that is not there, naming it (a
/// configuration that names a library is not silently replaced by
/// another); none of the others exists; both [`crate::ErrorKind::Runtime`],
/// saying where it looked.
pub fn find_onnxruntime(configured: Option<&Path>) -> Result<PathBuf> {
    if let Some(path) = configured {
        if path.is_file() {
            return Ok(path.to_path_buf());
        }
        return Err(Error::Runtime {
            reason: format!(
                "the configured ONNX Runtime library {} is not a file",
                path.display()
            ),
        });
    }
    let mut looked = Vec::new();
    let env = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from);
    let candidates = [
        env.map(|p| ("ORT_DYLIB_PATH", p)),
        Some(("setup folder", PathBuf::from(SETUP_LIBRARY))),
    ];
    for (source, path) in candidates.into_iter().flatten() {
        if path.is_file() {
            return Ok(path);
        }
        looked.push(format!("{source}: {}", path.display()));
    }
    Err(Error::Runtime {
        reason: format!(
            "ONNX Runtime library not found (looked in {}); run scripts/setup.sh or set ORT_DYLIB_PATH",
            looked.join("; ")
        ),
    })
}

/// The metadata properties (`metadata_props`) a model file declares, as
/// they are, without loading it into ONNX Runtime or checking them: what a
/// tool needs to pick the pipeline to check the model against.
///
/// Errors: the bytes are not an ONNX model ([`crate::ErrorKind::Model`],
/// field `file`).
pub fn read_metadata_props(bytes: &[u8]) -> Result<HashMap<String, String>> {
    let proto = ModelProto::decode(bytes).map_err(|e| Error::Model {
        model: "model".into(),
        field: "file".into(),
        reason: format!("not an ONNX model: {e}"),
    })?;
    Ok(proto
        .metadata_props
        .into_iter()
        .map(|p| (p.key, p.value))
        .collect())
}

/// The process's ONNX Runtime environment. ONNX Runtime allows one per
/// process: the library of the first successful load is the one used.
fn environment(library: &Path) -> Result<&'static ort::environment::Environment> {
    static ENV: OnceLock<std::result::Result<ort::environment::Environment, String>> =
        OnceLock::new();
    ENV.get_or_init(|| {
        ort::init_from(library)
            .map_err(|e| format!("cannot load {}: {e}", library.display()))?
            .with_name("libtactile")
            .build()
            .map_err(|e| format!("cannot start ONNX Runtime from {}: {e}", library.display()))
    })
    .as_ref()
    .map_err(|reason| Error::Runtime {
        reason: reason.clone(),
    })
}

/// The batch-1 path: an input and an output tensor owned by ONNX Runtime,
/// made once at load, so a warm [`Policy::infer`] allocates nothing on the
/// Rust heap.
///
/// Each call copies the input into `input`'s buffer and runs with `input`
/// passed by reference and the output preallocated in `options`. Why this
/// and not an `IoBinding`, and why it sees each call's data (ort
/// 2.0.0-rc.15):
/// - `input` is made by `Tensor::new`, so `ort` marks it upgradable and
///   never clones it when it is passed (`IoBinding::bind_input` would not
///   either: it copies only values built on borrowed memory). What
///   `OrtRun` reads is `input`'s own buffer, which this call has just
///   written.
/// - `Session::run_binding` wraps every bound output in a new `Value` on
///   each run (two `Arc` allocations), measured at 2 allocations per call;
///   `run_with_options` with a preallocated output hands back the very
///   value it was given (an `Arc` clone) and gathers its names and
///   pointers in stack buffers, so nothing is allocated.
/// - The preallocated output is passed to `OrtRun` as the fetch, which
///   ONNX Runtime writes this run's result into; the test
///   `policy_zero_alloc` checks 50 different inputs give their own outputs.
struct Single {
    /// `[1, C, H, W]`.
    input: OrtTensor<f32>,
    /// Selects `velocity`, preallocated as `[1, 3]`.
    options: RunOptions<HasSelectedOutputs>,
}

/// A policy run by ONNX Runtime. A warm [`Policy::infer`] (batch 1) allocates
/// nothing on the Rust heap; [`Policy::infer_batch`] allocates its tensors.
pub struct OnnxPolicy {
    // Declared before `session` so it is dropped first.
    single: Single,
    session: Session,
    contract: ModelContract,
    model: String,
}

impl OnnxPolicy {
    /// Loads `path`, checks its contract against `pipeline`, and warms it
    /// up with one inference on zeros.
    ///
    /// Errors: the library or the file cannot be loaded
    /// ([`crate::ErrorKind::Runtime`], [`crate::ErrorKind::Io`]); the model
    /// breaks the contract ([`crate::ErrorKind::Model`], naming the field);
    /// the warm-up output is not finite.
    pub fn load(
        path: impl AsRef<Path>,
        pipeline: &PipelineConfig,
        options: &OnnxOptions,
    ) -> Result<Self> {
        let path = path.as_ref();
        let model = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|error| Error::Io {
            path: path.to_owned(),
            error,
        })?;
        Self::from_bytes(&model, &bytes, pipeline, options)
    }

    /// As [`OnnxPolicy::load`], from the model's bytes; `model` names it in errors.
    pub fn from_bytes(
        model: &str,
        bytes: &[u8],
        pipeline: &PipelineConfig,
        options: &OnnxOptions,
    ) -> Result<Self> {
        let refuse = |field: &str, reason: String| Error::Model {
            model: model.to_string(),
            field: field.to_string(),
            reason,
        };
        if options.intra_threads == 0 {
            return Err(Error::invalid(
                "intra_threads",
                "must be at least 1".to_string(),
            ));
        }
        // Our own decoding catches what the runtime would only show as NaN
        // at run time: non-finite weights.
        let proto = ModelProto::decode(bytes)
            .map_err(|e| refuse("file", format!("not an ONNX model: {e}")))?;
        if let Some(graph) = &proto.graph {
            for init in &graph.initializer {
                let bad = if init.data_type == FLOAT {
                    init.float_data.iter().any(|v| !v.is_finite())
                        || init
                            .raw_data
                            .chunks_exact(4)
                            .any(|b| !f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite())
                } else {
                    false
                };
                if bad {
                    return Err(refuse(
                        &format!("initializer {}", init.name),
                        "contains NaN or infinite weights".into(),
                    ));
                }
            }
        }
        let library = find_onnxruntime(options.library.as_deref())?;
        let env = environment(&library)?;
        let runtime = |what: &str, e: ort::Error| Error::Runtime {
            reason: format!("{model}: {what}: {e}"),
        };
        let session = Session::builder(env)
            .map_err(|e| runtime("session builder", e))?
            .with_intra_threads(options.intra_threads)
            .map_err(|e| runtime("intra-op threads", e.into()))?
            .with_inter_threads(1)
            .map_err(|e| runtime("inter-op threads", e.into()))?
            .commit_from_memory(bytes)
            .map_err(|e| refuse("file", format!("ONNX Runtime cannot load it: {e}")))?;
        let port = |o: &ort::value::Outlet| match o.dtype() {
            ValueType::Tensor { ty, shape, .. } => Port {
                name: o.name().to_string(),
                is_f32: *ty == TensorElementType::Float32,
                dims: shape.to_vec(),
            },
            _ => Port {
                name: o.name().to_string(),
                is_f32: false,
                dims: vec![],
            },
        };
        let inputs: Vec<Port> = session.inputs().iter().map(port).collect();
        let outputs: Vec<Port> = session.outputs().iter().map(port).collect();
        let meta = session.metadata().map_err(|e| runtime("metadata", e))?;
        let mut metadata = HashMap::new();
        for key in super::metadata_keys() {
            if let Some(value) = meta.custom(key) {
                metadata.insert(key.to_string(), value);
            }
        }
        drop(meta);
        let contract = ModelContract::check(model, &inputs, &outputs, &metadata, pipeline)?;
        let [c, h, w] = contract.input_shape;
        let input = OrtTensor::<f32>::new(session.allocator(), [1, c, h, w])
            .map_err(|e| runtime("input tensor", e))?;
        let output = OrtTensor::<f32>::new(session.allocator(), [1usize, 3])
            .map_err(|e| runtime("output tensor", e))?;
        let options = RunOptions::new()
            .map_err(|e| runtime("run options", e))?
            .with_outputs(
                OutputSelector::no_default()
                    .with(super::OUTPUT_NAME)
                    .preallocate(super::OUTPUT_NAME, output),
            );
        let mut policy = OnnxPolicy {
            single: Single { input, options },
            session,
            contract,
            model: model.to_string(),
        };
        let zeros = Tensor::zeros(policy.contract.input_shape);
        policy.infer(&zeros).map_err(|e| match e {
            Error::NonFinite { .. } => refuse(
                "weights",
                "the warm-up inference on zeros gave a non-finite velocity".into(),
            ),
            other => other,
        })?;
        Ok(policy)
    }

    fn run(&mut self, data: &[f32], n: usize, out: &mut Vec<Velocity>) -> Result<()> {
        let [c, h, w] = self.contract.input_shape;
        let model = &self.model;
        let runtime = |e: ort::Error| Error::Runtime {
            reason: format!("{model}: inference: {e}"),
        };
        let input = TensorRef::from_array_view(([n, c, h, w], data)).map_err(runtime)?;
        let outputs = self
            .session
            .run(ort::inputs![super::INPUT_NAME => input])
            .map_err(runtime)?;
        let (shape, values) = outputs[super::OUTPUT_NAME]
            .try_extract_tensor::<f32>()
            .map_err(runtime)?;
        if **shape != [n as i64, 3] {
            return Err(Error::shape(
                "policy output",
                format!("[{n}, 3]"),
                format!("{:?}", &**shape),
            ));
        }
        if values.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "policy velocity",
            });
        }
        out.extend(values.chunks_exact(3).map(|v| [v[0], v[1], v[2]]));
        Ok(())
    }
}

impl Policy for OnnxPolicy {
    fn contract(&self) -> &ModelContract {
        &self.contract
    }

    fn infer(&mut self, tactile: &Tensor) -> Result<Velocity> {
        crate::fault_injection::check(crate::fault_injection::Stage::Policy);
        if tactile.shape() != self.contract.input_shape {
            return Err(Error::shape(
                "policy input",
                format!("{:?}", self.contract.input_shape),
                format!("{:?}", tactile.shape()),
            ));
        }
        let model = &self.model;
        let runtime = |e: ort::Error| Error::Runtime {
            reason: format!("{model}: inference: {e}"),
        };
        let (_, data) = self
            .single
            .input
            .try_extract_tensor_mut::<f32>()
            .map_err(runtime)?;
        if data.len() != tactile.as_slice().len() {
            return Err(Error::Internal(
                "the preallocated policy input has another length",
            ));
        }
        data.copy_from_slice(tactile.as_slice());
        let outputs = self
            .session
            .run_with_options(ort::inputs![&self.single.input], &self.single.options)
            .map_err(runtime)?;
        let output = outputs
            .get(super::OUTPUT_NAME)
            .ok_or(Error::Internal("policy gave no velocity"))?;
        let (shape, values) = output.try_extract_tensor::<f32>().map_err(runtime)?;
        let (true, &[vx, vy, vz]) = (**shape == [1, 3], values) else {
            return Err(Error::shape(
                "policy output",
                "[1, 3]",
                format!("{:?}", &**shape),
            ));
        };
        let v = [vx, vy, vz];
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite {
                what: "policy velocity",
            });
        }
        Ok(v)
    }

    fn infer_batch(&mut self, tensors: &[f32], n: usize) -> Result<Vec<Velocity>> {
        let len = self.contract.input_len();
        if n == 0 || tensors.len() != n * len {
            return Err(Error::shape(
                "policy batch",
                format!("{n} x {len} values (n >= 1)"),
                format!("{} values", tensors.len()),
            ));
        }
        let mut out = Vec::with_capacity(n);
        self.run(tensors, n, &mut out)?;
        Ok(out)
    }
}
