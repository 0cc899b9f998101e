//! `tactile gantry`: bring a G-code gantry up by hand.

use std::time::Duration;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use tactile::description::Interface;
use tactile::embodiment::Embodiment;
use tactile::embodiment::gcode::{GcodeConfig, GcodeGantry};
use tactile_sim::Profile;

use crate::output::{print_json, print_text};
use crate::parse::vector;

/// Jog a G-code gantry (Marlin) once: the move is clamped to the
/// profile's workspace box (gantry3d unless --profile) (from outside it, it may only approach the box), the
/// command waits until the printer has finished it (M400) and prints the
/// position M114 then reports.
#[derive(clap::Args)]
pub struct Args {
    /// The serial port (`/dev/ttyUSB0`).
    port: String,
    /// The move, base frame (= printer axes), millimetres: DX,DY,DZ.
    #[arg(long, value_name = "DX,DY,DZ", allow_hyphen_values = true)]
    jog: String,
    /// Feed rate, mm/min (capped at the gantry's top speed).
    #[arg(long, value_name = "MM_PER_MIN")]
    feed: f64,
    /// Baud rate (default: the profile's, else 115200).
    #[arg(long)]
    baud: Option<u32>,
    /// The robot: a built-in profile or a description file (FILE.toml);
    /// its box, limits and tool frame, and, when its [robot.interface] is
    /// gcode, its adapter settings (PORT and --baud override them).
    #[arg(long, default_value = "gantry3d", value_name = "NAME|FILE.toml")]
    profile: String,
    /// Longest wait for the move to finish, s.
    #[arg(long, default_value_t = 60.0)]
    timeout: f64,
    /// Print one JSON object instead of a line.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Output {
    port: String,
    /// Base frame, m.
    position_m: [f64; 3],
    commanded_m: [f64; 3],
    stats: tactile::embodiment::gcode::GcodeStats,
}

pub fn run(args: &Args) -> Result<()> {
    let jog = vector(&args.jog, "--jog")? * 1e-3;
    if !(args.feed.is_finite() && args.feed > 0.0) {
        bail!(
            "--feed {}: must be a positive feed rate in mm/min",
            args.feed
        );
    }
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        bail!("--timeout {}: must be positive", args.timeout);
    }
    let profile = Profile::load(&args.profile)?;
    let mut config = match &profile.interface {
        Interface::Gcode(g) => g
            .config(&profile.robot)
            .with_context(|| format!("--profile {}", args.profile))?,
        _ => GcodeConfig::marlin(&args.port, &profile.robot),
    };
    config.port = args.port.clone();
    if let Some(baud) = args.baud {
        config.baud = baud;
    }
    // Bring-up: the jog may start outside the box, to bring it in (moves
    // from outside may only approach the box); `run` refuses such a start.
    config.allow_start_outside = true;
    let mut gantry =
        GcodeGantry::connect(config).with_context(|| format!("connecting to {}", args.port))?;
    let state = gantry
        .jog(jog, args.feed, Duration::from_secs_f64(args.timeout))
        .context("jog")?;
    let _ = gantry.stop();
    let out = Output {
        port: args.port.clone(),
        position_m: state.position.into(),
        commanded_m: gantry.commanded_position().into(),
        stats: gantry.stats(),
    };
    if args.json {
        return print_json(&out);
    }
    let mm = |v: [f64; 3]| format!("X{:.3} Y{:.3} Z{:.3}", v[0] * 1e3, v[1] * 1e3, v[2] * 1e3);
    print_text(&format!(
        "{}: at {} mm (commanded {} mm); box {:?} m\n",
        args.port,
        mm(out.position_m),
        mm(out.commanded_m),
        gantry.workspace()
    ))
}
