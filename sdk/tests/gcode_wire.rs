//! The G-code gantry against a firmware the test scripts byte by byte over
//! a socat pty pair: exact lines, checksums, the soft-limit clamp, noise,
//! resends and the stop sequence (M410, then M112).

mod gcode_common;

use std::time::{Duration, Instant};

use gcode_common::{Firmware, PtyPair, framed, test_config};
use nalgebra::Vector3;
use tactile::embodiment::gcode::{Axis, AxisMap, GcodeConfig, GcodeGantry, StopOutcome};
use tactile::embodiment::{Command, Embodiment};
use tactile::{EmbodimentFault, Error, ErrorKind};

const REPORT_100: &[u8] = b"X:100.00 Y:100.00 Z:50.00 E:0.00 Count X:8000 Y:8000 Z:20000\nok\n";

/// Connects with `config` while the test answers the handshake; the
/// firmware reports `report` as the starting position.
fn connect(config: GcodeConfig, report: &[u8]) -> (GcodeGantry, Firmware, PtyPair) {
    let pair = PtyPair::new();
    let mut config = config;
    config.port = pair.a.clone();
    let mut fw = Firmware::open(&pair.b);
    let handle = std::thread::spawn(move || GcodeGantry::connect(config));
    assert_eq!(fw.expect_line(), "N0 M110 N0*125");
    fw.ok();
    assert_eq!(fw.expect_line(), framed(1, "G91"));
    fw.ok();
    assert_eq!(fw.expect_line(), framed(2, "M115"));
    fw.send(b"FIRMWARE_NAME:Marlin 2.1.2\nCap:EMERGENCY_PARSER:1\nok\n");
    assert_eq!(fw.expect_line(), framed(3, "M114"));
    fw.send(report);
    let gantry = handle.join().expect("connect thread").expect("connect");
    (gantry, fw, pair)
}

fn quiet(port: &str) -> GcodeConfig {
    let mut c = test_config(port);
    c.poll_every = 100_000; // no periodic M114: every line is a move
    c.command_timeout = Duration::from_secs(30);
    c
}

fn velocity(g: &mut GcodeGantry, v: [f64; 3]) {
    g.command(&Command::Velocity(Vector3::from(v)))
        .expect("command");
}

fn embodiment_fault(e: &Error) -> EmbodimentFault {
    match e {
        Error::Embodiment { fault, .. } => *fault,
        other => panic!("expected an embodiment error, got {other}"),
    }
}

#[test]
fn lines_checksums_axis_mapping_and_feed_are_exact() {
    let mut c = quiet("");
    // Base y is printer -Y; the printer's origin sits at base y = 0.3 m.
    c.axes[1] = AxisMap {
        axis: Axis::Y,
        inverted: true,
    };
    c.origin_m = [0.0, 0.3, 0.0];
    let (mut g, mut fw, _pair) = connect(c, REPORT_100);
    let s = g.state().expect("state");
    assert!(
        (s.position - Vector3::new(0.1, 0.2, 0.05)).norm() < 1e-12,
        "{s:?}"
    );
    // 10 mm/s along base x, 4 mm/s along base y, 50 ms cadence: +0.5 mm on X,
    // -0.2 mm on Y; F = 0.5385 mm / 0.05 s * 60 = 646 mm/min.
    velocity(&mut g, [0.01, 0.004, 0.0]);
    for n in 4..7 {
        assert_eq!(fw.expect_line(), framed(n, "G1 X0.500 Y-0.200 F646"));
        fw.ok();
    }
    velocity(&mut g, [0.0, 0.0, -0.002]);
    // Residuals: 0.1 mm per tick on Z.
    let next = fw.expect_line();
    assert_eq!(next, framed(7, "G1 Z-0.100 F120"));
    fw.ok();
    velocity(&mut g, [0.0; 3]);
    std::thread::sleep(Duration::from_millis(100));
    let p = g.commanded_position();
    let want = Vector3::new(0.1 + 3.0 * 0.0005, 0.2 + 3.0 * 0.0002, 0.05 - 0.0001);
    assert!((p - want).norm() < 1e-12, "{p:?} vs {want:?}");
    assert_eq!(g.stats().moves, 4);
}

#[test]
fn the_soft_limit_clamps_the_move_at_the_wall_and_sends_no_more() {
    // The gantry3d box ends at x = 0.21 m = 210 mm; start 0.2 mm short of it.
    let report = b"X:209.80 Y:100.00 Z:50.00 E:0.00 Count X:0 Y:0 Z:0\nok\n";
    let (mut g, mut fw, _pair) = connect(quiet(""), report);
    velocity(&mut g, [0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(4, "G1 X0.200 F600"));
    fw.ok();
    // Pressing on the wall: nothing more is sent.
    assert_eq!(fw.line(Duration::from_millis(400)), None);
    // Away from it is allowed again.
    velocity(&mut g, [-0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(5, "G1 X-0.500 F600"));
    fw.ok();
    velocity(&mut g, [0.0; 3]);
    assert!(g.stats().clamped_moves >= 1);
    assert!((g.commanded_position()[0] - 0.2095).abs() < 1e-12);
}

#[test]
fn noise_partial_and_overlong_lines_are_dropped_and_lose_no_ok() {
    let mut c = quiet("");
    c.window = 1; // the next line comes only if the last ok was counted
    let (mut g, mut fw, _pair) = connect(c, REPORT_100);
    velocity(&mut g, [0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(4, "G1 X0.500 F600"));
    fw.send(b"\x00\xff\xfe\x80garbage\x1b[0m\n");
    fw.send(b"o");
    std::thread::sleep(Duration::from_millis(60));
    fw.send(b"k\r\n");
    assert_eq!(fw.expect_line(), framed(5, "G1 X0.500 F600"));
    let long = vec![b'x'; 1000];
    fw.send(&long);
    fw.send(b"\nwait\necho:SD card ok\n// action:notification\nok\n");
    assert_eq!(fw.expect_line(), framed(6, "G1 X0.500 F600"));
    fw.ok();
    velocity(&mut g, [0.0; 3]);
    let s = g.stats();
    assert_eq!((s.noise_lines, s.overlong_lines), (1, 1), "{s:?}");
    assert!(s.ignored_lines >= 3, "{s:?}");
    assert!(g.fault().is_none());
    assert_eq!(s.max_in_flight, 1);
}

#[test]
fn a_resend_request_rewinds_to_the_line_and_swallows_the_repeats() {
    let mut c = quiet("");
    c.window = 3;
    let (mut g, mut fw, _pair) = connect(c, REPORT_100);
    velocity(&mut g, [0.01, 0.0, 0.0]);
    let sent: Vec<String> = (0..3).map(|_| fw.expect_line()).collect();
    assert_eq!(
        sent,
        (4..7)
            .map(|n| framed(n, "G1 X0.500 F600"))
            .collect::<Vec<_>>()
    );
    // The window is full: nothing more until an answer.
    assert_eq!(fw.line(Duration::from_millis(200)), None);
    assert!(g.stats().throttled_ticks >= 2);
    // Line 4 arrived corrupted; 5 and 6 are then out of sequence.
    fw.send(b"Error:checksum mismatch, Last Line: 2\nResend: 4\nok\n");
    for _ in 0..2 {
        fw.send(b"Error:Line Number is not Last Line Number+1, Last Line: 2\nResend: 4\nok\n");
    }
    let again: Vec<String> = (0..3).map(|_| fw.expect_line()).collect();
    assert_eq!(again, sent, "lines 4..=6 resent as they were");
    for _ in 0..3 {
        fw.ok();
    }
    assert_eq!(fw.expect_line(), framed(7, "G1 X0.500 F600"));
    fw.ok();
    velocity(&mut g, [0.0; 3]);
    let s = g.stats();
    assert_eq!(
        (
            s.resends,
            s.resends_swallowed,
            s.lines_resent,
            s.line_errors
        ),
        (1, 2, 3, 3),
        "{s:?}"
    );
    assert!(g.fault().is_none());
    // Resent lines are moves the firmware never ran: counted once.
    assert!((g.commanded_position()[0] - 0.102).abs() < 1e-12);
}

#[test]
fn a_resend_of_a_line_no_longer_kept_is_a_protocol_fault_and_stops() {
    let (mut g, mut fw, _pair) = connect(quiet(""), REPORT_100);
    velocity(&mut g, [0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(4, "G1 X0.500 F600"));
    fw.send(b"Resend: 999\nok\n");
    assert_eq!(fw.expect_line(), framed(5, "M410"));
    fw.ok();
    assert_eq!(
        g.wait_stopped(Duration::from_secs(1)),
        Some(StopOutcome::QuickStopAnswered)
    );
    // No M112 after an answered M410.
    assert_eq!(fw.line(Duration::from_millis(600)), None);
    let e = g
        .command(&Command::Velocity(Vector3::zeros()))
        .expect_err("faulted");
    assert_eq!(e.kind(), ErrorKind::Embodiment);
    assert_eq!(embodiment_fault(&e), EmbodimentFault::Protocol, "{e}");
    assert!(e.to_string().contains("999"), "{e}");
}

#[test]
fn a_firmware_error_sends_m410_then_m112_when_m410_goes_unanswered() {
    let (mut g, mut fw, _pair) = connect(quiet(""), REPORT_100);
    velocity(&mut g, [0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(4, "G1 X0.500 F600"));
    fw.send(b"Error:Thermal Runaway, system stopped! Heater_ID: bed\n");
    let t = Instant::now();
    assert_eq!(fw.expect_line(), framed(5, "M410"));
    assert_eq!(fw.expect_line(), "M112");
    let waited = t.elapsed();
    assert!(
        waited >= Duration::from_millis(350) && waited < Duration::from_millis(900),
        "M112 after {waited:?} (stop_timeout 400 ms)"
    );
    // M112 is sent once its write returns, which may be after the
    // firmware read it: wait for the outcome (stop_outcome() is a snapshot).
    assert_eq!(
        g.wait_stopped(Duration::from_secs(1)),
        Some(StopOutcome::EmergencyStopSent)
    );
    let e = g.state().expect_err("faulted");
    assert_eq!(embodiment_fault(&e), EmbodimentFault::Firmware, "{e}");
    assert_eq!(g.stats().emergency_stops, 1);
}

#[test]
fn start_mid_run_is_a_firmware_reset_fault() {
    let (mut g, mut fw, _pair) = connect(quiet(""), REPORT_100);
    velocity(&mut g, [0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(4, "G1 X0.500 F600"));
    fw.send(b"ok\nstart\n");
    assert_eq!(fw.expect_line(), framed(5, "M410"));
    fw.ok();
    assert_eq!(
        g.wait_stopped(Duration::from_secs(1)),
        Some(StopOutcome::QuickStopAnswered)
    );
    let e = g.state().expect_err("faulted");
    assert_eq!(embodiment_fault(&e), EmbodimentFault::Firmware);
    assert!(e.to_string().contains("restarted"), "{e}");
}

#[test]
fn busy_keeps_the_wait_going_and_silence_times_out() {
    let mut c = quiet("");
    c.window = 1;
    c.ack_timeout = Duration::from_millis(300);
    let (mut g, mut fw, _pair) = connect(c, REPORT_100);
    velocity(&mut g, [0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(4, "G1 X0.500 F600"));
    // 1 s of busy, three times the acknowledgement timeout.
    for _ in 0..10 {
        fw.send(b"echo:busy: processing\n");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(g.fault().is_none(), "busy must extend the wait");
    fw.ok();
    assert_eq!(fw.expect_line(), framed(5, "G1 X0.500 F600"));
    // Now nothing at all: the timeout, then the stop.
    let t = Instant::now();
    assert_eq!(fw.expect_line(), framed(6, "M410"));
    assert!(
        t.elapsed() >= Duration::from_millis(250),
        "{:?}",
        t.elapsed()
    );
    fw.ok();
    assert_eq!(
        g.wait_stopped(Duration::from_secs(1)),
        Some(StopOutcome::QuickStopAnswered)
    );
    let e = g.fault().expect("timed out");
    assert_eq!(embodiment_fault(&e), EmbodimentFault::Timeout, "{e}");
    assert!(e.to_string().contains("line 5"), "{e}");
    assert!(g.stats().busy >= 10);
}

#[test]
fn a_stop_sends_m410_and_takes_up_the_position_again() {
    let (mut g, mut fw, _pair) = connect(quiet(""), REPORT_100);
    velocity(&mut g, [0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(4, "G1 X0.500 F600"));
    fw.ok();
    g.stop().expect("stop");
    assert_eq!(fw.expect_line(), framed(5, "M410"));
    fw.ok();
    assert_eq!(fw.expect_line(), framed(6, "M400"));
    fw.ok();
    assert_eq!(fw.expect_line(), framed(7, "M114"));
    // The quick stop left the carriage at 100.3 (of the 100.5 commanded).
    fw.send(b"X:100.30 Y:100.00 Z:50.00 E:0.00 Count X:0 Y:0 Z:0\nok\n");
    assert_eq!(
        g.wait_stopped(Duration::from_secs(1)),
        Some(StopOutcome::QuickStopAnswered)
    );
    std::thread::sleep(Duration::from_millis(100));
    assert!((g.commanded_position()[0] - 0.1003).abs() < 1e-12);
    // And it moves again from there.
    velocity(&mut g, [0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(8, "G1 X0.500 F600"));
    fw.ok();
    velocity(&mut g, [0.0; 3]);
    assert!(g.fault().is_none());
}

#[test]
fn a_pulled_cable_is_a_connection_fault_and_nothing_hangs() {
    let (mut g, mut fw, pair) = connect(quiet(""), REPORT_100);
    velocity(&mut g, [0.01, 0.0, 0.0]);
    assert_eq!(fw.expect_line(), framed(4, "G1 X0.500 F600"));
    fw.ok();
    drop(fw);
    drop(pair); // kills socat: both ptys go away
    let t = Instant::now();
    while g.fault().is_none() && t.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let e = g.fault().expect("the dropped link is noticed");
    assert_eq!(embodiment_fault(&e), EmbodimentFault::Connection, "{e}");
    assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
    assert!(g.command(&Command::Velocity(Vector3::zeros())).is_err());
    let t = Instant::now();
    drop(g);
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "drop took {:?}",
        t.elapsed()
    );
}

#[test]
fn no_printer_on_the_port_times_out_at_connect() {
    let pair = PtyPair::new();
    let mut c = quiet(&pair.a);
    c.connect_timeout = Duration::from_millis(700);
    let t = Instant::now();
    let e = GcodeGantry::connect(c).err().expect("nobody answers");
    assert_eq!(embodiment_fault(&e), EmbodimentFault::Timeout, "{e}");
    assert!(e.to_string().contains("M110"), "{e}");
    assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
}
