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

pub mod clock;
pub mod controller;
pub mod embodiment;
pub mod error;
pub mod frame;
#[cfg(feature = "record")]
pub mod image_io;
pub mod perception;
pub mod policy;
#[cfg(feature = "record")]
pub mod record;
pub mod sensor;

pub use error::{EmbodimentFault, Error, ErrorKind, Result};
