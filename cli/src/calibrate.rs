//! `tactile calibrate`: the guided procedure that finds how each sensor is
//! mounted (in-plane turn and gel gain, with their uncertainties) and
//! writes them into the robot's description file.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use tactile::calibration::{MountingEstimate, Phase, Progress};
use tactile_sim::calibration::{SimCalibration, SimCalibrationOptions, calibrate_in_sim};

use crate::output::print_json;
use crate::parse::sim_profile;

/// Finds each sensor's mounting: hang a known weight from the grasped
/// object, then push it along the robot's axes when asked, while the robot
/// holds still. The turn and gain found are written into the description
/// (`[[sensor]] rotation` and `gain`), which the controller then applies
/// before the policy (docs/src/calibration.md).
#[derive(clap::Args)]
pub struct Args {
    /// The robot: `sim:PROFILE` or `sim:FILE.toml` (the simulated person
    /// does what is asked).
    #[arg(long)]
    embodiment: String,
    /// Where to write the calibrated description file (may be the input).
    #[arg(long, value_name = "FILE.toml")]
    out: PathBuf,
    /// Mass of the calibration weight, kg.
    #[arg(long, default_value_t = 1.0, conflicts_with = "no_weight")]
    weight_kg: f64,
    /// No weight: pushes only (the turn is found, the gain is kept).
    #[arg(long)]
    no_weight: bool,
    /// Simulation only: the simulated sensors' true turns, left,right in
    /// degrees (replacing the file's [simulation] sensor_turn).
    #[arg(long, value_name = "L,R")]
    sim_turn_deg: Option<String>,
    /// Simulation only: the simulated gels' true gain.
    #[arg(long)]
    sim_gain: Option<f64>,
    /// Seed of the simulated sensors and person.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print one JSON object (the estimates, the truth, the file written).
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> Result<()> {
    if !args.embodiment.starts_with("sim:") {
        bail!(
            "--embodiment {:?}: calibration runs on simulated robots (sim:PROFILE or \
             sim:FILE.toml) in this version; on a real robot the same procedure needs the \
             sensors' cameras, which `tactile calibrate` does not open yet",
            args.embodiment
        );
    }
    let mut profile = sim_profile(&args.embodiment)?;
    if let Some(turns) = &args.sim_turn_deg {
        let parts: Vec<f64> = turns
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .with_context(|| format!("--sim-turn-deg {turns:?}: expected L,R in degrees"))?;
        match parts[..] {
            [l, r] if l.is_finite() && r.is_finite() => {
                profile.sensor_turn_rad = [l.to_radians(), r.to_radians()];
            }
            _ => bail!("--sim-turn-deg {turns:?}: expected two finite numbers, L,R"),
        }
    }
    if let Some(gain) = args.sim_gain {
        profile.sensor_gain = gain;
    }
    profile.validate()?;
    let options = SimCalibrationOptions {
        weight_kg: (!args.no_weight).then_some(args.weight_kg),
        seed: args.seed,
        ..SimCalibrationOptions::default()
    };
    let mut display = Display::new(!args.json);
    let result = calibrate_in_sim(&profile, &options, |p| display.update(p))
        .with_context(|| format!("calibrating {}", profile.robot.name))?;
    display.finish();
    let gains_kept = profile.mounting.map(|m| m.gain);
    for (s, estimate) in result.estimates.iter().enumerate() {
        profile.mounting[s] = estimate.mounting(gains_kept[s]);
    }
    let text = format!(
        "{}{}",
        header(&profile.robot.name, &result, &options),
        profile.to_toml()
    );
    // Write next to the target, then rename: a failed write leaves the
    // old file whole.
    let tmp = args.out.with_extension("toml.tmp");
    std::fs::write(&tmp, &text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if args.json {
        let sensors: Vec<_> = ["left", "right"]
            .iter()
            .zip(&result.estimates)
            .zip(&result.truth)
            .map(|((side, e), t)| {
                serde_json::json!({
                    "side": side,
                    "rotation_deg": e.rotation_rad.to_degrees(),
                    "rotation_uncertainty_deg": e.rotation_uncertainty_rad.to_degrees(),
                    "gain": e.gain,
                    "gain_uncertainty": e.gain_uncertainty,
                    "samples": e.samples,
                    "true_rotation_deg": t.rotation_rad.to_degrees(),
                    "true_gain": t.gain,
                })
            })
            .collect();
        print_json(&serde_json::json!({
            "embodiment": profile.robot.name,
            "out": args.out,
            "frames": result.frames,
            "seconds": result.seconds,
            "weight_kg": options.weight_kg,
            "sensors": sensors,
        }))?;
    } else {
        eprintln!(
            "{}",
            summary(&result.estimates, options.weight_kg.is_some())
        );
        eprintln!("wrote {}", args.out.display());
    }
    Ok(())
}

/// The comment the calibrated file starts with: when, how, and the
/// uncertainties (the file's keys hold the values only).
fn header(robot: &str, result: &SimCalibration, options: &SimCalibrationOptions) -> String {
    let mut h = format!(
        "# Calibrated by `tactile calibrate` ({} frames, {:.1} s; {}).\n",
        result.frames,
        result.seconds,
        match options.weight_kg {
            Some(kg) => format!("a {kg} kg weight and pushes"),
            None => "pushes only: gains not measured, kept".to_string(),
        }
    );
    for (side, e) in ["left", "right"].iter().zip(&result.estimates) {
        h += &format!("# {robot} {side}: {}\n", describe(e));
    }
    h + "\n"
}

fn describe(e: &MountingEstimate) -> String {
    let mut s = format!(
        "turn {:.2} ± {:.2} deg",
        e.rotation_rad.to_degrees(),
        e.rotation_uncertainty_rad.to_degrees()
    );
    if let (Some(g), Some(u)) = (e.gain, e.gain_uncertainty) {
        s += &format!(", gain {g:.4} ± {u:.4}");
    }
    s + &format!(" ({} samples)", e.samples)
}

fn summary(estimates: &[MountingEstimate; 2], weighed: bool) -> String {
    let mut s = String::from("calibration:\n");
    for (side, e) in ["left", "right"].iter().zip(estimates) {
        s += &format!("  {side:5} {}\n", describe(e));
    }
    if !weighed {
        s += "  (no weight: the gains were not measured and stay as they were)\n";
    }
    s.trim_end().to_string()
}

/// What the person sees: a bar per step on a terminal (what to do, how
/// close the step is to good enough), plain lines otherwise.
struct Display {
    bar: Option<indicatif::ProgressBar>,
    enabled: bool,
    last: Option<(usize, Phase)>,
    notice: Option<String>,
}

impl Display {
    fn new(enabled: bool) -> Self {
        let bar = (enabled && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(100);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        Display {
            bar,
            enabled,
            last: None,
            notice: None,
        }
    }

    fn update(&mut self, p: &Progress) {
        if !self.enabled {
            return;
        }
        if p.notice.is_some() && p.notice != self.notice {
            self.notice.clone_from(&p.notice);
            self.line(&format!(
                "  redo: {}",
                p.notice.as_deref().unwrap_or_default()
            ));
        }
        let key = (p.step, p.phase);
        let changed = self.last != Some(key);
        self.last = Some(key);
        let what = match p.phase {
            Phase::Waiting => p.instruction.clone(),
            Phase::Settling => format!("{} (hold it steady)", p.instruction),
            Phase::Collecting => format!("{} (measuring: {} samples)", p.instruction, p.samples),
            Phase::Release => p.instruction.clone(),
            Phase::Finished => "done".to_string(),
        };
        if let Some(bar) = &self.bar {
            bar.set_prefix(format!("step {}/{}", p.step + 1, p.steps));
            bar.set_position((p.quality * 100.0).round() as u64);
            bar.set_message(what.clone());
        }
        if changed {
            match p.phase {
                Phase::Waiting | Phase::Release => {
                    self.line(&format!("step {}/{}: {what}", p.step + 1, p.steps));
                }
                Phase::Finished => self.line(&format!("step {}/{}: done", p.step + 1, p.steps)),
                Phase::Collecting | Phase::Settling => {
                    if self.bar.is_none() && p.phase == Phase::Collecting {
                        self.line("  measuring");
                    }
                }
            }
        }
        if changed && matches!(p.phase, Phase::Release | Phase::Finished) {
            if let Some(est) = p.estimate {
                let part = |(turn, gain): (f64, Option<f64>)| {
                    let mut s = format!("turn {:.1} deg", turn.to_degrees());
                    if let Some(g) = gain {
                        s += &format!(", gain {g:.3}");
                    }
                    s
                };
                self.line(&format!(
                    "  good enough: left {}; right {}",
                    part(est[0]),
                    part(est[1])
                ));
            }
        }
    }

    fn line(&self, text: &str) {
        match &self.bar {
            Some(bar) => bar.println(text),
            None => eprintln!("{text}"),
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
