//! The controller in real time: a perception thread at the cameras' rate,
//! the command loop at the robot's rate on absolute deadlines, the newest
//! answer handed over between them.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use nalgebra::Vector3;
use tactile::clock::monotonic_ns;
use tactile::controller::runner::run_realtime;
use tactile::controller::{CommandStage, PerceptionStage, ShapingConfig};
use tactile::embodiment::{Capabilities, Command, Embodiment, EmbodimentState, WorkspaceBox};
use tactile::fault_injection::{Stage, arm};
use tactile::frame::{Frame, SensorId};
use tactile::perception::Tensor;
use tactile::perception::{Mode, PipelineConfig};
use tactile::policy::{ModelContract, OnnxOptions, OnnxPolicy, Policy, Velocity};
use tactile::sensor::{SensorPair, SyncConfig, TactileSensor};
use tactile::{Error, Result};
use tactile_sim::DEMONSTRATION_DAMPING;
use tactile_sim::embodiment::SimEmbodiment;
use tactile_sim::profile::Profile;
use tactile_sim::reference_policy_model;
use tactile_sim::synthetic::{SyntheticConfig, SyntheticGelSlim, Wrench, apply_wrench};

/// A simulated robot that keeps up with the wall clock: an embodiment
/// written against the trait, as an integrator would write one. Its
/// driver panics on the command after `panic_after` (`u32::MAX`: never).
struct PacedSim {
    sim: SimEmbodiment,
    origin_ns: u64,
    panic_after: u32,
}

impl PacedSim {
    fn catch_up(&mut self) {
        let now_s = monotonic_ns().saturating_sub(self.origin_ns) as f64 * 1e-9;
        while self.sim.time_s() + 0.001 <= now_s {
            self.sim.step(0.001, &Vector3::zeros());
        }
    }
}

impl Embodiment for PacedSim {
    fn name(&self) -> &str {
        self.sim.name()
    }
    fn workspace(&self) -> WorkspaceBox {
        self.sim.workspace()
    }
    fn capabilities(&self) -> Capabilities {
        self.sim.capabilities()
    }
    fn state(&mut self) -> Result<EmbodimentState> {
        self.catch_up();
        self.sim.state()
    }
    fn command(&mut self, command: &Command) -> Result<()> {
        self.catch_up();
        if self.panic_after == 0 {
            panic!("injected: the robot driver panics");
        }
        self.panic_after = self.panic_after.saturating_sub(1);
        self.sim.command(command)
    }
    fn stop(&mut self) -> Result<()> {
        self.catch_up();
        self.sim.stop()
    }
}

/// A sensor whose cable is pulled after `frames` frames (or whose driver
/// panics then).
struct Failing<S> {
    inner: S,
    frames: u32,
    panics: bool,
}

impl<S: TactileSensor> TactileSensor for Failing<S> {
    fn id(&self) -> SensorId {
        self.inner.id()
    }
    fn image_size(&self) -> (usize, usize) {
        self.inner.image_size()
    }
    fn read_into(&mut self, frame: &mut Frame) -> Result<()> {
        if self.frames == 0 {
            if self.panics {
                panic!("injected: the camera driver panics");
            }
            std::thread::sleep(Duration::from_millis(30));
            return Err(Error::Sensor {
                sensor: "left".into(),
                reason: "cable pulled".into(),
            });
        }
        self.frames -= 1;
        self.inner.read_into(frame)
    }
}

/// A policy whose runtime panics on the inference after `after`.
struct Panicky<P> {
    inner: P,
    after: u32,
}

impl<P: Policy> Policy for Panicky<P> {
    fn contract(&self) -> &ModelContract {
        self.inner.contract()
    }
    fn infer(&mut self, tactile: &Tensor) -> Result<Velocity> {
        if self.after == 0 {
            panic!("injected: the policy runtime panics");
        }
        self.after -= 1;
        self.inner.infer(tactile)
    }
    fn infer_batch(&mut self, tensors: &[f32], n: usize) -> Result<Vec<Velocity>> {
        self.inner.infer_batch(tensors, n)
    }
}

/// Where a run breaks: after this many frames, inferences or commands
/// (`u32::MAX`: never).
#[derive(Clone, Copy)]
struct Inject {
    sensor_fails_after: u32,
    sensor_panics: bool,
    policy_panics_after: u32,
    robot_panics_after: u32,
}

const HEALTHY: Inject = Inject {
    sensor_fails_after: u32::MAX,
    sensor_panics: false,
    policy_panics_after: u32::MAX,
    robot_panics_after: u32::MAX,
};

/// The tests measure wall-clock behaviour: run them one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Perception, sensors, the command stage, the robot and its profile.
type Rig = (
    PerceptionStage<Panicky<OnnxPolicy>>,
    SensorPair<Failing<SyntheticGelSlim>, SyntheticGelSlim>,
    CommandStage,
    PacedSim,
    Profile,
);

fn setup(inject: Inject) -> Rig {
    let profile = Profile::by_name("panda").unwrap();
    // Fast mode keeps perception well inside the 33 ms frame period even
    // on a loaded two-core machine.
    let pipeline = PipelineConfig {
        mode: Mode::Fast,
        ..PipelineConfig::default()
    };
    let model = reference_policy_model(&pipeline, &profile.grasp, DEMONSTRATION_DAMPING).unwrap();
    let policy =
        OnnxPolicy::from_bytes("reference", &model, &pipeline, &OnnxOptions::default()).unwrap();
    let policy = Panicky {
        inner: policy,
        after: inject.policy_panics_after,
    };
    let mut perception = PerceptionStage::new(pipeline, policy).unwrap();
    let origin = monotonic_ns();
    let config = |id, seed| SyntheticConfig {
        realtime_origin_ns: Some(origin),
        ..SyntheticConfig::new(id, seed)
    };
    let mut left = SyntheticGelSlim::new(config(SensorId::Left, 1)).unwrap();
    let mut right = SyntheticGelSlim::new(config(SensorId::Right, 2)).unwrap();
    apply_wrench(&mut left, &mut right, &profile.grasp, &Wrench::default());
    let mut sensors = SensorPair::new(
        Failing {
            inner: left,
            frames: inject.sensor_fails_after,
            panics: inject.sensor_panics,
        },
        right,
        SyncConfig::default(),
    )
    .unwrap();
    perception.tare(sensors.tare().unwrap()).unwrap();
    // Now the operator pushes 3 N along tool +x.
    let (l, r) = sensors.sensors_mut();
    apply_wrench(
        &mut l.inner,
        r,
        &profile.grasp,
        &Wrench::force(3.0, 0.0, 0.0),
    );
    let mut robot = PacedSim {
        sim: SimEmbodiment::new(profile.clone(), None).unwrap(),
        origin_ns: origin,
        panic_after: inject.robot_panics_after,
    };
    // Rendering a synthetic frame takes about as long as a camera's
    // transport (two sensors rendered in turn, ~20 ms each unoptimised), so
    // frames arrive older than from a real camera: allow for it.
    let shaping = ShapingConfig {
        stale_after_s: 0.1,
        ..ShapingConfig::default()
    };
    let command = CommandStage::new(shaping, &mut robot).unwrap();
    (perception, sensors, command, robot, profile)
}

#[test]
fn the_two_loops_run_at_their_own_rates_and_the_robot_yields() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut perception, mut sensors, mut command, mut robot, profile) = setup(HEALTHY);
    let start = robot.state().unwrap().position;
    let stop = AtomicBool::new(false);
    let report = run_realtime(
        &mut perception,
        &mut sensors,
        &mut command,
        &mut robot,
        Duration::from_millis(1200),
        &stop,
    )
    .unwrap();
    eprintln!("{report:?}");
    // 100 Hz for 1.2 s: every one of the 120 periods is a tick or a
    // counted miss, however busy the machine (the last may be cut short).
    let periods = report.command_ticks + report.missed_deadlines;
    assert!((119..=121).contains(&periods), "{report:?}");
    // What a busy machine cannot promise is reported, not failed: misses
    // (none here when idle, a few under load) and the frame rate.
    eprintln!(
        "missed {} of 120 deadlines; {} frames in 1.2 s (30 Hz cameras)",
        report.missed_deadlines, report.frames
    );
    assert!(report.frames >= 10, "frames {}", report.frames);
    assert_eq!(report.sensor_errors, 0);
    let moved = robot.state().unwrap().position - start;
    let along = profile.robot.tool_to_base * Vector3::x();
    assert!(moved.dot(&along) > 0.05, "moved {moved:?}");
    assert!(moved.dot(&along) / moved.norm() > 0.97, "moved {moved:?}");
    // Stopped at the end of the run.
    assert!(robot.sim.counts().1 >= 1);
}

#[test]
fn a_pulled_cable_ramps_the_robot_to_a_stop() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut perception, mut sensors, mut command, mut robot, _) = setup(Inject {
        sensor_fails_after: 12,
        ..HEALTHY
    });
    let stop = AtomicBool::new(false);
    let report = run_realtime(
        &mut perception,
        &mut sensors,
        &mut command,
        &mut robot,
        Duration::from_millis(1000),
        &stop,
    )
    .unwrap();
    eprintln!("{report:?}");
    assert!(report.sensor_errors > 0);
    // 12 frames is 0.4 s of motion; the rest is held at zero.
    assert!(report.held_ticks > 40, "held {}", report.held_ticks);
    assert!(command.shaper().velocity().norm() == 0.0);
    let (_, stops) = robot.sim.counts();
    assert!(stops >= 1, "the robot was sent a stop");
}

/// Runs `run` on its own thread; fails the test if it has not returned
/// within 30 s (a loop that hangs on a panic never would).
fn without_hanging<T: Send + 'static>(run: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(run());
    });
    rx.recv_timeout(Duration::from_secs(30))
        .expect("the loop hung (or panicked through) instead of stopping and returning")
}

/// A panic in `inject`'s stage: the run returns the error naming the
/// thread, after the robot was sent a stop, without hanging.
fn panics_stop_then_error(inject: Inject, want: &str) {
    panics_stop_then_error_armed(inject, None, want)
}

/// As [`panics_stop_then_error`], with the SDK's own `armed` stage made to
/// panic once the rig is set up (needs the fault-injection feature).
fn panics_stop_then_error_armed(inject: Inject, armed: Option<Stage>, want: &str) {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (stops, commands_after_stop, error) = without_hanging(move || {
        let (mut perception, mut sensors, mut command, mut robot, _) = setup(inject);
        if armed.is_some() {
            assert!(arm(armed), "build with --features fault-injection");
        }
        let stop = AtomicBool::new(false);
        let result = run_realtime(
            &mut perception,
            &mut sensors,
            &mut command,
            &mut robot,
            Duration::from_secs(5),
            &stop,
        );
        arm(None);
        let (commands, stops) = robot.sim.counts();
        // Nothing was commanded after the last stop: the stop came last.
        let last_stop = command
            .flight_log()
            .iter()
            .rposition(|r| r.sent == tactile::controller::Sent::Stop);
        let after = last_stop.map(|k| command.flight_log().len() - 1 - k);
        let _ = commands;
        // The log of the failure is frozen, ending with the stop.
        let frozen_last = command
            .fault_log()
            .and_then(|(_, log)| log.iter().last().map(|r| r.sent));
        assert_eq!(frozen_last, Some(tactile::controller::Sent::Stop));
        (stops, after, result.err().map(|e| e.to_string()))
    });
    let error = error.expect("a panic must be an error");
    assert!(error.contains(want), "{error}");
    assert!(stops >= 1, "the robot was never sent a stop");
    assert!(
        commands_after_stop.is_none_or(|n| n == 0),
        "{commands_after_stop:?} steps after the last stop"
    );
}

#[test]
fn a_panicking_camera_driver_stops_the_robot_and_is_an_error() {
    panics_stop_then_error(
        Inject {
            sensor_fails_after: 10,
            sensor_panics: true,
            ..HEALTHY
        },
        "perception thread panicked",
    );
}

#[test]
fn a_panicking_policy_stops_the_robot_and_is_an_error() {
    panics_stop_then_error(
        Inject {
            policy_panics_after: 10,
            ..HEALTHY
        },
        "perception thread panicked",
    );
}

#[test]
fn a_panicking_robot_driver_stops_the_robot_and_is_an_error() {
    panics_stop_then_error(
        Inject {
            robot_panics_after: 30,
            ..HEALTHY
        },
        "command tick panicked",
    );
}

/// A panic inside each of the SDK's own stages (the camera's read, the
/// pipeline, the ONNX policy, the command tick, the robot's command), made
/// by the fault-injection feature: `make test` runs this with
/// `--features fault-injection`; without it the test is not compiled.
#[cfg(feature = "fault-injection")]
#[test]
fn a_panic_in_any_stage_of_the_sdk_stops_the_robot_and_is_an_error() {
    for stage in Stage::ALL {
        let want = match stage {
            Stage::Sensor | Stage::Perception | Stage::Policy => "perception thread panicked",
            Stage::Shaping | Stage::Embodiment => "command tick panicked",
            Stage::ThreadStart => unreachable!("not in Stage::ALL"),
        };
        panics_stop_then_error_armed(HEALTHY, Some(stage), want);
    }
    // And a perception thread that cannot be started.
    panics_stop_then_error_armed(
        HEALTHY,
        Some(Stage::ThreadStart),
        "cannot start the perception thread",
    );
}

/// The loop itself with a panic in the perception stage's place and in the
/// command side's own code after a tick (where shaping runs).
#[test]
fn run_loop_stops_the_robot_on_a_panic_in_either_thread() {
    use tactile::controller::runner::{LoopClock, run_loop};
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for perception_panics in [true, false] {
        let (stops, error) = without_hanging(move || {
            let (_, _, mut command, mut robot, _) = setup(HEALTHY);
            let stop = AtomicBool::new(false);
            let clock = LoopClock {
                origin_ns: 0,
                end_ns: monotonic_ns() + 5_000_000_000,
            };
            let mut frames = 0;
            let mut ticks = 0;
            let result = run_loop(
                |latest| {
                    frames += 1;
                    if perception_panics && frames == 5 {
                        panic!("injected: perception panics");
                    }
                    latest.publish(tactile::controller::TactileVelocity {
                        tool: Some(Vector3::new(0.05, 0.0, 0.0)),
                        capture_ns: monotonic_ns(),
                        error: None,
                    });
                    std::thread::sleep(Duration::from_millis(30));
                    Ok(true)
                },
                &mut command,
                &mut robot,
                clock,
                &stop,
                |_, _| {
                    ticks += 1;
                    if !perception_panics && ticks == 20 {
                        panic!("injected: the command side panics");
                    }
                    Ok(())
                },
            );
            (robot.sim.counts().1, result.err().map(|e| e.to_string()))
        });
        let want = if perception_panics {
            "perception thread panicked"
        } else {
            "command tick panicked"
        };
        let error = error.expect("a panic must be an error");
        assert!(error.contains(want), "{error}");
        assert!(stops >= 1, "the robot was never sent a stop");
    }
}
