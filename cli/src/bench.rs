//! `tactile bench`: per-stage latency of the pipeline in both modes.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use tactile::image_io::read_sample_pairs;
use tactile_sim::bench::{BenchOptions, BenchReport, Stats, synthetic_pairs};

use crate::output::{print_json, print_text};

/// Per-stage latency (flow, grid, HHD, whole two-sensor tick) in `compat`
/// and `fast` mode, run interleaved: median and p99.
///
/// With --json prints one object with `tick_compat` and `tick_fast` (each
/// `p50_us`, `p99_us`, `n`) and `stages`.
#[derive(clap::Args)]
pub struct Args {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Timed ticks per mode.
    #[arg(long, default_value_t = 200)]
    ticks: usize,
    /// Untimed warm-up ticks per mode.
    #[arg(long, default_value_t = 10)]
    warmup: usize,
    /// Sample pairs to run on (`<name>_{left,right}_{base,current}.png`);
    /// default: synthetic GelSlim frames at 320x427.
    #[arg(long, value_name = "DIR")]
    pairs: Option<PathBuf>,
    /// Process the two sensors one after the other instead of in parallel.
    #[arg(long)]
    serial: bool,
}

pub fn run(args: &Args) -> Result<()> {
    if args.ticks == 0 {
        bail!("--ticks must be at least 1");
    }
    let (pairs, input) = match &args.pairs {
        Some(dir) => (read_sample_pairs(dir)?, dir.display().to_string()),
        None => (synthetic_pairs()?, "synthetic".to_string()),
    };
    let options = BenchOptions {
        ticks: args.ticks,
        warmup: args.warmup,
        parallel: !args.serial,
    };
    let report =
        tactile_sim::bench::run(&pairs, &input, options).context("running the benchmark")?;
    if args.json {
        print_json(&report)
    } else {
        print_text(&table(&report))
    }
}

fn table(r: &BenchReport) -> String {
    let mut s = String::new();
    let ms = |st: &Stats| format!("{:9.3} {:9.3}", st.p50_us / 1e3, st.p99_us / 1e3);
    let _ = writeln!(
        s,
        "{}x{} images ({}), {} ticks per mode, sensors {}",
        r.image[0],
        r.image[1],
        r.input,
        r.tick_compat.n,
        if r.parallel {
            "in parallel"
        } else {
            "in series"
        }
    );
    let _ = writeln!(s, "{:<26} {:>9} {:>9}", "stage", "p50 ms", "p99 ms");
    for (mode, tick, st) in [
        ("compat", &r.tick_compat, &r.stages.compat),
        ("fast", &r.tick_fast, &r.stages.fast),
    ] {
        let _ = writeln!(
            s,
            "{:<26} {}",
            format!("{mode} flow (per sensor)"),
            ms(&st.flow)
        );
        let _ = writeln!(
            s,
            "{:<26} {}",
            format!("{mode} grid (per sensor)"),
            ms(&st.grid)
        );
        let _ = writeln!(
            s,
            "{:<26} {}",
            format!("{mode} hhd (per sensor)"),
            ms(&st.hhd)
        );
        let _ = writeln!(
            s,
            "{:<26} {}",
            format!("{mode} tick (two sensors)"),
            ms(tick)
        );
    }
    s
}
