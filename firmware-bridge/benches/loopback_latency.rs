//! The bridge's latency on loopback, host and reference receiver in one
//! process (they share `CLOCK_MONOTONIC`, so each latency is one clock's
//! difference): from the host sending a set-point to the receiver applying
//! it, and to the host holding the receiver's status for it; and the codec
//! alone (seal and verify one set-point).
//!
//! `cargo bench -p tactile-firmware-bridge --bench loopback_latency`
//! (about 5 s): 2000 velocity set-points at 500 Hz, p50 / p99 / max.

use std::collections::HashMap;
use std::hint::black_box;
use std::time::Duration;

use tactile_firmware_bridge::clock::monotonic_ns;
use tactile_firmware_bridge::host::{BridgeHost, HostConfig};
use tactile_firmware_bridge::receiver::{ReceiverConfig, ReceiverHandle};
use tactile_firmware_bridge::wire::*;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn report(what: &str, v: &mut [f64]) {
    v.sort_by(f64::total_cmp);
    println!(
        "bridge v{VERSION} {what}: n {} p50 {:.2} us p99 {:.2} us max {:.2} us",
        v.len(),
        percentile(v, 0.5),
        percentile(v, 0.99),
        v.last().copied().unwrap_or(f64::NAN)
    );
}

fn set_point(k: u64) -> SetPoint {
    SetPoint {
        kind: SetPointKind::Velocity,
        value: [0.01, 1e-4 * (k % 5) as f64, 0.0],
    }
}

/// Seal and verify one set-point, µs per message, in batches of 1000.
fn codec() -> Vec<f64> {
    let keys = Psk::new([9; KEY_LEN]).session_keys(&[1; NONCE_LEN], &[2; NONCE_LEN], 7);
    let mut buf = [0u8; MAX_MESSAGE_LEN];
    (0..200)
        .map(|b| {
            let t = monotonic_ns();
            for k in 0..1000u64 {
                let m = Message::new(
                    Header {
                        session: 7,
                        sequence: b * 1000 + k + 1,
                        timestamp_ns: k,
                    },
                    Body::SetPoint(set_point(k)),
                );
                let n = m.encode(&keys.host_to_receiver, &mut buf).unwrap();
                black_box(Message::decode(black_box(&buf[..n]), &keys.host_to_receiver).unwrap());
            }
            (monotonic_ns() - t) as f64 * 1e-3 / 1000.0
        })
        .collect()
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let key = Psk::new([0x5a; KEY_LEN]);
    let mut c = ReceiverConfig::new("127.0.0.1:0".parse().unwrap(), key.clone());
    c.record = 10_000;
    let rx = ReceiverHandle::spawn(c).unwrap();
    let mut host = BridgeHost::bind(HostConfig::new(rx.local_addr(), key)).unwrap();
    host.connect(Duration::from_secs(2), Duration::from_millis(10))
        .unwrap();
    let n = 2000;
    let mut sent = HashMap::with_capacity(n);
    let mut answered = Vec::with_capacity(n);
    let start = monotonic_ns();
    for k in 0..n as u64 {
        let due = start + k * 2_000_000;
        while monotonic_ns() < due {
            std::thread::sleep(Duration::from_micros(100));
        }
        let t0 = monotonic_ns();
        let seq = host.send_set_point(set_point(k)).unwrap().sequence;
        sent.insert(seq, t0);
        // The answer to this set-point, read every 20 us (this measures; a
        // control loop reads it at its next tick).
        let deadline = t0 + 1_500_000;
        while monotonic_ns() < deadline {
            std::thread::sleep(Duration::from_micros(20));
            host.poll().unwrap();
            if let Some(r) = host.latest() {
                if r.status.applied_sequence == seq {
                    answered.push((r.received_ns - t0) as f64 * 1e-3);
                    break;
                }
            }
        }
    }
    std::thread::sleep(Duration::from_millis(10));
    let mut applied: Vec<f64> = rx
        .applied()
        .iter()
        .filter_map(|a| {
            sent.get(&a.header.sequence)
                .map(|t0| (a.applied_ns - t0) as f64 * 1e-3)
        })
        .collect();
    host.send_stop(StopReason::Shutdown).unwrap();
    println!(
        "answers within 1.5 ms: {} of {n} (the rest are left out of the second line)",
        answered.len()
    );
    report("loopback send -> applied", &mut applied);
    report("loopback send -> status back", &mut answered);
    report("codec seal + verify one set-point", &mut codec());
}
