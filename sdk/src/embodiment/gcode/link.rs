//! The link to a Marlin firmware as a state machine without I/O: every
//! protocol decision of the adapter, testable with a fake clock and
//! scripted answers, no port and no thread.
//!
//! The caller (the I/O thread of [`super::GcodeGantry`], or a test) owns
//! the port and the clock:
//!
//! - bytes read go in with [`Link::receive`], a broken port with
//!   [`Link::connection_lost`];
//! - the controller's newest velocity with [`Link::set_velocity`], stop
//!   and shutdown requests, jogs and user lines with their methods;
//! - [`Link::poll`] runs the timers (handshake retry, timeouts, the
//!   cadence tick); call it after any input and at [`Link::next_deadline`];
//! - [`Link::output`] holds the bytes to write; report the write with
//!   [`Link::written`] or [`Link::write_failed`] (the emergency stop's
//!   outcome depends on it);
//! - the state (phase, position, commanded position, counters, fault,
//!   stop outcome) is read back with the accessors.
//!
//! Time is a `u64` of nanoseconds on any monotonic clock, passed in with
//! every call that needs it; the link never reads a clock. The thread
//! passes `CLOCK_MONOTONIC` ([`crate::clock::monotonic_ns`]), which also
//! stamps position reports ([`Link::position_ns`]).
//!
//! Nothing here allocates on the warm path: lines are framed into a
//! preallocated output buffer, sent lines are kept in a fixed ring of
//! preallocated strings, moves are formatted straight into their ring
//! slot. Faults (their messages), start-up lines, jogs and user lines may
//! allocate.

use std::borrow::Cow;
use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::Vector3;

use super::allow::{self, Allowed, Source};
use super::config::{GcodeConfig, Units};
use super::wire::{self, Capability, LineReader, Piece, Reply, Report};
use crate::error::{EmbodimentFault, Error, Result};

/// How many sent lines are kept for resends.
pub const RING_LINES: usize = 32;

/// How long the handshake waits for the `ok` to `M110` before sending it
/// again (a board that resets when its port opens misses the first one).
pub const HANDSHAKE_RETRY: Duration = Duration::from_secs(1);

/// Room of a ring slot: the longest user line and its framing fit without
/// growing the string.
const SLOT_CAPACITY: usize = 128;

/// Room of the output buffer: a window of full lines, a move, a poll and
/// the stops, many times over.
const OUTPUT_CAPACITY: usize = 4096;

/// Room of the queues of lines in flight and waiting.
const QUEUE_CAPACITY: usize = 16;

/// User lines waiting in the link's backlog at most; more wait with the
/// caller.
const USER_BACKLOG: usize = 4;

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
    /// Lines dropped because they were longer than [`wire::MAX_LINE`].
    pub overlong_lines: u64,
    /// Most lines unanswered at once.
    pub max_in_flight: u64,
    /// Most lines unanswered at once while running, the stop's `M410`
    /// included (the start-up may use the configured window before the
    /// firmware's `M115` has said whether it has the emergency parser).
    pub max_in_flight_running: u64,
    /// Most bytes unanswered at once (the firmware's receive buffer bounds
    /// them, see [`GcodeConfig::rx_buffer`]).
    pub max_bytes_in_flight: u64,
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

/// What a sent line was, which decides what its answer means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineKind {
    /// `M110 N0`.
    Handshake,
    /// A `G1`.
    Move,
    /// A periodic `M114`.
    Poll,
    /// An `M114` whose report ends something: the start-up, a resync after
    /// a stop, a jog.
    FinalPoll,
    /// `M410`.
    QuickStop,
    /// Anything else (`G91`, `M115`, `M400`, start-up and user lines).
    Other,
}

impl LineKind {
    fn is_poll(self) -> bool {
        matches!(self, LineKind::Poll | LineKind::FinalPoll)
    }
}

/// Where the link is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// `M110 N0` sent; waiting for its `ok` (retried every
    /// [`HANDSHAKE_RETRY`], for at most `connect_timeout`).
    Handshake,
    /// `G91`, `M115`, the start-up lines and the first `M114` queued;
    /// waiting for the starting position (checked against the workspace).
    Starting,
    /// Streaming moves.
    Running,
    /// `M410` sent; waiting for its answer (at most `stop_timeout`).
    Stopping,
    /// Stopped after `M410`: `M400` and `M114` take up the position again.
    Resyncing,
    /// Faulted or shut down, and the printer told to stop: nothing more is
    /// sent (but what [`Link::output`] still holds).
    Done,
}

/// A line that is unanswered.
#[derive(Debug, Clone, Copy)]
struct InFlight {
    line: u64,
    kind: LineKind,
    /// Its length on the wire.
    bytes: usize,
}

/// A sent line kept for resends (a ring slot).
#[derive(Debug, Clone)]
struct Sent {
    line: u64,
    kind: LineKind,
    /// The command, without number and checksum.
    text: String,
    kept: bool,
}

/// The G-code link's state machine (see the [module docs](self)).
#[derive(Debug)]
pub struct Link {
    config: GcodeConfig,
    cadence_ns: u64,
    ack_ns: u64,
    connect_ns: u64,
    stop_ns: u64,
    command_ns: u64,
    start_ns: u64,
    handshake_sent: u64,
    next_tick: u64,
    reader: LineReader,
    next_line: u64,
    in_flight: VecDeque<InFlight>,
    /// The bytes of the lines in flight.
    in_flight_bytes: usize,
    /// A move is formatted here first, to know its length before it is
    /// sent (no allocation: it has a ring slot's room).
    scratch: String,
    /// What `M115` said of the emergency parser (`None`: nothing yet).
    emergency_parser: Option<bool>,
    /// The starting position was outside the workspace.
    start_refused: bool,
    /// Slot `line % RING_LINES` holds the newest line of that residue.
    ring: Vec<Sent>,
    /// Lines to send before anything else (start-up, jogs, user lines),
    /// oldest first.
    backlog: VecDeque<(LineKind, Cow<'static, str>)>,
    resend_from: Option<u64>,
    /// Repeated requests for `swallow_line` still to come.
    swallow_resends: usize,
    swallow_line: u64,
    poll_outstanding: bool,
    /// A periodic poll was due and found no room: it goes before the next
    /// move (with a window of one, moves would starve the polls).
    poll_overdue: bool,
    phase: Phase,
    phase_since: u64,
    /// The last answer, or the send of a line when none was in flight.
    last_progress: u64,
    /// Printer axes, µm: the sum of the moves sent.
    commanded_um: [i64; 3],
    /// Printer box, µm (whole micrometres inside the workspace).
    box_um: [(i64, i64); 3],
    residual_mm: [f64; 3],
    ticks: u64,
    /// The controller's newest velocity, base frame m/s, and its time.
    velocity: Vector3<f64>,
    velocity_at: u64,
    stops_asked: u64,
    stops_seen: u64,
    stops_done: u64,
    stops_finished: u64,
    shutdown: bool,
    stop_is_fault: bool,
    m410_line: u64,
    jog_pending: bool,
    jogs_done: u64,
    last_report: Option<(u64, Vector3<f64>)>,
    position: Option<Vector3<f64>>,
    position_ns: u64,
    velocity_estimate: Vector3<f64>,
    running: bool,
    fault: Option<(EmbodimentFault, String)>,
    stop_outcome: Option<StopOutcome>,
    /// The output ends with an unnumbered emergency stop: the stop's
    /// outcome is known once the write is reported.
    emergency_pending: bool,
    out: Vec<u8>,
    /// The first numbered line in `out` (for the error of a failed write).
    out_first_line: Option<u64>,
    changed: bool,
    stats: GcodeStats,
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

fn slot(line: u64) -> usize {
    (line % RING_LINES as u64) as usize
}

impl Link {
    /// A link for `config`, started at `now`: the handshake (`N0 M110 N0`)
    /// is in [`Link::output`].
    ///
    /// Errors: an invalid configuration ([`crate::ErrorKind::InvalidArgument`]).
    pub fn new(config: &GcodeConfig, now: u64) -> Result<Self> {
        config.validate()?;
        let mut box_um = [(0i64, 0i64); 3];
        for (i, m) in config.axes.iter().enumerate() {
            let s = if m.inverted { -1.0 } else { 1.0 };
            let a = (config.workspace.min[i] - config.origin_m[i]) * s * 1e6;
            let b = (config.workspace.max[i] - config.origin_m[i]) * s * 1e6;
            // Inward rounding: the box in whole micrometres never exceeds
            // the workspace (by more than the femtometres of float noise
            // forgiven here, so 0.1 - 0.075 m is 25 000 µm, not 25 001).
            const NOISE_UM: f64 = 1e-6;
            box_um[m.axis.index()] = (
                (a.min(b) - NOISE_UM).ceil() as i64,
                (a.max(b) + NOISE_UM).floor() as i64,
            );
        }
        let ring = (0..RING_LINES)
            .map(|_| Sent {
                line: 0,
                kind: LineKind::Other,
                text: String::with_capacity(SLOT_CAPACITY),
                kept: false,
            })
            .collect();
        let mut link = Link {
            cadence_ns: nanos(config.cadence),
            ack_ns: nanos(config.ack_timeout),
            connect_ns: nanos(config.connect_timeout),
            stop_ns: nanos(config.stop_timeout),
            command_ns: nanos(config.command_timeout),
            start_ns: now,
            handshake_sent: now,
            next_tick: now.saturating_add(nanos(config.cadence)),
            reader: LineReader::new(),
            next_line: 0,
            in_flight: VecDeque::with_capacity(QUEUE_CAPACITY),
            in_flight_bytes: 0,
            scratch: String::with_capacity(SLOT_CAPACITY),
            emergency_parser: None,
            start_refused: false,
            ring,
            backlog: VecDeque::with_capacity(QUEUE_CAPACITY),
            resend_from: None,
            swallow_resends: 0,
            swallow_line: 0,
            poll_outstanding: false,
            poll_overdue: false,
            phase: Phase::Handshake,
            phase_since: now,
            last_progress: now,
            commanded_um: [0; 3],
            box_um,
            residual_mm: [0.0; 3],
            ticks: 0,
            velocity: Vector3::zeros(),
            velocity_at: now,
            stops_asked: 0,
            stops_seen: 0,
            stops_done: 0,
            stops_finished: 0,
            shutdown: false,
            stop_is_fault: false,
            m410_line: 0,
            jog_pending: false,
            jogs_done: 0,
            last_report: None,
            position: None,
            position_ns: 0,
            velocity_estimate: Vector3::zeros(),
            running: false,
            fault: None,
            stop_outcome: None,
            emergency_pending: false,
            out: Vec::with_capacity(OUTPUT_CAPACITY),
            out_first_line: None,
            changed: true,
            stats: GcodeStats::default(),
            config: config.clone(),
        };
        link.send_handshake(now);
        Ok(link)
    }

    // -- Inputs ------------------------------------------------------------

    /// Bytes read from the port at `now`.
    pub fn receive(&mut self, bytes: &[u8], now: u64) {
        for &b in bytes {
            if self.phase == Phase::Done {
                // The printer has been told to stop; answers change nothing.
                return;
            }
            let reply = match self.reader.push(b) {
                None => continue,
                Some(Piece::Noise) => {
                    self.stats.noise_lines += 1;
                    self.changed = true;
                    continue;
                }
                Some(Piece::Overlong) => {
                    self.stats.overlong_lines += 1;
                    self.changed = true;
                    continue;
                }
                Some(Piece::Line(l)) => wire::parse_reply(l),
            };
            self.changed = true;
            self.reply(reply, now);
        }
    }

    /// The port broke (a read failed, or it closed): a
    /// [`EmbodimentFault::Connection`] fault; the link still tries to write
    /// `M410` and `M112`.
    pub fn connection_lost(&mut self, reason: &str) {
        self.connection_fault(reason.to_string());
    }

    /// The controller's newest velocity (base frame, m/s), commanded at
    /// `at`. Older than `command_timeout` at a tick, it counts as zero.
    pub fn set_velocity(&mut self, velocity: Vector3<f64>, at: u64) {
        self.velocity = velocity;
        self.velocity_at = at;
    }

    /// Asks for one more stop (`M410`, then the position taken up again);
    /// acted on at the next [`Link::poll`]. Stops asked for while one is
    /// under way are done by the next one.
    pub fn stop(&mut self) {
        self.stops_asked += 1;
    }

    /// Stops for good: `M410` (then `M112` if unanswered) and
    /// [`Phase::Done`].
    pub fn shutdown(&mut self) {
        self.shutdown = true;
    }

    /// Whether [`Link::queue_gcode`] takes a line now (running, and few
    /// lines waiting).
    pub fn wants_gcode(&self) -> bool {
        self.phase == Phase::Running && self.backlog.len() < USER_BACKLOG
    }

    /// Queues a user line (see [`super::GcodeGantry::send_gcode`]), sent
    /// numbered when the window has room. The line passes the allow-list
    /// ([`super::allow`]); a move is clamped by the soft limits (its feed
    /// capped at the speed limit) and booked like the adapter's own.
    ///
    /// Errors ([`crate::ErrorKind::InvalidArgument`]): the line is refused
    /// by the allow-list (the message names the word and why); it waits
    /// for the planned moves (`G4`, `M400`) and the firmware has no
    /// emergency parser; it is too long for the firmware's receive buffer;
    /// or [`Link::wants_gcode`] is false.
    pub fn queue_gcode(&mut self, line: impl Into<Cow<'static, str>>) -> Result<()> {
        let line = line.into();
        let allowed = check_sendable(&self.config, self.next_line, self.emergency_parser, &line)?;
        if !self.wants_gcode() {
            return Err(Error::invalid(
                "G-code line",
                format!("{line:?}: the link takes no line now ({:?})", self.phase),
            ));
        }
        match allowed {
            Allowed::Move { um, feed_mm_min } => {
                let feed = feed_mm_min
                    .min(self.config.limits.max_speed * 60e3)
                    .max(1.0);
                // Waits in the backlog like a jog's move.
                self.queue_move(um, feed, true, 0);
            }
            Allowed::PositionQuery => {
                self.backlog
                    .push_back((LineKind::Poll, Cow::Borrowed(wire::POSITION)));
            }
            Allowed::Line { text, .. } => {
                self.backlog.push_back((LineKind::Other, Cow::Owned(text)));
            }
        }
        Ok(())
    }

    /// Whether [`Link::jog`] takes a jog now (running, no jog under way).
    pub fn wants_jog(&self) -> bool {
        self.phase == Phase::Running && !self.jog_pending
    }

    /// One move by `delta` (base frame, m; clamped by the soft limits) at
    /// `feed_mm_min` (at most the speed limit), then `M400` and `M114`;
    /// [`Link::jogs_done`] counts it when the report comes.
    ///
    /// Errors: a non-finite or non-positive input, or [`Link::wants_jog`]
    /// is false ([`crate::ErrorKind::InvalidArgument`]).
    pub fn jog(&mut self, delta: Vector3<f64>, feed_mm_min: f64) -> Result<()> {
        if !(delta.iter().all(|v| v.is_finite()) && feed_mm_min.is_finite() && feed_mm_min > 0.0) {
            return Err(Error::invalid(
                "jog",
                format!(
                    "{:?} at F{feed_mm_min} (finite, feed > 0)",
                    delta.as_slice()
                ),
            ));
        }
        if !self.wants_jog() {
            return Err(Error::invalid(
                "jog",
                format!("the link takes no jog now ({:?})", self.phase),
            ));
        }
        let d = self.to_printer(&delta);
        let um = d.map(|v| (v * 1e3).round() as i64);
        let feed = feed_mm_min
            .min(self.config.limits.max_speed * 60e3)
            .max(1.0);
        // The clock is not needed: jog lines wait in the backlog.
        self.queue_move(um, feed, true, 0);
        self.backlog
            .push_back((LineKind::Other, Cow::Borrowed(wire::FINISH_MOVES)));
        self.backlog
            .push_back((LineKind::FinalPoll, Cow::Borrowed(wire::POSITION)));
        self.jog_pending = true;
        Ok(())
    }

    /// Runs the timers at `now`: handshake retries and timeouts, the
    /// acknowledgement timeout, the stop timeout, stop requests, the lines
    /// waiting, and the cadence tick (a move from the velocity, a poll).
    pub fn poll(&mut self, now: u64) {
        if self.phase == Phase::Done {
            return;
        }
        let since_start = now.saturating_sub(self.start_ns);
        match self.phase {
            Phase::Handshake => {
                if since_start > self.connect_ns {
                    let reason = format!(
                        "no answer to M110 within {:?} (is a printer on {} at {} baud?)",
                        self.config.connect_timeout, self.config.port, self.config.baud
                    );
                    self.raise(EmbodimentFault::Timeout, reason, now);
                } else if now.saturating_sub(self.handshake_sent) > nanos(HANDSHAKE_RETRY) {
                    // A board that resets when its port opens missed it.
                    self.handshake_sent = now;
                    self.in_flight.clear();
                    self.in_flight_bytes = 0;
                    self.send_handshake(now);
                }
            }
            Phase::Starting if since_start > self.connect_ns => {
                let reason = format!(
                    "no starting position within {:?}",
                    self.config.connect_timeout
                );
                self.raise(EmbodimentFault::Timeout, reason, now);
            }
            Phase::Stopping if now.saturating_sub(self.phase_since) > self.stop_ns => {
                self.emergency_stop();
            }
            _ => {}
        }
        let timed_out =
            self.waits_for_answers() && now.saturating_sub(self.last_progress) > self.ack_ns;
        if let Some(front) = self.in_flight.front().copied().filter(|_| timed_out) {
            let text = self.kept_text(front.line).unwrap_or("?").to_string();
            let reason = format!(
                "no answer to line {} ({text}) within {:?}",
                front.line, self.config.ack_timeout
            );
            self.raise(EmbodimentFault::Timeout, reason, now);
        }
        if self.phase == Phase::Done {
            return;
        }
        self.stop_requests(now);
        if self.phase == Phase::Done {
            return;
        }
        self.drain_backlog(now);
        if now >= self.next_tick {
            self.next_tick = self.next_tick.saturating_add(self.cadence_ns);
            if self.next_tick < now {
                if self.phase == Phase::Running {
                    // Deadlines passed while the caller was not running.
                    let lost = (now - self.next_tick) / self.cadence_ns.max(1) + 1;
                    self.stats.late_ticks += lost;
                }
                self.next_tick = now.saturating_add(self.cadence_ns);
            }
            if self.phase == Phase::Running {
                self.tick(now);
            }
        }
    }

    /// The bytes in [`Link::output`] were all written.
    pub fn written(&mut self) {
        self.out.clear();
        self.out_first_line = None;
        if self.emergency_pending {
            self.emergency_pending = false;
            self.finish_stop(StopOutcome::EmergencyStopSent);
        }
    }

    /// Writing [`Link::output`] failed (`error` says how): a
    /// [`EmbodimentFault::Connection`] fault. The output is dropped; the
    /// link may then give out its last-resort stop to try.
    pub fn write_failed(&mut self, error: &str) {
        let first = self.out_first_line.take();
        self.out.clear();
        if self.emergency_pending {
            self.emergency_pending = false;
            self.finish_stop(StopOutcome::Undeliverable);
            return;
        }
        let reason = match first {
            Some(n) => format!("writing line {n} failed: {error}"),
            None => format!("writing to the port failed: {error}"),
        };
        self.connection_fault(reason);
    }

    // -- Outputs -----------------------------------------------------------

    /// Bytes to write to the port, in order (numbered lines end in `\n`).
    pub fn output(&self) -> &[u8] {
        &self.out
    }

    /// The earliest time [`Link::poll`] has something to do (a tick, a
    /// retry, a timeout); `u64::MAX` once done.
    pub fn next_deadline(&self) -> u64 {
        if self.phase == Phase::Done {
            return u64::MAX;
        }
        // Conditions are "more than the timeout": due one nanosecond after.
        let after = |t: u64, d: u64| t.saturating_add(d).saturating_add(1);
        let mut d = self.next_tick;
        match self.phase {
            Phase::Handshake => {
                d = d
                    .min(after(self.start_ns, self.connect_ns))
                    .min(after(self.handshake_sent, nanos(HANDSHAKE_RETRY)));
            }
            Phase::Starting => d = d.min(after(self.start_ns, self.connect_ns)),
            Phase::Stopping => d = d.min(after(self.phase_since, self.stop_ns)),
            _ => {}
        }
        if self.waits_for_answers() {
            d = d.min(after(self.last_progress, self.ack_ns));
        }
        d
    }

    /// Where the link is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Started (the first position came) and not faulted.
    pub fn is_running(&self) -> bool {
        self.running
    }

    /// Finished: [`Phase::Done`] and the last stop's write reported.
    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done && !self.emergency_pending
    }

    /// The first fault, and why.
    pub fn fault(&self) -> Option<(EmbodimentFault, &str)> {
        self.fault.as_ref().map(|(f, r)| (*f, r.as_str()))
    }

    /// How the last stop reached the printer (`None`: none finished yet).
    pub fn stop_outcome(&self) -> Option<StopOutcome> {
        self.stop_outcome
    }

    /// Stops asked for with [`Link::stop`] so far.
    pub fn stops_asked(&self) -> u64 {
        self.stops_asked
    }

    /// Of the stops asked for, how many have been carried out.
    pub fn stops_done(&self) -> u64 {
        self.stops_done
    }

    /// Stop sequences finished (answered, emergency or undeliverable).
    pub fn stops_finished(&self) -> u64 {
        self.stops_finished
    }

    /// Jogs finished (their report came).
    pub fn jogs_done(&self) -> u64 {
        self.jogs_done
    }

    /// Counters so far.
    pub fn stats(&self) -> GcodeStats {
        self.stats
    }

    /// The latest reported position, base frame, m.
    pub fn position(&self) -> Option<Vector3<f64>> {
        self.position
    }

    /// When the latest report came (the `now` it was received with).
    pub fn position_ns(&self) -> u64 {
        self.position_ns
    }

    /// Velocity from successive reports, smoothed, base frame, m/s.
    pub fn velocity_estimate(&self) -> Vector3<f64> {
        self.velocity_estimate
    }

    /// Sum of the moves sent (the firmware's set-point), printer axes X, Y,
    /// Z, whole micrometres.
    pub fn commanded_um(&self) -> [i64; 3] {
        self.commanded_um
    }

    /// [`Link::commanded_um`] in the base frame, m.
    pub fn commanded_position(&self) -> Vector3<f64> {
        self.to_base(self.commanded_um.map(|u| u as f64 * 1e-3))
    }

    /// The soft limits, printer axes X, Y, Z, whole micrometres (min, max).
    pub fn box_um(&self) -> [(i64, i64); 3] {
        self.box_um
    }

    /// Lines unanswered now.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }

    /// Bytes of the lines unanswered now.
    pub fn bytes_in_flight(&self) -> usize {
        self.in_flight_bytes
    }

    /// What the firmware's `M115` said of its emergency parser: `Some(true)`
    /// (`Cap:EMERGENCY_PARSER:1`), `Some(false)` (`:0`), `None` (no such
    /// line, or not answered yet). Anything but `Some(true)` is treated as
    /// absent once running: one line in flight at a time, no `G4`/`M400`
    /// from the user (see the [module docs](super#safety)).
    pub fn emergency_parser(&self) -> Option<bool> {
        self.emergency_parser
    }

    /// Lines that may be unanswered at once now: the configured window,
    /// or 1 while running without the emergency parser.
    pub fn window(&self) -> usize {
        if matches!(self.phase, Phase::Handshake | Phase::Starting) || self.has_emergency_parser() {
            self.config.window
        } else {
            1
        }
    }

    /// Whether the link ended because the starting position was outside
    /// the workspace (the fault's reason says where).
    pub fn start_refused(&self) -> bool {
        self.start_refused
    }

    /// The number the next new line gets.
    pub fn next_line(&self) -> u64 {
        self.next_line
    }

    /// The configuration.
    pub fn config(&self) -> &GcodeConfig {
        &self.config
    }

    /// Whether the state changed since the last call (to publish it only
    /// then).
    pub fn take_changed(&mut self) -> bool {
        std::mem::take(&mut self.changed)
    }

    // -- The machine ---------------------------------------------------------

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

    /// Phases in which an unanswered line times out (while stopping, the
    /// stop timeout rules; handshakes are retried).
    fn waits_for_answers(&self) -> bool {
        matches!(
            self.phase,
            Phase::Running | Phase::Starting | Phase::Resyncing
        ) && !self.in_flight.is_empty()
    }

    fn kept(&self, line: u64) -> Option<&Sent> {
        let s = &self.ring[slot(line)];
        (s.kept && s.line == line).then_some(s)
    }

    fn kept_text(&self, line: u64) -> Option<&str> {
        self.kept(line).map(|s| s.text.as_str())
    }

    fn send_handshake(&mut self, now: u64) {
        self.next_line = 0;
        for s in &mut self.ring {
            s.kept = false;
        }
        self.send(LineKind::Handshake, wire::HANDSHAKE, now);
    }

    fn send(&mut self, kind: LineKind, command: &str, now: u64) {
        self.send_with(kind, now, |t| t.push_str(command));
    }

    /// Sends a new line, its command written by `command` straight into
    /// its ring slot.
    fn send_with(&mut self, kind: LineKind, now: u64, command: impl FnOnce(&mut String)) {
        let line = self.next_line;
        let s = &mut self.ring[slot(line)];
        s.text.clear();
        command(&mut s.text);
        s.line = line;
        s.kind = kind;
        s.kept = true;
        self.next_line += 1;
        self.transmit(line, kind, now, false);
    }

    /// Frames kept line `line` into the output and books it in flight.
    fn transmit(&mut self, line: u64, kind: LineKind, now: u64, resend: bool) {
        let before = self.out.len();
        wire::frame(&mut self.out, line, &self.ring[slot(line)].text);
        let bytes = self.out.len() - before;
        self.out_first_line.get_or_insert(line);
        self.stats.lines_sent += 1;
        if self.in_flight.is_empty() {
            self.last_progress = now;
        }
        self.in_flight.push_back(InFlight { line, kind, bytes });
        self.in_flight_bytes += bytes;
        self.stats.max_in_flight = self.stats.max_in_flight.max(self.in_flight.len() as u64);
        if matches!(
            self.phase,
            Phase::Running | Phase::Stopping | Phase::Resyncing
        ) {
            self.stats.max_in_flight_running = self
                .stats
                .max_in_flight_running
                .max(self.in_flight.len() as u64);
        }
        self.stats.max_bytes_in_flight = self
            .stats
            .max_bytes_in_flight
            .max(self.in_flight_bytes as u64);
        if resend {
            self.stats.lines_resent += 1;
        }
        if kind == LineKind::Poll {
            self.poll_outstanding = true;
            self.stats.polls += 1;
        }
        self.changed = true;
    }

    fn has_emergency_parser(&self) -> bool {
        self.emergency_parser == Some(true)
    }

    fn rx_budget(&self) -> usize {
        rx_budget(&self.config)
    }

    fn stop_reserve(&self) -> usize {
        stop_reserve(self.next_line)
    }

    /// Whether a line of `bytes` may be sent now: a line of the window is
    /// free, and the firmware's receive buffer holds it and the stop. With
    /// nothing in flight any line that fits the buffer goes (a user line
    /// was checked to leave the stop its room when it was queued).
    fn fits(&self, bytes: usize) -> bool {
        if self.in_flight.len() >= self.window() {
            return false;
        }
        if self.in_flight.is_empty() {
            return bytes <= self.rx_budget();
        }
        self.in_flight_bytes + bytes + self.stop_reserve() <= self.rx_budget()
    }

    /// Whether a line of the window is free (its bytes not yet known).
    fn room(&self) -> bool {
        self.in_flight.len() < self.window()
    }

    /// Sends what waits (resent lines first, then queued lines), window
    /// permitting.
    fn drain_backlog(&mut self, now: u64) {
        while self.room() && self.phase != Phase::Done {
            if let Some(from) = self.resend_from {
                let Some((kind, len)) = self
                    .kept(from)
                    .map(|s| (s.kind, wire::framed_len(from, &s.text)))
                else {
                    self.resend_from = (from + 1 < self.next_line).then_some(from + 1);
                    continue;
                };
                if !self.fits(len) {
                    break;
                }
                self.resend_from = (from + 1 < self.next_line).then_some(from + 1);
                self.transmit(from, kind, now, true);
                continue;
            }
            let Some(len) = self
                .backlog
                .front()
                .map(|(_, text)| wire::framed_len(self.next_line, text))
            else {
                break;
            };
            if !self.fits(len) {
                break;
            }
            let Some((kind, text)) = self.backlog.pop_front() else {
                break;
            };
            self.send(kind, &text, now);
        }
    }

    fn stop_requests(&mut self, now: u64) {
        if self.shutdown && !matches!(self.phase, Phase::Stopping | Phase::Done) {
            self.stop_is_fault = true;
            self.begin_stop(now);
        } else if self.stops_asked != self.stops_seen
            && matches!(self.phase, Phase::Running | Phase::Resyncing)
        {
            self.stops_seen = self.stops_asked;
            self.stop_is_fault = false;
            self.begin_stop(now);
        } else if self.stops_asked != self.stops_seen && self.phase == Phase::Starting {
            // Nothing moves yet.
            self.stops_seen = self.stops_asked;
            self.stops_done = self.stops_asked;
            self.changed = true;
        }
    }

    /// Clamps a move of `um` (printer µm) to the soft limits, queues it
    /// (`jog`) or sends it, and books it.
    fn queue_move(&mut self, um: [i64; 3], feed_mm_min: f64, jog: bool, now: u64) {
        let (um, clamped) = self.clamp_move(um);
        if clamped {
            self.stats.clamped_moves += 1;
            self.residual_mm = [0.0; 3];
        }
        if um == [0; 3] {
            return;
        }
        let feed = feed_mm_min.round().max(1.0) as u64;
        if jog {
            let mut cmd = String::with_capacity(48);
            wire::write_move(&mut cmd, um, feed);
            self.backlog.push_back((LineKind::Move, Cow::Owned(cmd)));
        } else {
            self.send_with(LineKind::Move, now, |t| wire::write_move(t, um, feed));
        }
        for (c, d) in self.commanded_um.iter_mut().zip(um) {
            *c += d;
        }
        self.stats.moves += 1;
    }

    /// `um` (printer µm) shortened so the commanded position stays in the
    /// box, and whether it was.
    fn clamp_move(&self, mut um: [i64; 3]) -> ([i64; 3], bool) {
        let mut clamped = false;
        for ((d, &cur), &(lo, hi)) in um.iter_mut().zip(&self.commanded_um).zip(&self.box_um) {
            // From outside the box (after a stop, or a bring-up start) a
            // move may only approach it.
            let target = cur.saturating_add(*d).clamp(cur.min(lo), cur.max(hi));
            if target != cur.saturating_add(*d) {
                clamped = true;
            }
            *d = target - cur;
        }
        (um, clamped)
    }

    fn tick(&mut self, now: u64) {
        self.ticks += 1;
        self.changed = true;
        let fresh = now.saturating_sub(self.velocity_at) <= self.command_ns;
        // A controller that stopped commanding: hold still.
        let mut v = if fresh {
            self.velocity
        } else {
            Vector3::zeros()
        };
        let speed = v.norm();
        if speed > self.config.limits.max_speed {
            v *= self.config.limits.max_speed / speed;
        }
        let poll_len = wire::framed_len(self.next_line, wire::POSITION);
        if self.poll_overdue && !self.poll_outstanding && self.fits(poll_len) {
            self.poll_overdue = false;
            self.send(LineKind::Poll, wire::POSITION, now);
        }
        let moving = v.norm() > 0.0 && !self.jog_pending;
        if !moving {
            self.residual_mm = [0.0; 3];
        }
        if moving && self.resend_from.is_none() && self.backlog.is_empty() {
            let dt = self.config.cadence.as_secs_f64();
            let d = self.to_printer(&(v * dt));
            let mut um = [0i64; 3];
            let mut residual = self.residual_mm;
            for a in 0..3 {
                // Sub-micrometre rests carry over to the next move.
                residual[a] += d[a];
                um[a] = (residual[a] * 1e3).round() as i64;
                residual[a] -= um[a] as f64 * 1e-3;
            }
            let len_mm = (um.iter().map(|u| (*u as f64 * 1e-3).powi(2)).sum::<f64>()).sqrt();
            let feed = len_mm / dt * 60.0;
            // The move as it would go out, to know its length.
            let (sent_um, _) = self.clamp_move(um);
            self.scratch.clear();
            wire::write_move(&mut self.scratch, sent_um, feed.round().max(1.0) as u64);
            let len = wire::framed_len(self.next_line, &self.scratch);
            if sent_um == [0; 3] || (self.room() && self.fits(len)) {
                self.residual_mm = residual;
                self.queue_move(um, feed, false, now);
            } else {
                self.stats.throttled_ticks += 1;
            }
        }
        if self.ticks % u64::from(self.config.poll_every) == 0 && !self.poll_outstanding {
            if self.fits(wire::framed_len(self.next_line, wire::POSITION)) {
                self.poll_overdue = false;
                self.send(LineKind::Poll, wire::POSITION, now);
            } else {
                self.poll_overdue = true;
            }
        }
    }

    fn begin_stop(&mut self, now: u64) {
        self.backlog.clear();
        self.resend_from = None;
        self.residual_mm = [0.0; 3];
        self.stats.quick_stops += 1;
        self.m410_line = self.next_line;
        self.phase = Phase::Stopping;
        self.phase_since = now;
        // A failed write of it ends the stop as undeliverable
        // (`write_failed` → `fault` while stopping).
        self.send(LineKind::QuickStop, wire::QUICK_STOP, now);
    }

    fn emergency_stop(&mut self) {
        self.stats.emergency_stops += 1;
        if !self.stop_is_fault {
            // The board is dead after M112: that is a fault now.
            self.stop_is_fault = true;
            let reason = format!(
                "M410 was not answered within {:?}; M112 sent",
                self.config.stop_timeout
            );
            self.record_fault(EmbodimentFault::Timeout, reason);
        }
        self.out.extend_from_slice(wire::EMERGENCY_STOP);
        self.phase = Phase::Done;
        self.emergency_pending = true;
        self.changed = true;
    }

    fn finish_stop(&mut self, outcome: StopOutcome) {
        if self.stop_is_fault {
            self.phase = Phase::Done;
        } else {
            // Take up the position where the printer stopped.
            self.phase = Phase::Resyncing;
            self.backlog
                .push_back((LineKind::Other, Cow::Borrowed(wire::FINISH_MOVES)));
            self.backlog
                .push_back((LineKind::FinalPoll, Cow::Borrowed(wire::POSITION)));
        }
        self.stop_outcome = Some(outcome);
        self.stops_done = self.stops_seen;
        self.stops_finished += 1;
        self.velocity = Vector3::zeros();
        self.changed = true;
    }

    fn record_fault(&mut self, fault: EmbodimentFault, reason: String) {
        if self.fault.is_none() {
            self.fault = Some((fault, reason));
        }
        self.running = false;
        self.changed = true;
    }

    /// A fault of the firmware or the protocol: record it (the first one
    /// wins) and stop the printer (`M410`, then `M112` if unanswered).
    fn raise(&mut self, fault: EmbodimentFault, reason: String, now: u64) {
        if fault == EmbodimentFault::Connection {
            self.connection_fault(reason);
            return;
        }
        if self.phase == Phase::Done {
            return;
        }
        self.record_fault(fault, reason);
        self.stop_is_fault = true;
        if self.phase != Phase::Stopping {
            self.begin_stop(now);
        }
    }

    /// The port broke: record it, and stop as well as a broken port allows.
    fn connection_fault(&mut self, reason: String) {
        if self.phase == Phase::Done {
            return;
        }
        self.record_fault(EmbodimentFault::Connection, reason);
        self.stop_is_fault = true;
        if self.phase == Phase::Stopping {
            // The M410 under way cannot be answered now.
            self.finish_stop(StopOutcome::Undeliverable);
            return;
        }
        // Try anyway, both stops in one write: a write may still get
        // through a half-closed link.
        self.stats.quick_stops += 1;
        self.stats.emergency_stops += 1;
        self.out.extend_from_slice(wire::LAST_RESORT);
        self.phase = Phase::Done;
        self.emergency_pending = true;
        self.changed = true;
    }

    fn reply(&mut self, reply: Reply, now: u64) {
        match reply {
            Reply::Ok(report) => {
                self.last_progress = now;
                self.stats.oks += 1;
                let Some(done) = self.in_flight.pop_front() else {
                    self.stats.unexpected_oks += 1;
                    return;
                };
                self.in_flight_bytes -= done.bytes;
                self.acked(done, now);
                match report {
                    Some(r) if done.kind.is_poll() => self.report(r, done, now),
                    Some(_) => self.lost_ok(done, now),
                    None => {}
                }
            }
            Reply::Report(r) => {
                // Marlin's form: the report, then the M114's ok.
                self.last_progress = now;
                match self.in_flight.front().copied() {
                    Some(f) if f.kind.is_poll() => self.report(r, f, now),
                    Some(f) => self.lost_ok(f, now),
                    None => self.stats.ignored_lines += 1,
                }
            }
            Reply::Resend(n) => {
                self.last_progress = now;
                self.resend(n, now);
            }
            Reply::Busy => {
                self.last_progress = now;
                self.stats.busy += 1;
            }
            Reply::LineError => self.stats.line_errors += 1,
            Reply::Capability(Capability::EmergencyParser, on) => {
                self.emergency_parser = Some(on);
            }
            Reply::Capability(Capability::Other, _) => self.stats.ignored_lines += 1,
            Reply::Error | Reply::Start => {
                if self.phase == Phase::Handshake {
                    // Banners and errors of a board starting up.
                    self.stats.ignored_lines += 1;
                } else {
                    let what = if reply == Reply::Start {
                        "the firmware restarted (start)"
                    } else {
                        "the firmware reported an error"
                    };
                    self.raise(EmbodimentFault::Firmware, what.to_string(), now);
                }
            }
            Reply::Other => self.stats.ignored_lines += 1,
        }
    }

    fn lost_ok(&mut self, front: InFlight, now: u64) {
        if matches!(self.phase, Phase::Stopping | Phase::Done) {
            return;
        }
        let text = self.kept_text(front.line).unwrap_or("?").to_string();
        let reason = format!(
            "a position report came while line {} ({text}) was unanswered: an ok was lost",
            front.line
        );
        self.raise(EmbodimentFault::Protocol, reason, now);
    }

    /// One line acknowledged.
    fn acked(&mut self, done: InFlight, now: u64) {
        if done.kind.is_poll() {
            // Its report came with or before this ok (or never will).
            self.poll_outstanding = false;
        }
        if self.phase == Phase::Stopping {
            // After a fault the count of oks may be off; any answer shows
            // the firmware heard the M410.
            if (done.line == self.m410_line && done.kind == LineKind::QuickStop)
                || self.stop_is_fault
            {
                self.finish_stop(StopOutcome::QuickStopAnswered);
            }
            return;
        }
        if self.phase == Phase::Handshake && done.kind == LineKind::Handshake {
            self.phase = Phase::Starting;
            self.phase_since = now;
            self.backlog
                .push_back((LineKind::Other, Cow::Borrowed(wire::RELATIVE)));
            self.backlog
                .push_back((LineKind::Other, Cow::Borrowed(wire::CAPABILITIES)));
            for l in &self.config.init_commands {
                // Checked by the configuration's validation; sent as
                // re-written from its words.
                if let Ok(Allowed::Line { text, .. }) = allow::check(l, Source::Startup) {
                    self.backlog.push_back((LineKind::Other, Cow::Owned(text)));
                }
            }
            self.backlog
                .push_back((LineKind::FinalPoll, Cow::Borrowed(wire::POSITION)));
        }
    }

    fn report(&mut self, r: Report, poll: InFlight, now: u64) {
        self.poll_outstanding = false;
        self.stats.reports += 1;
        let printer_mm = match (self.config.units, r.counts) {
            (Units::Steps { per_mm }, Some(c)) => {
                [c[0] / per_mm[0], c[1] / per_mm[1], c[2] / per_mm[2]]
            }
            _ => r.mm,
        };
        let p = self.to_base(printer_mm);
        let mut vel = Vector3::zeros();
        if let Some((t, q)) = self.last_report {
            let dt = now.saturating_sub(t) as f64 * 1e-9;
            if dt > 1e-4 {
                vel = (p - q) / dt;
            }
        }
        self.last_report = Some((now, p));
        if poll.kind == LineKind::FinalPoll {
            match self.phase {
                Phase::Starting | Phase::Resyncing => {
                    // The firmware's logical position is the commanded one.
                    self.commanded_um = r.mm.map(|v| (v * 1e3).round() as i64);
                    self.residual_mm = [0.0; 3];
                    if self.phase == Phase::Starting && !self.config.allow_start_outside {
                        if let Some(reason) = self.outside_workspace() {
                            self.start_refused = true;
                            self.position = Some(p);
                            self.position_ns = now;
                            self.raise(EmbodimentFault::Protocol, reason, now);
                            return;
                        }
                    }
                    self.phase = Phase::Running;
                    self.running = true;
                }
                Phase::Running if self.jog_pending => {
                    self.jog_pending = false;
                    self.jogs_done += 1;
                }
                _ => {}
            }
        }
        self.velocity_estimate += (vel - self.velocity_estimate) * 0.5;
        self.position = Some(p);
        self.position_ns = now;
        self.changed = true;
    }

    /// Why the commanded position is outside the box, if it is: the first
    /// printer axis out, its value and limits, and the base axis they are.
    fn outside_workspace(&self) -> Option<String> {
        let (a, &(lo, hi)) = self
            .box_um
            .iter()
            .enumerate()
            .find(|(a, (lo, hi))| !(*lo..=*hi).contains(&self.commanded_um[*a]))?;
        let i = self.config.axes.iter().position(|m| m.axis.index() == a)?;
        let letter = ['X', 'Y', 'Z'][a];
        let base = ['x', 'y', 'z'][i];
        let mm = |um: i64| {
            let mut t = String::new();
            wire::write_mm(&mut t, um);
            t
        };
        let side = if self.commanded_um[a] < lo {
            "below"
        } else {
            "above"
        };
        Some(format!(
            "starting position: printer {letter} {} mm is {side} the workspace's \
             {}..={} mm (base {base} {:.3}..={:.3} m); move the gantry into the workspace \
             (or correct workspace, origin_m or axes) before connecting",
            mm(self.commanded_um[a]),
            mm(lo),
            mm(hi),
            self.config.workspace.min[i],
            self.config.workspace.max[i],
        ))
    }

    fn resend(&mut self, n: u64, now: u64) {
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
            for s in &mut self.ring {
                if s.line >= n {
                    s.kept = false;
                }
            }
            self.next_line = n;
            self.swallow_resends = self.in_flight.len().saturating_sub(1);
            self.swallow_line = n;
            self.m410_line = n;
            self.stats.resends += 1;
            self.send(LineKind::QuickStop, wire::QUICK_STOP, now);
            return;
        }
        if self.kept(n).is_none() {
            let kept = self.ring.iter().filter(|s| s.kept).map(|s| s.line);
            let (lo, hi) = (kept.clone().min().unwrap_or(0), kept.max().unwrap_or(0));
            let reason =
                format!("the firmware asked for line {n} again; lines {lo}..={hi} are kept");
            self.raise(EmbodimentFault::Protocol, reason, now);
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

/// Bytes the firmware's receive buffer holds: Marlin's ring keeps one of
/// its `RX_BUFFER_SIZE` free.
fn rx_budget(config: &GcodeConfig) -> usize {
    config.rx_buffer - 1
}

/// Bytes kept free for the stop when the next line is `next_line`: `M410`
/// numbered one digit longer (it may come a line later), the longest
/// checksum, and the unnumbered `M112` that may follow it.
fn stop_reserve(next_line: u64) -> usize {
    let digits = wire::decimal_digits(next_line) + 1;
    "N".len() + digits + " M410*255\n".len() + wire::EMERGENCY_STOP.len()
}

/// Checks a user line for a link whose next line is `next_line` and whose
/// firmware reported `emergency_parser`: the allow-list, no `G4`/`M400`
/// without the emergency parser, and room in the receive buffer for it
/// and the stop (with two more digits of line number than now).
///
/// Errors ([`crate::ErrorKind::InvalidArgument`]), the message naming the
/// word and why.
pub fn check_sendable(
    config: &GcodeConfig,
    next_line: u64,
    emergency_parser: Option<bool>,
    line: &str,
) -> Result<Allowed> {
    let allowed = allow::check(line, Source::User)?;
    if let Allowed::Line {
        text,
        waits_for_moves,
    } = &allowed
    {
        if *waits_for_moves && emergency_parser != Some(true) {
            return Err(Error::invalid(
                "G-code line",
                format!(
                    "{line:?}: {text} is refused: it waits until every planned move has run, \
                     and without the firmware's emergency parser a stop would wait behind it \
                     as long"
                ),
            ));
        }
        let ahead = next_line.saturating_mul(100).saturating_add(99);
        let len = wire::framed_len(ahead, text);
        let reserve = stop_reserve(ahead);
        if len + reserve > rx_budget(config) {
            return Err(Error::invalid(
                "G-code line",
                format!(
                    "{line:?}: {len} bytes framed; with {reserve} bytes kept for the stop it \
                     does not fit the firmware's receive buffer of {} bytes",
                    config.rx_buffer
                ),
            ));
        }
    }
    Ok(allowed)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The buffers a warm tick touches, by address and capacity: equal
    /// before and after means nothing was reallocated (a counting
    /// allocator would need `unsafe`; this needs none).
    fn buffers(link: &Link) -> Vec<(usize, usize)> {
        let mut b: Vec<(usize, usize)> = link
            .ring
            .iter()
            .map(|s| (s.text.as_ptr() as usize, s.text.capacity()))
            .collect();
        b.push((link.out.as_ptr() as usize, link.out.capacity()));
        b.push((0, link.in_flight.capacity()));
        b.push((0, link.backlog.capacity()));
        b
    }

    #[test]
    fn warm_ticks_reuse_the_preallocated_buffers() {
        let mut c = GcodeConfig::marlin("/dev/fake", &super::super::config::test_printer());
        c.poll_every = 2;
        c.window = 4;
        let ms = 1_000_000;
        let mut now = 1_000 * ms;
        let mut link = Link::new(&c, now).unwrap();
        let before = buffers(&link);
        link.written();
        link.receive(b"ok\n", now);
        link.poll(now);
        link.written();
        link.receive(
            b"ok\nCap:EMERGENCY_PARSER:1\nok\nX:100.0 Y:100.0 Z:50.0 E:0 Count X:0 Y:0 Z:0\nok\n",
            now,
        );
        assert_eq!(link.phase(), Phase::Running);
        let mut sent = 0;
        // A back-and-forth motion, every line answered, a report per poll:
        // well past a full turn of the ring.
        for k in 0..200u64 {
            now += 50 * ms;
            let v = if (k / 20) % 2 == 0 { 0.01 } else { -0.01 };
            link.set_velocity(Vector3::new(v, 0.003, 0.0), now);
            link.poll(now);
            let out = String::from_utf8(link.output().to_vec()).unwrap();
            link.written();
            for line in out.lines() {
                sent += 1;
                if line.contains("M114") {
                    link.receive(b"X:100.0 Y:100.0 Z:50.0 E:0 Count X:0 Y:0 Z:0\n", now);
                }
                link.receive(b"ok\n", now);
            }
        }
        assert!(sent > 2 * RING_LINES, "{sent}");
        assert_eq!(link.fault(), None);
        assert!(link.stats().reports > 50);
        assert_eq!(buffers(&link), before);
    }
}
