//! ABB EGM: the SDK's adapter against the simulated controller on
//! loopback (real sockets, the controller's 4 ms cycle, its communication
//! timeout), and the codec against packets serialized by the vendor's own
//! generated module (tests/fixtures/industrial/egm/).

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use tactile::Error;
use tactile::embodiment::cyclic::CyclicEmbodiment;
use tactile::embodiment::egm::wire::{self, MciStateType, MessageType, MotorStateType};
use tactile::embodiment::egm::{self, EgmConfig, EgmProtocol};
use tactile::embodiment::udp::bridge::clock::wake_latency;
use tactile::embodiment::{Command, Embodiment};
use tactile::error::EmbodimentFault;
use tactile_sim::peers::egm::{EgmFault, EgmPeer, EgmPeerConfig};
use tactile_sim::profile::Profile;

const CYCLE: Duration = Duration::from_millis(4);

fn fixture(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/industrial/egm")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A peer sending to a freshly bound adapter socket, and the adapter.
fn connected(tune: impl FnOnce(&mut EgmPeerConfig)) -> (EgmPeer, CyclicEmbodiment, SocketAddr) {
    let robot = Profile::by_name("panda").unwrap().robot;
    let protocol = EgmProtocol::bind(&EgmConfig::new("127.0.0.1:0".parse().unwrap())).unwrap();
    let sensor = protocol.local_addr();
    let mut config = EgmPeerConfig::new(sensor);
    config.record = 1000;
    tune(&mut config);
    let peer = EgmPeer::start(config).unwrap();
    let adapter = CyclicEmbodiment::connect(
        protocol,
        tactile::embodiment::cyclic::CyclicConfig::for_robot(&robot, CYCLE),
    )
    .expect("connect");
    (peer, adapter, sensor)
}

/// Polls `adapter` every ms until it fails; the error and when.
fn until_error(adapter: &mut CyclicEmbodiment, limit: Duration) -> (Error, Instant) {
    let t = Instant::now();
    loop {
        if let Err(e) = adapter.state() {
            return (e, Instant::now());
        }
        assert!(t.elapsed() < limit, "no error within {limit:?}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn fault_of(e: &Error) -> (EmbodimentFault, String) {
    match e {
        Error::Embodiment { fault, reason, .. } => (*fault, reason.clone()),
        other => panic!("not an embodiment error: {other}"),
    }
}

#[test]
fn vendor_serialized_packets_decode_and_encode_byte_for_byte() {
    let mut out = Vec::new();
    for name in ["robot_full.bin", "robot_stopped.bin"] {
        let bytes = fixture(name);
        let robot = wire::decode_robot(&bytes).unwrap();
        wire::encode_robot(&robot, &mut out);
        assert_eq!(out, bytes, "{name} re-encoded");
    }
    for name in ["sensor_cart.bin", "sensor_joints.bin"] {
        let bytes = fixture(name);
        let sensor = wire::decode_sensor(&bytes).unwrap();
        wire::encode_sensor(&sensor, &mut out);
        assert_eq!(out, bytes, "{name} re-encoded");
    }
    // The values make_fixtures.py set.
    let full = wire::decode_robot(&fixture("robot_full.bin")).unwrap();
    let h = full.header.unwrap();
    assert_eq!(
        (h.seqno, h.tm, h.mtype),
        (Some(4242), Some(123456), Some(MessageType::Data as i32))
    );
    let fb = full.feed_back.as_ref().unwrap();
    assert_eq!(
        fb.joints.as_ref().unwrap().joints,
        [1.5, -20.25, 30.0, 0.0, 45.5, -90.0]
    );
    let pos = fb.cartesian.unwrap().pos.unwrap();
    assert_eq!((pos.x, pos.y, pos.z), (450.125, -12.5, 350.0));
    assert_eq!(fb.time.unwrap().sec, 1_700_000_000);
    assert_eq!(full.utilization_rate, Some(37.5));
    assert_eq!(full.move_index, Some(3));
    assert_eq!(full.rapi_dfrom_robot.as_ref().unwrap().dnum, [7.0, 8.0]);
    assert_eq!(full.measured_force.as_ref().unwrap().force.len(), 6);
    // The adapter's allocation-free view reads the same pose and states.
    let view = wire::decode_robot_feedback(&fixture("robot_full.bin")).unwrap();
    assert_eq!(view.feed_back.unwrap().cartesian, fb.cartesian);
    assert_eq!(
        view.mci_state.unwrap().state,
        MciStateType::MciRunning as i32
    );
    assert_eq!(
        egm::state_fault(
            view.motor_state.map(|s| s.state),
            view.mci_state.map(|s| s.state),
            view.rapid_exec_state.map(|s| s.state)
        ),
        None
    );
    let stopped = wire::decode_robot_feedback(&fixture("robot_stopped.bin")).unwrap();
    assert_eq!(
        stopped.motor_state.unwrap().state,
        MotorStateType::MotorsOff as i32
    );
    let f = egm::state_fault(
        stopped.motor_state.map(|s| s.state),
        stopped.mci_state.map(|s| s.state),
        stopped.rapid_exec_state.map(|s| s.state),
    )
    .unwrap();
    assert!(f.reason.contains("MOTORS_OFF"), "{}", f.reason);
    // What abb_robot_client's send_to_robot_cart sent.
    let cart = wire::decode_sensor(&fixture("sensor_cart.bin")).unwrap();
    let h = cart.header.unwrap();
    assert_eq!(h.mtype, Some(MessageType::Correction as i32));
    assert_eq!(h.seqno, Some(1));
    let pose = cart.planned.unwrap().cartesian.unwrap();
    let p = pose.pos.unwrap();
    assert_eq!((p.x, p.y, p.z), (451.0, -12.5, 350.0));
    assert_eq!(pose.orient.unwrap().u1, 1.0);
    assert_eq!(
        cart.speed_ref.unwrap().cartesians.unwrap().value,
        [25.0, 0.0, -5.0, 0.0, 0.0, 0.0]
    );
    let joints = wire::decode_sensor(&fixture("sensor_joints.bin")).unwrap();
    assert_eq!(
        joints.planned.unwrap().joints.unwrap().joints,
        [1.5, -20.0, 30.0, 0.0, 45.5, -90.0]
    );
}

#[test]
fn the_robot_follows_the_commanded_velocity_and_holds_on_stop() {
    let (peer, mut adapter, _) = connected(|_| {});
    let start = adapter.state().unwrap().position;
    assert!(
        (start - Vector3::new(0.45, 0.0, 0.35)).norm() < 1e-9,
        "{start:?}"
    );
    let v = Vector3::new(0.02, -0.01, 0.005);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(800) {
        adapter.command(&Command::Velocity(v)).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    adapter.stop().unwrap();
    let moving_s = t0.elapsed().as_secs_f64();
    // Held: settle one cycle, then nothing moves for 100 ms.
    std::thread::sleep(2 * CYCLE);
    let held = peer.report().position;
    std::thread::sleep(Duration::from_millis(100));
    let report = peer.report();
    let d_held = (Vector3::from(report.position) - Vector3::from(held)).norm();
    assert!(d_held < 1e-9, "moved {d_held} m while held");
    // v*t: the first command is answered within a cycle of t0, the stop
    // within a cycle of its return (CyclicEmbodiment::stop waits for it);
    // 3 cycles and the host's wake-up latency (x4) of slack. A cycle the
    // controller counted late (the adapter's answer missed it: it holds)
    // or skipped (descheduled: it integrates, with less than the cycle's
    // feed-forward) moves it less by at most v * cycle: beside two busy
    // loops up to 37 cycles were (2026-12-24).
    let moved = Vector3::from(report.position) - start;
    let expected = v * moving_s;
    let missed = report.late + report.overruns;
    let slack_s = (3 + missed) as f64 * CYCLE.as_secs_f64()
        + 4.0 * wake_latency(20, Duration::from_millis(1)).as_secs_f64();
    let err = (moved - expected).norm();
    assert!(
        err < v.norm() * slack_s,
        "moved {moved:?} m, v*t {expected:?} m ({err} m off, allowed {}; {missed} cycles late \
         or skipped)",
        v.norm() * slack_s
    );
    // Direction: the answers' pose and speed are along v.
    assert!(moved.normalize().dot(&v.normalize()) > 0.9999, "{moved:?}");
    // The adapter reports the peer's robot (within 1 mm; here the robot
    // holds, so they agree to rounding).
    let state = adapter.state().unwrap().position;
    assert!(
        (state - Vector3::from(report.position)).norm() < 1e-3,
        "{state:?} vs {:?}",
        report.position
    );
    let link = adapter.link();
    assert_eq!(link.skipped, 0);
    // The controller's clock (feedBack.time) measured the 4 ms cycle.
    assert!((link.cycle_s - 0.004).abs() < 1e-6, "{}", link.cycle_s);
    // Every answer echoed its cycle's seqno and came from the adapter
    // (read once the adapter has ended: no answer in flight).
    drop(adapter);
    std::thread::sleep(Duration::from_millis(20));
    let report = peer.report();
    // 0.9 s of 4 ms cycles is 225; at least 150 on a loaded host.
    assert!(report.answered > 150, "{report:?}");
    // Every answer echoed a seqno the controller sent: its cycle's own, or
    // an earlier one's when it came after that cycle's deadline (the
    // controller counted that cycle late). A clean-clone run saw 3 of 237
    // answers so (2026-12-24).
    let late_echoes = peer.echoed_late();
    assert_eq!(peer.echoed() + late_echoes, report.answered, "{report:?}");
    assert!(
        late_echoes <= report.late,
        "{late_echoes} late echoes: {report:?}"
    );
    assert_eq!(report.refused, 0);
}

#[test]
fn missing_answers_stop_egm_with_its_comm_timeout_and_the_adapter_reports_it_in_time() {
    // A 200 ms CommTimeout (RAPID's default is 1 s) to keep the test short.
    let (peer, mut adapter, _) = connected(|c| c.comm_timeout = Duration::from_millis(200));
    std::thread::sleep(Duration::from_millis(50));
    peer.inject(EgmFault::DropAnswers);
    let dropped = Instant::now();
    let (e, noticed) = until_error(&mut adapter, Duration::from_secs(3));
    let stopped_at = peer.stopped_at().expect("the peer stopped");
    let decided_at = peer.decided_at().expect("the peer decided");
    let report = peer.wait(Duration::from_secs(1));
    let why = report.stopped.clone().unwrap();
    assert!(why.contains("ERR_UDPUC_COMM"), "{why}");
    // The controller waited its CommTimeout (never early): the last answer
    // it took came up to a cycle before the injection, so it decided at
    // least 200 - 4 ms after it. (Measured to its last cycle sent instead,
    // a controller descheduled before deciding read as 190.5 ms, beside
    // two busy cores; 2026-12-24.)
    let waited = decided_at.duration_since(dropped).as_secs_f64() * 1e3;
    assert!(waited > 200.0 - 4.0, "decided after {waited} ms");
    let (fault, reason) = fault_of(&e);
    assert_eq!(fault, EmbodimentFault::Timeout);
    assert!(reason.contains("fell silent"), "{reason}");
    // Reported after the adapter's silence limit (cycle + 25 ms = 29 ms)
    // and within one cycle and one frame (4 + 33 ms), plus the 1 ms poll
    // and the host's wake-up latency (x4).
    let ms = noticed.duration_since(stopped_at).as_secs_f64() * 1e3;
    let late = 1.0 + 4.0 * wake_latency(20, Duration::from_millis(1)).as_secs_f64() * 1e3;
    println!("egm comm timeout: stopped after {waited:.1} ms, reported {ms:.1} ms later");
    assert!(
        ms >= 28.0 && ms < 37.0 + late,
        "{ms} ms after the last cycle (allowed 28-{})",
        37.0 + late
    );
}

#[test]
fn controller_side_stops_are_firmware_faults_in_the_controllers_words() {
    for (fault, words) in [
        (EgmFault::MotorsOff, "MOTORS_OFF"),
        (EgmFault::RapidStopped, "RAPID_STOPPED"),
    ] {
        let (peer, mut adapter, _) = connected(|_| {});
        std::thread::sleep(Duration::from_millis(20));
        peer.inject(fault);
        let t = Instant::now();
        let (e, noticed) = until_error(&mut adapter, Duration::from_secs(2));
        let (class, reason) = fault_of(&e);
        assert_eq!(class, EmbodimentFault::Firmware, "{reason}");
        assert!(reason.contains(words), "{reason}");
        // The next cycle says so: within two cycles, 1 ms poll, wake-ups.
        let ms = noticed.duration_since(t).as_secs_f64() * 1e3;
        let late = 1.0 + 4.0 * wake_latency(10, Duration::from_millis(1)).as_secs_f64() * 1e3;
        assert!(ms < 8.0 + late, "{words}: {ms} ms (allowed {})", 8.0 + late);
        // Every later call returns it.
        assert!(
            adapter
                .command(&Command::Velocity(Vector3::zeros()))
                .is_err()
        );
        let report = peer.wait(Duration::from_secs(1));
        assert!(
            report.stopped.as_deref().unwrap().contains(words),
            "{report:?}"
        );
    }
}

#[test]
fn garbage_and_corrupt_cycles_are_skipped_without_stopping() {
    let (peer, mut adapter, adapter_addr) = connected(|_| {});
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    for _ in 0..5 {
        // Not the controller's address: skipped, whatever it holds.
        stranger
            .send_to(&fixture("robot_full.bin"), adapter_addr)
            .unwrap();
        stranger.send_to(b"\xff\x00garbage", adapter_addr).unwrap();
        // Nor is garbage to the controller the sensor's answer.
        stranger.send_to(b"\x0a\x02\x08", peer.addr()).unwrap();
    }
    // Five damaged cycles, one at a time: five in a row are 20 ms of the
    // adapter's 29 ms silence limit, and a controller descheduled for 9 ms
    // more beside two busy loops then read as a stop (2026-12-24).
    for _ in 0..5 {
        peer.inject(EgmFault::Corrupt(1));
        std::thread::sleep(Duration::from_millis(12));
    }
    std::thread::sleep(Duration::from_millis(40));
    adapter
        .command(&Command::Velocity(Vector3::zeros()))
        .unwrap();
    let link = adapter.link();
    assert_eq!(link.skipped, 15, "{link:?}");
    // The 5 damaged cycles are gaps in the seqno, the session goes on.
    assert!(link.gaps >= 1, "{link:?}");
    assert!(adapter.state().is_ok());
    let report = peer.report();
    assert_eq!(report.refused, 5, "{report:?}");
    assert!(report.stopped.is_none());
}

#[test]
fn the_loopback_benchmark_answers_within_the_cycle() {
    // A controller descheduled past the adapter's 29 ms silence limit is a
    // stop to it, rightly, and the benchmark says so: a clean-clone run
    // had its adapter stop after 113 of 250 cycles (2026-12-25). That is
    // the host's doing, not an answer's latency: run once more, and fail
    // if the host does it again.
    let report = tactile_sim::peers::egm::loopback_latency(250).unwrap_or_else(|e| {
        eprintln!("the loopback run stopped ({e}); once more");
        tactile_sim::peers::egm::loopback_latency(250).unwrap()
    });
    // 250 cycles of the controller's clock: sent, or skipped while the
    // host descheduled its thread (a clean-clone run on an idle machine
    // sent 249; 2026-12-24).
    assert_eq!(report.cycles + report.overruns, 250, "{report:?}");
    // Each cycle sent was answered in its cycle (a latency recorded) or
    // counted late, the last one perhaps as the adapter ended.
    let answered = report.latency_ns.len() as u64;
    assert_eq!(answered + report.late, report.cycles, "{report:?}");
    assert!(answered > 200, "{answered} cycles answered in time");
    let (median, p99, max) = tactile_sim::peers::latency_summary(&report.latency_ns);
    println!("egm loopback: median {median} ns, p99 {p99} ns, max {max} ns");
    // The budget is the 4 ms cycle.
    assert!(median < 4_000_000, "median {median} ns");
}
