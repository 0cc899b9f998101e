//! The simulated embodiments against their profiles' own numbers.

use nalgebra::Vector3;
use tactile::ErrorKind;
use tactile::embodiment::{Command, CommandKind, Embodiment};
use tactile_sim::embodiment::SimEmbodiment;
use tactile_sim::profile::Profile;

#[test]
fn every_profile_is_valid_and_documented() {
    for name in Profile::NAMES {
        let p = Profile::by_name(name).unwrap();
        p.validate().unwrap();
        assert!(
            p.notes.len() > 80,
            "{name}: write down where the numbers come from"
        );
        // The tool frame is a proper rotation.
        let r = p.robot.tool_to_base.matrix();
        assert!((r.determinant() - 1.0).abs() < 1e-12, "{name}");
    }
    // The demonstration robot's box contains every student's (the paper's
    // workspace assumption), here for the robots sharing its base: lbr_med.
    let demo = Profile::by_name("lbr_med_viscous").unwrap().robot.workspace;
    let student = Profile::by_name("lbr_med").unwrap().robot.workspace;
    for i in 0..3 {
        assert!(demo.min[i] <= student.min[i] && demo.max[i] >= student.max[i]);
    }
    let err = Profile::by_name("ur5").unwrap_err();
    assert_eq!(err.kind(), ErrorKind::InvalidArgument);
    assert!(err.to_string().contains("gantry3d"), "{err}");
}

#[test]
fn a_delta_pose_takes_effect_after_the_latency_and_is_tracked_with_the_lag() {
    let profile = Profile::by_name("duaro1").unwrap(); // 30 ms latency, 50 ms lag
    let mut robot = SimEmbodiment::new(profile.clone(), None).unwrap();
    let start = robot.state().unwrap().position;
    robot
        .command(&Command::DeltaPose(Vector3::new(0.01, 0.0, 0.0)))
        .unwrap();
    let dt = 0.001;
    for _ in 0..29 {
        robot.step(dt, &Vector3::zeros());
    }
    assert_eq!(
        robot.state().unwrap().position,
        start,
        "nothing moves within the latency"
    );
    for _ in 0..31 {
        robot.step(dt, &Vector3::zeros());
    }
    assert!((robot.setpoint().x - start.x - 0.01).abs() < 1e-12);
    // 31 ms after the set-point moved the tool is under way, no further
    // than the acceleration limit allows (½ a t²).
    let moved = robot.state().unwrap().position.x - start.x;
    let bound = 0.5 * profile.robot.limits.max_accel * 0.032f64.powi(2); // one step of Euler slack
    assert!(
        moved > 0.0 && moved <= bound + 1e-12,
        "moved {moved}, bound {bound}"
    );
    for _ in 0..1000 {
        robot.step(dt, &Vector3::zeros());
        let s = robot.state().unwrap();
        assert!(s.velocity.norm() <= profile.robot.limits.max_speed + 1e-12);
    }
    assert!((robot.state().unwrap().position.x - start.x - 0.01).abs() < 1e-4);
}

#[test]
fn the_robot_never_leaves_its_box_and_refuses_the_wrong_command_kind() {
    let profile = Profile::by_name("gantry3d").unwrap();
    let mut robot = SimEmbodiment::new(profile.clone(), None).unwrap();
    for _ in 0..100 {
        robot
            .command(&Command::DeltaPose(Vector3::new(0.05, -0.05, 0.05)))
            .unwrap();
        for _ in 0..50 {
            robot.step(0.001, &Vector3::zeros());
            assert!(
                profile
                    .robot
                    .workspace
                    .contains(&robot.state().unwrap().position, 1e-12)
            );
        }
    }
    let err = robot
        .command(&Command::Velocity(Vector3::zeros()))
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::InvalidArgument);
    let err = robot
        .command(&Command::DeltaPose(Vector3::new(f64::NAN, 0.0, 0.0)))
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::NonFinite);
    // A stop holds where the tool is.
    robot
        .command(&Command::DeltaPose(Vector3::new(-0.05, 0.0, 0.0)))
        .unwrap();
    robot.stop().unwrap();
    let here = robot.state().unwrap().position;
    for _ in 0..500 {
        robot.step(0.001, &Vector3::zeros());
    }
    assert!(
        (robot.state().unwrap().position - here).norm() < 0.01,
        "stopped robot drifted"
    );
    assert!(SimEmbodiment::new(profile, Some(Vector3::new(5.0, 0.0, 0.0))).is_err());
}

#[test]
fn the_demonstration_robot_yields_as_f_equals_minus_b_v() {
    let profile = Profile::by_name("lbr_med_viscous").unwrap();
    assert_eq!(profile.robot.kind, CommandKind::Velocity);
    let law = profile.viscous.unwrap();
    let mut robot = SimEmbodiment::new(profile, None).unwrap();
    let force = Vector3::new(3.0, -1.5, 0.6);
    for _ in 0..2000 {
        robot.step(0.001, &force);
    }
    // Steady state after 2 s (time constant m/B = 0.1 s): v = F / B.
    let v = robot.state().unwrap().velocity;
    for i in 0..3 {
        let want = force[i] / law.damping[i];
        assert!((v[i] - want).abs() < 1e-4, "axis {i}: {} vs {want}", v[i]);
    }
    // Released, it coasts to rest with the same time constant.
    for _ in 0..1000 {
        robot.step(0.001, &Vector3::zeros());
    }
    assert!(robot.state().unwrap().velocity.norm() < 1e-5);
}
