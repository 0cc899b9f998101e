//! `tactile bridge-receiver`: the firmware bridge's reference receiver, for
//! bring-up by hand and for `tactile run --embodiment udp:ADDR:PORT`;
//! `tactile bridge-keygen`: a robot's pre-shared key.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use tactile::embodiment::udp::bridge::keyfile;
use tactile::embodiment::udp::bridge::receiver::{
    AxisLimits, ReceiverConfig, ReceiverHandle, Snapshot,
};
use tactile::embodiment::udp::bridge::wire::ReceiverState;
use tactile_sim::profile::Profile;

use crate::output::{print_json, print_text};

/// Play the robot's firmware: listen for bridge set-points on a UDP
/// address, drive three simulated axes with the robot profile's box and
/// limits (the tool starts at the box's centre), stop them when the
/// watchdog or a stop message says so, answer with status.
///
/// Prints `listening on ADDR` (the port, if 0 was asked for), then a
/// status line every --print-ms, and a last line when it ends (Ctrl-C or
/// --duration).
#[derive(clap::Args)]
pub struct Args {
    /// Address to listen on, e.g. 127.0.0.1:47000 (port 0: any free port).
    #[arg(long, value_name = "ADDR:PORT")]
    listen: SocketAddr,
    /// The robot's pre-shared key (`tactile bridge-keygen`; mode 0600).
    #[arg(long, value_name = "FILE")]
    key_file: PathBuf,
    /// Watchdog period: axes stop this long after the last valid message.
    #[arg(long, default_value_t = 50)]
    watchdog_ms: u64,
    /// How long a velocity set-point is followed without a newer one, ms
    /// (at most the watchdog period; default: the watchdog period).
    #[arg(long)]
    lifetime_ms: Option<u64>,
    /// Set-points held up longer than this in the network are refused.
    #[arg(long, default_value_t = 25)]
    max_age_ms: u64,
    /// The robot whose box and limits the axes have.
    #[arg(long, default_value = "panda")]
    profile: String,
    /// Who may send (ADDR:PORT, port 0 for any port; repeatable). Default:
    /// any port of the listening address.
    #[arg(long, value_name = "ADDR:PORT")]
    allow: Vec<SocketAddr>,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Interval of status lines, ms (0: only the last line).
    #[arg(long, default_value_t = 100)]
    print_ms: u64,
    /// Print JSON lines instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Line {
    t_s: f64,
    state: &'static str,
    applied_sequence: u64,
    position: [f64; 3],
    velocity: [f64; 3],
    applied: u64,
    rejected: u64,
    foreign: u64,
    watchdog_trips: u64,
    stops: u64,
    last: bool,
}

fn state_name(s: ReceiverState) -> &'static str {
    match s {
        ReceiverState::Idle => "idle",
        ReceiverState::Running => "running",
        ReceiverState::StoppedByWatchdog => "stopped-by-watchdog",
        ReceiverState::StoppedByCommand => "stopped-by-command",
        ReceiverState::SetPointExpired => "set-point-expired",
    }
}

fn line(t: f64, s: &Snapshot, last: bool, json: bool) -> Result<()> {
    let l = Line {
        t_s: t,
        state: state_name(s.state),
        applied_sequence: s.applied_sequence,
        position: s.position,
        velocity: s.velocity,
        applied: s.counters.applied,
        rejected: s.counters.rejected(),
        foreign: s.counters.foreign,
        watchdog_trips: s.counters.watchdog_trips,
        stops: s.counters.stops,
        last,
    };
    if json {
        return print_json(&l);
    }
    print_text(&format!(
        "{}{:8.3} s {:<20} applied #{:<8} at ({:+.4}, {:+.4}, {:+.4}) m, {:.3} m/s; rejected {}, foreign {}, watchdog trips {}\n",
        if last { "final " } else { "" },
        l.t_s,
        l.state,
        l.applied_sequence,
        l.position[0],
        l.position[1],
        l.position[2],
        (l.velocity.iter().map(|v| v * v).sum::<f64>()).sqrt(),
        l.rejected,
        l.foreign,
        l.watchdog_trips
    ))
}

pub fn run(args: &Args) -> Result<()> {
    let profile = Profile::by_name(&args.profile)?;
    if args.watchdog_ms == 0 || args.max_age_ms == 0 {
        bail!("--watchdog-ms and --max-age-ms must be positive");
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration {d}: must be a positive number of seconds");
        }
    }
    let key = keyfile::read(&args.key_file)?;
    let mut config = ReceiverConfig::new(args.listen, key);
    config.watchdog = Duration::from_millis(args.watchdog_ms);
    config.set_point_lifetime = match args.lifetime_ms {
        Some(0) => bail!("--lifetime-ms must be positive"),
        Some(ms) if ms > args.watchdog_ms => {
            bail!(
                "--lifetime-ms {ms} is longer than the watchdog (--watchdog-ms {})",
                args.watchdog_ms
            )
        }
        Some(ms) => Duration::from_millis(ms),
        None => config.watchdog,
    };
    config.max_age = Duration::from_millis(args.max_age_ms);
    config.limits = AxisLimits {
        max_speed: profile.robot.limits.max_speed,
        max_accel: profile.robot.limits.max_accel,
        min: profile.robot.workspace.min,
        max: profile.robot.workspace.max,
        ..AxisLimits::default()
    };
    config.start = profile.robot.workspace.centre().into();
    if !args.allow.is_empty() {
        config.allow = args.allow.clone();
    }
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))
        .context("cannot install the Ctrl-C handler")?;
    let receiver = ReceiverHandle::spawn(config).context("cannot start the receiver")?;
    print_text(&format!("listening on {}\n", receiver.local_addr()))?;
    let start = Instant::now();
    let end = args.duration.map(Duration::from_secs_f64);
    let every = Duration::from_millis(args.print_ms);
    let mut next = every;
    while !stop.load(Ordering::Relaxed) && end.is_none_or(|e| start.elapsed() < e) {
        std::thread::sleep(Duration::from_millis(5));
        if args.print_ms > 0 && start.elapsed() >= next {
            next += every;
            line(
                start.elapsed().as_secs_f64(),
                &receiver.snapshot(),
                false,
                args.json,
            )?;
        }
    }
    let t = start.elapsed().as_secs_f64();
    let last = receiver.shutdown();
    line(t, &last, true, args.json)
}

/// Write a new pre-shared key for one robot's firmware bridge into FILE
/// (64 hex digits, mode 0600; an existing file is never overwritten). Give
/// the same file to the receiver (`bridge-receiver --key-file`) and the
/// host (`run --bridge-key`). Whoever reads it can move the robot.
#[derive(clap::Args)]
pub struct KeygenArgs {
    /// The key file to create.
    file: PathBuf,
}

pub fn keygen(args: &KeygenArgs) -> Result<()> {
    keyfile::write_new(&args.file, &keyfile::generate())?;
    print_text(&format!("wrote a new key to {}\n", args.file.display()))
}
