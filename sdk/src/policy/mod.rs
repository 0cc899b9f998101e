//! Policies: from a tactile tensor to an end-effector velocity.
//!
//! A [`Policy`] maps one tensor in the layout of its representation to a
//! velocity `[vx, vy, vz]` in metres per second in the tool frame. The ONNX
//! Runtime implementation ([`OnnxPolicy`]) checks the model contract of
//! the model contract (docs/src/model-contract.md) at load ([`ModelContract`]) and refuses a model that does
//! not fit the pipeline it will be fed by, naming the field.
//!
//! [`load`] is the front door: it loads a model and derives the pipeline
//! its contract needs ([`LoadedPolicy`]); [`find_model`] finds a shipped
//! model by name, by the one rule of [`ModelDirs`].

mod contract;
mod finite;
mod load;
mod model_builder;
mod models;
mod onnx;
pub mod onnx_proto;

pub use contract::{
    IMAGE_SIZE_KEY, INPUT_NAME, ModelContract, ModelMetadata, OUTPUT_NAME, UNDECLARED_IMAGE_SIZE,
    metadata_keys, pipeline_for_model,
};
pub use load::{LoadOptions, LoadedPolicy, load, load_bytes};
pub use model_builder::{
    ModelBuilder, SFE_MLP_HIDDEN, SFE_WIDTH, SfeMlpWeights, mlp_model, sfe_mlp_model,
};
pub use models::{
    DEFAULT_MODEL, LINEAR_BASELINE_MODEL, MODELS_DIR_ENV, ModelDir, ModelDirSource, ModelDirs,
    find_model,
};
pub use onnx::{
    MAX_ABANDONED_LOADS, OnnxOptions, OnnxPolicy, abandoned_loads, find_onnxruntime,
    read_metadata_props, wait_for_abandoned_loads,
};

use crate::error::Result;
use crate::perception::Tensor;

/// A velocity in the tool frame, m/s.
pub type Velocity = [f32; 3];

/// Turns tactile tensors into tool-frame velocities.
pub trait Policy: Send {
    /// The contract the policy was loaded with.
    fn contract(&self) -> &ModelContract;

    /// One inference. The tensor's shape must be the contract's.
    ///
    /// Errors: wrong shape ([`crate::ErrorKind::Shape`]); the runtime failed;
    /// a non-finite velocity ([`crate::ErrorKind::NonFinite`]), never
    /// returned as a velocity.
    fn infer(&mut self, tactile: &Tensor) -> Result<Velocity>;

    /// Inference on `n` tensors stored one after the other (offline use).
    fn infer_batch(&mut self, tensors: &[f32], n: usize) -> Result<Vec<Velocity>>;
}

/// A borrowed policy is a policy (a closed-loop run can use a policy the
/// caller keeps).
impl<P: Policy + ?Sized> Policy for &mut P {
    fn contract(&self) -> &ModelContract {
        (**self).contract()
    }

    fn infer(&mut self, tactile: &Tensor) -> Result<Velocity> {
        (**self).infer(tactile)
    }

    fn infer_batch(&mut self, tensors: &[f32], n: usize) -> Result<Vec<Velocity>> {
        (**self).infer_batch(tensors, n)
    }
}
