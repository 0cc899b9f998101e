//! A simulated KUKA controller running an RSI context in relative mode
//! (`RSI_ON(#RELATIVE)`, `RSI_MOVECORR()`), with one ETHERNET object and a
//! POSCORR object.
//!
//! Every interpolation cycle (4 ms; 12 ms in the IPO mode) it sends the
//! sensor `<Rob Type="KUKA">` with the robot's actual pose (`RIst`), its
//! set-point (`RSol`), its count of late answers (`<Delay D=>`) and the
//! IPOC (ms, growing by the cycle), and waits until the next cycle for the
//! answer. An answer counts when it comes from the sensor's address, is a
//! `<Sen>` of the configured `Type` and echoes this cycle's IPOC; its
//! `RKorr` then adds to the set-point (mm), within POSCORR's limits on the
//! total correction. A cycle without such an answer is late: the count
//! goes up (and is reported in the next `<Delay>`); with HOLDON=1 (KUKA's
//! example configuration) the last correction is applied again, with
//! HOLDON=0 nothing is. Past the ETHERNET object's `Timeout` late packets
//! the RSI context stops the motion with KSS29002 "Signal flow (running):
//! Object ETHERNET1 returns error RSITimeout", and the controller sends no
//! more. The count is a running total (RSIPI's reading of Timeout; whether
//! a real controller resets it on a good answer is not documented).
//!
//! One deliberate difference from a controller: cycles before the sensor's
//! first answer are not counted late (for [`RsiPeerConfig::connect_timeout`]),
//! as if the KRL program had been started once the sensor was listening.
//! The robot reaches each set-point within its cycle (no servo lag), so
//! the pose reported is exactly the corrections' sum.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tactile::Result;
use tactile::embodiment::rsi::{self, RsiConfig, RsiProtocol, wire};
use tactile::embodiment::{Command, Embodiment, RobotDescription};
use tactile::error::{EmbodimentFault, Error};

use super::{Pacer, PeerReport};

/// KSS29002's text, the RSI context's stop on too many late answers.
pub const RSI_TIMEOUT: &str = "KSS29002 Signal flow (running): Object ETHERNET1 returns error \
     RSITimeout; Stop by $CORRECTION function (reset or block selection required)";

/// The controller-side stop [`RsiFault::ControllerStop`] plays.
pub const RSI_OFF: &str = "RSI_OFF: the KRL program left RSI_MOVECORR (program ended)";

/// How the simulated controller is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct RsiPeerConfig {
    /// The sensor's address (the configuration's `IP_NUMBER`, `PORT`):
    /// telegrams go there, answers must come from there.
    pub sensor: SocketAddr,
    /// The controller's own address (port 0: any).
    pub bind: SocketAddr,
    /// The interpolation cycle (4 ms, or 12 ms).
    pub cycle: Duration,
    /// The tool's starting position, base frame, m.
    pub start: [f64; 3],
    /// The tool's orientation A, B, C, deg (held: only X, Y, Z are
    /// corrected).
    pub orientation_deg: [f64; 3],
    /// The answers' expected `Type` (SENTYPE).
    pub sen_type: String,
    /// The correction element.
    pub correction_tag: String,
    /// The ETHERNET object's `Timeout`: late answers tolerated (100 in
    /// KUKA's and ros-industrial's example contexts).
    pub timeout_packets: u64,
    /// HOLDON of the correction's RECEIVE elements: a late cycle repeats
    /// the last correction (1, KUKA's example) or applies none (0).
    pub hold_on: bool,
    /// POSCORR's LowerLim/UpperLim on the total correction, per axis, mm.
    pub correction_limit_mm: f64,
    /// The ETHERNET object's `Precision`: decimals sent.
    pub precision: usize,
    /// Stop after this many cycles (`None`: until the RSI context stops).
    pub max_cycles: Option<u64>,
    /// How long to wait for the sensor's first answer.
    pub connect_timeout: Duration,
    /// The IPOC of the first telegram, ms.
    pub first_ipoc: u64,
    /// Latencies kept for the report (preallocated).
    pub record: usize,
    /// Faults at given cycles (counted from the first telegram).
    pub faults: Vec<(u64, RsiFault)>,
}

impl RsiPeerConfig {
    /// Sending to `sensor` every 4 ms from loopback, the tool at `start`
    /// pointing down, KUKA's example limits (Timeout 100, HOLDON 1).
    pub fn new(sensor: SocketAddr, start: [f64; 3]) -> Self {
        RsiPeerConfig {
            sensor,
            bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            cycle: rsi::RSI_CYCLE,
            start,
            orientation_deg: [0.0, 180.0, 0.0],
            sen_type: wire::DEFAULT_SEN_TYPE.into(),
            correction_tag: wire::DEFAULT_CORRECTION_TAG.into(),
            timeout_packets: 100,
            hold_on: true,
            // A generous box: the workspace limits the tests mean are the
            // adapter's; this one catches a runaway.
            correction_limit_mm: 1000.0,
            precision: wire::DEFAULT_PRECISION,
            max_cycles: None,
            connect_timeout: Duration::from_secs(5),
            first_ipoc: 1_000_000,
            record: 100_000,
            faults: Vec::new(),
        }
    }
}

/// What can go wrong, on purpose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RsiFault {
    /// Treat the next `n` answers as lost (the late count climbs; past
    /// `Timeout` the context stops). `u64::MAX`: all from now on.
    DropAnswers(u64),
    /// The controller leaves the sensor-guided motion (RSI_OFF, the KRL
    /// program ended): it stops sending.
    ControllerStop,
    /// The next `n` telegrams go out corrupted (truncated mid-element).
    CorruptRob(u64),
}

#[derive(Debug, Default)]
struct Faults {
    drop: u64,
    corrupt: u64,
    stop: bool,
}

#[derive(Debug)]
struct Shared {
    report: Mutex<PeerReport>,
    faults: Mutex<Faults>,
    done: Mutex<Option<Instant>>,
    done_changed: Condvar,
    shutdown: AtomicBool,
}

/// The simulated controller, on its own thread.
#[derive(Debug)]
pub struct RsiPeer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn io_error(what: &str, e: std::io::Error) -> Error {
    Error::Embodiment {
        robot: "rsi peer".into(),
        fault: EmbodimentFault::Connection,
        reason: format!("{what}: {e}"),
    }
}

impl RsiPeer {
    /// Binds and starts sending.
    pub fn start(config: RsiPeerConfig) -> Result<Self> {
        if !(config.cycle == Duration::from_millis(4) || config.cycle == Duration::from_millis(12))
        {
            return Err(Error::invalid(
                "RSI cycle",
                format!("{:?}: RSI runs at 4 ms or 12 ms", config.cycle),
            ));
        }
        if !config.start.iter().all(|c| c.is_finite()) {
            return Err(Error::NonFinite {
                what: "RSI peer start",
            });
        }
        let socket =
            UdpSocket::bind(config.bind).map_err(|e| io_error("binding the controller", e))?;
        let addr = socket
            .local_addr()
            .map_err(|e| io_error("binding the controller", e))?;
        // Answers are awaited in poll() (rsi::recv_within: SO_RCVTIMEO's
        // kernel tick would overrun the 4 ms cycle).
        socket
            .set_nonblocking(true)
            .map_err(|e| io_error("binding the controller", e))?;
        let shared = Arc::new(Shared {
            report: Mutex::new(PeerReport {
                position: config.start,
                latency_ns: Vec::with_capacity(config.record),
                ..PeerReport::default()
            }),
            faults: Mutex::new(Faults::default()),
            done: Mutex::new(None),
            done_changed: Condvar::new(),
            shutdown: AtomicBool::new(false),
        });
        let controller = Controller {
            socket,
            shared: shared.clone(),
            config,
        };
        let thread = std::thread::Builder::new()
            .name("rsi-peer".into())
            .spawn(move || controller.run())
            .map_err(|_| Error::Internal("cannot start the RSI peer's thread"))?;
        Ok(RsiPeer {
            addr,
            shared,
            thread: Some(thread),
        })
    }

    /// The controller's address (where its telegrams come from).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The report so far.
    pub fn report(&self) -> PeerReport {
        lock(&self.shared.report).clone()
    }

    /// Injects a fault now.
    pub fn inject(&self, fault: RsiFault) {
        let mut f = lock(&self.shared.faults);
        match fault {
            RsiFault::DropAnswers(n) => f.drop = n,
            RsiFault::ControllerStop => f.stop = true,
            RsiFault::CorruptRob(n) => f.corrupt = n,
        }
    }

    /// Cycles this host missed (the simulated controller was descheduled
    /// for more than a cycle and sent nothing: a real one never does). A
    /// stall of a cycle and 25 ms looks to the adapter like a stop.
    pub fn overruns(&self) -> u64 {
        lock(&self.shared.report).overruns
    }

    /// When the controller stopped (the RSI context or the program), if it
    /// has.
    pub fn stopped_at(&self) -> Option<Instant> {
        *lock(&self.shared.done)
    }

    /// Waits until the controller stopped or ended (at most `timeout`),
    /// then ends it and returns the report.
    pub fn wait(mut self, timeout: Duration) -> PeerReport {
        let deadline = Instant::now() + timeout;
        let mut done = lock(&self.shared.done);
        while done.is_none() {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            done = self
                .shared
                .done_changed
                .wait_timeout(done, deadline - now)
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
        drop(done);
        self.end();
        self.report()
    }

    fn end(&mut self) {
        self.shared.shutdown.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for RsiPeer {
    fn drop(&mut self) {
        self.end();
    }
}

struct Controller {
    socket: UdpSocket,
    shared: Arc<Shared>,
    config: RsiPeerConfig,
}

impl Controller {
    fn run(self) {
        let stopped = self.cycles();
        let mut r = lock(&self.shared.report);
        if let Some(why) = stopped {
            r.stopped = Some(why);
        }
        drop(r);
        *lock(&self.shared.done) = Some(Instant::now());
        self.shared.done_changed.notify_all();
    }

    /// Runs the RSI context; the reason it stopped the robot, if it did.
    fn cycles(&self) -> Option<String> {
        let c = &self.config;
        let cycle_ms = c.cycle.as_millis() as u64;
        let mut tx = Vec::with_capacity(512);
        let mut rx = vec![0u8; 8192];
        let [a, b, cc] = c.orientation_deg;
        let start = [c.start[0] * 1e3, c.start[1] * 1e3, c.start[2] * 1e3];
        // Set-point (= actual pose), total correction, mm.
        let mut rsol = [start[0], start[1], start[2], a, b, cc];
        let mut total = [0.0f64; 3];
        let mut last_correction = [0.0f64; 3];
        let mut ipoc = c.first_ipoc;
        let mut late = 0u64;
        let mut attached = false;
        let started = Instant::now();
        let mut pacer = Pacer::new(c.cycle);
        let mut overruns = 0;
        let mut faults = c.faults.clone();
        let mut cycle = 0u64;
        loop {
            pacer.wait();
            if self.shared.shutdown.load(Ordering::Acquire) {
                return None;
            }
            // A host that missed cycles: the controller's clock ran on.
            if pacer.overruns != overruns {
                ipoc += (pacer.overruns - overruns) * cycle_ms;
                overruns = pacer.overruns;
                lock(&self.shared.report).overruns = overruns;
            }
            if c.max_cycles.is_some_and(|m| cycle >= m) {
                return None;
            }
            faults.retain(|(at, f)| {
                if *at <= cycle {
                    self.inject(*f);
                    false
                } else {
                    true
                }
            });
            let (drop_answer, corrupt) = {
                let mut f = lock(&self.shared.faults);
                if f.stop {
                    return Some(RSI_OFF.into());
                }
                let d = f.drop > 0;
                let k = f.corrupt > 0;
                f.drop = f.drop.saturating_sub(1);
                f.corrupt = f.corrupt.saturating_sub(1);
                (d, k)
            };
            if !attached && started.elapsed() > c.connect_timeout {
                return Some(format!(
                    "{RSI_TIMEOUT} (no answer from the sensor at {} within {:?})",
                    c.sensor, c.connect_timeout
                ));
            }
            wire::encode_rob(&mut tx, &rsol, &rsol, late, ipoc, c.precision);
            if corrupt {
                // Cut mid-way through RSol: what a damaged datagram looks
                // like to a parser.
                tx.truncate(tx.len() * 2 / 3);
            }
            let sent_at = Instant::now();
            // A send error (nobody listening yet) is the sensor's problem:
            // the cycle simply goes unanswered.
            let _ = self.socket.send_to(&tx, c.sensor);
            cycle += 1;
            {
                let mut r = lock(&self.shared.report);
                r.cycles += 1;
            }
            // Wait for this cycle's answer until the next cycle begins.
            let deadline = pacer.deadline();
            let mut answered = None;
            loop {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                let (n, from) = match rsi::recv_within(&self.socket, &mut rx, deadline - now) {
                    Ok(Some(got)) => got,
                    _ => continue,
                };
                let arrived = Instant::now();
                if from != c.sensor {
                    lock(&self.shared.report).refused += 1;
                    continue;
                }
                match wire::decode_sen(&rx[..n], &c.correction_tag) {
                    Ok(sen) if sen.sen_type == c.sen_type.as_bytes() && sen.ipoc == ipoc => {
                        if drop_answer {
                            // Lost on the way: as if never received.
                            continue;
                        }
                        let k = sen.correction.unwrap_or([0.0; 6]);
                        answered = Some(([k[0], k[1], k[2]], arrived - sent_at));
                        break;
                    }
                    // An answer to an earlier cycle: that cycle is already
                    // counted late; this one is discarded.
                    Ok(sen) if sen.ipoc < ipoc && sen.ipoc >= c.first_ipoc => {}
                    _ => lock(&self.shared.report).refused += 1,
                }
            }
            let applied = match answered {
                Some((k, latency)) => {
                    attached = true;
                    let mut r = lock(&self.shared.report);
                    r.answered += 1;
                    if r.latency_ns.len() < r.latency_ns.capacity() {
                        r.latency_ns.push(latency.as_nanos() as u64);
                    }
                    last_correction = k;
                    k
                }
                None if attached => {
                    late += 1;
                    lock(&self.shared.report).late = late;
                    if late > c.timeout_packets {
                        return Some(format!(
                            "{RSI_TIMEOUT} ({late} late packets, Timeout {})",
                            c.timeout_packets
                        ));
                    }
                    if c.hold_on { last_correction } else { [0.0; 3] }
                }
                None => [0.0; 3],
            };
            // The correction moves the set-point, within POSCORR's limits.
            for i in 0..3 {
                total[i] =
                    (total[i] + applied[i]).clamp(-c.correction_limit_mm, c.correction_limit_mm);
                rsol[i] = start[i] + total[i];
            }
            {
                let mut r = lock(&self.shared.report);
                r.position = [rsol[0] * 1e-3, rsol[1] * 1e-3, rsol[2] * 1e-3];
            }
            ipoc += cycle_ms;
        }
    }

    fn inject(&self, fault: RsiFault) {
        let mut f = lock(&self.shared.faults);
        match fault {
            RsiFault::DropAnswers(n) => f.drop = n,
            RsiFault::ControllerStop => f.stop = true,
            RsiFault::CorruptRob(n) => f.corrupt = n,
        }
    }
}

/// A peer and the RSI adapter on loopback, a thread commanding 10 mm/s
/// along x at the cycle rate, for `cycles` cycles: the peer's report
/// (latency_ns: the controller's send to the answer's arrival).
pub fn loopback_latency(cycles: u64) -> Result<PeerReport> {
    let protocol = RsiProtocol::bind(&RsiConfig::new(SocketAddr::from(([127, 0, 0, 1], 0))))?;
    let sensor = protocol.local_addr()?;
    let start = [0.45, 0.0, 0.35];
    let peer = RsiPeer::start(RsiPeerConfig {
        max_cycles: Some(cycles),
        record: cycles as usize,
        ..RsiPeerConfig::new(sensor, start)
    })?;
    let robot = loopback_robot(start);
    let (mut embodiment, _) = rsi::start(protocol, &robot)?;
    let cycle = rsi::RSI_CYCLE;
    let deadline = Instant::now() + cycle * (cycles as u32 + 250);
    while peer.stopped_at().is_none() && Instant::now() < deadline {
        if embodiment
            .command(&Command::Velocity(nalgebra::Vector3::new(0.01, 0.0, 0.0)))
            .is_err()
        {
            break;
        }
        std::thread::sleep(cycle);
    }
    let _ = embodiment.stop();
    let report = peer.wait(Duration::from_secs(1));
    drop(embodiment);
    Ok(report)
}

/// A robot around `start` for the loopback runs: 0.5 m box, KUKA KR
/// Cartesian limits of the order of its 2 m/s path speed.
pub fn loopback_robot(start: [f64; 3]) -> RobotDescription {
    RobotDescription {
        name: "kr-sim".into(),
        kind: tactile::embodiment::CommandKind::Velocity,
        rate_hz: 250.0,
        limits: tactile::embodiment::Limits {
            max_speed: 0.5,
            max_accel: 5.0,
            max_jerk: 500.0,
        },
        workspace: tactile::embodiment::WorkspaceBox::centred(start, [0.5, 0.5, 0.5]),
        tool_to_base: nalgebra::Rotation3::identity(),
    }
}
