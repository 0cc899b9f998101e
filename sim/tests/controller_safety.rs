//! The controller's safety shaping on its own: non-finite guard, explicit
//! stop, deadband, speed limit, wall braking, tool → base mapping.

use nalgebra::Vector3;
use tactile::controller::{
    CommandStage, Hold, Published, ShapingConfig, TactileVelocity, VelocityShaper,
};
use tactile::embodiment::{Limits, WorkspaceBox};
use tactile_sim::embodiment::SimEmbodiment;
use tactile_sim::profile::Profile;

fn answer(
    tool: Option<Vector3<f64>>,
    capture_ns: u64,
    seq: u64,
) -> Option<Published<TactileVelocity>> {
    Some(Published {
        value: TactileVelocity {
            tool,
            capture_ns,
            error: None,
        },
        seq,
    })
}

fn stage(name: &str) -> (CommandStage, SimEmbodiment) {
    let mut robot = SimEmbodiment::new(Profile::by_name(name).unwrap(), None).unwrap();
    (
        CommandStage::new(ShapingConfig::default(), &mut robot).unwrap(),
        robot,
    )
}

/// Runs `ticks` command steps at 10 ms with a fresh answer from `policy`.
fn drive(
    stage: &mut CommandStage,
    robot: &mut SimEmbodiment,
    ticks: u64,
    t0: u64,
    policy: impl Fn(u64) -> Option<Vector3<f64>>,
) -> Vec<(Vector3<f64>, Hold)> {
    (0..ticks)
        .map(|k| {
            let now = t0 + k * 10_000_000;
            let r = stage
                .step(answer(policy(k), now - 1_000_000, k + 1), now, robot)
                .unwrap();
            robot.step(0.01, &Vector3::zeros());
            (r.velocity, r.hold)
        })
        .collect()
}

#[test]
fn a_nan_from_the_policy_ramps_to_zero_and_stops_the_robot() {
    let (mut stage, mut robot) = stage("panda");
    let run = drive(&mut stage, &mut robot, 60, 1_000_000_000, |k| {
        if k < 30 {
            Some(Vector3::new(0.1, 0.0, 0.0))
        } else {
            Some(Vector3::new(f64::NAN, 0.0, 0.0))
        }
    });
    assert!(run[29].0.norm() > 0.05 && run[29].1 == Hold::None);
    assert!(run[30..].iter().all(|(_, h)| *h == Hold::Fault));
    let stopped_at = run
        .iter()
        .position(|(v, h)| *h == Hold::Fault && v.norm() == 0.0)
        .unwrap();
    assert!(
        stopped_at - 30 <= 10,
        "zero within 100 ms, took {} ticks",
        stopped_at - 30
    );
    assert!(
        run.iter().all(|(v, _)| v.iter().all(|x| x.is_finite())),
        "never a NaN command"
    );
    assert_eq!(robot.counts().1, 1, "one stop sent to the robot");
    // A policy answer without a velocity (perception failed) is a fault too.
    let r = stage
        .step(answer(None, 1_990_000_000, 99), 2_000_000_000, &mut robot)
        .unwrap();
    assert_eq!(r.hold, Hold::Fault);
}

#[test]
fn an_explicit_stop_stops_at_once_and_holds_until_resumed() {
    let (mut stage, mut robot) = stage("lbr_med");
    drive(&mut stage, &mut robot, 30, 1_000_000_000, |_| {
        Some(Vector3::new(0.0, 0.1, 0.0))
    });
    stage.stop(&mut robot).unwrap();
    assert_eq!(stage.shaper().velocity(), Vector3::zeros());
    let after = drive(&mut stage, &mut robot, 10, 2_000_000_000, |_| {
        Some(Vector3::new(0.0, 0.1, 0.0))
    });
    assert!(
        after
            .iter()
            .all(|(v, h)| v.norm() == 0.0 && *h == Hold::Stopped)
    );
    stage.resume(&mut robot).unwrap();
    let resumed = drive(&mut stage, &mut robot, 20, 3_000_000_000, |_| {
        Some(Vector3::new(0.0, 0.1, 0.0))
    });
    assert!(resumed.last().unwrap().0.norm() > 0.05);
}

#[test]
fn the_tool_velocity_is_mapped_into_the_base_frame() {
    // gantry3d: tool x = base y, tool z = base −z.
    let (mut stage, mut robot) = stage("gantry3d");
    let run = drive(&mut stage, &mut robot, 40, 1_000_000_000, |_| {
        Some(Vector3::new(0.05, 0.0, 0.02))
    });
    let v = run.last().unwrap().0;
    let want: Vector3<f64> = Vector3::new(0.0, 0.05, -0.02);
    let want = want * ((want.norm() - 0.003) / want.norm()); // less the deadband
    assert!((v - want).norm() < 1e-3, "{v:?} vs {want:?}");
}

#[test]
fn deadband_speed_limit_and_wall_braking() {
    let limits = Limits {
        max_speed: 1.0,
        max_accel: 10.0,
        max_jerk: 1000.0,
    };
    let ws = WorkspaceBox {
        min: [0.0; 3],
        max: [0.2; 3],
    };
    let mut shaper = VelocityShaper::new(ShapingConfig::default(), &limits).unwrap();
    let mut p = Vector3::new(0.1, 0.1, 0.1);
    // Inside the deadband: rest.
    for _ in 0..50 {
        assert_eq!(
            shaper.step(Some(Vector3::new(0.002, 0.0, 0.0)), 0.01, &p, &ws),
            Vector3::zeros()
        );
    }
    // Far above the operating limit (0.15 m/s): capped.
    let mut peak = 0.0f64;
    let mut prev = Vector3::zeros();
    for _ in 0..400 {
        let v = shaper.step(Some(Vector3::new(2.0, 0.0, 0.0)), 0.01, &p, &ws);
        assert!(
            (v - prev).norm() / 0.01 <= 1.0 + 1e-9,
            "operating acceleration limit"
        );
        prev = v;
        peak = peak.max(v.norm());
        p += v * 0.01;
        assert!(p.x <= 0.2, "through the wall at {p:?}");
    }
    assert!(peak <= 0.15 + 1e-12 && peak > 0.1, "peak {peak}");
    // It came to rest before the wall, braking rather than hitting the guard.
    assert!(
        p.x > 0.19 && p.x <= 0.2 - 0.002 + 1e-5,
        "stopped at {}",
        p.x
    );
    assert_eq!(
        shaper.wall_guard_hits(),
        0,
        "the brake, not the guard, stopped it"
    );
    assert!(shaper.velocity().norm() < 1e-6);
}

#[test]
fn bad_shaping_configurations_are_refused() {
    let robot = Profile::by_name("panda").unwrap().robot.limits;
    for bad in [
        ShapingConfig {
            deadband_mps: -1.0,
            ..ShapingConfig::default()
        },
        ShapingConfig {
            stale_after_s: 0.0,
            ..ShapingConfig::default()
        },
        ShapingConfig {
            limits: Limits {
                max_speed: f64::NAN,
                ..robot
            },
            ..ShapingConfig::default()
        },
    ] {
        assert!(VelocityShaper::new(bad, &robot).is_err(), "{bad:?}");
    }
}

/// A stop from an oblique speed at the gantry's 20 Hz lands on an exact
/// zero (the tracker used to leave 1e-19 m/s of rounding residue for ever,
/// so "stopped" never became true).
#[test]
fn a_ramp_to_zero_ends_at_exactly_zero() {
    let limits = Limits {
        max_speed: 0.2,
        max_accel: 1.5,
        max_jerk: 300.0,
    };
    let ws = WorkspaceBox {
        min: [-1.0; 3],
        max: [1.0; 3],
    };
    let mut shaper = VelocityShaper::new(ShapingConfig::default(), &limits).unwrap();
    let p = Vector3::zeros();
    for _ in 0..40 {
        shaper.step(Some(Vector3::new(-0.005, -0.0002, 0.079)), 0.05, &p, &ws);
    }
    let mut stopped_after = None;
    for k in 0..20 {
        if shaper.step(None, 0.05, &p, &ws) == Vector3::zeros() {
            stopped_after = Some(k);
            break;
        }
    }
    assert!(
        stopped_after.is_some_and(|k| k <= 4),
        "not an exact zero within 4 ticks: {:?}",
        shaper.velocity()
    );
}

/// `ticks` panda ticks at 10 ms with a fresh `push` answer, except that
/// no new frame arrives from tick `blip - 6` to `blip`, so tick `blip`
/// sees an answer 61 ms old (frames came late); commanded velocities and
/// holds. Fails if any tick commands motion against the push.
fn stale_blip(push: f64, blip: u64, ticks: u64) -> Vec<(Vector3<f64>, Hold)> {
    let (mut stage, mut robot) = stage("panda");
    let t0 = 1_000_000_000u64;
    let log: Vec<_> = (0..ticks)
        .map(|k| {
            let now = t0 + k * 10_000_000;
            // The newest frame is the one of tick `frame`, 1 ms before it.
            let frame = if (blip - 6..=blip).contains(&k) {
                blip - 6
            } else {
                k
            };
            let capture = t0 + frame * 10_000_000 - 1_000_000;
            let tool = Some(Vector3::new(push, 0.0, 0.0));
            let r = stage
                .step(answer(tool, capture, frame + 1), now, &mut robot)
                .unwrap();
            robot.step(0.01, &Vector3::zeros());
            (r.velocity, r.hold)
        })
        .collect();
    assert_eq!(log[blip as usize].1, Hold::Stale);
    for (k, (v, _)) in log.iter().enumerate() {
        assert!(v.x >= 0.0, "tick {k}: commanded {v:?} against the push");
    }
    log
}

/// A stale blip mid-motion: the hold brakes at the robot's own limits and
/// lands on zero; when fresh answers return the motion must resume along
/// the push. The tracker used to keep the braking acceleration (-6 m/s² on
/// the panda) as its state at rest, so the first ticks after the blip
/// commanded the robot backwards, against the push.
#[test]
fn after_a_stale_blip_the_motion_resumes_forwards() {
    let log = stale_blip(0.1, 30, 60);
    assert_eq!(log[30].0, Vector3::zeros(), "the hold landed on zero");
    assert!(log[29].0.x > 0.05, "{:?}", log[29]);
    assert!(log[59].0.x > 0.05, "resumed: {:?}", log[59]);
}

/// The same with the hold not landing on zero: at 0.135 m/s one stale tick
/// brakes the panda at -13 m/s² to 0.005 m/s; fresh answers must take it
/// up again, not carry that braking past zero.
#[test]
fn a_stale_blip_that_does_not_reach_zero_never_reverses_either() {
    let log = stale_blip(0.14, 50, 80);
    assert!(log[49].0.x > 0.13, "{:?}", log[49]);
    assert!(log[50].0.x > 0.0 && log[50].0.x < 0.02, "{:?}", log[50]);
}
