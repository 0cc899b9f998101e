//! libtactile: tactile compliance for position-controlled robots.
//!
//! GelSlim fingertip images become a shear field (optical flow from the
//! grasp-time base image, reduced to a grid), its natural Helmholtz-Hodge
//! decomposition, and the tensor a learned policy turns into an end-effector
//! velocity.
//!
//! - [`frame`]: images and frames, the data every part exchanges.
//! - [`sensor`]: the [`sensor::TactileSensor`] trait, the synchronised left/right
//!   pair with tare, a camera through OpenCV and a synthetic GelSlim with
//!   ground truth.
//! - [`perception`]: flow → grid → HHD → representation tensor, allocation
//!   free once warm.
//! - [`policy`]: the [`policy::Policy`] trait and the ONNX Runtime policy with
//!   its model-contract checks.
//! - [`embodiment`]: the [`embodiment::Embodiment`] trait and simulated robots.
//! - [`controller`]: the `TactileCompliance` controller: shaping, watchdog,
//!   frames of reference, fixed-rate running.
//! - [`sim`]: the closed-loop world (object, operator, synthetic sensors).
//! - [`eval`]: the paper's six metrics of a goal-reaching trial.
//! - [`record`]: MCAP recordings (ROS 2 messages) and their replay as sensors.
//! - [`image_io`]: PNG in and out, sample pairs on disk.
//! - [`mod@bench`]: stage latencies, as `tactile bench` reports them.
//!
//! Every fallible call returns [`Result`]; [`Error::kind`] classifies the
//! failure for code (and the C API) that reacts to it.

pub mod bench;
pub mod clock;
pub mod controller;
pub mod embodiment;
pub mod error;
pub mod eval;
pub mod frame;
pub mod image_io;
pub mod perception;
pub mod policy;
pub mod record;
pub mod sensor;
pub mod sim;

pub use error::{EmbodimentFault, Error, ErrorKind, Result};
