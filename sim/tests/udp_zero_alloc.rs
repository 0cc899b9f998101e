//! A warm UDP embodiment allocates nothing per tick: `command()` (which
//! also reads waiting statuses), `state()` and the link report, with the
//! reference receiver (recording off) running in the same process under a
//! counting global allocator that sees every thread.
//!
//! Its own test binary without the libtest harness, so nothing else
//! allocates while it counts.

use std::time::Duration;

use nalgebra::Vector3;
use tactile::embodiment::udp::bridge::receiver::{AxisLimits, ReceiverConfig, ReceiverHandle};
use tactile::embodiment::udp::bridge::wire::Psk;
use tactile::embodiment::udp::{UdpConfig, UdpEmbodiment};
use tactile::embodiment::{Command, Embodiment};
use tactile_sim::profile::Profile;

#[path = "../../sdk/tests/common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::count;

/// The robot's pre-shared key, on both ends.
const KEY: Psk = Psk::new([0x3e; 32]);

fn main() {
    let profile = Profile::by_name("panda").unwrap();
    let mut c = ReceiverConfig::new("127.0.0.1:0".parse().unwrap(), KEY);
    c.limits = AxisLimits {
        min: profile.robot.workspace.min,
        max: profile.robot.workspace.max,
        ..AxisLimits::default()
    };
    c.start = profile.robot.workspace.centre().into();
    let rx = ReceiverHandle::spawn(c).unwrap();
    let mut robot =
        UdpEmbodiment::connect(UdpConfig::for_robot(rx.local_addr(), KEY, &profile.robot)).unwrap();
    let step = Command::DeltaPose(Vector3::new(1e-5, 0.0, 0.0));
    let tick = |robot: &mut UdpEmbodiment| {
        robot.command(&step).unwrap();
        std::hint::black_box(robot.state().unwrap());
        std::hint::black_box(robot.link());
    };
    for _ in 0..20 {
        tick(&mut robot);
        std::thread::sleep(Duration::from_millis(2));
    }
    let ((), allocations) = count(|| {
        for _ in 0..200 {
            tick(&mut robot);
            // The receiver works meanwhile (its loop is counted too).
            std::thread::sleep(Duration::from_millis(2));
        }
    });
    let snap = rx.snapshot();
    assert!(snap.applied_sequence >= 200, "{snap:?}");
    assert_eq!(
        allocations, 0,
        "a warm UDP tick allocated {allocations} times"
    );
    println!(
        "udp_zero_alloc: 200 warm ticks (command, state, link; receiver running), 0 allocations"
    );
    println!("udp_zero_alloc: ok");
}
