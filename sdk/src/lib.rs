//! libtactile: tactile compliance for position-controlled robots.
//!
//! GelSlim fingertip images become a shear field (optical flow from the
//! grasp-time base image, reduced to a grid), its natural Helmholtz-Hodge
//! decomposition, and the tensor a learned policy turns into an end-effector
//! velocity.
//!
//! - [`frame`]: images and frames, the data every part exchanges.
//! - [`sensor`]: the [`sensor::TactileSensor`] trait, the synchronised left/right
//!   pair with tare, and a camera through OpenCV (feature `opencv`).
//! - [`perception`]: flow → grid → HHD → representation tensor, allocation
//!   free once warm.
//! - [`policy`]: the [`policy::Policy`] trait and the ONNX Runtime policy with
//!   its model-contract checks.
//! - [`embodiment`]: the [`embodiment::Embodiment`] trait, the
//!   [`embodiment::RobotDescription`] drivers are configured from, and the
//!   real adapters (G-code, feature `gcode`; the UDP bridge, feature `udp`).
//! - [`calibration`]: each sensor's mounting (turn and gel gain) from its
//!   shear field under a known weight and pushes, as a guided procedure.
//! - [`description`]: robot and sensor description files (TOML): the
//!   robot, its interface, its sensors' mounting and the shaping.
//! - [`controller`]: the `TactileCompliance` controller: shaping, watchdog,
//!   frames of reference, fixed-rate running.
//! - `record`: MCAP recordings (ROS 2 messages) and their replay as sensors
//!   (feature `record`).
//! - `image_io`: PNG in and out, sample pairs on disk (feature `record`).
//!
//! The simulator (synthetic GelSlims, simulated robots, the closed-loop
//! world and the HIL evaluation) is the `tactile-sim` crate, built on this
//! one; nothing here depends on it.
//!
//! Every fallible call returns [`Result`]; [`Error::kind`] classifies the
//! failure for code (and the C API) that reacts to it.
//!
//! # From images to a velocity
//!
//! Load a model with [`policy::load`] (it comes with the pipeline it was
//! trained on), give the pipeline each finger's base image once, then turn
//! each pair of frames into a tool-frame velocity. Here the model is a
//! linear map written on the spot (a real one is a trained file, such as the
//! shipped `policy::find_model(policy::DEFAULT_MODEL)`), and the fingers
//! are untouched, so the answer is zero:
//!
//! ```
//! use tactile::frame::{RgbImage, SensorId};
//! use tactile::perception::{Pipeline, PipelineConfig};
//! use tactile::policy::{LoadOptions, ModelMetadata, Policy, load_bytes, mlp_model};
//!
//! let trained_on = PipelineConfig::default();
//! let card = serde_json::json!({ "architecture": "linear" });
//! let metadata = ModelMetadata::for_pipeline(&trained_on, &card);
//! let shape = trained_on.tensor_shape();
//! let inputs = shape.iter().product::<usize>();
//! let model = mlp_model(shape, &metadata, &[(vec![1e-3; 3 * inputs], vec![0.0; 3])]);
//!
//! let mut loaded = load_bytes("linear", &model, &LoadOptions::default())?;
//! let mut pipeline = Pipeline::new(loaded.pipeline)?;
//! let base = RgbImage::new(320, 427);
//! pipeline.set_base(SensorId::Left, &base)?;
//! pipeline.set_base(SensorId::Right, &base)?;
//! let tensor = pipeline.process(&base, &base)?;
//! let velocity = loaded.policy.infer(tensor)?;
//! assert_eq!(velocity, [0.0; 3]);
//! # Ok::<(), tactile::Error>(())
//! ```
//!
//! The controller ([`controller::TactileCompliance`]) adds the safety
//! shaping and the robot; `examples/rust/closed_loop.rs` runs it all on a
//! simulated robot.

#![deny(missing_docs)]

pub mod calibration;
pub mod clock;
pub mod controller;
pub mod description;
pub mod embodiment;
pub mod error;
pub mod fault_injection;
pub mod frame;
#[cfg(feature = "record")]
pub mod image_io;
pub mod perception;
pub mod policy;
#[cfg(feature = "record")]
pub mod record;
pub mod sensor;
pub mod sync;

pub use error::{EmbodimentFault, Error, ErrorKind, Result};
