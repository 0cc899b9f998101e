//! `tactile peer rsi|egm|rtde|fanuc` and `tactile run --embodiment
//! <interface>:...` against it, each as its own process: a guided push on
//! the simulated world's sensors with the robot behind the controller's
//! stream. The run must move the robot along the push and end where the
//! peer's robot is (within 1 mm), and the peer must stop the way its
//! controller does once the run's session ends.

mod common;

use std::io::{BufRead, BufReader, Lines};
use std::net::UdpSocket;
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::Mutex;

use serde_json::Value;

/// One run at a time: each renders two synthetic sensors in real time on a
/// two-core machine, and a run starved of CPU loses its frames.
static ONE_RUN: Mutex<()> = Mutex::new(());

/// A simulated controller's process and its report lines.
struct Peer {
    child: Child,
    lines: Lines<BufReader<ChildStdout>>,
    /// Its first line: where it is.
    started: Value,
}

impl Peer {
    /// `tactile peer ARGS --json`.
    fn start(args: &[&str]) -> Peer {
        let mut child = Command::new(env!("CARGO_BIN_EXE_tactile"))
            .arg("peer")
            .args(args)
            .arg("--json")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the peer");
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let started: Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
        assert_eq!(started["peer"], args[0]);
        Peer {
            child,
            lines,
            started,
        }
    }

    /// Its last word, once it has ended by itself (successfully).
    fn report(mut self) -> Value {
        let last = self.lines.next().expect("the peer's report").unwrap();
        assert!(self.child.wait().unwrap().success());
        serde_json::from_str(&last).unwrap()
    }
}

/// A loopback address nobody holds now, for an adapter that listens (RSI,
/// EGM: the controller sends to the sensor PC).
fn free_udp_address() -> String {
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    format!("127.0.0.1:{port}")
}

/// `tactile run --embodiment EMBODIMENT` with a 3 N push along the tool's
/// x for 2 s and the reference policy (fast perception): its JSON report.
fn push(embodiment: &str) -> Value {
    // A fault's flight log goes to a scratch file, not the source tree.
    let flight_log = std::env::temp_dir()
        .join(format!(
            "tactile-industrial-cli-{}.json",
            std::process::id()
        ))
        .display()
        .to_string();
    let run = common::tactile(&[
        "run",
        "--flight-log",
        &flight_log,
        "--embodiment",
        embodiment,
        "--profile",
        "panda",
        "--push",
        "3,0,0",
        "--seconds",
        "2",
        "--policy",
        "reference",
        // The fast perception (a few ms a frame pair) rather than compat
        // (70-100 ms here): a compat run sees ~12 frames a second when idle,
        // and a loaded machine starved one of all of them (the robot never
        // moved). The stream, not perception, is under test.
        "--mode",
        "fast",
        "--json",
    ]);
    serde_json::from_str(common::ok(&run).trim()).unwrap()
}

fn xyz(v: &Value) -> [f64; 3] {
    let v = v.as_array().unwrap();
    std::array::from_fn(|i| v[i].as_f64().unwrap())
}

/// What every interface's run must show: it started at the peer's default
/// start (within `start_tolerance` m: the wire's units and precision), moved
/// along the push (the tool's +x is the base's +x in the panda profile),
/// ended within 1 mm of the peer's robot, and answered at least
/// `min_answered` cycles (half of the run's on a busy host).
fn check_push(
    interface: &str,
    report: &Value,
    peer: &Value,
    start_tolerance: f64,
    min_answered: u64,
) {
    let start = xyz(&report["start_position"]);
    let end = xyz(&report["final_position"]);
    let robot = xyz(&peer["position"]);
    for (s, want) in start.iter().zip([0.45, 0.0, 0.35]) {
        assert!(
            (s - want).abs() <= start_tolerance,
            "{interface}: {start:?}"
        );
    }
    assert!(
        end[0] - start[0] > 0.002,
        "{interface}: {start:?} -> {end:?}"
    );
    let d = (0..3)
        .map(|i| (end[i] - robot[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        d < 1e-3,
        "{interface}: run ended at {end:?}, the peer's robot at {robot:?}"
    );
    assert_eq!(report["stream"]["interface"], interface);
    let answered = report["stream"]["answered"].as_u64().unwrap();
    assert!(answered > min_answered, "{interface}: {}", report["stream"]);
}

#[test]
fn a_push_runs_over_kuka_rsi_and_the_rsi_context_stops_after_the_run() {
    let _one = ONE_RUN.lock().unwrap_or_else(|p| p.into_inner());
    let sensor = free_udp_address();
    // The peer waits (30 s by default) for the run's first answer: the
    // run's start-up (policy, renderer) comes first on a busy machine.
    let peer = Peer::start(&["rsi", "--sensor", &sensor]);
    assert_eq!(peer.started["sensor"], sensor.as_str());
    let report = push(&format!("rsi:{sensor}"));
    // Once the run's answers stop, the RSI context counts them late and
    // stops past its Timeout (100 cycles, 0.4 s).
    let peer = peer.report();
    let stopped = peer["stopped"].as_str().unwrap();
    assert!(stopped.contains("RSITimeout"), "{peer}");
    assert_eq!(peer["late"], 101);
    // mm to 4 decimals on the wire; 2 s of 4 ms cycles.
    check_push("rsi", &report, &peer, 1e-9, 250);
}

#[test]
fn a_push_runs_over_abb_egm_and_egm_times_out_after_the_run() {
    let _one = ONE_RUN.lock().unwrap_or_else(|p| p.into_inner());
    let sensor = free_udp_address();
    // CommTimeout 3 s: the run's start-up (policy, renderer) comes before
    // its first answer on a busy machine; EGM stops 3 s after the run.
    let peer = Peer::start(&["egm", "--sensor", &sensor, "--comm-timeout-ms", "3000"]);
    assert_eq!(peer.started["sensor"], sensor.as_str());
    let report = push(&format!("egm:{sensor}"));
    let peer = peer.report();
    assert!(
        peer["stopped"].as_str().unwrap().contains("ERR_UDPUC_COMM"),
        "{peer}"
    );
    // mm as doubles on the wire: rounding only; 2 s of 4 ms cycles.
    check_push("egm", &report, &peer, 1e-12, 250);
}

#[test]
fn a_push_runs_over_ur_rtde_and_the_adapter_ends_its_script() {
    let _one = ONE_RUN.lock().unwrap_or_else(|p| p.into_inner());
    // Both ports any free one: the peer prints the spec to use.
    let peer = Peer::start(&["rtde"]);
    let spec = peer.started["spec"].as_str().unwrap().to_owned();
    let report = push(&format!("rtde:{spec}"));
    let peer = peer.report();
    assert_eq!(
        peer["stopped"], "tactile_speedl ended: the host's exit command",
        "{peer}"
    );
    // Metres on the wire; 2 s at 500 Hz.
    check_push("rtde", &report, &peer, 0.0, 500);
}

#[test]
fn a_push_runs_over_fanuc_stream_motion_and_ends_with_the_stop_packet() {
    let _one = ONE_RUN.lock().unwrap_or_else(|p| p.into_inner());
    let peer = Peer::start(&["fanuc", "--bind", "127.0.0.1:0"]);
    let addr = peer.started["addr"].as_str().unwrap().to_owned();
    let report = push(&format!("fanuc:{addr}"));
    let peer = peer.report();
    assert_eq!(peer["stopped"], "stop packet from the host", "{peer}");
    assert_eq!(peer["refused"], 0, "{peer}");
    // mm as float32 on the wire (1e-6 m); 2 s at 8 ms.
    check_push("fanuc", &report, &peer, 1e-6, 125);
}

/// A description file whose `[robot.interface]` names the stream: `tactile
/// run --embodiment FILE.toml` connects as it says.
#[test]
fn a_description_file_names_the_stream_tactile_run_connects_to() {
    let _one = ONE_RUN.lock().unwrap_or_else(|p| p.into_inner());
    let peer = Peer::start(&["fanuc", "--bind", "127.0.0.1:0"]);
    let addr = peer.started["addr"].as_str().unwrap().to_owned();
    let panda = common::ok(&common::tactile(&["profile", "show", "panda"]));
    let sim = "kind = \"sim\"\n";
    assert!(panda.contains(sim), "{panda}");
    let file = std::env::temp_dir().join(format!("tactile-fanuc-{}.toml", std::process::id()));
    std::fs::write(
        &file,
        panda.replacen(sim, &format!("kind = \"fanuc\"\nstream = \"{addr}\"\n"), 1),
    )
    .unwrap();
    let check = common::ok(&common::tactile(&[
        "profile",
        "check",
        file.to_str().unwrap(),
    ]));
    assert!(check.contains(&format!("fanuc:{addr}")), "{check}");
    let report = push(file.to_str().unwrap());
    let peer = peer.report();
    assert_eq!(peer["stopped"], "stop packet from the host", "{peer}");
    check_push("fanuc", &report, &peer, 1e-6, 125);
    let _ = std::fs::remove_file(&file);
}
