//! The G-code link state machine without a port: a fake clock (nanoseconds
//! counted by the test) and scripted firmware answers, exact lines and
//! values. The pty tests (`gcode_wire.rs`, `gcode_virtual_printer.rs`)
//! check the same behaviour end to end through the I/O thread.

mod gcode_common;

use std::time::Duration;

use nalgebra::Vector3;
use tactile::EmbodimentFault;
use tactile::embodiment::gcode::link::{Link, Phase, StopOutcome};
use tactile::embodiment::gcode::{Axis, AxisMap, GcodeConfig};

const MS: u64 = 1_000_000;
/// Where the fake clock starts (any value; not zero, to catch a link that
/// confuses times with durations).
const T0: u64 = 7_000 * MS;

/// Marlin's `M115` answer with the emergency parser built in.
const M115_WITH_PARSER: &[u8] =
    b"FIRMWARE_NAME:Marlin 2.1.2 PROTOCOL_VERSION:1.0\nCap:EEPROM:1\nCap:EMERGENCY_PARSER:1\nok\n";

const REPORT_100: &[u8] = b"X:100.00 Y:100.00 Z:50.00 E:0.00 Count X:8000 Y:8000 Z:20000\nok\n";

/// The test's own Marlin framing: `N<n> <cmd>*<xor of the bytes before *>`.
fn framed(n: u64, cmd: &str) -> String {
    let body = format!("N{n} {cmd}");
    let cs = body.bytes().fold(0u8, |c, b| c ^ b);
    format!("{body}*{cs}")
}

/// The gantry3d box and limits, quick timeouts, no periodic M114 and no
/// command timeout unless a test asks.
fn config() -> GcodeConfig {
    let mut c = GcodeConfig::marlin("/dev/fake", &gcode_common::gantry());
    c.connect_timeout = Duration::from_secs(5);
    c.ack_timeout = Duration::from_millis(800);
    c.stop_timeout = Duration::from_millis(400);
    c.command_timeout = Duration::from_secs(30);
    c.poll_every = 100_000;
    c
}

/// A link, the fake clock and the firmware's end of the cable.
struct Rig {
    link: Link,
    now: u64,
}

impl Rig {
    fn new(config: &GcodeConfig) -> Self {
        Rig {
            link: Link::new(config, T0).expect("valid config"),
            now: T0,
        }
    }

    /// A rig past the handshake, `G91`, `M115` (answered with an emergency
    /// parser) and the first `M114` (answered with `report`), at `T0`.
    fn connected(config: &GcodeConfig, report: &[u8]) -> Self {
        Self::connected_with(config, M115_WITH_PARSER, report)
    }

    /// The same, `M115` answered with `m115`.
    fn connected_with(config: &GcodeConfig, m115: &[u8], report: &[u8]) -> Self {
        let mut r = Rig::new(config);
        assert_eq!(r.sent(), ["N0 M110 N0*125"]);
        r.answer(b"ok\n");
        assert_eq!(r.link.phase(), Phase::Starting);
        // Each line answered in order, as the window lets them out.
        let answers: [&[u8]; 3] = [b"ok\n", m115, report];
        let mut start = r.sent();
        for answer in answers {
            assert!(!start.is_empty(), "{start:?}");
            r.answer(answer);
            start.extend(r.sent());
        }
        assert_eq!(
            start,
            [framed(1, "G91"), framed(2, "M115"), framed(3, "M114")]
        );
        assert_eq!(r.link.phase(), Phase::Running);
        assert!(r.link.is_running());
        assert_eq!(r.sent(), Vec::<String>::new());
        r
    }

    /// The lines the link gave out since the last call, as written.
    fn sent(&mut self) -> Vec<String> {
        let text = String::from_utf8(self.link.output().to_vec()).expect("ASCII");
        assert!(text.is_empty() || text.ends_with('\n'), "{text:?}");
        self.link.written();
        text.lines().map(str::to_string).collect()
    }

    /// The firmware sends `bytes` now; the caller then polls, as the I/O
    /// thread does.
    fn answer(&mut self, bytes: &[u8]) {
        self.link.receive(bytes, self.now);
        self.link.poll(self.now);
    }

    /// Runs the clock to `t` (ns since `T0`), polling at every deadline
    /// the link names on the way, as the I/O thread does.
    fn run_to(&mut self, t: u64) {
        let t = T0 + t;
        assert!(t >= self.now, "the clock only moves forward");
        for _ in 0..100_000 {
            let d = self.link.next_deadline();
            if d > t {
                break;
            }
            self.now = d.max(self.now);
            self.link.poll(self.now);
        }
        self.now = t;
        self.link.poll(self.now);
    }

    /// Runs to tick `k` (tick k is due at `T0 + k * cadence`) and returns
    /// what was sent on the way.
    fn tick(&mut self, k: u64) -> Vec<String> {
        let cadence = self.link.config().cadence.as_nanos() as u64;
        self.run_to(k * cadence);
        self.sent()
    }

    fn velocity(&mut self, v: [f64; 3]) {
        self.link.set_velocity(Vector3::from(v), self.now);
    }

    fn fault(&self) -> Option<(EmbodimentFault, String)> {
        self.link.fault().map(|(f, r)| (f, r.to_string()))
    }
}

fn none() -> Vec<String> {
    Vec::new()
}

#[test]
fn the_handshake_is_retried_after_a_board_reset_banner() {
    let mut r = Rig::new(&config());
    assert_eq!(r.link.phase(), Phase::Handshake);
    assert_eq!(r.sent(), ["N0 M110 N0*125"]);
    // The board resets as the port opens: its banner, not an ok. Errors
    // and resends of a board starting up mean nothing yet.
    r.answer(b"start\necho:Marlin 2.1.2\nError:Printer halted. kill() called!\nResend: 4\n");
    assert_eq!(r.fault(), None);
    assert_eq!(r.link.stats().ignored_lines, 3);
    // Retried only once more than HANDSHAKE_RETRY (1 s) has passed.
    r.run_to(1000 * MS);
    assert_eq!(r.sent(), none());
    r.run_to(1000 * MS + 1);
    assert_eq!(r.sent(), ["N0 M110 N0*125"]);
    assert_eq!(r.link.in_flight(), 1, "the lost M110 is forgotten");
    r.answer(b"ok\n");
    assert_eq!(r.link.phase(), Phase::Starting);
    assert_eq!(
        r.sent(),
        [framed(1, "G91"), framed(2, "M115"), framed(3, "M114")]
    );
    r.answer(b"ok\n");
    r.answer(M115_WITH_PARSER);
    assert_eq!(r.link.emergency_parser(), Some(true));
    r.answer(b"X:20.00 Y:20.00 Z:30.00 E:0.00 Count X:0 Y:0 Z:0\nok\n");
    assert_eq!(r.link.phase(), Phase::Running);
    assert_eq!(r.link.commanded_um(), [20_000, 20_000, 30_000]);
    let p = r.link.position().expect("position");
    assert!((p - Vector3::new(0.02, 0.02, 0.03)).norm() < 1e-12, "{p:?}");
    assert_eq!(r.link.position_ns(), r.now);
    assert_eq!(r.link.stats().lines_sent, 5);
}

#[test]
fn start_up_lines_follow_g91_and_the_handshake_times_out() {
    let mut c = config();
    c.init_commands = vec!["M220 S10".into(), "G92 X110".into()];
    let mut r = Rig::new(&c);
    assert_eq!(r.sent(), ["N0 M110 N0*125"]);
    r.answer(b"ok\n");
    // Window 3: the fourth start-up line waits for an ok.
    assert_eq!(
        r.sent(),
        [framed(1, "G91"), framed(2, "M115"), framed(3, "M220 S10")]
    );
    r.answer(b"ok\n");
    assert_eq!(r.sent(), [framed(4, "G92 X110")]);
    r.answer(b"ok\n");
    assert_eq!(r.sent(), [framed(5, "M114")]);

    // Nobody there: M110 every second, then the connect timeout (5 s).
    let mut r = Rig::new(&config());
    r.run_to(5000 * MS);
    let sent = r.sent();
    assert_eq!(sent.len(), 5, "{sent:?}");
    assert!(sent.iter().all(|l| l == "N0 M110 N0*125"), "{sent:?}");
    assert_eq!(r.fault(), None);
    r.run_to(5000 * MS + 1);
    let (fault, reason) = r.fault().expect("timed out");
    assert_eq!(fault, EmbodimentFault::Timeout);
    assert!(
        reason.contains("M110") && reason.contains("/dev/fake"),
        "{reason}"
    );
    assert_eq!(r.sent(), [framed(1, "M410")]);
}

#[test]
fn ok_flow_control_holds_a_fourth_line_until_an_ok() {
    let mut r = Rig::connected(&config(), REPORT_100);
    assert_eq!(r.link.config().window, 3);
    r.velocity([0.01, 0.0, 0.0]);
    // 10 mm/s, 50 ms cadence: 0.5 mm per tick, F = 600 mm/min.
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    assert_eq!(r.tick(2), [framed(5, "G1 X0.500 F600")]);
    assert_eq!(r.tick(3), [framed(6, "G1 X0.500 F600")]);
    assert_eq!(r.link.in_flight(), 3);
    // The window is full: the next ticks send nothing and are counted.
    assert_eq!(r.tick(4), none());
    assert_eq!(r.tick(5), none());
    assert_eq!(r.link.stats().throttled_ticks, 2);
    // An ok frees one slot; the next tick uses it, with this tick's motion
    // (the throttled ticks' motion is not made up).
    r.answer(b"ok\n");
    assert_eq!(r.sent(), none(), "moves go out on ticks only");
    assert_eq!(r.tick(6), [framed(7, "G1 X0.500 F600")]);
    assert_eq!(r.tick(7), none());
    let s = r.link.stats();
    assert_eq!((s.moves, s.throttled_ticks, s.max_in_flight), (4, 3, 3));
    assert_eq!(s.oks, 5, "M110, G91, M115, M114 and one move");
    assert_eq!(r.link.commanded_um()[0], 102_000);
    assert!((r.link.commanded_position()[0] - 0.102).abs() < 1e-12);
}

#[test]
fn window_one_sends_one_line_per_ok() {
    let mut c = config();
    c.window = 1;
    let mut r = Rig::connected(&c, REPORT_100);
    r.velocity([0.0, 0.0, -0.002]);
    // 0.1 mm per tick on Z.
    assert_eq!(r.tick(1), [framed(4, "G1 Z-0.100 F120")]);
    assert_eq!(r.tick(2), none());
    r.answer(b"ok\n");
    assert_eq!(r.tick(3), [framed(5, "G1 Z-0.100 F120")]);
    assert_eq!(r.link.stats().max_in_flight, 1);
}

#[test]
fn sub_micrometre_rests_carry_over_and_axes_map_with_their_signs() {
    let mut c = config();
    c.window = 8;
    // Base y is printer -Y; the printer's origin sits at base y = 0.3 m.
    c.axes[1] = AxisMap {
        axis: Axis::Y,
        inverted: true,
    };
    c.origin_m = [0.0, 0.3, 0.0];
    let mut r = Rig::connected(&c, REPORT_100);
    let p = r.link.position().expect("position");
    assert!((p - Vector3::new(0.1, 0.2, 0.05)).norm() < 1e-12, "{p:?}");
    // 10 mm/s along base x, 4 mm/s along base y: +0.5 mm on X, -0.2 mm on
    // Y; F = 0.5385 mm / 0.05 s * 60 = 646 mm/min.
    r.velocity([0.01, 0.004, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 Y-0.200 F646")]);
    // 8 µm/s on X: 0.4 µm per tick. Rounded, with the rest carried over:
    // 0.4 -> 0, 0.8 -> 1, 0.2 -> 0, 0.6 -> 1, 0.0 -> 0.
    r.velocity([0.000008, 0.0, 0.0]);
    let mut moves = Vec::new();
    for k in 2..7 {
        moves.extend(r.tick(k));
    }
    assert_eq!(
        moves,
        [framed(5, "G1 X0.001 F1"), framed(6, "G1 X0.001 F1")],
        "{moves:?}"
    );
    assert_eq!(r.link.commanded_um(), [100_502, 99_800, 50_000]);
    let p = r.link.commanded_position();
    assert!(
        (p - Vector3::new(0.100502, 0.2002, 0.05)).norm() < 1e-12,
        "{p:?}"
    );
}

#[test]
fn late_wake_ups_count_the_lost_ticks() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    r.answer(b"ok\n");
    // The caller sleeps through ticks 2..=5 and wakes at tick 6: four
    // ticks lost, one move.
    r.now = T0 + 300 * MS;
    r.link.poll(r.now);
    assert_eq!(r.sent(), [framed(5, "G1 X0.500 F600")]);
    assert_eq!(r.link.stats().late_ticks, 4);
    assert_eq!(r.link.next_deadline(), T0 + 350 * MS);
}

#[test]
fn a_controller_that_stops_commanding_is_held_still() {
    let mut c = config();
    c.command_timeout = Duration::from_millis(120);
    c.window = 8;
    let mut r = Rig::connected(&c, REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    assert_eq!(r.tick(2), [framed(5, "G1 X0.500 F600")]);
    // 150 ms after the last command: more than 120 ms.
    assert_eq!(r.tick(3), none());
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(4), [framed(6, "G1 X0.500 F600")]);
    assert_eq!(r.fault(), None);
}

#[test]
fn m114_is_polled_every_poll_every_ticks_one_at_a_time() {
    let mut c = config();
    c.poll_every = 2;
    c.window = 8;
    let mut r = Rig::connected(&c, REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    assert_eq!(r.tick(2), [framed(5, "G1 X0.500 F600"), framed(6, "M114")]);
    assert_eq!(r.tick(3), [framed(7, "G1 X0.500 F600")]);
    // The first poll is unanswered: no second one.
    assert_eq!(r.tick(4), [framed(8, "G1 X0.500 F600")]);
    r.answer(b"ok\nok\nX:100.50 Y:100.00 Z:50.00 E:0.00 Count X:0 Y:0 Z:0\nok\n");
    let p = r.link.position().expect("position");
    assert!((p[0] - 0.1005).abs() < 1e-12, "{p:?}");
    assert_eq!(r.link.position_ns(), T0 + 200 * MS);
    assert_eq!(r.tick(5), [framed(9, "G1 X0.500 F600")]);
    assert_eq!(
        r.tick(6),
        [framed(10, "G1 X0.500 F600"), framed(11, "M114")]
    );
    let s = r.link.stats();
    assert_eq!((s.polls, s.reports), (2, 2), "{s:?}");
}

#[test]
fn a_report_in_place_of_an_ok_is_a_protocol_fault() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    r.answer(b"X:100.50 Y:100.00 Z:50.00 E:0.00 Count X:0 Y:0 Z:0\n");
    let (fault, reason) = r.fault().expect("lost ok");
    assert_eq!(fault, EmbodimentFault::Protocol);
    assert!(reason.contains("line 4 (G1 X0.500 F600)"), "{reason}");
    assert_eq!(r.sent(), [framed(5, "M410")]);
}

#[test]
fn a_resend_rewinds_to_the_line_once_and_swallows_the_repeats() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    let mut sent = Vec::new();
    for k in 1..4 {
        sent.extend(r.tick(k));
    }
    let want: Vec<String> = (4..7).map(|n| framed(n, "G1 X0.500 F600")).collect();
    assert_eq!(sent, want);
    // Line 3 arrived corrupted: its request and ok free one slot, and line
    // 3 goes out again at once.
    r.answer(b"Error:checksum mismatch, Last Line: 2\nResend: 4\nok\n");
    assert_eq!(r.sent(), [want[0].clone()]);
    // Lines 4 and 5 were out of sequence: each provokes the same request,
    // which is swallowed, and its ok lets the next line be resent.
    r.answer(b"Error:Line Number is not Last Line Number+1, Last Line: 2\nResend: 4\nok\n");
    assert_eq!(r.sent(), [want[1].clone()]);
    // While lines wait to be resent, ticks send no new motion.
    assert_eq!(r.tick(4), none());
    r.answer(b"Error:Line Number is not Last Line Number+1, Last Line: 2\nResend: 4\nok\n");
    assert_eq!(r.sent(), [want[2].clone()]);
    let s = r.link.stats();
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
    // Exactly once: the resent lines' oks bring nothing more back.
    r.answer(b"ok\nok\nok\n");
    assert_eq!(r.sent(), none());
    assert_eq!(r.tick(5), [framed(7, "G1 X0.500 F600")]);
    assert_eq!(r.fault(), None);
    // Resent lines are moves the firmware never ran: counted once.
    assert_eq!(r.link.commanded_um()[0], 102_000);
    assert_eq!(r.link.stats().moves, 4);
}

#[test]
fn a_later_request_for_the_same_line_after_the_repeats_is_acted_on() {
    let mut c = config();
    c.window = 2;
    let mut r = Rig::connected(&c, REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1).len(), 1);
    assert_eq!(r.tick(2).len(), 1);
    r.answer(b"Resend: 4\nok\n");
    assert_eq!(r.sent(), [framed(4, "G1 X0.500 F600")]);
    r.answer(b"Resend: 4\nok\n"); // the repeat, from line 5
    assert_eq!(r.sent(), [framed(5, "G1 X0.500 F600")]);
    // Line 3 corrupted again: a new request, acted on.
    r.answer(b"Resend: 4\nok\n");
    assert_eq!(r.link.stats().resends, 2);
    assert_eq!(r.link.stats().resends_swallowed, 1);
}

#[test]
fn a_resend_of_a_line_no_longer_in_the_ring_is_a_protocol_fault() {
    // Window 1, a move and its ok per tick: 40 lines after the start-up.
    let run = |ask: u64| {
        let mut c = config();
        c.window = 1;
        let mut r = Rig::connected(&c, REPORT_100);
        r.velocity([0.0, 0.001, 0.0]);
        for k in 1..=40 {
            assert_eq!(r.tick(k).len(), 1);
            r.answer(b"ok\n");
        }
        assert_eq!(r.link.next_line(), 44);
        assert_eq!(r.tick(41), [framed(44, "G1 Y0.050 F60")]);
        r.answer(format!("Resend: {ask}\nok\n").as_bytes());
        r
    };
    // The ring keeps the last RING_LINES = 32 lines: 13..=44.
    let mut r = run(13);
    assert_eq!(r.fault(), None);
    assert_eq!(r.sent(), [framed(13, "G1 Y0.050 F60")]);
    let mut r = run(12);
    let (fault, reason) = r.fault().expect("not kept");
    assert_eq!(fault, EmbodimentFault::Protocol);
    assert!(
        reason.contains("line 12") && reason.contains("13..=44"),
        "{reason}"
    );
    assert_eq!(r.sent(), [framed(45, "M410")]);
    // A line never sent is not kept either.
    let mut r = run(999);
    assert_eq!(r.fault().map(|f| f.0), Some(EmbodimentFault::Protocol));
    assert_eq!(r.sent(), [framed(45, "M410")]);
}

#[test]
fn busy_extends_the_ack_timeout() {
    let mut c = config();
    c.window = 1;
    c.ack_timeout = Duration::from_millis(300);
    let mut r = Rig::connected(&c, REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]); // at 50 ms
    r.run_to(250 * MS);
    r.answer(b"echo:busy: processing\n");
    // The old deadline (50 + 300 ms) passes without a fault...
    r.run_to(351 * MS);
    assert_eq!(r.fault(), None, "busy must extend the wait");
    // ... the extended one (250 + 300 ms) does not.
    r.run_to(550 * MS);
    assert_eq!(r.fault(), None);
    assert_eq!(r.sent(), none());
    r.run_to(550 * MS + 1);
    let (fault, reason) = r.fault().expect("timed out");
    assert_eq!(fault, EmbodimentFault::Timeout);
    assert!(reason.contains("line 4 (G1 X0.500 F600)"), "{reason}");
    assert_eq!(r.sent(), [framed(5, "M410")]);
    assert_eq!(r.link.stats().busy, 1);
}

#[test]
fn an_unanswered_line_faults_after_ack_timeout_on_the_fake_clock() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    for k in 1..4 {
        assert_eq!(r.tick(k).len(), 1);
    }
    // The wait runs from the first unanswered line (tick 1, 50 ms), not
    // from the newest.
    assert_eq!(r.link.next_deadline(), T0 + 200 * MS);
    r.run_to(850 * MS);
    assert_eq!(r.fault(), None);
    assert_eq!(r.link.next_deadline(), T0 + 850 * MS + 1);
    r.run_to(850 * MS + 1);
    let (fault, reason) = r.fault().expect("timed out");
    assert_eq!(fault, EmbodimentFault::Timeout);
    assert!(reason.contains("no answer to line 4"), "{reason}");
    assert!(reason.contains("800ms"), "{reason}");
    assert!(!r.link.is_running());
    assert_eq!(r.sent(), [framed(7, "M410")]);
    // An ok shows the firmware heard the stop.
    r.answer(b"ok\n");
    assert_eq!(r.link.stop_outcome(), Some(StopOutcome::QuickStopAnswered));
    assert!(r.link.is_done());
    assert_eq!(r.link.next_deadline(), u64::MAX);
}

#[test]
fn an_ok_resets_the_ack_timeout() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    for k in 1..4 {
        assert_eq!(r.tick(k).len(), 1);
    }
    r.run_to(800 * MS);
    r.answer(b"ok\n"); // line 4; 5 and 6 still out
    r.run_to(850 * MS + 1);
    assert_eq!(r.fault(), None);
    r.run_to(1600 * MS + 1);
    assert_eq!(r.fault().map(|f| f.0), Some(EmbodimentFault::Timeout));
}

#[test]
fn start_mid_run_is_a_firmware_fault() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    r.answer(b"ok\nstart\n");
    let (fault, reason) = r.fault().expect("reset");
    assert_eq!(fault, EmbodimentFault::Firmware);
    assert!(reason.contains("restarted"), "{reason}");
    assert_eq!(r.sent(), [framed(5, "M410")]);
    assert_eq!(r.link.phase(), Phase::Stopping);
    // No motion after a fault.
    assert_eq!(r.tick(2), none());
}

#[test]
fn an_error_that_is_not_about_a_line_is_a_firmware_fault_and_m112_follows() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    // A line error is counted, no more.
    r.answer(b"Error:checksum mismatch, Last Line: 2\n");
    assert_eq!(r.fault(), None);
    assert_eq!(r.link.stats().line_errors, 1);
    r.answer(b"Error:Thermal Runaway, system stopped! Heater_ID: bed\n");
    let (fault, reason) = r.fault().expect("halted");
    assert_eq!(fault, EmbodimentFault::Firmware);
    assert!(reason.contains("error"), "{reason}");
    assert_eq!(r.sent(), [framed(5, "M410")]);
    // M410 unanswered: M112 (unnumbered) once stop_timeout (400 ms) has
    // passed, and not before.
    let stopped_at = r.now - T0;
    r.run_to(stopped_at + 400 * MS);
    assert_eq!(r.sent(), none());
    assert_eq!(r.link.stop_outcome(), None);
    r.run_to(stopped_at + 400 * MS + 1);
    assert_eq!(r.sent(), ["M112"]);
    assert_eq!(r.link.stop_outcome(), Some(StopOutcome::EmergencyStopSent));
    assert!(r.link.is_done());
    // The first fault stays.
    assert_eq!(r.fault().map(|f| f.0), Some(EmbodimentFault::Firmware));
    let s = r.link.stats();
    assert_eq!((s.quick_stops, s.emergency_stops), (1, 1));
}

#[test]
fn soft_limits_clamp_the_move_at_the_wall_to_the_micrometre() {
    let mut c = config();
    c.window = 8;
    // The box ends at x = 0.2099995 m: 209.999 mm in whole micrometres
    // (rounded inwards).
    c.workspace.max[0] = 0.2099995;
    let report = b"X:209.80 Y:100.00 Z:50.00 E:0.00 Count X:0 Y:0 Z:0\nok\n";
    let mut r = Rig::connected(&c, report);
    assert_eq!(r.link.box_um()[0].1, 209_999);
    r.velocity([0.01, 0.0, 0.0]);
    // 0.5 mm asked, 0.199 mm to the wall; the feed is the one asked for.
    assert_eq!(r.tick(1), [framed(4, "G1 X0.199 F600")]);
    assert_eq!(r.link.commanded_um()[0], 209_999);
    // Pressing on the wall: nothing more is sent.
    assert_eq!(r.tick(2), none());
    assert_eq!(r.tick(3), none());
    // Sliding along it: only the free axis moves.
    r.velocity([0.01, 0.01, 0.0]);
    assert_eq!(r.tick(4), [framed(5, "G1 Y0.500 F849")]);
    // Away from it is allowed again.
    r.velocity([-0.01, 0.0, 0.0]);
    assert_eq!(r.tick(5), [framed(6, "G1 X-0.500 F600")]);
    assert_eq!(r.link.commanded_um()[0], 209_499);
    assert_eq!(r.link.stats().clamped_moves, 4);
    assert!((r.link.commanded_position()[0] - 0.209499).abs() < 1e-12);
}

#[test]
fn from_outside_the_box_a_move_may_only_approach_it() {
    let mut c = config();
    c.window = 8;
    // Bring-up: a start outside the box is accepted.
    c.allow_start_outside = true;
    // Z starts 5 mm above the top of the box (175 mm).
    let report = b"X:100.00 Y:100.00 Z:180.00 E:0.00 Count X:0 Y:0 Z:0\nok\n";
    let mut r = Rig::connected(&c, report);
    r.velocity([0.0, 0.0, 0.01]);
    assert_eq!(r.tick(1), none(), "further out is refused");
    r.velocity([0.0, 0.0, -0.01]);
    assert_eq!(r.tick(2), [framed(4, "G1 Z-0.500 F600")]);
    assert_eq!(r.link.commanded_um()[2], 179_500);
}

#[test]
fn a_stop_sends_m410_and_m112_when_m410_goes_unanswered() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    r.answer(b"ok\n");
    r.link.stop();
    r.link.poll(r.now);
    assert_eq!(r.sent(), [framed(5, "M410")]);
    assert_eq!(r.link.phase(), Phase::Stopping);
    assert_eq!(r.link.stops_done(), 0);
    // No motion while stopping, whatever the velocity.
    assert_eq!(r.tick(2), none());
    // Asked at 50 ms; the next thing due is tick 3, then the stop timeout.
    assert_eq!(r.link.next_deadline(), T0 + 150 * MS);
    r.run_to(450 * MS);
    assert_eq!(r.sent(), none());
    r.run_to(450 * MS + 1);
    assert_eq!(r.sent(), ["M112"]);
    assert_eq!(r.link.stop_outcome(), Some(StopOutcome::EmergencyStopSent));
    assert_eq!(r.link.stops_done(), 1);
    // The board is dead after M112: a fault now.
    let (fault, reason) = r.fault().expect("M112");
    assert_eq!(fault, EmbodimentFault::Timeout);
    assert!(reason.contains("M410 was not answered"), "{reason}");
    assert!(r.link.is_done());
}

#[test]
fn an_answered_stop_takes_up_the_position_again() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    r.answer(b"ok\n");
    r.link.stop();
    r.link.stop(); // two requests, one stop
    r.link.poll(r.now);
    assert_eq!(r.sent(), [framed(5, "M410")]);
    r.answer(b"ok\n");
    assert_eq!(r.link.stop_outcome(), Some(StopOutcome::QuickStopAnswered));
    assert_eq!(r.link.stops_done(), 2);
    assert_eq!(r.link.phase(), Phase::Resyncing);
    assert_eq!(r.sent(), [framed(6, "M400"), framed(7, "M114")]);
    // The quick stop left the carriage at 100.3 (of the 100.5 commanded).
    r.answer(b"ok\nX:100.30 Y:100.00 Z:50.00 E:0.00 Count X:0 Y:0 Z:0\nok\n");
    assert_eq!(r.link.phase(), Phase::Running);
    assert_eq!(r.link.commanded_um()[0], 100_300);
    // The stop dropped the old velocity: no move until a new one.
    assert_eq!(r.tick(2), none());
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(3), [framed(8, "G1 X0.500 F600")]);
    assert_eq!(r.fault(), None);
    assert_eq!(r.link.stats().emergency_stops, 0);
}

#[test]
fn shutdown_stops_for_good() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.link.shutdown();
    r.link.poll(r.now);
    assert_eq!(r.sent(), [framed(4, "M410")]);
    r.answer(b"ok\n");
    assert!(r.link.is_done());
    assert_eq!(r.link.stop_outcome(), Some(StopOutcome::QuickStopAnswered));
    assert_eq!(r.sent(), none());
}

#[test]
fn junk_bytes_and_overlong_lines_are_dropped_and_counted() {
    let mut c = config();
    c.window = 1; // the next line comes only if the last ok was counted
    let mut r = Rig::connected(&c, REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    // An ok spoilt by a stray byte is no ok.
    r.answer(b"\x00\xff\xfe\x80garbage\x1b[0m\n\xffok\n");
    assert_eq!(r.link.in_flight(), 1);
    // A line split across reads is one line.
    r.answer(b"o");
    r.answer(b"k\r\n");
    assert_eq!(r.link.in_flight(), 0);
    assert_eq!(r.tick(2), [framed(5, "G1 X0.500 F600")]);
    // An overlong line is dropped whole, even if it ends in "ok".
    let mut long = vec![b'x'; 1000];
    long.extend_from_slice(b" ok\n");
    r.answer(&long);
    assert_eq!(r.link.in_flight(), 1);
    r.answer(b"wait\necho:SD card ok\n// action:notification\nok\n");
    assert_eq!(r.tick(3), [framed(6, "G1 X0.500 F600")]);
    let s = r.link.stats();
    assert_eq!((s.noise_lines, s.overlong_lines), (2, 1), "{s:?}");
    // Those three and M115's two lines the adapter has no use for.
    assert_eq!(s.ignored_lines, 5, "{s:?}");
    assert_eq!(r.fault(), None);
}

#[test]
fn a_broken_port_still_tries_both_stops() {
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
    r.link.connection_lost("the port closed");
    assert_eq!(r.link.output(), b"M410\nM112\n");
    assert!(!r.link.is_done(), "done once the last write is reported");
    r.link.write_failed("broken pipe");
    assert!(r.link.is_done());
    assert_eq!(r.link.stop_outcome(), Some(StopOutcome::Undeliverable));
    let (fault, reason) = r.fault().expect("gone");
    assert_eq!(fault, EmbodimentFault::Connection);
    assert_eq!(reason, "the port closed");

    // A failed write of a move: the same, and the error names the line.
    let mut r = Rig::connected(&config(), REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    r.run_to(50 * MS);
    r.link.write_failed("broken pipe");
    let (_, reason) = r.fault().expect("gone");
    assert!(
        reason.contains("writing line 4 failed: broken pipe"),
        "{reason}"
    );
    assert_eq!(r.sent(), ["M410", "M112"]);
    assert_eq!(r.link.stop_outcome(), Some(StopOutcome::EmergencyStopSent));
}

#[test]
fn user_lines_and_jogs_go_through_the_window() {
    let mut c = config();
    c.window = 2;
    let mut r = Rig::connected(&c, REPORT_100);
    assert!(r.link.wants_gcode());
    r.link.queue_gcode("M280 P0 S90").expect("queued");
    assert!(r.link.queue_gcode("G1 X1*5").is_err());
    r.link.poll(r.now);
    assert_eq!(r.sent(), [framed(4, "M280 P0 S90")]);
    r.answer(b"ok\n");
    assert!(r.link.wants_jog());
    r.link.jog(Vector3::new(0.001, 0.0, 0.0), 1e9).expect("jog");
    assert!(!r.link.wants_jog());
    r.link.poll(r.now);
    // The feed is capped at the speed limit (0.2 m/s = 12000 mm/min).
    assert_eq!(r.sent(), [framed(5, "G1 X1.000 F12000"), framed(6, "M400")]);
    r.answer(b"ok\nok\n");
    assert_eq!(r.sent(), [framed(7, "M114")]);
    assert_eq!(r.link.jogs_done(), 0);
    r.answer(b"X:101.00 Y:100.00 Z:50.00 E:0.00 Count X:0 Y:0 Z:0\nok\n");
    assert_eq!(r.link.jogs_done(), 1);
    assert_eq!(r.link.commanded_um()[0], 101_000);
}

#[test]
fn stops_before_the_start_are_done_at_once() {
    let mut r = Rig::new(&config());
    r.sent();
    r.answer(b"ok\n");
    assert_eq!(r.link.phase(), Phase::Starting);
    r.link.stop();
    r.link.poll(r.now);
    assert_eq!(r.link.stops_done(), 1);
    assert_eq!(r.link.stop_outcome(), None);
    assert_eq!(
        r.sent(),
        [framed(1, "G91"), framed(2, "M115"), framed(3, "M114")]
    );
}

// -- Issue 14: G-code held to its limits --------------------------------

#[test]
fn user_lines_pass_the_allow_list_and_user_moves_keep_the_soft_limits() {
    let mut c = config();
    c.window = 2;
    let mut r = Rig::connected(&c, REPORT_100);
    let e = r.link.queue_gcode("G90").expect_err("G90").to_string();
    assert!(
        e.contains("G90 is refused") && e.contains("absolute"),
        "{e}"
    );
    assert!(r.link.queue_gcode("M211 S0").is_err());
    r.link.poll(r.now);
    assert_eq!(r.sent(), none(), "nothing refused goes out");
    // A user's relative move is re-written, clamped at the wall (x ends at
    // 210 mm, 110 mm from the start) and its feed capped at the speed limit.
    r.link.queue_gcode("g1 x500 f600000").expect("a move");
    r.link.poll(r.now);
    assert_eq!(r.sent(), [framed(4, "G1 X110.000 F12000")]);
    assert_eq!(r.link.commanded_um()[0], 210_000);
    assert_eq!(r.link.stats().clamped_moves, 1);
    r.answer(b"ok\n");
    // The controller's moves then press on the wall and send nothing.
    r.velocity([0.01, 0.0, 0.0]);
    assert_eq!(r.tick(1), none());
    // A query's report is read as a position.
    r.link.queue_gcode("M114").expect("a query");
    r.link.poll(r.now);
    assert_eq!(r.sent(), [framed(5, "M114")]);
    r.answer(b"X:210.00 Y:100.00 Z:50.00 E:0.00 Count X:0 Y:0 Z:0\nok\n");
    assert_eq!(r.fault(), None);
    let p = r.link.position().expect("position");
    assert!((p[0] - 0.21).abs() < 1e-12, "{p:?}");
}

#[test]
fn a_start_outside_the_workspace_is_refused_and_nothing_moves() {
    // Z 5 mm above the top of the box (175 mm).
    let report = b"X:100.00 Y:100.00 Z:180.00 E:0.00 Count X:0 Y:0 Z:0\nok\n";
    let mut r = Rig::new(&config());
    r.sent();
    r.answer(b"ok\n");
    r.sent();
    r.answer(b"ok\n");
    r.answer(M115_WITH_PARSER);
    r.answer(report);
    assert!(r.link.start_refused());
    assert!(!r.link.is_running());
    let (fault, reason) = r.fault().expect("refused");
    assert_eq!(fault, EmbodimentFault::Protocol);
    assert!(
        reason.contains("printer Z 180.000 mm is above the workspace's 25.000..=175.000 mm")
            && reason.contains("base z 0.025..=0.175 m"),
        "{reason}"
    );
    // The printer is told to stay where it is; no move follows.
    assert_eq!(r.sent(), [framed(4, "M410")]);
    r.velocity([0.0, 0.0, -0.01]);
    assert_eq!(r.tick(1), none());
}

#[test]
fn without_the_emergency_parser_one_line_is_in_flight_and_planner_waits_are_refused() {
    const M115_WITHOUT: &[u8] = b"FIRMWARE_NAME:Marlin 2.1.2\nCap:EMERGENCY_PARSER:0\nok\n";
    for (m115, reported) in [
        (M115_WITHOUT, Some(false)),
        // A firmware that reports no capabilities at all.
        (b"FIRMWARE_NAME:Marlin 1.1.9\nok\n".as_slice(), None),
    ] {
        let mut r = Rig::connected_with(&config(), m115, REPORT_100);
        assert_eq!(r.link.emergency_parser(), reported);
        assert_eq!(r.link.config().window, 3);
        assert_eq!(r.link.window(), 1);
        r.velocity([0.01, 0.0, 0.0]);
        assert_eq!(r.tick(1), [framed(4, "G1 X0.500 F600")]);
        // The window of one is full: the stop would queue behind two lines.
        assert_eq!(r.tick(2), none());
        assert_eq!(r.link.stats().throttled_ticks, 1);
        for line in ["G4 P100", "M400"] {
            let e = r.link.queue_gcode(line).expect_err(line).to_string();
            assert!(e.contains("emergency parser"), "{e}");
        }
        // The stop goes out behind the one line, and is answered.
        r.link.stop();
        r.link.poll(r.now);
        assert_eq!(r.sent(), [framed(5, "M410")]);
        r.answer(b"ok\nok\n");
        assert_eq!(r.link.stop_outcome(), Some(StopOutcome::QuickStopAnswered));
    }
    // With it, the window is the configured one and G4 may wait.
    let mut r = Rig::connected(&config(), REPORT_100);
    assert_eq!(r.link.window(), 3);
    r.link.queue_gcode("G4 P100").expect("G4 with the parser");
}

#[test]
fn the_bytes_in_flight_and_the_stop_fit_the_receive_buffer() {
    let mut c = config();
    c.window = 8;
    c.rx_buffer = 96;
    let mut r = Rig::connected(&c, REPORT_100);
    r.velocity([0.01, 0.0, 0.0]);
    // "N4 G1 X0.500 F600*NN" and its line end: 21 bytes a move.
    let mut sent = Vec::new();
    for k in 1..=6 {
        sent.extend(r.tick(k));
    }
    let bytes: usize = sent.iter().map(|l| l.len() + 1).sum();
    // 95 bytes held; 18 kept for the stop (M410 numbered with two digits,
    // its checksum, M112): three moves, not the eight lines of the window.
    assert_eq!(sent.len(), 3, "{sent:?}");
    assert_eq!(bytes, 63);
    assert_eq!(r.link.bytes_in_flight(), 63);
    assert_eq!(r.link.stats().throttled_ticks, 3);
    r.link.stop();
    r.link.poll(r.now);
    let stop = r.sent();
    assert_eq!(stop, [framed(7, "M410")]);
    assert!(r.link.bytes_in_flight() + "M112\n".len() <= 95);
    assert_eq!(
        r.link.stats().max_bytes_in_flight,
        63 + stop[0].len() as u64 + 1
    );
    // The oks free the bytes; the resync's two lines take their place.
    r.answer(b"ok\nok\nok\nok\n");
    let resync = r.sent();
    assert_eq!(resync, [framed(8, "M400"), framed(9, "M114")]);
    let bytes: usize = resync.iter().map(|l| l.len() + 1).sum();
    assert_eq!(r.link.bytes_in_flight(), bytes);
}
