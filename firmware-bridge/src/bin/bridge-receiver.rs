//! The reference receiver as a program: `bridge-receiver KEY_FILE
//! ADDR:PORT [WATCHDOG_MS]`. Prints a status line every 100 ms until
//! killed. (`tactile bridge-receiver` is the same with more options.)

use std::net::SocketAddr;
use std::process::ExitCode;
use std::time::Duration;

use tactile_firmware_bridge::keyfile;
use tactile_firmware_bridge::receiver::{ReceiverConfig, ReceiverHandle};

const USAGE: &str = "usage: bridge-receiver KEY_FILE ADDR:PORT [WATCHDOG_MS]";

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let Some(key_file) = args.next() else {
        eprintln!("{USAGE}");
        return ExitCode::from(2);
    };
    let key = match keyfile::read(&key_file) {
        Ok(k) => k,
        Err(e) => {
            eprintln!("bridge-receiver: {e}");
            return ExitCode::from(2);
        }
    };
    let Some(Ok(listen)) = args.next().map(|a| a.parse::<SocketAddr>()) else {
        eprintln!("{USAGE}");
        return ExitCode::from(2);
    };
    let mut config = ReceiverConfig::new(listen, key);
    if let Some(ms) = args.next() {
        match ms.parse::<u64>() {
            Ok(ms) if ms > 0 => {
                config.watchdog = Duration::from_millis(ms);
                config.set_point_lifetime = config.watchdog;
            }
            _ => {
                eprintln!("bridge-receiver: WATCHDOG_MS {ms:?} must be a positive integer");
                return ExitCode::from(2);
            }
        }
    }
    let receiver = match ReceiverHandle::spawn(config) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("bridge-receiver: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!("listening on {}", receiver.local_addr());
    loop {
        std::thread::sleep(Duration::from_millis(100));
        let s = receiver.snapshot();
        println!(
            "{:?} applied {} position {:+.4} {:+.4} {:+.4} rejected {} watchdog trips {}",
            s.state,
            s.applied_sequence,
            s.position[0],
            s.position[1],
            s.position[2],
            s.counters.rejected(),
            s.counters.watchdog_trips
        );
    }
}
