//! The one error type of the SDK.
//!
//! Sensors, perception and (later) policies and embodiments are chosen at run
//! time, so the SDK uses a single concrete [`Error`] rather than associated
//! error types. Generic code reacts to [`Error::kind`], a small `Copy` enum
//! that the C API maps to stable status codes; the variants keep the detail
//! (which file, which sensor, which shape) for the message.

use std::path::PathBuf;

/// The class of a failure, for code that reacts to it rather than prints it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// An argument or configuration value is out of its domain.
    InvalidArgument,
    /// A buffer, image or tensor has the wrong shape or length.
    Shape,
    /// Reading or writing a file, or talking to a robot over its link, failed.
    Io,
    /// A file was read but its contents are not what they claim to be.
    Decode,
    /// A sensor failed to deliver a frame.
    Sensor,
    /// The two sensors' frames could not be brought within the sync tolerance.
    Unsynchronised,
    /// Perception was asked for a field before a base (undeformed) frame was set.
    NotTared,
    /// A policy model breaks the model contract.
    Model,
    /// The ONNX Runtime library could not be found, loaded or run.
    Runtime,
    /// A computation produced NaN or infinity where a number was required.
    NonFinite,
    /// A robot failed or refused: its link dropped, its firmware reported an
    /// error or reset, it did not answer in time ([`EmbodimentFault`] says which).
    Embodiment,
    /// An internal invariant broke (a worker thread died); the object is unusable.
    Internal,
}

/// What went wrong with a robot, inside [`ErrorKind::Embodiment`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum EmbodimentFault {
    /// The link: the port cannot be opened, a read or write failed, the
    /// connection dropped.
    Connection,
    /// The robot did not answer within its timeout.
    Timeout,
    /// The robot's firmware reported an error, halted or reset itself.
    Firmware,
    /// The robot's answers break its protocol (an acknowledgement went
    /// missing, a resend was asked for a line no longer kept).
    Protocol,
}

impl std::fmt::Display for EmbodimentFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            EmbodimentFault::Connection => "connection",
            EmbodimentFault::Timeout => "timeout",
            EmbodimentFault::Firmware => "firmware",
            EmbodimentFault::Protocol => "protocol",
        })
    }
}

/// Every error the SDK returns.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An argument or configuration value is out of its domain.
    #[error("invalid {what}: {reason}")]
    InvalidArgument {
        /// What was invalid (a parameter or field name).
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// A buffer, image or tensor has the wrong shape.
    #[error("{what} has shape {got}, expected {expected}")]
    Shape {
        /// What had the wrong shape.
        what: &'static str,
        /// The shape that was required.
        expected: String,
        /// The shape that was given.
        got: String,
    },
    /// An I/O operation on a file failed.
    // The I/O error is part of the message rather than a `source`, so a
    // single line (the C API's last-error string, the CLI's error line)
    // says everything without repeating itself.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        error: std::io::Error,
    },
    /// A robot's link failed: its socket, or the robot stopped answering.
    #[error("{embodiment} at {peer}: {reason}")]
    Link {
        /// The embodiment (`udp`, ...).
        embodiment: &'static str,
        /// The robot's address.
        peer: String,
        /// What went wrong.
        reason: String,
    },
    /// A file's contents could not be decoded.
    #[error("{}: {reason}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// What was wrong with it.
        reason: String,
    },
    /// A sensor failed to deliver a frame.
    #[error("sensor {sensor}: {reason}")]
    Sensor {
        /// The sensor's name (its side, or its device).
        sensor: String,
        /// What went wrong.
        reason: String,
    },
    /// Left and right frames could not be paired within the tolerance.
    #[error(
        "left and right frames are {skew_ns} ns apart after {attempts} attempts (tolerance {tolerance_ns} ns)"
    )]
    Unsynchronised {
        /// The remaining capture-time difference.
        skew_ns: u64,
        /// The tolerance that was asked for.
        tolerance_ns: u64,
        /// How many reads were tried.
        attempts: u32,
    },
    /// No base frame has been set for a sensor.
    #[error("no base frame for the {side} sensor: tare before processing")]
    NotTared {
        /// The side without a base frame.
        side: &'static str,
    },
    /// A policy model breaks the contract.
    #[error("model {model}: {field}: {reason}")]
    Model {
        /// The model (its path).
        model: String,
        /// The offending field (a metadata key, `input shape`, ...).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// ONNX Runtime could not be found, loaded or run.
    #[error("ONNX Runtime: {reason}")]
    Runtime {
        /// What went wrong, with where it looked.
        reason: String,
    },
    /// A value that must be finite was not.
    #[error("non-finite {what}")]
    NonFinite {
        /// What was not finite.
        what: &'static str,
    },
    /// A robot failed or refused (its link, its firmware, its timing).
    #[error("embodiment {robot}: {fault}: {reason}")]
    Embodiment {
        /// The robot (its name and port or address).
        robot: String,
        /// The class of fault.
        fault: EmbodimentFault,
        /// What happened, with the line or value involved.
        reason: String,
    },
    /// An internal invariant broke.
    #[error("internal error: {0}")]
    Internal(&'static str),
}

impl Error {
    /// The class of this error.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Error::InvalidArgument { .. } => ErrorKind::InvalidArgument,
            Error::Shape { .. } => ErrorKind::Shape,
            Error::Io { .. } | Error::Link { .. } => ErrorKind::Io,
            Error::Model { .. } => ErrorKind::Model,
            Error::Runtime { .. } => ErrorKind::Runtime,
            Error::NonFinite { .. } => ErrorKind::NonFinite,
            Error::Decode { .. } => ErrorKind::Decode,
            Error::Sensor { .. } => ErrorKind::Sensor,
            Error::Unsynchronised { .. } => ErrorKind::Unsynchronised,
            Error::NotTared { .. } => ErrorKind::NotTared,
            Error::Embodiment { .. } => ErrorKind::Embodiment,
            Error::Internal(_) => ErrorKind::Internal,
        }
    }

    /// An [`Error::InvalidArgument`]: `what` was given a value it cannot take.
    pub fn invalid(what: &'static str, reason: impl Into<String>) -> Self {
        Error::InvalidArgument {
            what,
            reason: reason.into(),
        }
    }

    /// An [`Error::Shape`]: `what` has the shape `got`, not `expected`.
    pub fn shape(
        what: &'static str,
        expected: impl std::fmt::Display,
        got: impl std::fmt::Display,
    ) -> Self {
        Error::Shape {
            what,
            expected: expected.to_string(),
            got: got.to_string(),
        }
    }
}

/// `Result` with the SDK's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
