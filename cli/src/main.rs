//! `tactile`: the libtactile command-line tool. Thin: it parses arguments,
//! calls the SDK and prints results; other tools call it and read its JSON.

mod bench;
mod bridge;
mod demo;
mod eval;
mod fields;
mod gantry;
mod hhd;
mod metrics;
mod output;
mod policy;
mod record;
mod run;
mod shear;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// libtactile: tactile shear fields, their natural Helmholtz-Hodge
/// decomposition, and the pipeline that turns GelSlim images into them.
#[derive(Parser)]
#[command(name = "tactile", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Hhd(hhd::Args),
    Shear(shear::Args),
    Bench(bench::Args),
    Demo(demo::Args),
    Fields(fields::Args),
    Policy(policy::Args),
    Run(run::Args),
    Metrics(metrics::Args),
    Record(record::RecordArgs),
    Replay(record::ReplayArgs),
    Eval(eval::Args),
    Gantry(gantry::Args),
    BridgeReceiver(bridge::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Hhd(args) => hhd::run(&args),
        Command::Shear(args) => shear::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Fields(args) => fields::run(&args),
        Command::Policy(args) => policy::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Metrics(args) => metrics::run(&args),
        Command::Record(args) => record::record(&args),
        Command::Replay(args) => record::replay(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Gantry(args) => gantry::run(&args),
        Command::BridgeReceiver(args) => bridge::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain joined, as `tactile: error: ...`.
            eprintln!("tactile: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
