//! A simulated Universal Robots controller's RTDE server (TCP, 30004 on a
//! real robot), script interfaces (the secondary interface, 30002, and
//! optionally the real-time one, 30003) and, optionally, its dashboard
//! server (29999).
//!
//! It speaks RTDE protocol version 2 to any number of clients: protocol
//! and controller version requests, output setups (any variable of UR's
//! list, at a frequency dividing the 500 Hz cycle), input setups (input
//! registers and the other inputs, numbered from 1 on each connection,
//! `IN_USE` when another client has one), start and pause, data packages
//! both ways. Output packages stream at each client's frequency from the
//! controller's 2 ms cycle ([`Pacer`]).
//!
//! The script ports accept a URScript. The peer runs two programs:
//! - the adapter's `tactile_speedl` (recognised by its `def` line):
//!   `speedl` on the twist in `input_double_register_24..29` with the
//!   script's acceleration, `stopl` on command, and `rtde_set_watchdog` on
//!   the counter register with the script's frequency and action: with
//!   `"stop"`, an input not updated within `1/frequency` stops the program
//!   (`runtime_state` STOPPED, the robot decelerates and holds), with
//!   `"pause"` it pauses it (PAUSED);
//! - ur_rtde's `rtde_control` (its RTDEControlInterface's control script):
//!   its register protocol (command in `input_int_register_0`, arguments
//!   in the float registers, ready/done in `output_int_register_0`) for
//!   speedL, speedStop, stopL/stopJ, setWatchdog, kickWatchdog and
//!   stopScript; any other command stops the program with a runtime error
//!   naming it.
//!
//! Any other program is refused (counted), as is any program while the
//! pendant is in local control.
//!
//! Faults ([`RtdeFault`]): a protective stop (`safety_status_bits`
//! IS_PROTECTIVE_STOPPED, the robot halts, the program pauses), an
//! emergency stop, the operator stopping the program, dropped inputs,
//! silent outputs and garbage packages.

use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tactile::Result;
use tactile::clock::monotonic_ns;
use tactile::embodiment::cyclic::CyclicEmbodiment;
use tactile::embodiment::rtde::wire::{self, ControllerVersion, Direction, RtdeType};
use tactile::embodiment::rtde::{self as adapter, RtdeConfig};
use tactile::embodiment::{Command, Embodiment, RobotDescription};

use super::{Pacer, PeerReport};

/// What the simulated controller is and does.
#[derive(Debug, Clone, PartialEq)]
pub struct RtdePeerConfig {
    /// The RTDE server's address (port 0: any).
    pub bind: SocketAddr,
    /// The script port (0: any): the secondary interface (30002 on a
    /// robot), where the adapter sends its program.
    pub script_port: u16,
    /// A second script port, the real-time interface (30003 on a robot,
    /// where ur_rtde sends its control script; 0: any), or none.
    pub realtime_port: Option<u16>,
    /// The dashboard server's port (29999 on a robot; 0: any), or none.
    pub dashboard_port: Option<u16>,
    /// Whether the pendant is in remote control (the dashboard's `is in
    /// remote control`; e-Series run network programs only in remote).
    pub remote_control: bool,
    /// The controller's cycle (e-Series: 2 ms).
    pub cycle: Duration,
    /// The tool's start, base frame, m.
    pub start: [f64; 3],
    /// The tool's orientation, axis-angle rx, ry, rz, rad (held).
    pub orientation: [f64; 3],
    /// The version it reports (5.11.1 e-Series by default).
    pub version: ControllerVersion,
    /// The TCP speed limit it enforces, m/s (UR's default safety
    /// configuration: 1.5 m/s).
    pub max_speed: f64,
    /// End after this many cycles.
    pub max_cycles: Option<u64>,
    /// End once the robot was stopped (program ended or stopped, safety
    /// stop) and has been at rest this long, so clients still see it.
    pub linger: Option<Duration>,
    /// Latencies to record.
    pub record: usize,
    /// Faults at cycles.
    pub faults: Vec<(u64, RtdeFault)>,
}

impl RtdePeerConfig {
    /// On `127.0.0.1`, any ports, the tool at `start` pointing down.
    pub fn new(start: [f64; 3]) -> Self {
        RtdePeerConfig {
            bind: SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 0),
            script_port: 0,
            realtime_port: None,
            dashboard_port: None,
            remote_control: true,
            cycle: Duration::from_millis(2),
            start,
            orientation: [std::f64::consts::PI, 0.0, 0.0],
            version: ControllerVersion {
                major: 5,
                minor: 11,
                bugfix: 1,
                build: 108318,
            },
            max_speed: 1.5,
            max_cycles: None,
            linger: Some(Duration::from_millis(100)),
            record: 0,
            faults: Vec::new(),
        }
    }
}

/// A fault the controller injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtdeFault {
    /// A protective stop: the robot halts, `safety_status_bits` has
    /// IS_PROTECTIVE_STOPPED (and IS_STOPPED_DUE_TO_SAFETY), the program
    /// pauses.
    ProtectiveStop,
    /// An emergency stop (the pendant's button): the robot halts, the
    /// program stops.
    EmergencyStop,
    /// The operator stops the program (runtime_state STOPPED).
    ProgramStop,
    /// Input packages are lost for this many cycles (the watchdog sees
    /// no update).
    DropInputs(u64),
    /// Output packages stop (the controller or the cable died).
    StopStreaming,
    /// Three packages that are not the client's outputs: an unknown
    /// type, a data package of another recipe, a truncated data package.
    Garbage,
}

/// One client's recipes.
#[derive(Debug)]
struct Client {
    id: u64,
    writer: TcpStream,
    outputs: Option<OutputRecipe>,
    /// Input recipes by id - 1: (variable slot, type).
    inputs: Vec<Vec<(Slot, RtdeType)>>,
    started: bool,
    /// When the newest output package went, and whether an input came
    /// since.
    sent_ns: Option<u64>,
    answered: bool,
    dead: bool,
}

#[derive(Debug)]
struct OutputRecipe {
    id: u8,
    vars: Vec<(Slot, RtdeType)>,
    divider: u64,
}

/// Where a variable's value lives.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Slot {
    Timestamp,
    TcpPose,
    TcpSpeed,
    RobotMode,
    SafetyMode,
    SafetyStatusBits,
    RuntimeState,
    RobotStatusBits,
    InInt(usize),
    InDouble(usize),
    OutInt(usize),
    OutDouble(usize),
    /// A fixed value (voltages, temperatures...), each element.
    Const(f64),
    /// An input the peer accepts and ignores (speed slider, outputs...).
    Ignored,
}

fn slot(name: &str) -> Slot {
    let reg = |p: &str| name.strip_prefix(p).and_then(|n| n.parse::<usize>().ok());
    if let Some(n) = reg("input_int_register_") {
        return Slot::InInt(n);
    }
    if let Some(n) = reg("input_double_register_") {
        return Slot::InDouble(n);
    }
    if let Some(n) = reg("output_int_register_") {
        return Slot::OutInt(n);
    }
    if let Some(n) = reg("output_double_register_") {
        return Slot::OutDouble(n);
    }
    match name {
        "timestamp" => Slot::Timestamp,
        "actual_TCP_pose" | "target_TCP_pose" => Slot::TcpPose,
        "actual_TCP_speed" | "target_TCP_speed" => Slot::TcpSpeed,
        "robot_mode" => Slot::RobotMode,
        "safety_mode" | "safety_status" => Slot::SafetyMode,
        "safety_status_bits" => Slot::SafetyStatusBits,
        "runtime_state" => Slot::RuntimeState,
        "robot_status_bits" => Slot::RobotStatusBits,
        "speed_scaling" | "target_speed_fraction" | "speed_slider_fraction" => Slot::Const(1.0),
        "actual_main_voltage" | "actual_robot_voltage" | "actual_joint_voltage" => {
            Slot::Const(48.0)
        }
        "joint_temperatures" => Slot::Const(30.0),
        // JOINT_RUNNING_MODE.
        "joint_mode" => Slot::Const(253.0),
        _ => Slot::Ignored,
    }
}

/// A program the peer runs: the adapter's, or ur_rtde's control script.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Program {
    /// The acceleration of the motion it runs (speedl's, or a stop's
    /// deceleration), m/s².
    accel: f64,
    /// `rtde_set_watchdog`, once the program has called it.
    watchdog: Option<Watchdog>,
    script: Script,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Script {
    /// The adapter's `tactile_speedl`.
    Tactile,
    /// ur_rtde's `rtde_control` (its `rtde_control.script`).
    UrRtde(UrRtde),
}

/// ur_rtde's control script's state: its main loop reads the command in
/// `input_int_register_<off>`, its arguments in the float registers from
/// `input_double_register_<off>`, and answers in `output_int_register_<off>`
/// (1 ready for a command, 2 done with it).
#[derive(Debug, Clone, Copy, PartialEq)]
struct UrRtde {
    /// The register offset it was sent with (0, or 24 with
    /// FLAG_UPPER_RANGE_REGISTERS).
    int_offset: usize,
    float_offset: usize,
    /// A one-shot command is being executed (or was, until the host
    /// clears the command register).
    executing: bool,
    /// Its `speed_thread` runs: `speedl(target, a, t)` over and over until
    /// speedStop, stopL/J or the script ends.
    speeding: bool,
    target: [f64; 3],
    /// A blocking stop (`stopl(a)`) in progress: `done` is written once
    /// the robot is at rest.
    stopping: bool,
}

/// ur_rtde's command ids (its `RTDE::RobotCommand::Type`, the script's
/// `process_cmd`).
mod ur_rtde_cmd {
    pub const NO_CMD: i32 = 0;
    pub const SPEEDL: i32 = 10;
    pub const SPEED_STOP: i32 = 15;
    pub const STOPL: i32 = 33;
    pub const STOPJ: i32 = 34;
    pub const SET_WATCHDOG: i32 = 35;
    pub const WATCHDOG: i32 = 99;
    pub const STOP_SCRIPT: i32 = 255;
    /// The commands its main loop runs every cycle (the script's
    /// `if cmd == 24 or cmd == 11 or ...` line), as opposed to once.
    pub const CONTINUOUS: [i32; 16] =
        [24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71];
    /// The script's answers in `output_int_register_<off>`.
    pub const READY: i32 = 1;
    pub const DONE: i32 = 2;
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Watchdog {
    register: usize,
    period: Duration,
    stop: bool,
}

struct State {
    config: RtdePeerConfig,
    timestamp: f64,
    pose: [f64; 6],
    velocity: [f64; 3],
    robot_mode: i32,
    safety_mode: i32,
    safety_bits: u32,
    runtime_state: u32,
    in_int: [i32; 48],
    in_double: [f64; 48],
    out_int: [i32; 48],
    out_double: [f64; 48],
    /// Which client writes each input register (IN_USE for others).
    int_owner: [u64; 48],
    double_owner: [u64; 48],
    program: Option<Program>,
    watchdog_updated: Instant,
    clients: Vec<Client>,
    next_client: u64,
    report: PeerReport,
    stopped_at: Option<Instant>,
    drop_inputs_until: u64,
    streaming: bool,
    garbage: bool,
    tx: Vec<u8>,
}

struct Shared {
    state: Mutex<State>,
    shutdown: AtomicBool,
    done: AtomicBool,
}

fn lock(s: &Shared) -> MutexGuard<'_, State> {
    s.state.lock().unwrap_or_else(|p| p.into_inner())
}

/// A running simulated controller (see the module docs).
pub struct RtdePeer {
    addr: SocketAddr,
    script_addr: SocketAddr,
    realtime_addr: Option<SocketAddr>,
    dashboard_addr: Option<SocketAddr>,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for RtdePeer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RtdePeer")
            .field("addr", &self.addr)
            .field("script_addr", &self.script_addr)
            .finish_non_exhaustive()
    }
}

fn io(what: &'static str, e: std::io::Error) -> tactile::Error {
    tactile::Error::Link {
        embodiment: "rtde peer",
        peer: what.into(),
        reason: e.to_string(),
    }
}

impl RtdePeer {
    /// Binds both ports and starts the controller's cycle.
    pub fn start(config: RtdePeerConfig) -> Result<Self> {
        let rtde = TcpListener::bind(config.bind).map_err(|e| io("binding the RTDE port", e))?;
        let script = TcpListener::bind(SocketAddr::new(config.bind.ip(), config.script_port))
            .map_err(|e| io("binding the script port", e))?;
        let bind_opt = |port: Option<u16>, what: &'static str| {
            port.map(|p| TcpListener::bind(SocketAddr::new(config.bind.ip(), p)))
                .transpose()
                .map_err(|e| io(what, e))
        };
        let realtime = bind_opt(config.realtime_port, "binding the real-time script port")?;
        let dashboard = bind_opt(config.dashboard_port, "binding the dashboard port")?;
        let addr = rtde.local_addr().map_err(|e| io("RTDE port", e))?;
        let script_addr = script.local_addr().map_err(|e| io("script port", e))?;
        let local = |l: &Option<TcpListener>| {
            l.as_ref()
                .map(|l| l.local_addr())
                .transpose()
                .map_err(|e| io("listener address", e))
        };
        let realtime_addr = local(&realtime)?;
        let dashboard_addr = local(&dashboard)?;
        for l in [
            Some(&rtde),
            Some(&script),
            realtime.as_ref(),
            dashboard.as_ref(),
        ]
        .into_iter()
        .flatten()
        {
            l.set_nonblocking(true)
                .map_err(|e| io("listener non-blocking", e))?;
        }
        let mut pose = [0.0; 6];
        pose[..3].copy_from_slice(&config.start);
        pose[3..].copy_from_slice(&config.orientation);
        let record = config.record;
        let state = State {
            timestamp: 0.0,
            pose,
            velocity: [0.0; 3],
            robot_mode: adapter::ROBOT_MODE_RUNNING,
            safety_mode: 1,
            safety_bits: 1,
            runtime_state: 1,
            in_int: [0; 48],
            in_double: [0.0; 48],
            out_int: [0; 48],
            out_double: [0.0; 48],
            int_owner: [0; 48],
            double_owner: [0; 48],
            program: None,
            watchdog_updated: Instant::now(),
            clients: Vec::new(),
            next_client: 1,
            report: PeerReport {
                position: config.start,
                latency_ns: Vec::with_capacity(record),
                ..PeerReport::default()
            },
            stopped_at: None,
            drop_inputs_until: 0,
            streaming: true,
            garbage: false,
            tx: Vec::with_capacity(4096),
            config,
        };
        let shared = Arc::new(Shared {
            state: Mutex::new(state),
            shutdown: AtomicBool::new(false),
            done: AtomicBool::new(false),
        });
        let mut threads = Vec::new();
        let s = shared.clone();
        threads.push(spawn("rtde-peer-cycle", move || controller(&s))?);
        let s = shared.clone();
        threads.push(spawn("rtde-peer-accept", move || accept_rtde(&s, rtde))?);
        let s = shared.clone();
        threads.push(spawn("rtde-peer-script", move || {
            accept_script(&s, script)
        })?);
        if let Some(l) = realtime {
            let s = shared.clone();
            threads.push(spawn("rtde-peer-realtime", move || accept_script(&s, l))?);
        }
        if let Some(l) = dashboard {
            let s = shared.clone();
            threads.push(spawn("rtde-peer-dashboard", move || {
                accept_dashboard(&s, l)
            })?);
        }
        Ok(RtdePeer {
            addr,
            script_addr,
            realtime_addr,
            dashboard_addr,
            shared,
            threads,
        })
    }

    /// The RTDE server's address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The script port's address.
    pub fn script_addr(&self) -> SocketAddr {
        self.script_addr
    }

    /// The real-time interface's script port, if it serves one.
    pub fn realtime_addr(&self) -> Option<SocketAddr> {
        self.realtime_addr
    }

    /// The dashboard server's address, if it serves one.
    pub fn dashboard_addr(&self) -> Option<SocketAddr> {
        self.dashboard_addr
    }

    /// The adapter's spec for this peer: `HOST:PORT,script=PORT`.
    pub fn spec(&self) -> String {
        format!("{},script={}", self.addr, self.script_addr.port())
    }

    /// The report so far.
    pub fn report(&self) -> PeerReport {
        lock(&self.shared).report.clone()
    }

    /// Injects `fault` at the next cycle.
    pub fn inject(&self, fault: RtdeFault) {
        let mut s = lock(&self.shared);
        let at = s.report.cycles + 1;
        s.config.faults.push((at, fault));
    }

    /// When the controller stopped the robot, if it has.
    pub fn stopped_at(&self) -> Option<Instant> {
        lock(&self.shared).stopped_at
    }

    /// Waits until the controller ended (max cycles, or the robot stopped
    /// and lingered) or `timeout`, then ends it: the report.
    pub fn wait(mut self, timeout: Duration) -> PeerReport {
        let deadline = Instant::now() + timeout;
        while !self.shared.done.load(Ordering::Acquire) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(2));
        }
        self.end();
        lock(&self.shared).report.clone()
    }

    fn end(&mut self) {
        self.shared.shutdown.store(true, Ordering::Release);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for RtdePeer {
    fn drop(&mut self) {
        self.end();
    }
}

fn spawn(name: &str, f: impl FnOnce() + Send + 'static) -> Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(|_| tactile::Error::Internal("cannot start an RTDE peer thread"))
}

/// The controller's cycle: faults, the program, the robot, the outputs.
fn controller(shared: &Shared) {
    let cycle = lock(shared).config.cycle;
    let mut pacer = Pacer::new(cycle);
    let mut cycles: u64 = 0;
    while !shared.shutdown.load(Ordering::Acquire) {
        pacer.wait();
        cycles += 1;
        let mut s = lock(shared);
        let s = &mut *s;
        // The cycles this thread overslept (descheduled) are not sent, but
        // the robot and the controller's clock ran through them: a robot
        // that lost them would fall behind the host's v*t.
        let skipped = pacer.overruns - s.report.overruns;
        s.report.overruns = pacer.overruns;
        let dt = cycle.as_secs_f64() * (1 + skipped) as f64;
        let now = Instant::now();
        // Faults due.
        let mut k = 0;
        while k < s.config.faults.len() {
            if s.config.faults[k].0 <= cycles {
                let (_, f) = s.config.faults.remove(k);
                apply_fault(s, f, cycles, now);
            } else {
                k += 1;
            }
        }
        // The program.
        let mut target = [0.0; 3];
        let mut accel = 2.5;
        if let Some(p) = s.program {
            accel = p.accel;
            if s.runtime_state == adapter::RUNTIME_PLAYING {
                if let Some(w) = p.watchdog
                    && now.duration_since(s.watchdog_updated) > w.period
                {
                    let ms = now.duration_since(s.watchdog_updated).as_secs_f64() * 1e3;
                    s.runtime_state = if w.stop { 1 } else { 4 };
                    stop(
                        s,
                        now,
                        format!(
                            "RTDE watchdog: input_int_register_{} not updated for {ms:.1} ms \
                             (minimum frequency {:.1} Hz): program {}",
                            w.register,
                            1.0 / w.period.as_secs_f64(),
                            if w.stop { "stopped" } else { "paused" }
                        ),
                    );
                } else {
                    match p.script {
                        Script::Tactile => run_tactile(s, now, &mut target),
                        Script::UrRtde(u) => {
                            let (t, a) = run_ur_rtde(s, p, u, now);
                            target = t;
                            accel = a;
                        }
                    }
                }
            }
        }
        // The robot: speedl's ramp to the target at the script's
        // acceleration, the TCP speed limit; safety stops halt it.
        if s.safety_bits & !0b11 != 0 {
            s.velocity = [0.0; 3];
        } else {
            let dv: [f64; 3] = std::array::from_fn(|i| target[i] - s.velocity[i]);
            let n = norm(dv);
            let max = accel * dt;
            let scale = if n > max { max / n } else { 1.0 };
            for (v, d) in s.velocity.iter_mut().zip(dv) {
                *v += d * scale;
            }
            let speed = norm(s.velocity);
            if speed > s.config.max_speed {
                for v in &mut s.velocity {
                    *v *= s.config.max_speed / speed;
                }
            }
            if speed < 1e-12 {
                s.velocity = [0.0; 3];
            }
        }
        for (p, v) in s.pose.iter_mut().zip(s.velocity) {
            *p += v * dt;
        }
        s.timestamp += dt;
        s.report.cycles = cycles;
        s.report.position = [s.pose[0], s.pose[1], s.pose[2]];
        if s.streaming {
            send_outputs(s, cycles);
        }
        let at_rest = norm(s.velocity) == 0.0;
        let end = s.config.max_cycles.is_some_and(|m| cycles >= m)
            || matches!((s.stopped_at, s.config.linger), (Some(t), Some(l)) if at_rest && now.duration_since(t) >= l);
        if end {
            break;
        }
    }
    shared.done.store(true, Ordering::Release);
}

/// One cycle of the adapter's `tactile_speedl`: the velocity it commands.
fn run_tactile(s: &mut State, now: Instant, target: &mut [f64; 3]) {
    match s.in_int[25] {
        wire::COMMAND_EXIT => {
            if norm(s.velocity) == 0.0 {
                s.out_int[24] = wire::SCRIPT_EXITED;
                s.runtime_state = 1;
                s.program = None;
                stop(
                    s,
                    now,
                    "tactile_speedl ended: the host's exit command".into(),
                );
            }
        }
        wire::COMMAND_RUN => {
            s.out_int[24] = wire::SCRIPT_RUNNING;
            target.copy_from_slice(&s.in_double[24..27]);
        }
        _ => s.out_int[24] = wire::SCRIPT_HELD,
    }
}

/// One pass of ur_rtde's control script's main loop (one `sync()`, one
/// cycle): the TCP velocity its motion aims at and the acceleration.
/// The commands the peer runs are speedL, speedStop, stopL/stopJ,
/// setWatchdog, kickWatchdog and stopScript; any other ends the program
/// with a runtime error saying so, rather than pretending to run it.
fn run_ur_rtde(s: &mut State, p: Program, u: UrRtde, now: Instant) -> ([f64; 3], f64) {
    use ur_rtde_cmd::*;
    let (io, fo) = (u.int_offset, u.float_offset);
    let mut u = u;
    let mut p = p;
    let cmd = s.in_int[io];
    let mut refused = None;
    if u.stopping {
        // Blocked in `stopl(a)`: the loop reads nothing until at rest.
        if norm(s.velocity) == 0.0 {
            u.stopping = false;
            s.out_int[io] = DONE;
        }
    } else if CONTINUOUS.contains(&cmd) {
        if cmd == SPEEDL {
            let xd = &s.in_double[fo..fo + 8];
            if xd[3..6].iter().any(|w| *w != 0.0) {
                refused = Some(format!(
                    "speedL with an angular velocity {:?} rad/s: the peer holds the \
                     tool's orientation and does not simulate it",
                    &xd[3..6]
                ));
            } else {
                u.target = [xd[0], xd[1], xd[2]];
                // read_input_float_reg(6): speedl's acceleration.
                if xd[6].is_finite() && xd[6] > 0.0 {
                    p.accel = xd[6];
                }
                u.speeding = true;
            }
        } else {
            refused = Some(format!("ur_rtde command {cmd}"));
        }
        s.out_int[io] = READY;
    } else if cmd == NO_CMD {
        u.executing = false;
        s.out_int[io] = READY;
    } else if !u.executing {
        u.executing = true;
        match cmd {
            SPEED_STOP | STOPL | STOPJ => {
                // read_input_float_reg(0): the deceleration; `done` once
                // the robot is at rest (stopl blocks the loop).
                let a = s.in_double[fo];
                if a.is_finite() && a > 0.0 {
                    p.accel = a;
                }
                u.speeding = false;
                u.stopping = true;
            }
            SET_WATCHDOG => {
                let hz = s.in_double[fo];
                if hz.is_finite() && hz > 0.0 {
                    // rtde_set_watchdog("input_int_register_<off>", hz, "stop")
                    p.watchdog = Some(Watchdog {
                        register: io,
                        period: Duration::from_secs_f64(1.0 / hz),
                        stop: true,
                    });
                    s.watchdog_updated = now;
                }
                s.out_int[io] = DONE;
            }
            // process_cmd has no branch for it: only the register write
            // matters (it feeds the watchdog).
            WATCHDOG => s.out_int[io] = DONE,
            STOP_SCRIPT => {
                // "Received stop script!": the loop ends, so does the program.
                u.speeding = false;
                s.runtime_state = 1;
                s.program = Some(Program {
                    script: Script::UrRtde(u),
                    ..p
                });
                stop(s, now, "rtde_control ended: ur_rtde's stopScript".into());
                return ([0.0; 3], p.accel);
            }
            _ => refused = Some(format!("ur_rtde command {cmd}")),
        }
    }
    if let Some(what) = refused {
        // A runtime error on the controller: the program stops.
        u.speeding = false;
        s.runtime_state = 1;
        s.report.refused += 1;
        stop(
            s,
            now,
            format!("rtde_control stopped: the peer does not run {what}"),
        );
    }
    let target = if u.speeding { u.target } else { [0.0; 3] };
    s.program = Some(Program {
        script: Script::UrRtde(u),
        ..p
    });
    (target, p.accel)
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn stop(s: &mut State, now: Instant, why: String) {
    if s.report.stopped.is_none() {
        s.report.stopped = Some(why);
        s.stopped_at = Some(now);
    }
}

fn apply_fault(s: &mut State, f: RtdeFault, cycles: u64, now: Instant) {
    match f {
        RtdeFault::ProtectiveStop => {
            // IS_PROTECTIVE_STOPPED | IS_STOPPED_DUE_TO_SAFETY; the
            // program pauses.
            s.safety_bits = 1 << 2 | 1 << 10;
            s.safety_mode = 3;
            if s.runtime_state == adapter::RUNTIME_PLAYING {
                s.runtime_state = 4;
            }
            stop(s, now, "PROTECTIVE_STOP: protective stop (C153)".into());
        }
        RtdeFault::EmergencyStop => {
            // IS_ROBOT_EMERGENCY_STOPPED | IS_EMERGENCY_STOPPED.
            s.safety_bits = 1 << 6 | 1 << 7 | 1 << 10;
            s.safety_mode = 7;
            s.runtime_state = 1;
            s.program = None;
            stop(
                s,
                now,
                "ROBOT_EMERGENCY_STOP: emergency stop pressed".into(),
            );
        }
        RtdeFault::ProgramStop => {
            s.runtime_state = 1;
            s.program = None;
            stop(s, now, "program stopped by the operator".into());
        }
        RtdeFault::DropInputs(n) => s.drop_inputs_until = cycles + n,
        RtdeFault::StopStreaming => {
            s.streaming = false;
            stop(s, now, "the controller stopped streaming".into());
        }
        RtdeFault::Garbage => s.garbage = true,
    }
}

/// Writes each started client's output package (and, once, garbage).
fn send_outputs(s: &mut State, cycles: u64) {
    let garbage = std::mem::take(&mut s.garbage);
    let mut clients = std::mem::take(&mut s.clients);
    for c in clients.iter_mut().filter(|c| c.started && !c.dead) {
        let Some(recipe) = &c.outputs else { continue };
        if cycles % recipe.divider != 0 {
            continue;
        }
        s.tx.clear();
        if garbage {
            wire::write_package(&mut s.tx, b'Z', |b| b.extend_from_slice(&[0xde, 0xad]));
            wire::write_package(&mut s.tx, wire::DATA_PACKAGE, |b| {
                b.push(recipe.id.wrapping_add(100));
                b.extend_from_slice(&[0; 16]);
            });
            wire::write_package(&mut s.tx, wire::DATA_PACKAGE, |b| {
                b.push(recipe.id);
                b.extend_from_slice(&[0; 5]);
            });
        }
        let (id, vars) = (recipe.id, &recipe.vars);
        let mut tx = std::mem::take(&mut s.tx);
        wire::write_package(&mut tx, wire::DATA_PACKAGE, |b| {
            b.push(id);
            for (slot, ty) in vars {
                write_value(s, *slot, *ty, b);
            }
        });
        if c.inputs.iter().any(|r| !r.is_empty()) && c.sent_ns.is_some() && !c.answered {
            s.report.late += 1;
        }
        c.sent_ns = Some(monotonic_ns());
        c.answered = false;
        if c.writer.write_all(&tx).is_err() {
            // A client that cannot keep up is disconnected, as the
            // controller does.
            c.dead = true;
            let _ = c.writer.shutdown(std::net::Shutdown::Both);
        }
        s.tx = tx;
    }
    s.clients = clients;
}

fn write_value(s: &State, slot: Slot, ty: RtdeType, b: &mut Vec<u8>) {
    let robot_status = 1 | u32::from(s.runtime_state == adapter::RUNTIME_PLAYING) << 1;
    let mut values = [0.0f64; 6];
    let n = match ty {
        RtdeType::Vector6d | RtdeType::Vector6Int32 | RtdeType::Vector6Uint32 => 6,
        RtdeType::Vector3d => 3,
        _ => 1,
    };
    match slot {
        Slot::Timestamp => values[0] = s.timestamp,
        Slot::TcpPose => values = s.pose,
        Slot::TcpSpeed => values[..3].copy_from_slice(&s.velocity),
        Slot::RobotMode => values[0] = f64::from(s.robot_mode),
        Slot::SafetyMode => values[0] = f64::from(s.safety_mode),
        Slot::SafetyStatusBits => values[0] = f64::from(s.safety_bits),
        Slot::RuntimeState => values[0] = f64::from(s.runtime_state),
        Slot::RobotStatusBits => values[0] = f64::from(robot_status),
        Slot::InInt(i) => values[0] = f64::from(s.in_int.get(i).copied().unwrap_or(0)),
        Slot::InDouble(i) => values[0] = s.in_double.get(i).copied().unwrap_or(0.0),
        Slot::OutInt(i) => values[0] = f64::from(s.out_int.get(i).copied().unwrap_or(0)),
        Slot::OutDouble(i) => values[0] = s.out_double.get(i).copied().unwrap_or(0.0),
        Slot::Const(c) => values = [c; 6],
        Slot::Ignored => {}
    }
    for &v in &values[..n] {
        match ty {
            RtdeType::Bool | RtdeType::Uint8 => b.push(v as u8),
            RtdeType::Uint32 | RtdeType::Vector6Uint32 => {
                b.extend_from_slice(&(v as u32).to_be_bytes())
            }
            RtdeType::Int32 | RtdeType::Vector6Int32 => {
                b.extend_from_slice(&(v as i32).to_be_bytes())
            }
            RtdeType::Uint64 => b.extend_from_slice(&(v as u64).to_be_bytes()),
            RtdeType::Double | RtdeType::Vector3d | RtdeType::Vector6d => {
                b.extend_from_slice(&v.to_be_bytes())
            }
        }
    }
}

fn accept_rtde(shared: &Arc<Shared>, listener: TcpListener) {
    let mut conns = Vec::new();
    while !shared.shutdown.load(Ordering::Acquire) && !shared.done.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, _)) => {
                let s = shared.clone();
                if let Ok(t) = spawn("rtde-peer-client", move || serve(&s, stream)) {
                    conns.push(t);
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    for t in conns {
        let _ = t.join();
    }
}

/// One RTDE client's connection: its requests and input packages.
fn serve(shared: &Shared, stream: TcpStream) {
    let _ = stream.set_nodelay(true);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(20)));
    let _ = stream.set_nonblocking(false);
    let Ok(writer) = stream.try_clone() else {
        return;
    };
    let _ = writer.set_write_timeout(Some(Duration::from_millis(50)));
    let id = {
        let mut s = lock(shared);
        let id = s.next_client;
        s.next_client += 1;
        s.clients.push(Client {
            id,
            writer,
            outputs: None,
            inputs: Vec::new(),
            started: false,
            sent_ns: None,
            answered: true,
            dead: false,
        });
        id
    };
    let mut stream = stream;
    let mut rx = vec![0u8; 1 << 17];
    let mut filled = 0;
    let mut reply = Vec::with_capacity(4096);
    'conn: while !shared.shutdown.load(Ordering::Acquire) && !shared.done.load(Ordering::Acquire) {
        match stream.read(&mut rx[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => continue,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(_) => break,
        }
        let arrived = monotonic_ns();
        let mut at = 0;
        loop {
            match wire::split_package(&rx[at..filled]) {
                Ok(Some((kind, payload, used))) => {
                    reply.clear();
                    let mut s = lock(shared);
                    handle(&mut s, id, kind, payload, arrived, &mut reply);
                    if !reply.is_empty()
                        && let Some(c) = s.clients.iter_mut().find(|c| c.id == id)
                        && c.writer.write_all(&reply).is_err()
                    {
                        break 'conn;
                    }
                    at += used;
                }
                Ok(None) => break,
                Err(_) => {
                    // Lost framing: the controller closes the connection.
                    lock(shared).report.refused += 1;
                    break 'conn;
                }
            }
        }
        rx.copy_within(at..filled, 0);
        filled -= at;
        if filled == rx.len() {
            break;
        }
    }
    let mut s = lock(shared);
    let s = &mut *s;
    s.clients.retain(|c| c.id != id);
    for o in s.int_owner.iter_mut().chain(s.double_owner.iter_mut()) {
        if *o == id {
            *o = 0;
        }
    }
}

fn handle(s: &mut State, id: u64, kind: u8, payload: &[u8], arrived: u64, reply: &mut Vec<u8>) {
    let Some(ci) = s.clients.iter().position(|c| c.id == id) else {
        return;
    };
    match kind {
        wire::REQUEST_PROTOCOL_VERSION => {
            // Version 1 (no recipe ids) is not served.
            let ok = payload.len() >= 2
                && u16::from_be_bytes([payload[0], payload[1]]) == wire::PROTOCOL_VERSION;
            wire::write_package(reply, kind, |b| b.push(u8::from(ok)));
        }
        wire::GET_URCONTROL_VERSION => s.config.version.write(reply),
        wire::SETUP_OUTPUTS => {
            let Ok((frequency, names)) = wire::parse_setup_outputs(payload) else {
                s.report.refused += 1;
                wire::write_package(reply, kind, |b| b.push(0));
                return;
            };
            let mut vars = Vec::with_capacity(names.len());
            let mut types = Vec::with_capacity(names.len());
            for n in &names {
                match wire::variable(n) {
                    Some((ty, _)) => {
                        vars.push((slot(n), ty));
                        types.push(ty.name());
                    }
                    None => types.push("NOT_FOUND"),
                }
            }
            let base = 1.0 / s.config.cycle.as_secs_f64();
            let ok = vars.len() == names.len() && frequency > 0.0 && frequency <= base;
            let rid = if ok { 1 } else { 0 };
            if ok {
                s.clients[ci].outputs = Some(OutputRecipe {
                    id: rid,
                    vars,
                    divider: ((base / frequency).round() as u64).max(1),
                });
            }
            wire::write_package(reply, kind, |b| {
                b.push(rid);
                b.extend_from_slice(types.join(",").as_bytes());
            });
        }
        wire::SETUP_INPUTS => {
            let Ok(names) = wire::parse_setup_inputs(payload) else {
                s.report.refused += 1;
                wire::write_package(reply, kind, |b| b.push(0));
                return;
            };
            let mut vars = Vec::with_capacity(names.len());
            let mut types = Vec::with_capacity(names.len());
            for n in &names {
                let owner = match slot(n) {
                    Slot::InInt(i) => s.int_owner.get(i).copied(),
                    Slot::InDouble(i) => s.double_owner.get(i).copied(),
                    _ => Some(0),
                };
                match wire::variable(n) {
                    Some((ty, Direction::Input)) if owner.is_some_and(|o| o == 0 || o == id) => {
                        vars.push((slot(n), ty));
                        types.push(ty.name());
                    }
                    Some((_, Direction::Input)) => types.push("IN_USE"),
                    _ => types.push("NOT_FOUND"),
                }
            }
            let ok = vars.len() == names.len() && !vars.is_empty();
            let mut rid = 0u8;
            if ok && s.clients[ci].inputs.len() < 255 {
                for (sl, _) in &vars {
                    match *sl {
                        Slot::InInt(i) => s.int_owner[i] = id,
                        Slot::InDouble(i) => s.double_owner[i] = id,
                        _ => {}
                    }
                }
                s.clients[ci].inputs.push(vars);
                // Input recipes are numbered from 1 on each connection,
                // apart from the output recipe (ur_rtde's control
                // interface sends its 19 input recipes by the ids 1..19
                // it expects a controller to give them).
                rid = s.clients[ci].inputs.len() as u8;
            }
            wire::write_package(reply, kind, |b| {
                b.push(rid);
                b.extend_from_slice(types.join(",").as_bytes());
            });
        }
        wire::START => {
            let c = &mut s.clients[ci];
            let ok = c.outputs.is_some() || !c.inputs.is_empty();
            c.started = ok;
            wire::write_package(reply, kind, |b| b.push(u8::from(ok)));
        }
        wire::PAUSE => {
            s.clients[ci].started = false;
            wire::write_package(reply, kind, |b| b.push(1));
        }
        wire::DATA_PACKAGE => input_package(s, ci, payload, arrived),
        wire::TEXT_MESSAGE => {}
        _ => s.report.refused += 1,
    }
}

fn input_package(s: &mut State, ci: usize, payload: &[u8], arrived: u64) {
    if s.report.cycles < s.drop_inputs_until {
        // Lost on the way.
        return;
    }
    let Some((&rid, values)) = payload.split_first() else {
        s.report.refused += 1;
        return;
    };
    let Some(recipe) = (rid as usize)
        .checked_sub(1)
        .and_then(|i| s.clients[ci].inputs.get(i))
    else {
        s.report.refused += 1;
        return;
    };
    let size: usize = recipe.iter().map(|(_, t)| t.size()).sum();
    if values.len() != size || !s.clients[ci].started {
        s.report.refused += 1;
        return;
    }
    let mut r = wire::Reader::new(wire::DATA_PACKAGE, values);
    let watched = s.program.and_then(|p| p.watchdog).map(|w| w.register);
    let mut watched_updated = false;
    for (slot, ty) in recipe {
        match (*slot, *ty) {
            (Slot::InInt(i), RtdeType::Int32) => {
                s.in_int[i] = r.i32().unwrap_or(0);
                watched_updated |= watched == Some(i);
            }
            (Slot::InDouble(i), RtdeType::Double) => {
                let v = r.f64().unwrap_or(0.0);
                s.in_double[i] = if v.is_finite() { v } else { 0.0 };
            }
            (_, ty) => {
                let _ = r.take(ty.size());
            }
        }
    }
    if watched_updated {
        s.watchdog_updated = Instant::now();
    }
    let c = &mut s.clients[ci];
    if let Some(sent) = c.sent_ns
        && !c.answered
    {
        c.answered = true;
        s.report.answered += 1;
        if s.report.latency_ns.len() < s.config.record {
            s.report.latency_ns.push(arrived.saturating_sub(sent));
        }
    }
}

/// Serves each connection of `listener` on its own thread (`name`) with
/// `serve`, until the peer ends; then waits for them.
fn accept_each(
    shared: &Arc<Shared>,
    listener: TcpListener,
    name: &str,
    serve: fn(&Shared, TcpStream),
) {
    let mut conns = Vec::new();
    while !shared.shutdown.load(Ordering::Acquire) && !shared.done.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, _)) => {
                let s = shared.clone();
                if let Ok(t) = spawn(name, move || serve(&s, stream)) {
                    conns.push(t);
                }
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    for t in conns {
        let _ = t.join();
    }
}

/// A script port (the secondary or the real-time interface): each
/// connection on its own thread, programs run as they arrive.
fn accept_script(shared: &Arc<Shared>, listener: TcpListener) {
    accept_each(shared, listener, "rtde-peer-script-client", read_scripts);
}

/// Reads programs from one script connection. The controller takes a
/// program once its text is complete: the peer runs the text received so
/// far when it ends with the top-level `end` line and nothing more came
/// for 20 ms (ur_rtde keeps the connection open for later scripts; the
/// adapter closes it).
fn read_scripts(shared: &Shared, mut stream: TcpStream) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(20)));
    let mut text = Vec::with_capacity(64 * 1024);
    let mut chunk = [0u8; 16 * 1024];
    let complete = |t: &[u8]| t.ends_with(b"\nend\n") || t.ends_with(b"\nend");
    while !shared.shutdown.load(Ordering::Acquire) && !shared.done.load(Ordering::Acquire) {
        match stream.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => {
                text.extend_from_slice(&chunk[..n]);
                // 1 MB without a complete program: not a program.
                if text.len() > 1 << 20 {
                    lock(shared).report.refused += 1;
                    return;
                }
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                if complete(&text) {
                    run_script(&mut lock(shared), &String::from_utf8_lossy(&text));
                    text.clear();
                }
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(_) => break,
        }
    }
    if !text.is_empty() {
        run_script(&mut lock(shared), &String::from_utf8_lossy(&text));
    }
}

/// Runs a URScript the way the peer can: the adapter's program or
/// ur_rtde's control script, else nothing (counted as refused). As on an
/// e-Series, a network program runs only in remote control, on a powered,
/// running robot without a safety stop; a new program replaces the
/// running one.
fn run_script(s: &mut State, text: &str) {
    match parse_program(text) {
        Some(p)
            if s.safety_bits & !0b11 == 0
                && s.robot_mode == adapter::ROBOT_MODE_RUNNING
                && s.config.remote_control =>
        {
            match p.script {
                Script::Tactile => s.out_int[24] = wire::SCRIPT_HELD,
                Script::UrRtde(u) => {
                    // reset_async_progress() then signal_ready().
                    s.out_int[u.int_offset + 2] = 65536;
                    s.out_int[u.int_offset] = ur_rtde_cmd::READY;
                }
            }
            s.program = Some(p);
            s.runtime_state = adapter::RUNTIME_PLAYING;
            s.watchdog_updated = Instant::now();
        }
        _ => s.report.refused += 1,
    }
}

/// The program's parameters: for the adapter's, `speedl`'s acceleration
/// and the watchdog call; for ur_rtde's, its register offsets.
fn parse_program(text: &str) -> Option<Program> {
    let body = text.trim_start();
    if body.starts_with("def rtde_control():") {
        return parse_ur_rtde(text);
    }
    if !body.starts_with("def tactile_speedl():") {
        return None;
    }
    let args = |call: &str| -> Option<Vec<String>> {
        let at = text.find(call)? + call.len();
        let end = at + text[at..].find(')')?;
        Some(
            text[at..end]
                .split(',')
                .map(|a| a.trim().trim_matches('"').to_owned())
                .collect(),
        )
    };
    // A call, not the `def tactile_speedl():` line.
    let speedl = args(" speedl(")?;
    let accel: f64 = speedl.get(1)?.parse().ok()?;
    let watchdog = match args(" rtde_set_watchdog(") {
        Some(a) if a.len() >= 2 => {
            let register: usize = a[0].strip_prefix("input_int_register_")?.parse().ok()?;
            let hz: f64 = a[1].parse().ok()?;
            let action = a.get(2).map(|s| s.to_ascii_lowercase());
            match action.as_deref() {
                Some("ignore") => None,
                a => Some(Watchdog {
                    register,
                    period: Duration::from_secs_f64(1.0 / hz.max(1e-3)),
                    // UR's default action is "pause".
                    stop: a == Some("stop"),
                }),
            }
        }
        _ => None,
    };
    (accel.is_finite() && accel > 0.0).then_some(Program {
        accel,
        watchdog,
        script: Script::Tactile,
    })
}

/// ur_rtde's `rtde_control.script` (1.6.x): recognised by its command
/// dispatcher and its ready/done signals, the register offsets read from
/// its header (`global reg_offset_int = <n>`; ur_rtde injects the number
/// after the `# int register offset` comment).
fn parse_ur_rtde(text: &str) -> Option<Program> {
    for part in [
        "def process_cmd(cmd):",
        "def signal_ready():",
        "def signal_done_with_cmd():",
        "cmd = read_input_integer_reg(0)",
    ] {
        text.contains(part).then_some(())?;
    }
    let offset = |name: &str| -> Option<usize> {
        let at = text.find(name)? + name.len();
        let mut rest = text[at..].trim_start_matches([' ', '\t']);
        if rest.starts_with('#') {
            // The injection comes after the comment's end of line.
            rest = &rest[rest.find('\n')? + 1..];
        }
        let digits: &str = &rest[..rest.find(|c: char| !c.is_ascii_digit())?];
        let n: usize = digits.parse().ok()?;
        // 0..23 or 24..47 (the upper range): room for its 24 registers.
        (n == 0 || n == 24).then_some(n)
    };
    Some(Program {
        accel: 0.5,
        watchdog: None,
        script: Script::UrRtde(UrRtde {
            int_offset: offset("global reg_offset_int =")?,
            float_offset: offset("global reg_offset_float =")?,
            executing: false,
            speeding: false,
            target: [0.0; 3],
            stopping: false,
        }),
    })
}

/// The dashboard server (TCP 29999 on a robot): one thread per client,
/// a line per command, a line per answer.
fn accept_dashboard(shared: &Arc<Shared>, listener: TcpListener) {
    accept_each(shared, listener, "rtde-peer-dashboard-client", dashboard);
}

fn dashboard(shared: &Shared, mut stream: TcpStream) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_nodelay(true);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    if stream
        .write_all(b"Connected: Universal Robots Dashboard Server\n")
        .is_err()
    {
        return;
    }
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    while !shared.shutdown.load(Ordering::Acquire) && !shared.done.load(Ordering::Acquire) {
        match stream.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => continue,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(_) => return,
        }
        while let Some(nl) = buf.iter().position(|&b| b == b'\n') {
            let line = String::from_utf8_lossy(&buf[..nl]).trim().to_owned();
            buf.drain(..=nl);
            let (mut answer, quit) = dashboard_answer(&mut lock(shared), &line);
            answer.push('\n');
            if stream.write_all(answer.as_bytes()).is_err() || quit {
                return;
            }
        }
        if buf.len() > 4096 {
            // No command is that long: not a dashboard client.
            return;
        }
    }
}

/// UR's names of `safety_mode` values (the dashboard's `safetymode` and
/// `safetystatus`).
fn safety_mode_name(mode: i32) -> &'static str {
    match mode {
        1 => "NORMAL",
        2 => "REDUCED",
        3 => "PROTECTIVE_STOP",
        4 => "RECOVERY",
        5 => "SAFEGUARD_STOP",
        6 => "SYSTEM_EMERGENCY_STOP",
        7 => "ROBOT_EMERGENCY_STOP",
        8 => "VIOLATION",
        9 => "FAULT",
        10 => "VALIDATE_JOINT_ID",
        _ => "UNDEFINED_SAFETY_MODE",
    }
}

/// The dashboard server's answer to `line` (UR's "Dashboard Server
/// e-Series" command list), and whether it closes the connection.
fn dashboard_answer(s: &mut State, line: &str) -> (String, bool) {
    let v = s.config.version;
    let playing = s.runtime_state == adapter::RUNTIME_PLAYING;
    let paused = s.runtime_state == 4;
    let now = Instant::now();
    let answer = match line {
        "PolyscopeVersion" => format!(
            "URSoftware {}.{}.{}.{}",
            v.major, v.minor, v.bugfix, v.build
        ),
        "version" => format!("{}.{}.{}.{}", v.major, v.minor, v.bugfix, v.build),
        "get serial number" => SERIAL_NUMBER.into(),
        "get robot model" => "UR5".into(),
        "is in remote control" => s.config.remote_control.to_string(),
        "robotmode" => format!(
            "Robotmode: {}",
            tactile::embodiment::rtde::robot_mode_name(s.robot_mode)
        ),
        "safetymode" => format!("Safetymode: {}", safety_mode_name(s.safety_mode)),
        "safetystatus" => format!("Safetystatus: {}", safety_mode_name(s.safety_mode)),
        "programState" => format!(
            "{} <unnamed>",
            match s.runtime_state {
                2 => "PLAYING",
                4 => "PAUSED",
                _ => "STOPPED",
            }
        ),
        "running" => format!("Program running: {playing}"),
        "get loaded program" => "No program loaded".into(),
        "isProgramSaved" => "false <unnamed>".into(),
        "stop" if s.config.remote_control && (playing || paused) => {
            s.runtime_state = 1;
            stop(s, now, "program stopped from the dashboard server".into());
            "Stopped".into()
        }
        "pause" if s.config.remote_control && playing => {
            s.runtime_state = 4;
            stop(s, now, "program paused from the dashboard server".into());
            "Pausing program".into()
        }
        "stop" | "pause" | "play" => format!("Failed to execute: {line}"),
        "power off" if s.config.remote_control => {
            s.robot_mode = 3;
            s.runtime_state = 1;
            stop(s, now, "powered off from the dashboard server".into());
            "Powering off".into()
        }
        "power on" if s.config.remote_control => {
            if s.robot_mode == 3 {
                s.robot_mode = 5;
            }
            "Powering on".into()
        }
        "brake release" if s.config.remote_control => {
            if s.robot_mode == 5 {
                s.robot_mode = adapter::ROBOT_MODE_RUNNING;
            }
            "Brake releasing".into()
        }
        "unlock protective stop" if s.safety_mode == 3 => {
            s.safety_mode = 1;
            s.safety_bits = 1;
            "Protective stop releasing".into()
        }
        "unlock protective stop" => format!("Failed to execute: {line}"),
        "close popup" => "closing popup".into(),
        "close safety popup" => "closing safety popup".into(),
        "quit" => return ("Disconnected".into(), true),
        _ if line.starts_with("popup ") => "showing popup".into(),
        _ if line.starts_with("addToLog ") => "Added log message".into(),
        _ if !s.config.remote_control
            && ["power", "brake", "unlock", "load", "play", "stop", "pause"]
                .iter()
                .any(|c| line.starts_with(c)) =>
        {
            "Command is not allowed due to safety reasons. The robot is in local control.".into()
        }
        _ => format!("could not understand: '{line}'"),
    };
    (answer, false)
}

/// What the peer's dashboard answers to `get serial number` (made up: a
/// number, as ur_rtde checks).
pub const SERIAL_NUMBER: &str = "20235500000";

/// A robot around `start` for the loopback runs: a 0.6 m box, UR e-Series
/// TCP limits of the order of its default safety configuration (1.5 m/s).
pub fn loopback_robot(start: [f64; 3]) -> RobotDescription {
    RobotDescription {
        name: "ur-sim".into(),
        kind: tactile::embodiment::CommandKind::Velocity,
        rate_hz: 500.0,
        limits: tactile::embodiment::Limits {
            max_speed: 0.5,
            max_accel: 2.5,
            max_jerk: 500.0,
        },
        workspace: tactile::embodiment::WorkspaceBox::centred(start, [0.6, 0.6, 0.6]),
        tool_to_base: nalgebra::Rotation3::from_axis_angle(
            &nalgebra::Vector3::x_axis(),
            std::f64::consts::PI,
        ),
    }
}

/// The adapter against a peer on loopback, commanding 10 mm/s along x for
/// `cycles` cycles: the peer's report (latencies of every cycle).
pub fn loopback_latency(cycles: u64) -> Result<PeerReport> {
    let start = [0.4, 0.0, 0.3];
    let peer = RtdePeer::start(RtdePeerConfig {
        record: cycles as usize,
        ..RtdePeerConfig::new(start)
    })?;
    let robot = loopback_robot(start);
    let mut config = RtdeConfig::new(peer.addr(), robot.limits.max_accel);
    config.script = peer.script_addr();
    let mut embodiment: CyclicEmbodiment = adapter::connect(&config, &robot)?;
    let first = peer.report().answered;
    let cycle = adapter::E_SERIES_CYCLE;
    let deadline = Instant::now() + cycle * (cycles as u32 + 500);
    while peer.report().answered < first + cycles && Instant::now() < deadline {
        if embodiment
            .command(&Command::Velocity(nalgebra::Vector3::new(0.01, 0.0, 0.0)))
            .is_err()
        {
            break;
        }
        std::thread::sleep(cycle);
    }
    let _ = embodiment.stop();
    drop(embodiment);
    Ok(peer.wait(Duration::from_secs(1)))
}
