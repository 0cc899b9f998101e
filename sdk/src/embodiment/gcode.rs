//! A 3D-printer gantry driven over its serial port with G-code: the paper's
//! "3D gantry" student robot, which has no force control of its own.
//!
//! # How motion follows the controller
//!
//! The controller posts a base-frame velocity with [`Embodiment::command`];
//! that call only stores it (a short mutex section, no I/O, no allocation).
//! An I/O thread owns the port. Every `cadence` (20–50 ms) it turns the
//! newest velocity into one short relative move, `G1 X.. Y.. Z.. F..`, whose
//! feed rate makes the move last one cadence, so consecutive moves blend into
//! a motion at that velocity. `G91` (relative moves) is sent once at connect.
//!
//! Lag is bounded by flow control: the firmware answers `ok` to each line,
//! and no more than `window` lines (2–4) are ever unanswered. A tick that
//! finds the window full sends nothing (it is counted in
//! [`GcodeStats::throttled_ticks`]; ticks the thread wakes too late for are
//! [`GcodeStats::late_ticks`]): the gantry falls behind a velocity it
//! cannot execute instead of building a backlog of old motion. The position
//! comes from `M114`, polled every `poll_every` ticks while the window has
//! room, one poll at a time.
//!
//! # The wire (Marlin)
//!
//! Every line is numbered and checksummed as Marlin expects:
//! `N<n> <command>*<xor>`, the checksum being the XOR of every byte before
//! the `*`. The handshake is `N0 M110 N0` (retried until answered, since a
//! board may reset when its port opens), then `G91`, the configured
//! start-up lines, and an `M114` for the starting position. Answers:
//!
//! - `ok` (optionally `ok X:.. Y:..` or `ok N<n> ...`): one line acknowledged.
//! - `X:.. Y:.. Z:..` (and `Count X:..` in steps): a position report; it
//!   must answer the oldest unanswered line, an `M114`, or an `ok` was lost
//!   (a [`EmbodimentFault::Protocol`] fault).
//! - `Resend: N` / `rs N`: the firmware wants line N again; the lines from N
//!   on are resent from a ring of the last [`RING_LINES`] sent. The repeated
//!   requests that the lines already in flight provoke are recognised and
//!   swallowed. A line no longer in the ring is a protocol fault.
//! - `busy:` / `echo:busy:`: the firmware is working; waiting goes on.
//! - `Error:`: a checksum or line-number error (answered by the resend that
//!   follows) is counted; any other error (halted, thermal runaway, kill) is
//!   a [`EmbodimentFault::Firmware`] fault.
//! - `start`: the board reset itself mid-run; a firmware fault.
//! - `echo:`, `wait`, `//` comments, temperature reports, start-up banners:
//!   ignored (counted). Bytes that are not printable ASCII, and lines longer
//!   than the reader's buffer, are dropped up to the next line end (counted);
//!   if they ate an `ok`, the acknowledgement timeout says so.
//!
//! # Safety
//!
//! Soft limits from the workspace box are enforced before a move is sent:
//! each move is clamped so the commanded position stays inside the box
//! (from outside, it may only approach it), and the commanded position is
//! kept in whole micrometres, exactly what was sent. On [`Embodiment::stop`]
//! and on any fault the thread stops sending motion and sends `M410` (quick
//! stop); if `M410` is not answered within `stop_timeout` it sends `M112`
//! (emergency stop, the board then needs a reset). Every wait has a timeout:
//! an unanswered line (`ack_timeout`, extended by `busy:`), the handshake
//! (`connect_timeout`), a controller that stopped commanding
//! (`command_timeout`: the thread then holds still).
//!
//! # Other dialects
//!
//! Only Marlin is implemented ([`Dialect::Marlin`]). What the others need:
//!
//! - **Klipper** (through its host, Moonraker's or the virtual serial port
//!   `/tmp/printer`): the same `G91`/`G1` stream and `ok` flow control, but
//!   no line numbers or checksums (the host link is reliable; `N`/`*` are
//!   accepted and ignored), no `Resend:`; `M114` reports the toolhead's
//!   planned position (`GET_POSITION` gives the stepper one); errors arrive
//!   as `!! ...` lines, which must be faults; `M112` is immediate but `M410`
//!   does not exist (use `M112`, or Moonraker's emergency stop). Klipper's
//!   look-ahead queues about 2 s of motion, so the window must be kept small
//!   and moves short, or the lag grows well past a cadence.
//! - **GRBL**: jogging is its own command, `$J=G91 X.. Y.. Z.. F..`, which
//!   GRBL cancels at once on the real-time byte `0x85` (jog cancel: the stop
//!   instead of `M410`/`M112`; `0x18` soft reset as the last resort).
//!   Flow control is by counting characters against its 128-byte receive
//!   buffer rather than by lines; no line numbers or resends (an `error:N`
//!   answers a bad line); the position comes from the real-time `?` status
//!   report (`<Jog|MPos:x,y,z|...>`), which needs no window slot and may be
//!   polled every tick; `ALARM:` lines are faults.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::io::{Read, Write};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::{Rotation3, Vector3};

use super::{
    Capabilities, Command, CommandKind, Embodiment, EmbodimentState, Limits, RobotDescription,
    WorkspaceBox,
};
use crate::clock::monotonic_ns;
use crate::error::{EmbodimentFault, Error, Result};

/// How many sent lines are kept for resends.
pub const RING_LINES: usize = 32;

/// Longest line the reader keeps, bytes; longer lines are dropped.
pub const MAX_LINE: usize = 256;

/// Longest line [`GcodeGantry::send_gcode`] accepts, bytes.
pub const MAX_USER_LINE: usize = 96;

/// User lines that may wait to be sent.
const USER_QUEUE: usize = 8;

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
    fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    fn letter(self) -> char {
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
    /// Lines that may be unanswered at once (1–8; 2–4 is sensible).
    pub window: usize,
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
    /// Lines sent once after `G91` (for example `M220 S100`, `G92 ...`).
    pub init_commands: Vec<String>,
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
            poll_every: 2,
            ack_timeout: Duration::from_secs(2),
            connect_timeout: Duration::from_secs(10),
            stop_timeout: Duration::from_millis(500),
            command_timeout: Duration::from_millis(250),
            init_commands: Vec::new(),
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
            check_user_line(line)?;
        }
        Ok(())
    }
}

/// Counters of what the link did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct GcodeStats {
    /// Numbered lines written (resends included).
    pub lines_sent: u64,
    /// `G1` moves written (resends excluded).
    pub moves: u64,
    /// Moves shortened by the soft limits.
    pub clamped_moves: u64,
    /// `M114` polls written.
    pub polls: u64,
    /// Position reports read.
    pub reports: u64,
    /// `ok`s read.
    pub oks: u64,
    /// `ok`s with nothing in flight (ignored).
    pub unexpected_oks: u64,
    /// Resend requests acted on.
    pub resends: u64,
    /// Repeated resend requests recognised and swallowed.
    pub resends_swallowed: u64,
    /// Lines written again because of resends.
    pub lines_resent: u64,
    /// Checksum and line-number errors the firmware reported.
    pub line_errors: u64,
    /// `busy:` lines.
    pub busy: u64,
    /// Lines ignored (`echo:`, `wait`, banners, temperatures).
    pub ignored_lines: u64,
    /// Lines dropped because they held bytes that are not printable ASCII.
    pub noise_lines: u64,
    /// Lines dropped because they were longer than [`MAX_LINE`].
    pub overlong_lines: u64,
    /// Most lines unanswered at once.
    pub max_in_flight: u64,
    /// Ticks that sent no move because the window was full.
    pub throttled_ticks: u64,
    /// Ticks lost because the I/O thread woke more than a cadence late
    /// (their motion is not made up, as with throttled ticks).
    pub late_ticks: u64,
    /// `M410` quick stops sent.
    pub quick_stops: u64,
    /// `M112` emergency stops sent.
    pub emergency_stops: u64,
}

/// How the last stop reached the printer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopOutcome {
    /// `M410` was answered.
    QuickStopAnswered,
    /// `M410` went unanswered; `M112` was sent.
    EmergencyStopSent,
    /// Nothing could be written (the link is gone).
    Undeliverable,
}

/// A G-code gantry on a serial port.
pub struct GcodeGantry {
    name: String,
    config: GcodeConfig,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

struct Shared {
    state: Mutex<SharedState>,
    changed: Condvar,
}

/// Everything the control path and the I/O thread exchange.
struct SharedState {
    /// Base frame, m/s.
    velocity: Vector3<f64>,
    velocity_at: Instant,
    /// Counts stop requests; the thread acts on a change.
    stop_requests: u64,
    stops_done: u64,
    shutdown: bool,
    user_lines: VecDeque<String>,
    /// (delta in base frame m, feed mm/min), for bring-up.
    jog: Option<(Vector3<f64>, f64)>,
    jogs_done: u64,
    /// Latest report: base frame, m, and its time.
    position: Option<Vector3<f64>>,
    velocity_estimate: Vector3<f64>,
    position_ns: u64,
    reports: u64,
    /// Sum of the moves sent, base frame, m.
    commanded: Vector3<f64>,
    fault: Option<(EmbodimentFault, String)>,
    stop_outcome: Option<StopOutcome>,
    stats: GcodeStats,
    running: bool,
    exited: bool,
}

fn lock(shared: &Shared) -> MutexGuard<'_, SharedState> {
    shared.state.lock().unwrap_or_else(PoisonError::into_inner)
}

fn check_user_line(line: &str) -> Result<()> {
    let ok = !line.is_empty()
        && line.len() <= MAX_USER_LINE
        && line
            .bytes()
            .all(|b| (0x20..0x7f).contains(&b) && b != b'*' && b != b';');
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(
            "G-code line",
            format!(
                "{line:?}: 1 to {MAX_USER_LINE} printable ASCII characters, without '*' or ';'"
            ),
        ))
    }
}

impl GcodeGantry {
    /// Opens the port, shakes hands and reads the starting position.
    ///
    /// Errors: an invalid configuration ([`crate::ErrorKind::InvalidArgument`]);
    /// the port cannot be opened ([`crate::ErrorKind::Io`]); the firmware
    /// does not answer within `connect_timeout`, or faults
    /// ([`crate::ErrorKind::Embodiment`]).
    pub fn connect(config: GcodeConfig) -> Result<Self> {
        config.validate()?;
        let port = serialport::new(&config.port, config.baud)
            .timeout(Duration::from_millis(5))
            .open_native()
            .map_err(|e| Error::Io {
                path: config.port.clone().into(),
                error: std::io::Error::from(e),
            })?;
        let name = format!("gcode:{}", config.port);
        let shared = Arc::new(Shared {
            state: Mutex::new(SharedState {
                velocity: Vector3::zeros(),
                velocity_at: Instant::now(),
                stop_requests: 0,
                stops_done: 0,
                shutdown: false,
                user_lines: VecDeque::with_capacity(USER_QUEUE),
                jog: None,
                jogs_done: 0,
                position: None,
                velocity_estimate: Vector3::zeros(),
                position_ns: 0,
                reports: 0,
                commanded: Vector3::zeros(),
                fault: None,
                stop_outcome: None,
                stats: GcodeStats::default(),
                running: false,
                exited: false,
            }),
            changed: Condvar::new(),
        });
        let link = Link::new(port, config.clone(), shared.clone());
        let thread = std::thread::Builder::new()
            .name("tactile-gcode".into())
            .spawn(move || link.run())
            .map_err(|_| Error::Internal("cannot start the G-code I/O thread"))?;
        let gantry = GcodeGantry {
            name,
            config,
            shared,
            thread: Some(thread),
        };
        let deadline = Instant::now() + gantry.config.connect_timeout + Duration::from_millis(200);
        gantry.wait_for(deadline, |s| s.running || s.fault.is_some() || s.exited)?;
        let s = lock(&gantry.shared);
        if let Some(e) = gantry.fault_error(&s) {
            return Err(e);
        }
        if !s.running {
            return Err(gantry.error(
                EmbodimentFault::Timeout,
                "the I/O thread did not finish the handshake".into(),
            ));
        }
        drop(s);
        Ok(gantry)
    }

    fn error(&self, fault: EmbodimentFault, reason: String) -> Error {
        Error::Embodiment {
            robot: self.name.clone(),
            fault,
            reason,
        }
    }

    fn fault_error(&self, s: &SharedState) -> Option<Error> {
        if let Some((fault, reason)) = &s.fault {
            return Some(self.error(*fault, reason.clone()));
        }
        if s.exited && !s.shutdown {
            return Some(Error::Internal("the G-code I/O thread ended"));
        }
        None
    }

    /// Waits (bounded) until `done` holds; Ok even if it never does.
    fn wait_for(&self, deadline: Instant, done: impl Fn(&SharedState) -> bool) -> Result<()> {
        let mut s = lock(&self.shared);
        while !done(&s) {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            s = self
                .shared
                .changed
                .wait_timeout(s, deadline - now)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &GcodeConfig {
        &self.config
    }

    /// Counters of the link so far.
    pub fn stats(&self) -> GcodeStats {
        lock(&self.shared).stats
    }

    /// The fault that ended the link, if one did.
    pub fn fault(&self) -> Option<Error> {
        self.fault_error(&lock(&self.shared))
    }

    /// How the last stop reached the printer (`None`: none sent yet).
    pub fn stop_outcome(&self) -> Option<StopOutcome> {
        lock(&self.shared).stop_outcome
    }

    /// Sum of the moves sent so far (where the firmware's set-point is),
    /// base frame, m.
    pub fn commanded_position(&self) -> Vector3<f64> {
        lock(&self.shared).commanded
    }

    /// Position reports read so far.
    pub fn reports(&self) -> u64 {
        lock(&self.shared).reports
    }

    /// Queues one G-code line (a gripper servo `M280`, a feed override
    /// `M220`), numbered and checksummed like the moves, sent when the
    /// window has room. Not for motion: moves bypassing the soft limits are
    /// the caller's responsibility.
    ///
    /// Errors: the line is empty, too long or holds `*`, `;` or non-ASCII
    /// ([`crate::ErrorKind::InvalidArgument`]); the queue of
    /// `8` lines is full (the same); the link has faulted.
    pub fn send_gcode(&mut self, line: &str) -> Result<()> {
        check_user_line(line)?;
        let mut s = lock(&self.shared);
        if let Some(e) = self.fault_error(&s) {
            return Err(e);
        }
        if s.user_lines.len() >= USER_QUEUE {
            return Err(Error::invalid(
                "G-code line",
                format!("{line:?}: {USER_QUEUE} lines already wait to be sent"),
            ));
        }
        s.user_lines.push_back(line.to_string());
        Ok(())
    }

    /// Bring-up by hand (not for the control loop: it blocks): one move by
    /// `delta` (base frame, m; clamped by the soft limits) at `feed_mm_min`,
    /// waits until the firmware has finished it (`M400`) and returns the
    /// position an `M114` reports then.
    ///
    /// Errors: a non-finite or non-positive input; no answer within
    /// `timeout` ([`crate::EmbodimentFault::Timeout`]); a fault of the link.
    pub fn jog(
        &mut self,
        delta: Vector3<f64>,
        feed_mm_min: f64,
        timeout: Duration,
    ) -> Result<EmbodimentState> {
        if !(delta.iter().all(|v| v.is_finite()) && feed_mm_min.is_finite() && feed_mm_min > 0.0) {
            return Err(Error::invalid(
                "jog",
                format!(
                    "{:?} at F{feed_mm_min} (finite, feed > 0)",
                    delta.as_slice()
                ),
            ));
        }
        let done = {
            let mut s = lock(&self.shared);
            if let Some(e) = self.fault_error(&s) {
                return Err(e);
            }
            s.jog = Some((delta, feed_mm_min));
            s.velocity = Vector3::zeros();
            s.jogs_done
        };
        self.wait_for(Instant::now() + timeout, |s| {
            s.jogs_done > done || s.fault.is_some() || s.exited
        })?;
        let s = lock(&self.shared);
        if let Some(e) = self.fault_error(&s) {
            return Err(e);
        }
        if s.jogs_done <= done {
            return Err(self.error(
                EmbodimentFault::Timeout,
                format!("the jog was not finished within {timeout:?}"),
            ));
        }
        drop(s);
        self.state()
    }

    /// Waits (at most `timeout`) until the stops asked for so far have been
    /// carried out; the outcome of the last one.
    pub fn wait_stopped(&self, timeout: Duration) -> Option<StopOutcome> {
        let asked = lock(&self.shared).stop_requests;
        let _ = self.wait_for(Instant::now() + timeout, |s| {
            // After a fault, the thread's own stop is the one to wait for.
            (s.stops_done >= asked && (s.fault.is_none() || s.stop_outcome.is_some())) || s.exited
        });
        lock(&self.shared).stop_outcome
    }

    /// Waits (at most `timeout`) for `n` more position reports.
    pub fn wait_reports(&self, n: u64, timeout: Duration) -> Result<()> {
        let start = lock(&self.shared).reports;
        self.wait_for(Instant::now() + timeout, |s| {
            s.reports >= start + n || s.fault.is_some() || s.exited
        })?;
        match self.fault() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

impl Drop for GcodeGantry {
    fn drop(&mut self) {
        {
            let mut s = lock(&self.shared);
            s.shutdown = true;
            s.velocity = Vector3::zeros();
        }
        if let Some(t) = self.thread.take() {
            // Bounded: the thread stops the printer (stop_timeout at most)
            // and returns.
            let _ = t.join();
        }
    }
}

impl Embodiment for GcodeGantry {
    fn name(&self) -> &str {
        &self.name
    }

    fn workspace(&self) -> WorkspaceBox {
        self.config.workspace
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities {
            kind: CommandKind::Velocity,
            rate_hz: 1.0 / self.config.cadence.as_secs_f64(),
            limits: self.config.limits,
        }
    }

    fn state(&mut self) -> Result<EmbodimentState> {
        let s = lock(&self.shared);
        if let Some(e) = self.fault_error(&s) {
            return Err(e);
        }
        let position = s
            .position
            .ok_or(Error::Internal("no position report yet"))?;
        Ok(EmbodimentState {
            position,
            velocity: s.velocity_estimate,
            tool_to_base: self.config.tool_to_base,
            time_ns: s.position_ns,
        })
    }

    fn command(&mut self, command: &Command) -> Result<()> {
        let v = match command {
            Command::Velocity(v) => v,
            Command::DeltaPose(_) => {
                return Err(Error::invalid(
                    "command",
                    format!(
                        "{command:?} for {}, which takes velocity commands",
                        self.name
                    ),
                ));
            }
        };
        if !v.iter().all(|x| x.is_finite()) {
            return Err(Error::NonFinite {
                what: "embodiment command",
            });
        }
        let mut s = lock(&self.shared);
        if let Some(e) = self.fault_error(&s) {
            return Err(e);
        }
        s.velocity = *v;
        s.velocity_at = Instant::now();
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        let mut s = lock(&self.shared);
        s.velocity = Vector3::zeros();
        if s.fault.is_some() || s.exited {
            // The thread stopped the printer when it faulted.
            return match s.stop_outcome {
                Some(StopOutcome::Undeliverable) | None => Err(self.error(
                    EmbodimentFault::Connection,
                    "the stop could not be delivered".into(),
                )),
                Some(_) => Ok(()),
            };
        }
        s.stop_requests += 1;
        drop(s);
        self.shared.changed.notify_all();
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// The wire: checksums, numbers, parsing of answers.

/// Marlin's checksum: the XOR of every byte of `N<n> <command>`.
pub fn checksum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0, |c, b| c ^ b)
}

/// `N<n> <command>*<checksum>` (without the line end).
pub fn numbered_line(n: u64, command: &str) -> String {
    let mut out = format!("N{n} {command}");
    let cs = checksum(out.as_bytes());
    let _ = write!(out, "*{cs}");
    out
}

/// Micrometres as millimetres with three decimals (`-1.005`).
fn write_mm(out: &mut String, um: i64) {
    let sign = if um < 0 { "-" } else { "" };
    let a = um.unsigned_abs();
    let _ = write!(out, "{sign}{}.{:03}", a / 1000, a % 1000);
}

/// A position report's fields, printer axes X, Y, Z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Logical position, mm.
    pub mm: [f64; 3],
    /// Stepper counts, if the report has them (`Count X:.. Y:.. Z:..`).
    pub counts: Option<[f64; 3]>,
}

/// One line from the firmware, classified.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reply {
    /// `ok`, perhaps with a position report on the same line.
    Ok(Option<Report>),
    /// A position report.
    Report(Report),
    /// `Resend: N` / `rs N`.
    Resend(u64),
    /// `busy:` (the firmware works on a long command).
    Busy,
    /// A checksum or line-number error (a resend request follows).
    LineError,
    /// Any other `Error:` (the firmware halted or failed).
    Error,
    /// `start`: the firmware (re)started.
    Start,
    /// Anything else (`echo:`, `wait`, banners, temperatures).
    Other,
}

fn field(text: &str, key: &str) -> Option<f64> {
    let at = text.find(key)? + key.len();
    let rest = text[at..].trim_start();
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+' || c == 'e'))
        .unwrap_or(rest.len());
    rest[..end].parse().ok().filter(|v: &f64| v.is_finite())
}

fn parse_report(text: &str) -> Option<Report> {
    let (logical, counts) = match text.find("Count") {
        Some(i) => (&text[..i], Some(&text[i + "Count".len()..])),
        None => (text, None),
    };
    let mm = [
        field(logical, "X:")?,
        field(logical, "Y:")?,
        field(logical, "Z:")?,
    ];
    let counts = counts.and_then(|c| Some([field(c, "X:")?, field(c, "Y:")?, field(c, "Z:")?]));
    Some(Report { mm, counts })
}

/// Classifies one line (already trimmed of its line end).
pub fn parse_reply(line: &str) -> Reply {
    let t = line.trim();
    if t == "ok" || t.starts_with("ok ") {
        return Reply::Ok(parse_report(&t[2..]));
    }
    let lower = t.to_ascii_lowercase();
    for prefix in ["resend:", "rs "] {
        if let Some(rest) = lower.strip_prefix(prefix) {
            let rest = rest.trim().trim_start_matches('n');
            if let Ok(n) = rest.trim().parse::<u64>() {
                return Reply::Resend(n);
            }
            return Reply::Other;
        }
    }
    if lower.starts_with("busy:") || lower.starts_with("echo:busy") {
        return Reply::Busy;
    }
    if lower.starts_with("error:") {
        let comm = ["checksum", "line number", "expected line", "last line"];
        return if comm.iter().any(|k| lower.contains(k)) {
            Reply::LineError
        } else {
            Reply::Error
        };
    }
    if t == "start" {
        return Reply::Start;
    }
    if t.starts_with("X:") {
        if let Some(r) = parse_report(t) {
            return Reply::Report(r);
        }
    }
    Reply::Other
}

/// Splits a byte stream into lines with a fixed buffer: partial lines wait
/// for their end, overlong and non-ASCII lines are dropped whole.
struct LineReader {
    buf: [u8; MAX_LINE],
    len: usize,
    overlong: bool,
    noisy: bool,
}

enum Piece<'a> {
    Line(&'a str),
    Noise,
    Overlong,
}

impl LineReader {
    fn new() -> Self {
        LineReader {
            buf: [0; MAX_LINE],
            len: 0,
            overlong: false,
            noisy: false,
        }
    }

    /// Feeds one byte; a finished line comes back.
    fn push(&mut self, b: u8) -> Option<Piece<'_>> {
        if b == b'\n' || b == b'\r' {
            let (len, overlong, noisy) = (self.len, self.overlong, self.noisy);
            self.len = 0;
            self.overlong = false;
            self.noisy = false;
            return if overlong {
                Some(Piece::Overlong)
            } else if noisy {
                Some(Piece::Noise)
            } else if len == 0 {
                None
            } else {
                // Printable ASCII only (checked below), so valid UTF-8.
                std::str::from_utf8(&self.buf[..len]).ok().map(Piece::Line)
            };
        }
        if !(0x20..0x7f).contains(&b) && b != b'\t' {
            self.noisy = true;
        }
        if self.len == MAX_LINE {
            self.overlong = true;
        } else if !self.overlong {
            self.buf[self.len] = b;
            self.len += 1;
        }
        None
    }
}

// ---------------------------------------------------------------------------
// The I/O thread.

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Handshake,
    Move,
    Poll,
    /// An M114 whose report ends something: the start-up, a resync after a
    /// stop, a jog.
    FinalPoll,
    QuickStop,
    Other,
}

impl Kind {
    fn is_poll(self) -> bool {
        matches!(self, Kind::Poll | Kind::FinalPoll)
    }
}

#[derive(Debug, Clone, Copy)]
struct InFlight {
    line: u64,
    kind: Kind,
}

/// A sent line kept for resends.
struct Sent {
    line: u64,
    kind: Kind,
    text: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// M110 sent at this instant; waiting for its ok.
    Handshake,
    /// G91, start-up lines and the first M114 queued.
    Starting,
    Running,
    /// Waiting for the M410's answer (sent at `since`).
    Stopping,
    /// Stopped after M410: M400 + M114 to take up the position again.
    Resyncing,
    /// Faulted or shut down: the stop is done.
    Done,
}

struct Link {
    port: serialport::TTYPort,
    config: GcodeConfig,
    shared: Arc<Shared>,
    reader: LineReader,
    next_line: u64,
    in_flight: VecDeque<InFlight>,
    ring: VecDeque<Sent>,
    /// Lines to send before anything else (resends, start-up), oldest first.
    backlog: VecDeque<(Kind, String)>,
    resend_from: Option<u64>,
    /// Repeated requests for `swallow_line` still to come.
    swallow_resends: usize,
    swallow_line: u64,
    poll_outstanding: bool,
    phase: Phase,
    phase_since: Instant,
    last_progress: Instant,
    /// Printer axes, µm: the sum of the moves sent.
    commanded_um: [i64; 3],
    /// Printer box, µm.
    box_um: [(i64, i64); 3],
    residual_mm: [f64; 3],
    ticks: u64,
    stops_seen: u64,
    stop_is_fault: bool,
    oks_since_stop: u64,
    m410_line: u64,
    jog_pending: bool,
    last_report: Option<(Instant, Vector3<f64>)>,
    stats: GcodeStats,
    text: String,
}

impl Link {
    fn new(port: serialport::TTYPort, config: GcodeConfig, shared: Arc<Shared>) -> Self {
        let mut box_um = [(0i64, 0i64); 3];
        for (i, m) in config.axes.iter().enumerate() {
            let s = if m.inverted { -1.0 } else { 1.0 };
            let a = (config.workspace.min[i] - config.origin_m[i]) * s * 1e6;
            let b = (config.workspace.max[i] - config.origin_m[i]) * s * 1e6;
            box_um[m.axis.index()] = (a.min(b).ceil() as i64, a.max(b).floor() as i64);
        }
        let now = Instant::now();
        Link {
            port,
            shared,
            reader: LineReader::new(),
            next_line: 0,
            in_flight: VecDeque::with_capacity(16),
            ring: VecDeque::with_capacity(RING_LINES),
            backlog: VecDeque::with_capacity(16),
            resend_from: None,
            swallow_resends: 0,
            swallow_line: 0,
            poll_outstanding: false,
            phase: Phase::Handshake,
            phase_since: now,
            last_progress: now,
            commanded_um: [0; 3],
            box_um,
            residual_mm: [0.0; 3],
            ticks: 0,
            stops_seen: 0,
            stop_is_fault: false,
            oks_since_stop: 0,
            m410_line: 0,
            jog_pending: false,
            last_report: None,
            stats: GcodeStats::default(),
            text: String::with_capacity(128),
            config,
        }
    }

    /// Printer mm → base frame m.
    fn to_base(&self, printer_mm: [f64; 3]) -> Vector3<f64> {
        Vector3::from_fn(|i, _| {
            let m = self.config.axes[i];
            let s = if m.inverted { -1.0 } else { 1.0 };
            self.config.origin_m[i] + s * printer_mm[m.axis.index()] * 1e-3
        })
    }

    /// Base frame vector (m or m/s) → printer axes (mm or mm/s).
    fn to_printer(&self, v: &Vector3<f64>) -> [f64; 3] {
        let mut p = [0.0; 3];
        for (i, m) in self.config.axes.iter().enumerate() {
            let s = if m.inverted { -1.0 } else { 1.0 };
            p[m.axis.index()] = s * v[i] * 1e3;
        }
        p
    }

    fn commanded_base(&self) -> Vector3<f64> {
        self.to_base(self.commanded_um.map(|u| u as f64 * 1e-3))
    }

    fn publish(&self, f: impl FnOnce(&mut SharedState)) {
        let mut s = lock(&self.shared);
        f(&mut s);
        s.stats = self.stats;
        s.commanded = self.commanded_base();
        drop(s);
        self.shared.changed.notify_all();
    }

    fn run(mut self) {
        self.io_loop();
        self.publish(|s| {
            s.exited = true;
            s.running = false;
        });
    }

    fn io_loop(&mut self) {
        let _ = serialport::SerialPort::clear(&self.port, serialport::ClearBuffer::Input);
        let cadence = self.config.cadence;
        let start = Instant::now();
        let mut next_tick = start + cadence;
        let mut handshake_sent = start;
        if self.send_handshake().is_err() {
            return;
        }
        let mut buf = [0u8; 512];
        loop {
            match self.port.read(&mut buf) {
                Ok(0) => self.fault(EmbodimentFault::Connection, "the port closed".into()),
                Ok(n) => {
                    for &b in &buf[..n] {
                        self.byte(b);
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => self.fault(
                    EmbodimentFault::Connection,
                    format!("reading the port failed: {e}"),
                ),
            }
            if self.phase == Phase::Done {
                return;
            }
            let now = Instant::now();
            match self.phase {
                Phase::Handshake => {
                    if now - start > self.config.connect_timeout {
                        self.fault(
                            EmbodimentFault::Timeout,
                            format!(
                                "no answer to M110 within {:?} (is a printer on {} at {} baud?)",
                                self.config.connect_timeout, self.config.port, self.config.baud
                            ),
                        );
                    } else if now - handshake_sent > Duration::from_secs(1) {
                        // A board that resets when its port opens missed it.
                        handshake_sent = now;
                        self.in_flight.clear();
                        if self.send_handshake().is_err() {
                            return;
                        }
                    }
                }
                Phase::Starting if now - start > self.config.connect_timeout => {
                    self.fault(
                        EmbodimentFault::Timeout,
                        format!(
                            "no starting position within {:?}",
                            self.config.connect_timeout
                        ),
                    );
                }
                Phase::Stopping if now - self.phase_since > self.config.stop_timeout => {
                    self.emergency_stop();
                }
                _ => {}
            }
            if matches!(
                self.phase,
                Phase::Running | Phase::Starting | Phase::Resyncing
            ) && !self.in_flight.is_empty()
                && now - self.last_progress > self.config.ack_timeout
            {
                let front = self.in_flight[0].line;
                let text = self.ring_text(front).unwrap_or("?").to_string();
                self.fault(
                    EmbodimentFault::Timeout,
                    format!(
                        "no answer to line {front} ({text}) within {:?}",
                        self.config.ack_timeout
                    ),
                );
            }
            if self.phase == Phase::Done {
                return;
            }
            self.check_requests();
            if self.phase == Phase::Done {
                return;
            }
            self.drain_backlog();
            if now >= next_tick {
                next_tick += cadence;
                if next_tick < now {
                    if self.phase == Phase::Running {
                        // Deadlines passed while this thread was not running.
                        let lost = (now - next_tick).as_nanos() / cadence.as_nanos().max(1) + 1;
                        self.stats.late_ticks += lost as u64;
                    }
                    next_tick = now + cadence;
                }
                if self.phase == Phase::Running {
                    self.tick();
                }
            }
        }
    }

    fn ring_text(&self, line: u64) -> Option<&str> {
        self.ring
            .iter()
            .find(|s| s.line == line)
            .map(|s| s.text.as_str())
    }

    fn send_handshake(&mut self) -> std::io::Result<()> {
        self.next_line = 0;
        self.ring.clear();
        self.send(Kind::Handshake, "M110 N0")
    }

    /// Writes a numbered line (`resend` keeps its number).
    fn send_numbered(
        &mut self,
        kind: Kind,
        command: &str,
        resend: Option<u64>,
    ) -> std::io::Result<()> {
        let line = resend.unwrap_or(self.next_line);
        self.text.clear();
        let _ = write!(self.text, "N{line} {command}");
        let cs = checksum(self.text.as_bytes());
        let _ = writeln!(self.text, "*{cs}");
        let r = write_all(&mut self.port, self.text.as_bytes());
        if let Err(e) = r {
            self.fault(
                EmbodimentFault::Connection,
                format!("writing line {line} failed: {e}"),
            );
            return Err(e);
        }
        self.stats.lines_sent += 1;
        if self.in_flight.is_empty() {
            self.last_progress = Instant::now();
        }
        self.in_flight.push_back(InFlight { line, kind });
        self.stats.max_in_flight = self.stats.max_in_flight.max(self.in_flight.len() as u64);
        match resend {
            Some(_) => self.stats.lines_resent += 1,
            None => {
                self.next_line += 1;
                if self.ring.len() == RING_LINES {
                    if let Some(mut old) = self.ring.pop_front() {
                        old.text.clear();
                        old.text.push_str(command);
                        old.line = line;
                        old.kind = kind;
                        self.ring.push_back(old);
                    }
                } else {
                    self.ring.push_back(Sent {
                        line,
                        kind,
                        text: command.to_string(),
                    });
                }
            }
        }
        if kind == Kind::Poll {
            self.poll_outstanding = true;
            self.stats.polls += 1;
        }
        Ok(())
    }

    fn send(&mut self, kind: Kind, command: &str) -> std::io::Result<()> {
        self.send_numbered(kind, command, None)
    }

    fn room(&self) -> bool {
        self.in_flight.len() < self.config.window
    }

    /// Sends what waits (resent lines first, then queued lines), window
    /// permitting.
    fn drain_backlog(&mut self) {
        while self.room() && self.phase != Phase::Done {
            if let Some(from) = self.resend_from {
                self.resend_from = (from + 1 < self.next_line).then_some(from + 1);
                let Some(i) = self.ring.iter().position(|s| s.line == from) else {
                    continue;
                };
                let (kind, text) = (self.ring[i].kind, std::mem::take(&mut self.ring[i].text));
                let r = self.send_numbered(kind, &text, Some(from));
                self.ring[i].text = text;
                if r.is_err() {
                    return;
                }
                continue;
            }
            let Some((kind, text)) = self.backlog.pop_front() else {
                break;
            };
            if self.send(kind, &text).is_err() {
                return;
            }
        }
    }

    fn check_requests(&mut self) {
        let (stop_requests, shutdown, user, jog) = {
            let mut s = lock(&self.shared);
            let user = if self.phase == Phase::Running && self.backlog.len() < 4 {
                s.user_lines.pop_front()
            } else {
                None
            };
            let jog = if self.phase == Phase::Running && !self.jog_pending {
                s.jog.take()
            } else {
                None
            };
            (s.stop_requests, s.shutdown, user, jog)
        };
        if let Some(line) = user {
            self.backlog.push_back((Kind::Other, line));
        }
        if let Some((delta, feed)) = jog {
            let d = self.to_printer(&delta);
            let um = d.map(|v| (v * 1e3).round() as i64);
            let feed = feed.min(self.config.limits.max_speed * 60e3).max(1.0);
            self.queue_move(um, feed, true);
            self.backlog.push_back((Kind::Other, "M400".into()));
            self.backlog.push_back((Kind::FinalPoll, "M114".into()));
            self.jog_pending = true;
        }
        if shutdown && !matches!(self.phase, Phase::Stopping | Phase::Done) {
            self.stop_is_fault = true;
            self.begin_stop();
        } else if stop_requests != self.stops_seen
            && matches!(self.phase, Phase::Running | Phase::Resyncing)
        {
            self.stops_seen = stop_requests;
            self.stop_is_fault = false;
            self.begin_stop();
        } else if stop_requests != self.stops_seen && self.phase == Phase::Starting {
            // Nothing moves yet.
            self.stops_seen = stop_requests;
            self.publish(|s| s.stops_done = stop_requests);
        }
    }

    /// Clamps a move of `um` (printer µm) to the soft limits, writes it to the
    /// backlog (`jog`) or sends it, and books it.
    fn queue_move(&mut self, mut um: [i64; 3], feed_mm_min: f64, jog: bool) -> bool {
        let mut clamped = false;
        for ((d, &cur), &(lo, hi)) in um.iter_mut().zip(&self.commanded_um).zip(&self.box_um) {
            let target = (cur + *d).clamp(cur.min(lo), cur.max(hi));
            if target != cur + *d {
                clamped = true;
            }
            *d = target - cur;
        }
        if clamped {
            self.stats.clamped_moves += 1;
            self.residual_mm = [0.0; 3];
        }
        if um == [0; 3] {
            return false;
        }
        let mut cmd = String::with_capacity(48);
        cmd.push_str("G1");
        for (a, axis) in [Axis::X, Axis::Y, Axis::Z].iter().enumerate() {
            if um[a] != 0 {
                cmd.push(' ');
                cmd.push(axis.letter());
                write_mm(&mut cmd, um[a]);
            }
        }
        let _ = write!(cmd, " F{}", feed_mm_min.round().max(1.0) as u64);
        if jog {
            self.backlog.push_back((Kind::Move, cmd));
        } else if self.send(Kind::Move, &cmd).is_err() {
            return false;
        }
        for (c, d) in self.commanded_um.iter_mut().zip(um) {
            *c += d;
        }
        self.stats.moves += 1;
        true
    }

    fn tick(&mut self) {
        self.ticks += 1;
        let (mut v, fresh) = {
            let s = lock(&self.shared);
            (
                s.velocity,
                s.velocity_at.elapsed() <= self.config.command_timeout,
            )
        };
        if !fresh {
            v = Vector3::zeros();
        }
        let speed = v.norm();
        if speed > self.config.limits.max_speed {
            v *= self.config.limits.max_speed / speed;
        }
        let moving = v.norm() > 0.0 && !self.jog_pending;
        if !moving {
            self.residual_mm = [0.0; 3];
        }
        if moving && self.resend_from.is_none() && self.backlog.is_empty() {
            if self.room() {
                let dt = self.config.cadence.as_secs_f64();
                let d = self.to_printer(&(v * dt));
                let mut um = [0i64; 3];
                for a in 0..3 {
                    self.residual_mm[a] += d[a];
                    um[a] = (self.residual_mm[a] * 1e3).round() as i64;
                    self.residual_mm[a] -= um[a] as f64 * 1e-3;
                }
                let len_mm = (um.iter().map(|u| (*u as f64 * 1e-3).powi(2)).sum::<f64>()).sqrt();
                let feed = len_mm / dt * 60.0;
                self.queue_move(um, feed, false);
            } else {
                self.stats.throttled_ticks += 1;
            }
        }
        if self.phase == Phase::Running
            && self.ticks % u64::from(self.config.poll_every) == 0
            && !self.poll_outstanding
            && self.room()
        {
            let _ = self.send(Kind::Poll, "M114");
        }
        self.publish(|_| {});
    }

    fn begin_stop(&mut self) {
        self.backlog.clear();
        self.resend_from = None;
        self.residual_mm = [0.0; 3];
        self.oks_since_stop = 0;
        self.stats.quick_stops += 1;
        self.m410_line = self.next_line;
        self.phase = Phase::Stopping;
        self.phase_since = Instant::now();
        if self.send(Kind::QuickStop, "M410").is_err() {
            self.finish_stop(StopOutcome::Undeliverable);
        }
    }

    fn emergency_stop(&mut self) {
        self.stats.emergency_stops += 1;
        let outcome = match write_all(&mut self.port, b"M112\n") {
            Ok(()) => StopOutcome::EmergencyStopSent,
            Err(_) => StopOutcome::Undeliverable,
        };
        if !self.stop_is_fault {
            // The board is dead after M112: that is a fault now.
            self.stop_is_fault = true;
            self.record_fault(
                EmbodimentFault::Timeout,
                format!(
                    "M410 was not answered within {:?}; M112 sent",
                    self.config.stop_timeout
                ),
            );
        }
        self.finish_stop(outcome);
    }

    fn finish_stop(&mut self, outcome: StopOutcome) {
        let seen = self.stops_seen;
        if self.stop_is_fault {
            self.phase = Phase::Done;
        } else {
            // Take up the position where the printer stopped.
            self.phase = Phase::Resyncing;
            self.backlog.push_back((Kind::Other, "M400".into()));
            self.backlog.push_back((Kind::FinalPoll, "M114".into()));
        }
        self.publish(|s| {
            s.stop_outcome = Some(outcome);
            s.stops_done = seen;
            s.velocity = Vector3::zeros();
        });
    }

    fn record_fault(&mut self, fault: EmbodimentFault, reason: String) {
        self.publish(|s| {
            if s.fault.is_none() {
                s.fault = Some((fault, reason));
            }
            s.running = false;
        });
    }

    /// A fault: record it (the first one wins) and stop the printer.
    fn fault(&mut self, fault: EmbodimentFault, reason: String) {
        if self.phase == Phase::Done {
            return;
        }
        let link_gone = fault == EmbodimentFault::Connection;
        self.record_fault(fault, reason);
        self.stop_is_fault = true;
        if self.phase == Phase::Stopping {
            if link_gone {
                self.finish_stop(StopOutcome::Undeliverable);
            }
            return;
        }
        if link_gone {
            // Try anyway: a write may still get through a half-closed link.
            self.stats.quick_stops += 1;
            self.stats.emergency_stops += 1;
            let sent = write_all(&mut self.port, b"M410\nM112\n").is_ok();
            self.finish_stop(if sent {
                StopOutcome::EmergencyStopSent
            } else {
                StopOutcome::Undeliverable
            });
            return;
        }
        self.begin_stop();
    }

    fn byte(&mut self, b: u8) {
        let piece = match self.reader.push(b) {
            None => return,
            Some(Piece::Noise) => {
                self.stats.noise_lines += 1;
                return;
            }
            Some(Piece::Overlong) => {
                self.stats.overlong_lines += 1;
                return;
            }
            Some(Piece::Line(l)) => parse_reply(l),
        };
        self.reply(piece);
    }

    fn reply(&mut self, reply: Reply) {
        let now = Instant::now();
        match reply {
            Reply::Ok(report) => {
                self.last_progress = now;
                self.stats.oks += 1;
                let Some(done) = self.in_flight.pop_front() else {
                    self.stats.unexpected_oks += 1;
                    return;
                };
                self.acked(done);
                match report {
                    Some(r) if done.kind.is_poll() => self.report(r, done),
                    Some(_) => self.lost_ok(done),
                    None => {}
                }
            }
            Reply::Report(r) => {
                // Marlin's form: the report, then the M114's ok.
                self.last_progress = now;
                match self.in_flight.front().copied() {
                    Some(f) if f.kind.is_poll() => self.report(r, f),
                    Some(f) => self.lost_ok(f),
                    None => self.stats.ignored_lines += 1,
                }
            }
            Reply::Resend(n) => {
                self.last_progress = now;
                self.resend(n);
            }
            Reply::Busy => {
                self.last_progress = now;
                self.stats.busy += 1;
            }
            Reply::LineError => self.stats.line_errors += 1,
            Reply::Error | Reply::Start => {
                let what = if reply == Reply::Start {
                    "the firmware restarted (start)".to_string()
                } else {
                    "the firmware reported an error".to_string()
                };
                match self.phase {
                    Phase::Handshake => self.stats.ignored_lines += 1,
                    _ => self.fault(EmbodimentFault::Firmware, what),
                }
            }
            Reply::Other => self.stats.ignored_lines += 1,
        }
    }

    fn lost_ok(&mut self, front: InFlight) {
        if matches!(self.phase, Phase::Stopping | Phase::Done) {
            return;
        }
        let text = self.ring_text(front.line).unwrap_or("?").to_string();
        self.fault(
            EmbodimentFault::Protocol,
            format!(
                "a position report came while line {} ({text}) was unanswered: an ok was lost",
                front.line
            ),
        );
    }

    /// One line acknowledged.
    fn acked(&mut self, done: InFlight) {
        if done.kind.is_poll() {
            // Its report came with or before this ok (or never will).
            self.poll_outstanding = false;
        }
        if self.phase == Phase::Stopping {
            // After a fault the count of oks may be off; any answer shows
            // the firmware heard the M410.
            if (done.line == self.m410_line && done.kind == Kind::QuickStop) || self.stop_is_fault {
                self.finish_stop(StopOutcome::QuickStopAnswered);
            }
            return;
        }
        if self.phase == Phase::Handshake && done.kind == Kind::Handshake {
            self.phase = Phase::Starting;
            self.phase_since = Instant::now();
            self.backlog.push_back((Kind::Other, "G91".into()));
            for l in self.config.init_commands.clone() {
                self.backlog.push_back((Kind::Other, l));
            }
            self.backlog.push_back((Kind::FinalPoll, "M114".into()));
        }
    }

    fn report(&mut self, r: Report, poll: InFlight) {
        self.poll_outstanding = false;
        self.stats.reports += 1;
        let printer_mm = match (self.config.units, r.counts) {
            (Units::Steps { per_mm }, Some(c)) => {
                [c[0] / per_mm[0], c[1] / per_mm[1], c[2] / per_mm[2]]
            }
            _ => r.mm,
        };
        let p = self.to_base(printer_mm);
        let now = Instant::now();
        let mut vel = Vector3::zeros();
        if let Some((t, q)) = self.last_report {
            let dt = (now - t).as_secs_f64();
            if dt > 1e-4 {
                vel = (p - q) / dt;
            }
        }
        self.last_report = Some((now, p));
        let (mut became_running, mut jog_done) = (false, false);
        if poll.kind == Kind::FinalPoll {
            match self.phase {
                Phase::Starting | Phase::Resyncing => {
                    // The firmware's logical position is the commanded one.
                    self.commanded_um = r.mm.map(|v| (v * 1e3).round() as i64);
                    self.residual_mm = [0.0; 3];
                    self.phase = Phase::Running;
                    became_running = true;
                }
                Phase::Running if self.jog_pending => {
                    self.jog_pending = false;
                    jog_done = true;
                }
                _ => {}
            }
        }
        let ns = monotonic_ns();
        self.publish(|s| {
            s.velocity_estimate += (vel - s.velocity_estimate) * 0.5;
            s.position = Some(p);
            s.position_ns = ns;
            s.reports += 1;
            if became_running {
                s.running = true;
            }
            if jog_done {
                s.jogs_done += 1;
            }
        });
    }

    fn resend(&mut self, n: u64) {
        if self.phase == Phase::Handshake {
            // Before the numbering is agreed a resend means nothing: the
            // M110 retry starts it again.
            return;
        }
        if self.swallow_resends > 0 && n == self.swallow_line {
            // A line sent before the rewind, rejected for the same reason.
            self.swallow_resends -= 1;
            self.stats.resends_swallowed += 1;
            return;
        }
        if self.phase == Phase::Stopping {
            // No motion is resent while stopping: line n becomes the M410.
            self.ring.retain(|s| s.line < n);
            self.next_line = n;
            self.swallow_resends = self.in_flight.len().saturating_sub(1);
            self.swallow_line = n;
            self.m410_line = n;
            self.stats.resends += 1;
            let _ = self.send(Kind::QuickStop, "M410");
            return;
        }
        if !self.ring.iter().any(|s| s.line == n) {
            let (lo, hi) = (
                self.ring.front().map_or(0, |s| s.line),
                self.ring.back().map_or(0, |s| s.line),
            );
            self.fault(
                EmbodimentFault::Protocol,
                format!("the firmware asked for line {n} again; lines {lo}..={hi} are kept"),
            );
            return;
        }
        self.stats.resends += 1;
        // Every line in flight but the oldest (which this request answers)
        // will be rejected too, each with a request for the same line.
        self.swallow_resends = self.in_flight.len().saturating_sub(1);
        self.swallow_line = n;
        self.resend_from = Some(n);
    }
}

/// Writes all of `bytes`, retrying short writes and timeouts for up to 200 ms.
fn write_all(port: &mut serialport::TTYPort, mut bytes: &[u8]) -> std::io::Result<()> {
    let deadline = Instant::now() + Duration::from_millis(200);
    while !bytes.is_empty() {
        match port.write(bytes) {
            Ok(0) => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::WriteZero,
                    "the port took no bytes",
                ));
            }
            Ok(n) => bytes = &bytes[n..],
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted
                ) && Instant::now() < deadline => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksums_are_marlins() {
        // Independently: XOR of "N0 M110 N0" is 125 (Marlin's documentation example
        // for "N0 M110 N0*125").
        assert_eq!(numbered_line(0, "M110 N0"), "N0 M110 N0*125");
        assert_eq!(checksum(b""), 0);
        assert_eq!(checksum(b"ab"), b'a' ^ b'b');
    }

    #[test]
    fn millimetres_are_exact() {
        let mut s = String::new();
        for (um, text) in [
            (0, "0.000"),
            (1, "0.001"),
            (-1005, "-1.005"),
            (12345, "12.345"),
        ] {
            s.clear();
            write_mm(&mut s, um);
            assert_eq!(s, text);
        }
    }

    #[test]
    fn replies_are_classified() {
        assert_eq!(parse_reply("ok"), Reply::Ok(None));
        assert_eq!(parse_reply("ok N12 P15 B3"), Reply::Ok(None));
        assert_eq!(parse_reply("Resend: 12"), Reply::Resend(12));
        assert_eq!(parse_reply("Resend:7"), Reply::Resend(7));
        assert_eq!(parse_reply("rs N9"), Reply::Resend(9));
        assert_eq!(parse_reply("rs 9"), Reply::Resend(9));
        assert_eq!(parse_reply("busy:processing"), Reply::Busy);
        assert_eq!(parse_reply("echo:busy: processing"), Reply::Busy);
        assert_eq!(parse_reply("echo:Unknown command"), Reply::Other);
        assert_eq!(parse_reply("wait"), Reply::Other);
        assert_eq!(parse_reply("SD card ok"), Reply::Other);
        assert_eq!(parse_reply("start"), Reply::Start);
        assert_eq!(
            parse_reply("Error:checksum mismatch, Last Line: 3"),
            Reply::LineError
        );
        assert_eq!(
            parse_reply("Error:Line Number is not Last Line Number+1, Last Line: 5"),
            Reply::LineError
        );
        assert_eq!(
            parse_reply("Error:Printer halted. kill() called!"),
            Reply::Error
        );
        assert_eq!(
            parse_reply("ok T:21.30 /0.00 B:21.30 /0.00"),
            Reply::Ok(None)
        );
        let marlin = parse_reply("X:10.00 Y:-2.50 Z:0.30 E:0.00 Count X:800 Y:-200 Z:120");
        assert_eq!(
            marlin,
            Reply::Report(Report {
                mm: [10.0, -2.5, 0.3],
                counts: Some([800.0, -200.0, 120.0])
            })
        );
        let virt =
            parse_reply("ok X:110.0 Y:0.30000000000000004 Z:5 E:0.0 Count: A:11000 B:30 C:500");
        match virt {
            Reply::Ok(Some(r)) => {
                assert_eq!(r.mm, [110.0, 0.30000000000000004, 5.0]);
                assert_eq!(r.counts, None);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(parse_reply("X:nan Y:0 Z:0"), Reply::Other);
    }

    #[test]
    fn the_reader_drops_noise_and_overlong_lines_whole() {
        let mut r = LineReader::new();
        let mut out = Vec::new();
        let mut feed = |r: &mut LineReader, bytes: &[u8]| {
            for &b in bytes {
                match r.push(b) {
                    Some(Piece::Line(l)) => out.push(l.to_string()),
                    Some(Piece::Noise) => out.push("<noise>".into()),
                    Some(Piece::Overlong) => out.push("<long>".into()),
                    None => {}
                }
            }
        };
        feed(&mut r, b"o");
        feed(&mut r, b"k\r\n\x80\xff\n");
        feed(&mut r, &[b'a'; MAX_LINE + 10]);
        feed(&mut r, b"\nok X:1 Y:2 Z:3\n\n");
        assert_eq!(out, ["ok", "<noise>", "<long>", "ok X:1 Y:2 Z:3"]);
    }

    /// A 220 mm bed printer, as the tests drive it.
    fn printer() -> RobotDescription {
        RobotDescription {
            name: "printer".into(),
            kind: crate::embodiment::CommandKind::DeltaPose,
            rate_hz: 20.0,
            limits: crate::embodiment::Limits {
                max_speed: 0.2,
                max_accel: 1.5,
                max_jerk: 300.0,
            },
            workspace: WorkspaceBox::centred([0.11, 0.11, 0.10], [0.20, 0.20, 0.15]),
            tool_to_base: nalgebra::Rotation3::identity(),
        }
    }

    #[test]
    fn configs_are_checked() {
        let mut c = GcodeConfig::marlin("/dev/null", &printer());
        c.validate().unwrap();
        c.axes[1].axis = Axis::X;
        assert!(c.validate().is_err());
        let mut c = GcodeConfig::marlin("/dev/null", &printer());
        c.window = 0;
        assert!(c.validate().is_err());
        let mut c = GcodeConfig::marlin("/dev/null", &printer());
        c.init_commands.push("G1 X1*3".into());
        assert!(c.validate().is_err());
    }
}
