//! The KUKA RSI adapter against the simulated KR C4 RSI context on
//! loopback: the stream, the controller's stops mapped to typed errors
//! within one cycle and one camera frame, garbage skipped, `stop()`
//! holding the robot; and the codec against the fixtures captured from
//! RSIPI (tests/fixtures/industrial/rsi).

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use tactile::embodiment::cyclic::CyclicEmbodiment;
use tactile::embodiment::rsi::{self, RsiConfig, RsiProtocol, RsiStatus, wire};
use tactile::embodiment::udp::bridge::clock::wake_latency;
use tactile::embodiment::{Command, Embodiment};
use tactile::error::{EmbodimentFault, Error};
use tactile_sim::peers::rsi::{RSI_OFF, RsiFault, RsiPeer, RsiPeerConfig, loopback_robot};

const START: [f64; 3] = [0.45, 0.0, 0.35];
const CYCLE: Duration = rsi::RSI_CYCLE;

fn loopback() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 0))
}

/// A peer sending to a freshly bound adapter, connected.
fn session(
    peer: impl FnOnce(RsiPeerConfig) -> RsiPeerConfig,
) -> (RsiPeer, CyclicEmbodiment, RsiStatus, SocketAddr) {
    let protocol = RsiProtocol::bind(&RsiConfig::new(loopback())).unwrap();
    let sensor = protocol.local_addr().unwrap();
    let peer = RsiPeer::start(peer(RsiPeerConfig::new(sensor, START))).unwrap();
    let (embodiment, status) = rsi::start(protocol, &loopback_robot(START)).unwrap();
    (peer, embodiment, status, sensor)
}

/// Commands `v` every cycle for `t`.
fn drive(e: &mut CyclicEmbodiment, v: Vector3<f64>, t: Duration) {
    let end = Instant::now() + t;
    while Instant::now() < end {
        e.command(&Command::Velocity(v)).unwrap();
        std::thread::sleep(CYCLE);
    }
}

fn peer_position(peer: &RsiPeer) -> Vector3<f64> {
    Vector3::from(peer.report().position)
}

/// Polls `state()` until it fails: the error and when.
fn wait_for_error(e: &mut CyclicEmbodiment, within: Duration) -> (Error, Instant) {
    let end = Instant::now() + within;
    loop {
        if let Err(err) = e.state() {
            return (err, Instant::now());
        }
        assert!(Instant::now() < end, "no error within {within:?}");
        std::thread::sleep(Duration::from_micros(500));
    }
}

/// The adapter's detection of a stop, ms after the peer stopped: never
/// before silent_after (cycle + 25 ms) less the cycle the peer spent
/// waiting for its last answer; at most one cycle and a camera frame
/// (33 ms), plus the scheduler's wake-up latency measured now (four
/// wake-ups: the peer's, the I/O thread's, the poller's, slack).
fn assert_detected_in_time(peer: &RsiPeer, stopped: Instant, seen: Instant) {
    if peer.overruns() > 0 {
        // The simulated controller itself stalled for cycles (a loaded
        // host): a silence the adapter rightly takes for a stop, so there
        // is no stop time to measure against.
        eprintln!(
            "the peer missed {} cycles: detection time not measured",
            peer.overruns()
        );
        return;
    }
    let ms = seen.duration_since(stopped).as_secs_f64() * 1e3;
    let latency_ms = wake_latency(50, Duration::from_millis(1)).as_secs_f64() * 1e3;
    let cycle_ms = CYCLE.as_secs_f64() * 1e3;
    let bound = cycle_ms + 33.0 + 4.0 * latency_ms + 2.0;
    assert!(
        ms >= 25.0 - cycle_ms - 1.0 && ms <= bound,
        "stop detected {ms:.1} ms after it happened (bound {bound:.1} ms)"
    );
    eprintln!("stop detected {ms:.1} ms after the controller stopped (bound {bound:.1} ms)");
}

#[test]
fn the_robot_follows_the_commanded_velocity() {
    let (peer, mut e, status, _) = session(|c| c);
    let first = e.state().unwrap().position;
    assert!((first - Vector3::from(START)).norm() < 1e-6, "{first:?}");
    let v = Vector3::new(0.02, -0.01, 0.005);
    let t0 = Instant::now();
    drive(&mut e, v, Duration::from_millis(800));
    e.stop().unwrap();
    let t = t0.elapsed().as_secs_f64();
    std::thread::sleep(3 * CYCLE);
    let moved = peer_position(&peer) - Vector3::from(START);
    // v*t, give or take the cycle before the first answer carried v and
    // the one after the stop (2 cycles), and a wake-up of the commanding
    // thread: 3 cycles of |v| is 0.28 mm.
    let slack = v.norm() * 3.0 * CYCLE.as_secs_f64();
    if peer.overruns() == 0 {
        assert!(
            (moved - v * t).norm() < slack,
            "moved {moved:?} m in {t:.3} s at {v:?} m/s (slack {slack:.2e} m)"
        );
    } else {
        // The simulated controller itself missed cycles (a loaded host):
        // its robot moved for fewer cycles than the wall clock counts, and
        // never further than commanded.
        eprintln!("the peer missed {} cycles", peer.overruns());
        assert!(
            moved.norm() < (v * t).norm() + slack,
            "moved {moved:?} m in {t:.3} s at {v:?} m/s"
        );
    }
    // The direction is v's within the cycle-quantised slack.
    assert!(moved.normalize().dot(&v.normalize()) > 0.999, "{moved:?}");
    // The adapter reports the peer's robot (the telegram's 0.1 um).
    let state = e.state().unwrap();
    assert!((state.position - peer_position(&peer)).norm() < 1e-3);
    // The cycle on the controller's clock: IPOC steps of 4 ms.
    let link = e.link();
    assert!((link.cycle_s - 0.004).abs() < 1e-9, "{}", link.cycle_s);
    let report = peer.report();
    // 0.8 s of 4 ms cycles: 200, of which at least 3/4 on a loaded host.
    assert!(link.cycles >= 150, "{link:?}");
    // Every answer the adapter sent the controller took, or counted late
    // (it came after the cycle's deadline: 20 of 205 beside a two-thread
    // test run, 2026-12-24); the last cycle or two may be in flight.
    assert!(
        link.answered.abs_diff(report.answered + report.late) <= 2,
        "{link:?} {report:?}"
    );
    // The count the controller reported is its own (it may have counted
    // one more since its last telegram).
    assert!(status.controller_late() <= report.late && report.late <= status.controller_late() + 1);
    assert_eq!(report.refused, 0);
    let (median, p99, max) = tactile_sim::peers::latency_summary(&report.latency_ns);
    eprintln!(
        "{} cycles; answer latency median {:.3} ms, p99 {:.3} ms, max {:.3} ms (budget 4 ms)",
        report.cycles,
        median as f64 * 1e-6,
        p99 as f64 * 1e-6,
        max as f64 * 1e-6
    );
    // The answer within the controller's 4 ms cycle, always: the peer
    // counted none late (a loaded host may: 2 of 200 allowed).
    assert!(report.late <= 2, "{report:?}");
    e.close().unwrap();
}

#[test]
fn the_ipo_mode_runs_at_12_ms() {
    let protocol = RsiProtocol::bind(&RsiConfig {
        cycle: Duration::from_millis(12),
        ..RsiConfig::new(loopback())
    })
    .unwrap();
    let sensor = protocol.local_addr().unwrap();
    let peer = RsiPeer::start(RsiPeerConfig {
        cycle: Duration::from_millis(12),
        ..RsiPeerConfig::new(sensor, START)
    })
    .unwrap();
    let (mut e, _) = rsi::start(protocol, &loopback_robot(START)).unwrap();
    let v = Vector3::new(0.0, 0.0, -0.02);
    let t0 = Instant::now();
    drive(&mut e, v, Duration::from_millis(600));
    e.stop().unwrap();
    let t = t0.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(36));
    let moved = peer_position(&peer) - Vector3::from(START);
    // Three 12 ms cycles of |v|, as above: 0.72 mm.
    let slack = v.norm() * 3.0 * 0.012;
    assert!(
        (moved - v * t).norm() < slack,
        "moved {moved:?} in {t:.3} s"
    );
    assert!((e.link().cycle_s - 0.012).abs() < 1e-9);
}

#[test]
fn lost_answers_stop_the_rsi_context_and_the_adapter_says_so() {
    // Timeout 20 (80 ms) rather than KUKA's example 100: the same count,
    // less time for a loaded host to stall the simulated controller.
    let (peer, mut e, status, _) = session(|c| RsiPeerConfig {
        timeout_packets: 20,
        ..c
    });
    drive(
        &mut e,
        Vector3::new(0.01, 0.0, 0.0),
        Duration::from_millis(100),
    );
    peer.inject(RsiFault::DropAnswers(u64::MAX));
    // 21 late cycles: 84 ms; the commands go on meanwhile.
    let end = Instant::now() + Duration::from_secs(2);
    while peer.stopped_at().is_none() && Instant::now() < end {
        let _ = e.command(&Command::Velocity(Vector3::new(0.01, 0.0, 0.0)));
        std::thread::sleep(Duration::from_micros(500));
    }
    let stopped = peer.stopped_at().expect("the peer did not stop");
    let (err, seen) = wait_for_error(&mut e, Duration::from_millis(200));
    assert_detected_in_time(&peer, stopped, seen);
    let Error::Embodiment { fault, reason, .. } = &err else {
        panic!("{err:?}");
    };
    assert_eq!(*fault, EmbodimentFault::Timeout);
    assert!(reason.contains("RSITimeout"), "{reason}");
    if peer.overruns() == 0 {
        // The controller's last telegram counted Timeout = 20 late answers;
        // the 21st stopped it.
        assert!(reason.contains("<Delay D=\"20\"/>"), "{reason}");
        assert_eq!(status.controller_late(), 20);
    }
    let report = peer.report();
    assert_eq!(report.late, 21);
    assert!(report.stopped.as_deref().unwrap().contains("RSITimeout"));
    // Stopped means silent.
    std::thread::sleep(5 * CYCLE);
    assert_eq!(peer.report().cycles, report.cycles);
    // Every later call returns the same error.
    assert!(matches!(
        e.command(&Command::Velocity(Vector3::zeros())),
        Err(Error::Embodiment {
            fault: EmbodimentFault::Timeout,
            ..
        })
    ));
}

#[test]
fn the_krl_program_ending_is_reported() {
    let (peer, mut e, _, _) = session(|c| c);
    drive(
        &mut e,
        Vector3::new(0.0, 0.01, 0.0),
        Duration::from_millis(60),
    );
    peer.inject(RsiFault::ControllerStop);
    let (err, seen) = wait_for_error(&mut e, Duration::from_millis(300));
    let stopped = peer.stopped_at().expect("the peer did not stop");
    assert_detected_in_time(&peer, stopped, seen);
    let Error::Embodiment { fault, reason, .. } = &err else {
        panic!("{err:?}");
    };
    assert_eq!(*fault, EmbodimentFault::Timeout);
    assert!(
        reason.contains("RSI_OFF") && reason.contains("without"),
        "{reason}"
    );
    assert_eq!(peer.report().stopped.as_deref(), Some(RSI_OFF));
}

#[test]
fn corrupt_telegrams_and_strangers_are_skipped() {
    let (peer, mut e, _, sensor) = session(|c| c);
    drive(&mut e, Vector3::zeros(), Duration::from_millis(40));
    let before = peer.report();
    peer.inject(RsiFault::CorruptRob(5));
    // A stranger: garbage, and a well-formed telegram with a newer IPOC
    // that would move the reported pose by a metre.
    let stranger = UdpSocket::bind(loopback()).unwrap();
    let forged = b"<Rob Type=\"KUKA\"><RIst X=\"1450\" Y=\"0\" Z=\"350\" A=\"0\" B=\"180\" C=\"0\"/><IPOC>9000000000</IPOC></Rob>";
    for _ in 0..10 {
        stranger.send_to(b"\x00\xffnot RSI", sensor).unwrap();
        stranger.send_to(forged, sensor).unwrap();
    }
    drive(&mut e, Vector3::zeros(), Duration::from_millis(120));
    let state = e.state().expect("the session survives");
    assert!(
        (state.position - Vector3::from(START)).norm() < 1e-6,
        "{state:?}"
    );
    let link = e.link();
    // 20 from the stranger, 5 corrupt telegrams.
    assert!(link.skipped >= 25, "{link:?}");
    let report = peer.report();
    assert!(report.stopped.is_none());
    // The corrupt cycles went unanswered: late at the controller.
    assert!(report.late - before.late >= 5, "{before:?} {report:?}");
    assert!(report.answered > before.answered + 10, "{report:?}");
}

#[test]
fn stop_holds_the_robot() {
    let (peer, mut e, _, _) = session(|c| c);
    drive(
        &mut e,
        Vector3::new(-0.03, 0.0, 0.0),
        Duration::from_millis(200),
    );
    e.stop().unwrap();
    std::thread::sleep(2 * CYCLE);
    let held = peer_position(&peer);
    assert!(held.x < START[0] - 0.003, "{held:?}");
    std::thread::sleep(Duration::from_millis(150));
    // Zero corrections since: not a tenth of a micrometre.
    assert!((peer_position(&peer) - held).norm() < 1e-7);
    assert!((e.state().unwrap().position - held).norm() < 1e-3);
}

#[test]
fn the_peer_refuses_wrong_answers() {
    // A hand-made sensor: the peer's checks, on bytes written here.
    let sensor = UdpSocket::bind(loopback()).unwrap();
    sensor
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    // HOLDON=0: a late cycle applies no correction.
    let peer = RsiPeer::start(RsiPeerConfig {
        hold_on: false,
        ..RsiPeerConfig::new(sensor.local_addr().unwrap(), START)
    })
    .unwrap();
    let mut buf = [0u8; 2048];
    // Answers the newest telegram (a sensor that fell behind skips the
    // older ones, as the adapter does).
    let mut answer = |reply: &dyn Fn(u64) -> String| {
        let (mut n, from) = sensor.recv_from(&mut buf).unwrap();
        sensor.set_nonblocking(true).unwrap();
        while let Ok((m, _)) = sensor.recv_from(&mut buf[..]) {
            n = m;
        }
        sensor.set_nonblocking(false).unwrap();
        let rob = wire::decode_rob(&buf[..n]).unwrap();
        sensor.send_to(reply(rob.ipoc).as_bytes(), from).unwrap();
        rob
    };
    let good = |ipoc: u64| {
        format!(
            "<Sen Type=\"ImFree\"><RKorr X=\"0.5\" Y=\"0\" Z=\"0\" A=\"0\" B=\"0\" C=\"0\"/><IPOC>{ipoc}</IPOC></Sen>"
        )
    };
    let first = answer(&good);
    assert_eq!(first.rist[..3], [450.0, 0.0, 350.0]);
    // A wrong IPOC, a wrong Type, garbage: each refused, each cycle late.
    // The IPOC is far from any cycle's: ipoc + 4, once this thread ran a
    // cycle late, was the next cycle's own and moved the robot (beside a
    // two-thread test run; 2026-12-24).
    answer(&|ipoc| good(ipoc + 4_000));
    answer(&|ipoc| good(ipoc).replace("ImFree", "Other"));
    answer(&|_| "<Sen".into());
    let after = answer(&good);
    // Only the good answers the controller took in time moved the robot,
    // 0.5 mm each: the first, unless this thread was a cycle late (then
    // it discards it, as an earlier cycle's, and counts that cycle late).
    let taken = peer.report().answered;
    assert!(taken <= 1, "{taken} answers taken");
    assert_eq!(after.rist[0], 450.0 + 0.5 * taken as f64);
    // The refused answers' cycles were late (and any this thread skipped,
    // a cycle behind); a controller that never took an answer counts none
    // (its context is not attached yet).
    let delay = after.delay.unwrap();
    assert!(
        delay >= 3 * taken && (taken == 1 || delay == 0),
        "Delay {delay}"
    );
    std::thread::sleep(2 * CYCLE);
    let report = peer.wait(Duration::ZERO);
    assert_eq!(report.refused, 3);
    assert!(report.answered >= 2);
}

#[test]
fn fixtures_are_the_codecs_bytes() {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/fixtures/industrial/rsi/"
    );
    let read = |name: &str| std::fs::read(format!("{dir}{name}")).unwrap();
    // RSIPI's answer: the adapter's encoder writes the same bytes.
    let sen = read("sen_rsipi.xml");
    let decoded = wire::decode_sen(&sen, "RKorr").unwrap();
    assert_eq!(decoded.sen_type, b"ImFree");
    assert_eq!(decoded.ipoc, 1_000_004);
    let k = [0.02, -0.01, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(decoded.correction, Some(k));
    let mut out = Vec::with_capacity(256);
    wire::encode_sen(
        &mut out,
        "ImFree",
        Some("RSIPI: Client started"),
        "RKorr",
        &k,
        1_000_004,
    );
    assert_eq!(String::from_utf8_lossy(&out), String::from_utf8_lossy(&sen));
    // The controller's telegram from the spec: the peer's encoder's bytes.
    let pose = [450.02, -0.01, 350.0, 0.0, 180.0, 0.0];
    let rob = read("rob_kuka.xml");
    wire::encode_rob(&mut out, &pose, &pose, 3, 1_000_004, 4);
    assert_eq!(String::from_utf8_lossy(&out), String::from_utf8_lossy(&rob));
    // Both telegrams, RSIPI's emulation too, decode to the same values.
    for name in ["rob_kuka.xml", "rob_rsipi.xml"] {
        let r = wire::decode_rob(&read(name)).unwrap();
        assert_eq!(
            (r.rist, r.rsol, r.delay, r.ipoc),
            (pose, Some(pose), Some(3), 1_000_004),
            "{name}"
        );
    }
}

#[test]
fn the_benchmarks_loopback_run_answers_every_cycle() {
    let report = tactile_sim::peers::rsi::loopback_latency(100).unwrap();
    assert_eq!(report.cycles, 100);
    // Each cycle answered in time or counted late (the last may be in
    // flight as the adapter ends). A loaded host misses a few: 6 of 100
    // beside a two-thread test run (2026-12-24); 90 are required.
    assert!(
        report.answered + report.late + 1 >= report.cycles,
        "{report:?}"
    );
    assert!(report.answered >= 90, "{report:?}");
    assert_eq!(report.latency_ns.len() as u64, report.answered);
    // 10 mm/s along x for the answered cycles: 0.04 mm each.
    let moved = report.position[0] - START[0];
    assert!(
        moved > 0.0 && moved <= 100.0 * 0.01 * 0.004 + 1e-9,
        "{moved}"
    );
    assert!(report.stopped.is_none());
}
