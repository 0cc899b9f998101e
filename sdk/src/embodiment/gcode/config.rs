//! What the adapter needs to know about the printer, and its checks.

use std::time::Duration;

use nalgebra::Rotation3;

use super::allow::{self, Source};
use crate::embodiment::{Limits, RobotDescription, WorkspaceBox};
use crate::error::{Error, Result};

/// Longest line [`super::GcodeGantry::send_gcode`] accepts, bytes.
pub const MAX_USER_LINE: usize = 96;

/// Marlin's default receive buffer (`RX_BUFFER_SIZE`), bytes.
pub const MARLIN_RX_BUFFER: usize = 128;

/// Smallest receive buffer the adapter works with, bytes: a move, the
/// room kept for the stop, and Marlin's one byte that its ring never uses.
pub const MIN_RX_BUFFER: usize = 96;

/// The firmware family on the other end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Dialect {
    /// Marlin (and firmwares that speak like it: numbered, checksummed lines,
    /// `ok` flow control, `Resend:`).
    Marlin,
}

/// A printer axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// X.
    X,
    /// Y.
    Y,
    /// Z.
    Z,
}

impl Axis {
    /// 0, 1, 2 for X, Y, Z.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    /// `X`, `Y` or `Z`.
    pub fn letter(self) -> char {
        ['X', 'Y', 'Z'][self.index()]
    }
}

/// Where one base-frame axis goes on the printer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap {
    /// The printer axis.
    pub axis: Axis,
    /// `false`: base + is printer +; `true`: base + is printer −.
    pub inverted: bool,
}

/// How the printer's position reports are read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Units {
    /// Millimetres: the `X: Y: Z:` fields of `M114` (the firmware's logical
    /// position; moves are always sent in millimetres, G21).
    Millimetres,
    /// Stepper counts (`Count X: Y: Z:` of Marlin's `M114`, the position the
    /// motors have reached) divided by these steps per millimetre, per
    /// printer axis X, Y, Z.
    Steps {
        /// Steps per millimetre of printer axes X, Y, Z.
        per_mm: [f64; 3],
    },
}

/// Everything the adapter needs to know about the printer.
#[derive(Debug, Clone, PartialEq)]
pub struct GcodeConfig {
    /// The serial device (`/dev/ttyUSB0`, a pty).
    pub port: String,
    /// Baud rate.
    pub baud: u32,
    /// The firmware family.
    pub dialect: Dialect,
    /// Base-frame axes x, y, z → printer axes (a permutation) and signs.
    pub axes: [AxisMap; 3],
    /// Base-frame position of the printer's origin (0, 0, 0), m.
    pub origin_m: [f64; 3],
    /// How position reports are read.
    pub units: Units,
    /// Where the tool may go, base frame, m (the soft limits).
    pub workspace: WorkspaceBox,
    /// The gantry's limits (the speed is also enforced here).
    pub limits: Limits,
    /// Tool orientation in the base frame (held).
    pub tool_to_base: Rotation3<f64>,
    /// One move per this period (20–50 ms).
    pub cadence: Duration,
    /// Lines that may be unanswered at once (1–8; 2–4 is sensible). The
    /// bytes of those lines are bounded by `rx_buffer` too, and a firmware
    /// without the emergency parser gets one line at a time (see the
    /// [module docs](super#safety)).
    pub window: usize,
    /// The firmware's receive buffer, bytes: Marlin's `RX_BUFFER_SIZE`
    /// (128 unless the firmware was built otherwise; at least
    /// [`MIN_RX_BUFFER`]). Unanswered lines never hold more than it keeps
    /// (one byte less, as Marlin's ring does), room for the stop included,
    /// so no byte is dropped and the stop always gets in.
    pub rx_buffer: usize,
    /// An `M114` every this many ticks (when the window has room).
    pub poll_every: u32,
    /// Longest wait for an answer (any `ok`, `busy:` or resend).
    pub ack_timeout: Duration,
    /// Longest wait for the handshake and the first position.
    pub connect_timeout: Duration,
    /// Longest wait for `M410`'s answer before `M112`.
    pub stop_timeout: Duration,
    /// No `command` for this long: hold still.
    pub command_timeout: Duration,
    /// Lines sent once after `G91` and `M115`, before the starting position
    /// is read (for example `M220 S100`, `G92 X110 Y110 Z100`, `G28`): the
    /// allow-list of [`super::allow`] for [`super::allow::Source::Startup`].
    pub init_commands: Vec<String>,
    /// Bring-up only (`tactile gantry --jog`): accept a starting position
    /// outside the workspace; moves from outside may then only approach
    /// the box. Off (the default), `connect` refuses such a start.
    pub allow_start_outside: bool,
}

impl GcodeConfig {
    /// A Marlin printer on `port` at 115200 baud that is `robot` (its box,
    /// limits and tool orientation): base axes = printer axes, origins
    /// together, 50 ms cadence, window 3.
    pub fn marlin(port: impl Into<String>, robot: &RobotDescription) -> Self {
        GcodeConfig {
            port: port.into(),
            baud: 115_200,
            dialect: Dialect::Marlin,
            axes: [
                AxisMap {
                    axis: Axis::X,
                    inverted: false,
                },
                AxisMap {
                    axis: Axis::Y,
                    inverted: false,
                },
                AxisMap {
                    axis: Axis::Z,
                    inverted: false,
                },
            ],
            origin_m: [0.0; 3],
            units: Units::Millimetres,
            workspace: robot.workspace,
            limits: robot.limits,
            tool_to_base: robot.tool_to_base,
            cadence: Duration::from_millis(50),
            window: 3,
            rx_buffer: MARLIN_RX_BUFFER,
            poll_every: 2,
            ack_timeout: Duration::from_secs(2),
            connect_timeout: Duration::from_secs(10),
            stop_timeout: Duration::from_millis(500),
            command_timeout: Duration::from_millis(250),
            init_commands: Vec::new(),
            allow_start_outside: false,
        }
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        self.workspace.validate()?;
        self.limits.validate("gantry limits")?;
        let mut seen = [false; 3];
        for m in &self.axes {
            seen[m.axis.index()] = true;
        }
        if seen != [true; 3] {
            return Err(Error::invalid(
                "axis mapping",
                format!("{:?} must use each printer axis once", self.axes),
            ));
        }
        if let Units::Steps { per_mm } = self.units {
            if !per_mm.iter().all(|s| s.is_finite() && *s > 0.0) {
                return Err(Error::invalid(
                    "steps per mm",
                    format!("{per_mm:?} must be finite and positive"),
                ));
            }
        }
        if !self.origin_m.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid("origin", format!("{:?}", self.origin_m)));
        }
        let ms = self.cadence.as_secs_f64() * 1e3;
        if !(5.0..=500.0).contains(&ms) {
            return Err(Error::invalid(
                "cadence",
                format!("{ms} ms (need 5..=500 ms; 20-50 ms is usual)"),
            ));
        }
        if !(1..=8).contains(&self.window) {
            return Err(Error::invalid(
                "window",
                format!("{} lines (need 1..=8)", self.window),
            ));
        }
        if self.rx_buffer < MIN_RX_BUFFER {
            return Err(Error::invalid(
                "rx_buffer",
                format!(
                    "{} bytes (need >= {MIN_RX_BUFFER}; Marlin's RX_BUFFER_SIZE is {MARLIN_RX_BUFFER} by default)",
                    self.rx_buffer
                ),
            ));
        }
        if self.poll_every == 0 {
            return Err(Error::invalid("poll_every", "0 ticks (need >= 1)"));
        }
        if self.baud == 0 {
            return Err(Error::invalid("baud rate", "0"));
        }
        for (what, d) in [
            ("ack_timeout", self.ack_timeout),
            ("connect_timeout", self.connect_timeout),
            ("stop_timeout", self.stop_timeout),
            ("command_timeout", self.command_timeout),
        ] {
            if d.is_zero() {
                return Err(Error::invalid(what, "zero"));
            }
        }
        for line in &self.init_commands {
            allow::check(line, Source::Startup)?;
        }
        Ok(())
    }
}

/// Checks a user G-code line against the allow-list of
/// [`super::GcodeGantry::send_gcode`] ([`super::allow`]).
pub fn check_user_line(line: &str) -> Result<()> {
    allow::check(line, Source::User).map(|_| ())
}

/// A 220 mm bed printer, as the unit tests drive it.
#[cfg(test)]
pub(crate) fn test_printer() -> RobotDescription {
    RobotDescription {
        name: "printer".into(),
        kind: crate::embodiment::CommandKind::DeltaPose,
        rate_hz: 20.0,
        limits: Limits {
            max_speed: 0.2,
            max_accel: 1.5,
            max_jerk: 300.0,
        },
        workspace: WorkspaceBox::centred([0.11, 0.11, 0.10], [0.20, 0.20, 0.15]),
        tool_to_base: nalgebra::Rotation3::identity(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configs_are_checked() {
        let mut c = GcodeConfig::marlin("/dev/null", &test_printer());
        c.validate().unwrap();
        c.axes[1].axis = Axis::X;
        assert!(c.validate().is_err());
        let mut c = GcodeConfig::marlin("/dev/null", &test_printer());
        c.window = 0;
        assert!(c.validate().is_err());
        let mut c = GcodeConfig::marlin("/dev/null", &test_printer());
        c.init_commands.push("G1 X1*3".into());
        assert!(c.validate().is_err());
        // Start-up lines pass their allow-list: G92 yes, G90 no.
        let mut c = GcodeConfig::marlin("/dev/null", &test_printer());
        c.init_commands = vec!["G92 X110 Y110 Z100".into(), "G28".into()];
        c.validate().unwrap();
        c.init_commands.push("G90".into());
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("G90 is refused"), "{e}");
        let mut c = GcodeConfig::marlin("/dev/null", &test_printer());
        c.rx_buffer = 64;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("rx_buffer") && e.contains("96"), "{e}");
    }
}
