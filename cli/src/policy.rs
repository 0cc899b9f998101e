//! `tactile policy`: check a policy model against the model contract, run
//! it on one tensor, or write an example model.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Subcommand, ValueEnum};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;
use tactile::perception::{Mode, PipelineConfig, Representation, Tensor};
use tactile::policy::{
    INPUT_NAME, ModelMetadata, OUTPUT_NAME, OnnxOptions, OnnxPolicy, Policy, SfeMlpWeights,
    mlp_model, read_metadata_props, sfe_mlp_model,
};

use tactile_sim::DEMONSTRATION_DAMPING;

use crate::output::print_json;

/// The policy a closed-loop command runs: `choice` is a model file, or
/// `reference` for the reference policy v = F / B (B = 30 N s/m, read off
/// the synthetic sensor model for `grasp`), or nothing for the shipped
/// model ($TACTILE_MODEL, else models/hhd-sfe-pt.onnx). A model's metadata
/// picks its representation and preprocessing; `mode` is the reference
/// policy's. Returns the policy, the pipeline it needs, and its name.
pub(crate) fn load_closed_loop_policy(
    choice: Option<&Path>,
    mode: Mode,
    grasp: &tactile_sim::synthetic::Grasp,
) -> Result<(OnnxPolicy, PipelineConfig, String)> {
    let base = PipelineConfig {
        mode,
        ..PipelineConfig::default()
    };
    let path = match choice {
        Some(p) if p.as_os_str() == "reference" => {
            let model = tactile_sim::reference_policy_model(&base, grasp, DEMONSTRATION_DAMPING)?;
            let policy =
                OnnxPolicy::from_bytes("reference", &model, &base, &OnnxOptions::default())?;
            return Ok((policy, base, "reference".into()));
        }
        Some(p) => p.to_path_buf(),
        None => crate::demo::default_model(),
    };
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let meta = read_metadata_props(&bytes).unwrap_or_default();
    let pipeline = tactile::policy::pipeline_for_model(&meta, base);
    let name = path.display().to_string();
    let policy = OnnxPolicy::from_bytes(&name, &bytes, &pipeline, &OnnxOptions::default())?;
    Ok((policy, pipeline, name))
}

/// Policy models (ONNX): check one against the model contract, run it on a
/// tensor, or write an example.
///
/// The contract (docs/src/model-contract.md): one input `tactile` [N, C, H, W] f32, one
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

/// TAC image size when neither the model nor the command line gives one.
const DEFAULT_TAC: (usize, usize) = (80, 107);

/// Check that a model conforms to the contract and fits a pipeline.
///
/// The pipeline is 320x427 GelSlim images in --mode (default compat)
/// producing --representation (default: the representation the model
/// declares, so an SF model is checked against an SF pipeline; a TAC
/// pipeline takes the model's declared image size). On success prints one
/// JSON object summarising the contract; otherwise fails with one line
/// naming the offending field.
#[derive(clap::Args)]
struct CheckArgs {
    /// The model.
    model: PathBuf,
    /// Perception mode of the pipeline the model must fit.
    #[arg(long, default_value = "compat")]
    mode: Mode,
    /// Representation the pipeline produces (default: the model's own).
    #[arg(long, value_enum)]
    representation: Option<Repr>,
}

/// Run a model on one tensor and print `{"velocity": [vx, vy, vz]}` (m/s,
/// tool frame).
///
/// The model is checked against the contract first, with the
/// representation and preprocessing it declares.
#[derive(clap::Args)]
struct RunArgs {
    /// The model.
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

/// The file's bytes and the contract metadata it declares (empty if it is
/// not an ONNX model: loading it then says so).
fn read_model(path: &Path) -> Result<(Vec<u8>, HashMap<String, String>)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let metadata = read_metadata_props(&bytes).unwrap_or_default();
    Ok((bytes, metadata))
}

fn parse_size(s: &str) -> Option<(usize, usize)> {
    let (h, w) = s.split_once('x')?;
    let (h, w) = (h.trim().parse().ok()?, w.trim().parse().ok()?);
    (h > 0 && w > 0).then_some((h, w))
}

/// The representation `repr` with a TAC size from the model's
/// `tactile.grid` (falling back to [`DEFAULT_TAC`]).
fn representation(repr: Repr, metadata: &HashMap<String, String>) -> Representation {
    match repr {
        Repr::Hhd => Representation::Hhd,
        Repr::Sf => Representation::ShearField,
        Repr::Tac => {
            let (rows, cols) = metadata
                .get("tactile.grid")
                .and_then(|g| parse_size(g))
                .unwrap_or(DEFAULT_TAC);
            Representation::Tactile { rows, cols }
        }
    }
}

/// What the model declares, as a [`Repr`] (HHD when it declares nothing
/// recognisable: the contract check then names the field).
fn declared(metadata: &HashMap<String, String>) -> Repr {
    match metadata.get("tactile.representation").map(String::as_str) {
        Some("sf") => Repr::Sf,
        Some("tac") => Repr::Tac,
        _ => Repr::Hhd,
    }
}

/// Loads the model for a 320x427 pipeline in `mode` producing `repr`;
/// `None` takes what the model declares (compat, or HHD, when it declares
/// nothing usable: the contract check then names the field).
fn load(
    path: &Path,
    mode: Option<Mode>,
    repr: Option<Repr>,
) -> Result<(OnnxPolicy, PipelineConfig)> {
    let (bytes, metadata) = read_model(path)?;
    let mode = mode.unwrap_or_else(|| {
        metadata
            .get("tactile.preprocessing")
            .and_then(|m| m.parse().ok())
            .unwrap_or_default()
    });
    let repr = repr.unwrap_or_else(|| declared(&metadata));
    let config = PipelineConfig {
        mode,
        representation: representation(repr, &metadata),
        ..PipelineConfig::default()
    };
    let name = path.display().to_string();
    let policy = OnnxPolicy::from_bytes(&name, &bytes, &config, &OnnxOptions::default())?;
    Ok((policy, config))
}

fn check(args: &CheckArgs) -> Result<()> {
    let (policy, config) = load(&args.model, Some(args.mode), args.representation)?;
    let contract = policy.contract();
    let [c, h, w] = contract.input_shape;
    let meta = &contract.metadata;
    print_json(&json!({
        "model": args.model.display().to_string(),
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
    let (mut policy, _) = load(&args.model, None, None)?;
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
    let representation = match args.representation {
        Repr::Hhd => Representation::Hhd,
        Repr::Sf => Representation::ShearField,
        Repr::Tac => {
            let (rows, cols) = match &args.tac_size {
                Some(s) => parse_size(s)
                    .with_context(|| format!("--tac-size {s:?} is not HxW (e.g. 80x107)"))?,
                None => DEFAULT_TAC,
            };
            Representation::Tactile { rows, cols }
        }
    };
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
            tactile_sim::reference_policy_model(&config, &grasp, DEMONSTRATION_DAMPING)?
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
