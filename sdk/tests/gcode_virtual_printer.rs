//! The G-code gantry against OctoPrint's virtual printer (a separate
//! Python process behind a pty): jogging and its lag, a full planner
//! buffer, busy, resends, an unanswered line, a silent printer, a reset, a
//! fatal error and a killed peer.
//!
//! The virtual printer runs moves at ten times their speed; `M220 S10`
//! (a 10 % feed override) brings it back to real time.

mod gcode_common;

use std::time::{Duration, Instant};

use gcode_common::{VirtualPrinter, test_config};
use nalgebra::Vector3;
use tactile::embodiment::gcode::{GcodeConfig, GcodeGantry, StopOutcome};
use tactile::embodiment::{Command, Embodiment};
use tactile::{EmbodimentFault, Error};

/// The centre of the gantry3d box, printer millimetres.
const CENTRE: &str = "G92 X110 Y110 Z100";

fn config(vp: &VirtualPrinter, feed_override: u32) -> GcodeConfig {
    let mut c = test_config(&vp.path);
    c.init_commands = vec![CENTRE.into(), format!("M220 S{feed_override}")];
    c
}

fn fault_of(e: &Error) -> EmbodimentFault {
    match e {
        Error::Embodiment { fault, .. } => *fault,
        other => panic!("expected an embodiment error, got {other}"),
    }
}

/// Commands `v(t)` every 10 ms for `seconds`; returns (t, ideal x, reported
/// x, commanded x) samples, base frame, s and m.
fn drive(
    g: &mut GcodeGantry,
    seconds: f64,
    v: impl Fn(f64) -> Vector3<f64>,
) -> Vec<(f64, f64, f64, f64)> {
    let start = Instant::now();
    let x0 = g.state().expect("state").position[0];
    let mut ideal = x0;
    let mut last = 0.0;
    let mut out = Vec::new();
    let origin_ns = tactile::clock::monotonic_ns();
    while start.elapsed().as_secs_f64() < seconds {
        let t = start.elapsed().as_secs_f64();
        let vel = v(t);
        ideal += vel[0] * (t - last);
        last = t;
        g.command(&Command::Velocity(vel)).expect("command");
        let s = g.state().expect("state");
        let ts = (s.time_ns as f64 - origin_ns as f64) * 1e-9;
        out.push((ts, ideal, s.position[0], g.commanded_position()[0]));
        std::thread::sleep(Duration::from_millis(10));
    }
    out
}

#[test]
fn jogging_follows_the_velocity_within_a_bounded_lag() {
    let vp = VirtualPrinter::start(&[]);
    let mut g = GcodeGantry::connect(config(&vp, 10)).expect("connect");
    let p0 = g.state().expect("state").position;
    assert!(
        (p0 - Vector3::new(0.11, 0.11, 0.10)).norm() < 1e-9,
        "{p0:?}"
    );
    // A sine of 10 mm amplitude and 2 s period: up to 31 mm/s.
    let (a, w) = (0.010, std::f64::consts::PI);
    let samples = drive(&mut g, 4.0, |t| {
        Vector3::new(a * w * (w * t).cos(), 0.0, 0.0)
    });
    g.command(&Command::Velocity(Vector3::zeros()))
        .expect("zero");
    // Lag: the shift of the ideal path that best explains the reports.
    let ideal_at = |t: f64| p0[0] + a * (w * t).sin();
    let (mut best, mut best_err) = (0.0, f64::INFINITY);
    for k in 0..=100 {
        let lag = k as f64 * 0.005;
        let used: Vec<_> = samples.iter().filter(|s| s.0 > 0.5).collect();
        let err = used
            .iter()
            .map(|s| (s.2 - ideal_at(s.0 - lag)).powi(2))
            .sum::<f64>()
            / used.len() as f64;
        if err < best_err {
            (best, best_err) = (lag, err);
        }
    }
    let rms_mm = best_err.sqrt() * 1e3;
    // Per-sample lag where the path is steep (|v| > 60 % of its peak).
    let mut lags: Vec<f64> = samples
        .iter()
        .filter(|s| s.0 > 0.5 && (w * s.0).cos().abs() > 0.6)
        .map(|s| (ideal_at(s.0) - s.2) / (a * w * (w * s.0).cos()))
        .collect();
    lags.sort_by(f64::total_cmp);
    let p = |q: f64| lags[((lags.len() - 1) as f64 * q) as usize];
    eprintln!(
        "gcode lag at 50 ms cadence, window 3: cross-correlation {:.0} ms (rms {:.2} mm after it); \
         per-sample p50 {:.0} ms, p99 {:.0} ms; {} reports",
        best * 1e3,
        rms_mm,
        p(0.5) * 1e3,
        p(0.99) * 1e3,
        g.reports()
    );
    assert!(best <= 0.25, "lag {best} s");
    assert!(rms_mm < 1.0, "rms {rms_mm} mm");
    // Hold still, and the report settles on exactly what was commanded.
    std::thread::sleep(Duration::from_millis(400));
    g.wait_reports(2, Duration::from_secs(2)).expect("reports");
    let s = g.state().expect("state");
    let c = g.commanded_position();
    assert!((s.position - c).norm() < 2e-6, "{:?} vs {c:?}", s.position);
    // What the printer received adds up to what the adapter says it sent.
    let st = g.stats();
    let moves = vp.received_when(Duration::from_secs(2), |got| {
        got.iter().filter(|l| l.contains(" G1 ")).count() as u64 >= st.moves
    });
    let sent_x_mm: f64 = moves
        .iter()
        .filter(|l| l.contains(" G1 "))
        .filter_map(|l| l.split(' ').find_map(|w| w.strip_prefix('X')))
        .map(|x| x.parse::<f64>().expect("X word"))
        .sum();
    assert!(
        (p0[0] + sent_x_mm * 1e-3 - c[0]).abs() < 1e-6,
        "received moves sum to {sent_x_mm} mm, commanded {c:?}"
    );
    // Two whole periods bring the ideal path back to the start; the
    // commanded one misses it by what the adapter's ticks cover differently:
    // the phase of its first and of its last tick against the test's 4 s
    // (up to one tick each) and every tick the full window dropped or the
    // I/O thread woke too late for, each worth at most 31.4 mm/s x 50 ms.
    // (A fixed 1 mm failed a clean-clone run with no tick throttled:
    // 1.4 mm is phase alone.)
    let per_tick = a * w * 0.050;
    let lost = st.throttled_ticks + st.late_ticks;
    let bound = (lost + 2) as f64 * per_tick;
    assert!(
        (c - p0).norm() <= bound,
        "ended {:.2} mm from the start; {lost} throttled or late ticks allow {:.2} mm",
        (c - p0).norm() * 1e3,
        bound * 1e3
    );
    assert!(st.moves > 50 && st.reports > 20, "{st:?}");
    assert!(st.max_in_flight <= 3, "{st:?}");
    assert!(g.fault().is_none());
}

#[test]
fn a_full_planner_buffer_throttles_within_the_window() {
    // Two-move buffer, moves at half the commanded speed: the printer
    // cannot keep up, its buffer fills and its oks come late.
    let vp = VirtualPrinter::start(&[("commandBuffer", "2")]);
    let mut c = config(&vp, 5);
    c.window = 3;
    let mut g = GcodeGantry::connect(c).expect("connect");
    let x0 = g.state().expect("state").position[0];
    let samples = drive(&mut g, 2.0, |_| Vector3::new(0.02, 0.0, 0.0));
    g.command(&Command::Velocity(Vector3::zeros()))
        .expect("zero");
    let st = g.stats();
    assert!(g.fault().is_none(), "{:?}", g.fault());
    assert_eq!(
        st.max_in_flight, 3,
        "the window fills but is never exceeded"
    );
    assert!(st.throttled_ticks >= 5, "{st:?}");
    // Motion fell behind the command rather than queueing it: at most the
    // window plus the buffer plus the move in progress, 1 mm each.
    let backlog = samples.iter().map(|s| s.3 - s.2).fold(0.0f64, f64::max);
    assert!(backlog <= 0.0065, "commanded ran {backlog} m ahead");
    let moved = g.commanded_position()[0] - x0;
    assert!(
        moved > 0.010 && moved < 0.034,
        "moved {moved} m of the 40 mm asked"
    );
}

fn dwell(send_busy: bool) -> (GcodeGantry, VirtualPrinter) {
    let settings: &[(&str, &str)] = if send_busy {
        &[("sendBusy", "true"), ("busyInterval", "0.2")]
    } else {
        &[]
    };
    let vp = VirtualPrinter::start(settings);
    let mut g = GcodeGantry::connect(config(&vp, 10)).expect("connect");
    g.send_gcode("G4 P1500").expect("dwell");
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(2200) && g.fault().is_none() {
        g.command(&Command::Velocity(Vector3::zeros())).ok();
        std::thread::sleep(Duration::from_millis(20));
    }
    (g, vp)
}

#[test]
fn busy_lines_keep_a_long_command_alive() {
    let (g, _vp) = dwell(true);
    assert!(g.fault().is_none(), "{:?}", g.fault());
    assert!(g.stats().busy >= 5, "{:?}", g.stats());
}

#[test]
fn the_same_dwell_without_busy_times_out_and_ends_in_m112() {
    let (g, vp) = dwell(false);
    let e = g.fault().expect("1.5 s of silence > 0.8 s ack timeout");
    assert_eq!(fault_of(&e), EmbodimentFault::Timeout, "{e}");
    // The printer is still dwelling when M410 arrives, so M410 goes
    // unanswered for longer than the 0.4 s stop timeout: M112.
    assert_eq!(
        g.wait_stopped(Duration::from_secs(3)),
        Some(StopOutcome::EmergencyStopSent)
    );
    let is_m112 = |l: &String| l == "b'M112\\n'";
    let got = vp.received_when(Duration::from_secs(2), |g| g.iter().any(is_m112));
    let m410 = got.iter().position(|l| l.contains(" M410*")).expect("M410");
    let m112 = got.iter().position(is_m112).expect("M112");
    assert!(m410 < m112, "{got:?}");
}

#[test]
fn the_printers_own_error_script_is_survived_until_a_line_goes_unanswered() {
    // Its defaults: a resend at line 100, at 105 a resend that then
    // swallows the next line unanswered, at 110 an error without a resend
    // (the line is lost), at 115 a checksum resend.
    let vp = VirtualPrinter::start(&[(
        "simulated_errors",
        r#"["100:resend","105:resend_with_timeout","110:missing_lineno","115:checksum_mismatch"]"#,
    )]);
    let mut c = config(&vp, 10);
    c.poll_every = 1;
    let mut g = GcodeGantry::connect(c).expect("connect");
    let t = Instant::now();
    let mut resends_before_fault = 0;
    while g.fault().is_none() && t.elapsed() < Duration::from_secs(8) {
        resends_before_fault = g.stats().resends;
        let v = Vector3::new(0.005 * (t.elapsed().as_secs_f64() * 3.0).sin(), 0.0, 0.0);
        let _ = g.command(&Command::Velocity(v));
        std::thread::sleep(Duration::from_millis(10));
    }
    let e = g.fault().expect("a swallowed line is noticed");
    assert!(
        matches!(
            fault_of(&e),
            EmbodimentFault::Protocol | EmbodimentFault::Timeout
        ),
        "{e}"
    );
    assert!(resends_before_fault >= 1, "line 100's resend was answered");
    assert!(g.stats().lines_sent >= 105, "{:?}", g.stats());
    // The stop reaches it (its next swallowed line may be the M410 itself).
    let outcome = g.wait_stopped(Duration::from_secs(2));
    assert!(
        matches!(
            outcome,
            Some(StopOutcome::QuickStopAnswered | StopOutcome::EmergencyStopSent)
        ),
        "{outcome:?}"
    );
    eprintln!(
        "virtual printer error script: {e}; stop {outcome:?}; {:?}",
        g.stats()
    );
}

/// Polls while holding still, injects `fault`, then checks that the link
/// resent and still tracks motion exactly.
fn resend_case(fault: &str) {
    let mut vp = VirtualPrinter::start(&[]);
    let mut c = config(&vp, 10);
    c.poll_every = 1;
    let mut g = GcodeGantry::connect(c).expect("connect");
    g.wait_reports(3, Duration::from_secs(2)).expect("polls");
    vp.inject(fault);
    let t = Instant::now();
    while g.stats().resends == 0 && t.elapsed() < Duration::from_secs(2) {
        g.command(&Command::Velocity(Vector3::zeros())).ok();
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(g.fault().is_none(), "{:?}", g.fault());
    let st = g.stats();
    assert_eq!(st.resends, 1, "{st:?}");
    assert!(st.line_errors >= 1, "{st:?}");
    // The printer saw one line number twice, in order.
    let numbers: Vec<u64> = vp
        .received()
        .iter()
        .filter_map(|l| l.strip_prefix("b'N")?.split(' ').next()?.parse().ok())
        .collect();
    let repeats = numbers.windows(2).filter(|w| w[1] <= w[0]).count();
    assert_eq!(repeats, 1, "{numbers:?}");
    // And motion still adds up exactly.
    let before = g.commanded_position();
    drive(&mut g, 0.5, |_| Vector3::new(0.0, 0.01, 0.0));
    g.command(&Command::Velocity(Vector3::zeros()))
        .expect("zero");
    std::thread::sleep(Duration::from_millis(300));
    g.wait_reports(2, Duration::from_secs(2)).expect("reports");
    let (s, c) = (g.state().expect("state"), g.commanded_position());
    assert!((c[1] - before[1] - 0.005).abs() < 0.0011, "{c:?}");
    assert!((s.position - c).norm() < 2e-6, "{:?} vs {c:?}", s.position);
}

#[test]
fn a_line_number_resend_is_answered_from_the_ring() {
    resend_case("!!DEBUG:trigger_resend_lineno");
}

#[test]
fn a_checksum_error_is_answered_from_the_ring() {
    resend_case("!!DEBUG:trigger_resend_checksum");
}

/// Holds still while polling, injects `fault`; the fault that follows.
fn fault_case(fault: &str) -> (GcodeGantry, VirtualPrinter, Error, Duration) {
    let mut vp = VirtualPrinter::start(&[]);
    let mut c = config(&vp, 10);
    c.poll_every = 1;
    let mut g = GcodeGantry::connect(c).expect("connect");
    g.wait_reports(2, Duration::from_secs(2)).expect("polls");
    let t = Instant::now();
    vp.inject(fault);
    while g.fault().is_none() && t.elapsed() < Duration::from_secs(3) {
        let _ = g.command(&Command::Velocity(Vector3::zeros()));
        std::thread::sleep(Duration::from_millis(10));
    }
    let e = g.fault().unwrap_or_else(|| panic!("{fault}: no fault"));
    (g, vp, e, t.elapsed())
}

#[test]
fn an_unanswered_line_times_out_and_stops_with_m410() {
    let (mut g, vp, e, after) = fault_case("!!DEBUG:dont_answer");
    assert_eq!(fault_of(&e), EmbodimentFault::Timeout, "{e}");
    assert!(after >= Duration::from_millis(700), "{after:?}");
    assert_eq!(
        g.wait_stopped(Duration::from_secs(2)),
        Some(StopOutcome::QuickStopAnswered)
    );
    let got = vp.received_when(Duration::from_secs(2), |g| {
        g.iter().any(|l| l.contains(" M410*"))
    });
    assert!(got.iter().any(|l| l.contains(" M410*")), "{got:?}");
    assert!(!got.iter().any(|l| l.contains("M112")), "{got:?}");
    assert!(g.command(&Command::Velocity(Vector3::zeros())).is_err());
    assert!(g.stop().is_ok(), "the stop was delivered");
}

#[test]
fn a_silent_printer_gets_m112_after_m410() {
    let (g, vp, e, _) = fault_case("!!DEBUG:go_awol");
    assert_eq!(fault_of(&e), EmbodimentFault::Timeout, "{e}");
    assert_eq!(
        g.wait_stopped(Duration::from_secs(2)),
        Some(StopOutcome::EmergencyStopSent)
    );
    let is_m112 = |l: &String| l == "b'M112\\n'";
    let got = vp.received_when(Duration::from_secs(2), |g| g.iter().any(is_m112));
    let m410 = got.iter().position(|l| l.contains(" M410*")).expect("M410");
    let m112 = got.iter().position(is_m112).expect("M112");
    assert!(m410 < m112, "{got:?}");
}

#[test]
fn a_firmware_reset_mid_run_is_a_fault() {
    let (_g, _vp, e, _) = fault_case("!!DEBUG:reset");
    assert_eq!(fault_of(&e), EmbodimentFault::Firmware, "{e}");
    assert!(e.to_string().contains("restarted"), "{e}");
}

#[test]
fn a_fatal_firmware_error_is_a_fault() {
    let (_g, _vp, e, _) = fault_case("!!DEBUG:trigger_fatal_error_marlin");
    assert_eq!(fault_of(&e), EmbodimentFault::Firmware, "{e}");
}

#[test]
fn a_killed_peer_stops_the_controller_and_nothing_hangs() {
    let mut vp = VirtualPrinter::start(&[]);
    let mut g = GcodeGantry::connect(config(&vp, 10)).expect("connect");
    drive(&mut g, 0.3, |_| Vector3::new(0.01, 0.0, 0.0));
    vp.kill();
    let t = Instant::now();
    let mut err = None;
    while t.elapsed() < Duration::from_secs(2) {
        if let Err(e) = g.command(&Command::Velocity(Vector3::new(0.01, 0.0, 0.0))) {
            err = Some(e);
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let e = err.expect("the controller is told");
    assert_eq!(fault_of(&e), EmbodimentFault::Connection, "{e}");
    assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
    assert!(g.state().is_err());
    let t = Instant::now();
    drop(g);
    assert!(t.elapsed() < Duration::from_secs(1));
}

// -- Issue 14: G-code held to its limits --------------------------------

/// What the printer reports once the motion has settled, and what the
/// adapter says it commanded, base frame.
fn settled(g: &mut GcodeGantry) -> (Vector3<f64>, Vector3<f64>) {
    g.command(&Command::Velocity(Vector3::zeros()))
        .expect("zero");
    // Two fresh reports after every move was answered: the later one is
    // where the printer stands.
    g.wait_reports(3, Duration::from_secs(3)).expect("reports");
    (g.state().expect("state").position, g.commanded_position())
}

#[test]
fn g90_is_refused_and_later_relative_moves_still_stop_at_the_soft_limit() {
    let vp = VirtualPrinter::start(&[]);
    // No feed override: the printer runs the moves ten times faster than
    // commanded, so the wall is reached within the second driven.
    let mut g = GcodeGantry::connect(config(&vp, 100)).expect("connect");
    let e = g.send_gcode("G90").expect_err("G90 must be refused");
    assert_eq!(e.kind(), tactile::ErrorKind::InvalidArgument, "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("G90 is refused") && msg.contains("absolute positioning"),
        "{msg}"
    );
    // Full speed towards +x for 1 s: 200 mm asked, the wall 100 mm away.
    drive(&mut g, 1.0, |_| Vector3::new(0.2, 0.0, 0.0));
    let (at, commanded) = settled(&mut g);
    let wall = 0.21;
    assert!(
        (commanded[0] - wall).abs() < 1e-9,
        "commanded {commanded:?}"
    );
    // The printer, not only the bookkeeping, stands at the wall.
    assert!((at[0] - wall).abs() < 2e-6, "reported {at:?}");
    assert!(g.stats().clamped_moves >= 1, "{:?}", g.stats());
    let got = vp.received();
    assert!(!got.iter().any(|l| l.contains("G90")), "{got:?}");
    assert!(g.fault().is_none(), "{:?}", g.fault());
}

#[test]
fn modal_and_configuration_lines_are_refused_and_queries_pass() {
    let vp = VirtualPrinter::start(&[]);
    let mut g = GcodeGantry::connect(config(&vp, 100)).expect("connect");
    for (line, word) in [
        ("G90", "G90"),
        ("g90", "G90"),
        ("G090", "G90"),
        ("G91", "G91"),
        ("G28", "G28"),
        ("G28 X", "G28"),
        ("G20", "G20"),
        ("G21", "G21"),
        ("M211 S0", "M211"),
        ("M92 X100", "M92"),
        ("M500", "M500"),
        ("M501", "M501"),
        ("M502", "M502"),
        ("M120", "M120"),
        ("M121", "M121"),
        ("G92 X0", "G92"),
        ("T1", "T1"),
        ("M206 X5", "M206"),
        ("G2 X1 Y1 I1 F100", "G2"),
        ("M110 N5", "M110"),
        ("M112", "M112"),
        ("M410", "M410"),
        ("M84", "M84"),
        ("M220 S200", "M220 S200"),
        ("G1 X1 E1 F100", "E1"),
        ("G1 X1 F100 G90", "G90"),
        ("M42 P13 S255", "M42"),
    ] {
        let e = g
            .send_gcode(line)
            .expect_err(&format!("{line:?} must be refused"));
        assert_eq!(e.kind(), tactile::ErrorKind::InvalidArgument, "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains(&format!("{word} is refused")),
            "{line:?}: {msg}"
        );
    }
    let reports = g.reports();
    for line in ["M114", "M105", "M115", "M119"] {
        g.send_gcode(line)
            .unwrap_or_else(|e| panic!("{line:?} must pass: {e}"));
    }
    let got = vp.received_when(Duration::from_secs(3), |got| {
        got.iter().any(|l| l.contains(" M119*"))
    });
    let queries: Vec<&str> = got
        .iter()
        .filter_map(|l| {
            ["M114", "M105", "M115", "M119"]
                .into_iter()
                .find(|q| l.contains(&format!(" {q}*")))
        })
        .collect();
    // The start-up's M115 and M114, then the four (periodic polls aside).
    let asked: Vec<&str> = queries
        .iter()
        .copied()
        .skip_while(|q| *q != "M105")
        .filter(|q| *q != "M114")
        .collect();
    assert_eq!(asked, ["M105", "M115", "M119"], "{got:?}");
    g.wait_reports(2, Duration::from_secs(2)).expect("reports");
    assert!(g.reports() > reports);
    assert!(g.fault().is_none(), "{:?}", g.fault());
    // Nothing refused reached the printer.
    for l in &got {
        for w in [" G90", " G28", " M211", " M500", " M502", " T1", " G92 X0*"] {
            assert!(!l.contains(w), "{l}");
        }
    }
}

#[test]
fn a_start_outside_the_workspace_is_refused_naming_the_axis_and_the_limit() {
    // The virtual printer starts at its origin: below the box on every axis
    // (x and y from 10 mm, z from 25 mm).
    let vp = VirtualPrinter::start(&[]);
    let mut c = test_config(&vp.path);
    c.init_commands = vec!["M220 S100".into()];
    let e = match GcodeGantry::connect(c) {
        Err(e) => e,
        Ok(_) => panic!("a start outside the workspace must be refused"),
    };
    assert_eq!(e.kind(), tactile::ErrorKind::InvalidArgument, "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("starting position")
            && msg.contains("printer X 0.000 mm")
            && msg.contains("10.000 mm")
            && msg.contains("base x"),
        "{msg}"
    );
    let got = vp.received();
    assert!(!got.iter().any(|l| l.contains(" G1 ")), "{got:?}");
}

#[test]
fn the_window_never_overruns_the_printers_receive_buffer() {
    // Marlin's 128-byte receive buffer (127 usable), a two-move planner and
    // a 5 % feed override: the printer falls behind, lines pile up in its
    // buffer, and eight lines of ~24 bytes would not fit.
    let vp = VirtualPrinter::start_with_rx_buffer(&[("commandBuffer", "2")], 128);
    let mut c = config(&vp, 5);
    c.window = 8;
    let mut g = GcodeGantry::connect(c).expect("connect");
    drive(&mut g, 2.0, |t| {
        Vector3::new(0.05, 0.02 * (t * 3.0).sin(), 0.0)
    });
    g.stop().expect("stop");
    let outcome = g.wait_stopped(Duration::from_secs(3));
    assert_eq!(outcome, Some(StopOutcome::QuickStopAnswered));
    let st = g.stats();
    let (high, dropped) = (vp.rx_high_water(), vp.rx_dropped());
    eprintln!(
        "receive buffer: at most {high} of 127 bytes pending, {dropped} dropped; \
         at most {} lines in flight; {st:?}",
        st.max_in_flight
    );
    assert_eq!(dropped, 0, "the printer's receive buffer overflowed");
    assert!(high <= 127, "{high}");
    assert!(st.throttled_ticks > 0, "the printer fell behind: {st:?}");
    assert_eq!(st.resends, 0, "{st:?}");
    assert!(g.fault().is_none(), "{:?}", g.fault());
}

#[test]
fn without_the_emergency_parser_the_stop_waits_behind_one_line_at_most() {
    // A firmware built without EMERGENCY_PARSER (its M115 says
    // Cap:EMERGENCY_PARSER:0): M410 waits its turn in the receive buffer.
    // A two-move planner and a 5 % feed override keep lines waiting there.
    let vp = VirtualPrinter::start(&[
        ("capabilities", r#"{"EMERGENCY_PARSER": false}"#),
        ("commandBuffer", "2"),
    ]);
    let mut c = config(&vp, 5);
    c.window = 3;
    let mut g = GcodeGantry::connect(c).expect("connect");
    let e = g
        .send_gcode("G4 P100")
        .expect_err("G4 waits for the planner");
    assert!(e.to_string().contains("emergency parser"), "{e}");
    drive(&mut g, 1.5, |_| Vector3::new(0.05, 0.0, 0.0));
    let before_stop = g.stats();
    g.stop().expect("stop");
    assert_eq!(
        g.wait_stopped(Duration::from_secs(3)),
        Some(StopOutcome::QuickStopAnswered)
    );
    let behind = vp.notes("stop-behind");
    eprintln!(
        "no emergency parser: the stop found {behind:?} lines ahead of it in the receive \
         buffer; {before_stop:?}"
    );
    // One line at a time while moving, so the stop has at most one ahead.
    assert_eq!(before_stop.max_in_flight_running, 1, "{before_stop:?}");
    // And the position is still polled (a poll that found no room goes
    // before the next move).
    assert!(before_stop.reports >= 5, "{before_stop:?}");
    assert!(before_stop.throttled_ticks > 0, "{before_stop:?}");
    assert_eq!(behind.len(), 1, "one M410 reached the printer");
    assert!(behind[0] <= 1, "{behind:?}");
    assert_eq!(g.emergency_parser(), Some(false));
    assert!(g.fault().is_none(), "{:?}", g.fault());
}

#[test]
fn with_the_emergency_parser_the_configured_window_is_used() {
    let vp = VirtualPrinter::start(&[("commandBuffer", "2")]);
    let mut c = config(&vp, 5);
    c.window = 3;
    let mut g = GcodeGantry::connect(c).expect("connect");
    assert_eq!(g.emergency_parser(), Some(true));
    g.send_gcode("G4 P10")
        .expect("G4 with the emergency parser");
    drive(&mut g, 1.0, |_| Vector3::new(0.05, 0.0, 0.0));
    assert_eq!(g.stats().max_in_flight, 3, "{:?}", g.stats());
    assert!(g.fault().is_none(), "{:?}", g.fault());
}
