//! Training tools for libtactile policies: the paper's pipeline from
//! demonstrations to the ONNX model the SDK runs (sections 3.B–3.D, 4.A).
//!
//! - [`demos`]: demonstration episodes on the simulated demonstration
//!   robot (`lbr_med_viscous`, f = −B v), written as MCAP recordings.
//! - [`dataset`]: recordings → (representation, velocity) samples through
//!   the SDK's own perception; the paper's filter, augmentation and splits.
//! - [`pretrain`]: the broader set of varied contacts the encoders are
//!   pre-trained on.
//! - [`nets`]: the encoders (SFE, 3-layer CNN, ResNet-18) and the MLP, in
//!   candle.
//! - [`train`]: pre-training, behaviour cloning, the linear baseline.
//! - [`recipe`]: the shipped policy's recipe, the defaults of
//!   `tactile-train all`.
//! - [`export`]: ONNX in the model contract of docs/src/model-contract.md, built with the
//!   ONNX schema's generated types (candle-onnx), normalisation inside.
//!
//! Never linked into libtactile.

pub mod dataset;
pub mod demos;
pub mod error;
pub mod export;
pub mod nets;
pub mod pretrain;
pub mod recipe;
pub mod train;

pub use error::{Error, Result};
