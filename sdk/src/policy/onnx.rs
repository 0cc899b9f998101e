//! The ONNX Runtime policy, through `ort` with the library loaded at run
//! time (the setup script puts it in `.deps/`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock, PoisonError};
use std::time::{Duration, Instant};

use ort::session::{HasSelectedOutputs, OutputSelector, RunOptions, Session};
use ort::value::{Tensor as OrtTensor, TensorElementType, TensorRef, ValueType};
use prost::Message;

use super::contract::{ModelContract, Port};
use super::onnx_proto::ModelProto;
use super::{Policy, Velocity};
use crate::error::{Error, Result};
use crate::perception::{PipelineConfig, Tensor};
use crate::sync::{Condvar, Mutex};

/// Where the setup script installs the library, in a checkout.
const SETUP_LIBRARY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../.deps/onnxruntime/lib/libonnxruntime.so"
);

/// How to run a model.
///
/// Loading has two time limits, each measured from the start of its step:
/// ONNX Runtime building the session ([`OnnxOptions::load_timeout`]:
/// parsing, graph optimisation, memory planning) and the warm-up
/// inference on zeros ([`OnnxOptions::warmup_timeout`]). Both run on a
/// thread of their own that the load waits for. When a limit runs out the
/// load returns an error at once and gives the work up:
///
/// - a warm-up is told to stop (ONNX Runtime's terminate flag, which it
///   checks between operators and loop iterations) and its thread ends
///   soon after;
/// - a session being built cannot be interrupted: ONNX Runtime offers no
///   way to. Its thread runs on until ONNX Runtime returns, holding a core
///   and the model's memory, and then drops the session without running
///   it.
///
/// While [`MAX_ABANDONED_LOADS`] such threads are still running, a new load
/// is refused ([`crate::ErrorKind::Runtime`]), so a model that never loads
/// cannot pile up threads; [`abandoned_loads`] counts them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OnnxOptions {
    /// The ONNX Runtime shared library (it must exist: no other is tried);
    /// `None` looks in `ORT_DYLIB_PATH`, then in the folder the setup
    /// script fills.
    pub library: Option<PathBuf>,
    /// Threads inside one operator. 1 keeps the control path predictable.
    pub intra_threads: usize,
    /// Longest ONNX Runtime may take to build the session. Default 60 s:
    /// the shipped models take a few milliseconds, and a run under
    /// valgrind a few seconds.
    pub load_timeout: Duration,
    /// Longest the warm-up (one inference on zeros, then one through the
    /// batch-1 path) may take. Default 10 s: the shipped models take well
    /// under a millisecond per inference.
    pub warmup_timeout: Duration,
}

impl Default for OnnxOptions {
    fn default() -> Self {
        OnnxOptions {
            library: None,
            intra_threads: 1,
            load_timeout: Duration::from_secs(60),
            warmup_timeout: Duration::from_secs(10),
        }
    }
}

/// At most this many loads given up on ([`OnnxOptions`]) may still be
/// running before new loads are refused.
pub const MAX_ABANDONED_LOADS: usize = 4;

/// Loads given up on whose thread is still running, and its change.
static ABANDONED: Mutex<usize> = Mutex::new(0);
static ABANDONED_CHANGED: Condvar = Condvar::new();

/// How many loads that ran out of time are still running in ONNX Runtime
/// ([`OnnxOptions`]).
pub fn abandoned_loads() -> usize {
    *ABANDONED.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Waits up to `limit` for every load that ran out of time to end; returns
/// how many are still running (0: all ended).
pub fn wait_for_abandoned_loads(limit: Duration) -> usize {
    let started = Instant::now();
    let mut count = ABANDONED.lock().unwrap_or_else(PoisonError::into_inner);
    while *count > 0 {
        let left = limit.saturating_sub(started.elapsed());
        if left.is_zero() {
            break;
        }
        count = ABANDONED_CHANGED
            .wait_timeout(count, left)
            .unwrap_or_else(PoisonError::into_inner)
            .0;
    }
    *count
}

/// What the loading thread needs, owned (the caller may return first).
struct LoadJob {
    model: String,
    bytes: Vec<u8>,
    pipeline: PipelineConfig,
    intra_threads: usize,
    env: &'static ort::environment::Environment,
}

/// Where the loading thread and the waiting caller meet.
struct Handoff {
    stage: Mutex<Stage>,
    changed: Condvar,
}

enum Stage {
    /// ONNX Runtime is building the session.
    Loading,
    /// The session was built in `load_took`; the warm-up runs since `since`
    /// and stops when `stop` is terminated.
    WarmingUp {
        load_took: Duration,
        since: Instant,
        stop: Arc<RunOptions>,
    },
    /// The thread ended with this result (`None`: it panicked).
    Finished(Box<Option<Result<OnnxPolicy>>>),
    /// The caller gave up waiting; the thread drops what it makes.
    Abandoned,
}

impl Handoff {
    fn lock(&self) -> crate::sync::MutexGuard<'_, Stage> {
        self.stage.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The session is built: starts the warm-up's clock. False when the
    /// caller has given up already.
    fn warming_up(&self, load_took: Duration, stop: Arc<RunOptions>) -> bool {
        let mut stage = self.lock();
        if matches!(*stage, Stage::Abandoned) {
            return false;
        }
        *stage = Stage::WarmingUp {
            load_took,
            since: Instant::now(),
            stop,
        };
        self.changed.notify_all();
        true
    }
}

/// Hands the loading thread's result over when it ends, however it ends
/// (a panic leaves `result` empty).
struct Finish {
    handoff: Arc<Handoff>,
    result: Option<Result<OnnxPolicy>>,
}

impl Drop for Finish {
    fn drop(&mut self) {
        let mut stage = self.handoff.lock();
        if matches!(*stage, Stage::Abandoned) {
            // Nobody waits for this: drop the result here, and count the
            // thread out.
            drop(stage);
            self.result = None;
            let mut count = ABANDONED.lock().unwrap_or_else(PoisonError::into_inner);
            *count = count.saturating_sub(1);
            ABANDONED_CHANGED.notify_all();
            return;
        }
        *stage = Stage::Finished(Box::new(self.result.take()));
        self.handoff.changed.notify_all();
    }
}

/// Runs `job` on a loading thread and waits for it within the limits of
/// `options`.
fn load_in_time(job: LoadJob, options: &OnnxOptions) -> Result<OnnxPolicy> {
    let model = job.model.clone();
    let handoff = Arc::new(Handoff {
        stage: Mutex::new(Stage::Loading),
        changed: Condvar::new(),
    });
    let started = Instant::now();
    let worker = {
        let handoff = handoff.clone();
        std::thread::Builder::new()
            .name("tactile-model-load".into())
            .spawn(move || {
                let mut finish = Finish {
                    handoff: handoff.clone(),
                    result: None,
                };
                finish.result = OnnxPolicy::build(&job, &handoff).transpose();
            })
            .map_err(|e| Error::Runtime {
                reason: format!("{model}: cannot start the loading thread: {e}"),
            })?
    };
    let mut stage = handoff.lock();
    loop {
        let (limit, since) = match &*stage {
            Stage::Finished(_) => break,
            Stage::Loading => (options.load_timeout, started),
            Stage::WarmingUp { since, .. } => (options.warmup_timeout, *since),
            Stage::Abandoned => return Err(Error::Internal("a load was abandoned twice")),
        };
        let waited = since.elapsed();
        if waited >= limit {
            let error = match &*stage {
                Stage::WarmingUp {
                    load_took, stop, ..
                } => {
                    // Stopped, not just left: the thread ends soon.
                    let _ = stop.terminate();
                    Error::Runtime {
                        reason: format!(
                            "{model}: the warm-up inference did not finish within the warm-up \
                             limit (OnnxOptions::warmup_timeout) of {limit:?}: stopped after \
                             {waited:?} (the session was built in {load_took:?})"
                        ),
                    }
                }
                _ => Error::Runtime {
                    reason: format!(
                        "{model}: ONNX Runtime did not finish loading the model within the load \
                         limit (OnnxOptions::load_timeout) of {limit:?}: gave up after \
                         {waited:?}; the load runs on in the background until ONNX Runtime \
                         returns, and is then dropped"
                    ),
                },
            };
            // Counted in before the thread can count itself out: both
            // happen under the stage's lock.
            *ABANDONED.lock().unwrap_or_else(PoisonError::into_inner) += 1;
            *stage = Stage::Abandoned;
            return Err(error);
        }
        stage = handoff
            .changed
            .wait_timeout(stage, limit - waited)
            .unwrap_or_else(PoisonError::into_inner)
            .0;
    }
    let result = std::mem::replace(&mut *stage, Stage::Abandoned);
    drop(stage);
    if let Err(panic) = worker.join() {
        std::panic::resume_unwind(panic);
    }
    // The thread has ended (its `Finish` set the stage): nobody reads
    // the stage left behind.
    match result {
        Stage::Finished(result) => (*result).unwrap_or(Err(Error::Internal(
            "the loading thread gave no policy and did not panic",
        ))),
        _ => Err(Error::Internal("the loading thread ended in another stage")),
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
    ///
    /// ONNX Runtime builds the session and runs the warm-up on a thread of
    /// its own, which this call waits for within
    /// [`OnnxOptions::load_timeout`] and then
    /// [`OnnxOptions::warmup_timeout`]. A limit that runs out is an error
    /// ([`crate::ErrorKind::Runtime`], naming the limit and the time
    /// waited); see [`OnnxOptions`] for what becomes of the work given up on.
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
        for (what, limit) in [
            ("load_timeout", options.load_timeout),
            ("warmup_timeout", options.warmup_timeout),
        ] {
            if limit.is_zero() {
                return Err(Error::InvalidArgument {
                    what,
                    reason: "must be more than zero".into(),
                });
            }
        }
        // Our own decoding catches what the runtime would only show as NaN
        // at run time, if ever before the robot moves: non-finite numbers
        // anywhere in the file (see `finite`).
        let proto = ModelProto::decode(bytes)
            .map_err(|e| refuse("file", format!("not an ONNX model: {e}")))?;
        super::finite::check_model(model, &proto)?;
        drop(proto);
        let library = find_onnxruntime(options.library.as_deref())?;
        let env = environment(&library)?;
        let abandoned = abandoned_loads();
        if abandoned >= MAX_ABANDONED_LOADS {
            return Err(Error::Runtime {
                reason: format!(
                    "{model}: not loaded: {abandoned} earlier loads that ran out of time are \
                     still running in ONNX Runtime (at most {MAX_ABANDONED_LOADS})"
                ),
            });
        }
        let job = LoadJob {
            model: model.to_string(),
            bytes: bytes.to_vec(),
            pipeline: *pipeline,
            intra_threads: options.intra_threads,
            env,
        };
        load_in_time(job, options)
    }

    /// Builds the session, checks the contract and warms up: the work of
    /// the loading thread. `handoff` hears when the session is built (the
    /// warm-up's limit starts then, and it can stop the warm-up); `Ok(None)`
    /// when the waiter gave up before the warm-up.
    fn build(job: &LoadJob, handoff: &Handoff) -> Result<Option<Self>> {
        let model = job.model.as_str();
        let refuse = |field: &str, reason: String| Error::Model {
            model: model.to_string(),
            field: field.to_string(),
            reason,
        };
        let runtime = |what: &str, e: ort::Error| Error::Runtime {
            reason: format!("{model}: {what}: {e}"),
        };
        let started = Instant::now();
        let session = Session::builder(job.env)
            .map_err(|e| runtime("session builder", e))?
            .with_intra_threads(job.intra_threads)
            .map_err(|e| runtime("intra-op threads", e.into()))?
            .with_inter_threads(1)
            .map_err(|e| runtime("inter-op threads", e.into()))?
            .commit_from_memory(&job.bytes)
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
        for key in super::metadata_keys()
            .into_iter()
            .chain([super::IMAGE_SIZE_KEY])
        {
            if let Some(value) = meta.custom(key) {
                metadata.insert(key.to_string(), value);
            }
        }
        drop(meta);
        let contract = ModelContract::check(model, &inputs, &outputs, &metadata, &job.pipeline)?;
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
        // The warm-up runs under options the waiter can stop it with.
        let stop = Arc::new(RunOptions::new().map_err(|e| runtime("run options", e))?);
        if !handoff.warming_up(started.elapsed(), stop.clone()) {
            return Ok(None);
        }
        let zeros = Tensor::zeros(policy.contract.input_shape);
        let not_finite = |e| match e {
            Error::NonFinite { .. } => refuse(
                "weights",
                "the warm-up inference on zeros gave a non-finite velocity".into(),
            ),
            other => other,
        };
        let mut velocity = Vec::with_capacity(1);
        policy
            .run(zeros.as_slice(), 1, &mut velocity, Some(&stop))
            .map_err(not_finite)?;
        // And once through the batch-1 path, so its first call is warm too.
        policy.infer(&zeros).map_err(not_finite)?;
        Ok(Some(policy))
    }

    fn run(
        &mut self,
        data: &[f32],
        n: usize,
        out: &mut Vec<Velocity>,
        options: Option<&RunOptions>,
    ) -> Result<()> {
        let [c, h, w] = self.contract.input_shape;
        let model = &self.model;
        let runtime = |e: ort::Error| Error::Runtime {
            reason: format!("{model}: inference: {e}"),
        };
        let input = TensorRef::from_array_view(([n, c, h, w], data)).map_err(runtime)?;
        let inputs = ort::inputs![super::INPUT_NAME => input];
        let outputs = match options {
            Some(options) => self.session.run_with_options(inputs, options),
            None => self.session.run(inputs),
        }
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
        self.run(tensors, n, &mut out, None)?;
        Ok(out)
    }
}
