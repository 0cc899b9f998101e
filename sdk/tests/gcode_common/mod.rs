//! Peers for the G-code gantry tests: OctoPrint's virtual printer behind a
//! pty (a separate Python process), and a socat pty pair whose far end the
//! test drives as a scripted firmware. Every child is killed by a Drop
//! guard, also when a test fails.
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use tactile::embodiment::gcode::GcodeConfig;
use tactile::embodiment::{CommandKind, Limits, RobotDescription, WorkspaceBox};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The venv's Python; a clear failure (not a skip) without it.
pub fn venv_python() -> PathBuf {
    let py = repo().join(".venv/bin/python");
    assert!(
        py.exists(),
        "{} is missing: run scripts/setup.sh (it installs OctoPrint's virtual printer)",
        py.display()
    );
    py
}

/// Kills its child on drop.
pub struct ChildGuard(pub Option<Child>);

impl ChildGuard {
    pub fn kill(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Reads one line from `r` on a helper thread, waiting at most `timeout`.
fn first_line<R: Read + Send + 'static>(r: R, timeout: Duration, what: &str) -> String {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut r = BufReader::new(r);
        let mut line = String::new();
        let _ = r.read_line(&mut line);
        let _ = tx.send(line);
        // Keep draining so the child never blocks on a full pipe.
        let mut sink = Vec::new();
        let _ = r.read_to_end(&mut sink);
    });
    rx.recv_timeout(timeout)
        .unwrap_or_else(|_| panic!("{what} did not start within {timeout:?}"))
}

/// OctoPrint's virtual printer on a pty.
pub struct VirtualPrinter {
    pub path: String,
    log: PathBuf,
    stdin: Option<ChildStdin>,
    child: ChildGuard,
    // Declared last: released after the peer is gone.
    _one_at_a_time: std::sync::MutexGuard<'static, ()>,
}

/// One virtual printer at a time: a dozen Python peers on two cores made
/// the timing tests (planner buffer, lag) fail under load in a clean-clone
/// run. Tests in one binary wait here for the previous peer to go.
static PEER: std::sync::Mutex<()> = std::sync::Mutex::new(());

impl VirtualPrinter {
    /// Starts the peer with these plugin settings (`key`, JSON value) and
    /// Marlin's default receive buffer, 128 bytes.
    pub fn start(settings: &[(&str, &str)]) -> Self {
        Self::start_with_rx_buffer(settings, 128)
    }

    /// Starts the peer with these plugin settings and a receive buffer of
    /// `rx_buffer` bytes (it holds one less, as Marlin's ring does).
    pub fn start_with_rx_buffer(settings: &[(&str, &str)], rx_buffer: usize) -> Self {
        let one_at_a_time = PEER.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let dir = std::env::temp_dir().join(format!(
            "tactile-vp-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0)
        ));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let log = dir.join("received.log");
        let mut cmd = Command::new(venv_python());
        cmd.arg(repo().join("tests/peers/virtual_printer_pty.py"))
            .arg("--log")
            .arg(&log)
            .arg("--rx-buffer")
            .arg(rx_buffer.to_string());
        // Quiet by default: no idle "wait" lines, and none of the errors
        // it scripts at lines 100-115, unless a test asks.
        let mut all = vec![("sendWait", "false"), ("simulated_errors", "[]")];
        all.extend_from_slice(settings);
        for (k, v) in all {
            cmd.arg("--set").arg(format!("{k}={v}"));
        }
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("cannot start the virtual printer peer");
        let stdout = child.stdout.take().expect("stdout");
        let stdin = child.stdin.take();
        let guard = ChildGuard(Some(child));
        let path = first_line(stdout, Duration::from_secs(30), "the virtual printer")
            .trim()
            .to_string();
        assert!(path.starts_with("/dev/"), "peer printed {path:?}");
        VirtualPrinter {
            path,
            log,
            stdin,
            child: guard,
            _one_at_a_time: one_at_a_time,
        }
    }

    /// Hands `line` to the printer as if the host had sent it.
    pub fn inject(&mut self, line: &str) {
        let stdin = self.stdin.as_mut().expect("peer stdin");
        writeln!(stdin, "{line}").expect("write to the peer");
        stdin.flush().expect("flush the peer");
    }

    /// Every line the printer received from the host, as the peer logged
    /// them (Python reprs of the bytes, e.g. `b'N3 M114*35\n'`).
    pub fn received(&self) -> Vec<String> {
        std::fs::read_to_string(&self.log)
            .unwrap_or_default()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(str::to_string)
            .collect()
    }

    /// The numbers the peer noted as `# <what> K` lines, in order
    /// (`rx-high`, `rx-dropped`, `stop-behind`).
    pub fn notes(&self, what: &str) -> Vec<u64> {
        let prefix = format!("# {what} ");
        std::fs::read_to_string(&self.log)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.strip_prefix(&prefix)?.trim().parse().ok())
            .collect()
    }

    /// The most bytes that were pending in the peer's receive buffer.
    pub fn rx_high_water(&self) -> u64 {
        self.notes("rx-high").into_iter().max().unwrap_or(0)
    }

    /// Bytes the peer's receive buffer dropped because it was full.
    pub fn rx_dropped(&self) -> u64 {
        self.notes("rx-dropped").into_iter().max().unwrap_or(0)
    }

    /// The received lines once `done` holds for them (the peer logs what
    /// it reads a moment after the adapter wrote it), or at `timeout`.
    pub fn received_when(
        &self,
        timeout: Duration,
        done: impl Fn(&[String]) -> bool,
    ) -> Vec<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let got = self.received();
            if done(&got) || Instant::now() >= deadline {
                return got;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Kills the peer (the cable is pulled).
    pub fn kill(&mut self) {
        self.stdin = None;
        self.child.kill();
    }
}

/// The paper's gantry as a driver sees it: a 220 mm bed printer's box and
/// travel limits, the gripper turned 90° about z (the numbers of
/// `tactile_sim`'s `gantry3d` profile).
pub fn gantry() -> RobotDescription {
    use std::f64::consts::{FRAC_PI_2, PI};
    let turn = |axis, angle| nalgebra::Rotation3::from_axis_angle(&axis, angle);
    RobotDescription {
        name: "gantry3d".into(),
        kind: CommandKind::DeltaPose,
        rate_hz: 20.0,
        limits: Limits {
            max_speed: 0.20,
            max_accel: 1.5,
            max_jerk: 300.0,
        },
        workspace: WorkspaceBox::centred([0.11, 0.11, 0.10], [0.20, 0.20, 0.15]),
        tool_to_base: turn(nalgebra::Vector3::z_axis(), FRAC_PI_2)
            * turn(nalgebra::Vector3::x_axis(), PI),
    }
}

/// A config for a test: the gantry's box and limits on `port`, quick
/// timeouts.
pub fn test_config(port: &str) -> GcodeConfig {
    let mut c = GcodeConfig::marlin(port, &gantry());
    c.connect_timeout = Duration::from_secs(5);
    c.ack_timeout = Duration::from_millis(800);
    c.stop_timeout = Duration::from_millis(400);
    c
}

/// A socat pty pair: the adapter opens `a`, the test plays firmware on `b`.
pub struct PtyPair {
    pub a: String,
    pub b: String,
    _child: ChildGuard,
}

impl PtyPair {
    pub fn new() -> Self {
        let mut child = Command::new("socat")
            .args(["-d", "-d", "pty,raw,echo=0", "pty,raw,echo=0"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("cannot start socat (scripts/setup.sh installs it)");
        let stderr = child.stderr.take().expect("stderr");
        let guard = ChildGuard(Some(child));
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(stderr);
            let mut line = String::new();
            while r.read_line(&mut line).unwrap_or(0) > 0 {
                if let Some(i) = line.find("PTY is ") {
                    let _ = tx.send(line[i + 7..].trim().to_string());
                }
                line.clear();
            }
        });
        let a = rx
            .recv_timeout(Duration::from_secs(5))
            .expect("socat pty a");
        let b = rx
            .recv_timeout(Duration::from_secs(5))
            .expect("socat pty b");
        // socat is ready once both ends are announced.
        std::thread::sleep(Duration::from_millis(50));
        PtyPair {
            a,
            b,
            _child: guard,
        }
    }
}

/// The test's side of the cable: a firmware it scripts line by line.
pub struct Firmware {
    port: serialport::TTYPort,
    pending: Vec<u8>,
}

impl Firmware {
    pub fn open(path: &str) -> Self {
        let port = serialport::new(path, 115_200)
            .timeout(Duration::from_millis(10))
            .open_native()
            .expect("open the firmware end");
        Firmware {
            port,
            pending: Vec::new(),
        }
    }

    /// The next line the host sent (without its `\n`), waiting at most `timeout`.
    pub fn line(&mut self, timeout: Duration) -> Option<String> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(i) = self.pending.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = self.pending.drain(..=i).collect();
                return Some(String::from_utf8_lossy(&line[..line.len() - 1]).into_owned());
            }
            if Instant::now() >= deadline {
                return None;
            }
            let mut buf = [0u8; 256];
            match self.port.read(&mut buf) {
                Ok(n) => self.pending.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => panic!("firmware read: {e}"),
            }
        }
    }

    /// The next line, which must come within a second.
    pub fn expect_line(&mut self) -> String {
        self.line(Duration::from_secs(1))
            .expect("the host sent nothing within 1 s")
    }

    /// Writes raw bytes to the host.
    pub fn send(&mut self, bytes: &[u8]) {
        self.port.write_all(bytes).expect("firmware write");
        self.port.flush().expect("firmware flush");
    }

    pub fn ok(&mut self) {
        self.send(b"ok\n");
    }
}

/// The test's own Marlin framing: `N<n> <cmd>*<xor of the bytes before *>`.
pub fn framed(n: u64, cmd: &str) -> String {
    let body = format!("N{n} {cmd}");
    let cs = body.bytes().fold(0u8, |c, b| c ^ b);
    format!("{body}*{cs}")
}
