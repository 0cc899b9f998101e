//! A simulated FANUC controller's Stream Motion (J519) server.
//!
//! It plays the controller's side of the session as FANUC's driver and
//! airo-fanuc expect it: it answers the capability request (type 7) with
//! its cycle and version and the limit-table request (type 3) with its
//! limits; a start packet (type 200) starts its status stream (type 202 at
//! version 3, 204 at 4 and later) to the sender, one per cycle on
//! absolute deadlines ([`Pacer`]), the sequence number counting from 1; a
//! stop packet (type 2) ends it.
//!
//! Each command (type 201) must come from the host that sent the start
//! packet, in the session's version, and carry a sequence number above
//! the last command's (a duplicate or reordered command is refused, as in
//! airo-fanuc's strict-conformance emulator of the CRX); its distance from
//! the status's number is not checked: FANUC's driver numbers each command
//! with the status it answers and sends extra ones, numbered behind, to
//! catch up after a lost status; airo-fanuc numbers them by its own tick,
//! ahead of or behind the status. Refusals are counted by reason
//! ([`Refusals`]). Commands are queued (10 at most) and one is taken each
//! cycle, so a command a little early still lands in its own cycle; one
//! that comes after the controller coasted through its cycle is skipped
//! when a newer one is queued. Each cycle the robot is at the command's
//! target, in its data style: Cartesian (0; X, Y, Z mm, W, P, R deg) or
//! joints (0xFFFF; deg). It does no kinematics between the two: a
//! Cartesian target moves the tool and holds the joints' reading, a joint
//! target moves the joints and holds the tool's.
//!
//! The controller checks the commanded stream: the speed, acceleration and
//! jerk of its finite differences over the cycle against its limits
//! ([`FanucLimits`]). A violation is an alarm: the robot holds where it
//! is, `robot_status` bit 0 (in error) is set and `status` bit 0 (ready
//! for commands) cleared. A cycle without a command is coasted at the last
//! commanded velocity; after [`FanucPeerConfig::coast_cycles`] of them the
//! controller stops the robot and clears ready for commands, without an
//! alarm: what airo-fanuc measured on a CRX (it coasts, then drops
//! motion-possible 71 to 121 ms after the host fell silent).
//!
//! After it stopped the robot the status stream goes on (ready cleared)
//! for [`FanucPeerConfig::linger`], then the peer ends.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tactile::clock::monotonic_ns;
use tactile::embodiment::cyclic::CyclicEmbodiment;
use tactile::embodiment::fanuc::wire::{
    self, AXES, Capability, CommandPacket, Control, IO_BYTES, MAX_LEN, Status, ThresholdReply,
    ThresholdRequest,
};
use tactile::embodiment::{Command, Embodiment};
use tactile::{Error, Result};

use super::{Pacer, PeerReport};

/// Commands the controller buffers (FANUC's capability `start_move` is
/// 0..9 commands buffered before motion starts).
const QUEUE: usize = 10;

/// Commands kept queued beyond the one taken each cycle: a host whose
/// clock runs ahead of the controller's (airo-fanuc's tick on a loaded
/// machine: its commands ran up to 11 ahead of the status) would
/// otherwise fill the queue and lag the robot by ten cycles; the oldest
/// are skipped. Three: the most a host on time sends ahead (airo-fanuc's
/// lead, a cycle of jitter, a catch-up).
const BACKLOG: usize = 3;

/// The controller's limits on the commanded stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FanucLimits {
    /// Tool speed, mm/s.
    pub cartesian_speed: f64,
    /// Tool acceleration, mm/s².
    pub cartesian_accel: f64,
    /// Tool jerk, mm/s³.
    pub cartesian_jerk: f64,
    /// Each joint's speed, deg/s.
    pub joint_speed: f64,
    /// Each joint's acceleration, deg/s².
    pub joint_accel: f64,
    /// Each joint's jerk, deg/s³.
    pub joint_jerk: f64,
}

impl Default for FanucLimits {
    /// Cartesian: 2000 mm/s, 20 m/s², 10000 m/s³, above the panda
    /// profile's 1.7 m/s, 13 m/s², 6500 m/s³ (an adapter inside the
    /// profile's limits is never refused). Joints: 180 deg/s, 1000 deg/s²
    /// (above airo-fanuc's default envelope of 2 rad/s = 115 deg/s and
    /// 4 rad/s² = 229 deg/s²); jerk 100000 deg/s³: a one-cycle
    /// acceleration step of 229 deg/s² reads as 28600 deg/s³ in 8 ms
    /// differences (3.5x margin; the check is there to catch steps).
    fn default() -> Self {
        FanucLimits {
            cartesian_speed: 2000.0,
            cartesian_accel: 20_000.0,
            cartesian_jerk: 10_000_000.0,
            joint_speed: 180.0,
            joint_accel: 1000.0,
            joint_jerk: 100_000.0,
        }
    }
}

/// A fault to inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FanucFault {
    /// Lose the next `n` commands (as if the network dropped them).
    DropAnswers(u64),
    /// Stop sending status (the controller or cable dies).
    StopStatus,
    /// A system fault: an alarm, in error, ready for commands cleared.
    SystemFault,
    /// An emergency stop.
    EStop,
    /// Send `n` malformed packets (one a cycle, beside the status).
    Corrupt(u64),
}

/// The packets the controller refused, by reason (their sum is
/// [`PeerReport::refused`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Refusals {
    /// Too short, or a field out of its range.
    pub malformed: u64,
    /// An unknown packet type.
    pub unknown_type: u64,
    /// From a host other than the one that sent the start packet (or a
    /// second start while a session runs).
    pub wrong_sender: u64,
    /// A command outside a session (before the start, after the stop).
    pub not_streaming: u64,
    /// A command numbered at or before the last one taken.
    pub stale_sequence: u64,
    /// A version other than the session's (or a start above the served one).
    pub wrong_version: u64,
    /// A command while the queue was full.
    pub queue_full: u64,
    /// A data style other than Cartesian or joints.
    pub data_style: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Refusal {
    Malformed,
    UnknownType,
    WrongSender,
    NotStreaming,
    StaleSequence,
    WrongVersion,
    QueueFull,
    DataStyle,
}

impl Refusals {
    fn count(&mut self, why: Refusal) {
        match why {
            Refusal::Malformed => self.malformed += 1,
            Refusal::UnknownType => self.unknown_type += 1,
            Refusal::WrongSender => self.wrong_sender += 1,
            Refusal::NotStreaming => self.not_streaming += 1,
            Refusal::StaleSequence => self.stale_sequence += 1,
            Refusal::WrongVersion => self.wrong_version += 1,
            Refusal::QueueFull => self.queue_full += 1,
            Refusal::DataStyle => self.data_style += 1,
        }
    }
}

/// How the simulated controller runs.
#[derive(Debug, Clone, PartialEq)]
pub struct FanucPeerConfig {
    /// Where it listens (port 0: any; the real controller's is 60015).
    pub bind: SocketAddr,
    /// The interpolation cycle (8 ms; 4 ms on some controllers).
    pub cycle: Duration,
    /// The newest protocol version it serves (3: type-202 status).
    pub version: u32,
    /// The tool's start, base frame, m.
    pub start: [f64; 3],
    /// The tool's orientation W, P, R, deg.
    pub orientation: [f64; 3],
    /// The joints' start, deg.
    pub joints: [f64; 6],
    /// Its limits.
    pub limits: FanucLimits,
    /// Cycles coasted without a command before it stops the robot
    /// (default 10, 80 ms at 8 ms: inside the 71..121 ms measured).
    pub coast_cycles: u32,
    /// End after this many status cycles.
    pub cycles: Option<u64>,
    /// Latencies recorded (the first cycles).
    pub record: usize,
    /// How long it waits for a start packet before it ends.
    pub wait_for_start: Duration,
    /// How long it streams after it stopped the robot.
    pub linger: Duration,
    /// Faults at given status cycles.
    pub faults: Vec<(u64, FanucFault)>,
}

impl Default for FanucPeerConfig {
    fn default() -> Self {
        FanucPeerConfig {
            bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            cycle: Duration::from_millis(8),
            version: 3,
            // Inside the panda profile's workspace (200..700, -300..300,
            // 150..550 mm), its centre.
            start: [0.45, 0.0, 0.35],
            orientation: [180.0, 0.0, 0.0],
            joints: [0.0, 10.0, -20.0, 0.0, -60.0, 0.0],
            limits: FanucLimits::default(),
            coast_cycles: 10,
            cycles: None,
            record: 20_000,
            wait_for_start: Duration::from_secs(30),
            linger: Duration::from_millis(300),
            faults: Vec::new(),
        }
    }
}

#[derive(Debug)]
struct Shared {
    report: Mutex<PeerReport>,
    refusals: Mutex<Refusals>,
    /// Commands skipped as late (see `step`).
    skipped: std::sync::atomic::AtomicU64,
    /// Accepted commands' sequence minus the newest status's: lowest, highest.
    command_lead: Mutex<Option<(i64, i64)>>,
    joints: Mutex<[f64; 6]>,
    pending: Mutex<Vec<FanucFault>>,
    shutdown: AtomicBool,
    done: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The simulated controller, on its own thread.
#[derive(Debug)]
pub struct FanucPeer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl FanucPeer {
    /// Binds and starts the controller's thread.
    pub fn start(config: FanucPeerConfig) -> Result<Self> {
        if !(0.5..=100.0).contains(&(config.cycle.as_secs_f64() * 1e3)) {
            return Err(Error::invalid("cycle", "must be within 0.5..100 ms"));
        }
        let link = |e: std::io::Error, what: &str| Error::Link {
            embodiment: "fanuc peer",
            peer: config.bind.to_string(),
            reason: format!("{what}: {e}"),
        };
        let socket = UdpSocket::bind(config.bind).map_err(|e| link(e, "cannot bind"))?;
        let addr = socket
            .local_addr()
            .map_err(|e| link(e, "no local address"))?;
        let shared = Arc::new(Shared {
            report: Mutex::new(PeerReport {
                position: config.start,
                latency_ns: Vec::with_capacity(config.record),
                ..PeerReport::default()
            }),
            refusals: Mutex::new(Refusals::default()),
            skipped: std::sync::atomic::AtomicU64::new(0),
            command_lead: Mutex::new(None),
            joints: Mutex::new(config.joints),
            pending: Mutex::new(Vec::with_capacity(8)),
            shutdown: AtomicBool::new(false),
            done: AtomicBool::new(false),
        });
        let controller = Controller::new(socket, config, shared.clone());
        let thread = std::thread::Builder::new()
            .name("fanuc-peer".into())
            .spawn(move || controller.run())
            .map_err(|_| Error::Internal("cannot start the fanuc peer's thread"))?;
        Ok(FanucPeer {
            addr,
            shared,
            thread: Some(thread),
        })
    }

    /// Where the adapter (or the vendor library) sends.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The report so far.
    pub fn report(&self) -> PeerReport {
        lock(&self.shared.report).clone()
    }

    /// The refused packets so far, by reason.
    pub fn refusals(&self) -> Refusals {
        *lock(&self.shared.refusals)
    }

    /// Cycles the controller's thread was too late to send (the host saw
    /// each as a status lost: a gap in the sequence numbers).
    pub fn overruns(&self) -> u64 {
        lock(&self.shared.report).overruns
    }

    /// Status cycles sent so far.
    pub fn cycles(&self) -> u64 {
        lock(&self.shared.report).cycles
    }

    /// The simulated robot's joints, deg.
    pub fn joints(&self) -> [f64; 6] {
        *lock(&self.shared.joints)
    }

    /// Injects a fault at the next cycle.
    pub fn inject(&self, fault: FanucFault) {
        lock(&self.shared.pending).push(fault);
    }

    /// Whether it ended (stop packet, stopped robot, `cycles`).
    pub fn ended(&self) -> bool {
        self.shared.done.load(Ordering::Acquire)
    }

    /// Waits until it ended or `timeout`, then stops it; the report.
    pub fn wait(self, timeout: Duration) -> PeerReport {
        self.wait_with_details(timeout).report
    }

    /// As [`wait`](Self::wait), with the robot's joints and the refusals.
    pub fn wait_with_details(mut self, timeout: Duration) -> FanucPeerEnd {
        let deadline = Instant::now() + timeout;
        while !self.ended() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(2));
        }
        self.join();
        FanucPeerEnd {
            report: self.report(),
            joints: self.joints(),
            refusals: self.refusals(),
            skipped_late: self.shared.skipped.load(Ordering::Relaxed),
            command_lead: *lock(&self.shared.command_lead),
        }
    }

    fn join(&mut self) {
        self.shared.shutdown.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for FanucPeer {
    fn drop(&mut self) {
        self.join();
    }
}

/// How a session ended: the report and what the peer knows beyond it.
#[derive(Debug, Clone, PartialEq)]
pub struct FanucPeerEnd {
    /// The report.
    pub report: PeerReport,
    /// The robot's final joints, deg.
    pub joints: [f64; 6],
    /// The refused packets, by reason.
    pub refusals: Refusals,
    /// Late commands skipped: they arrived after the controller had
    /// coasted through their cycles (see [`FanucPeer`]'s docs).
    pub skipped_late: u64,
    /// The accepted commands' sequence number minus the newest status's,
    /// lowest and highest (how far the host's numbering ran from the
    /// status: FANUC's driver 0 or below, airo-fanuc either side).
    pub command_lead: Option<(i64, i64)>,
}

/// The commanded stream's last velocity and acceleration, per axis.
#[derive(Debug, Clone, Copy, Default)]
struct Stream {
    velocity: [f64; AXES],
    accel: [f64; AXES],
    started: bool,
}

struct Controller {
    socket: UdpSocket,
    config: FanucPeerConfig,
    shared: Arc<Shared>,
    buf: [u8; MAX_LEN + 64],
    out: [u8; MAX_LEN],
    host: Option<SocketAddr>,
    streaming: bool,
    version: u32,
    sequence: u32,
    /// X, Y, Z mm, W, P, R deg, extended axes.
    pose: [f64; AXES],
    joints: [f64; AXES],
    /// Commands queued, one taken each cycle (target, Cartesian).
    queue: [([f64; AXES], bool); QUEUE],
    queue_head: usize,
    queue_len: usize,
    /// The newest command's sequence number.
    last_command: Option<u32>,
    /// The newest motion command: target, Cartesian, sequence number
    /// (what the next one's speed, acceleration and jerk are taken from).
    last_target: Option<([f64; AXES], bool, u32)>,
    /// A limit alarm raised by a command on arrival, for the next cycle.
    alarm: Option<String>,
    received: bool,
    cartesian: Stream,
    joint: Stream,
    /// Which style the robot moved in last (for coasting).
    moving_cartesian: bool,
    missing: u32,
    commanded_once: bool,
    ready: bool,
    in_error: bool,
    e_stop: bool,
    silent: bool,
    drop_left: u64,
    corrupt_left: u64,
    stopped_at: Option<Instant>,
    sent_ns: u64,
    cycles: u64,
    faults: Vec<(u64, FanucFault)>,
    injected: Vec<FanucFault>,
}

impl Controller {
    fn new(socket: UdpSocket, config: FanucPeerConfig, shared: Arc<Shared>) -> Self {
        let mut pose = [0.0; AXES];
        for i in 0..3 {
            pose[i] = config.start[i] * 1e3;
            pose[3 + i] = config.orientation[i];
        }
        let mut joints = [0.0; AXES];
        joints[..6].copy_from_slice(&config.joints);
        let faults = config.faults.clone();
        Controller {
            socket,
            version: config.version,
            config,
            shared,
            buf: [0; MAX_LEN + 64],
            out: [0; MAX_LEN],
            host: None,
            streaming: false,
            sequence: 0,
            pose,
            joints,
            queue: [([0.0; AXES], true); QUEUE],
            queue_head: 0,
            queue_len: 0,
            last_command: None,
            last_target: None,
            alarm: None,
            received: false,
            cartesian: Stream::default(),
            joint: Stream::default(),
            moving_cartesian: true,
            missing: 0,
            commanded_once: false,
            ready: true,
            in_error: false,
            e_stop: false,
            silent: false,
            drop_left: 0,
            corrupt_left: 0,
            stopped_at: None,
            sent_ns: 0,
            cycles: 0,
            faults,
            injected: Vec::with_capacity(8),
        }
    }

    fn run(mut self) {
        let mut pacer = Pacer::new(self.config.cycle);
        let mut overruns = 0;
        let begun = Instant::now();
        let mut ended: Option<String> = None;
        while ended.is_none() && !self.shared.shutdown.load(Ordering::Acquire) {
            // The cycle: receive until its deadline, then move and report.
            let deadline = pacer.deadline();
            self.receive_until(deadline);
            pacer.wait();
            if pacer.overruns != overruns {
                overruns = pacer.overruns;
                lock(&self.shared.report).overruns = overruns;
            }
            if !self.streaming {
                if self.cycles > 0 {
                    ended = Some(String::new());
                } else if begun.elapsed() > self.config.wait_for_start {
                    self.stop_robot("no start packet from a host".into());
                    ended = Some(String::new());
                }
                continue;
            }
            self.apply_faults();
            self.step();
            self.send_status();
            if let Some(at) = self.stopped_at
                && at.elapsed() >= self.config.linger
            {
                ended = Some(String::new());
            }
            if self.config.cycles.is_some_and(|n| self.cycles >= n) {
                ended = Some(String::new());
            }
        }
        self.shared.done.store(true, Ordering::Release);
    }

    fn report(&self) -> MutexGuard<'_, PeerReport> {
        lock(&self.shared.report)
    }

    fn stop_robot(&mut self, why: String) {
        self.ready = false;
        self.queue_len = 0;
        self.cartesian = Stream::default();
        self.joint = Stream::default();
        self.last_target = None;
        if self.stopped_at.is_none() {
            self.stopped_at = Some(Instant::now());
            let mut r = self.report();
            r.stopped.get_or_insert(why);
        }
    }

    fn apply_faults(&mut self) {
        let cycle = self.cycles + 1;
        self.injected.clear();
        self.injected.extend(lock(&self.shared.pending).drain(..));
        for (at, f) in &self.faults {
            if *at == cycle {
                self.injected.push(*f);
            }
        }
        for i in 0..self.injected.len() {
            match self.injected[i] {
                FanucFault::DropAnswers(n) => self.drop_left += n,
                FanucFault::StopStatus => self.silent = true,
                FanucFault::Corrupt(n) => self.corrupt_left += n,
                FanucFault::SystemFault => {
                    self.in_error = true;
                    self.stop_robot(
                        "SYST alarm: system fault (injected); in error, ready for commands cleared"
                            .into(),
                    );
                }
                FanucFault::EStop => {
                    self.e_stop = true;
                    self.in_error = true;
                    self.stop_robot("SRVO-001 Operator panel E-stop (injected)".into());
                }
            }
        }
    }

    /// Moves the robot by the command received in the last cycle.
    fn step(&mut self) {
        let dt = self.config.cycle.as_secs_f64();
        // After coasting through cycles without a command, the late
        // commands that then arrive together with the next are for cycles
        // the robot already went through: skip them (keeping the newest)
        // rather than step back to them, which would read as a speed
        // drop and an acceleration step.
        let mut coasted = self.missing;
        while coasted > 0 && self.queue_len > 1 {
            self.queue_head = (self.queue_head + 1) % QUEUE;
            self.queue_len -= 1;
            coasted -= 1;
            self.shared.skipped.fetch_add(1, Ordering::Relaxed);
        }
        while self.queue_len > BACKLOG + 1 {
            self.queue_head = (self.queue_head + 1) % QUEUE;
            self.queue_len -= 1;
            self.shared.skipped.fetch_add(1, Ordering::Relaxed);
        }
        if let Some(why) = self.alarm.take() {
            self.in_error = true;
            self.stop_robot(why);
        }
        let command = (self.queue_len > 0).then(|| {
            let c = self.queue[self.queue_head];
            self.queue_head = (self.queue_head + 1) % QUEUE;
            self.queue_len -= 1;
            c
        });
        if !self.ready {
            return;
        }
        match command {
            Some((target, cartesian)) => {
                self.missing = 0;
                self.commanded_once = true;
                if cartesian {
                    self.pose = target;
                } else {
                    self.joints = target;
                }
                self.moving_cartesian = cartesian;
            }
            None if self.commanded_once => {
                self.missing += 1;
                self.report().late += 1;
                // Coast at the last commanded velocity.
                let (pose, stream) = if self.moving_cartesian {
                    (&mut self.pose, &self.cartesian)
                } else {
                    (&mut self.joints, &self.joint)
                };
                for (p, v) in pose.iter_mut().zip(&stream.velocity) {
                    *p += v * dt;
                }
                if self.missing > self.config.coast_cycles {
                    let ms = f64::from(self.missing) * dt * 1e3;
                    self.stop_robot(format!(
                        "Stream Motion: no command for {} cycles ({ms:.0} ms): the controller \
                         stopped the robot and cleared ready for commands (no alarm)",
                        self.missing
                    ));
                }
            }
            None => {}
        }
        let mut r = self.report();
        for i in 0..3 {
            r.position[i] = self.pose[i] * 1e-3;
        }
        drop(r);
        let mut j = lock(&self.shared.joints);
        j.copy_from_slice(&self.joints[..6]);
    }

    /// The limit check, on the commanded stream as it arrives: the step
    /// from the previous motion command over the cycles between their
    /// sequence numbers (a lost or skipped command is no step), or from
    /// where the robot is for the first command of a style.
    fn check_command(&mut self, target: &[f64; AXES], cartesian: bool, sequence: u32) {
        if self.alarm.is_some() || !self.ready {
            return;
        }
        let (from, cycles, stream) = match self.last_target {
            Some((previous, was_cartesian, at)) if was_cartesian == cartesian => {
                let stream = if cartesian {
                    self.cartesian
                } else {
                    self.joint
                };
                (previous, sequence.wrapping_sub(at).max(1), stream)
            }
            _ => {
                let here = if cartesian { self.pose } else { self.joints };
                (here, 1, Stream::default())
            }
        };
        let limits = if cartesian {
            self.cartesian_limits()
        } else {
            self.joint_limits()
        };
        let dt = self.config.cycle.as_secs_f64() * f64::from(cycles);
        match check(&from, target, &stream, limits, cartesian, dt) {
            Ok(next) if cartesian => self.cartesian = next,
            Ok(next) => self.joint = next,
            Err(why) => self.alarm = Some(why),
        }
        self.last_target = Some((*target, cartesian, sequence));
    }

    fn cartesian_limits(&self) -> [f64; 3] {
        let l = &self.config.limits;
        [l.cartesian_speed, l.cartesian_accel, l.cartesian_jerk]
    }

    fn joint_limits(&self) -> [f64; 3] {
        let l = &self.config.limits;
        [l.joint_speed, l.joint_accel, l.joint_jerk]
    }

    fn send_status(&mut self) {
        let Some(host) = self.host else { return };
        self.sequence = self.sequence.wrapping_add(1);
        self.cycles += 1;
        let dt = self.config.cycle.as_secs_f64();
        let moving = self
            .cartesian
            .velocity
            .iter()
            .chain(&self.joint.velocity)
            .any(|v| v.abs() > 1e-6);
        let mut status = wire::STATUS_SYSTEM_READY;
        if self.ready {
            status |= wire::STATUS_READY;
        }
        if self.received {
            status |= wire::STATUS_COMMAND_RECEIVED;
        }
        if moving && self.ready {
            status |= wire::STATUS_IN_MOTION;
        }
        let mut robot_status = 0;
        if self.in_error {
            robot_status |= wire::ROBOT_IN_ERROR;
        }
        if self.e_stop {
            robot_status |= wire::ROBOT_E_STOP;
        }
        let mut position = [0.0f32; AXES];
        let mut joints = [0.0f32; AXES];
        for i in 0..AXES {
            position[i] = self.pose[i] as f32;
            joints[i] = self.joints[i] as f32;
        }
        let packet = Status {
            version: self.version,
            sequence: self.sequence,
            status,
            robot_status,
            contact_stop: 0,
            // The controller's clock: its cycles, ms.
            time_stamp_ms: (self.cycles as f64 * dt * 1e3).round() as u32,
            position,
            joints,
            current: [0.0; AXES],
            safety_scale: 1.0,
            force: (self.version >= 4).then_some(wire::Force {
                wrench: [0.0; 6],
                fs_type: 0xFFFF_FFFF,
            }),
            io: [0; IO_BYTES],
        };
        self.received = false;
        let n = packet.encode_into(&mut self.out);
        self.report().cycles = self.cycles;
        if self.silent {
            return;
        }
        self.sent_ns = monotonic_ns();
        let _ = self.socket.send_to(&self.out[..n], host);
        if self.corrupt_left > 0 {
            self.corrupt_left -= 1;
            // A status cut short, then a wrong type of the right length.
            let _ = self.socket.send_to(&self.out[..n - 7], host);
            self.out[3] = 0x99;
            let _ = self.socket.send_to(&self.out[..n], host);
        }
    }

    fn receive_until(&mut self, deadline: Instant) {
        loop {
            let now = Instant::now();
            let Some(left) = deadline.checked_duration_since(now) else {
                return;
            };
            if left.is_zero() || self.socket.set_read_timeout(Some(left)).is_err() {
                return;
            }
            let (n, from) = match self.socket.recv_from(&mut self.buf) {
                Ok(x) => x,
                Err(_) => return,
            };
            let arrived = monotonic_ns();
            self.packet(n, from, arrived);
        }
    }

    fn refuse(&mut self, why: Refusal) {
        self.report().refused += 1;
        lock(&self.shared.refusals).count(why);
    }

    fn packet(&mut self, n: usize, from: SocketAddr, arrived: u64) {
        let bytes = &self.buf[..n];
        match wire::packet_type(bytes) {
            Some(wire::TYPE_GET_CAPABILITY | wire::TYPE_SET_CAPABILITY) => {
                let Ok(req) = Capability::decode(bytes) else {
                    return self.refuse(Refusal::Malformed);
                };
                let reply = Capability {
                    packet_type: req.packet_type,
                    version: self.config.version,
                    id: req.id,
                    sampling_rate_ms: (self.config.cycle.as_secs_f64() * 1e3).round() as u32,
                    start_move: req.start_move,
                    available_version: self.config.version,
                    rob_status_use_tcp: req.rob_status_use_tcp,
                };
                let _ = self.socket.send_to(&reply.encode(), from);
            }
            Some(wire::TYPE_THRESHOLD) => {
                let Ok(req) = ThresholdRequest::decode(bytes) else {
                    return self.refuse(Refusal::Malformed);
                };
                let l = &self.config.limits;
                let limit = match req.kind {
                    wire::THRESHOLD_VELOCITY => l.joint_speed,
                    wire::THRESHOLD_ACCELERATION => l.joint_accel,
                    _ => l.joint_jerk,
                } as f32;
                let reply = ThresholdReply {
                    version: req.version,
                    axis: req.axis,
                    kind: req.kind,
                    max_cartesian_speed: l.cartesian_speed as u32,
                    interval: (self.config.cycle.as_secs_f64() * 1e3).round() as u32,
                    no_payload: [limit; 20],
                    full_payload: [limit; 20],
                };
                let _ = self.socket.send_to(&reply.encode(), from);
            }
            Some(wire::TYPE_START) => {
                let Ok(c) = Control::decode(bytes) else {
                    return self.refuse(Refusal::Malformed);
                };
                if self.streaming && self.host != Some(from) {
                    // One host at a time.
                    return self.refuse(Refusal::WrongSender);
                }
                if c.version > self.config.version || c.version < 1 {
                    return self.refuse(Refusal::WrongVersion);
                }
                self.version = c.version;
                self.host = Some(from);
                self.streaming = true;
            }
            Some(wire::TYPE_STOP) => {
                if Control::decode(bytes).is_ok() && !self.streaming {
                    // A defensive stop before the session (airo-fanuc's).
                } else if Control::decode(bytes).is_ok() && self.host == Some(from) {
                    self.streaming = false;
                    if self.stopped_at.is_none() {
                        self.report().stopped = Some("stop packet from the host".into());
                    }
                } else {
                    let why = if Control::decode(bytes).is_ok() {
                        Refusal::WrongSender
                    } else {
                        Refusal::Malformed
                    };
                    self.refuse(why);
                }
            }
            Some(wire::TYPE_COMMAND) => {
                let Ok(c) = CommandPacket::decode(bytes) else {
                    return self.refuse(Refusal::Malformed);
                };
                // The one sequence check both drivers uphold: each command
                // numbered above the last one taken (airo-fanuc's
                // strict-conformance emulator of the CRX checks exactly
                // this). Not its distance from the status: FANUC's driver
                // answers each status with its number and, behind after a
                // lost status, sends extra commands numbered below the
                // newest status to catch up; airo-fanuc numbers commands
                // by its own tick, which runs ahead of or behind the
                // status by its missed or extra ticks (-6..+9 seen on a
                // loaded 2-core machine).
                let fresh = self.last_command.is_none_or(|last| {
                    c.sequence.wrapping_sub(last).wrapping_sub(1) < u32::MAX / 2
                });
                let lead = i64::from(c.sequence.wrapping_sub(self.sequence) as i32);
                let refusal = if self.host != Some(from) {
                    Some(Refusal::WrongSender)
                } else if !self.streaming {
                    Some(Refusal::NotStreaming)
                } else if !fresh {
                    Some(Refusal::StaleSequence)
                } else if c.version != self.version {
                    Some(Refusal::WrongVersion)
                } else if self.queue_len == QUEUE {
                    Some(Refusal::QueueFull)
                } else {
                    None
                };
                if let Some(why) = refusal {
                    return self.refuse(why);
                }
                let cartesian = match c.data_style {
                    wire::DATA_STYLE_CARTESIAN => true,
                    wire::DATA_STYLE_JOINT | 1 => false,
                    _ => return self.refuse(Refusal::DataStyle),
                };
                if self.drop_left > 0 {
                    self.drop_left -= 1;
                    return;
                }
                self.last_command = Some(c.sequence);
                {
                    let mut range = lock(&self.shared.command_lead);
                    let (lo, hi) = range.unwrap_or((lead, lead));
                    *range = Some((lo.min(lead), hi.max(lead)));
                }
                if c.do_motion == 1 {
                    self.check_command(&c.position, cartesian, c.sequence);
                    self.queue[(self.queue_head + self.queue_len) % QUEUE] =
                        (c.position, cartesian);
                    self.queue_len += 1;
                }
                self.received = true;
                let latency = arrived.saturating_sub(self.sent_ns);
                let mut r = self.report();
                r.answered += 1;
                if r.latency_ns.len() < r.latency_ns.capacity() {
                    r.latency_ns.push(latency);
                }
            }
            _ => self.refuse(Refusal::UnknownType),
        }
    }
}

/// The commanded stream's next velocity and acceleration, or the alarm:
/// the step to `target` over one cycle against `limits` (speed,
/// acceleration, jerk). Cartesian: the norm of X, Y, Z (orientation
/// held, not checked); joints: each of the six.
fn check(
    current: &[f64; AXES],
    target: &[f64; AXES],
    stream: &Stream,
    limits: [f64; 3],
    cartesian: bool,
    dt: f64,
) -> std::result::Result<Stream, String> {
    let mut next = Stream {
        started: true,
        ..Stream::default()
    };
    for i in 0..AXES {
        next.velocity[i] = (target[i] - current[i]) / dt;
        next.accel[i] = if stream.started {
            (next.velocity[i] - stream.velocity[i]) / dt
        } else {
            0.0
        };
    }
    let jerk = |i: usize| {
        if stream.started {
            (next.accel[i] - stream.accel[i]) / dt
        } else {
            0.0
        }
    };
    let (units, names) = if cartesian {
        (["mm/s", "mm/s^2", "mm/s^3"], "Cartesian")
    } else {
        (["deg/s", "deg/s^2", "deg/s^3"], "joint")
    };
    let what = ["speed", "acceleration", "jerk"];
    if cartesian {
        let norm = |f: &dyn Fn(usize) -> f64| (0..3).map(|i| f(i) * f(i)).sum::<f64>().sqrt();
        let values = [
            norm(&|i| next.velocity[i]),
            norm(&|i| next.accel[i]),
            norm(&jerk),
        ];
        for k in 0..3 {
            if values[k] > limits[k] {
                return Err(format!(
                    "Stream Motion: commanded {names} {} {:.0} {} exceeds the limit {:.0} {}",
                    what[k], values[k], units[k], limits[k], units[k]
                ));
            }
        }
    } else {
        for axis in 0..6 {
            let values = [next.velocity[axis], next.accel[axis], jerk(axis)];
            for k in 0..3 {
                if values[k].abs() > limits[k] {
                    return Err(format!(
                        "Stream Motion: commanded {names} {} of J{} {:.0} {} exceeds the limit \
                         {:.0} {}",
                        what[k],
                        axis + 1,
                        values[k].abs(),
                        units[k],
                        limits[k],
                        units[k]
                    ));
                }
            }
        }
    }
    Ok(next)
}

/// A peer and the SDK's adapter on loopback, a thread commanding 20 mm/s
/// along x at the cycle rate for `cycles` cycles; the peer's report.
pub fn loopback_latency(cycles: u64) -> Result<PeerReport> {
    let peer = FanucPeer::start(FanucPeerConfig {
        record: cycles as usize + 16,
        ..FanucPeerConfig::default()
    })?;
    let profile = crate::profile::Profile::by_name("panda")?;
    let config = tactile::embodiment::fanuc::FanucConfig::new(peer.addr());
    let mut robot: CyclicEmbodiment =
        tactile::embodiment::fanuc::connect(&config, profile.robot())?;
    let cycle = FanucPeerConfig::default().cycle;
    let v = nalgebra::Vector3::new(0.02, 0.0, 0.0);
    let mut pacer = Pacer::new(cycle);
    let start = peer.cycles();
    while peer.cycles() < start + cycles && !peer.ended() {
        robot.command(&Command::Velocity(v))?;
        pacer.wait();
    }
    robot.close()?;
    Ok(peer.wait(Duration::from_secs(2)))
}
