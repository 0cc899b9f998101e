//! A reference receiver that plays the firmware end of the bridge.
//!
//! It binds a UDP address, drives a simulated 3-axis set within its own
//! limits (speed, acceleration, a workspace box), and answers every
//! accepted message with a [`Status`]. Its safety behaviour is the one
//! real firmware should have:
//!
//! - **Authentication.** Only a host holding the robot's pre-shared key
//!   can start a session (hello → challenge with both ends' nonces →
//!   the first message sealed with the session's key), and every message
//!   of the session is sealed with keys no other session shares. A
//!   datagram whose tag does not verify changes nothing: not the
//!   sequence, not the clock offset, not the session.
//! - **Set-point lifetime.** A velocity set-point is followed for at most
//!   [`ReceiverConfig::set_point_lifetime`] (never longer than the
//!   watchdog); then the axes stop (state
//!   [`ReceiverState::SetPointExpired`]), whatever heartbeats arrive.
//! - **Watchdog.** While running, if no valid message arrives for
//!   [`ReceiverConfig::watchdog`], the set-point becomes zero at once
//!   (state [`ReceiverState::StoppedByWatchdog`]) and the axes decelerate
//!   at [`AxisLimits::stop_decel`]. A later valid set-point resumes motion.
//! - **Stop.** An explicit stop does the same (state
//!   [`ReceiverState::StoppedByCommand`]); a stop sealed with the
//!   handshake key (any holder of the key, no session needed) is obeyed
//!   too.
//! - **Refusals.** Anything the codec or the [`Acceptor`] refuses is
//!   counted and otherwise ignored (no reply, so a flood of garbage is not
//!   amplified), and the thread reads a bounded number of datagrams per
//!   wake-up ([`ReceiverConfig::max_datagrams_per_wake`]), so no flood
//!   keeps the watchdog from running.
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

use rand::Rng;
use rand_chacha::ChaCha20Rng;

use crate::accept::{Acceptor, Reject};
use crate::clock::monotonic_ns;
use crate::link::{LinkConfig, LinkError, UdpLink};
use crate::session::{Accepted, Refusal, Responder};
use crate::wire::{
    Body, DecodeError, Header, MAX_MESSAGE_LEN, Psk, ReceiverState, SetPoint, SetPointKind, Status,
};

/// The simulated axes' limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    /// Largest speed (vector norm), m/s.
    pub max_speed: f64,
    /// Largest acceleration while following set-points, m/s².
    pub max_accel: f64,
    /// Deceleration when stopping (watchdog, expiry or command), m/s².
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
    /// Addresses are spoofable: this only sheds traffic cheaply, the key
    /// is what protects the robot.
    pub allow: Vec<SocketAddr>,
    /// The robot's pre-shared key.
    pub key: Psk,
    /// Watchdog period.
    pub watchdog: Duration,
    /// How long a velocity set-point is followed without a newer one
    /// (capped at the watchdog period).
    pub set_point_lifetime: Duration,
    /// Set-points and heartbeats held up longer than this are refused.
    pub max_age: Duration,
    /// How long a challenge stays open for the host's first message.
    pub handshake_timeout: Duration,
    /// The axes.
    pub limits: AxisLimits,
    /// Where the tool starts, m.
    pub start: [f64; 3],
    /// Longest wait for a datagram before the axes are stepped, and so the
    /// watchdog's resolution.
    pub tick: Duration,
    /// Datagrams read per wake-up at most, before the axes and the
    /// watchdog are stepped again (bounds the work a flood can cause).
    pub max_datagrams_per_wake: usize,
    /// How many applied set-points to keep for inspection (0: none).
    pub record: usize,
}

impl ReceiverConfig {
    /// Defaults on `listen` with `key`: 50 ms watchdog and set-point
    /// lifetime, 25 ms max age, 1 s handshake timeout, 1 ms tick, 32
    /// datagrams per wake-up, [`AxisLimits::default`], start at the origin,
    /// no record.
    pub fn new(listen: SocketAddr, key: Psk) -> Self {
        let ip = match listen.ip() {
            IpAddr::V4(ip) if ip.is_unspecified() => IpAddr::V4(std::net::Ipv4Addr::LOCALHOST),
            IpAddr::V6(ip) if ip.is_unspecified() => IpAddr::V6(std::net::Ipv6Addr::LOCALHOST),
            ip => ip,
        };
        ReceiverConfig {
            listen,
            allow: std::vec![SocketAddr::new(ip, 0)],
            key,
            watchdog: Duration::from_millis(50),
            set_point_lifetime: Duration::from_millis(50),
            max_age: Duration::from_millis(25),
            handshake_timeout: Duration::from_secs(1),
            limits: AxisLimits::default(),
            start: [0.0; 3],
            tick: Duration::from_millis(1),
            max_datagrams_per_wake: 32,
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
    /// Hellos answered with a challenge.
    pub challenges: u64,
    /// Sessions begun (handshakes completed).
    pub sessions: u64,
    /// Refused: the tag did not verify (forged, corrupted, another key).
    pub rejected_tag: u64,
    /// Refused: any other decode error (magic, version, type, length,
    /// session rule, fields, non-finite numbers).
    pub rejected_format: u64,
    /// Refused: sequence not after the last (duplicates, replays, reordering).
    pub rejected_sequence: u64,
    /// Refused: older than the maximum age.
    pub rejected_age: u64,
    /// Refused: a session that is neither the current one nor the open
    /// challenge's (an old session's datagrams), or a new session while
    /// the current one moves the robot.
    pub rejected_session: u64,
    /// Refused: a message only a receiver sends (status, challenge).
    pub rejected_direction: u64,
    /// Datagrams from peers not on the allow-list.
    pub foreign: u64,
    /// Times the watchdog stopped the axes.
    pub watchdog_trips: u64,
    /// Times a velocity set-point expired and the axes stopped.
    pub expiries: u64,
    /// Statuses sent.
    pub statuses: u64,
    /// Socket errors (the loop carries on).
    pub io_errors: u64,
}

impl ReceiverCounters {
    /// Every refusal, all reasons.
    pub fn rejected(&self) -> u64 {
        self.rejected_tag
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
    /// The session being followed.
    pub session: Option<u32>,
    /// The last applied set-point's sequence.
    pub applied_sequence: u64,
    /// Arrival of the last valid message of the session, ns (0: none).
    pub last_valid_ns: u64,
    /// When the watchdog last stopped the axes, ns (0: never).
    pub watchdog_tripped_ns: u64,
    /// When a velocity set-point last expired, ns (0: never).
    pub expired_ns: u64,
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
    rng: ChaCha20Rng,
    responder: Responder,
    state: ReceiverState,
    position: [f64; 3],
    velocity: [f64; 3],
    /// Velocity set-point, or the position target of delta-pose set-points.
    mode: Option<(SetPointKind, [f64; 3])>,
    applied_sequence: u64,
    last_valid_ns: u64,
    /// Arrival of the velocity set-point being followed.
    set_point_ns: u64,
    last_step_ns: Option<u64>,
    watchdog_tripped_ns: u64,
    expired_ns: u64,
    came_to_rest_ns: u64,
    counters: ReceiverCounters,
}

/// What handling one datagram asks of the caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// A message of the session was acted on: answer the sender with a
    /// status ([`Receiver::status`]).
    Accepted,
    /// A hello: answer the sender with the challenge
    /// ([`Receiver::challenge`]).
    Challenged,
    /// A stop from outside the session was obeyed: tell the session's host
    /// (a status to it), not the sender.
    StoppedFromOutside,
    /// Refused; say nothing.
    Refused,
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

fn micros_u32(d: Duration) -> u32 {
    u32::try_from(d.as_micros()).unwrap_or(u32::MAX)
}

impl Receiver {
    /// A receiver at rest at `config.start`, state [`ReceiverState::Idle`],
    /// its nonces from a ChaCha20 generator seeded by the operating system.
    pub fn new(config: ReceiverConfig) -> Self {
        Self::with_rng(config, rand::make_rng())
    }

    /// The same with the nonces from `rng` (tests pin it to a seed).
    pub fn with_rng(mut config: ReceiverConfig, rng: ChaCha20Rng) -> Self {
        config.set_point_lifetime = config.set_point_lifetime.min(config.watchdog);
        let start = std::array::from_fn(|i| {
            config.start[i].clamp(config.limits.min[i], config.limits.max[i])
        });
        Receiver {
            rng,
            responder: Responder::new(
                config.key.clone(),
                nanos(config.max_age),
                nanos(config.handshake_timeout),
            ),
            state: ReceiverState::Idle,
            position: start,
            velocity: [0.0; 3],
            mode: None,
            applied_sequence: 0,
            last_valid_ns: 0,
            set_point_ns: 0,
            last_step_ns: None,
            watchdog_tripped_ns: 0,
            expired_ns: 0,
            came_to_rest_ns: 0,
            counters: ReceiverCounters::default(),
            config,
        }
    }

    /// The configuration (its set-point lifetime capped at the watchdog).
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

    /// The session, sequence and clock-offset state.
    pub fn acceptor(&self) -> &Acceptor {
        self.responder.acceptor()
    }

    /// The state now (`now_ns` on the receiver's clock).
    pub fn snapshot(&self, now_ns: u64) -> Snapshot {
        Snapshot {
            state: self.state,
            position: self.position,
            velocity: self.velocity,
            session: self.responder.session(),
            applied_sequence: self.applied_sequence,
            last_valid_ns: self.last_valid_ns,
            watchdog_tripped_ns: self.watchdog_tripped_ns,
            expired_ns: self.expired_ns,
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

    fn refuse(&mut self, refusal: Refusal) -> Outcome {
        let c = &mut self.counters;
        match refusal {
            Refusal::Decode(DecodeError::BadTag) => c.rejected_tag += 1,
            Refusal::Decode(_) => c.rejected_format += 1,
            Refusal::Direction(_) => c.rejected_direction += 1,
            Refusal::UnknownSession(_) | Refusal::Busy { .. } => c.rejected_session += 1,
            Refusal::Rejected(Reject::Sequence { .. }) => c.rejected_sequence += 1,
            Refusal::Rejected(Reject::TooOld { .. }) => c.rejected_age += 1,
            Refusal::Rejected(Reject::Session { .. }) => c.rejected_session += 1,
        }
        Outcome::Refused
    }

    /// Handles one datagram that arrived at `now_ns`. `applied` gets the
    /// set-point if one was applied.
    pub fn handle(&mut self, bytes: &[u8], now_ns: u64, applied: &mut Option<Applied>) -> Outcome {
        *applied = None;
        self.counters.received += 1;
        let moving = self.state == ReceiverState::Running;
        let rng = &mut self.rng;
        let accepted = match self
            .responder
            .receive(bytes, now_ns, moving, |r| rng.fill_bytes(r))
        {
            Ok(a) => a,
            Err(refusal) => return self.refuse(refusal),
        };
        let (message, age, began) = match accepted {
            Accepted::Hello => {
                self.counters.challenges += 1;
                return Outcome::Challenged;
            }
            Accepted::StopFromOutside => {
                self.counters.stops += 1;
                self.stop(ReceiverState::StoppedByCommand);
                return Outcome::StoppedFromOutside;
            }
            Accepted::Session {
                message,
                age_ns,
                began,
            } => (message, age_ns, began),
        };
        if began {
            self.applied_sequence = 0;
            self.counters.sessions += 1;
        }
        let h = message.header;
        self.last_valid_ns = now_ns;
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
                        self.set_point_ns = now_ns;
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
                self.counters.applied += 1;
                *applied = Some(Applied {
                    header: h,
                    set_point: sp,
                    applied_ns: now_ns,
                    estimated_age_ns: age,
                });
            }
            Body::Heartbeat => self.counters.heartbeats += 1,
            Body::Stop(_) => {
                self.counters.stops += 1;
                self.stop(ReceiverState::StoppedByCommand);
            }
            // The responder hands on only host-to-receiver session messages.
            Body::Hello(_) | Body::Status(_) | Body::Challenge(_) => {}
        }
        Outcome::Accepted
    }

    /// Writes the open challenge into `out`; returns its length (0: none
    /// open).
    pub fn challenge(&mut self, now_ns: u64, out: &mut [u8; MAX_MESSAGE_LEN]) -> usize {
        self.responder.challenge(
            now_ns,
            micros_u32(self.config.watchdog),
            micros_u32(self.config.set_point_lifetime),
            out,
        )
    }

    fn clamp(&self, p: [f64; 3]) -> [f64; 3] {
        let l = &self.config.limits;
        std::array::from_fn(|i| p[i].clamp(l.min[i], l.max[i]))
    }

    /// How long to wait at `now_ns` before the next [`Receiver::step`]: a
    /// tick, or less if the watchdog's or the set-point's deadline comes
    /// first.
    pub fn next_wake(&self, now_ns: u64) -> Duration {
        let tick = self.config.tick;
        if self.state != ReceiverState::Running {
            return tick;
        }
        let mut deadline = self.last_valid_ns + nanos(self.config.watchdog) + 1;
        if let Some((SetPointKind::Velocity, _)) = self.mode {
            deadline = deadline.min(self.set_point_ns + nanos(self.config.set_point_lifetime) + 1);
        }
        tick.min(Duration::from_nanos(deadline.saturating_sub(now_ns)))
    }

    /// Advances the axes to `now_ns`, runs the watchdog and the set-point
    /// lifetime. Returns `true` when either stopped the axes now (the
    /// caller tells the host).
    pub fn step(&mut self, now_ns: u64) -> bool {
        let last = self.last_step_ns.replace(now_ns).unwrap_or(now_ns);
        let mut stopped = false;
        if self.state == ReceiverState::Running
            && now_ns.saturating_sub(self.last_valid_ns) > nanos(self.config.watchdog)
        {
            self.stop(ReceiverState::StoppedByWatchdog);
            self.watchdog_tripped_ns = now_ns;
            self.counters.watchdog_trips += 1;
            stopped = true;
        }
        if self.state == ReceiverState::Running
            && matches!(self.mode, Some((SetPointKind::Velocity, _)))
            && now_ns.saturating_sub(self.set_point_ns) > nanos(self.config.set_point_lifetime)
        {
            self.stop(ReceiverState::SetPointExpired);
            self.expired_ns = now_ns;
            self.counters.expiries += 1;
            stopped = true;
        }
        self.responder.expire(now_ns);
        // A descheduled thread must not teleport the axes.
        let dt = (now_ns.saturating_sub(last) as f64 * 1e-9).min(0.05);
        if dt <= 0.0 {
            return stopped;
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
        stopped
    }

    /// Writes a status of the receiver at `now_ns`, sealed for the session's
    /// host, into `out`; returns its length (0: no session yet).
    pub fn status(&mut self, now_ns: u64, out: &mut [u8; MAX_MESSAGE_LEN]) -> usize {
        let status = Status {
            applied_sequence: self.applied_sequence,
            state: self.state,
            watchdog_us: micros_u32(self.config.watchdog),
            rejected: u32::try_from(self.counters.rejected()).unwrap_or(u32::MAX),
            position: self.position,
            velocity: self.velocity,
        };
        // The axes' numbers are finite (clamped into a finite box).
        self.responder.status(now_ns, status, out)
    }
}

fn add(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| a[i] + b[i])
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

/// The receiver's thread: its socket, the host to tell, reply buffers.
struct Serve {
    receiver: Receiver,
    link: UdpLink,
    /// The session's host: who gets statuses the host did not ask for.
    peer: Option<SocketAddr>,
    out: [u8; MAX_MESSAGE_LEN],
}

impl Serve {
    fn send(&mut self, n: usize, to: SocketAddr) -> bool {
        n > 0 && matches!(self.link.send_to(&self.out[..n], to), Ok(true))
    }

    fn send_status(&mut self, now: u64, to: Option<SocketAddr>) {
        if let Some(to) = to {
            let n = self.receiver.status(now, &mut self.out);
            if self.send(n, to) {
                self.receiver.counters.statuses += 1;
            }
        }
    }

    /// One wake-up: at most `max_datagrams_per_wake` datagrams, each
    /// answered at once, then a step of the axes and the watchdog.
    fn serve_once(&mut self, buf: &mut [u8], shared: &Mutex<Shared>, record: usize) -> u64 {
        let mut applied = None;
        for _ in 0..self.receiver.config.max_datagrams_per_wake.max(1) {
            let (n, from) = match self.link.recv(buf) {
                Ok(Some(d)) => d,
                Ok(None) => break,
                Err(_) => {
                    self.receiver.counters.io_errors += 1;
                    std::thread::sleep(self.receiver.config.tick);
                    break;
                }
            };
            let now = monotonic_ns();
            if self.receiver.step(now) {
                self.send_status(now, self.peer);
            }
            match self.receiver.handle(&buf[..n], now, &mut applied) {
                Outcome::Accepted => {
                    self.peer = Some(from);
                    self.send_status(now, Some(from));
                }
                Outcome::Challenged => {
                    let n = self.receiver.challenge(now, &mut self.out);
                    self.send(n, from);
                }
                Outcome::StoppedFromOutside => self.send_status(now, self.peer),
                Outcome::Refused => {}
            }
            if let Some(a) = applied.take() {
                let mut sh = lock(shared);
                if sh.applied.len() < record {
                    sh.applied.push(a);
                }
            }
        }
        let now = monotonic_ns();
        if self.receiver.step(now) {
            self.send_status(now, self.peer);
        }
        self.receiver.counters.foreign = self.link.counters().foreign;
        now
    }
}

impl ReceiverHandle {
    /// Binds `config.listen` and starts the receiver's thread.
    ///
    /// Errors: the socket cannot be made or bound.
    pub fn spawn(config: ReceiverConfig) -> Result<Self, LinkError> {
        let link = UdpLink::bind(&LinkConfig::new(config.listen, config.allow.clone()))?;
        let addr = link.local_addr();
        let record = config.record;
        let receiver = Receiver::new(config);
        let shared = Arc::new(Mutex::new(Shared {
            snapshot: receiver.snapshot(monotonic_ns()),
            applied: Vec::with_capacity(record.min(1 << 20)),
        }));
        let shutdown = Arc::new(AtomicBool::new(false));
        let (s, stop) = (shared.clone(), shutdown.clone());
        let mut serve = Serve {
            receiver,
            link,
            peer: None,
            out: [0; MAX_MESSAGE_LEN],
        };
        let thread = std::thread::Builder::new()
            .name("bridge-receiver".into())
            .spawn(move || {
                let mut buf = [0u8; MAX_MESSAGE_LEN + 1];
                while !stop.load(Ordering::Relaxed) {
                    // Wake for a datagram, the next tick, or the watchdog's
                    // or set-point's deadline, whichever is first.
                    let wait = serve.receiver.next_wake(monotonic_ns());
                    serve.link.wait_readable(wait);
                    let now = serve.serve_once(&mut buf, &s, record);
                    lock(&s).snapshot = serve.receiver.snapshot(now);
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
    use crate::wire::{Hello, KeyClass, Message, NO_SESSION, NONCE_LEN, SessionKeys, StopReason};
    use rand::SeedableRng;

    const MS: u64 = 1_000_000;
    const KEY: Psk = Psk::new([0x11; 32]);

    fn receiver() -> Receiver {
        let config = ReceiverConfig::new(SocketAddr::from(([127, 0, 0, 1], 0)), KEY);
        Receiver::with_rng(config, ChaCha20Rng::seed_from_u64(5))
    }

    /// A host's end done by hand: the handshake, then sealed messages.
    /// Every datagram it makes is kept in `sent` (what a wiretap sees).
    struct Host {
        key: Psk,
        session: u32,
        keys: Option<SessionKeys>,
        sequence: u64,
        sent: Vec<Vec<u8>>,
    }

    impl Host {
        fn new(key: Psk) -> Self {
            Host {
                key,
                session: NO_SESSION,
                keys: None,
                sequence: 0,
                sent: Vec::new(),
            }
        }

        fn seal(&mut self, body: Body, session: u32, sent_ns: u64) -> Vec<u8> {
            self.sequence += 1;
            let m = Message::new(
                Header {
                    session,
                    sequence: self.sequence,
                    timestamp_ns: sent_ns,
                },
                body,
            );
            let key = match m.key_class().unwrap() {
                KeyClass::Handshake => self.key.handshake_key(),
                _ => self.keys.as_ref().unwrap().host_to_receiver.clone(),
            };
            let mut out = [0u8; MAX_MESSAGE_LEN];
            let n = m.encode(&key, &mut out).unwrap();
            self.sent.push(out[..n].to_vec());
            out[..n].to_vec()
        }

        /// Hello, challenge, first heartbeat: the session is begun.
        fn connect(&mut self, rx: &mut Receiver, nonce: u8, now_ns: u64) -> Outcome {
            let hello = Body::Hello(Hello {
                host_nonce: [nonce; NONCE_LEN],
            });
            let bytes = self.seal(hello, NO_SESSION, now_ns);
            assert_eq!(rx.handle(&bytes, now_ns, &mut None), Outcome::Challenged);
            let mut out = [0u8; MAX_MESSAGE_LEN];
            let n = rx.challenge(now_ns, &mut out);
            let m = Message::decode(&out[..n], &self.key.handshake_key()).unwrap();
            let Body::Challenge(c) = m.body else {
                panic!("{m:?}")
            };
            assert_eq!(c.host_nonce, [nonce; NONCE_LEN]);
            self.session = m.header.session;
            self.keys = Some(
                self.key
                    .session_keys(&c.host_nonce, &c.receiver_nonce, self.session),
            );
            self.sequence = 0;
            let hb = self.seal(Body::Heartbeat, self.session, now_ns);
            rx.handle(&hb, now_ns, &mut None)
        }

        fn velocity(&mut self, v: [f64; 3], sent_ns: u64) -> Vec<u8> {
            let body = Body::SetPoint(SetPoint {
                kind: SetPointKind::Velocity,
                value: v,
            });
            self.seal(body, self.session, sent_ns)
        }

        fn heartbeat(&mut self, sent_ns: u64) -> Vec<u8> {
            self.seal(Body::Heartbeat, self.session, sent_ns)
        }
    }

    fn connected(t0: u64) -> (Receiver, Host) {
        let mut rx = receiver();
        let mut host = Host::new(KEY);
        assert_eq!(host.connect(&mut rx, 1, t0), Outcome::Accepted);
        (rx, host)
    }

    /// Everything but the counters and the clock reading.
    fn motion(s: Snapshot) -> (ReceiverState, [f64; 3], [f64; 3], Option<u32>, u64, u64) {
        (
            s.state,
            s.position,
            s.velocity,
            s.session,
            s.applied_sequence,
            s.last_valid_ns,
        )
    }

    #[test]
    fn the_watchdog_trips_one_nanosecond_after_its_period_and_never_before() {
        let t0 = 1_000 * MS;
        let (mut rx, mut host) = connected(t0);
        let sp = host.velocity([0.05, 0.0, 0.0], t0);
        assert_eq!(rx.handle(&sp, t0, &mut None), Outcome::Accepted);
        // Heartbeats keep the session alive past the set-point's lifetime
        // only with delta-pose set-points; a velocity one has the
        // watchdog's period here, so this is the watchdog tripping.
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
        let sp = host.velocity([0.05, 0.0, 0.0], t0 + 200 * MS);
        assert_eq!(rx.handle(&sp, t0 + 200 * MS, &mut None), Outcome::Accepted);
        assert_eq!(rx.state(), ReceiverState::Running);
    }

    #[test]
    fn heartbeats_alone_do_not_keep_a_velocity_set_point_alive() {
        // Version 1: a host whose control thread died while its heartbeat
        // thread lived kept the robot moving for ever.
        let t0 = 1_000 * MS;
        let (mut rx, mut host) = connected(t0);
        let sp = host.velocity([0.05, 0.0, 0.0], t0);
        assert_eq!(rx.handle(&sp, t0, &mut None), Outcome::Accepted);
        let mut stopped_at = None;
        for k in 1..=400u64 {
            let now = t0 + k * MS;
            if k % 5 == 0 {
                let hb = host.heartbeat(now);
                assert_eq!(rx.handle(&hb, now, &mut None), Outcome::Accepted);
            }
            if rx.step(now) && stopped_at.is_none() {
                stopped_at = Some(now);
            }
        }
        let snap = rx.snapshot(t0 + 400 * MS);
        // Stopped 50 ms (the lifetime, here the watchdog's) after the
        // set-point, on the first tick past it; the session lives on.
        assert_eq!(stopped_at, Some(t0 + 51 * MS));
        assert_eq!(snap.state, ReceiverState::SetPointExpired);
        assert_eq!(snap.expired_ns, t0 + 51 * MS);
        assert_eq!(snap.velocity, [0.0; 3]);
        assert_eq!(snap.counters.watchdog_trips, 0);
        assert_eq!(snap.counters.heartbeats, 1 + 80);
        assert!(snap.came_to_rest_ns <= t0 + 55 * MS, "{snap:?}");
        // The next set-point moves it again.
        let sp = host.velocity([0.05, 0.0, 0.0], t0 + 401 * MS);
        assert_eq!(rx.handle(&sp, t0 + 401 * MS, &mut None), Outcome::Accepted);
        assert_eq!(rx.state(), ReceiverState::Running);
    }

    #[test]
    fn a_shorter_lifetime_stops_sooner_and_the_wake_up_is_timed_to_it() {
        let mut config = ReceiverConfig::new(SocketAddr::from(([127, 0, 0, 1], 0)), KEY);
        config.set_point_lifetime = Duration::from_millis(20);
        let mut rx = Receiver::with_rng(config, ChaCha20Rng::seed_from_u64(1));
        let mut host = Host::new(KEY);
        assert_eq!(host.connect(&mut rx, 2, 0), Outcome::Accepted);
        let sp = host.velocity([0.05, 0.0, 0.0], 0);
        rx.handle(&sp, 0, &mut None);
        assert_eq!(rx.next_wake(20 * MS - 100), Duration::from_nanos(101));
        assert!(!rx.step(20 * MS));
        assert!(rx.step(20 * MS + 1));
        assert_eq!(rx.state(), ReceiverState::SetPointExpired);
    }

    #[test]
    fn a_captured_session_replayed_later_changes_nothing() {
        let t0 = 1_000 * MS;
        let (mut rx, mut host) = connected(t0);
        for k in 0..20u64 {
            let sp = host.velocity([0.05, 0.0, 0.0], t0 + k * MS);
            rx.handle(&sp, t0 + k * MS, &mut None);
            rx.step(t0 + k * MS);
        }
        let stop = host.seal(
            Body::Stop(StopReason::Requested),
            host.session,
            t0 + 20 * MS,
        );
        rx.handle(&stop, t0 + 20 * MS, &mut None);
        for k in 21..40 {
            rx.step(t0 + k * MS);
        }
        // What a wiretap holds: the hello, then the session's datagrams.
        let hello = host.sent[0].clone();
        let capture: Vec<Vec<u8>> = host.sent.iter().skip(1).cloned().collect();
        let replay = |rx: &mut Receiver, t1: u64| {
            let before = rx.snapshot(0);
            let acceptor = *rx.acceptor();
            // The hello opens a new challenge (new nonce, new session
            // number), which nothing else of the capture matches.
            assert_eq!(rx.handle(&hello, t1, &mut None), Outcome::Challenged);
            for (k, bytes) in capture.iter().enumerate() {
                let now = t1 + k as u64 * MS;
                let mut applied = None;
                assert_eq!(rx.handle(bytes, now, &mut applied), Outcome::Refused);
                assert_eq!(applied, None);
                rx.step(now);
            }
            let after = rx.snapshot(0);
            assert_eq!(motion(after), motion(before));
            assert_eq!(after.velocity, [0.0; 3]);
            assert_eq!(*rx.acceptor(), acceptor);
            assert_eq!(after.counters.applied, before.counters.applied);
            (before.counters, after.counters)
        };
        // Replayed into its own session, still current: by sequence.
        let (before, after) = replay(&mut rx, t0 + 100 * MS);
        assert_eq!(
            after.rejected_sequence,
            before.rejected_sequence + capture.len() as u64
        );
        // Replayed after another host's session (version 1 let the capture
        // take over as a new session and replay the motion): by session.
        let mut other = Host::new(KEY);
        assert_eq!(
            other.connect(&mut rx, 8, t0 + 2_000 * MS),
            Outcome::Accepted
        );
        let (before, after) = replay(&mut rx, t0 + 3_000 * MS);
        assert_eq!(
            after.rejected_session,
            before.rejected_session + capture.len() as u64
        );
    }

    #[test]
    fn forged_datagrams_move_no_state_sequence_offset_or_session() {
        let t0 = 1_000 * MS;
        let (mut rx, mut host) = connected(t0);
        let sp = host.velocity([0.05, 0.0, 0.0], t0);
        rx.handle(&sp, t0, &mut None);
        let before = rx.snapshot(0);
        let acceptor = *rx.acceptor();
        // An attacker sees the session number and sequences on the wire
        // but not the key: it seals with a key of its own.
        let mut attacker = Host::new(Psk::new([0x66; 32]));
        attacker.keys = Some(attacker.key.session_keys(&[0; 16], &[0; 16], host.session));
        attacker.session = host.session;
        let forged = [
            // Lock-out: the last sequence there is.
            {
                attacker.sequence = u64::MAX - 1;
                attacker.velocity([0.05, 0.0, 0.0], t0)
            },
            // Clock poisoning: a timestamp an hour ahead.
            {
                attacker.sequence = 10;
                attacker.velocity([0.0, 0.0, 0.0], t0 + 3_600_000 * MS)
            },
            // Motion.
            attacker.velocity([-0.5, 0.0, 0.0], t0 + MS),
            attacker.seal(Body::Stop(StopReason::Fault), NO_SESSION, t0),
            attacker.seal(
                Body::Hello(Hello {
                    host_nonce: [7; 16],
                }),
                NO_SESSION,
                t0,
            ),
        ];
        for bytes in &forged {
            assert_eq!(rx.handle(bytes, t0 + MS, &mut None), Outcome::Refused);
        }
        // The real host's sequence 1 bit flipped in its tag: refused too.
        let mut flipped = host.velocity([0.05, 0.0, 0.0], t0 + MS);
        let last = flipped.len() - 1;
        flipped[last] ^= 1;
        assert_eq!(rx.handle(&flipped, t0 + MS, &mut None), Outcome::Refused);
        assert_eq!(motion(rx.snapshot(0)), motion(before));
        assert_eq!(*rx.acceptor(), acceptor);
        assert_eq!(rx.counters().rejected_tag, forged.len() as u64 + 1);
        // The host carries on: accepted, and aged against its own clock.
        let mut applied = None;
        let sp = host.velocity([0.05, 0.0, 0.0], t0 + 2 * MS);
        assert_eq!(
            rx.handle(&sp, t0 + 2 * MS + 300_000, &mut applied),
            Outcome::Accepted
        );
        // 0.3 ms late, less 200 ppm of the 2.3 ms since the floor was set.
        assert_eq!(applied.unwrap().estimated_age_ns, 300_000 - 460);
    }

    #[test]
    fn a_new_host_takes_over_only_a_robot_at_rest() {
        let t0 = 1_000 * MS;
        let (mut rx, mut first) = connected(t0);
        let sp = first.velocity([0.05, 0.0, 0.0], t0);
        rx.handle(&sp, t0, &mut None);
        let mut second = Host::new(KEY);
        // Its handshake is answered, its first message refused while the
        // first host moves the robot.
        assert_eq!(second.connect(&mut rx, 9, t0 + MS), Outcome::Refused);
        assert_eq!(rx.snapshot(0).session, Some(first.session));
        // A stop is always obeyed, from the open challenge's session too.
        let stop = second.seal(
            Body::Stop(StopReason::Requested),
            second.session,
            t0 + 2 * MS,
        );
        assert_eq!(
            rx.handle(&stop, t0 + 2 * MS, &mut None),
            Outcome::StoppedFromOutside
        );
        assert_eq!(rx.state(), ReceiverState::StoppedByCommand);
        // At rest, the second host's session takes over; the first's
        // messages are refused from then on.
        let hb = second.heartbeat(t0 + 3 * MS);
        assert_eq!(rx.handle(&hb, t0 + 3 * MS, &mut None), Outcome::Accepted);
        assert_eq!(rx.snapshot(0).session, Some(second.session));
        let sp = first.velocity([0.05, 0.0, 0.0], t0 + 4 * MS);
        assert_eq!(rx.handle(&sp, t0 + 4 * MS, &mut None), Outcome::Refused);
        assert_eq!(rx.counters().sessions, 2);
    }

    #[test]
    fn reconnecting_with_the_same_key_starts_a_new_session() {
        // Version 1 reused the session of the configuration, so a host
        // reconnecting with it started again at sequence 1 and was refused.
        let t0 = 1_000 * MS;
        let (mut rx, mut host) = connected(t0);
        for k in 0..10 {
            let sp = host.velocity([0.01, 0.0, 0.0], t0 + k * MS);
            rx.handle(&sp, t0 + k * MS, &mut None);
        }
        let old = host.session;
        let mut again = Host::new(KEY);
        rx.step(t0 + 200 * MS);
        assert_eq!(rx.state(), ReceiverState::StoppedByWatchdog);
        assert_eq!(again.connect(&mut rx, 1, t0 + 200 * MS), Outcome::Accepted);
        assert_ne!(again.session, old);
        let sp = again.velocity([0.01, 0.0, 0.0], t0 + 201 * MS);
        assert_eq!(rx.handle(&sp, t0 + 201 * MS, &mut None), Outcome::Accepted);
        assert_eq!(rx.snapshot(0).applied_sequence, 2);
    }

    #[test]
    fn a_repeated_hello_gets_the_same_challenge_until_it_times_out() {
        let mut rx = receiver();
        let mut host = Host::new(KEY);
        let hello = host.seal(
            Body::Hello(Hello {
                host_nonce: [3; 16],
            }),
            NO_SESSION,
            0,
        );
        let challenge = |rx: &mut Receiver, now| {
            assert_eq!(rx.handle(&hello, now, &mut None), Outcome::Challenged);
            let mut out = [0u8; MAX_MESSAGE_LEN];
            let n = rx.challenge(now, &mut out);
            match Message::decode(&out[..n], &KEY.handshake_key()).unwrap() {
                Message {
                    header,
                    body: Body::Challenge(c),
                } => (header.session, c.receiver_nonce),
                m => panic!("{m:?}"),
            }
        };
        let a = challenge(&mut rx, 0);
        assert_eq!(challenge(&mut rx, 500 * MS), a);
        rx.step(1_001 * MS);
        assert_ne!(challenge(&mut rx, 1_002 * MS), a);
    }

    #[test]
    fn a_stop_sealed_with_the_handshake_key_is_obeyed_without_a_session() {
        let t0 = 1_000 * MS;
        let (mut rx, mut host) = connected(t0);
        let sp = host.velocity([0.05, 0.0, 0.0], t0);
        rx.handle(&sp, t0, &mut None);
        let mut stopper = Host::new(KEY);
        let stop = stopper.seal(Body::Stop(StopReason::Fault), NO_SESSION, 0);
        assert_eq!(
            rx.handle(&stop, t0 + MS, &mut None),
            Outcome::StoppedFromOutside
        );
        assert_eq!(rx.state(), ReceiverState::StoppedByCommand);
        assert_eq!(rx.snapshot(0).session, Some(host.session));
    }

    #[test]
    fn the_axes_follow_at_their_acceleration_limit_and_a_stall_does_not_teleport_them() {
        let (mut rx, mut host) = connected(0);
        let sp = host.velocity([0.1, 0.0, 0.0], 0);
        rx.handle(&sp, 0, &mut None);
        rx.step(0);
        // 5 m/s²: 0.1 m/s is reached after 20 ms, in 1 ms steps.
        for k in 1..=10 {
            rx.step(k * MS);
        }
        assert!((rx.snapshot(0).velocity[0] - 0.05).abs() < 1e-12);
        for k in 11..=30 {
            let sp = host.velocity([0.1, 0.0, 0.0], k * MS);
            rx.handle(&sp, k * MS, &mut None);
            rx.step(k * MS);
        }
        assert!((rx.snapshot(0).velocity[0] - 0.1).abs() < 1e-12);
        // A receiver thread descheduled for a second integrates 50 ms of
        // it, not the second (and then the watchdog stops the axes)...
        let x = rx.snapshot(0).position[0];
        assert!(rx.step(1030 * MS));
        let moved = rx.snapshot(0).position[0] - x;
        assert!((0.0..=0.1 * 0.05).contains(&moved), "moved {moved} m");
        // ...and, with a watchdog and lifetime longer than the stall,
        // exactly 50 ms of it.
        let mut config = rx.config().clone();
        config.watchdog = Duration::from_secs(2);
        config.set_point_lifetime = Duration::from_secs(2);
        let mut rx = Receiver::with_rng(config, ChaCha20Rng::seed_from_u64(2));
        let mut host = Host::new(KEY);
        host.connect(&mut rx, 4, 0);
        let sp = host.velocity([0.1, 0.0, 0.0], 0);
        rx.handle(&sp, 0, &mut None);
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
        // The host's clock is 3 s behind: ages are offsets' changes.
        let skew = 3_000 * MS;
        let (mut rx, mut host) = connected(skew);
        // The handshake's heartbeat was sent at the host's `skew` ns, so
        // offset 0 is the floor; a set-point sent at host time 0 arriving
        // at `skew` is on time.
        let sp = host.velocity([0.05, 0.0, 0.0], skew);
        assert_eq!(rx.handle(&sp, skew, &mut None), Outcome::Accepted);
        // Sent 10 ms later, arriving 24 ms after sending: inside 25 ms.
        let sp = host.velocity([0.05, 0.0, 0.0], skew + 10 * MS);
        assert_eq!(rx.handle(&sp, skew + 34 * MS, &mut None), Outcome::Accepted);
        // Arriving 26 ms after sending (less 9.2 us of drift allowance over
        // the 46 ms since the floor): refused.
        let sp = host.velocity([0.05, 0.0, 0.0], skew + 20 * MS);
        assert_eq!(
            rx.handle(&sp, skew + 46 * MS + 10_000, &mut None),
            Outcome::Refused
        );
        assert_eq!(rx.counters().rejected_age, 1);
        assert_eq!(rx.snapshot(0).applied_sequence, 3);
    }
}
