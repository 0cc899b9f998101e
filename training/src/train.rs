//! Training (paper §3.D, §4.A, §4.C): the filter, the augmentation and the
//! split; pre-training an encoder on reconstruction and freezing it (PT),
//! or training it with the MLP (E2E); behaviour cloning with an L2 loss;
//! and the linear map from the raw shear field (a baseline).

use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use crate::dataset::{Dataset, Repr, SplitKind, keep_moving, split};
use crate::error::{Error, Result};
use crate::nets::{
    Decoder, Dense, Encoder, EncoderKind, Head, Mlp, Normalisation, Params, PolicyNet, l2_loss,
};

/// One of the paper's twelve variants, `REPR-ENCODER-STRATEGY`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct Variant {
    /// Representation.
    pub repr: Repr,
    /// Encoder.
    pub encoder: EncoderKind,
    /// Pre-trained and frozen (PT) or trained end to end (E2E).
    pub pretrained: bool,
}

impl Variant {
    /// All twelve: TAC with CNN or ResNet, SF and HHD with SFE or ResNet,
    /// each PT and E2E.
    pub fn all() -> Vec<Variant> {
        let mut v = Vec::new();
        for repr in [Repr::Tac, Repr::Sf, Repr::Hhd] {
            let small = if repr == Repr::Tac {
                EncoderKind::Cnn
            } else {
                EncoderKind::Sfe
            };
            for encoder in [EncoderKind::Resnet, small] {
                for pretrained in [false, true] {
                    v.push(Variant {
                        repr,
                        encoder,
                        pretrained,
                    });
                }
            }
        }
        v
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let e = match self.encoder {
            EncoderKind::Sfe => "sfe",
            EncoderKind::Cnn => "cnn",
            EncoderKind::Resnet => "resnet",
        };
        write!(
            f,
            "{}-{e}-{}",
            self.repr.name(),
            if self.pretrained { "pt" } else { "e2e" }
        )
    }
}

impl FromStr for Variant {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let all = Variant::all();
        all.iter()
            .copied()
            .find(|v| v.to_string() == s.to_ascii_lowercase())
            .ok_or_else(|| {
                let names: Vec<String> = all.iter().map(Variant::to_string).collect();
                Error::invalid("variant", format!("{s:?} (one of {})", names.join(", ")))
            })
    }
}

/// How to train.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrainConfig {
    /// Seed of weights, split, augmentation and batches.
    pub seed: u64,
    /// Seed of the split alone, when it is not `seed`: the members of an
    /// ensemble differ in weights, noise and batches but share one split,
    /// so their mean can be judged on validation and test episodes none
    /// of them saw.
    pub split_seed: Option<u64>,
    /// How train, validation and test are split.
    pub split: SplitKind,
    /// The filter keeps speeds ≥ this × the median (the paper: 2).
    pub filter_factor: f32,
    /// Noisy copies per kept sample (the paper's ~4× expansion: 3).
    pub augment_copies: usize,
    /// Noise of the copies, normalised units (the paper: 0.1).
    pub noise_sigma: f32,
    /// Most epochs of reconstruction pre-training.
    pub pretrain_epochs: usize,
    /// Most epochs of behaviour cloning.
    pub epochs: usize,
    /// Early stopping, the same rule for every variant and both phases:
    /// a phase ends once its validation loss has not improved for this
    /// many epochs (0: never stop early), and the best epoch's weights are
    /// kept. 10 of 60: the shipped policy's best epoch was 12, and a
    /// ResNet epoch costs minutes on two cores (docs/study).
    pub patience: usize,
    /// Batch size.
    pub batch: usize,
    /// AdamW learning rate.
    pub lr: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 1,
            split_seed: None,
            split: SplitKind::Episode,
            filter_factor: 2.0,
            augment_copies: 3,
            noise_sigma: 0.1,
            pretrain_epochs: 60,
            epochs: 60,
            patience: 10,
            batch: 128,
            lr: 1e-3,
            weight_decay: 1e-4,
        }
    }
}

impl TrainConfig {
    /// The seed the split uses.
    pub fn split_seed(&self) -> u64 {
        self.split_seed.unwrap_or(self.seed)
    }
}

/// Losses of one part: mean squared error of the normalised velocity
/// (summed over axes), RMS error in m/s, mean cosine to the label.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Losses {
    /// Samples.
    pub samples: usize,
    /// L2 loss, normalised units.
    pub loss: f64,
    /// RMS velocity error over axes, m/s.
    pub rmse_m_s: f64,
    /// Mean cosine similarity to the label.
    pub cosine: f64,
}

/// What training did, for the model card.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainReport {
    /// The variant (or `linear-sf`).
    pub variant: String,
    /// The configuration.
    pub config: TrainConfig,
    /// Samples in the dataset.
    pub samples: usize,
    /// Samples the filter kept, and the speed threshold, m/s.
    pub kept: usize,
    /// The filter's threshold, m/s.
    pub speed_threshold_m_s: f64,
    /// Samples (with copies) in train, validation, test.
    pub split_sizes: [usize; 3],
    /// Reconstruction loss of pre-training on its held-out tenth (PT only).
    pub pretrain_val_loss: Option<f64>,
    /// The trained net's velocity at a zero field, removed from its output
    /// bias (see [`PolicyNet::remove_rest_bias`]), m/s.
    pub rest_bias_removed_m_s: [f32; 3],
    /// Best epoch (by validation loss).
    pub best_epoch: usize,
    /// Epochs of behaviour cloning run before the stopping rule ended it.
    pub epochs_run: usize,
    /// Epochs of pre-training run (PT only).
    pub pretrain_epochs_run: Option<usize>,
    /// Mean wall time of one behaviour-cloning epoch (with its validation), s.
    pub epoch_seconds: f64,
    /// Mean wall time of one pre-training epoch (PT only), s.
    pub pretrain_epoch_seconds: Option<f64>,
    /// Training part at the best epoch.
    pub train: Losses,
    /// Validation part at the best epoch.
    pub val: Losses,
    /// Test part.
    pub test: Losses,
    /// Scaling in the graph.
    pub normalisation: Normalisation,
    /// Seconds of pre-training and training.
    pub seconds: f64,
}

/// A part of the data as tensors: normalised inputs and labels.
struct Part {
    x: Tensor,
    y: Tensor,
    n: usize,
}

fn gather(
    d: &Dataset,
    repr: Repr,
    picks: &[Pick],
    norm: &Normalisation,
    sigma: f32,
    seed: u64,
) -> Result<Part> {
    let shape = d.shape(repr);
    let [c, h, w] = shape;
    let per = h * w;
    let mut x = Vec::with_capacity(picks.len() * c * per);
    let mut y = Vec::with_capacity(picks.len() * 3);
    let mut one = Vec::with_capacity(c * per);
    for &(i, copy) in picks {
        one.clear();
        d.sample(repr, i, &mut one);
        let mut rng =
            (copy > 0).then(|| ChaCha8Rng::seed_from_u64(seed ^ ((i as u64) << 8) ^ copy as u64));
        for (k, v) in one.iter().enumerate() {
            let mut z = v / norm.input_scale[k / per];
            if let Some(r) = rng.as_mut() {
                let e: f32 = StandardNormal.sample(r);
                z += sigma * e;
            }
            x.push(z);
        }
        for a in 0..3 {
            y.push(d.velocity[i * 3 + a] / norm.output_scale[a]);
        }
    }
    let n = picks.len();
    Ok(Part {
        x: Tensor::from_vec(x, (n, c, h, w), &Device::Cpu)?,
        y: Tensor::from_vec(y, (n, 3), &Device::Cpu)?,
        n,
    })
}

/// Per-channel RMS of the inputs and per-axis RMS of the labels over `items`.
fn normalisation(d: &Dataset, repr: Repr, items: &[usize]) -> Normalisation {
    let [c, h, w] = d.shape(repr);
    let per = h * w;
    let mut sq = vec![0.0f64; c];
    let mut vs = [0.0f64; 3];
    let mut one = Vec::with_capacity(c * per);
    for &i in items {
        one.clear();
        d.sample(repr, i, &mut one);
        for (k, v) in one.iter().enumerate() {
            sq[k / per] += (*v as f64).powi(2);
        }
        for (a, s) in vs.iter_mut().enumerate() {
            *s += (d.velocity[i * 3 + a] as f64).powi(2);
        }
    }
    let n = items.len().max(1) as f64;
    Normalisation {
        input_scale: sq
            .iter()
            .map(|s| ((s / (n * per as f64)).sqrt() as f32).max(1e-6))
            .collect(),
        output_scale: vs.map(|s| ((s / n).sqrt() as f32).max(1e-6)),
    }
}

/// The filter, the split and the augmentation: `(sample, copy)` picks of
/// each part. Copy 0 is the sample itself.
/// A sample and which copy of it (0: the sample itself).
type Pick = (usize, usize);

/// What the filter kept and the parts' picks.
struct Prepared {
    kept: Vec<usize>,
    parts: [Vec<Pick>; 3],
    threshold: f64,
}

fn prepare(d: &Dataset, cfg: &TrainConfig) -> Result<Prepared> {
    let kept = keep_moving(d, cfg.filter_factor);
    if kept.len() < 10 {
        return Err(Error::invalid(
            "dataset",
            format!(
                "{} samples left after the filter (need at least 10)",
                kept.len()
            ),
        ));
    }
    let threshold = kept
        .iter()
        .map(|&i| d.speed(i))
        .fold(f32::INFINITY, f32::min) as f64;
    let copies = |v: &[usize]| -> Vec<(usize, usize)> {
        v.iter()
            .flat_map(|&i| (0..=cfg.augment_copies).map(move |c| (i, c)))
            .collect()
    };
    let parts = match cfg.split {
        SplitKind::Episode => {
            // Augment the training side only: validation and test stay real.
            let s = split(d, &kept, SplitKind::Episode, cfg.split_seed());
            [
                copies(&s.train),
                s.val.iter().map(|&i| (i, 0)).collect(),
                s.test.iter().map(|&i| (i, 0)).collect(),
            ]
        }
        SplitKind::Sample => {
            // The paper's order: augment, then split the samples at random.
            let mut all = copies(&kept);
            let mut rng = ChaCha8Rng::seed_from_u64(cfg.split_seed() ^ 0x5b117);
            all.shuffle(&mut rng);
            let n_train = all.len() * 8 / 10;
            let n_val = all.len() / 10;
            let test = all.split_off(n_train + n_val);
            let val = all.split_off(n_train);
            [all, val, test]
        }
    };
    Ok(Prepared {
        kept,
        parts,
        threshold,
    })
}

/// The filter, split and augmentation of `d` for `repr`, normalised by the
/// training originals: the kept samples, the threshold, the scaling and the
/// three parts.
fn parts(
    d: &Dataset,
    repr: Repr,
    cfg: &TrainConfig,
) -> Result<(Prepared, Normalisation, [Part; 3])> {
    let prepared = prepare(d, cfg)?;
    let originals: Vec<usize> = prepared.parts[0]
        .iter()
        .filter(|p| p.1 == 0)
        .map(|p| p.0)
        .collect();
    let norm = normalisation(d, repr, &originals);
    let [a, b, c] = prepared
        .parts
        .each_ref()
        .map(|p| gather(d, repr, p, &norm, cfg.noise_sigma, cfg.seed));
    Ok((prepared, norm, [a?, b?, c?]))
}

/// What [`fit`] minimises: the loss of a batch (by sample indices) and the
/// validation loss.
struct Objective<'a> {
    batch_loss: &'a dyn Fn(&Tensor) -> Result<Tensor>,
    validation: &'a dyn Fn() -> Result<f64>,
}

/// What [`fit`] did: the best epoch and its validation loss, the epochs
/// run and their mean wall time.
struct Fitted {
    best_epoch: usize,
    best_val: f64,
    epochs_run: usize,
    epoch_seconds: f64,
}

/// Runs at most `epochs` of minibatch AdamW on `loss_of(batch_indices)`
/// over `n` samples; after each epoch `evaluate` gives the validation loss,
/// training stops after `cfg.patience` epochs without improvement, and the
/// variables at the best epoch are restored.
fn fit(
    vars: &[Var],
    n: usize,
    cfg: &TrainConfig,
    (epochs, seed): (usize, u64),
    objective: Objective<'_>,
    bar: &ProgressBar,
) -> Result<Fitted> {
    let started = Instant::now();
    let Objective {
        batch_loss: loss_of,
        validation: evaluate,
    } = objective;
    let mut opt = AdamW::new(
        vars.to_vec(),
        ParamsAdamW {
            lr: cfg.lr,
            weight_decay: cfg.weight_decay,
            ..ParamsAdamW::default()
        },
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut order: Vec<u32> = (0..n as u32).collect();
    let mut best = (0usize, f64::INFINITY);
    let mut snapshot: Vec<Tensor> = vars
        .iter()
        .map(|v| v.as_tensor().copy())
        .collect::<candle_core::Result<_>>()?;
    let mut epochs_run = 0;
    for epoch in 0..epochs {
        epochs_run = epoch + 1;
        order.shuffle(&mut rng);
        for chunk in order.chunks(cfg.batch.max(1)) {
            let idx = Tensor::from_slice(chunk, chunk.len(), &Device::Cpu)?;
            let loss = loss_of(&idx)?;
            opt.backward_step(&loss)?;
        }
        let val = evaluate()?;
        if !val.is_finite() {
            return Err(Error::invalid(
                "training",
                format!("validation loss {val} at epoch {epoch}"),
            ));
        }
        if val < best.1 {
            best = (epoch, val);
            snapshot = vars
                .iter()
                .map(|v| v.as_tensor().copy())
                .collect::<candle_core::Result<_>>()?;
        }
        let line = format!("val {val:.4} (best {:.4} @ {})", best.1, best.0);
        if bar.is_hidden() && std::env::var_os("TACTILE_TRAIN_LOG").is_some() {
            eprintln!("{} epoch {}/{epochs}: {line}", bar.prefix(), epoch + 1);
        }
        bar.set_message(line);
        bar.inc(1);
        if cfg.patience > 0 && epoch - best.0 >= cfg.patience {
            break;
        }
    }
    for (v, s) in vars.iter().zip(&snapshot) {
        v.set(s)?;
    }
    Ok(Fitted {
        best_epoch: best.0,
        best_val: best.1,
        epochs_run,
        epoch_seconds: started.elapsed().as_secs_f64() / epochs_run.max(1) as f64,
    })
}

fn losses(pred: &Tensor, y: &Tensor, norm: &Normalisation) -> Result<Losses> {
    let n = y.dim(0)?;
    let loss = l2_loss(pred, y)?.to_scalar::<f32>()? as f64;
    let scale = Tensor::from_slice(&norm.output_scale, (1, 3), &Device::Cpu)?;
    let p = pred.broadcast_mul(&scale)?.to_vec2::<f32>()?;
    let t = y.broadcast_mul(&scale)?.to_vec2::<f32>()?;
    let (mut se, mut cos) = (0.0f64, 0.0f64);
    for (a, b) in p.iter().zip(&t) {
        let dot: f64 = a
            .iter()
            .zip(b)
            .map(|(x, y)| (*x as f64) * (*y as f64))
            .sum();
        let na: f64 = a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
        let nb: f64 = b.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
        se += a
            .iter()
            .zip(b)
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum::<f64>();
        cos += dot / (na * nb).max(1e-12);
    }
    Ok(Losses {
        samples: n,
        loss,
        rmse_m_s: (se / (3 * n.max(1)) as f64).sqrt(),
        cosine: cos / n.max(1) as f64,
    })
}

/// Forward in batches (evaluation mode).
fn predict_all(f: &dyn Fn(&Tensor) -> Result<Tensor>, x: &Tensor, batch: usize) -> Result<Tensor> {
    let n = x.dim(0)?;
    let mut outs = Vec::new();
    let mut start = 0;
    while start < n {
        let len = batch.min(n - start);
        outs.push(f(&x.narrow(0, start, len)?)?.detach());
        start += len;
    }
    Ok(Tensor::cat(&outs, 0)?)
}

/// Trains `variant` on `d` (and, for PT, pre-trains its encoder on `pre`).
pub fn train(
    d: &Dataset,
    pre: Option<&Dataset>,
    variant: Variant,
    cfg: &TrainConfig,
    bar: &ProgressBar,
) -> Result<(PolicyNet, TrainReport)> {
    let started = Instant::now();
    let repr = variant.repr;
    if !d.has(repr) {
        return Err(Error::invalid(
            "dataset",
            format!("was built without {}", repr.name()),
        ));
    }
    let shape = d.shape(repr);
    let (
        Prepared {
            kept, threshold, ..
        },
        norm,
        [train_p, val_p, test_p],
    ) = parts(d, repr, cfg)?;
    if val_p.n == 0 || test_p.n == 0 {
        return Err(Error::invalid(
            "split",
            "validation or test is empty (too few episodes)",
        ));
    }

    let mut params = Params::new(cfg.seed);
    let encoder = Encoder::new(&mut params, variant.encoder, shape)?;
    let encoder_vars = std::mem::take(&mut params.vars);
    let mut pretrain_val_loss = None;
    let mut pretrain_fit = None;
    let eval_batch = 512;

    if variant.pretrained {
        let pre = pre.ok_or_else(|| {
            Error::invalid("pre-training", "a PT variant needs the pre-training set")
        })?;
        if !pre.has(repr) {
            return Err(Error::invalid(
                "pre-training set",
                format!("was built without {}", repr.name()),
            ));
        }
        let decoder = Decoder::new(&mut params, &encoder, shape)?;
        let decoder_vars = std::mem::take(&mut params.vars);
        let n_pre = pre.len();
        let n_val = (n_pre / 10).max(1);
        let picks: Vec<(usize, usize)> = (0..n_pre).map(|i| (i, 0)).collect();
        let pre_val = gather(pre, repr, &picks[..n_val], &norm, 0.0, cfg.seed)?;
        let pre_train = gather(pre, repr, &picks[n_val..], &norm, 0.0, cfg.seed)?;
        let vars: Vec<Var> = encoder_vars.iter().chain(&decoder_vars).cloned().collect();
        bar.set_length((cfg.pretrain_epochs + cfg.epochs) as u64);
        bar.set_prefix(format!("{variant}: pre-training"));
        let fitted = fit(
            &vars,
            pre_train.n,
            cfg,
            (cfg.pretrain_epochs, cfg.seed ^ 0x97e),
            Objective {
                batch_loss: &|idx| decoder.loss(&encoder, &pre_train.x.index_select(idx, 0)?, true),
                validation: &|| {
                    Ok(decoder
                        .loss(&encoder, &pre_val.x, false)?
                        .to_scalar::<f32>()? as f64)
                },
            },
            bar,
        )?;
        pretrain_val_loss = Some(fitted.best_val);
        pretrain_fit = Some((fitted.epochs_run, fitted.epoch_seconds));
    } else {
        bar.set_length(cfg.epochs as u64);
    }

    let mlp = Mlp::new(&mut params, encoder.width(shape[0]))?;
    let mlp_vars = std::mem::take(&mut params.vars);
    bar.set_prefix(format!("{variant}: behaviour cloning"));
    let fitted = if variant.pretrained {
        // Frozen encoder: embed once (detached from the encoder's weights,
        // or every step would back-propagate through the whole set), train
        // the MLP on the embeddings.
        let embed = |p: &Part| {
            predict_all(
                &|x| Ok(encoder.forward(x, false)?.detach()),
                &p.x,
                eval_batch,
            )
        };
        let (zt, zv) = (embed(&train_p)?, embed(&val_p)?);
        fit(
            &mlp_vars,
            train_p.n,
            cfg,
            (cfg.epochs, cfg.seed ^ 0xbc),
            Objective {
                batch_loss: &|idx| {
                    l2_loss(
                        &mlp.forward(&zt.index_select(idx, 0)?)?,
                        &train_p.y.index_select(idx, 0)?,
                    )
                },
                validation: &|| {
                    Ok(l2_loss(&mlp.forward(&zv)?, &val_p.y)?.to_scalar::<f32>()? as f64)
                },
            },
            bar,
        )?
    } else {
        let vars: Vec<Var> = encoder_vars.iter().chain(&mlp_vars).cloned().collect();
        let forward = |x: &Tensor, train: bool| -> Result<Tensor> {
            mlp.forward(&encoder.forward(x, train)?)
        };
        fit(
            &vars,
            train_p.n,
            cfg,
            (cfg.epochs, cfg.seed ^ 0xbc),
            Objective {
                batch_loss: &|idx| {
                    l2_loss(
                        &forward(&train_p.x.index_select(idx, 0)?, true)?,
                        &train_p.y.index_select(idx, 0)?,
                    )
                },
                validation: &|| {
                    let p = predict_all(&|x| forward(x, false), &val_p.x, eval_batch)?;
                    Ok(l2_loss(&p, &val_p.y)?.to_scalar::<f32>()? as f64)
                },
            },
            bar,
        )?
    };
    let net = PolicyNet {
        repr,
        shape,
        norm: norm.clone(),
        encoder: Some(encoder),
        head: Head::Mlp(mlp),
    };
    let rest_bias_removed_m_s = net.remove_rest_bias()?;
    let eval = |p: &Part| -> Result<Losses> {
        let pred = predict_all(&|x| net.forward(x, false), &p.x, eval_batch)?;
        losses(&pred, &p.y, &norm)
    };
    let report = TrainReport {
        variant: variant.to_string(),
        config: *cfg,
        samples: d.len(),
        kept: kept.len(),
        speed_threshold_m_s: threshold,
        split_sizes: [train_p.n, val_p.n, test_p.n],
        pretrain_val_loss,
        rest_bias_removed_m_s,
        best_epoch: fitted.best_epoch,
        epochs_run: fitted.epochs_run,
        pretrain_epochs_run: pretrain_fit.map(|f| f.0),
        epoch_seconds: fitted.epoch_seconds,
        pretrain_epoch_seconds: pretrain_fit.map(|f| f.1),
        train: eval(&train_p)?,
        val: eval(&val_p)?,
        test: eval(&test_p)?,
        normalisation: norm.clone(),
        seconds: started.elapsed().as_secs_f64(),
    };
    Ok((net, report))
}

/// Losses of the mean of `nets` (an ensemble's members, trained by
/// [`train`] with `cfg`'s split) on train, validation and test: what the
/// exported mean computes.
pub fn evaluate_mean(d: &Dataset, nets: &[PolicyNet], cfg: &TrainConfig) -> Result<[Losses; 3]> {
    let first = nets
        .first()
        .ok_or_else(|| Error::invalid("ensemble", "has no members"))?;
    let (_, norm, parts) = parts(d, first.repr, cfg)?;
    if let Some(other) = nets.iter().find(|n| n.repr != first.repr || n.norm != norm) {
        return Err(Error::invalid(
            "ensemble",
            format!(
                "members differ in representation or scaling ({} against {}): they must share one split",
                other.repr.name(),
                first.repr.name()
            ),
        ));
    }
    let k = nets.len() as f64;
    let mean = |p: &Part| -> Result<Losses> {
        let predict = |net: &PolicyNet| predict_all(&|x| net.forward(x, false), &p.x, 512);
        let mut sum = predict(first)?;
        for net in &nets[1..] {
            sum = (sum + predict(net)?)?;
        }
        let pred = (sum / k)?;
        losses(&pred, &p.y, &norm)
    };
    let [a, b, c] = &parts;
    Ok([mean(a)?, mean(b)?, mean(c)?])
}

/// The linear baseline: velocity as a linear map of the raw shear field,
/// fitted by ridge regression (closed form, λ = `ridge` in normalised
/// units) on the same filtered, augmented, split data.
pub fn train_linear_sf(
    d: &Dataset,
    cfg: &TrainConfig,
    ridge: f64,
) -> Result<(PolicyNet, TrainReport)> {
    let started = Instant::now();
    let repr = Repr::Sf;
    let shape = d.shape(repr);
    let (
        Prepared {
            kept, threshold, ..
        },
        norm,
        [tr, va, te],
    ) = parts(d, repr, cfg)?;
    let features: usize = shape.iter().product();
    // Normal equations with a bias column, XᵀX by candle's matmul, solved
    // in f64.
    let ones = Tensor::ones((tr.n, 1), candle_core::DType::F32, &Device::Cpu)?;
    let x = Tensor::cat(&[tr.x.flatten_from(1)?, ones], 1)?;
    let k = features + 1;
    let to_f64 = |t: Tensor, cols: usize| -> Result<nalgebra::DMatrix<f64>> {
        let v = t.flatten_all()?.to_vec1::<f32>()?;
        Ok(nalgebra::DMatrix::from_row_iterator(
            v.len() / cols,
            cols,
            v.into_iter().map(f64::from),
        ))
    };
    let mut xtx = to_f64(x.t()?.matmul(&x)?, k)?;
    let xty = to_f64(x.t()?.matmul(&tr.y)?, 3)?;
    for a in 0..features {
        xtx[(a, a)] += ridge * tr.n as f64;
    }
    let w = xtx
        .cholesky()
        .ok_or_else(|| Error::invalid("linear baseline", "the normal equations are singular"))?
        .solve(&xty);
    let weight: Vec<f32> = (0..3)
        .flat_map(|c| (0..features).map(move |a| (c, a)))
        .map(|(c, a)| w[(a, c)] as f32)
        .collect();
    let bias: Vec<f32> = (0..3).map(|c| w[(features, c)] as f32).collect();
    let dense = Dense {
        w: Var::from_tensor(&Tensor::from_vec(weight, (3, features), &Device::Cpu)?)?,
        b: Var::from_tensor(&Tensor::from_vec(bias, 3, &Device::Cpu)?)?,
    };
    let net = PolicyNet {
        repr,
        shape,
        norm: norm.clone(),
        encoder: None,
        head: Head::Linear(dense),
    };
    let rest_bias_removed_m_s = net.remove_rest_bias()?;
    let eval = |p: &Part| -> Result<Losses> { losses(&net.forward(&p.x, false)?, &p.y, &norm) };
    let report = TrainReport {
        variant: "linear-sf".into(),
        config: *cfg,
        samples: d.len(),
        kept: kept.len(),
        speed_threshold_m_s: threshold,
        split_sizes: [tr.n, va.n, te.n],
        pretrain_val_loss: None,
        rest_bias_removed_m_s,
        best_epoch: 0,
        epochs_run: 0,
        pretrain_epochs_run: None,
        epoch_seconds: 0.0,
        pretrain_epoch_seconds: None,
        train: eval(&tr)?,
        val: eval(&va)?,
        test: eval(&te)?,
        normalisation: norm.clone(),
        seconds: started.elapsed().as_secs_f64(),
    };
    Ok((net, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twelve_variants_with_the_papers_names() {
        let names: Vec<String> = Variant::all().iter().map(Variant::to_string).collect();
        assert_eq!(names.len(), 12);
        for n in [
            "hhd-sfe-pt",
            "sf-sfe-e2e",
            "tac-cnn-pt",
            "hhd-resnet-e2e",
            "tac-resnet-pt",
        ] {
            assert!(names.contains(&n.to_string()), "{n}");
            assert_eq!(n.parse::<Variant>().unwrap().to_string(), n);
        }
        assert!("tac-sfe-pt".parse::<Variant>().is_err());
        assert!("hhd-cnn-pt".parse::<Variant>().is_err());
    }

    /// The stopping rule on a scripted validation curve: the best epoch is
    /// 2, so with patience 3 the fit runs epochs 0..=5 and stops, and the
    /// weights it keeps are those it had after epoch 2.
    #[test]
    fn training_stops_after_patience_epochs_without_improvement_and_keeps_the_best() {
        use std::cell::RefCell;
        let w = Var::from_tensor(&Tensor::new(&[0.0f32], &Device::Cpu).unwrap()).unwrap();
        let target = Tensor::new(&[1.0f32], &Device::Cpu).unwrap();
        let curve = [5.0, 4.0, 3.0, 3.5, 3.2, 3.1, 2.0, 1.0];
        let seen = RefCell::new(Vec::new());
        let cfg = TrainConfig {
            patience: 3,
            batch: 1,
            ..TrainConfig::default()
        };
        let fitted = fit(
            std::slice::from_ref(&w),
            1,
            &cfg,
            (curve.len(), 1),
            Objective {
                batch_loss: &|_| Ok(w.as_tensor().sub(&target)?.sqr()?.sum_all()?),
                validation: &|| {
                    let mut s = seen.borrow_mut();
                    s.push(w.as_tensor().to_vec1::<f32>()?[0]);
                    Ok(curve[s.len() - 1])
                },
            },
            &ProgressBar::hidden(),
        )
        .unwrap();
        assert_eq!(fitted.best_epoch, 2);
        assert_eq!(fitted.best_val, 3.0);
        assert_eq!(fitted.epochs_run, 6);
        let seen = seen.into_inner();
        assert_eq!(seen.len(), 6);
        // Each step moves w towards 1: the kept value is epoch 2's, not the last.
        assert!(seen[5] > seen[2]);
        assert_eq!(w.as_tensor().to_vec1::<f32>().unwrap()[0], seen[2]);

        // Patience 0 never stops early.
        let never = TrainConfig { patience: 0, ..cfg };
        let count = RefCell::new(0usize);
        let fitted = fit(
            std::slice::from_ref(&w),
            1,
            &never,
            (curve.len(), 1),
            Objective {
                batch_loss: &|_| Ok(w.as_tensor().sub(&target)?.sqr()?.sum_all()?),
                validation: &|| {
                    *count.borrow_mut() += 1;
                    Ok(curve[*count.borrow() - 1])
                },
            },
            &ProgressBar::hidden(),
        )
        .unwrap();
        assert_eq!(fitted.epochs_run, curve.len());
        assert_eq!(fitted.best_epoch, 7);
    }
}
