//! The bridge end to end on 127.0.0.1 through real UDP sockets: the host,
//! the reference receiver, and between them (where faults are wanted) the
//! seeded lossy relay.
//!
//! The receiver records every set-point it applies; each one is checked
//! against what the host sent under that sequence number, for sequence
//! monotonicity, and for its true age (host and receiver share
//! `CLOCK_MONOTONIC` here).

use std::collections::HashMap;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use tactile_firmware_bridge::clock::{monotonic_ns, wake_latency};
use tactile_firmware_bridge::host::{BridgeHost, HostConfig, LinkState};
use tactile_firmware_bridge::receiver::{Applied, ReceiverConfig, ReceiverHandle};
use tactile_firmware_bridge::relay::{Direction, Faults, Relay};
use tactile_firmware_bridge::wire::*;

fn loopback() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

/// The robot's key, on both ends.
const KEY: Psk = Psk::new([0x5c; KEY_LEN]);

fn receiver(allow: Option<SocketAddr>) -> ReceiverHandle {
    let mut c = ReceiverConfig::new(loopback(), KEY);
    c.record = 100_000;
    if let Some(a) = allow {
        c.allow = vec![a];
    }
    ReceiverHandle::spawn(c).expect("receiver on loopback")
}

fn host(peer: SocketAddr) -> BridgeHost {
    BridgeHost::bind(HostConfig::new(peer, KEY)).expect("host on loopback")
}

/// The set-point of tick `k`: every tick a different value.
fn velocity(k: u64) -> SetPoint {
    SetPoint {
        kind: SetPointKind::Velocity,
        value: [0.05, 0.001 * (k % 7) as f64, -0.0001 * k as f64 / 100.0],
    }
}

/// Streams `ticks` set-points every `period`, polling before each; returns
/// what was sent under each sequence number.
fn stream(
    host: &mut BridgeHost,
    ticks: u64,
    period: Duration,
    set_point: impl Fn(u64) -> SetPoint,
) -> HashMap<u64, (u64, SetPoint)> {
    let mut sent = HashMap::new();
    let start = monotonic_ns();
    for k in 0..ticks {
        let due = start + k * period.as_nanos() as u64;
        while monotonic_ns() < due {
            std::thread::sleep(Duration::from_micros(100));
        }
        host.poll().expect("poll");
        let sp = set_point(k);
        let h = host.send_set_point(sp).expect("send");
        sent.insert(h.sequence, (h.timestamp_ns, sp));
    }
    sent
}

/// Every applied set-point is one the host sent, with its value, in
/// increasing sequence order, and not older than the max age (plus the
/// estimator's floor, the fastest packet's latency).
fn check_applied(applied: &[Applied], sent: &HashMap<u64, (u64, SetPoint)>, max_age: Duration) {
    let mut last = 0;
    for a in applied {
        let (ts, sp) = sent
            .get(&a.header.sequence)
            .unwrap_or_else(|| panic!("applied a set-point never sent: {a:?}"));
        assert_eq!(a.header.timestamp_ns, *ts, "{a:?}");
        assert_eq!(a.set_point, *sp, "applied a different value: {a:?}");
        assert!(a.header.sequence > last, "sequence went back: {a:?}");
        last = a.header.sequence;
        let true_age = a.applied_ns - a.header.timestamp_ns;
        assert!(
            true_age <= max_age.as_nanos() as u64 + 1_000_000,
            "applied a {true_age} ns old set-point"
        );
        assert!(a.estimated_age_ns <= max_age.as_nanos() as u64);
    }
}

#[test]
fn normal_streaming_applies_every_set_point_and_reports_position() {
    let rx = receiver(None);
    let mut host = host(rx.local_addr());
    assert_eq!(host.link().tos().unwrap(), 0xB8, "DSCP EF");
    host.connect(Duration::from_secs(2), Duration::from_millis(10))
        .expect("handshake");
    assert_eq!(host.link_state(), LinkState::Up);
    let sent = stream(&mut host, 200, Duration::from_millis(2), velocity);
    std::thread::sleep(Duration::from_millis(5));
    host.poll().unwrap();
    let applied = rx.applied();
    check_applied(&applied, &sent, Duration::from_millis(25));
    // Loopback is lossless unless the receiver was descheduled for long.
    assert!(applied.len() >= 190, "applied {} of 200", applied.len());
    let status = host.latest().unwrap().status;
    assert_eq!(status.applied_sequence, *sent.keys().max().unwrap());
    assert_eq!(status.state, ReceiverState::Running);
    // 0.05 m/s along x from the first set-point's arrival to the
    // snapshot, as the receiver's clock measured them (a busy host streams
    // for longer than 0.4 s), less the 10 ms ramp at 5 m/s² (0.25 mm).
    // The receiver integrates with the new velocity over each step, which
    // gains a dt/2 x 5 m/s² x 10 ms over the ramp: 25 um at its 1 ms tick,
    // more when a busy host spaces its steps (up to the tick plus the
    // scheduler's wake-up latency measured now, 4x, plus 2 ms).
    let snap = rx.snapshot();
    let moving_s = (snap.now_ns - applied[0].applied_ns) as f64 * 1e-9;
    let want = 0.05 * moving_s - 0.05 * 0.01 / 2.0;
    let x = snap.position[0];
    let latency_s = wake_latency(50, Duration::from_millis(1)).as_secs_f64();
    let step_s = 1e-3 + 4.0 * latency_s + 2e-3;
    let tolerance = 0.05 * 1e-3 + 0.5 * 5.0 * 0.01 * step_s;
    eprintln!(
        "x = {x:.6} m after {moving_s:.4} s, the law gives {want:.6} m (allowed +-{:.0} um)",
        tolerance * 1e6
    );
    assert!((x - want).abs() < tolerance, "x = {x} m, want {want} m");
    let snap = rx.shutdown();
    assert_eq!(snap.counters.rejected(), 0);
    assert_eq!(snap.counters.foreign, 0);
}

#[test]
fn loss_duplication_reordering_and_corruption_never_apply_a_bad_set_point() {
    let faults = Faults {
        drop: 0.1,
        duplicate: 0.1,
        reorder: 0.1,
        corrupt: 0.1,
        reorder_delay: Duration::from_millis(3),
    };
    let rx_probe = receiver(None);
    let relay = Relay::spawn(rx_probe.local_addr(), faults, faults, 7).unwrap();
    let mut host = host(relay.host_side());
    host.connect(Duration::from_secs(2), Duration::from_millis(10))
        .expect("handshake through the relay");
    let sent = stream(&mut host, 1000, Duration::from_millis(1), velocity);
    std::thread::sleep(Duration::from_millis(10));
    host.poll().unwrap();
    let applied = rx_probe.applied();
    check_applied(&applied, &sent, Duration::from_millis(25));
    let r = relay.counters().to_receiver;
    let c = rx_probe.shutdown().counters;
    eprintln!(
        "relay to receiver {r:?}\nreceiver {c:?}\nhost {:?}",
        host.counters()
    );
    assert!(r.dropped > 50 && r.duplicated > 50 && r.delayed > 50 && r.corrupted > 50);
    // Every corrupted datagram that arrived was refused by its tag, its
    // format, or (a bit of its session flipped) as of no known session. A
    // receiver thread descheduled long enough (a busy host) loses a few
    // datagrams in its small socket buffer; those are counted apart.
    let lost = r.forwarded.saturating_sub(c.received);
    eprintln!("{lost} datagrams lost in the receiver's socket buffer");
    let refused = c.rejected_tag + c.rejected_format + c.rejected_session;
    assert!(
        refused <= r.corrupted && refused + lost >= r.corrupted,
        "{c:?} {r:?}"
    );
    assert!(c.rejected_tag > 0);
    // Each duplicate refused by its sequence (unless lost); delayed ones
    // mostly too.
    assert!(c.rejected_sequence + lost >= r.duplicated, "{c:?} {r:?}");
    assert!(c.rejected_sequence <= r.duplicated + r.delayed);
    // Everything that arrived is accounted for.
    assert_eq!(
        c.received,
        c.applied + c.heartbeats + c.stops + c.challenges + c.rejected()
    );
    assert_eq!(c.applied as usize, applied.len());
    assert!(applied.len() > 600, "{} applied", applied.len());
    // The host refused corrupted and out-of-order statuses.
    let h = host.counters();
    let back = relay.counters().to_host;
    let lost_back = back.forwarded.saturating_sub(h.link.received);
    assert!(h.rejected_decode <= back.corrupted && h.rejected_decode + lost_back >= back.corrupted);
    assert!(h.rejected_sequence + lost_back >= back.duplicated);
}

#[test]
fn a_stalled_network_delivers_old_set_points_that_are_refused() {
    let rx = receiver(None);
    let relay = Relay::spawn(rx.local_addr(), Faults::default(), Faults::default(), 1).unwrap();
    let mut host = host(relay.host_side());
    host.connect(Duration::from_secs(2), Duration::from_millis(10))
        .unwrap();
    let mut sent = stream(&mut host, 20, Duration::from_millis(2), velocity);
    // 60 ms of set-points queue up in the network, then arrive at once.
    relay.hold(Direction::ToReceiver, true);
    sent.extend(stream(&mut host, 30, Duration::from_millis(2), velocity));
    relay.hold(Direction::ToReceiver, false);
    sent.extend(stream(&mut host, 20, Duration::from_millis(2), velocity));
    std::thread::sleep(Duration::from_millis(5));
    let applied = rx.applied();
    check_applied(&applied, &sent, Duration::from_millis(25));
    let c = rx.shutdown().counters;
    // The burst's older set-points are refused as too old (18 of the 30
    // idle), or by their sequence when the relay, descheduled on a busy
    // host, forwards them after newer ones; the rest are lost in the small
    // receive buffer. That none too old was applied, check_applied says.
    eprintln!(
        "of the burst: {} refused as too old, {} by sequence",
        c.rejected_age, c.rejected_sequence
    );
    assert!(c.rejected_age + c.rejected_sequence >= 1, "{c:?}");
    assert_eq!(c.watchdog_trips, 1, "the stall outlasted the watchdog");
}

#[test]
fn the_receiver_stops_within_its_watchdog_when_the_host_goes_silent() {
    let rx = receiver(None);
    let relay = Relay::spawn(rx.local_addr(), Faults::default(), Faults::default(), 2).unwrap();
    let mut host = host(relay.host_side());
    host.connect(Duration::from_secs(2), Duration::from_millis(10))
        .unwrap();
    stream(&mut host, 100, Duration::from_millis(2), velocity);
    let mut transitions = vec![host.link_state()];
    // The host goes silent (its traffic is lost) but keeps watching.
    relay.silence(Direction::ToReceiver, true);
    let end = monotonic_ns() + 400_000_000;
    while monotonic_ns() < end {
        host.send_heartbeat().unwrap();
        let s = host.poll().unwrap();
        if transitions.last() != Some(&s) {
            transitions.push(s);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let snap = rx.snapshot();
    assert_eq!(snap.state, ReceiverState::StoppedByWatchdog);
    let latency_ms = wake_latency(50, Duration::from_millis(1)).as_secs_f64() * 1e3;
    eprintln!("this host wakes a sleeping thread up to {latency_ms:.2} ms late");
    let trip_ms = (snap.watchdog_tripped_ns - snap.last_valid_ns) as f64 * 1e-6;
    let rest_ms = (snap.came_to_rest_ns - snap.last_valid_ns) as f64 * 1e-6;
    eprintln!(
        "watchdog: stopped {trip_ms:.2} ms after the last set-point, at rest after {rest_ms:.2} ms"
    );
    // Never early; late by at most the 1 ms tick and the scheduler's
    // wake-up latency as measured now (4x, plus 2 ms: it varies).
    let late_ms = 1.0 + 4.0 * latency_ms + 2.0;
    assert!(
        trip_ms > 50.0 && trip_ms < 50.0 + late_ms,
        "tripped {trip_ms} ms after the last valid message (allowed 50-{} ms)",
        50.0 + late_ms
    );
    // 0.05 m/s at 20 m/s² comes to rest in 2.5 ms, counted from the step
    // before the trip (the trip's step brakes over the time since then,
    // which a descheduled receiver makes long): never before the trip.
    assert!(
        rest_ms >= trip_ms && rest_ms < trip_ms + 3.0 + late_ms,
        "{rest_ms}"
    );
    assert_eq!(snap.velocity, [0.0; 3]);
    // Statuses stop with the host's traffic; the receiver sends one more
    // when its watchdog trips (about when the host would call the link
    // degraded, so the host may see a flicker of Up there); then nothing
    // reaches the receiver and nothing comes back: degraded, then down.
    let n = transitions.len();
    assert!(
        n >= 3
            && transitions[0] == LinkState::Up
            && transitions[n - 2] == LinkState::Degraded
            && transitions[n - 1] == LinkState::Down,
        "link state as the host saw it: {transitions:?}"
    );
    assert_eq!(
        host.latest().unwrap().status.state,
        ReceiverState::StoppedByWatchdog
    );
    // The link comes back, and so does motion.
    relay.silence(Direction::ToReceiver, false);
    stream(&mut host, 20, Duration::from_millis(2), velocity);
    std::thread::sleep(Duration::from_millis(3));
    host.poll().unwrap();
    assert_eq!(host.link_state(), LinkState::Up);
    assert_eq!(rx.snapshot().state, ReceiverState::Running);
    assert!(host.counters().state_changes >= 3);
}

#[test]
fn a_stop_is_obeyed_through_a_lossy_link() {
    let rx = receiver(None);
    let faults = Faults {
        drop: 0.3,
        ..Faults::default()
    };
    let relay = Relay::spawn(rx.local_addr(), faults, Faults::default(), 3).unwrap();
    let mut host = host(relay.host_side());
    host.connect(Duration::from_secs(2), Duration::from_millis(10))
        .unwrap();
    stream(&mut host, 50, Duration::from_millis(2), velocity);
    let t = monotonic_ns();
    host.send_stop(StopReason::Requested).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    let snap = rx.snapshot();
    assert_eq!(snap.state, ReceiverState::StoppedByCommand);
    assert_eq!(snap.velocity, [0.0; 3]);
    assert!(snap.came_to_rest_ns > t);
    host.poll().unwrap();
    assert_eq!(
        host.latest().unwrap().status.state,
        ReceiverState::StoppedByCommand
    );
}

#[test]
fn packets_from_peers_not_on_the_allow_list_are_ignored_and_counted() {
    // The receiver reads only the relay's address, the host only the
    // relay's: the relay needs the receiver's port first, so take a free
    // one and give it to the receiver.
    let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
    let rx_addr = probe.local_addr().unwrap();
    drop(probe);
    let relay = Relay::spawn(rx_addr, Faults::default(), Faults::default(), 4).unwrap();
    let mut c = ReceiverConfig::new(rx_addr, KEY);
    c.allow = vec![relay.receiver_side()];
    c.record = 1000;
    let rx = ReceiverHandle::spawn(c).expect("rebind the probed port");
    let mut host = host(relay.host_side());
    host.connect(Duration::from_secs(2), Duration::from_millis(10))
        .unwrap();
    let sent = stream(&mut host, 20, Duration::from_millis(2), velocity);

    // A stranger on loopback sends well-formed set-points and statuses of
    // the host's session (sealed with a key of its own: it has not ours).
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    let session = host.session().unwrap();
    let forged = Psk::new([0x99; KEY_LEN]).session_keys(&[0; 16], &[0; 16], session);
    let mut buf = [0u8; MAX_MESSAGE_LEN];
    for k in 1..=10u64 {
        let sp = Message::new(
            Header {
                session,
                sequence: k,
                timestamp_ns: monotonic_ns(),
            },
            Body::SetPoint(SetPoint {
                kind: SetPointKind::Velocity,
                value: [-0.4, 0.0, 0.0],
            }),
        );
        let n = sp.encode(&forged.host_to_receiver, &mut buf).unwrap();
        stranger.send_to(&buf[..n], rx.local_addr()).unwrap();
        let st = Message::new(
            Header {
                session,
                sequence: 1_000_000 + k,
                timestamp_ns: monotonic_ns(),
            },
            Body::Status(Status {
                applied_sequence: 0,
                state: ReceiverState::Idle,
                watchdog_us: 1,
                rejected: 0,
                position: [9.0; 3],
                velocity: [0.0; 3],
            }),
        );
        let n = st.encode(&forged.receiver_to_host, &mut buf).unwrap();
        stranger.send_to(&buf[..n], host.local_addr()).unwrap();
        // Read as a control loop would (the small buffer holds a few only).
        std::thread::sleep(Duration::from_millis(1));
        host.poll().unwrap();
    }
    std::thread::sleep(Duration::from_millis(10));
    host.poll().unwrap();
    assert_eq!(host.counters().link.foreign, 10);
    assert_ne!(host.latest().unwrap().status.position, [9.0; 3]);
    let applied = rx.applied();
    check_applied(&applied, &sent, Duration::from_millis(25));
    let snap = rx.shutdown();
    assert_eq!(snap.counters.foreign, 10);
    assert_eq!(snap.counters.rejected(), 0);
    assert!(
        snap.position[0] > 0.0,
        "never moved by the stranger's -0.4 m/s"
    );
}

/// How late (ms) a deadline on the receiver's thread may be met here now:
/// its 1 ms tick and the scheduler's wake-up latency as measured now (4x,
/// plus 2 ms: it varies).
fn lateness_ms() -> f64 {
    let latency_ms = wake_latency(50, Duration::from_millis(1)).as_secs_f64() * 1e3;
    eprintln!("this host wakes a sleeping thread up to {latency_ms:.2} ms late");
    1.0 + 4.0 * latency_ms + 2.0
}

#[test]
fn a_host_that_only_sends_heartbeats_stops_the_robot_within_the_set_point_lifetime() {
    let rx = receiver(None);
    let mut host = host(rx.local_addr());
    let first = host
        .connect(Duration::from_secs(2), Duration::from_millis(10))
        .unwrap();
    assert_eq!(first.status.watchdog_us, 50_000);
    assert_eq!(
        host.receiver_timing(),
        Some((Duration::from_millis(50), Duration::from_millis(50)))
    );
    stream(&mut host, 20, Duration::from_millis(2), velocity);
    // The control thread dies; its heartbeat thread carries on every 5 ms
    // for 300 ms (version 1 kept the robot moving as long as it did).
    let end = monotonic_ns() + 300_000_000;
    while monotonic_ns() < end {
        host.send_heartbeat().unwrap();
        host.poll().unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    host.poll().unwrap();
    let late_ms = lateness_ms();
    let snap = rx.shutdown();
    let last_set_point = host.last_set_point().unwrap().0.timestamp_ns;
    let expired_ms = (snap.expired_ns - last_set_point) as f64 * 1e-6;
    eprintln!("stopped {expired_ms:.2} ms after the last set-point was sent");
    assert_eq!(snap.state, ReceiverState::SetPointExpired);
    assert_eq!(snap.velocity, [0.0; 3]);
    assert_eq!(
        snap.counters.watchdog_trips, 0,
        "the heartbeats kept it alive"
    );
    assert_eq!(snap.counters.expiries, 1);
    assert!(snap.counters.heartbeats >= 20, "{:?}", snap.counters);
    // Never before the lifetime counted from the set-point's arrival (after
    // its sending); late by at most the receiver's lateness.
    assert!(
        expired_ms > 50.0 && expired_ms < 50.0 + late_ms,
        "expired {expired_ms} ms after sending (allowed 50-{} ms)",
        50.0 + late_ms
    );
    assert_eq!(
        host.latest().unwrap().status.state,
        ReceiverState::SetPointExpired
    );
}

#[test]
fn a_host_reconnecting_with_the_same_configuration_gets_a_new_session_and_moves_the_robot() {
    let rx = receiver(None);
    let config = HostConfig::new(rx.local_addr(), KEY);
    let mut first = BridgeHost::bind(config.clone()).unwrap();
    first
        .connect(Duration::from_secs(2), Duration::from_millis(10))
        .unwrap();
    // Longer than the second connection's handshake could catch up with
    // by sequence number under version 1's rules.
    stream(&mut first, 200, Duration::from_millis(1), velocity);
    first.send_stop(StopReason::Shutdown).unwrap();
    let old = first.session().unwrap();
    drop(first);
    std::thread::sleep(Duration::from_millis(5));
    let applied_before = rx.snapshot().counters.applied;
    // The same configuration again, as a restarted host would have it
    // (version 1 took its session from the configuration: every message of
    // the second connection was refused as a replay).
    let mut second = BridgeHost::bind(config).unwrap();
    second
        .connect(Duration::from_secs(2), Duration::from_millis(10))
        .unwrap();
    assert_ne!(second.session(), Some(old));
    let sent = stream(&mut second, 20, Duration::from_millis(2), velocity);
    std::thread::sleep(Duration::from_millis(5));
    second.poll().unwrap();
    let snap = rx.shutdown();
    assert_eq!(snap.session, second.session());
    assert_eq!(snap.state, ReceiverState::Running);
    assert!(
        snap.counters.applied >= applied_before + 18,
        "{} of 20 applied",
        snap.counters.applied - applied_before
    );
    assert_eq!(
        second.latest().unwrap().status.applied_sequence,
        *sent.keys().max().unwrap()
    );
    assert_eq!(snap.counters.sessions, 2);
}

#[test]
fn a_flood_of_foreign_and_forged_datagrams_does_not_hold_up_the_watchdog() {
    let rx = receiver(None);
    let mut host = host(rx.local_addr());
    host.connect(Duration::from_secs(2), Duration::from_millis(10))
        .unwrap();
    let session = host.session().unwrap();
    let target = rx.local_addr();
    stream(&mut host, 20, Duration::from_millis(2), velocity);
    // Two flooders, bounded in count and time: one from 127.0.0.2 (not on
    // the allow-list: dropped unread), one from an allowed address with
    // set-points of the host's session under a wrong key (read, refused by
    // the tag). The host falls silent as they start.
    let stop_at = monotonic_ns() + 400_000_000;
    let flooder = |from: &'static str, forged: bool| {
        std::thread::spawn(move || {
            let socket = UdpSocket::bind(from).unwrap();
            let keys = Psk::new([0x77; KEY_LEN]).session_keys(&[0; 16], &[0; 16], session);
            let m = Message::new(
                Header {
                    session,
                    sequence: u64::MAX,
                    timestamp_ns: monotonic_ns(),
                },
                Body::SetPoint(SetPoint {
                    kind: SetPointKind::Velocity,
                    value: [0.4, 0.0, 0.0],
                }),
            );
            let mut buf = [0u8; MAX_MESSAGE_LEN];
            let n = m.encode(&keys.host_to_receiver, &mut buf).unwrap();
            let bytes = if forged { &buf[..n] } else { &buf[..8] };
            let mut sent = 0u64;
            while sent < 2_000_000 && monotonic_ns() < stop_at {
                if socket.send_to(bytes, target).is_ok() {
                    sent += 1;
                }
            }
            sent
        })
    };
    let foreign = flooder("127.0.0.2:0", false);
    let forged = flooder("127.0.0.1:0", true);
    let (foreign, forged) = (foreign.join().unwrap(), forged.join().unwrap());
    let late_ms = lateness_ms();
    let applied = rx.applied();
    let snap = rx.shutdown();
    eprintln!(
        "flooded with {foreign} foreign and {forged} forged datagrams; the receiver read {} \
         foreign, refused {} by tag",
        snap.counters.foreign, snap.counters.rejected_tag
    );
    // The flood reached the receiver...
    assert!(snap.counters.foreign > 1_000, "{:?}", snap.counters);
    assert!(snap.counters.rejected_tag > 1_000, "{:?}", snap.counters);
    // ...moved nothing (every set-point applied is one of the host's 20)...
    assert!(applied.len() <= 20 && applied.iter().all(|a| a.set_point.value[0] == 0.05));
    assert_eq!(snap.counters.applied, applied.len() as u64);
    assert_eq!(snap.velocity, [0.0; 3]);
    // ...and did not hold up the stop (the set-point's lifetime and the
    // watchdog are both 50 ms here; whichever stepped first stops it).
    let stopped_ns = snap.watchdog_tripped_ns.max(snap.expired_ns);
    let stopped_ms = (stopped_ns - snap.last_valid_ns) as f64 * 1e-6;
    eprintln!("stopped {stopped_ms:.2} ms after the last valid message");
    assert!(
        matches!(
            snap.state,
            ReceiverState::StoppedByWatchdog | ReceiverState::SetPointExpired
        ),
        "{snap:?}"
    );
    assert!(
        stopped_ms > 50.0 && stopped_ms < 50.0 + late_ms,
        "stopped {stopped_ms} ms after the last valid message (allowed 50-{} ms)",
        50.0 + late_ms
    );
}
