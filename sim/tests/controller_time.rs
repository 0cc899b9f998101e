//! Measured time and one clock: the controller's limits hold per second of
//! real time whatever the host's calling pattern, and frames that are not
//! on the step's clock stop the robot. Every run here is on simulated
//! time (the host's calls are drawn, not slept), so nothing depends on
//! how busy the machine is.

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use tactile::controller::{
    CommandStage, Hold, Published, Sent, ShapingConfig, StepReport, TactileVelocity,
};
use tactile::embodiment::{
    Capabilities, Command, CommandKind, Embodiment, EmbodimentState, WorkspaceBox,
};
use tactile_sim::embodiment::SimEmbodiment;
use tactile_sim::profile::Profile;

fn answer(tool: Vector3<f64>, capture_ns: u64, seq: u64) -> Option<Published<TactileVelocity>> {
    Some(Published {
        value: TactileVelocity {
            tool: Some(tool),
            capture_ns,
            error: None,
        },
        seq,
    })
}

/// Panda (delta-pose, 100 Hz), or the same robot taking velocities.
fn panda(kind: CommandKind) -> Profile {
    let mut p = Profile::by_name("panda").unwrap();
    p.robot.kind = kind;
    p
}

/// The robot's actual positions and set-points, one per millisecond of
/// simulated time.
struct Trace {
    positions: Vec<Vector3<f64>>,
    setpoints: Vec<Vector3<f64>>,
    reports: Vec<StepReport>,
}

/// The simulated robot with the controller told of a box 5 cm inside its
/// physical one: the robot's own wall clamp cannot hide a controller that
/// lets it out of the box it was given.
struct Boxed(SimEmbodiment);

/// The box the controller is given.
fn controller_box(profile: &Profile) -> WorkspaceBox {
    let ws = profile.robot.workspace;
    WorkspaceBox {
        min: std::array::from_fn(|i| ws.min[i] + 0.05),
        max: std::array::from_fn(|i| ws.max[i] - 0.05),
    }
}

impl Embodiment for Boxed {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn workspace(&self) -> WorkspaceBox {
        controller_box(self.0.profile())
    }
    fn capabilities(&self) -> Capabilities {
        self.0.capabilities()
    }
    fn state(&mut self) -> tactile::Result<EmbodimentState> {
        self.0.state()
    }
    fn command(&mut self, command: &Command) -> tactile::Result<()> {
        self.0.command(command)
    }
    fn stop(&mut self) -> tactile::Result<()> {
        self.0.stop()
    }
}

/// A host that steps the controller at the intervals `interval_ns` draws
/// for `seconds`, while the operator's push makes the policy answer `tool`
/// (fresh frames, 1 ms old, at 30 Hz); the robot's physics runs in 1 ms
/// substeps between the host's calls.
fn host(
    profile: Profile,
    start: Vector3<f64>,
    tool: Vector3<f64>,
    seconds: f64,
    mut interval_ns: impl FnMut() -> u64,
) -> Trace {
    let mut robot = Boxed(SimEmbodiment::new(profile, Some(start)).unwrap());
    let mut stage = CommandStage::new(ShapingConfig::default(), &mut robot).unwrap();
    let t0 = 1_000_000_000u64;
    let end = t0 + (seconds * 1e9) as u64;
    let mut now = t0;
    let mut sim_ns = t0;
    let mut positions = vec![];
    let mut setpoints = vec![];
    let mut reports = vec![];
    while now < end {
        // The newest frame pair: 30 Hz, captured 1 ms before it was answered.
        let frame = (now - t0) / 33_333_333;
        let capture = (t0 + frame * 33_333_333).saturating_sub(1_000_000);
        reports.push(
            stage
                .step(answer(tool, capture, frame + 1), now, &mut robot)
                .unwrap(),
        );
        now += interval_ns();
        while sim_ns + 1_000_000 <= now {
            robot.0.step(0.001, &Vector3::zeros());
            sim_ns += 1_000_000;
            positions.push(robot.state().unwrap().position);
            setpoints.push(robot.0.setpoint());
        }
    }
    Trace {
        positions,
        setpoints,
        reports,
    }
}

/// Mean speed of the robot's actual motion from `from_s` to the end, m/s.
fn speed_after(trace: &Trace, from_s: f64) -> f64 {
    let k = (from_s * 1000.0) as usize;
    let (a, b) = (trace.positions[k], *trace.positions.last().unwrap());
    (b - a).norm() / ((trace.positions.len() - 1 - k) as f64 * 1e-3)
}

/// The largest mean speed over any 100 ms of the robot's actual motion.
fn peak_speed(trace: &Trace) -> f64 {
    trace
        .positions
        .windows(101)
        .map(|w| (w[100] - w[0]).norm() / 0.1)
        .fold(0.0, f64::max)
}

fn rates(kind: CommandKind, tool: Vector3<f64>, start: Vector3<f64>) -> Vec<(String, Trace)> {
    let profile = panda(kind);
    let period = (1e9 / profile.robot.rate_hz) as u64;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    vec![
        (
            "1x".into(),
            host(profile.clone(), start, tool, 3.0, || period),
        ),
        (
            "0.1x".into(),
            host(profile.clone(), start, tool, 3.0, || period * 10),
        ),
        (
            "10x".into(),
            host(profile.clone(), start, tool, 3.0, || period / 10),
        ),
        (
            "1x +-50 % jitter".into(),
            host(profile.clone(), start, tool, 3.0, move || {
                (period as f64 * rng.random_range(0.5..1.5)) as u64
            }),
        ),
    ]
}

/// The case: a 100 Hz delta-pose robot stepped every 1 ms moved
/// 2.4x as far per second as one stepped every 10 ms (dt was the nominal
/// period). Now the same push moves the robot at the same speed at 0.1x,
/// 1x and 10x the rate and under +-50 % jitter, for both command kinds.
#[test]
fn the_same_push_moves_the_robot_at_the_same_speed_at_any_step_rate() {
    for kind in [CommandKind::DeltaPose, CommandKind::Velocity] {
        let tool = Vector3::new(0.05, 0.0, 0.0);
        let runs = rates(
            kind,
            tool,
            Profile::by_name("panda").unwrap().robot.workspace.centre(),
        );
        // 0.05 m/s less the 3 mm/s deadband, once the ramp is over.
        let want = 0.047;
        let reference = speed_after(&runs[0].1, 1.0);
        assert!(
            (reference - want).abs() < 0.002,
            "{kind:?} 1x: {reference} m/s"
        );
        for (name, trace) in &runs {
            let speed = speed_after(trace, 1.0);
            eprintln!(
                "{kind:?} {name}: {speed:.6} m/s ({:+.3} %), peak {:.4}",
                (speed / reference - 1.0) * 100.0,
                peak_speed(trace)
            );
            // Measured: at most 0.09 % from 1x (the jitter run; 0.05 % at
            // 0.1x). The issue asks for 10 %; 1 % leaves room for other
            // jitter draws and still sees a 2x error in dt.
            assert!(
                (speed / reference - 1.0).abs() < 0.01,
                "{kind:?} {name}: {speed} m/s against {reference} at 1x"
            );
        }
    }
}

/// Asked for far more than the limit, the robot's actual motion stays
/// within the operating speed limit and out of the wall margin at every
/// step rate, and stops before the wall.
#[test]
fn limits_and_workspace_hold_at_any_step_rate() {
    let ws = controller_box(&Profile::by_name("panda").unwrap());
    let config = ShapingConfig::default();
    // 10 cm from the +x wall, pushed towards it at 2 m/s (13x the limit).
    let start = Vector3::new(ws.max[0] - 0.10, ws.centre().y, ws.centre().z);
    for kind in [CommandKind::DeltaPose, CommandKind::Velocity] {
        for (name, trace) in rates(kind, Vector3::new(2.0, 0.0, 0.0), start) {
            // The robot trails its set-point by its lag; jitter of up to
            // 5 ms moves that lag by up to 0.15 m/s x 5 ms = 0.75 mm, 7.5
            // mm/s over a 100 ms window: 5 % of the limit.
            let peak = peak_speed(&trace);
            assert!(
                peak <= config.limits.max_speed * 1.05,
                "{kind:?} {name}: {peak} m/s over 100 ms, limit {}",
                config.limits.max_speed
            );
            // The set-point never leaves the box; the robot, which trails
            // it, never reaches the wall.
            let furthest_setpoint = trace.setpoints.iter().map(|p| p.x).fold(f64::MIN, f64::max);
            let furthest = trace.positions.iter().map(|p| p.x).fold(f64::MIN, f64::max);
            eprintln!(
                "{kind:?} {name}: set-point to x = {furthest_setpoint:.5}, robot to {furthest:.5}, wall {}",
                ws.max[0]
            );
            assert!(
                furthest_setpoint <= ws.max[0] + 1e-12,
                "{kind:?} {name}: set-point at x = {furthest_setpoint}, wall at {}",
                ws.max[0]
            );
            assert!(
                furthest < ws.max[0],
                "{kind:?} {name}: robot at x = {furthest}, wall at {}",
                ws.max[0]
            );
            // And it got there: within 2 cm of the margin.
            assert!(
                furthest > ws.max[0] - 0.02,
                "{kind:?} {name}: stopped at {furthest}"
            );
            for r in &trace.reports {
                let dt = r.interval_s;
                assert!(r.velocity.norm() <= config.limits.max_speed + 1e-9);
                assert!(
                    dt <= config.max_step_interval_s,
                    "{kind:?} {name}: integrated over {dt} s"
                );
            }
        }
    }
}

fn panda_stage() -> (CommandStage, SimEmbodiment) {
    stage_for(panda(CommandKind::DeltaPose))
}

fn stage_for(profile: Profile) -> (CommandStage, SimEmbodiment) {
    let mut robot = SimEmbodiment::new(profile, None).unwrap();
    let stage = CommandStage::new(ShapingConfig::default(), &mut robot).unwrap();
    (stage, robot)
}

/// A step a second after the one before moves the robot by one nominal
/// period's worth, not by a second's.
#[test]
fn a_step_after_a_long_gap_is_a_fresh_start() {
    let (mut stage, mut robot) = panda_stage();
    let tool = Vector3::new(0.1, 0.0, 0.0);
    let mut now = 1_000_000_000u64;
    for k in 0..100 {
        stage
            .step(answer(tool, now - 1_000_000, k + 1), now, &mut robot)
            .unwrap();
        robot.step(0.01, &Vector3::zeros());
        now += 10_000_000;
    }
    let moving = stage.shaper().velocity().norm();
    assert!(moving > 0.09, "moving at {moving}");
    now += 1_000_000_000;
    let r = stage
        .step(answer(tool, now - 1_000_000, 101), now, &mut robot)
        .unwrap();
    assert_eq!(r.interval_s, 0.01, "the nominal period");
    // From rest (a delta-pose robot's set-point stood still in the gap):
    // one period's acceleration at most.
    assert!(r.velocity.norm() <= 1.0 * 0.01 + 1e-9, "{:?}", r.velocity);
}

/// The case: frames stamped 10 s after the step's clock, then no
/// frames at all for a second: the robot kept moving at 0.05 m/s with no
/// hold. Now the first such step holds `Clock` and stops the robot at once,
/// and it stays stopped until resumed.
#[test]
fn a_frame_from_the_future_stops_the_robot_at_once() {
    let (mut stage, mut robot) = panda_stage();
    let tool = Vector3::new(0.05, 0.0, 0.0);
    let mut now = 1_000_000_000u64;
    let mut seq = 0;
    for _ in 0..50 {
        seq += 1;
        stage
            .step(answer(tool, now - 1_000_000, seq), now, &mut robot)
            .unwrap();
        robot.step(0.01, &Vector3::zeros());
        now += 10_000_000;
    }
    let stops = robot.counts().1;
    // Within the tolerance (10 ms) is no fault.
    seq += 1;
    let r = stage
        .step(answer(tool, now + 5_000_000, seq), now, &mut robot)
        .unwrap();
    assert_eq!(r.hold, Hold::None);
    now += 10_000_000;
    seq += 1;
    let future = answer(tool, now + 10_000_000_000, seq);
    let r = stage.step(future, now, &mut robot).unwrap();
    assert_eq!(r.hold, Hold::Clock);
    assert!(r.stopped_robot);
    assert_eq!(robot.counts().1, stops + 1, "one stop, at once");
    assert_eq!(r.velocity, Vector3::zeros());
    for _ in 0..100 {
        now += 10_000_000;
        let r = stage.step(future, now, &mut robot).unwrap();
        assert_eq!((r.hold, r.velocity), (Hold::Clock, Vector3::zeros()));
        robot.step(0.01, &Vector3::zeros());
    }
    assert_eq!(robot.counts().1, stops + 1, "no stop storm while holding");
    // Sane frames again do not clear a clock fault; resume does.
    seq += 1;
    let r = stage
        .step(answer(tool, now - 1_000_000, seq), now, &mut robot)
        .unwrap();
    assert_eq!(r.hold, Hold::Clock);
    stage.resume(&mut robot).unwrap();
    for _ in 0..30 {
        now += 10_000_000;
        seq += 1;
        let r = stage
            .step(answer(tool, now - 1_000_000, seq), now, &mut robot)
            .unwrap();
        assert_eq!(r.hold, Hold::None);
        robot.step(0.01, &Vector3::zeros());
    }
    assert!(stage.shaper().velocity().norm() > 0.02);
}

#[test]
fn a_frame_older_than_the_one_before_or_a_clock_going_back_is_a_clock_fault() {
    let tool = Vector3::new(0.05, 0.0, 0.0);
    let (mut stage, mut robot) = panda_stage();
    let now = 1_000_000_000u64;
    stage
        .step(answer(tool, now - 1_000_000, 1), now, &mut robot)
        .unwrap();
    // The same answer again is fine (no new frame yet).
    let r = stage
        .step(
            answer(tool, now - 1_000_000, 1),
            now + 10_000_000,
            &mut robot,
        )
        .unwrap();
    assert_eq!(r.hold, Hold::None);
    let r = stage
        .step(
            answer(tool, now - 2_000_000, 2),
            now + 20_000_000,
            &mut robot,
        )
        .unwrap();
    assert_eq!(r.hold, Hold::Clock, "a newer answer from older frames");

    let (mut stage, mut robot) = panda_stage();
    stage
        .step(answer(tool, now - 1_000_000, 1), now, &mut robot)
        .unwrap();
    let r = stage
        .step(
            answer(tool, now - 1_000_000, 1),
            now - 5_000_000,
            &mut robot,
        )
        .unwrap();
    assert_eq!(r.hold, Hold::Clock, "the step's clock went back");
    assert!(r.stopped_robot);
}

/// A delta-pose robot that stops following (its controller dropped the
/// commands) is noticed once it is 50 mm from the commanded set-point.
#[test]
fn a_robot_that_does_not_follow_is_stopped() {
    let (mut stage, mut robot) = panda_stage();
    let start = robot.state().unwrap().position;
    let tool = Vector3::new(0.15, 0.0, 0.0);
    let mut now = 1_000_000_000u64;
    let mut diverged_at = None;
    for k in 0..200u64 {
        let r = stage
            .step(answer(tool, now - 1_000_000, k + 1), now, &mut robot)
            .unwrap();
        // The robot's physics never runs: it stays where it was.
        if r.hold == Hold::Diverged {
            diverged_at = Some((k, r));
            break;
        }
        now += 10_000_000;
    }
    let (k, r) = diverged_at.expect("never noticed");
    assert!(r.stopped_robot);
    let error = (stage.flight_log().last().unwrap().commanded_position[0] - start.x).abs();
    assert!(error < 0.01, "set-point re-synced to the robot: {error}");
    // 50 mm at the 0.15 m/s limit after its 0.15 s ramp: about 0.42 s.
    assert!((35..=50).contains(&k), "noticed after {k} ticks");
}

/// The flight log of a stale-sensor fault shows the last frame, the ramp
/// down and the stop, and is frozen at the stop.
#[test]
fn the_flight_log_of_a_stale_sensor_shows_the_last_frame_the_ramp_and_the_stop() {
    // The LBR Med brakes at 5 m/s² (the Panda at 13 stops in one tick).
    let (mut stage, mut robot) = stage_for(Profile::by_name("lbr_med").unwrap());
    let tool = Vector3::new(0.1, 0.0, 0.0);
    let mut now = 1_000_000_000u64;
    let mut last = None;
    for k in 0..300u64 {
        // Frames stop after 1 s: the last answer stays in the slot.
        if k < 100 {
            last = answer(tool, now - 1_000_000, k + 1);
        }
        stage.step(last, now, &mut robot).unwrap();
        robot.step(0.01, &Vector3::zeros());
        now += 10_000_000;
    }
    let (hold, log) = stage.fault_log().expect("a fault log");
    assert_eq!(hold, Hold::Stale);
    let records: Vec<_> = log.iter().collect();
    let stop = records.iter().rposition(|r| r.sent == Sent::Stop).unwrap();
    assert_eq!(stop, records.len() - 1, "frozen at the stop");
    let last_capture = 1_000_000_000 + 99 * 10_000_000 - 1_000_000;
    assert!(records.iter().all(|r| r.capture_ns <= last_capture));
    assert_eq!(records[stop].capture_ns, last_capture, "the last frame");
    let first_stale = records.iter().position(|r| r.hold == Hold::Stale).unwrap();
    // Stale once the last frame is more than 60 ms old.
    assert!(records[first_stale].now_ns - last_capture > 60_000_000);
    assert!(records[first_stale - 1].now_ns - last_capture <= 60_000_000);
    assert_eq!(records[first_stale - 1].hold, Hold::None);
    // The ramp: speed falls every tick from the first stale one to zero.
    let ramp: Vec<f64> = records[first_stale - 1..=stop]
        .iter()
        .map(|r| Vector3::from(r.velocity).norm())
        .collect();
    assert!(ramp.len() >= 3, "{ramp:?}");
    assert!(ramp.windows(2).all(|w| w[1] < w[0]), "{ramp:?}");
    assert_eq!(*ramp.last().unwrap(), 0.0);
    assert!(ramp[0] > 0.09);
    // The live log went on (holding) after the frozen one.
    assert!(stage.flight_log().last().unwrap().now_ns > records[stop].now_ns);
    let json = log.to_json();
    assert!(json.contains("\"hold\": \"stale\"") && json.contains("\"sent\": \"stop\""));
}
