//! The UDP embodiment against the reference receiver on 127.0.0.1, driven
//! by the controller's command stage in real time: real sockets, the
//! receiver's own limits and watchdog.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::time::Duration;

use nalgebra::Vector3;
use tactile::ErrorKind;
use tactile::controller::runner::FixedRateRunner;
use tactile::controller::{CommandStage, Hold, LatestValue, ShapingConfig, TactileVelocity};
use tactile::embodiment::udp::bridge::clock::wake_latency;
use tactile::embodiment::udp::bridge::receiver::{AxisLimits, ReceiverConfig, ReceiverHandle};
use tactile::embodiment::udp::bridge::wire::{Psk, ReceiverState, SetPoint, SetPointKind};
use tactile::embodiment::udp::{UdpConfig, UdpEmbodiment};
use tactile::embodiment::{Command, Embodiment};
use tactile_sim::profile::Profile;

/// The robot's pre-shared key, on both ends.
const KEY: Psk = Psk::new([0x3e; 32]);

/// A reference receiver with `profile`'s box and limits, the tool at the
/// box's centre.
fn receiver_for(profile: &Profile) -> ReceiverHandle {
    let mut c = ReceiverConfig::new("127.0.0.1:0".parse().unwrap(), KEY);
    c.limits = AxisLimits {
        max_speed: profile.robot.limits.max_speed,
        max_accel: profile.robot.limits.max_accel,
        min: profile.robot.workspace.min,
        max: profile.robot.workspace.max,
        ..AxisLimits::default()
    };
    c.start = profile.robot.workspace.centre().into();
    c.record = 10_000;
    ReceiverHandle::spawn(c).unwrap()
}

#[test]
fn the_controller_streams_to_the_receiver_and_stops_it_when_its_input_goes_stale() {
    let profile = Profile::by_name("panda").unwrap();
    let rx = receiver_for(&profile);
    let mut robot =
        UdpEmbodiment::connect(UdpConfig::for_robot(rx.local_addr(), KEY, &profile.robot))
            .expect("connect");
    let start = robot.state().unwrap().position;
    assert_eq!(start, profile.robot.workspace.centre());
    let mut stage = CommandStage::new(ShapingConfig::default(), &mut robot).unwrap();
    let latest = LatestValue::new();
    let tool_v = Vector3::new(0.05, 0.0, 0.0);
    let mut runner = FixedRateRunner::new(Duration::from_secs_f64(stage.period_s()));
    let mut sent: HashMap<u64, SetPoint> = HashMap::new();
    let mut holds = Vec::new();
    // 0.5 s of fresh policy answers, then none: the input goes stale.
    for k in 0..100 {
        let tick = runner.wait();
        if k < 50 {
            latest.publish(TactileVelocity {
                tool: Some(tool_v),
                capture_ns: tick.start_ns,
                error: None,
            });
        }
        let report = stage
            .step(latest.latest(), tick.start_ns, &mut robot)
            .unwrap();
        holds.push(report.hold);
        if let Some((h, sp)) = robot.last_sent() {
            sent.insert(h.sequence, sp);
        }
    }
    std::thread::sleep(Duration::from_millis(20));
    let link = robot.link();
    let snap = rx.snapshot();
    // Tool x is base x on the panda: motion along +x only.
    let moved = Vector3::from(snap.position) - start;
    assert!(moved.x > 0.01, "moved {moved:?}");
    assert!(moved.y.abs() < 1e-6 && moved.z.abs() < 1e-6, "{moved:?}");
    assert!(holds[..50].iter().all(|h| *h == Hold::None));
    assert_eq!(*holds.last().unwrap(), Hold::Stale);
    // The controller ramped down and sent a stop: stopped by command, at rest.
    assert_eq!(snap.state, ReceiverState::StoppedByCommand);
    assert_eq!(snap.velocity, [0.0; 3]);
    assert_eq!(snap.counters.watchdog_trips, 0);
    assert_eq!(link.receiver, ReceiverState::StoppedByCommand);
    // Every applied set-point is one sent, delta-poses in order.
    let applied = rx.applied();
    assert!(applied.len() >= 50, "{} applied", applied.len());
    let mut last = 0;
    for a in &applied {
        assert_eq!(sent.get(&a.header.sequence), Some(&a.set_point));
        assert_eq!(a.set_point.kind, SetPointKind::DeltaPose);
        assert!(a.header.sequence > last);
        last = a.header.sequence;
    }
    // The state is the receiver's last status, sent as the stop arrived;
    // the shaper had ramped to zero by then, so the tool barely moved since.
    let d = (robot.state().unwrap().position - Vector3::from(snap.position)).norm();
    assert!(d < 1e-4, "{d} m");
}

#[test]
fn commands_of_the_wrong_kind_or_non_finite_are_refused_unsent() {
    let profile = Profile::by_name("duaro1").unwrap();
    let rx = receiver_for(&profile);
    let mut robot =
        UdpEmbodiment::connect(UdpConfig::for_robot(rx.local_addr(), KEY, &profile.robot)).unwrap();
    let e = robot
        .command(&Command::Velocity(Vector3::new(0.01, 0.0, 0.0)))
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    let e = robot
        .command(&Command::DeltaPose(Vector3::new(f64::NAN, 0.0, 0.0)))
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NonFinite);
    assert!(robot.last_sent().is_none());
}

#[test]
fn nobody_answering_is_a_link_error() {
    // A bound socket that never answers.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let profile = Profile::by_name("panda").unwrap();
    let mut config = UdpConfig::for_robot(silent.local_addr().unwrap(), KEY, &profile.robot);
    config.connect_timeout = Duration::from_millis(100);
    let e = UdpEmbodiment::connect(config).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Io);
    assert!(e.to_string().contains("no challenge"), "{e}");
}

#[test]
fn a_receiver_holding_another_key_never_answers_and_never_moves() {
    let profile = Profile::by_name("panda").unwrap();
    let rx = receiver_for(&profile);
    let mut config = UdpConfig::for_robot(rx.local_addr(), Psk::new([0x3f; 32]), &profile.robot);
    config.connect_timeout = Duration::from_millis(200);
    let e = UdpEmbodiment::connect(config).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Io);
    assert!(e.to_string().contains("same key"), "{e}");
    let snap = rx.shutdown();
    assert!(snap.counters.rejected_tag >= 5, "{:?}", snap.counters);
    assert_eq!(snap.counters.challenges, 0);
    assert_eq!(snap.session, None);
    assert_eq!(snap.state, ReceiverState::Idle);
}

#[test]
fn a_receiver_that_dies_mid_run_fails_the_command_and_stop_still_works() {
    let profile = Profile::by_name("lbr_med").unwrap();
    let rx = receiver_for(&profile);
    let addr: SocketAddr = rx.local_addr();
    let mut robot =
        UdpEmbodiment::connect(UdpConfig::for_robot(addr, KEY, &profile.robot)).unwrap();
    let step = Command::DeltaPose(Vector3::new(1e-4, 0.0, 0.0));
    for _ in 0..10 {
        robot.command(&step).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    drop(rx);
    let t = std::time::Instant::now();
    let e = loop {
        match robot.command(&step) {
            Ok(()) => std::thread::sleep(Duration::from_millis(10)),
            Err(e) => break e,
        }
        assert!(t.elapsed() < Duration::from_secs(2), "never noticed");
    };
    assert_eq!(e.kind(), ErrorKind::Io);
    assert!(e.to_string().contains("link down"), "{e}");
    // Noticed after the 200 ms down threshold (counted from the last
    // status, up to one 10 ms command before `t`), and late by at most a
    // command's 10 ms and the scheduler's wake-up latency measured now.
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let latency_ms = wake_latency(50, Duration::from_millis(1)).as_secs_f64() * 1e3;
    let late_ms = 10.0 + 4.0 * latency_ms + 2.0;
    assert!(
        ms > 190.0 && ms < 200.0 + late_ms,
        "{ms} ms (allowed 190-{} ms)",
        200.0 + late_ms
    );
    robot.stop().expect("a stop is sent even to a silent robot");
}

#[test]
fn a_command_rate_slower_than_the_receivers_watchdog_is_refused() {
    let profile = Profile::by_name("gantry3d").unwrap();
    // 50 ms between commands, watchdog 50 ms: one late packet would trip it.
    let rx = receiver_for(&profile);
    let e = UdpEmbodiment::connect(UdpConfig::for_robot(rx.local_addr(), KEY, &profile.robot))
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    assert!(e.to_string().contains("watchdog"), "{e}");
}
