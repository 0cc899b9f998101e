//! `tactile-train`: demonstrations, datasets, training and export.
//!
//! ```text
//! tactile-train all --models models          # what `make train` runs
//! tactile-train demos --out out/train/demos --dataset out/train/demos.safetensors
//! tactile-train dataset REC.mcap... --out lab.safetensors
//! tactile-train contacts --out out/train/contacts.safetensors
//! tactile-train train --dataset D --pretrain P --variant hhd-sfe-pt --out M.onnx
//! tactile-train check models/hhd-sfe-pt.onnx out/train-check/hhd-sfe-pt.onnx
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use tactile::perception::{Mode, PipelineConfig, Representation};
use tactile_training::dataset::{self, BuildOptions, Dataset, Repr, SplitKind};
use tactile_training::demos::{self, DemoConfig, Episode};
use tactile_training::nets::PolicyNet;
use tactile_training::recipe::SHIPPED;
use tactile_training::train::{TrainConfig, TrainReport, Variant};
use tactile_training::{export, pretrain};

#[derive(Parser)]
#[command(
    name = "tactile-train",
    version,
    about = "Demonstrations, datasets, training and ONNX export for libtactile policies"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct Build {
    /// Perception mode of the fields (the model's preprocessing).
    #[arg(long, default_value = "fast")]
    mode: Mode,
    /// Also keep the raw images, resized to ROWSxCOLS (for TAC variants).
    #[arg(long, value_name = "ROWSxCOLS")]
    tac: Option<String>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
}

#[derive(clap::Args, Clone)]
struct Training {
    /// Seed of weights, split, augmentation and batches.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Split by episode (default) or by sample (the paper's; leaks).
    #[arg(long, value_enum, default_value = "episode")]
    split: SplitKind,
    /// Most epochs of behaviour cloning (default 60, every variant).
    #[arg(long)]
    epochs: Option<usize>,
    /// Most epochs of reconstruction pre-training (PT variants; default 60).
    #[arg(long)]
    pretrain_epochs: Option<usize>,
    /// Stop a phase after this many epochs without a better validation
    /// loss (default 10; 0: never early).
    #[arg(long)]
    patience: Option<usize>,
    /// The filter keeps samples at least this × the median speed (default:
    /// the paper's 2; `all`: the shipped recipe's 0, which keeps every
    /// sample, the robot at rest too).
    #[arg(long)]
    filter_factor: Option<f32>,
    /// Train this many members (seeds SEED, SEED+1, ...; one split) and
    /// export the mean of their velocities (default: 1; `all`: the shipped
    /// recipe's 3).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=16))]
    members: Option<u64>,
}

#[derive(Subcommand)]
enum Command {
    /// Everything `make train` does: demonstrations, the dataset, the
    /// pre-training set, the default policy and the linear baseline, by
    /// the shipped recipe unless told otherwise (tactile_training::recipe).
    All {
        /// Where the models and their cards go.
        #[arg(long, default_value = "models")]
        models: PathBuf,
        /// Where the recordings and datasets go.
        #[arg(long, default_value = "out/train")]
        work: PathBuf,
        /// Demonstration episodes (default: the shipped recipe's 124).
        #[arg(long)]
        episodes: Option<usize>,
        /// Pre-training contacts.
        #[arg(long, default_value_t = 2000)]
        contacts: usize,
        /// The demonstrator's force limit per leg, LOW,HIGH in N (default:
        /// the shipped recipe's 1,10).
        #[arg(long, value_name = "LOW,HIGH", value_parser = parse_effort)]
        effort: Option<[f64; 2]>,
        /// The demonstrator's pauses with the hand off: the chance of one
        /// after each leg and its length in s (default: the shipped
        /// recipe's 0.5,2.5).
        #[arg(long, value_name = "CHANCE,SECONDS", value_parser = parse_pauses)]
        pauses: Option<(f64, f64)>,
        #[command(flatten)]
        build: Build,
        #[command(flatten)]
        training: Training,
    },
    /// Records demonstration episodes and builds their dataset.
    Demos {
        /// Folder of the recordings.
        #[arg(long)]
        out: PathBuf,
        /// Where to write the dataset.
        #[arg(long)]
        dataset: PathBuf,
        /// Episodes.
        #[arg(long, default_value_t = 62)]
        episodes: usize,
        /// Seconds per episode.
        #[arg(long, default_value_t = 14.5)]
        seconds: f64,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The demonstrator's force limit per leg, LOW,HIGH in N (default:
        /// the simulated demonstrator's 2,12).
        #[arg(long, value_name = "LOW,HIGH", value_parser = parse_effort)]
        effort: Option<[f64; 2]>,
        /// The demonstrator's pauses with the hand off: the chance of one
        /// after each leg and its length in s (default: 0.25,0.6).
        #[arg(long, value_name = "CHANCE,SECONDS", value_parser = parse_pauses)]
        pauses: Option<(f64, f64)>,
        /// Keep the first K recordings (each is ~300 MB; all 62 are 19 GB).
        #[arg(long, default_value_t = 1)]
        keep: usize,
        #[command(flatten)]
        build: Build,
    },
    /// Builds a dataset from recordings (a lab's, or kept demonstrations).
    Dataset {
        /// MCAP recordings, one episode each.
        #[arg(required = true)]
        recordings: Vec<PathBuf>,
        /// Where to write it.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        build: Build,
    },
    /// Builds the pre-training set of varied contacts.
    Contacts {
        /// Where to write it.
        #[arg(long)]
        out: PathBuf,
        /// Contacts.
        #[arg(long, default_value_t = 2000)]
        samples: usize,
        /// Seed.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        #[command(flatten)]
        build: Build,
    },
    /// Trains one variant (or `linear-sf`) and exports it to ONNX with its
    /// model card beside it (`MODEL.json`).
    Train {
        /// The dataset.
        #[arg(long)]
        dataset: PathBuf,
        /// The pre-training set (PT variants).
        #[arg(long)]
        pretrain: Option<PathBuf>,
        /// `REPR-ENCODER-STRATEGY` (hhd-sfe-pt, sf-resnet-e2e, tac-cnn-pt, ...)
        /// or `linear-sf`.
        #[arg(long)]
        variant: String,
        /// The model file.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        training: Training,
    },
    /// Compares two models' cards: the same validation loss to 1e-4.
    Check {
        /// The reference model (the committed one).
        reference: PathBuf,
        /// The model to check.
        candidate: PathBuf,
    },
}

fn bar(len: usize, what: &str) -> ProgressBar {
    let b = ProgressBar::new(len as u64).with_style(
        ProgressStyle::with_template(
            "{prefix:>28} [{bar:30}] {pos}/{len} {msg} ({elapsed}, {eta} left)",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    b.set_prefix(what.to_string());
    b
}

/// `A,B`: two numbers separated by a comma (`example` says which).
fn two_numbers(s: &str, example: &str) -> std::result::Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or(format!("want {example}"))?;
    let n = |v: &str| v.trim().parse::<f64>().map_err(|e| format!("{v:?}: {e}"));
    Ok((n(a)?, n(b)?))
}

/// `LOW,HIGH` in newtons.
fn parse_effort(s: &str) -> std::result::Result<[f64; 2], String> {
    two_numbers(s, "LOW,HIGH in N, e.g. 2,20").map(|(lo, hi)| [lo, hi])
}

/// `CHANCE,SECONDS`.
fn parse_pauses(s: &str) -> std::result::Result<(f64, f64), String> {
    two_numbers(s, "CHANCE,SECONDS, e.g. 0.5,2.5")
}

fn workers(build: &Build) -> usize {
    build
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1)
}

fn options(build: &Build) -> Result<BuildOptions> {
    let tac = match &build.tac {
        None => None,
        Some(s) => {
            let (r, c) = s.split_once('x').context("--tac wants ROWSxCOLS")?;
            Some((
                r.parse().context("--tac rows")?,
                c.parse().context("--tac cols")?,
            ))
        }
    };
    Ok(BuildOptions {
        mode: build.mode,
        tac,
        ..BuildOptions::default()
    })
}

/// Records the episodes, turns each into samples as soon as it is written
/// and deletes all but the first `keep` recordings.
fn run_demos(
    config: &DemoConfig,
    dir: &Path,
    opts: &BuildOptions,
    keep: usize,
    jobs: usize,
) -> Result<(Dataset, Vec<Episode>)> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let b = bar(config.episodes, "demonstrations");
    let parts = dataset::parallel_map(
        config.episodes,
        jobs,
        |k| {
            let episode = demos::record_episode(config, k, dir)?;
            let recording = tactile::record::Recording::open(&episode.path)?;
            let d = dataset::from_recording(&recording, k as u32, opts)?;
            drop(recording);
            if k >= keep {
                std::fs::remove_file(&episode.path)
                    .map_err(tactile_training::Error::io(&episode.path))?;
            }
            Ok((d, episode))
        },
        || b.inc(1),
    )?;
    b.finish();
    let (parts, episodes): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
    let d = dataset::concat(opts, parts);
    std::fs::write(
        dir.join("episodes.json"),
        serde_json::to_vec_pretty(&episodes)?,
    )?;
    Ok((d, episodes))
}

fn contacts(samples: usize, seed: u64, opts: &BuildOptions, jobs: usize) -> Result<Dataset> {
    let b = bar(pretrain::jobs(samples), "pre-training contacts");
    let d = pretrain::contact_set(samples, seed, opts, jobs, || b.inc(1))?;
    b.finish();
    Ok(d)
}

/// One budget for every variant (issue 17: ResNet variants used to get
/// 15/5 epochs against 60/60): the same most epochs and the same stopping
/// rule, overridden only by the command line, for all alike.
fn train_config(t: &Training) -> TrainConfig {
    let mut c = TrainConfig {
        seed: t.seed,
        split: t.split,
        ..TrainConfig::default()
    };
    if let Some(e) = t.epochs {
        c.epochs = e;
    }
    if let Some(e) = t.pretrain_epochs {
        c.pretrain_epochs = e;
    }
    if let Some(p) = t.patience {
        c.patience = p;
    }
    if let Some(f) = t.filter_factor {
        c.filter_factor = f;
    }
    c
}

fn pipeline_of(repr: Repr, mode: Mode, tac: (usize, usize)) -> PipelineConfig {
    PipelineConfig {
        mode,
        representation: match repr {
            Repr::Hhd => Representation::Hhd,
            Repr::Sf => Representation::ShearField,
            Repr::Tac => Representation::Tactile {
                rows: tac.0,
                cols: tac.1,
            },
        },
        ..PipelineConfig::default()
    }
}

/// Trains `members` nets (one: the variant alone), writes their mean to
/// `out` and the card to `out.json`, prints a summary.
#[allow(clippy::too_many_arguments)]
fn train_and_write(
    d: &Dataset,
    pre: Option<&Dataset>,
    name: &str,
    cfg: &TrainConfig,
    members: u64,
    out: &Path,
    data_card: serde_json::Value,
    started: Instant,
) -> Result<()> {
    let mut nets = Vec::new();
    let mut reports: Vec<TrainReport> = Vec::new();
    for k in 0..members {
        // Member k: its own weights, noise and batches, the shared split.
        let member_cfg = TrainConfig {
            seed: cfg.seed + k,
            split_seed: Some(cfg.split_seed()),
            ..*cfg
        };
        let (net, report) = if name == "linear-sf" {
            tactile_training::train::train_linear_sf(d, &member_cfg, 1e-3)?
        } else {
            let variant: Variant = name.parse()?;
            let b = bar(cfg.epochs, name);
            let r = tactile_training::train::train(d, pre, variant, &member_cfg, &b)?;
            b.finish();
            r
        };
        nets.push(net);
        reports.push(report);
    }
    let first = &reports[0];
    let (training, [_, val, test]) = if members == 1 {
        (
            serde_json::to_value(first)?,
            [first.train, first.val, first.test],
        )
    } else {
        let [train, val, test] = tactile_training::train::evaluate_mean(d, &nets, cfg)?;
        let t = json!({
            "variant": first.variant,
            "ensemble": {"members": members, "output": "the mean of the members' velocities",
                         "why": "the members' errors are partly independent, so their mean's validation and test loss are lower than each one's (docs/src/training.md)"},
            "config": cfg,
            "samples": first.samples,
            "kept": first.kept,
            "speed_threshold_m_s": first.speed_threshold_m_s,
            "split_sizes": first.split_sizes,
            "train": train,
            "val": val,
            "test": test,
            "members": reports,
        });
        (t, [train, val, test])
    };
    let pipeline = pipeline_of(nets[0].repr, d.mode, d.tac_size);
    let card = json!({
        "name": name,
        "architecture": architecture(name, &nets[0]),
        "data": data_card,
        "training": training,
        "seed": cfg.seed,
        "time_s": started.elapsed().as_secs_f64(),
        "machine": {
            "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
            "os": std::env::consts::OS,
            "arch": std::env::consts::ARCH,
        },
        "tool": format!("tactile-train {}", env!("CARGO_PKG_VERSION")),
    });
    let bytes = export::export(&nets, &pipeline, &card)?;
    if let Some(dir) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(out, &bytes).with_context(|| format!("cannot write {}", out.display()))?;
    let card_path = out.with_extension("json");
    std::fs::write(&card_path, serde_json::to_vec_pretty(&card)?)?;
    let members_note = if members == 1 {
        String::new()
    } else {
        format!(" (mean of {members} members)")
    };
    println!(
        "{name}{members_note}: {} samples, kept {} (≥ {:.3} m/s), split {:?}; val loss {:.5} (RMSE {:.4} m/s, cos {:.3}), test loss {:.5} (RMSE {:.4} m/s, cos {:.3}) → {}",
        first.samples,
        first.kept,
        first.speed_threshold_m_s,
        first.split_sizes,
        val.loss,
        val.rmse_m_s,
        val.cosine,
        test.loss,
        test.rmse_m_s,
        test.cosine,
        out.display()
    );
    Ok(())
}

fn architecture(name: &str, net: &PolicyNet) -> serde_json::Value {
    use tactile_training::nets::*;
    let encoder = match &net.encoder {
        None => json!(null),
        Some(Encoder::Sfe(_)) => {
            json!({"kind": "sfe", "per_channel": [net.shape[1] * net.shape[2], SFE_HIDDEN, SFE_WIDTH], "shared_across_channels": true, "embedding": net.shape[0] * SFE_WIDTH})
        }
        Some(Encoder::Cnn(_)) => {
            json!({"kind": "cnn", "convs": ["5x5/2 16", "3x3/2 32", "3x3/2 32"], "embedding": CNN_WIDTH})
        }
        Some(Encoder::ResNet(_)) => {
            json!({"kind": "resnet18", "embedding": RESNET_WIDTH, "batch_norm": "folded into the convolutions on export"})
        }
    };
    let head = match &net.head {
        Head::Mlp(_) => {
            json!({"kind": "mlp", "layers": [MLP_HIDDEN[0], MLP_HIDDEN[1], 3], "activation": "relu", "loss": "L2"})
        }
        Head::Linear(_) => json!({"kind": "linear", "fit": "ridge regression, closed form"}),
    };
    json!({"variant": name, "input": net.shape, "encoder": encoder, "head": head,
           "normalisation": "input divided by per-channel RMS, output multiplied by per-axis RMS, inside the graph"})
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::All {
            models,
            work,
            episodes,
            contacts: n_contacts,
            effort,
            pauses,
            build,
            training,
        } => {
            let started = Instant::now();
            let opts = options(&build)?;
            let jobs = workers(&build);
            let config = DemoConfig {
                episodes: episodes.unwrap_or(SHIPPED.episodes),
                seed: training.seed,
                effort_n: Some(effort.unwrap_or(SHIPPED.effort_n)),
                pauses: Some(pauses.unwrap_or(SHIPPED.pauses)),
                ..DemoConfig::default()
            };
            let (d, eps) = run_demos(&config, &work.join("demos"), &opts, 1, jobs)?;
            d.save(&work.join("demos.safetensors"))?;
            let pre = contacts(n_contacts, training.seed ^ 0x7e5, &opts, jobs)?;
            pre.save(&work.join("contacts.safetensors"))?;
            println!(
                "data: {} episodes, {} pairs, {} pre-training contacts in {:.0} s",
                eps.len(),
                d.len(),
                pre.len(),
                started.elapsed().as_secs_f64()
            );
            let data_card = json!({
                "demonstrations": {"robot": format!("lbr_med_viscous (simulated, f = -B v, B = {} N s/m)", tactile_sim::DEMONSTRATION_DAMPING), "config": config,
                                    "episodes": eps.len(), "pairs": d.len(), "objects": "one random object per episode (mass, patch size and offset, friction)"},
                "pretraining": {"contacts": pre.len(), "what": "random shear, pressing and torsion on random objects, gels and lighting"},
                "preprocessing": d.mode.name(),
            });
            let cfg = TrainConfig {
                filter_factor: training.filter_factor.unwrap_or(SHIPPED.filter_factor),
                ..train_config(&training)
            };
            train_and_write(
                &d,
                Some(&pre),
                "hhd-sfe-pt",
                &cfg,
                training.members.unwrap_or(SHIPPED.members),
                &models.join("hhd-sfe-pt.onnx"),
                data_card.clone(),
                started,
            )?;
            train_and_write(
                &d,
                None,
                "linear-sf",
                &cfg,
                1,
                &models.join("linear-sf.onnx"),
                data_card,
                started,
            )?;
            println!("make train: {:.0} s", started.elapsed().as_secs_f64());
        }
        Command::Demos {
            out,
            dataset: path,
            episodes,
            seconds,
            seed,
            effort,
            pauses,
            keep,
            build,
        } => {
            let opts = options(&build)?;
            let config = DemoConfig {
                episodes,
                seconds,
                seed,
                effort_n: effort,
                pauses,
                ..DemoConfig::default()
            };
            let (d, _) = run_demos(&config, &out, &opts, keep, workers(&build))?;
            d.save(&path)?;
            println!(
                "{} pairs from {} episodes → {}",
                d.len(),
                episodes,
                path.display()
            );
        }
        Command::Dataset {
            recordings,
            out,
            build,
        } => {
            let opts = options(&build)?;
            let b = bar(recordings.len(), "recordings");
            let d = dataset::from_recordings(&recordings, &opts, workers(&build), || b.inc(1))?;
            b.finish();
            d.save(&out)?;
            println!(
                "{} pairs from {} recordings → {}",
                d.len(),
                recordings.len(),
                out.display()
            );
        }
        Command::Contacts {
            out,
            samples,
            seed,
            build,
        } => {
            let d = contacts(samples, seed, &options(&build)?, workers(&build))?;
            d.save(&out)?;
            println!("{} contacts → {}", d.len(), out.display());
        }
        Command::Train {
            dataset: path,
            pretrain: pre,
            variant,
            out,
            training,
        } => {
            let started = Instant::now();
            let d = Dataset::load(&path)?;
            let pre = pre.map(|p| Dataset::load(&p)).transpose()?;
            if variant != "linear-sf" {
                // Refuse an unknown name before loading the data.
                variant.parse::<Variant>()?;
            }
            let cfg = train_config(&training);
            let data_card = json!({"dataset": path, "pairs": d.len(), "episodes": d.episodes(), "preprocessing": d.mode.name()});
            train_and_write(
                &d,
                pre.as_ref(),
                &variant,
                &cfg,
                training.members.unwrap_or(1),
                &out,
                data_card,
                started,
            )?;
        }
        Command::Check {
            reference,
            candidate,
        } => {
            let card = |p: &Path| -> Result<serde_json::Value> {
                let bytes =
                    std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))?;
                let meta = tactile::policy::read_metadata_props(&bytes)?;
                let card = meta.get("tactile.model_card").context("no model card")?;
                Ok(serde_json::from_str(card)?)
            };
            let (a, b) = (card(&reference)?, card(&candidate)?);
            let val = |c: &serde_json::Value| c["training"]["val"]["loss"].as_f64();
            let (Some(va), Some(vb)) = (val(&a), val(&b)) else {
                bail!("a card has no training.val.loss");
            };
            println!(
                "validation loss: reference {va:.6}, candidate {vb:.6}, difference {:.2e}",
                (va - vb).abs()
            );
            if (va - vb).abs() > 1e-4 {
                bail!("validation losses differ by more than 1e-4");
            }
        }
    }
    Ok(())
}
