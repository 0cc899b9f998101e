//! The closed loop around a real robot, in real time: the operator, the
//! object and the synthetic sensors are simulated ([`World`]), the robot
//! behind an [`Embodiment`] moves.

use std::sync::atomic::AtomicBool;

use nalgebra::Vector3;

use super::world::{
    Fault, FaultKind, FaultLog, RunLog, RunReport, World, WorldConfig, fault_log_of,
};
use tactile::controller::runner::{LoopClock, run_loop};
use tactile::controller::{LatestValue, StepReport, TactileCompliance, TactileVelocity};
use tactile::embodiment::Embodiment;
use tactile::error::{Error, Result};
use tactile::frame::{Frame, SensorId};
use tactile::policy::Policy;
use tactile::sensor::FramePair;

/// As [`run_closed_loop`](super::run_closed_loop), with a real robot in real time: the operator, the
/// object and the synthetic sensors are simulated, `robot` moves. The
/// world's robot is a kinematic twin of `robot` (the profile in `config`
/// gives the grasp and the sensors' mounting): every physics step it takes
/// the position and velocity `robot` last reported, so the operator pushes
/// against where the real tool is and the fingers feel the object's inertia
/// from its reported motion.
///
/// Two threads, as in [`tactile::controller::runner::run_realtime`]: the
/// world's thread paces physics to the wall clock, renders the sensors when
/// a frame is due and runs perception and the policy; this thread commands
/// `robot` at its rate on absolute deadlines with the newest answer. A
/// slow renderer therefore never holds up the command stream (a robot's
/// watchdog would stop it); it loses frames instead, as a camera does for a
/// busy reader (counted in [`RunReport::frames_skipped`]).
///
/// The run starts where `robot` is (it must be inside its workspace) and
/// ends with `robot` stopped, also on error, and early when `interrupt` is
/// set (a Ctrl-C handler's flag): the report then covers the run so far.
///
/// Errors: the controller cannot be built; `robot` faults or refuses a
/// command ([`tactile::ErrorKind::Embodiment`] and others), after it was
/// stopped. The error carries the flight log the controller froze when it
/// stopped the robot for it, if it had begun.
pub fn run_closed_loop_on<P: Policy>(
    mut config: WorldConfig,
    policy: P,
    seconds: f64,
    robot: &mut dyn Embodiment,
    interrupt: &AtomicBool,
) -> std::result::Result<RunReport, RunFailure> {
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(Error::invalid("seconds", format!("{seconds} must be positive")).into());
    }
    let first = robot.state()?;
    config.start = Some(first.position);
    config.profile.robot.workspace = robot.workspace();
    config.profile.robot.rate_hz = robot.capabilities().rate_hz;
    config.profile.robot.tool_to_base = first.tool_to_base;
    let faults = config.faults.clone();
    let shaping = config.shaping;
    let pipeline = config.pipeline;
    let mounting = config.profile.mounting;
    let mut world = World::new(config)?;
    let mut controller = TactileCompliance::new(pipeline, policy, shaping, robot)?;
    controller.perception.set_mounting(&mounting)?;
    let run = run_on(
        &mut world,
        &mut controller,
        seconds,
        robot,
        &faults,
        interrupt,
    );
    let mut report = run.map_err(|error| RunFailure {
        error,
        fault_log: fault_log_of(&controller.command),
    })?;
    // Where the robot came to rest, after the stop (not where it was at
    // the last command tick).
    report.final_position = robot.state()?.position.into();
    Ok(report)
}

/// A run on a robot that ended in an error.
#[derive(Debug, thiserror::Error)]
#[error("{error}")]
pub struct RunFailure {
    /// What went wrong.
    pub error: Error,
    /// The flight log frozen when the controller stopped the robot for it
    /// (`None`: the run failed before the controller had begun).
    pub fault_log: Option<FaultLog>,
}

impl From<Error> for RunFailure {
    fn from(error: Error) -> Self {
        RunFailure {
            error,
            fault_log: None,
        }
    }
}

/// What the two threads of [`run_on`] share: the robot's newest report for
/// the world, and what the operator does for the log.
struct Twin {
    state: tactile::embodiment::EmbodimentState,
    human_force: Vector3<f64>,
    released: bool,
}

/// Locks a mutex whose holder cannot leave it half-written (plain `Copy`
/// data), poisoned or not.
fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Tares, runs both threads ([`tactile::controller::runner::run_loop`]),
/// and stops `robot` on every path.
fn run_on<P: Policy>(
    world: &mut World,
    controller: &mut TactileCompliance<P>,
    seconds: f64,
    robot: &mut dyn Embodiment,
    faults: &[Fault],
    interrupt: &AtomicBool,
) -> Result<RunReport> {
    let (rows, cols) = (
        world.config().pipeline.image_rows,
        world.config().pipeline.image_cols,
    );
    let mut pair = FramePair {
        left: Frame::blank(SensorId::Left, rows, cols),
        right: Frame::blank(SensorId::Right, rows, cols),
    };
    // Tare on the grasp before anyone pushes.
    let tared = robot.state().and_then(|first| {
        world.read_frames(&mut pair)?;
        controller.tare(&pair)?;
        Ok(first)
    });
    let first = match tared {
        Ok(first) => first,
        Err(e) => {
            let _ = controller.command.stop(robot);
            return Err(e);
        }
    };
    // The tare pair is a real observation (nobody pushing yet): answer it,
    // so the first ticks command rest rather than hold stale until the
    // world's thread has rendered and perceived its first frame. (Before
    // the clock starts: the first inference is the slow, cold one.)
    let tare_answer = controller.perception.run(&pair);
    let rate_hz = robot.capabilities().rate_hz;
    let t0_ns = world.time_ns();
    // World time is the monotonic clock less this, from here on; the
    // frames are stamped on it, and so are the command ticks.
    let clock = LoopClock {
        origin_ns: tactile::clock::monotonic_ns() - t0_ns,
        end_ns: t0_ns + (seconds * 1e9).round() as u64,
    };
    let stale_from_s = faults
        .iter()
        .filter(|f| f.kind == FaultKind::StaleSensor)
        .map(|f| f.at_s)
        .reduce(f64::min);
    let mut log = RunLog::new(
        first.position,
        1.0 / rate_hz,
        robot.workspace(),
        faults,
        (seconds * rate_hz) as usize + 2,
    );
    let twin = std::sync::Mutex::new(Twin {
        state: first,
        human_force: world.human_force(),
        released: world.operator_released(),
    });
    let TactileCompliance {
        perception,
        command,
        ..
    } = controller;
    let mut frames = 0;
    let mut skipped = 0;
    let mut published_tare = false;
    let dt_ns = (world.config().physics_dt_s * 1e9).round() as u64;
    // The world's thread paces physics to the wall clock, renders the
    // sensors when a frame is due and runs perception and the policy.
    let perceive = |latest: &LatestValue<TactileVelocity>| -> Result<bool> {
        if !published_tare {
            latest.publish(tare_answer);
            published_tare = true;
        }
        let now = clock.now_ns();
        let state = lock(&twin).state;
        while world.time_ns() + dt_ns <= now {
            world.step_following(&state)?;
        }
        {
            let mut t = lock(&twin);
            t.human_force = world.human_force();
            t.released = world.operator_released();
        }
        let t_s = (world.time_ns() - t0_ns) as f64 * 1e-9;
        let stale = stale_from_s.is_some_and(|at| t_s >= at);
        if world.time_ns() >= world.next_frame_ns() && !stale {
            skipped += world.skip_late_frames();
            world.read_frames(&mut pair)?;
            latest.publish(perception.run(&pair));
            frames += 1;
        } else {
            std::thread::sleep(std::time::Duration::from_nanos(dt_ns));
        }
        Ok(true)
    };
    // After each tick: the world follows the robot, the log records it.
    let after_tick = |report: &StepReport, robot: &mut dyn Embodiment| -> Result<()> {
        let state = robot.state()?;
        let human_force = {
            let mut t = lock(&twin);
            t.state = state;
            t.human_force
        };
        let t_s = clock.now_ns().saturating_sub(t0_ns) as f64 * 1e-9;
        log.command_tick(t_s, report, &state.position, &human_force);
        Ok(())
    };
    let looped = run_loop(perceive, command, robot, clock, interrupt, after_tick)?;
    log.frames = frames;
    log.frames_skipped = skipped;
    log.missed = looped.missed_deadlines;
    let released = lock(&twin).released;
    let last = robot.state()?.position;
    let name = robot.name().to_string();
    // Interrupted: the seconds actually run.
    let ran_s = (clock.now_ns().min(clock.end_ns) - t0_ns) as f64 * 1e-9;
    Ok(log.report(name, ran_s.min(seconds), controller, last, released))
}
