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
//! and no more than `window` lines (2–4) are ever unanswered, holding no
//! more bytes than the firmware's receive buffer keeps (`rx_buffer`, below).
//! A tick that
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
//! board may reset when its port opens), then `G91`, `M115` (the
//! firmware's capabilities), the configured start-up lines, and an `M114`
//! for the starting position. Answers:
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
//! - `Cap:EMERGENCY_PARSER:1` (or `:0`), among `M115`'s capability lines:
//!   whether the firmware has Marlin's emergency parser (below).
//! - `echo:`, `wait`, `//` comments, temperature reports, start-up banners:
//!   ignored (counted). Bytes that are not printable ASCII, and lines longer
//!   than the reader's buffer ([`MAX_LINE`]), are dropped up to the next
//!   line end (counted); if they ate an `ok`, the acknowledgement timeout
//!   says so.
//!
//! # Safety
//!
//! Soft limits from the workspace box are enforced before a move is sent:
//! each move is clamped so the commanded position stays inside the box,
//! and the commanded position is kept in whole micrometres, exactly what
//! was sent. `connect` refuses a starting position outside the box
//! ([`crate::ErrorKind::InvalidArgument`], naming the printer axis, its
//! value, the limits and the base axis), unless
//! [`GcodeConfig::allow_start_outside`] is set for bring-up; from outside,
//! a move may only approach the box.
//!
//! The limits hold only while the adapter alone decides the firmware's
//! modes: [`GcodeGantry::send_gcode`] and the start-up lines pass an
//! allow-list ([`allow`]) that lets through motion the adapter can bound
//! and queries, and refuses everything modal or configuration-changing
//! (`G90`, `G28`, `G92`, `M211`, ...), naming the word and why.
//!
//! The receive buffer: Marlin drops bytes that arrive while its receive
//! buffer (`RX_BUFFER_SIZE`, 128 bytes unless built otherwise) is full, and
//! a dropped byte may be the stop's. So the unanswered lines never hold
//! more than [`GcodeConfig::rx_buffer`] − 1 bytes, and of those a reserve
//! (about 20 bytes) is kept for the stop, `M410` and the `M112` that may
//! follow it: the stop always gets in.
//!
//! The stop: on [`Embodiment::stop`] and on any fault the thread stops
//! sending motion and sends `M410` (quick stop: the planned moves are
//! dropped and the steppers halt at once); if `M410` is not answered
//! within `stop_timeout` it sends `M112` (emergency stop, the board then
//! needs a reset). How fast that is depends on Marlin's emergency parser,
//! which `connect` asks about with `M115` ([`GcodeGantry::emergency_parser`]):
//!
//! - With it (`Cap:EMERGENCY_PARSER:1`), `M410` and `M112` act as their
//!   bytes arrive, ahead of whatever waits in the firmware's queue.
//! - Without it (`:0`, or no such line), both are ordinary commands: they
//!   run when they reach the front of the command queue, after every line
//!   ahead of them. `M112` is then no faster than `M410` (the same queue)
//!   and kills the board, so `M410` stays the stop. What delays it is what
//!   is ahead: a `G1` is done once the planner has a free block (when the
//!   planner is full, once a planned move has run); a `G4` or `M400` only
//!   once every planned move has run. The planned moves themselves do not
//!   delay it: `M410` drops them when it runs. So the adapter keeps that
//!   queue shallow: one line in flight at a time (whatever `window` says),
//!   so the stop has at most one line ahead of it, worth one move (one
//!   cadence of motion); no `G4` or `M400` from the user (the adapter's own
//!   `M400` follows only a stop or a jog's move); and the receive buffer's
//!   reserve. `connect` logs a warning ([`log::warn!`]). The price is
//!   throughput: one line per round trip, polls taking turns with moves.
//!
//! Every wait has a timeout: an unanswered line (`ack_timeout`, extended
//! by `busy:`), the handshake (`connect_timeout`), a controller that
//! stopped commanding (`command_timeout`: the thread then holds still).
//!
//! # Code layout
//!
//! - [`config`]: [`GcodeConfig`] and its checks.
//! - [`allow`]: the allow-list of user and start-up lines.
//! - [`wire`]: the pure line codec, framing of numbered lines and the
//!   classification of answers.
//! - [`link`]: everything above as a state machine without I/O
//!   ([`link::Link`]): bytes and the time go in, bytes to write and the
//!   state come out. The time is passed in, never read, so the tests drive
//!   it with a fake clock and scripted answers.
//! - here: [`GcodeGantry`], the [`Embodiment`], and its I/O thread, a thin
//!   shell around the link: read the port (waiting at most until the
//!   link's next deadline), feed the bytes and the time in, write what it
//!   gives out, publish its state to the control path.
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

pub mod allow;
pub mod config;
pub mod link;
pub mod wire;

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Vector3;

pub use self::allow::{Allowed, Source};
pub use self::config::{
    Axis, AxisMap, Dialect, GcodeConfig, MARLIN_RX_BUFFER, MAX_USER_LINE, MIN_RX_BUFFER, Units,
};
pub use self::link::{GcodeStats, Link, RING_LINES, StopOutcome};
pub use self::wire::{MAX_LINE, Reply, Report, checksum, numbered_line, parse_reply};
use super::{Capabilities, Command, CommandKind, Embodiment, EmbodimentState, WorkspaceBox};
use crate::clock::monotonic_ns;
use crate::error::{EmbodimentFault, Error, Result};

/// User lines that may wait to be sent.
const USER_QUEUE: usize = 8;

/// Longest the I/O thread waits for bytes before it looks at the control
/// path's requests again: stops, jogs and user lines reach the link within
/// this.
const REQUEST_POLL: Duration = Duration::from_millis(5);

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
    /// When it was commanded, [`monotonic_ns`].
    velocity_at: u64,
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
    /// The fault is the refusal of a start outside the workspace.
    start_refused: bool,
    /// What `M115` said of the emergency parser.
    emergency_parser: Option<bool>,
    /// The number the link's next line gets.
    next_line: u64,
    stop_outcome: Option<StopOutcome>,
    stats: GcodeStats,
    running: bool,
    exited: bool,
}

fn lock(shared: &Shared) -> MutexGuard<'_, SharedState> {
    shared.state.lock().unwrap_or_else(PoisonError::into_inner)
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
                velocity_at: monotonic_ns(),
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
                start_refused: false,
                emergency_parser: None,
                next_line: 0,
                stop_outcome: None,
                stats: GcodeStats::default(),
                running: false,
                exited: false,
            }),
            changed: Condvar::new(),
        });
        let link = Link::new(&config, monotonic_ns())?;
        let io = IoThread {
            port,
            link,
            shared: shared.clone(),
            stops_finished: 0,
        };
        let thread = std::thread::Builder::new()
            .name("tactile-gcode".into())
            .spawn(move || io.run())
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
        if let (true, Some((_, reason))) = (s.start_refused, &s.fault) {
            return Err(Error::invalid("starting position", reason.clone()));
        }
        if let Some(e) = gantry.fault_error(&s) {
            return Err(e);
        }
        if !s.running {
            return Err(gantry.error(
                EmbodimentFault::Timeout,
                "the I/O thread did not finish the handshake".into(),
            ));
        }
        let emergency_parser = s.emergency_parser;
        drop(s);
        if emergency_parser != Some(true) {
            log::warn!(
                "{}: the firmware reports no emergency parser ({}): M410 and M112 wait in its \
                 command queue, so the adapter keeps one line in flight and refuses G4/M400 \
                 (enable EMERGENCY_PARSER in Marlin's Configuration_adv.h for immediate stops)",
                gantry.name,
                match emergency_parser {
                    Some(false) => "Cap:EMERGENCY_PARSER:0",
                    _ => "no Cap:EMERGENCY_PARSER line in its M115 report",
                }
            );
        }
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

    /// Whether the firmware has Marlin's emergency parser, as its `M115`
    /// reported at connect: `Some(true)` (`Cap:EMERGENCY_PARSER:1`),
    /// `Some(false)` (`:0`), `None` (not reported). Anything but
    /// `Some(true)` is treated as absent, which `connect` logs as a warning
    /// ([`log::warn!`]): stops then wait in the firmware's command queue,
    /// so the adapter keeps one line in flight at a time and refuses lines
    /// that wait for the planned moves (`G4`, `M400`); see the
    /// [module docs](self#safety).
    pub fn emergency_parser(&self) -> Option<bool> {
        lock(&self.shared).emergency_parser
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

    /// Queues one G-code line, numbered and checksummed like the moves,
    /// sent when the window has room. The line must pass the allow-list
    /// ([`allow`]): relative moves `G0`/`G1` with `X Y Z` and `F` (clamped
    /// by the soft limits like the adapter's own, the feed capped at the
    /// speed limit), `G4` and `M400`, the queries `M105 M114 M115 M119
    /// M503`, a servo `M280 P.. S..`, a slowing feed override `M220
    /// S1..100`. Everything modal or configuration-changing (`G90`, `G91`,
    /// `G20`/`G21`, `G28`, `G92`, `M92`, `M211`, `M500`–`M502`, `M120`/
    /// `M121`, `M206`, `T`...) is refused: the adapter's soft limits hold
    /// only while it alone decides the firmware's modes.
    ///
    /// Errors ([`crate::ErrorKind::InvalidArgument`], the message naming the
    /// word and why): the line is refused by the allow-list, or is not
    /// printable ASCII of at most [`MAX_USER_LINE`] bytes without `*` or
    /// `;`; `G4`/`M400` while the firmware has no emergency parser; the
    /// queue of `8` lines is full. Or the link has faulted.
    pub fn send_gcode(&mut self, line: &str) -> Result<()> {
        let mut s = lock(&self.shared);
        link::check_sendable(&self.config, s.next_line, s.emergency_parser, line)?;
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
        s.velocity_at = monotonic_ns();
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
// The I/O thread: the port and the clock around the link.

struct IoThread {
    port: serialport::TTYPort,
    link: Link,
    shared: Arc<Shared>,
    /// The link's count of finished stops when last published.
    stops_finished: u64,
}

impl IoThread {
    fn run(mut self) {
        let _ = serialport::SerialPort::clear(&self.port, serialport::ClearBuffer::Input);
        // The handshake.
        self.publish();
        self.flush();
        self.publish();
        let mut buf = [0u8; 512];
        while !self.link.is_done() {
            let now = monotonic_ns();
            let wait = self.link.next_deadline().saturating_sub(now);
            let wait = Duration::from_nanos(wait).min(REQUEST_POLL);
            // Only sets a field of the port (its reads poll with it).
            let _ = serialport::SerialPort::set_timeout(&mut self.port, wait);
            match self.port.read(&mut buf) {
                Ok(0) => self.link.connection_lost("the port closed"),
                Ok(n) => self.link.receive(&buf[..n], monotonic_ns()),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => self
                    .link
                    .connection_lost(&format!("reading the port failed: {e}")),
            }
            self.take_requests();
            self.link.poll(monotonic_ns());
            // Published before it is written: whoever sees a line on the
            // wire (the firmware, then its user) must find the state that
            // sent it (a fault, the stop under way, the commanded
            // position) already there. Writing first let wait_stopped()
            // return None at an M410 the firmware had just answered.
            self.publish_if_changed();
            self.flush();
            // A failed write faults the link.
            self.publish_if_changed();
        }
        self.publish();
        let mut s = lock(&self.shared);
        s.exited = true;
        s.running = false;
        drop(s);
        self.shared.changed.notify_all();
    }

    /// Hands the control path's newest velocity and requests to the link.
    fn take_requests(&mut self) {
        let link = &mut self.link;
        let mut s = lock(&self.shared);
        link.set_velocity(s.velocity, s.velocity_at);
        if link.wants_gcode() {
            if let Some(line) = s.user_lines.pop_front() {
                // Checked by send_gcode already.
                let _ = link.queue_gcode(line);
            }
        }
        if link.wants_jog() {
            if let Some((delta, feed)) = s.jog.take() {
                // Checked by jog already.
                let _ = link.jog(delta, feed);
            }
        }
        while link.stops_asked() < s.stop_requests {
            link.stop();
        }
        if s.shutdown {
            link.shutdown();
        }
    }

    /// Writes what the link gives out and tells it how that went.
    fn flush(&mut self) {
        // Writes wait for room with the port's timeout; the read's may
        // have been zero.
        let _ = serialport::SerialPort::set_timeout(&mut self.port, REQUEST_POLL);
        // A failed write faults the link, which then gives out its
        // last-resort stop once; a third round never has anything to do.
        for _ in 0..3 {
            if self.link.output().is_empty() {
                return;
            }
            match write_all(&mut self.port, self.link.output()) {
                Ok(()) => self.link.written(),
                Err(e) => self.link.write_failed(&e.to_string()),
            }
        }
    }

    /// Publishes if the link's state changed since it last did.
    fn publish_if_changed(&mut self) {
        if self.link.take_changed() {
            self.publish();
        }
    }

    /// Copies the link's state to where the control path reads it.
    fn publish(&mut self) {
        let link = &self.link;
        let mut s = lock(&self.shared);
        s.stats = link.stats();
        s.commanded = link.commanded_position();
        s.position = link.position();
        s.position_ns = link.position_ns();
        s.velocity_estimate = link.velocity_estimate();
        s.reports = link.stats().reports;
        s.running = link.is_running();
        if s.fault.is_none() {
            s.fault = link.fault().map(|(f, reason)| (f, reason.to_string()));
        }
        s.stop_outcome = link.stop_outcome();
        s.start_refused = link.start_refused();
        s.emergency_parser = link.emergency_parser();
        s.next_line = link.next_line();
        s.stops_done = link.stops_done();
        s.jogs_done = link.jogs_done();
        if link.stops_finished() != self.stops_finished {
            // A velocity from before the stop must not start moving again.
            self.stops_finished = link.stops_finished();
            s.velocity = Vector3::zeros();
        }
        drop(s);
        self.shared.changed.notify_all();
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
    fn the_old_paths_still_name_the_wire_functions() {
        assert_eq!(numbered_line(0, "M110 N0"), "N0 M110 N0*125");
        assert_eq!(parse_reply("ok"), Reply::Ok(None));
        assert_eq!(checksum(b"ab"), b'a' ^ b'b');
    }
}
