//! Robots whose controller sets the pace: KUKA RSI, ABB EGM, Universal
//! Robots RTDE and FANUC Stream Motion all send the robot's state every
//! cycle (4 ms, 2 ms, 8 ms) and expect an answer within it. The controller
//! (the [`crate::controller::TactileCompliance`] loop) cannot promise that:
//! it runs perception and a policy, on a host that is not real-time. So
//! each of those adapters is a [`CyclicEmbodiment`]: an I/O thread answers
//! every cycle from the newest velocity the controller commanded, and the
//! controller's [`Embodiment`] calls only read and write a shared slot.
//!
//! A vendor interface is a [`CyclicProtocol`]: how to wait for and decode
//! the controller's cycle ([`Reading`]) and how to answer it ([`Motion`]).
//! Everything else is here, once:
//!
//! - **the answer**: the commanded velocity, clamped to the robot's speed;
//!   after [`Embodiment::stop`], zero. A host that stops commanding for
//!   longer than [`CyclicConfig::command_timeout`] has its velocity ramped to
//!   zero at the robot's acceleration limit (the robot must not run on a
//!   stale command while the host is descheduled or dead).
//! - **time**: each answer covers the controller's own cycle, measured on
//!   the controller's clock when its packets carry one (RSI's IPOC, EGM's
//!   header time, RTDE's timestamp), else the nominal cycle. A controller
//!   that runs at another rate than configured gets corrections for the
//!   rate it runs at.
//! - **faults**: a controller that falls silent for
//!   [`CyclicConfig::silent_after`] (it stopped: late-packet limit, timeout,
//!   protective stop, or the cable), or reports a fault in its packets, ends
//!   the session with a typed [`Error::Embodiment`] that every later call
//!   returns; so does a socket error. Packets that are not the
//!   controller's, or malformed, are counted and skipped
//!   ([`CyclicLink::skipped`]): garbage on a port does not stop a robot, and
//!   the protocol's own checks (IPOC, sequence numbers) decide what is the
//!   controller's.
//! - **real time**: the I/O thread asks for `SCHED_FIFO` scheduling
//!   ([`Realtime`]), as libfranka does for its control loop: on a host
//!   busy rendering or running a policy, a thread at normal priority
//!   missed a fifth of a J519 controller's cycles. Without the privilege
//!   (`CAP_SYS_NICE`, or an `RLIMIT_RTPRIO`), [`Realtime::Prefer`] warns and
//!   goes on; [`Realtime::Enforce`] refuses to connect.
//! - **the control path**: [`Embodiment::command`] and [`Embodiment::state`]
//!   take a mutex held for a copy, never wait for I/O and do not allocate.
//!   [`Embodiment::stop`] waits (at most two cycles and 10 ms) for the
//!   I/O thread to have answered with zero, so the state read next is where
//!   the robot holds.
//!
//! Positions are the robot's base frame in metres; each protocol converts
//! from its units (mm, degrees, quaternions) and frames.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::{Rotation3, Vector3};

use super::{
    Capabilities, Command, CommandKind, Embodiment, EmbodimentState, Limits, RobotDescription,
    WorkspaceBox,
};
use crate::clock::monotonic_ns;
use crate::error::{EmbodimentFault, Error, Result};
use crate::sync::{Condvar, Mutex, MutexGuard};

/// Waits until `socket` has something to read, at most `timeout`:
/// `Ok(false)` if it had not. For a protocol's
/// [`receive`](CyclicProtocol::receive): poll()'s timeout is exact to the
/// scheduler, where a socket's own read timeout (SO_RCVTIMEO) is rounded
/// up to the kernel's tick (a 1 ms timeout took 8 ms at HZ=250, measured),
/// which made a controller's stop reported 36 ms after it, past one cycle
/// and one frame.
pub fn wait_readable(socket: &impl rustix::fd::AsFd, timeout: Duration) -> std::io::Result<bool> {
    use rustix::event::{PollFd, PollFlags, Timespec, poll};
    let ts = Timespec {
        tv_sec: timeout.as_secs() as _,
        tv_nsec: timeout.subsec_nanos() as _,
    };
    let mut fds = [PollFd::new(socket, PollFlags::IN)];
    match poll(&mut fds, Some(&ts)) {
        Ok(0) | Err(rustix::io::Errno::INTR) => Ok(false),
        Ok(_) => Ok(true),
        Err(e) => Err(e.into()),
    }
}

/// What the robot controller reported in one cycle, decoded.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    /// The controller's number for this cycle, as it counts them (RSI's
    /// IPOC, EGM's sequence number, J519's sequence, a count for RTDE).
    pub cycle: u64,
    /// The controller's own clock at this cycle, s, when its packets carry
    /// one; `None` uses the nominal cycle.
    pub controller_time_s: Option<f64>,
    /// Measured tool-centre position, base frame, m.
    pub position: Vector3<f64>,
    /// `None` while the controller runs normally; else the fault it reports
    /// (a protective stop, a stopped program, a status flag). Ends the
    /// session.
    pub fault: Option<ControllerFault>,
}

/// A fault the robot controller reported.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerFault {
    /// Its class (usually [`EmbodimentFault::Firmware`]: the controller
    /// stopped the robot).
    pub fault: EmbodimentFault,
    /// What the controller said, in its words (the flag, the mode).
    pub reason: String,
}

/// The answer to one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Velocity over the next cycle, base frame, m/s: the protocol sends
    /// it as its interface takes motion (RSI's relative correction is
    /// `velocity * cycle_s`, J519's target the last one plus that, RTDE's
    /// and EGM's speed reference the velocity itself). Zero when held.
    pub velocity: Vector3<f64>,
    /// The cycle it covers, s: measured on the controller's clock, else
    /// the nominal cycle.
    pub cycle_s: f64,
    /// Whether [`Embodiment::stop`] holds the robot (velocity is zero).
    pub stopped: bool,
}

/// One vendor's streaming interface, as the I/O thread drives it.
///
/// The constructor of an implementation does the interface's set-up (bind
/// or connect, any handshake); it is then moved into the I/O thread, which
/// calls [`receive`](CyclicProtocol::receive) and
/// [`answer`](CyclicProtocol::answer) once per cycle, and
/// [`finish`](CyclicProtocol::finish) once at the end. Nothing here may
/// allocate once warm but on a fault: buffers are the implementation's own,
/// preallocated.
pub trait CyclicProtocol: Send + 'static {
    /// The interface's short name (`rsi`, `egm`, `rtde`, `fanuc`), for
    /// errors and reports.
    fn name(&self) -> &'static str;

    /// The controller's address, for errors.
    fn peer(&self) -> String;

    /// Waits at most `timeout` for the controller's next cycle and decodes
    /// it. `Ok(None)`: nothing of the controller's arrived in time. Packets
    /// that are not the controller's or are malformed are counted (see
    /// [`skipped`](CyclicProtocol::skipped)) and skipped, not errors.
    /// `Err`: the socket failed, or the controller broke the protocol in a
    /// way that ends the session.
    fn receive(&mut self, timeout: Duration) -> Result<Option<Reading>>;

    /// Answers `reading` with `motion`. Must not block beyond a send.
    fn answer(&mut self, reading: &Reading, motion: &Motion) -> Result<()>;

    /// Ends the session the interface's way (a stop packet, stopping the
    /// program), with the robot already held. Called once, from the I/O
    /// thread, when the embodiment is dropped or closed.
    fn finish(&mut self) -> Result<()>;

    /// Packets skipped so far: not the controller's, or malformed.
    fn skipped(&self) -> u64;
}

/// Whether an adapter's I/O thread runs with real-time scheduling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Realtime {
    /// `SCHED_FIFO` or no connection (libfranka's `kEnforce`).
    Enforce,
    /// `SCHED_FIFO` if the process may; else a warning, and normal
    /// scheduling (the default: tests and bring-up run unprivileged).
    #[default]
    Prefer,
    /// Normal scheduling.
    Ignore,
}

/// The `SCHED_FIFO` priority of an I/O thread: above every normal thread,
/// below the kernel's interrupt threads (50) so a network card's interrupt
/// handler still runs first.
pub const REALTIME_PRIORITY: u8 = 40;

/// How the adapter treats a controller's stream.
#[derive(Debug, Clone, PartialEq)]
pub struct CyclicConfig {
    /// The robot's name (`kr6`, ...).
    pub name: String,
    /// Where the tool may go, base frame.
    pub workspace: WorkspaceBox,
    /// The robot's limits; the answer's speed is clamped to `max_speed`,
    /// and a stale command ramps down at `max_accel`.
    pub limits: Limits,
    /// Tool orientation in the base frame (held).
    pub tool_to_base: Rotation3<f64>,
    /// The controller's configured cycle (RSI 4 ms, EGM 4 ms, RTDE 2 ms,
    /// J519 8 ms): the command rate the controller is told, and the cycle
    /// an answer covers when the controller's packets carry no clock.
    pub cycle: Duration,
    /// How long [`CyclicEmbodiment::connect`] waits for the first cycle.
    pub connect_timeout: Duration,
    /// A controller silent this long has stopped: the session ends with
    /// [`EmbodimentFault::Timeout`]. Default: one cycle and 25 ms, within
    /// one cycle and one camera frame (33 ms at 30 Hz) of the stop.
    pub silent_after: Duration,
    /// A host that has not commanded for this long has its velocity ramped
    /// to zero. Default 50 ms: a few missed ticks of a busy host do not
    /// jerk the robot, a dead one does not drive it on.
    pub command_timeout: Duration,
    /// Whether the I/O thread asks for real-time scheduling.
    pub realtime: Realtime,
}

impl CyclicConfig {
    /// `robot`'s workspace, limits and tool orientation, with the
    /// controller's `cycle` and the default timeouts.
    pub fn for_robot(robot: &RobotDescription, cycle: Duration) -> Self {
        CyclicConfig {
            name: robot.name.clone(),
            workspace: robot.workspace,
            limits: robot.limits,
            tool_to_base: robot.tool_to_base,
            cycle,
            connect_timeout: Duration::from_secs(2),
            silent_after: cycle + Duration::from_millis(25),
            command_timeout: Duration::from_millis(50),
            realtime: Realtime::Prefer,
        }
    }

    /// Checks the numbers.
    pub fn validate(&self) -> Result<()> {
        self.limits.validate("robot limits")?;
        self.workspace.validate()?;
        let cycle_ms = self.cycle.as_secs_f64() * 1e3;
        if !(0.1..=100.0).contains(&cycle_ms) {
            return Err(Error::invalid(
                "controller cycle",
                format!("{cycle_ms} ms must be within 0.1..100 ms"),
            ));
        }
        if self.silent_after <= self.cycle {
            return Err(Error::invalid(
                "silent_after",
                format!(
                    "{:?} must be longer than the controller's cycle ({:?})",
                    self.silent_after, self.cycle
                ),
            ));
        }
        if self.command_timeout.is_zero() || self.connect_timeout.is_zero() {
            return Err(Error::invalid(
                "timeouts",
                "command_timeout and connect_timeout must be positive",
            ));
        }
        Ok(())
    }
}

/// The stream as the adapter sees it.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct CyclicLink {
    /// Cycles received from the controller.
    pub cycles: u64,
    /// Cycles answered.
    pub answered: u64,
    /// The controller's number of its newest cycle.
    pub last_cycle: u64,
    /// Cycles whose number was not the one after the last (the controller
    /// skipped or repeated one: counted, the protocol decides if it ends
    /// the session).
    pub gaps: u64,
    /// Packets skipped: not the controller's, or malformed.
    pub skipped: u64,
    /// Cycles answered while a stale command was ramped down.
    pub stale_cycles: u64,
    /// The longest time from a cycle's arrival to its answer sent, ns.
    pub max_answer_ns: u64,
    /// The newest cycle's length on the controller's clock (else nominal), s.
    pub cycle_s: f64,
    /// Whether the I/O thread runs with real-time (`SCHED_FIFO`) scheduling.
    pub realtime: bool,
}

/// What the controller thread writes.
#[derive(Debug, Clone, Copy)]
struct Commanded {
    velocity: Vector3<f64>,
    /// When, host monotonic ns (`None` before the first command).
    at_ns: Option<u64>,
    stopped: bool,
    /// Incremented by every stop; the I/O thread copies it into
    /// `Published::stops_answered` once it answered with zero.
    stops: u64,
}

/// What the I/O thread writes.
#[derive(Debug, Clone)]
struct Published {
    state: Option<EmbodimentState>,
    link: CyclicLink,
    fault: Option<(EmbodimentFault, String)>,
    stops_answered: u64,
    exited: bool,
}

#[derive(Debug)]
struct Shared {
    commanded: Mutex<Commanded>,
    published: Mutex<Published>,
    changed: Condvar,
    shutdown: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A poisoned lock means the I/O thread panicked mid-copy of plain
    // data: the data is still whole, and the fault path below reports the
    // thread's end.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A robot whose controller streams its cycle (see the module docs).
pub struct CyclicEmbodiment {
    config: CyclicConfig,
    /// `interface at address`, for errors.
    robot: String,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for CyclicEmbodiment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CyclicEmbodiment")
            .field("robot", &self.robot)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl CyclicEmbodiment {
    /// Starts the I/O thread on `protocol` (already set up) and waits for
    /// the controller's first cycle, whose tool position must be inside
    /// the workspace.
    ///
    /// Errors: an invalid configuration ([`Error::InvalidArgument`]); no
    /// cycle within [`CyclicConfig::connect_timeout`] or a fault in the
    /// first ([`Error::Embodiment`]); the tool outside the workspace
    /// ([`Error::InvalidArgument`]). The session is finished on error.
    pub fn connect<P: CyclicProtocol>(protocol: P, config: CyclicConfig) -> Result<Self> {
        config.validate()?;
        let robot = format!(
            "{} ({} at {})",
            config.name,
            protocol.name(),
            protocol.peer()
        );
        let shared = Arc::new(Shared {
            commanded: Mutex::new(Commanded {
                velocity: Vector3::zeros(),
                at_ns: None,
                stopped: false,
                stops: 0,
            }),
            published: Mutex::new(Published {
                state: None,
                link: CyclicLink {
                    cycle_s: config.cycle.as_secs_f64(),
                    ..CyclicLink::default()
                },
                fault: None,
                stops_answered: 0,
                exited: false,
            }),
            changed: Condvar::new(),
            shutdown: AtomicBool::new(false),
        });
        let io = IoThread {
            protocol,
            config: config.clone(),
            shared: shared.clone(),
            connected: false,
        };
        let thread = std::thread::Builder::new()
            .name(format!("tactile-{}", io.protocol.name()))
            .spawn(move || io.run())
            .map_err(|_| Error::Internal("cannot start a cyclic adapter's I/O thread"))?;
        let embodiment = CyclicEmbodiment {
            config,
            robot,
            shared,
            thread: Some(thread),
        };
        let deadline = Instant::now() + embodiment.config.connect_timeout;
        let mut p = lock(&embodiment.shared.published);
        while p.state.is_none() && p.fault.is_none() && !p.exited {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            p = embodiment
                .shared
                .changed
                .wait_timeout(p, deadline - now)
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
        if let Some(e) = embodiment.fault_error(&p) {
            return Err(e);
        }
        let Some(first) = p.state else {
            return Err(embodiment.error(
                EmbodimentFault::Timeout,
                format!(
                    "no cycle from the controller within {:?}: is its program running and \
                     sending to this address?",
                    embodiment.config.connect_timeout
                ),
            ));
        };
        drop(p);
        if !embodiment.config.workspace.contains(&first.position, 1e-6) {
            return Err(Error::invalid(
                "starting position",
                format!(
                    "{}: the tool is at {:?} m, outside the workspace {:?}",
                    embodiment.robot,
                    first.position.as_slice(),
                    embodiment.config.workspace
                ),
            ));
        }
        Ok(embodiment)
    }

    /// The stream's counters.
    pub fn link(&self) -> CyclicLink {
        lock(&self.shared.published).link
    }

    /// The configuration.
    pub fn config(&self) -> &CyclicConfig {
        &self.config
    }

    /// Holds the robot, ends the session the interface's way and joins
    /// the I/O thread: the error, if the session had failed or the
    /// interface's stop did.
    pub fn close(mut self) -> Result<()> {
        let held = self.stop();
        self.join();
        let p = lock(&self.shared.published);
        match self.fault_error(&p) {
            Some(e) => Err(e),
            None => held,
        }
    }

    fn join(&mut self) {
        self.shared.shutdown.store(true, Ordering::Release);
        if let Some(thread) = self.thread.take() {
            // The thread ends within one receive timeout (silent_after).
            let _ = thread.join();
        }
    }

    fn error(&self, fault: EmbodimentFault, reason: String) -> Error {
        Error::Embodiment {
            robot: self.robot.clone(),
            fault,
            reason,
        }
    }

    fn fault_error(&self, p: &Published) -> Option<Error> {
        if let Some((fault, reason)) = &p.fault {
            return Some(self.error(*fault, reason.clone()));
        }
        if p.exited && !self.shared.shutdown.load(Ordering::Acquire) {
            return Some(Error::Internal("a cyclic adapter's I/O thread ended"));
        }
        None
    }
}

impl Drop for CyclicEmbodiment {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.stop();
            self.join();
        }
    }
}

impl Embodiment for CyclicEmbodiment {
    fn name(&self) -> &str {
        &self.config.name
    }

    fn workspace(&self) -> WorkspaceBox {
        self.config.workspace
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities {
            kind: CommandKind::Velocity,
            rate_hz: 1.0 / self.config.cycle.as_secs_f64(),
            limits: self.config.limits,
        }
    }

    fn state(&mut self) -> Result<EmbodimentState> {
        let p = lock(&self.shared.published);
        if let Some(e) = self.fault_error(&p) {
            return Err(e);
        }
        p.state
            .ok_or(Error::Internal("cyclic adapter without a first state"))
    }

    fn command(&mut self, command: &Command) -> Result<()> {
        let Command::Velocity(v) = command else {
            return Err(Error::invalid(
                "command",
                format!("{} takes velocity commands, not {command:?}", self.robot),
            ));
        };
        if !v.iter().all(|c| c.is_finite()) {
            return Err(Error::NonFinite {
                what: "velocity command",
            });
        }
        {
            let p = lock(&self.shared.published);
            if let Some(e) = self.fault_error(&p) {
                return Err(e);
            }
        }
        let mut c = lock(&self.shared.commanded);
        c.velocity = *v;
        c.at_ns = Some(monotonic_ns());
        c.stopped = false;
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        let stop = {
            let mut c = lock(&self.shared.commanded);
            c.velocity = Vector3::zeros();
            c.stopped = true;
            c.stops += 1;
            c.stops
        };
        // Two cycles and 10 ms: the I/O thread answers the next cycle with
        // zero; a busy host may deschedule it for a few ms.
        let deadline = Instant::now() + 2 * self.config.cycle + Duration::from_millis(10);
        let mut p = lock(&self.shared.published);
        while p.stops_answered < stop && p.fault.is_none() && !p.exited {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            p = self
                .shared
                .changed
                .wait_timeout(p, deadline - now)
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
        if let Some(e) = self.fault_error(&p) {
            return Err(e);
        }
        if p.stops_answered < stop {
            return Err(self.error(
                EmbodimentFault::Timeout,
                format!(
                    "the stop was not answered within {:?}",
                    2 * self.config.cycle + Duration::from_millis(10)
                ),
            ));
        }
        Ok(())
    }
}

struct IoThread<P> {
    protocol: P,
    config: CyclicConfig,
    shared: Arc<Shared>,
    connected: bool,
}

impl<P: CyclicProtocol> IoThread<P> {
    fn run(mut self) {
        let end = self.realtime().and_then(|()| self.cycles());
        let mut p = lock(&self.shared.published);
        if let Err((fault, reason)) = end {
            p.fault.get_or_insert((fault, reason));
        }
        p.exited = true;
        drop(p);
        self.shared.changed.notify_all();
    }

    /// Asks for `SCHED_FIFO` as the configuration says.
    fn realtime(&self) -> std::result::Result<(), (EmbodimentFault, String)> {
        use thread_priority::{
            RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue,
            ThreadSchedulePolicy, set_thread_priority_and_policy, thread_native_id,
        };
        if self.config.realtime == Realtime::Ignore {
            return Ok(());
        }
        let granted = ThreadPriorityValue::try_from(REALTIME_PRIORITY)
            .map_err(|e| format!("{e:?}"))
            .and_then(|p| {
                set_thread_priority_and_policy(
                    thread_native_id(),
                    ThreadPriority::Crossplatform(p),
                    ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                )
                .map_err(|e| format!("{e:?}"))
            });
        match granted {
            Ok(()) => {
                lock(&self.shared.published).link.realtime = true;
                Ok(())
            }
            Err(why) => {
                let reason = format!(
                    "the I/O thread may not run with real-time scheduling (SCHED_FIFO {}: {why}): \
                     grant the process CAP_SYS_NICE or an RLIMIT_RTPRIO (ulimit -r, systemd's \
                     LimitRTPRIO) of at least {}",
                    REALTIME_PRIORITY, REALTIME_PRIORITY
                );
                if self.config.realtime == Realtime::Enforce {
                    return Err((EmbodimentFault::Connection, reason));
                }
                log::warn!(
                    "{} ({}): {reason}; running at normal priority, its answers may be late on a \
                     busy host",
                    self.config.name,
                    self.protocol.name()
                );
                Ok(())
            }
        }
    }

    fn fail(&self, e: Error) -> (EmbodimentFault, String) {
        match e {
            Error::Embodiment { fault, reason, .. } => (fault, reason),
            other => (EmbodimentFault::Connection, other.to_string()),
        }
    }

    /// Receives and answers until shutdown or a fault.
    fn cycles(&mut self) -> std::result::Result<(), (EmbodimentFault, String)> {
        let cycle_s = self.config.cycle.as_secs_f64();
        // The answer's velocity, as last sent (the ramp of a stale command
        // starts from it).
        let mut sent = Vector3::zeros();
        let mut last: Option<(u64, Option<f64>, Vector3<f64>)> = None;
        let mut last_heard = Instant::now();
        let silent_after = self.config.silent_after;
        loop {
            if self.shared.shutdown.load(Ordering::Acquire) {
                return self.protocol.finish().map_err(|e| self.fail(e));
            }
            // Before the first cycle, the connect timeout; then silence
            // past silent_after is the controller's stop. Short receives
            // keep shutdown prompt.
            let patience = if self.connected {
                silent_after
            } else {
                self.config.connect_timeout
            };
            let waited = last_heard.elapsed();
            if waited >= patience {
                return Err((
                    EmbodimentFault::Timeout,
                    if self.connected {
                        format!(
                            "the controller fell silent: no cycle for {:.1} ms (limit {:?}); it \
                             stopped the robot (its own fault, or our answers were late or lost)",
                            waited.as_secs_f64() * 1e3,
                            silent_after
                        )
                    } else {
                        format!("no cycle from the controller within {patience:?}")
                    },
                ));
            }
            let timeout = (patience - waited).min(Duration::from_millis(20));
            let reading = match self.protocol.receive(timeout) {
                Ok(Some(r)) => r,
                Ok(None) => {
                    self.publish_skipped();
                    continue;
                }
                Err(e) => return Err(self.fail(e)),
            };
            let arrived = monotonic_ns();
            last_heard = Instant::now();
            if let Some(f) = &reading.fault {
                return Err((f.fault, f.reason.clone()));
            }
            if !reading.position.iter().all(|c| c.is_finite()) {
                return Err((
                    EmbodimentFault::Protocol,
                    format!("cycle {}: a non-finite position", reading.cycle),
                ));
            }
            // The cycle on the controller's clock, within reason: a clock
            // that jumps (a restart, a wrap) falls back to nominal.
            let (measured_s, gap) = match &last {
                Some((n, t0, _)) => {
                    let dt = match (t0, reading.controller_time_s) {
                        (Some(t0), Some(t1)) => {
                            let dt = t1 - t0;
                            if dt > 0.2 * cycle_s && dt < 10.0 * cycle_s {
                                dt
                            } else {
                                cycle_s
                            }
                        }
                        _ => cycle_s,
                    };
                    (dt, reading.cycle != n.wrapping_add(1))
                }
                None => (cycle_s, false),
            };
            let velocity = match &last {
                Some((_, _, p0)) => (reading.position - p0) / measured_s,
                None => Vector3::zeros(),
            };
            let (target, stopped, stops, stale) = {
                let c = lock(&self.shared.commanded);
                let stale = match c.at_ns {
                    Some(at) => {
                        arrived.saturating_sub(at) > self.config.command_timeout.as_nanos() as u64
                    }
                    None => true,
                };
                (c.velocity, c.stopped, c.stops, stale && !c.stopped)
            };
            let answer = if stopped {
                Vector3::zeros()
            } else if stale {
                // Ramp down from what was sent, at the robot's acceleration.
                let dv = self.config.limits.max_accel * measured_s;
                let n = sent.norm();
                if n <= dv {
                    Vector3::zeros()
                } else {
                    sent * ((n - dv) / n)
                }
            } else {
                let n = target.norm();
                if n > self.config.limits.max_speed {
                    target * (self.config.limits.max_speed / n)
                } else {
                    target
                }
            };
            let motion = Motion {
                velocity: answer,
                cycle_s: measured_s,
                stopped,
            };
            if let Err(e) = self.protocol.answer(&reading, &motion) {
                return Err(self.fail(e));
            }
            let answered = monotonic_ns();
            sent = answer;
            self.connected = true;
            {
                let mut p = lock(&self.shared.published);
                p.state = Some(EmbodimentState {
                    position: reading.position,
                    velocity,
                    tool_to_base: self.config.tool_to_base,
                    time_ns: arrived,
                });
                let l = &mut p.link;
                l.cycles += 1;
                l.answered += 1;
                l.gaps += u64::from(gap);
                l.last_cycle = reading.cycle;
                l.skipped = self.protocol.skipped();
                l.stale_cycles += u64::from(stale);
                l.max_answer_ns = l.max_answer_ns.max(answered.saturating_sub(arrived));
                l.cycle_s = measured_s;
                if stopped {
                    p.stops_answered = stops;
                }
            }
            self.shared.changed.notify_all();
            last = Some((reading.cycle, reading.controller_time_s, reading.position));
        }
    }

    fn publish_skipped(&self) {
        lock(&self.shared.published).link.skipped = self.protocol.skipped();
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};

    use super::*;

    /// A controller played by the test through channels: each reading sent
    /// is one cycle, each answer comes back with its motion.
    struct Scripted {
        cycles: Receiver<Reading>,
        answers: Sender<(u64, Motion)>,
    }

    impl CyclicProtocol for Scripted {
        fn name(&self) -> &'static str {
            "scripted"
        }
        fn peer(&self) -> String {
            "the test".into()
        }
        fn receive(&mut self, timeout: Duration) -> Result<Option<Reading>> {
            match self.cycles.recv_timeout(timeout) {
                Ok(r) => Ok(Some(r)),
                Err(RecvTimeoutError::Timeout) => Ok(None),
                // The test dropped its end: the controller fell silent.
                Err(RecvTimeoutError::Disconnected) => {
                    std::thread::sleep(timeout);
                    Ok(None)
                }
            }
        }
        fn answer(&mut self, reading: &Reading, motion: &Motion) -> Result<()> {
            let _ = self.answers.send((reading.cycle, *motion));
            Ok(())
        }
        fn finish(&mut self) -> Result<()> {
            Ok(())
        }
        fn skipped(&self) -> u64 {
            0
        }
    }

    const CYCLE: Duration = Duration::from_millis(4);
    const LIMITS: Limits = Limits {
        max_speed: 0.5,
        max_accel: 5.0,
        max_jerk: 500.0,
    };

    fn config() -> CyclicConfig {
        CyclicConfig::for_robot(
            &RobotDescription {
                name: "test".into(),
                kind: CommandKind::Velocity,
                rate_hz: 250.0,
                limits: LIMITS,
                workspace: WorkspaceBox::centred([0.0; 3], [1.0; 3]),
                tool_to_base: Rotation3::identity(),
            },
            CYCLE,
        )
    }

    fn reading(cycle: u64, time_s: f64) -> Reading {
        Reading {
            cycle,
            controller_time_s: Some(time_s),
            position: Vector3::new(0.001 * cycle as f64, 0.0, 0.0),
            fault: None,
        }
    }

    /// An adapter on a scripted controller that has sent its first cycle.
    fn connected(
        config: CyclicConfig,
    ) -> (CyclicEmbodiment, Sender<Reading>, Receiver<(u64, Motion)>) {
        let (to_adapter, cycles) = channel();
        let (answers, from_adapter) = channel();
        to_adapter.send(reading(0, 0.0)).unwrap();
        let adapter = CyclicEmbodiment::connect(Scripted { cycles, answers }, config).unwrap();
        let first = from_adapter.recv_timeout(Duration::from_secs(1)).unwrap();
        assert_eq!(first.0, 0);
        (adapter, to_adapter, from_adapter)
    }

    /// One cycle: the reading sent, its answer back.
    fn cycle(to: &Sender<Reading>, from: &Receiver<(u64, Motion)>, r: Reading) -> Motion {
        let n = r.cycle;
        to.send(r).unwrap();
        let (answered, motion) = from.recv_timeout(Duration::from_secs(1)).unwrap();
        assert_eq!(answered, n);
        motion
    }

    #[test]
    fn answers_cover_the_controllers_measured_cycle_at_the_clamped_velocity() {
        let (mut a, to, from) = connected(config());
        a.command(&Command::Velocity(Vector3::new(0.0, 0.9, 0.0)))
            .unwrap();
        // The controller runs at 12 ms, not the 4 ms configured.
        let m = cycle(&to, &from, reading(1, 0.012));
        assert!((m.cycle_s - 0.012).abs() < 1e-12, "{m:?}");
        // 0.9 m/s clamped to the robot's 0.5.
        assert!((m.velocity - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-12);
        // Position from the reading, velocity from the last two, on the
        // controller's clock: 1 mm in 12 ms.
        let s = a.state().unwrap();
        assert_eq!(s.position, Vector3::new(0.001, 0.0, 0.0));
        assert!((s.velocity.x - 0.001 / 0.012).abs() < 1e-9);
        // A clock that jumps falls back to the nominal cycle.
        let m = cycle(&to, &from, reading(2, 5.0));
        assert!((m.cycle_s - 0.004).abs() < 1e-12, "{m:?}");
        // A skipped cycle number is counted.
        cycle(&to, &from, reading(4, 5.008));
        assert_eq!(a.link().gaps, 1);
        assert_eq!(a.link().answered, 4);
    }

    #[test]
    fn a_stale_command_ramps_down_at_the_robots_acceleration() {
        let (mut a, to, from) = connected(config());
        a.command(&Command::Velocity(Vector3::new(0.1, 0.0, 0.0)))
            .unwrap();
        let commanded = Instant::now();
        // The controller cycles every 4 ms; the host commands no more.
        let mut seen = Vec::new();
        for n in 1..40 {
            let v = cycle(&to, &from, reading(n, 0.004 * n as f64)).velocity.x;
            seen.push((commanded.elapsed(), v));
            std::thread::sleep(CYCLE);
        }
        // Followed until the command is 50 ms old (command_timeout), then
        // each cycle takes max_accel * cycle (5 * 0.004 = 0.02 m/s) off.
        let first_ramped = seen.iter().position(|(_, v)| *v < 0.1).unwrap();
        assert!(
            seen[first_ramped].0 >= Duration::from_millis(50),
            "{seen:?}"
        );
        let ramp: Vec<f64> = seen[first_ramped..].iter().map(|(_, v)| *v).collect();
        for (got, want) in ramp.iter().zip([0.08, 0.06, 0.04, 0.02, 0.0, 0.0]) {
            assert!((got - want).abs() < 1e-9, "{seen:?}");
        }
        // And the first cycle, answered before any command.
        assert_eq!(a.link().stale_cycles as usize, 1 + ramp.len());
        // A fresh command is followed again at once.
        a.command(&Command::Velocity(Vector3::new(0.0, 0.0, -0.2)))
            .unwrap();
        assert_eq!(cycle(&to, &from, reading(40, 0.16)).velocity.z, -0.2);
    }

    #[test]
    fn stop_answers_zero_before_it_returns_and_holds_until_commanded() {
        let (mut a, to, from) = connected(config());
        a.command(&Command::Velocity(Vector3::new(0.1, 0.0, 0.0)))
            .unwrap();
        cycle(&to, &from, reading(1, 0.004));
        // The controller's next cycle arrives while stop() waits.
        let feeder = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(2));
            to.send(reading(2, 0.008)).unwrap();
            to
        });
        a.stop().unwrap();
        let (n, m) = from.recv_timeout(Duration::from_secs(1)).unwrap();
        assert_eq!((n, m.velocity, m.stopped), (2, Vector3::zeros(), true));
        let to = feeder.join().unwrap();
        // Held however long (past the command timeout), until the next
        // command.
        for n in 3..20 {
            let m = cycle(&to, &from, reading(n, 0.004 * n as f64));
            assert!(m.stopped && m.velocity == Vector3::zeros(), "{m:?}");
            std::thread::sleep(CYCLE);
        }
        // A held robot is not stale (only the first cycle, before any
        // command, was).
        assert_eq!(a.link().stale_cycles, 1);
        a.command(&Command::Velocity(Vector3::new(0.1, 0.0, 0.0)))
            .unwrap();
        assert!(!cycle(&to, &from, reading(20, 0.08)).stopped);
        // Not a velocity, not finite: refused.
        let d = Command::DeltaPose(Vector3::zeros());
        assert!(matches!(a.command(&d), Err(Error::InvalidArgument { .. })));
        let nan = Command::Velocity(Vector3::new(f64::NAN, 0.0, 0.0));
        assert!(matches!(a.command(&nan), Err(Error::NonFinite { .. })));
    }

    #[test]
    fn a_controllers_fault_or_silence_ends_the_session_with_a_typed_error() {
        let (mut a, to, _from) = connected(config());
        to.send(Reading {
            fault: Some(ControllerFault {
                fault: EmbodimentFault::Firmware,
                reason: "protective stop".into(),
            }),
            ..reading(1, 0.004)
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(50));
        for e in [
            a.state().unwrap_err(),
            a.command(&Command::Velocity(Vector3::zeros())).unwrap_err(),
        ] {
            match e {
                Error::Embodiment { fault, reason, .. } => {
                    assert_eq!(fault, EmbodimentFault::Firmware);
                    assert_eq!(reason, "protective stop");
                }
                e => panic!("{e}"),
            }
        }

        // Silence: no cycle for silent_after (cycle + 25 ms = 29 ms), counted
        // from the last reading's arrival. That reading (cycle 0) is sent
        // inside connected(), so the clock starts before it: started after
        // connected() returned, a loaded machine's few ms between the two
        // read as a fault 25.4 ms "early" (make test, 2026-12-18).
        let silent_from = Instant::now();
        let (mut a, to, _from) = connected(config());
        drop(to);
        let fault = loop {
            match a.state() {
                Ok(_) => std::thread::sleep(Duration::from_millis(1)),
                Err(e) => break (e, silent_from.elapsed()),
            }
            assert!(silent_from.elapsed() < Duration::from_secs(2));
        };
        assert!(
            matches!(
                fault.0,
                Error::Embodiment {
                    fault: EmbodimentFault::Timeout,
                    ..
                }
            ),
            "{}",
            fault.0
        );
        // Never before the limit.
        assert!(fault.1 >= Duration::from_millis(29), "{:?}", fault.1);
    }

    /// The I/O thread is real-time exactly when this process may make a
    /// thread real-time (asked independently on a thread of the test's).
    #[test]
    fn the_io_thread_is_real_time_when_the_process_may_be() {
        use thread_priority::{
            RealtimeThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy,
            set_thread_priority_and_policy, thread_native_id,
        };
        let may = std::thread::spawn(|| {
            set_thread_priority_and_policy(
                thread_native_id(),
                ThreadPriority::Crossplatform(REALTIME_PRIORITY.try_into().unwrap()),
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
            )
            .is_ok()
        })
        .join()
        .unwrap();
        let (a, _to, _from) = connected(config());
        assert_eq!(a.link().realtime, may);
        drop(a);
        // Ignore asks for nothing; Enforce refuses to run without it.
        let (a, _to, _from) = connected(CyclicConfig {
            realtime: Realtime::Ignore,
            ..config()
        });
        assert!(!a.link().realtime);
        let (to_adapter, cycles) = channel();
        let (answers, _from) = channel();
        to_adapter.send(reading(0, 0.0)).unwrap();
        let enforced = CyclicEmbodiment::connect(
            Scripted { cycles, answers },
            CyclicConfig {
                realtime: Realtime::Enforce,
                ..config()
            },
        );
        match (may, enforced) {
            (true, Ok(a)) => assert!(a.link().realtime),
            (false, Err(Error::Embodiment { reason, .. })) => {
                assert!(reason.contains("CAP_SYS_NICE"), "{reason}")
            }
            (may, other) => panic!("may {may}: {other:?}"),
        }
    }
}
