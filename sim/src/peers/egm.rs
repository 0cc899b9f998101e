//! A simulated ABB robot controller running Externally Guided Motion
//! (EGM, option 689-1) in pose mode, as `EGMSetupUC ... \Pose`,
//! `EGMActPose` and `EGMRunPose` set it up: every EGM cycle (4 ms by
//! default) it sends an `EgmRobot` message to the sensor's address and
//! takes the newest `EgmSensor` answer as the motion reference.
//!
//! **The robot.** EGM's position controller: over a cycle the reference is
//! the answer's planned position, reached at the cycle's end, moving with
//! the answer's speed reference (`speedRef`, the feed-forward); the robot
//! follows it with a proportional position gain
//! ([`EgmPeerConfig::position_gain`], the `\PosCorrGain` times the EGM
//! configuration's gain), `dp/dt = speedRef + K (reference - p)`, solved in
//! closed form per cycle, then limited to the robot's TCP speed and
//! acceleration. An answer without a speed reference is a step: the robot
//! converges on the pose with `K`. An answer without a Cartesian pose
//! (joint corrections, which pose mode does not use) keeps the
//! communication alive and moves nothing. A cycle without an answer keeps
//! the last position reference, without feed-forward. Orientation is held
//! (the model is the tool's translation).
//!
//! **Stops.** No `EgmSensor` message for longer than
//! [`EgmPeerConfig::comm_timeout`] (RAPID's `\CommTimeout`, default 1 s)
//! stops EGM with the RAPID error `ERR_UDPUC_COMM`: the robot holds and the
//! controller sends nothing more. A controller-side stop (motors off, the
//! program stopped) sends [`STOPPED_CYCLES`] cycles whose states say so,
//! then falls silent. Answers from any address but the sensor's, and
//! malformed ones, are refused.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use nalgebra::Vector3;
use tactile::embodiment::Embodiment;
use tactile::embodiment::cyclic::{CyclicConfig, CyclicEmbodiment};
use tactile::embodiment::egm::wire::{
    self, EgmCartesian, EgmClock, EgmFeedBack, EgmHeader, EgmMciState, EgmMotorState, EgmPlanned,
    EgmPose, EgmQuaternion, EgmRapidCtrlExecState, EgmRobot, MciStateType, MessageType,
    MotorStateType, RapidCtrlExecStateType,
};
use tactile::embodiment::egm::{EgmConfig, EgmProtocol};
use tactile::error::{EmbodimentFault, Error, Result};

use super::{Pacer, PeerReport};

/// RAPID's default `\CommTimeout` of `EGMSetupUC`, s (ABB's RAPID
/// reference: 1 s).
pub const DEFAULT_COMM_TIMEOUT: Duration = Duration::from_secs(1);

/// Cycles a controller-side stop still sends, with the states that say
/// so, before the controller falls silent (a modelling choice: a real
/// controller's count was not measured).
pub const STOPPED_CYCLES: u32 = 5;

/// A fault to inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EgmFault {
    /// Discard every answer from now on, as if the network lost them: the
    /// communication timeout stops EGM with `ERR_UDPUC_COMM`.
    DropAnswers,
    /// Motors off (an emergency stop): `motorState` `MOTORS_OFF`, the
    /// program and EGM stopped.
    MotorsOff,
    /// The RAPID program stopped (program stop): `rapidExecState`
    /// `RAPID_STOPPED`, EGM stopped.
    RapidStopped,
    /// The next `n` cycles go out damaged (their first byte is not a
    /// protobuf tag): the sensor must skip them.
    Corrupt(u32),
}

/// The simulated controller's set-up.
#[derive(Debug, Clone, PartialEq)]
pub struct EgmPeerConfig {
    /// The controller's own socket (the answers come back to it).
    pub bind: SocketAddr,
    /// The sensor's address (the UdpUc device's remote address and port).
    pub sensor: SocketAddr,
    /// The EGM cycle (`\SampleRate`), a multiple of 4 ms.
    pub cycle: Duration,
    /// The tool's starting position, base frame, m.
    pub start: [f64; 3],
    /// The tool's orientation, held: quaternion `[w, x, y, z]`.
    pub orientation: [f64; 4],
    /// RAPID's `\CommTimeout`.
    pub comm_timeout: Duration,
    /// EGM's proportional position gain, 1/s.
    pub position_gain: f64,
    /// The robot's TCP speed limit, m/s.
    pub max_speed: f64,
    /// The robot's TCP acceleration limit, m/s^2.
    pub max_accel: f64,
    /// Stop (as ended) after this many cycles of its clock: sent, or
    /// skipped while its thread was descheduled ([`PeerReport::overruns`]).
    pub cycles: Option<u64>,
    /// Latencies kept (the first answered cycles).
    pub record: usize,
    /// Faults injected at a cycle (its index from 0).
    pub faults: Vec<(u64, EgmFault)>,
}

impl EgmPeerConfig {
    /// A 4 ms EGM sending to `sensor` from an ephemeral loopback port, the
    /// tool at the panda profile's workspace centre pointing down.
    pub fn new(sensor: SocketAddr) -> Self {
        EgmPeerConfig {
            bind: "127.0.0.1:0".parse().expect("a literal address"),
            sensor,
            cycle: Duration::from_millis(4),
            start: [0.45, 0.0, 0.35],
            // 180 deg about x: tool z along -base z.
            orientation: [0.0, 1.0, 0.0, 0.0],
            comm_timeout: DEFAULT_COMM_TIMEOUT,
            // A settling time constant of 100 ms at 4 ms cycles: a position
            // step is 4 % closer each cycle.
            position_gain: 10.0,
            // ABB IRB 120's data sheet: 6.2 m/s, 28 m/s^2.
            max_speed: 6.2,
            max_accel: 28.0,
            cycles: None,
            record: 0,
            faults: Vec::new(),
        }
    }
}

#[derive(Debug, Default)]
struct Shared {
    report: PeerReport,
    /// When it sent its last cycle before stopping.
    stopped_at: Option<Instant>,
    /// When it decided to stop (after `stopped_at` by a cycle, or more if
    /// its thread was descheduled in between).
    decided_at: Option<Instant>,
    /// Answers whose seqno was the cycle's own (an echoing sensor).
    echoed: u64,
    /// Answers whose seqno was an earlier cycle's (an echoing sensor that
    /// answered after that cycle's deadline).
    echoed_late: u64,
    done: bool,
}

#[derive(Debug)]
struct Inner {
    shared: Mutex<Shared>,
    changed: Condvar,
    injected: Mutex<Vec<EgmFault>>,
    shutdown: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The simulated controller, on its own thread.
#[derive(Debug)]
pub struct EgmPeer {
    addr: SocketAddr,
    inner: Arc<Inner>,
    thread: Option<JoinHandle<()>>,
}

impl EgmPeer {
    /// Binds, and starts sending cycles to the sensor.
    pub fn start(config: EgmPeerConfig) -> Result<Self> {
        let ms = config.cycle.as_secs_f64() * 1e3;
        if !(ms >= 4.0 - 1e-9 && (ms / 4.0 - (ms / 4.0).round()).abs() < 1e-9) {
            return Err(Error::invalid(
                "EGM cycle",
                format!("{ms} ms must be a multiple of 4 ms"),
            ));
        }
        if !(config.position_gain > 0.0 && config.max_speed > 0.0 && config.max_accel > 0.0) {
            return Err(Error::invalid(
                "EGM robot",
                "position gain, speed and acceleration limits must be positive",
            ));
        }
        let socket = UdpSocket::bind(config.bind).map_err(|e| Error::Embodiment {
            robot: "egm peer".into(),
            fault: EmbodimentFault::Connection,
            reason: format!("cannot bind {}: {e}", config.bind),
        })?;
        let addr = socket.local_addr().unwrap_or(config.bind);
        let inner = Arc::new(Inner {
            shared: Mutex::new(Shared {
                report: PeerReport {
                    position: config.start,
                    latency_ns: Vec::with_capacity(config.record),
                    ..PeerReport::default()
                },
                ..Shared::default()
            }),
            changed: Condvar::new(),
            injected: Mutex::new(Vec::new()),
            shutdown: AtomicBool::new(false),
        });
        let thread_inner = inner.clone();
        let thread = std::thread::Builder::new()
            .name("egm-peer".into())
            .spawn(move || Controller::new(config, socket, thread_inner).run())
            .map_err(|_| Error::Internal("cannot start the EGM peer's thread"))?;
        Ok(EgmPeer {
            addr,
            inner,
            thread: Some(thread),
        })
    }

    /// The controller's address (where answers go back to).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The report so far.
    pub fn report(&self) -> PeerReport {
        lock(&self.inner.shared).report.clone()
    }

    /// When the controller sent its last cycle, once it stopped.
    pub fn stopped_at(&self) -> Option<Instant> {
        lock(&self.inner.shared).stopped_at
    }

    /// When the controller decided to stop (its CommTimeout ran out, a
    /// fault, the cycle count), once it has.
    pub fn decided_at(&self) -> Option<Instant> {
        lock(&self.inner.shared).decided_at
    }

    /// Answers that carried their cycle's own seqno.
    pub fn echoed(&self) -> u64 {
        lock(&self.inner.shared).echoed
    }

    /// Answers that carried an earlier cycle's seqno: a sensor's answer
    /// that arrived after its cycle's deadline, read in a later cycle.
    pub fn echoed_late(&self) -> u64 {
        lock(&self.inner.shared).echoed_late
    }

    /// Injects `fault` at the next cycle.
    pub fn inject(&self, fault: EgmFault) {
        lock(&self.inner.injected).push(fault);
    }

    /// Waits until the controller stopped the robot or ended (at most
    /// `timeout`, then ends it), and returns the report.
    pub fn wait(mut self, timeout: Duration) -> PeerReport {
        let deadline = Instant::now() + timeout;
        {
            let mut s = lock(&self.inner.shared);
            while !s.done {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                s = self
                    .inner
                    .changed
                    .wait_timeout(s, deadline - now)
                    .map(|(g, _)| g)
                    .unwrap_or_else(|e| e.into_inner().0);
            }
        }
        self.end();
        self.report()
    }

    fn end(&mut self) {
        self.inner.shutdown.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for EgmPeer {
    fn drop(&mut self) {
        self.end();
    }
}

/// The controller's state between cycles.
struct Controller {
    config: EgmPeerConfig,
    socket: UdpSocket,
    inner: Arc<Inner>,
    /// Tool position and velocity, mm and mm/s.
    p: Vector3<f64>,
    v: Vector3<f64>,
    /// The reference in force: the position at the cycle's end, mm, and
    /// the feed-forward, mm/s.
    target: Vector3<f64>,
    feed_forward: Vector3<f64>,
    seqno: u32,
    drop_answers: bool,
    corrupt: u32,
    /// A controller-side stop: its reason, states, cycles left to send.
    stopping: Option<(String, i32, i32, i32, u32)>,
    robot: EgmRobot,
    tx: Vec<u8>,
    started: Instant,
    /// The controller's clock at `started` (wall time).
    epoch: Duration,
    /// When the newest cycle went out.
    last_sent: Option<Instant>,
    /// Set when the controller ends: its receiver thread stops.
    ended: Arc<AtomicBool>,
}

/// An answer as the receiver thread hands it on.
type Received = (Instant, SocketAddr, Option<wire::EgmSensor>);

impl Controller {
    fn new(config: EgmPeerConfig, socket: UdpSocket, inner: Arc<Inner>) -> Self {
        let p = Vector3::from(config.start) * 1e3;
        let [w, x, y, z] = config.orientation;
        let orient = Some(EgmQuaternion {
            u0: w,
            u1: x,
            u2: y,
            u3: z,
        });
        let pose = Some(EgmPose {
            pos: Some(EgmCartesian::default()),
            orient,
            euler: None,
        });
        let robot = EgmRobot {
            header: Some(EgmHeader::default()),
            feed_back: Some(EgmFeedBack {
                cartesian: pose,
                time: Some(EgmClock::default()),
                ..EgmFeedBack::default()
            }),
            planned: Some(EgmPlanned {
                cartesian: pose,
                time: Some(EgmClock::default()),
                ..EgmPlanned::default()
            }),
            motor_state: Some(EgmMotorState {
                state: MotorStateType::MotorsOn as i32,
            }),
            mci_state: Some(EgmMciState {
                state: MciStateType::MciRunning as i32,
            }),
            mci_convergence_met: Some(false),
            rapid_exec_state: Some(EgmRapidCtrlExecState {
                state: RapidCtrlExecStateType::RapidRunning as i32,
            }),
            utilization_rate: Some(0.0),
            ..EgmRobot::default()
        };
        let epoch = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default();
        Controller {
            config,
            socket,
            inner,
            p,
            v: Vector3::zeros(),
            target: p,
            feed_forward: Vector3::zeros(),
            seqno: 0,
            drop_answers: false,
            corrupt: 0,
            stopping: None,
            robot,
            tx: Vec::with_capacity(512),
            started: Instant::now(),
            epoch,
            last_sent: None,
            ended: Arc::new(AtomicBool::new(false)),
        }
    }

    fn run(mut self) {
        let reason = self.cycles();
        self.ended.store(true, Ordering::Release);
        let mut s = lock(&self.inner.shared);
        s.report.stopped = reason;
        s.report.position = (self.p * 1e-3).into();
        s.done = true;
        drop(s);
        self.inner.changed.notify_all();
    }

    /// Moves the robot over `dt` s under the reference in force.
    fn integrate(&mut self, dt: f64) {
        // Reference r(t) = target + ff (t - dt); the error to it decays
        // with the gain: e(t) = e0 exp(-K t).
        let e0 = self.target - self.feed_forward * dt - self.p;
        let reached = self.target - e0 * (-self.config.position_gain * dt).exp();
        let mut v = (reached - self.p) / dt;
        let dv = v - self.v;
        let dv_max = self.config.max_accel * 1e3 * dt;
        if dv.norm() > dv_max {
            v = self.v + dv * (dv_max / dv.norm());
        }
        let v_max = self.config.max_speed * 1e3;
        if v.norm() > v_max {
            v *= v_max / v.norm();
        }
        self.v = v;
        self.p += v * dt;
    }

    /// Cycles until a stop; its reason (`None`: ended by count or shutdown).
    fn cycles(&mut self) -> Option<String> {
        let cycle = self.config.cycle;
        let answers = match self.receiver() {
            Ok(rx) => rx,
            Err(e) => return Some(format!("the controller's socket failed: {e}")),
        };
        let mut pacer = Pacer::new(cycle);
        let mut last_answer = Instant::now();
        let mut overruns = 0;
        let mut scheduled = self.config.faults.clone();
        let mut k: u64 = 0;
        loop {
            if self.inner.shutdown.load(Ordering::Acquire) {
                return None;
            }
            if self.config.cycles.is_some_and(|n| k >= n) {
                self.mark_stopped();
                return None;
            }
            // The faults due now: injected ones, and the scheduled ones
            // whose cycle has come, or passed while the controller's
            // thread was descheduled (k moves on by the skipped cycles).
            let mut due: Vec<EgmFault> = lock(&self.inner.injected).drain(..).collect();
            due.extend(take_due(&mut scheduled, k));
            for f in due {
                match f {
                    EgmFault::DropAnswers => self.drop_answers = true,
                    EgmFault::Corrupt(n) => self.corrupt += n,
                    EgmFault::MotorsOff => {
                        self.stopping.get_or_insert((
                            "motors off (emergency stop): motorState MOTORS_OFF, \
                             rapidExecState RAPID_STOPPED, EGM stopped"
                                .into(),
                            MotorStateType::MotorsOff as i32,
                            MciStateType::MciStopped as i32,
                            RapidCtrlExecStateType::RapidStopped as i32,
                            STOPPED_CYCLES,
                        ));
                    }
                    EgmFault::RapidStopped => {
                        self.stopping.get_or_insert((
                            "program stopped: rapidExecState RAPID_STOPPED, EGM stopped".into(),
                            MotorStateType::MotorsOn as i32,
                            MciStateType::MciStopped as i32,
                            RapidCtrlExecStateType::RapidStopped as i32,
                            STOPPED_CYCLES,
                        ));
                    }
                }
            }
            // A stop holds the robot: the reference is where it is.
            if self.stopping.is_some() {
                self.target = self.p;
                self.feed_forward = Vector3::zeros();
                self.v = Vector3::zeros();
            }
            if let Some((reason, motor, mci, rapid, left)) = &mut self.stopping {
                if *left == 0 {
                    let reason = reason.clone();
                    self.mark_stopped();
                    return Some(reason);
                }
                *left -= 1;
                let states = (*motor, *mci, *rapid);
                self.set_states(states);
            }
            let silent = last_answer.elapsed();
            if silent > self.config.comm_timeout {
                self.mark_stopped();
                return Some(format!(
                    "ERR_UDPUC_COMM: no message from the sensor for {:.0} ms (CommTimeout {} s); \
                     EGM stopped, the robot holds",
                    silent.as_secs_f64() * 1e3,
                    self.config.comm_timeout.as_secs_f64()
                ));
            }
            // Send the cycle.
            self.seqno = self.seqno.wrapping_add(1);
            let (sent_at, damaged) = self.send_cycle(pacer.deadline());
            // Answers until the next deadline.
            let deadline = pacer.deadline();
            let mut answered = false;
            loop {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                // A channel's timed wait is precise; a socket's read
                // timeout rounds up to the kernel's tick (4 ms at 250 Hz).
                let (arrived, from, answer) = match answers.recv_timeout(deadline - now) {
                    Ok(a) => a,
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout) => break,
                    Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                        std::thread::sleep(deadline - now);
                        break;
                    }
                };
                if from != self.config.sensor {
                    self.count(|r| r.refused += 1);
                    continue;
                }
                let Some(answer) = answer else {
                    self.count(|r| r.refused += 1);
                    continue;
                };
                let header = answer.header.unwrap_or_default();
                if header
                    .mtype
                    .is_some_and(|t| t != MessageType::Correction as i32)
                {
                    self.count(|r| r.refused += 1);
                    continue;
                }
                if self.drop_answers {
                    continue;
                }
                last_answer = arrived;
                if let Some(pos) = answer
                    .planned
                    .as_ref()
                    .and_then(|p| p.cartesian.as_ref())
                    .and_then(|c| c.pos)
                {
                    let target = Vector3::new(pos.x, pos.y, pos.z);
                    let ff = answer
                        .speed_ref
                        .as_ref()
                        .and_then(|s| s.cartesians.as_ref())
                        .filter(|c| c.value.len() >= 3)
                        .map(|c| Vector3::new(c.value[0], c.value[1], c.value[2]))
                        .unwrap_or_else(Vector3::zeros);
                    if target.iter().chain(ff.iter()).all(|c| c.is_finite())
                        && self.stopping.is_none()
                    {
                        self.target = target;
                        self.feed_forward = ff;
                    }
                }
                let latency = arrived.duration_since(sent_at).as_nanos() as u64;
                let first = !answered;
                answered = true;
                let mut s = lock(&self.inner.shared);
                s.report.answered += 1;
                match header.seqno {
                    Some(n) if n == self.seqno => s.echoed += 1,
                    // An earlier cycle's: the answer to it arrived after
                    // that cycle's deadline (the sensor was late).
                    Some(n) if (1..1 << 31).contains(&self.seqno.wrapping_sub(n)) => {
                        s.echoed_late += 1
                    }
                    _ => {}
                }
                if first && s.report.latency_ns.len() < self.config.record {
                    s.report.latency_ns.push(latency);
                }
            }
            // A damaged cycle is not the sensor's to answer.
            if !answered && !self.drop_answers && !damaged {
                self.count(|r| r.late += 1);
            }
            if !answered {
                // No new reference: hold the last pose, no feed-forward.
                self.feed_forward = Vector3::zeros();
            }
            pacer.wait();
            let skipped = pacer.overruns - overruns;
            overruns = pacer.overruns;
            let dt = cycle.as_secs_f64() * (1 + skipped) as f64;
            self.integrate(dt);
            k += 1 + skipped;
            {
                let mut s = lock(&self.inner.shared);
                s.report.position = (self.p * 1e-3).into();
                s.report.overruns = overruns;
            }
        }
    }

    /// Starts the thread that receives and decodes the answers (until the
    /// controller ends): arrival time, sender, the message (`None`:
    /// malformed).
    fn receiver(&self) -> std::io::Result<std::sync::mpsc::Receiver<Received>> {
        let socket = self.socket.try_clone()?;
        socket.set_read_timeout(Some(Duration::from_millis(20)))?;
        let (tx, rx) = std::sync::mpsc::sync_channel(64);
        let ended = self.ended.clone();
        let mut buf = vec![0u8; 2048];
        std::thread::Builder::new()
            .name("egm-peer-rx".into())
            .spawn(move || {
                while !ended.load(Ordering::Acquire) {
                    let Ok((n, from)) = socket.recv_from(&mut buf) else {
                        continue;
                    };
                    let arrived = Instant::now();
                    let answer = wire::decode_sensor(&buf[..n]).ok();
                    // A full queue (the controller stalled) loses the
                    // answer, as a busy network would.
                    let _ = tx.try_send((arrived, from, answer));
                }
            })?;
        Ok(rx)
    }

    fn count(&self, f: impl FnOnce(&mut PeerReport)) {
        f(&mut lock(&self.inner.shared).report);
    }

    fn set_states(&mut self, (motor, mci, rapid): (i32, i32, i32)) {
        self.robot.motor_state = Some(EgmMotorState { state: motor });
        self.robot.mci_state = Some(EgmMciState { state: mci });
        self.robot.rapid_exec_state = Some(EgmRapidCtrlExecState { state: rapid });
    }

    fn mark_stopped(&self) {
        let mut s = lock(&self.inner.shared);
        let at = self.last_sent.unwrap_or_else(Instant::now);
        s.stopped_at.get_or_insert(at);
        s.decided_at.get_or_insert_with(Instant::now);
    }

    /// Sends this cycle's `EgmRobot` (stamped with `deadline`, the cycle's
    /// time on the controller's clock); when it went out, and whether it
    /// went out damaged.
    fn send_cycle(&mut self, deadline: Instant) -> (Instant, bool) {
        let since = deadline.saturating_duration_since(self.started);
        let t = since.as_secs_f64();
        // In integer µs: a float of the epoch would jitter by a µs.
        let now = self.epoch + since;
        let clock = EgmClock {
            sec: now.as_secs(),
            usec: u64::from(now.subsec_micros()),
        };
        let pos = EgmCartesian {
            x: self.p.x,
            y: self.p.y,
            z: self.p.z,
        };
        let planned_pos = EgmCartesian {
            x: self.target.x,
            y: self.target.y,
            z: self.target.z,
        };
        if let Some(h) = self.robot.header.as_mut() {
            h.seqno = Some(self.seqno);
            h.tm = Some(((t * 1e3).round() as u64 & u64::from(u32::MAX)) as u32);
            h.mtype = Some(MessageType::Data as i32);
        }
        if let Some(fb) = self.robot.feed_back.as_mut() {
            if let Some(c) = fb.cartesian.as_mut() {
                c.pos = Some(pos);
            }
            fb.time = Some(clock);
        }
        if let Some(pl) = self.robot.planned.as_mut() {
            if let Some(c) = pl.cartesian.as_mut() {
                c.pos = Some(planned_pos);
            }
            pl.time = Some(clock);
        }
        self.robot.mci_convergence_met = Some((self.target - self.p).norm() < 1.0);
        wire::encode_robot(&self.robot, &mut self.tx);
        let damaged = self.corrupt > 0;
        if damaged {
            self.corrupt -= 1;
            // 0xff starts a varint key of wire type 7: no protobuf message.
            self.tx[0] = 0xff;
        }
        let at = Instant::now();
        self.last_sent = Some(at);
        // A send error (the sensor's port closed) is the sensor's silence
        // to the controller: its timeout decides.
        let _ = self.socket.send_to(&self.tx, self.config.sensor);
        self.count(|r| r.cycles += 1);
        (at, damaged)
    }
}

/// Removes and returns the scheduled faults due by controller cycle `k`
/// (every one at or before it: `k` jumps over the cycles a descheduled
/// controller skipped, and a fault scheduled in one still fires).
fn take_due(scheduled: &mut Vec<(u64, EgmFault)>, k: u64) -> Vec<EgmFault> {
    let mut due = Vec::new();
    scheduled.retain(|(at, f)| {
        let now = *at <= k;
        if now {
            due.push(*f);
        }
        !now
    });
    due
}

/// A peer and the SDK's adapter on loopback: a thread commands a small
/// velocity at the cycle rate for `cycles` cycles; the peer's report, with
/// every cycle's latency. The adapter's error if it stopped the session
/// first (a host that descheduled the controller past the adapter's
/// silence limit): the cycles after it would all read as late.
pub fn loopback_latency(cycles: u64) -> Result<PeerReport> {
    let robot = crate::profile::Profile::by_name("panda")?.robot;
    let protocol = EgmProtocol::bind(&EgmConfig::new("127.0.0.1:0".parse().expect("literal")))?;
    let mut config = EgmPeerConfig::new(protocol.local_addr());
    config.cycles = Some(cycles);
    config.record = cycles as usize;
    let peer = EgmPeer::start(config)?;
    let mut adapter: CyclicEmbodiment = CyclicEmbodiment::connect(
        protocol,
        CyclicConfig::for_robot(&robot, Duration::from_millis(4)),
    )?;
    let v = tactile::embodiment::Command::Velocity(Vector3::new(0.01, 0.0, 0.0));
    // Until the controller's clock ran `cycles` (a cycle it skipped,
    // descheduled, is never sent: cycles + overruns).
    loop {
        adapter.command(&v)?;
        let r = peer.report();
        if r.cycles + r.overruns >= cycles {
            break;
        }
        std::thread::sleep(Duration::from_millis(4));
    }
    drop(adapter);
    Ok(peer.wait(Duration::from_secs(2)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fault_scheduled_in_a_skipped_cycle_still_fires() {
        let mut scheduled = vec![(5, EgmFault::MotorsOff), (9, EgmFault::Corrupt(2))];
        assert_eq!(take_due(&mut scheduled, 4), vec![]);
        // Descheduled from cycle 4 to 7: cycle 5 was skipped.
        assert_eq!(take_due(&mut scheduled, 7), vec![EgmFault::MotorsOff]);
        assert_eq!(take_due(&mut scheduled, 8), vec![]);
        assert_eq!(take_due(&mut scheduled, 9), vec![EgmFault::Corrupt(2)]);
        assert!(scheduled.is_empty());
    }
}
