//! `tactile metrics TRAJ.json`: the paper's six metrics of one trial.

use std::path::PathBuf;

use anyhow::{Context, Result};
use tactile_sim::eval::Trajectory;

use crate::output::print_json;

/// The six metrics of a goal-reaching trial (paper section 4.B.3).
///
/// TRAJ.json holds `t` [n] (s), `path` [n][3] (m), `start`, `goal` [3],
/// `workspace` {min: [3], max: [3]} and `force` [n][3] (N). Prints
/// `frechet_m`, `rmse_m`, `path_inefficiency`, `resistive_force_n`,
/// `duration_s` (null where only defined for successful runs) and
/// `success`. The straight line is discretised into as many evenly spaced
/// points as the path has samples, both ends included.
#[derive(clap::Args)]
pub struct Args {
    /// The trajectory (`-` reads stdin).
    file: PathBuf,
}

pub fn run(args: &Args) -> Result<()> {
    let (name, text) = crate::output::read_input(&args.file)?;
    let trajectory: Trajectory = serde_json::from_str(&text).with_context(|| {
        format!("{name}: expected t, path, start, goal, workspace {{min, max}} and force")
    })?;
    let metrics = trajectory.metrics().with_context(|| name.clone())?;
    print_json(&metrics)
}
