//! Latency of the UDP embodiment on loopback: from the controller calling
//! `command()` to the reference receiver applying the set-point, and to
//! the host holding the receiver's answer. Host and receiver share
//! `CLOCK_MONOTONIC`, so each latency is one clock's difference.
//!
//! `cargo bench -p tactile --bench udp_latency` (about 4 s): 2000
//! delta-pose commands at 500 Hz, p50 / p99 / max.

use std::collections::HashMap;
use std::time::Duration;

use nalgebra::Vector3;
use tactile::embodiment::udp::bridge::clock::monotonic_ns;
use tactile::embodiment::udp::bridge::receiver::{AxisLimits, ReceiverConfig, ReceiverHandle};
use tactile::embodiment::udp::bridge::wire::Psk;
use tactile::embodiment::udp::{UdpConfig, UdpEmbodiment};
use tactile::embodiment::{Command, Embodiment};
use tactile_sim::profile::Profile;

/// The robot's pre-shared key, on both ends.
const KEY: Psk = Psk::new([0x3e; 32]);

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let profile = Profile::by_name("lbr_med").unwrap();
    let mut c = ReceiverConfig::new("127.0.0.1:0".parse().unwrap(), KEY);
    c.limits = AxisLimits {
        min: profile.robot.workspace.min,
        max: profile.robot.workspace.max,
        ..AxisLimits::default()
    };
    c.start = profile.robot.workspace.centre().into();
    c.record = 10_000;
    let rx = ReceiverHandle::spawn(c).unwrap();
    let mut robot =
        UdpEmbodiment::connect(UdpConfig::for_robot(rx.local_addr(), KEY, &profile.robot)).unwrap();
    let n = 2000;
    let mut called = HashMap::with_capacity(n);
    let mut answered = Vec::with_capacity(n);
    let step = Command::DeltaPose(Vector3::new(1e-6, 0.0, 0.0));
    let start = monotonic_ns();
    for k in 0..n as u64 {
        let due = start + k * 2_000_000;
        while monotonic_ns() < due {
            std::thread::sleep(Duration::from_micros(100));
        }
        let t0 = monotonic_ns();
        robot.command(&step).unwrap();
        let seq = robot.last_sent().unwrap().0.sequence;
        called.insert(seq, t0);
        // The answer to this set-point, read every 20 us (this measures; a
        // control loop reads it at its next tick).
        let deadline = t0 + 1_500_000;
        while monotonic_ns() < deadline {
            std::thread::sleep(Duration::from_micros(20));
            robot.link();
            let h = robot.host().latest().unwrap();
            if h.status.applied_sequence == seq {
                answered.push((h.received_ns - t0) as f64 * 1e-3);
                break;
            }
        }
    }
    std::thread::sleep(Duration::from_millis(10));
    let mut applied: Vec<f64> = rx
        .applied()
        .iter()
        .filter_map(|a| {
            called
                .get(&a.header.sequence)
                .map(|t0| (a.applied_ns - t0) as f64 * 1e-3)
        })
        .collect();
    robot.stop().unwrap();
    applied.sort_by(f64::total_cmp);
    answered.sort_by(f64::total_cmp);
    println!(
        "answers within 1.5 ms: {} of {n} (the rest are left out of the second line)",
        answered.len()
    );
    for (what, v) in [
        ("command -> applied", &applied),
        ("command -> status back", &answered),
    ] {
        println!(
            "udp loopback {what}: n {} p50 {:.1} us p99 {:.1} us max {:.1} us",
            v.len(),
            percentile(v, 0.5),
            percentile(v, 0.99),
            v.last().copied().unwrap_or(f64::NAN)
        );
    }
}
