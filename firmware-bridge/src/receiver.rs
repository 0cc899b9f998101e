//! A reference receiver that plays the firmware end of the bridge.
//!
//! It binds a UDP address, drives a simulated 3-axis set within its own
//! limits (speed, acceleration, a workspace box), and answers every
//! accepted message with a [`Status`]. Its safety behaviour is the one
//! real firmware should have:
//!
//! - **Watchdog.** While running, if no valid set-point or heartbeat
//!   arrives for [`ReceiverConfig::watchdog`], the set-point velocity
//!   becomes zero at once (state [`ReceiverState::StoppedByWatchdog`]) and
//!   the axes decelerate at [`AxisLimits::stop_decel`]. A later valid
//!   set-point resumes motion.
//! - **Stop.** An explicit stop does the same (state
//!   [`ReceiverState::StoppedByCommand`]). A stop from another allow-listed
//!   session is obeyed too.
//! - **Refusals.** Anything [`Message::decode`] or [`Acceptor`] refuses
//!   is counted and otherwise ignored (no reply, so a flood of garbage
//!   is not amplified).
//!
//! [`Receiver`] is the state machine without a thread (feed it datagrams
//! and time); [`ReceiverHandle::spawn`] runs one on a thread with a
//! shutdown, as tests, the HIL rig and `tactile bridge-receiver` use it.

use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;
use std::vec::Vec;

use crate::accept::{Acceptor, Reject};
use crate::clock::monotonic_ns;
use crate::link::{LinkConfig, LinkError, UdpLink};
use crate::wire::{
    Body, DecodeError, Header, MAX_MESSAGE_LEN, Message, ReceiverState, SetPoint, SetPointKind,
    Status,
};

/// The simulated axes' limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    /// Largest speed (vector norm), m/s.
    pub max_speed: f64,
    /// Largest acceleration while following set-points, m/s².
    pub max_accel: f64,
    /// Deceleration when stopping (watchdog or command), m/s².
    pub stop_decel: f64,
    /// Lower corner of the reachable box, base frame, m.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
    /// Time constant of position tracking for delta-pose set-points, s.
    pub track_tau_s: f64,
}

impl Default for AxisLimits {
    /// 0.5 m/s, 5 m/s², stopping at 20 m/s², a 1 m cube around the origin,
    /// 20 ms tracking.
    fn default() -> Self {
        AxisLimits {
            max_speed: 0.5,
            max_accel: 5.0,
            stop_decel: 20.0,
            min: [-0.5; 3],
            max: [0.5; 3],
            track_tau_s: 0.02,
        }
    }
}

/// How the receiver runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceiverConfig {
    /// Where to listen (port 0: an ephemeral port).
    pub listen: SocketAddr,
    /// Peers it reads (port 0: any port of that IP). Default: any port of
    /// the listening IP (of 127.0.0.1 or ::1 when listening on every address).
    pub allow: Vec<SocketAddr>,
    /// Watchdog period.
    pub watchdog: Duration,
    /// Set-points and heartbeats held up longer than this are refused.
    pub max_age: Duration,
    /// The axes.
    pub limits: AxisLimits,
    /// Where the tool starts, m.
    pub start: [f64; 3],
    /// Longest wait for a datagram before the axes are stepped, and so the
    /// watchdog's resolution.
    pub tick: Duration,
    /// How many applied set-points to keep for inspection (0: none).
    pub record: usize,
}

impl ReceiverConfig {
    /// Defaults on `listen`: 50 ms watchdog, 25 ms max age, 1 ms tick,
    /// [`AxisLimits::default`], start at the origin, no record.
    pub fn new(listen: SocketAddr) -> Self {
        let ip = match listen.ip() {
            IpAddr::V4(ip) if ip.is_unspecified() => IpAddr::V4(std::net::Ipv4Addr::LOCALHOST),
            IpAddr::V6(ip) if ip.is_unspecified() => IpAddr::V6(std::net::Ipv6Addr::LOCALHOST),
            ip => ip,
        };
        ReceiverConfig {
            listen,
            allow: std::vec![SocketAddr::new(ip, 0)],
            watchdog: Duration::from_millis(50),
            max_age: Duration::from_millis(25),
            limits: AxisLimits::default(),
            start: [0.0; 3],
            tick: Duration::from_millis(1),
            record: 0,
        }
    }
}

/// A set-point the receiver acted on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// Its header (session, sequence, sender's timestamp).
    pub header: Header,
    /// What it said.
    pub set_point: SetPoint,
    /// When it was applied, receiver clock ([`monotonic_ns`]), ns.
    pub applied_ns: u64,
    /// Its age as the acceptor estimated it, ns.
    pub estimated_age_ns: u64,
}

/// What the receiver has seen and done.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReceiverCounters {
    /// Datagrams from allowed peers.
    pub received: u64,
    /// Set-points applied.
    pub applied: u64,
    /// Heartbeats accepted.
    pub heartbeats: u64,
    /// Stops obeyed.
    pub stops: u64,
    /// Refused: bad CRC.
    pub rejected_crc: u64,
    /// Refused: any other decode error (magic, version, type, length,
    /// fields, non-finite numbers).
    pub rejected_format: u64,
    /// Refused: sequence not after the last (duplicates, reordering).
    pub rejected_sequence: u64,
    /// Refused: older than the maximum age.
    pub rejected_age: u64,
    /// Refused: another session while moving.
    pub rejected_session: u64,
    /// Refused: a message only a receiver sends (a status).
    pub rejected_direction: u64,
    /// Datagrams from peers not on the allow-list.
    pub foreign: u64,
    /// Times the watchdog stopped the axes.
    pub watchdog_trips: u64,
    /// Statuses sent.
    pub statuses: u64,
    /// Socket errors (the loop carries on).
    pub io_errors: u64,
}

impl ReceiverCounters {
    /// Every refusal, all reasons.
    pub fn rejected(&self) -> u64 {
        self.rejected_crc
            + self.rejected_format
            + self.rejected_sequence
            + self.rejected_age
            + self.rejected_session
            + self.rejected_direction
    }
}

/// The receiver's state at one moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Motion state.
    pub state: ReceiverState,
    /// Tool position, m.
    pub position: [f64; 3],
    /// Tool velocity, m/s.
    pub velocity: [f64; 3],
    /// The last applied set-point's sequence.
    pub applied_sequence: u64,
    /// Arrival of the last valid set-point or heartbeat, ns (0: none).
    pub last_valid_ns: u64,
    /// When the watchdog last stopped the axes, ns (0: never).
    pub watchdog_tripped_ns: u64,
    /// When the axes last came to rest after a stop, ns (0: never).
    pub came_to_rest_ns: u64,
    /// Counters.
    pub counters: ReceiverCounters,
    /// The clock reading of this snapshot, ns.
    pub now_ns: u64,
}

/// The receiver's state machine and simulated axes, without I/O.
#[derive(Debug, Clone)]
pub struct Receiver {
    config: ReceiverConfig,
    acceptor: Acceptor,
    state: ReceiverState,
    position: [f64; 3],
    velocity: [f64; 3],
    /// Velocity set-point, or the position target of delta-pose set-points.
    mode: Option<(SetPointKind, [f64; 3])>,
    applied_sequence: u64,
    last_valid_ns: u64,
    last_step_ns: Option<u64>,
    watchdog_tripped_ns: u64,
    came_to_rest_ns: u64,
    session: u32,
    status_sequence: u64,
    counters: ReceiverCounters,
}

/// What handling one datagram asks of the caller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// The message was acted on: reply with a status.
    Accepted,
    /// Refused; say nothing.
    Refused,
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

impl Receiver {
    /// A receiver at rest at `config.start`, state [`ReceiverState::Idle`].
    pub fn new(config: ReceiverConfig) -> Self {
        let start = std::array::from_fn(|i| {
            config.start[i].clamp(config.limits.min[i], config.limits.max[i])
        });
        Receiver {
            acceptor: Acceptor::new(config.max_age.as_nanos() as u64),
            state: ReceiverState::Idle,
            position: start,
            velocity: [0.0; 3],
            mode: None,
            applied_sequence: 0,
            last_valid_ns: 0,
            last_step_ns: None,
            watchdog_tripped_ns: 0,
            came_to_rest_ns: 0,
            session: session_id(),
            status_sequence: 0,
            counters: ReceiverCounters::default(),
            config,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ReceiverConfig {
        &self.config
    }

    /// Motion state.
    pub fn state(&self) -> ReceiverState {
        self.state
    }

    /// Counters.
    pub fn counters(&self) -> &ReceiverCounters {
        &self.counters
    }

    /// The state now (`now_ns` on the receiver's clock).
    pub fn snapshot(&self, now_ns: u64) -> Snapshot {
        Snapshot {
            state: self.state,
            position: self.position,
            velocity: self.velocity,
            applied_sequence: self.applied_sequence,
            last_valid_ns: self.last_valid_ns,
            watchdog_tripped_ns: self.watchdog_tripped_ns,
            came_to_rest_ns: self.came_to_rest_ns,
            counters: self.counters,
            now_ns,
        }
    }

    fn stop(&mut self, state: ReceiverState) {
        self.state = state;
        self.mode = None;
        self.came_to_rest_ns = 0;
    }

    /// Handles one datagram that arrived at `now_ns`. `applied` gets the
    /// set-point if one was applied.
    pub fn handle(&mut self, bytes: &[u8], now_ns: u64, applied: &mut Option<Applied>) -> Outcome {
        *applied = None;
        self.counters.received += 1;
        let message = match Message::decode(bytes) {
            Ok(m) => m,
            Err(DecodeError::BadCrc { .. }) => {
                self.counters.rejected_crc += 1;
                return Outcome::Refused;
            }
            Err(_) => {
                self.counters.rejected_format += 1;
                return Outcome::Refused;
            }
        };
        let moving = self.state == ReceiverState::Running;
        let h = message.header;
        if let Body::Stop(_) = message.body {
            if self.acceptor.session() != Some(h.session) {
                // Another session's stop: obeyed, it does not take over.
                self.counters.stops += 1;
                self.stop(ReceiverState::StoppedByCommand);
                return Outcome::Accepted;
            }
        }
        if let Body::Status(_) = message.body {
            self.counters.rejected_direction += 1;
            return Outcome::Refused;
        }
        let check_age = !matches!(message.body, Body::Stop(_));
        let age = match self.acceptor.accept(&h, now_ns, moving, check_age) {
            Ok(age) => age,
            Err(r) => {
                match r {
                    Reject::Sequence { .. } => self.counters.rejected_sequence += 1,
                    Reject::TooOld { .. } => self.counters.rejected_age += 1,
                    Reject::Session { .. } => self.counters.rejected_session += 1,
                }
                return Outcome::Refused;
            }
        };
        match message.body {
            Body::SetPoint(sp) => {
                self.mode = Some(match (sp.kind, self.mode) {
                    (SetPointKind::Velocity, _) => {
                        let mut v = sp.value;
                        let n = norm(&v);
                        if n > self.config.limits.max_speed {
                            v.iter_mut()
                                .for_each(|x| *x *= self.config.limits.max_speed / n);
                        }
                        (SetPointKind::Velocity, v)
                    }
                    (SetPointKind::DeltaPose, Some((SetPointKind::DeltaPose, target))) => {
                        (SetPointKind::DeltaPose, self.clamp(add(&target, &sp.value)))
                    }
                    (SetPointKind::DeltaPose, _) => (
                        SetPointKind::DeltaPose,
                        self.clamp(add(&self.position, &sp.value)),
                    ),
                });
                self.state = ReceiverState::Running;
                self.applied_sequence = h.sequence;
                self.last_valid_ns = now_ns;
                self.counters.applied += 1;
                *applied = Some(Applied {
                    header: h,
                    set_point: sp,
                    applied_ns: now_ns,
                    estimated_age_ns: age,
                });
            }
            Body::Heartbeat => {
                self.last_valid_ns = now_ns;
                self.counters.heartbeats += 1;
            }
            Body::Stop(_) => {
                self.counters.stops += 1;
                self.stop(ReceiverState::StoppedByCommand);
            }
            // Refused above: only receivers send statuses.
            Body::Status(_) => {}
        }
        Outcome::Accepted
    }

    fn clamp(&self, p: [f64; 3]) -> [f64; 3] {
        let l = &self.config.limits;
        std::array::from_fn(|i| p[i].clamp(l.min[i], l.max[i]))
    }

    /// How long to wait at `now_ns` before the next [`Receiver::step`]: a
    /// tick, or less if the watchdog's deadline comes first.
    pub fn next_wake(&self, now_ns: u64) -> Duration {
        let tick = self.config.tick;
        if self.state != ReceiverState::Running {
            return tick;
        }
        let deadline = self.last_valid_ns + self.config.watchdog.as_nanos() as u64 + 1;
        tick.min(Duration::from_nanos(deadline.saturating_sub(now_ns)))
    }

    /// Advances the axes to `now_ns` and runs the watchdog. Returns `true`
    /// when the watchdog tripped now (the caller tells the host).
    pub fn step(&mut self, now_ns: u64) -> bool {
        let last = self.last_step_ns.replace(now_ns).unwrap_or(now_ns);
        let mut tripped = false;
        if self.state == ReceiverState::Running
            && now_ns.saturating_sub(self.last_valid_ns) > self.config.watchdog.as_nanos() as u64
        {
            self.stop(ReceiverState::StoppedByWatchdog);
            self.watchdog_tripped_ns = now_ns;
            self.counters.watchdog_trips += 1;
            tripped = true;
        }
        // A descheduled thread must not teleport the axes.
        let dt = (now_ns.saturating_sub(last) as f64 * 1e-9).min(0.05);
        if dt <= 0.0 {
            return tripped;
        }
        let l = self.config.limits;
        let (desired, accel) = match self.mode {
            Some((SetPointKind::Velocity, v)) => (v, l.max_accel),
            Some((SetPointKind::DeltaPose, target)) => {
                let tau = l.track_tau_s.max(dt);
                let mut v: [f64; 3] = std::array::from_fn(|i| (target[i] - self.position[i]) / tau);
                let n = norm(&v);
                if n > l.max_speed {
                    v.iter_mut().for_each(|x| *x *= l.max_speed / n);
                }
                (v, l.max_accel)
            }
            None => ([0.0; 3], l.stop_decel),
        };
        let mut dv: [f64; 3] = std::array::from_fn(|i| desired[i] - self.velocity[i]);
        let n = norm(&dv);
        if n > accel * dt {
            dv.iter_mut().for_each(|x| *x *= accel * dt / n);
        }
        for (i, dvi) in dv.iter().enumerate() {
            self.velocity[i] += dvi;
            let p = self.position[i] + self.velocity[i] * dt;
            if p < l.min[i] || p > l.max[i] {
                self.velocity[i] = 0.0;
            }
            self.position[i] = p.clamp(l.min[i], l.max[i]);
        }
        if self.mode.is_none() && self.velocity != [0.0; 3] && norm(&self.velocity) < 1e-9 {
            self.velocity = [0.0; 3];
        }
        if self.mode.is_none() && self.velocity == [0.0; 3] && self.came_to_rest_ns == 0 {
            self.came_to_rest_ns = now_ns;
        }
        tripped
    }

    /// Writes a status of the receiver at `now_ns` into `out`; returns its length.
    pub fn status(&mut self, now_ns: u64, out: &mut [u8; MAX_MESSAGE_LEN]) -> usize {
        self.status_sequence += 1;
        let m = Message::new(
            Header {
                session: self.session,
                sequence: self.status_sequence,
                timestamp_ns: now_ns,
            },
            Body::Status(Status {
                applied_sequence: self.applied_sequence,
                state: self.state,
                watchdog_us: u32::try_from(self.config.watchdog.as_micros()).unwrap_or(u32::MAX),
                rejected: u32::try_from(self.counters.rejected()).unwrap_or(u32::MAX),
                position: self.position,
                velocity: self.velocity,
            }),
        );
        // Cannot fail: the buffer is the largest message and the axes'
        // numbers are finite (clamped into a finite box).
        m.encode(out).unwrap_or(0)
    }
}

fn add(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| a[i] + b[i])
}

/// A session number for this process: clock and process id mixed.
pub fn session_id() -> u32 {
    let t = monotonic_ns();
    let mixed = t ^ (u64::from(std::process::id()) << 32) ^ (t >> 29);
    (mixed as u32) | 1
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    match m.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    }
}

#[derive(Debug)]
struct Shared {
    snapshot: Snapshot,
    applied: Vec<Applied>,
}

/// A [`Receiver`] running on its own thread.
#[derive(Debug)]
pub struct ReceiverHandle {
    addr: SocketAddr,
    shared: Arc<Mutex<Shared>>,
    shutdown: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl ReceiverHandle {
    /// Binds `config.listen` and starts the receiver's thread.
    ///
    /// Errors: the socket cannot be made or bound.
    pub fn spawn(config: ReceiverConfig) -> Result<Self, LinkError> {
        let mut link = UdpLink::bind(&LinkConfig::new(config.listen, config.allow.clone()))?;
        let addr = link.local_addr();
        let record = config.record;
        let mut receiver = Receiver::new(config);
        let shared = Arc::new(Mutex::new(Shared {
            snapshot: receiver.snapshot(monotonic_ns()),
            applied: Vec::with_capacity(record.min(1 << 20)),
        }));
        let shutdown = Arc::new(AtomicBool::new(false));
        let (s, stop) = (shared.clone(), shutdown.clone());
        let thread = std::thread::Builder::new()
            .name("bridge-receiver".into())
            .spawn(move || {
                let mut buf = [0u8; MAX_MESSAGE_LEN + 1];
                let mut out = [0u8; MAX_MESSAGE_LEN];
                let mut peer: Option<SocketAddr> = None;
                let mut applied = None;
                while !stop.load(Ordering::Relaxed) {
                    // Wake for a datagram, the next tick, or the watchdog's
                    // deadline, whichever is first.
                    let wait = receiver.next_wake(monotonic_ns());
                    link.wait_readable(wait);
                    let mut reply = None;
                    loop {
                        match link.recv(&mut buf) {
                            Ok(Some((n, from))) => {
                                let now = monotonic_ns();
                                receiver.step(now);
                                if receiver.handle(&buf[..n], now, &mut applied)
                                    == Outcome::Accepted
                                {
                                    peer = Some(from);
                                    reply = Some(from);
                                }
                                if let Some(a) = applied.take() {
                                    let mut sh = lock(&s);
                                    if sh.applied.len() < record {
                                        sh.applied.push(a);
                                    }
                                }
                                // Answer each accepted message at once.
                                if let Some(to) = reply.take() {
                                    let n = receiver.status(now, &mut out);
                                    if matches!(link.send_to(&out[..n], to), Ok(true)) {
                                        receiver.counters.statuses += 1;
                                    }
                                }
                            }
                            Ok(None) => break,
                            Err(_) => {
                                receiver.counters.io_errors += 1;
                                std::thread::sleep(receiver.config.tick);
                                break;
                            }
                        }
                    }
                    let now = monotonic_ns();
                    if receiver.step(now) {
                        reply = peer;
                    }
                    if let Some(to) = reply {
                        let n = receiver.status(now, &mut out);
                        if matches!(link.send_to(&out[..n], to), Ok(true)) {
                            receiver.counters.statuses += 1;
                        }
                    }
                    receiver.counters.foreign = link.counters().foreign;
                    lock(&s).snapshot = receiver.snapshot(now);
                }
            })
            .map_err(|source| LinkError::Io {
                op: "start a thread for",
                addr,
                source,
            })?;
        Ok(ReceiverHandle {
            addr,
            shared,
            shutdown,
            thread: Some(thread),
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        lock(&self.shared)
    }

    /// Its state now (as of its last loop, at most one tick ago).
    pub fn snapshot(&self) -> Snapshot {
        self.lock().snapshot
    }

    /// Every set-point applied so far (up to [`ReceiverConfig::record`]).
    pub fn applied(&self) -> Vec<Applied> {
        self.lock().applied.clone()
    }

    /// Stops the thread and returns the final state.
    pub fn shutdown(mut self) -> Snapshot {
        self.stop_thread();
        self.snapshot()
    }

    fn stop_thread(&mut self) {
        self.shutdown.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for ReceiverHandle {
    fn drop(&mut self) {
        self.stop_thread();
    }
}

/// The state machine on an injected clock: exact times, no sockets, no
/// scheduler (the loopback tests run it on a thread in real time).
#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn receiver() -> Receiver {
        Receiver::new(ReceiverConfig::new(SocketAddr::from(([127, 0, 0, 1], 0))))
    }

    /// A velocity set-point from session 7, sent at `sent_ns` on the host's
    /// clock, handled at `now_ns`.
    fn velocity(
        rx: &mut Receiver,
        sequence: u64,
        sent_ns: u64,
        now_ns: u64,
        v: [f64; 3],
    ) -> Outcome {
        let m = Message::new(
            Header {
                session: 7,
                sequence,
                timestamp_ns: sent_ns,
            },
            Body::SetPoint(SetPoint {
                kind: SetPointKind::Velocity,
                value: v,
            }),
        );
        let mut bytes = [0u8; MAX_MESSAGE_LEN];
        let n = m.encode(&mut bytes).unwrap();
        let mut applied = None;
        rx.handle(&bytes[..n], now_ns, &mut applied)
    }

    #[test]
    fn the_watchdog_trips_one_nanosecond_after_its_period_and_never_before() {
        let mut rx = receiver();
        let t0 = 1_000 * MS;
        assert_eq!(
            velocity(&mut rx, 1, 5, t0, [0.05, 0.0, 0.0]),
            Outcome::Accepted
        );
        for k in 1..=50 {
            assert!(!rx.step(t0 + k * MS), "tripped {k} ms after the set-point");
        }
        // The wake-up is timed to the deadline, not the next 1 ms tick.
        assert_eq!(
            rx.next_wake(t0 + 50 * MS - 300_000),
            Duration::from_nanos(300_001)
        );
        assert_eq!(rx.state(), ReceiverState::Running);
        assert!(rx.step(t0 + 50 * MS + 1));
        let snap = rx.snapshot(t0 + 50 * MS + 1);
        assert_eq!(snap.state, ReceiverState::StoppedByWatchdog);
        assert_eq!(snap.watchdog_tripped_ns, t0 + 50 * MS + 1);
        assert_eq!(snap.counters.watchdog_trips, 1);
        // 0.05 m/s at 20 m/s² is 2.5 ms of braking: at rest on the third tick.
        for k in 1..=3 {
            rx.step(t0 + (50 + k) * MS + 1);
        }
        let snap = rx.snapshot(0);
        assert_eq!(snap.velocity, [0.0; 3]);
        assert_eq!(snap.came_to_rest_ns, t0 + 53 * MS + 1);
        // Not tripped twice; a fresh set-point resumes.
        assert!(!rx.step(t0 + 200 * MS));
        assert_eq!(
            velocity(&mut rx, 2, 5 + 200 * MS, t0 + 200 * MS, [0.05, 0.0, 0.0]),
            Outcome::Accepted
        );
        assert_eq!(rx.state(), ReceiverState::Running);
    }

    #[test]
    fn the_axes_follow_at_their_acceleration_limit_and_a_stall_does_not_teleport_them() {
        let mut rx = receiver();
        velocity(&mut rx, 1, 0, 0, [0.1, 0.0, 0.0]);
        rx.step(0);
        // 5 m/s²: 0.1 m/s is reached after 20 ms, in 1 ms steps.
        for k in 1..=10 {
            rx.step(k * MS);
        }
        assert!((rx.snapshot(0).velocity[0] - 0.05).abs() < 1e-12);
        for k in 11..=30 {
            velocity(&mut rx, 1 + k, k * MS, k * MS, [0.1, 0.0, 0.0]);
            rx.step(k * MS);
        }
        assert!((rx.snapshot(0).velocity[0] - 0.1).abs() < 1e-12);
        // A receiver thread descheduled for a second integrates 50 ms of
        // it, not the second (and then the watchdog stops the axes)...
        let x = rx.snapshot(0).position[0];
        assert!(rx.step(1030 * MS));
        let moved = rx.snapshot(0).position[0] - x;
        assert!((0.0..=0.1 * 0.05).contains(&moved), "moved {moved} m");
        // ...and, with a watchdog longer than the stall, exactly 50 ms of it.
        let mut config = rx.config().clone();
        config.watchdog = Duration::from_secs(2);
        let mut rx = Receiver::new(config);
        velocity(&mut rx, 1, 0, 0, [0.1, 0.0, 0.0]);
        for k in 0..=30 {
            rx.step(k * MS);
        }
        let x = rx.snapshot(0).position[0];
        assert!(!rx.step(1030 * MS));
        let moved = rx.snapshot(0).position[0] - x;
        assert!((moved - 0.1 * 0.05).abs() < 1e-12, "moved {moved} m");
    }

    #[test]
    fn set_points_older_than_the_max_age_are_refused_on_the_receivers_clock() {
        let mut rx = receiver();
        // The host's clock is 3 s behind: ages are offsets' changes.
        let skew = 3_000 * MS;
        assert_eq!(
            velocity(&mut rx, 1, 0, skew, [0.05, 0.0, 0.0]),
            Outcome::Accepted
        );
        // Sent 10 ms later, arriving 24 ms after sending: inside 25 ms.
        assert_eq!(
            velocity(&mut rx, 2, 10 * MS, skew + 34 * MS, [0.05, 0.0, 0.0]),
            Outcome::Accepted
        );
        // Arriving 26 ms after sending (less 0.4 us of drift allowance): refused.
        assert_eq!(
            velocity(&mut rx, 3, 20 * MS, skew + 46 * MS + 500, [0.05, 0.0, 0.0]),
            Outcome::Refused
        );
        assert_eq!(rx.counters().rejected_age, 1);
        assert_eq!(rx.snapshot(0).applied_sequence, 2);
    }
}
