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
use tactile::frame::{Frame, SensorId};
use tactile::perception::{Mode, PipelineConfig};
use tactile::policy::{OnnxOptions, OnnxPolicy};
use tactile::sensor::{SensorPair, SyncConfig, TactileSensor};
use tactile::{Error, Result};
use tactile_sim::DEMONSTRATION_DAMPING;
use tactile_sim::embodiment::SimEmbodiment;
use tactile_sim::profile::Profile;
use tactile_sim::reference_policy_model;
use tactile_sim::synthetic::{SyntheticConfig, SyntheticGelSlim, Wrench, apply_wrench};

/// A simulated robot that keeps up with the wall clock: an embodiment
/// written against the trait, as an integrator would write one.
struct PacedSim {
    sim: SimEmbodiment,
    origin_ns: u64,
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
        self.sim.command(command)
    }
    fn stop(&mut self) -> Result<()> {
        self.catch_up();
        self.sim.stop()
    }
}

/// A sensor whose cable is pulled after `frames` frames.
struct Failing<S> {
    inner: S,
    frames: u32,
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

/// The two tests measure wall-clock behaviour: run them one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn setup(
    fail_after: u32,
) -> (
    PerceptionStage<OnnxPolicy>,
    SensorPair<Failing<SyntheticGelSlim>, SyntheticGelSlim>,
    CommandStage,
    PacedSim,
    Profile,
) {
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
            frames: fail_after,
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
    let (mut perception, mut sensors, mut command, mut robot, profile) = setup(u32::MAX);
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
    // 100 Hz for 1.2 s, 30 Hz frames.
    assert!(
        (110..=121).contains(&report.command_ticks),
        "ticks {}",
        report.command_ticks
    );
    assert!(report.frames >= 20, "frames {}", report.frames);
    assert!(
        report.missed_deadlines <= 6,
        "missed {}",
        report.missed_deadlines
    );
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
    let (mut perception, mut sensors, mut command, mut robot, _) = setup(12);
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
