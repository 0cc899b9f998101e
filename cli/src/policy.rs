//! `tactile policy`: check a policy model against the model contract, run
//! it on one tensor, or write an example model.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Subcommand, ValueEnum};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;
use tactile::perception::{Mode, PipelineConfig, Representation, Tensor};
use tactile::policy::{
    INPUT_NAME, LoadOptions, LoadedPolicy, ModelMetadata, OUTPUT_NAME, Policy, SfeMlpWeights,
    mlp_model, sfe_mlp_model,
};

use crate::models::resolve;
use crate::output::print_json;
use crate::parse::size;

/// Policy models (ONNX): check one against the model contract, run it on a
/// tensor, or write an example.
///
/// The contract (DESIGN.md §3): one input `tactile` [N, C, H, W] f32, one
/// output `velocity` [N, 3] f32 in m/s in the tool frame, and the metadata
/// properties tactile.representation, tactile.grid, tactile.preprocessing,
/// tactile.velocity_frame, tactile.velocity_units and tactile.model_card.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: PolicyCommand,
}

#[derive(Subcommand)]
enum PolicyCommand {
    Check(CheckArgs),
    Run(RunArgs),
    Example(ExampleArgs),
}

/// The representation a pipeline hands to the policy.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Repr {
    /// Natural HHD, [8, 13, 18].
    Hhd,
    /// Shear field, [4, 13, 18].
    Sf,
    /// Both RGB images resized, [6, H, W].
    Tac,
}

/// TAC image size of `--representation tac` and `policy example` when
/// the command line gives none.
const DEFAULT_TAC: (usize, usize) = (80, 107);

/// Check that a model conforms to the contract and fits a pipeline.
///
/// The pipeline is 320x427 GelSlim images, by default the one the model
/// declares (its preprocessing and representation; a TAC model's own image
/// size). --mode and --representation check it against another pipeline
/// instead: a model that does not fit is refused naming the metadata key.
/// On success prints one JSON object summarising the contract; otherwise
/// fails with one line naming the offending field.
#[derive(clap::Args)]
struct CheckArgs {
    /// The model: a file, or the name of a shipped model (`hhd-sfe-pt`,
    /// found in $TACTILE_MODELS_DIR, PREFIX/share/tactile/models or the
    /// source tree). Default: the shipped policy.
    model: Option<PathBuf>,
    /// Perception mode of the pipeline the model must fit (default: the
    /// model's own).
    #[arg(long)]
    mode: Option<Mode>,
    /// Representation the pipeline produces (default: the model's own).
    #[arg(long, value_enum)]
    representation: Option<Repr>,
    /// With --representation tac, the pipeline's TAC image size as HxW
    /// (default 80x107).
    #[arg(long, value_name = "HxW", requires = "representation")]
    tac_size: Option<String>,
}

/// Run a model on one tensor and print `{"velocity": [vx, vy, vz]}` (m/s,
/// tool frame).
///
/// The model is checked against the contract first, with the
/// representation and preprocessing it declares.
#[derive(clap::Args)]
struct RunArgs {
    /// The model: a file, or the name of a shipped model.
    model: PathBuf,
    /// JSON object with `tactile` [C][H][W], the model's input shape (`-`
    /// reads stdin).
    #[arg(long, value_name = "JSON")]
    input: PathBuf,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Kind {
    /// One dense layer over the flattened input.
    Linear,
    /// The paper's scalar-field encoder (32 per channel) and a 256-256-3 MLP.
    SfeMlp,
    /// Not random: the viscous response v = F / B (B = 30 N s/m) read
    /// linearly off the synthetic sensor model (a 20 N grip), the policy
    /// `tactile run` uses by default. SF or HHD only.
    Reference,
}

/// Write a contract-conforming model with random weights, to try the tools.
///
/// Prints one JSON object describing what was written.
#[derive(clap::Args)]
struct ExampleArgs {
    /// Where to write the model.
    out: PathBuf,
    /// Architecture.
    #[arg(long, value_enum, default_value = "sfe-mlp")]
    kind: Kind,
    /// Representation the model takes.
    #[arg(long, value_enum, default_value = "hhd")]
    representation: Repr,
    /// Preprocessing it declares (the perception mode it was "trained" on).
    #[arg(long, default_value = "compat")]
    mode: Mode,
    /// TAC image size as HxW (only with --representation tac).
    #[arg(long, value_name = "HxW")]
    tac_size: Option<String>,
    /// Seed of the random weights.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub fn run(args: &Args) -> Result<()> {
    match &args.command {
        PolicyCommand::Check(a) => check(a),
        PolicyCommand::Run(a) => run_model(a),
        PolicyCommand::Example(a) => example(a),
    }
}

/// The representation `repr`, TAC at `tac_size` (`HxW`, default
/// [`DEFAULT_TAC`]).
fn representation(repr: Repr, tac_size: Option<&str>) -> Result<Representation> {
    Ok(match repr {
        Repr::Hhd => Representation::Hhd,
        Repr::Sf => Representation::ShearField,
        Repr::Tac => {
            let (rows, cols) = match tac_size {
                Some(s) => {
                    size(s).with_context(|| format!("--tac-size {s:?} is not HxW (e.g. 80x107)"))?
                }
                None => DEFAULT_TAC,
            };
            Representation::Tactile { rows, cols }
        }
    })
}

/// Loads `model` (a file or a shipped model's name) with `options`.
fn load(model: &Path, options: &LoadOptions) -> Result<LoadedPolicy> {
    Ok(tactile::policy::load(resolve(Some(model))?, options)?)
}

fn check(args: &CheckArgs) -> Result<()> {
    if args.tac_size.is_some() && args.representation != Some(Repr::Tac) {
        bail!("--tac-size applies only to --representation tac");
    }
    let model = resolve(args.model.as_deref())?;
    let options = LoadOptions {
        mode: args.mode,
        representation: args
            .representation
            .map(|r| representation(r, args.tac_size.as_deref()))
            .transpose()?,
        ..LoadOptions::default()
    };
    let loaded = tactile::policy::load(&model, &options)?;
    let (config, contract) = (loaded.pipeline, loaded.contract());
    let [c, h, w] = contract.input_shape;
    let meta = &contract.metadata;
    print_json(&json!({
        "model": model.display().to_string(),
        "conforms": true,
        "pipeline": {
            "mode": config.mode.name(),
            "representation": config.representation.name(),
            "image": [config.image_rows, config.image_cols],
        },
        "representation": contract.representation.name(),
        "grid": meta.grid,
        "preprocessing": contract.preprocessing.name(),
        "input": {"name": INPUT_NAME, "shape": ["N", c, h, w]},
        "output": {"name": OUTPUT_NAME, "shape": ["N", 3]},
        "input_shape": contract.input_shape,
        "velocity_frame": meta.velocity_frame,
        "velocity_units": meta.velocity_units,
        "model_card": contract.model_card,
    }))
}

#[derive(Serialize)]
struct Velocity {
    velocity: [f32; 3],
}

#[derive(Deserialize)]
struct Input {
    tactile: Vec<Vec<Vec<f64>>>,
}

fn run_model(args: &RunArgs) -> Result<()> {
    let stdin = args.input.as_os_str() == "-";
    let name = if stdin {
        "stdin".to_string()
    } else {
        args.input.display().to_string()
    };
    let text = if stdin {
        std::io::read_to_string(std::io::stdin()).context("reading stdin")?
    } else {
        std::fs::read_to_string(&args.input).with_context(|| format!("cannot read {name}"))?
    };
    let input: Input = serde_json::from_str(&text)
        .with_context(|| format!("{name}: expected an object with `tactile` [C][H][W]"))?;
    let mut policy = load(&args.model, &LoadOptions::default())?.policy;
    let shape = policy.contract().input_shape;
    let tensor = to_tensor(&name, &input.tactile, shape)?;
    let velocity = policy
        .infer(&tensor)
        .with_context(|| format!("{}: inference", args.model.display()))?;
    print_json(&Velocity { velocity })
}

/// `[C][H][W]` nested values as a tensor of `shape`, naming the first
/// place they differ.
fn to_tensor(name: &str, nested: &[Vec<Vec<f64>>], shape: [usize; 3]) -> Result<Tensor> {
    let [c, h, w] = shape;
    let want = format!("[{c}][{h}][{w}]");
    if nested.len() != c {
        bail!(
            "{name}: tactile has {} channels, the model takes {want}",
            nested.len()
        );
    }
    let mut data = Vec::with_capacity(c * h * w);
    for (ci, channel) in nested.iter().enumerate() {
        if channel.len() != h {
            bail!(
                "{name}: tactile[{ci}] has {} rows, the model takes {want}",
                channel.len()
            );
        }
        for (y, row) in channel.iter().enumerate() {
            if row.len() != w {
                bail!(
                    "{name}: tactile[{ci}][{y}] has {} values, the model takes {want}",
                    row.len()
                );
            }
            for (x, &v) in row.iter().enumerate() {
                let v = v as f32;
                if !v.is_finite() {
                    bail!("{name}: tactile[{ci}][{y}][{x}] is not a finite f32");
                }
                data.push(v);
            }
        }
    }
    Ok(Tensor::from_vec(shape, data)?)
}

fn example(args: &ExampleArgs) -> Result<()> {
    if args.tac_size.is_some() && args.representation != Repr::Tac {
        bail!("--tac-size applies only to --representation tac");
    }
    let representation = representation(args.representation, args.tac_size.as_deref())?;
    let config = PipelineConfig {
        mode: args.mode,
        representation,
        ..PipelineConfig::default()
    };
    let shape = config.tensor_shape();
    let (architecture, kind) = match args.kind {
        Kind::Linear => ("linear: one dense layer over the flattened input", "linear"),
        Kind::SfeMlp => (
            "sfe-mlp: per-channel scalar-field encoder (32, ReLU), MLP 256-256-3 (ReLU)",
            "sfe-mlp",
        ),
        Kind::Reference => (
            "linear least squares on the synthetic sensor model",
            "reference",
        ),
    };
    let card = json!({
        "architecture": architecture,
        "training_data": "none: random weights written by `tactile policy example`",
        "seed": args.seed,
        "metrics": {},
    });
    let metadata = ModelMetadata::for_pipeline(&config, &card);
    let bytes = match args.kind {
        Kind::Linear => {
            let weights = linear_weights(shape.iter().product(), args.seed);
            mlp_model(shape, &metadata, &[weights])
        }
        Kind::SfeMlp => sfe_mlp_model(shape, &metadata, &SfeMlpWeights::random(shape, args.seed)),
        Kind::Reference => {
            let grasp = tactile_sim::synthetic::Grasp {
                grip_force_n: 20.0,
                ..Default::default()
            };
            tactile_sim::reference_policy_model(
                &config,
                &grasp,
                tactile_sim::DEMONSTRATION_DAMPING,
            )?
        }
    };
    std::fs::write(&args.out, &bytes)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    print_json(&json!({
        "written": args.out.display().to_string(),
        "kind": kind,
        "representation": config.representation.name(),
        "preprocessing": config.mode.name(),
        "grid": metadata.grid,
        "input_shape": shape,
        "seed": args.seed,
        "bytes": bytes.len(),
    }))
}

/// Deterministic `(weight [3][n], bias [3])` from `seed` (ChaCha8),
/// uniform with variance `0.01 / n`, so velocities come out at centimetres
/// per second for inputs of order one.
fn linear_weights(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let bound = (0.03 / n.max(1) as f32).sqrt();
    let weight = (0..3 * n)
        .map(|_| rng.random_range(-bound..bound))
        .collect();
    (weight, vec![0.0; 3])
}
