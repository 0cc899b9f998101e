//! `tactile peer fanuc`: a simulated FANUC controller serving Stream
//! Motion (J519).

use std::net::SocketAddr;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use tactile_sim::peers::fanuc::{FanucFault, FanucLimits, FanucPeer, FanucPeerConfig, Refusals};

use crate::output;

/// A FANUC controller serving Stream Motion: answers the capability and
/// limit requests, streams a status every cycle after a start packet,
/// moves its robot to each command's target within its speed,
/// acceleration and jerk limits, and stops the robot on a limit alarm or
/// when commands stop coming.
#[derive(clap::Args)]
pub struct Args {
    /// Where it listens (the real controller's port is 60015).
    #[arg(long, default_value = "127.0.0.1:0")]
    bind: SocketAddr,
    /// The interpolation cycle, ms (8; 4 on some controllers).
    #[arg(long, default_value_t = 8)]
    cycle_ms: u64,
    /// The newest Stream Motion version it serves (3: type-202 status;
    /// 4 or later: type-204 with the force block).
    #[arg(long, default_value_t = 3)]
    sm_version: u32,
    /// The joints' starting angles, deg (six).
    #[arg(long, default_value = "0,10,-20,0,-60,0")]
    joints: String,
    /// Cartesian speed limit, mm/s.
    #[arg(long, default_value_t = FanucLimits::default().cartesian_speed)]
    max_speed_mm_s: f64,
    /// Cycles coasted without a command before it stops the robot.
    #[arg(long, default_value_t = 10)]
    coast_cycles: u32,
    /// Stop after this many cycles (default: until the session ends).
    #[arg(long)]
    cycles: Option<u64>,
    /// How long to wait for a start packet, s.
    #[arg(long, default_value_t = 30.0)]
    connect_timeout_s: f64,
    /// Fault: from cycle N on, lose every command.
    #[arg(long, value_name = "N")]
    drop_answers_after: Option<u64>,
    /// Fault: at cycle N, a system fault (alarm, in error).
    #[arg(long, value_name = "N")]
    fault_at: Option<u64>,
    /// Fault: at cycle N, stop sending status.
    #[arg(long, value_name = "N")]
    silent_after: Option<u64>,
    /// Fault: at cycle N, send malformed packets beside the status.
    #[arg(long, value_name = "N")]
    corrupt_at: Option<u64>,
    #[command(flatten)]
    common: super::Common,
}

#[derive(Serialize)]
struct Started {
    peer: &'static str,
    addr: SocketAddr,
    cycle_ms: u64,
    version: u32,
}

#[derive(Serialize)]
struct Details {
    joints_deg: [f64; 6],
    /// `refused`, by reason.
    refused_by: Refusals,
    /// Late commands skipped after the robot coasted through their cycles.
    skipped_late: u64,
    /// Accepted commands' sequence number minus the newest status's:
    /// lowest, highest.
    command_lead: Option<(i64, i64)>,
}

pub fn run(args: &Args) -> Result<()> {
    if !(1..=100).contains(&args.cycle_ms) {
        bail!("--cycle-ms {}: must be within 1..100", args.cycle_ms);
    }
    if !(args.connect_timeout_s.is_finite() && args.connect_timeout_s > 0.0) {
        bail!("--connect-timeout-s must be positive");
    }
    if !(args.max_speed_mm_s.is_finite() && args.max_speed_mm_s > 0.0) {
        bail!("--max-speed-mm-s must be positive");
    }
    let start = args.common.start()?;
    let joints: Vec<f64> = args
        .joints
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .with_context(|| format!("--joints {:?}", args.joints))?;
    let Ok(joints) = <[f64; 6]>::try_from(joints) else {
        bail!("--joints takes six angles, deg");
    };
    let mut faults = Vec::new();
    if let Some(n) = args.drop_answers_after {
        faults.push((n, FanucFault::DropAnswers(u64::MAX)));
    }
    if let Some(n) = args.fault_at {
        faults.push((n, FanucFault::SystemFault));
    }
    if let Some(n) = args.silent_after {
        faults.push((n, FanucFault::StopStatus));
    }
    if let Some(n) = args.corrupt_at {
        faults.push((n, FanucFault::Corrupt(1)));
    }
    let config = FanucPeerConfig {
        bind: args.bind,
        cycle: Duration::from_millis(args.cycle_ms),
        version: args.sm_version,
        start: [start.x, start.y, start.z],
        joints,
        limits: FanucLimits {
            cartesian_speed: args.max_speed_mm_s,
            ..FanucLimits::default()
        },
        coast_cycles: args.coast_cycles,
        cycles: args.cycles,
        record: args.cycles.unwrap_or(100_000).min(1_000_000) as usize,
        wait_for_start: Duration::from_secs_f64(args.connect_timeout_s),
        faults,
        ..FanucPeerConfig::default()
    };
    let peer = FanucPeer::start(config).context("starting the FANUC peer")?;
    let started = Started {
        peer: "fanuc",
        addr: peer.addr(),
        cycle_ms: args.cycle_ms,
        version: args.sm_version,
    };
    if args.common.json {
        output::print_json(&started)?;
    } else {
        output::print_text(&format!(
            "fanuc peer at {}: Stream Motion v{}, {} ms cycle\n",
            started.addr, args.sm_version, args.cycle_ms
        ))?;
    }
    // Until the session ends (a year is "forever" without overflowing an Instant).
    let end = peer.wait_with_details(Duration::from_secs(365 * 86_400));
    let joints_deg = end.joints;
    let extra = Details {
        joints_deg,
        refused_by: end.refusals,
        skipped_late: end.skipped_late,
        command_lead: end.command_lead,
    };
    let joints = format!(", joints {joints_deg:.3?} deg");
    super::print_report(end.report, &args.common, extra, &joints)
}
