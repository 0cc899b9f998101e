//! From demonstrations to models on a small scale: a recorded episode
//! becomes samples labelled with its recorded twist; every one of the
//! twelve variants trains, exports and runs in ONNX Runtime as in candle;
//! the same seed gives the same validation loss.

use std::path::PathBuf;
use std::sync::OnceLock;

use candle_core::{Device, Tensor};
use tactile::perception::{Mode, PipelineConfig, Representation};
use tactile::policy::{OnnxOptions, OnnxPolicy, Policy};
use tactile::record::Recording;
use tactile_training::dataset::{self, BuildOptions, Dataset, Repr, SplitKind};
use tactile_training::demos::{DemoConfig, record_episode};
use tactile_training::nets::EncoderKind;
use tactile_training::train::{TrainConfig, Variant, train, train_linear_sf};

fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tactile-training-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const TAC: (usize, usize) = (40, 53);

/// Three short episodes (recorded, then turned into samples) and a small
/// pre-training set, built once for all tests.
fn data() -> &'static (Dataset, Dataset, PathBuf) {
    static DATA: OnceLock<(Dataset, Dataset, PathBuf)> = OnceLock::new();
    DATA.get_or_init(|| {
        let dir = scratch();
        let config = DemoConfig {
            episodes: 3,
            seconds: 2.5,
            seed: 5,
            ..DemoConfig::default()
        };
        let options = BuildOptions {
            tac: Some(TAC),
            ..BuildOptions::default()
        };
        let paths: Vec<PathBuf> = (0..config.episodes)
            .map(|k| record_episode(&config, k, &dir).unwrap().path)
            .collect();
        let d = dataset::from_recordings(&paths, &options, 2, || {}).unwrap();
        let pre = tactile_training::pretrain::contact_set(60, 3, &options, 2, || {}).unwrap();
        (d, pre, paths[0].clone())
    })
}

#[test]
fn an_episode_becomes_samples_labelled_with_its_recorded_twist() {
    let (d, _, first) = data();
    let recording = Recording::open(first).unwrap();
    let n0 = d.episode.iter().filter(|&&e| e == 0).count();
    // Every frame pair is a sample (the twist is recorded at 100 Hz).
    assert_eq!(n0, recording.frames[0].len());
    assert_eq!(d.episodes(), 3);
    assert_eq!(d.mode, Mode::Fast);
    let t0 = recording.frames[0][0].capture_ns;
    for (k, frame) in recording.frames[0].iter().enumerate() {
        let want = recording.twist_at(frame.capture_ns, 20_000_000).unwrap();
        for (got, want) in d.velocity[k * 3..k * 3 + 3].iter().zip(want) {
            assert!((got - want as f32).abs() < 1e-6, "sample {k}");
        }
        assert!((d.t_s[k] - (frame.capture_ns - t0) as f32 * 1e-9).abs() < 1e-6);
    }
    // The demonstrator moves the object: a range of speeds, not a standstill.
    let speeds: Vec<f32> = (0..d.len()).map(|i| d.speed(i)).collect();
    let max = speeds.iter().cloned().fold(0.0, f32::max);
    assert!(max > 0.05, "fastest sample {max} m/s");
    // The fields come from the SDK's pipeline on the recorded frames.
    let mut pipeline = tactile::perception::Pipeline::new(PipelineConfig {
        mode: Mode::Fast,
        parallel: false,
        ..PipelineConfig::default()
    })
    .unwrap();
    for side in [
        tactile::frame::SensorId::Left,
        tactile::frame::SensorId::Right,
    ] {
        pipeline
            .set_base(side, &recording.base(side).unwrap().image)
            .unwrap();
    }
    let k = n0 / 2;
    let hhd = pipeline
        .process(&recording.frames[0][k].image, &recording.frames[1][k].image)
        .unwrap();
    assert_eq!(hhd.as_slice(), &d.hhd[k * 8 * 234..(k + 1) * 8 * 234]);
    // And the TAC images, as bytes.
    assert_eq!(d.tac_size, TAC);
    assert_eq!(d.tac.len(), d.len() * 6 * TAC.0 * TAC.1);
}

fn quick(seed: u64) -> TrainConfig {
    TrainConfig {
        seed,
        epochs: 2,
        pretrain_epochs: 1,
        batch: 32,
        // Short episodes: keep half the samples (the paper's factor 2
        // leaves a handful here).
        filter_factor: 1.0,
        split: SplitKind::Sample,
        ..TrainConfig::default()
    }
}

/// ResNet-18 costs a thousand times the SFE: a handful of samples.
fn quicker(seed: u64) -> TrainConfig {
    TrainConfig {
        epochs: 1,
        augment_copies: 0,
        filter_factor: 1.6,
        ..quick(seed)
    }
}

fn pipeline_for(repr: Repr) -> PipelineConfig {
    PipelineConfig {
        mode: Mode::Fast,
        representation: match repr {
            Repr::Hhd => Representation::Hhd,
            Repr::Sf => Representation::ShearField,
            Repr::Tac => Representation::Tactile {
                rows: TAC.0,
                cols: TAC.1,
            },
        },
        ..PipelineConfig::default()
    }
}

/// Each variant's validation loss after `quick` (`quicker` for ResNets)
/// training, measured 2026-12-18 on demonstrations from the realistic
/// world (its nuisances on by default); the bound is 1.5x. In the ideal
/// world of 2026-12-17 they were 2.85 for every ResNet, 2.43-2.60 for the
/// TAC CNNs, 0.21/0.81 for SF-SFE and 0.21/0.70 for HHD-SFE (E2E/PT): the
/// new world's data made SF-SFE-E2E worse (0.48) and HHD-SFE-E2E better
/// (0.13). (Two epochs cannot reach the stopping rule's patience, and
/// keeping the best epoch only lowers a loss: the data is the change.)
/// The CNN and SFE variants learn within it: untrained (a learning rate of
/// 0) they scored 3.16-3.18 on the old data, and must end below
/// `UNTRAINED_FLOOR`. The ResNets do not: they score about what a zero
/// answer does (3.41-3.43 here), so for them this checks only that
/// training runs, exports and does not diverge.
const VAL_LOSS: [(&str, f64); 12] = [
    ("tac-resnet-e2e", 3.428),
    ("tac-resnet-pt", 3.434),
    ("tac-cnn-e2e", 2.762),
    ("tac-cnn-pt", 2.870),
    ("sf-resnet-e2e", 3.407),
    ("sf-resnet-pt", 3.427),
    ("sf-sfe-e2e", 0.483),
    ("sf-sfe-pt", 1.072),
    ("hhd-resnet-e2e", 3.425),
    ("hhd-resnet-pt", 3.427),
    ("hhd-sfe-e2e", 0.132),
    ("hhd-sfe-pt", 0.729),
];

/// Below every untrained CNN or SFE net's loss (3.16-3.18, measured).
const UNTRAINED_FLOOR: f64 = 2.9;

#[test]
fn every_variant_trains_exports_and_runs_as_in_candle() {
    let (d, pre, _) = data();
    let mut nets = Vec::new();
    for v in Variant::all() {
        let cfg = if v.encoder == EncoderKind::Resnet {
            quicker(1)
        } else {
            quick(1)
        };
        let (net, report) =
            train(d, Some(pre), v, &cfg, &indicatif::ProgressBar::hidden()).unwrap();
        let (_, measured) = VAL_LOSS
            .iter()
            .find(|(name, _)| *name == v.to_string())
            .unwrap_or_else(|| panic!("{v}: no measured loss"));
        eprintln!(
            "{v}: validation loss {:.4} (measured {measured}), cosine {:.3}",
            report.val.loss, report.val.cosine
        );
        assert!(
            report.val.loss < 1.5 * measured,
            "{v}: loss {}",
            report.val.loss
        );
        if v.encoder != EncoderKind::Resnet {
            assert!(report.val.loss < UNTRAINED_FLOOR, "{v}: did not learn");
        }
        assert_eq!(report.pretrain_val_loss.is_some(), v.pretrained, "{v}");
        nets.push((v.to_string(), net));
    }
    let (linear, _) = train_linear_sf(d, &quick(1), 1e-3).unwrap();
    nets.push(("linear-sf".into(), linear));
    let n = 4;
    for (name, net) in &nets {
        let pipeline = pipeline_for(net.repr);
        let bytes = tactile_training::export::export(
            std::slice::from_ref(net),
            &pipeline,
            &serde_json::json!({"name": name}),
        )
        .unwrap();
        let mut policy =
            OnnxPolicy::from_bytes(name, &bytes, &pipeline, &OnnxOptions::default()).unwrap();
        let mut x = Vec::new();
        for i in 0..n {
            d.sample(net.repr, i * 7, &mut x);
        }
        let [c, h, w] = net.shape;
        let want = net
            .predict(&Tensor::from_slice(&x, (n, c, h, w), &Device::Cpu).unwrap())
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        let got = policy.infer_batch(&x, n).unwrap();
        for (a, b) in want.iter().zip(&got) {
            for k in 0..3 {
                assert!(
                    (a[k] - b[k]).abs() <= 1e-5,
                    "{name}: candle {a:?} vs ONNX Runtime {b:?}"
                );
            }
        }
    }
}

#[test]
fn the_same_seed_gives_the_same_validation_loss() {
    let (d, pre, _) = data();
    let v: Variant = "hhd-sfe-pt".parse().unwrap();
    let run = |seed| {
        train(
            d,
            Some(pre),
            v,
            &quick(seed),
            &indicatif::ProgressBar::hidden(),
        )
        .unwrap()
        .1
    };
    let (a, b, c) = (run(3), run(3), run(4));
    assert_eq!(a.val.loss, b.val.loss);
    assert_eq!(a.split_sizes, b.split_sizes);
    assert_ne!(a.val.loss, c.val.loss);
}

#[test]
fn the_episode_split_keeps_validation_free_of_training_objects() {
    let (d, _, _) = data();
    let cfg = TrainConfig {
        split: SplitKind::Episode,
        ..quick(1)
    };
    let (_, report) = train_linear_sf(d, &cfg, 1e-3).unwrap();
    let [train_n, val_n, test_n] = report.split_sizes;
    // Three episodes: one each for validation and test, one to train on
    // (with three noisy copies of each of its samples).
    assert_eq!(train_n % (cfg.augment_copies + 1), 0);
    assert!(val_n > 0 && test_n > 0);
    assert_eq!(
        train_n / (cfg.augment_copies + 1) + val_n + test_n,
        report.kept
    );
}

#[test]
fn an_ensemble_exports_the_mean_of_its_members() {
    let (d, pre, _) = data();
    let v: Variant = "hhd-sfe-e2e".parse().unwrap();
    let member = |seed| {
        let cfg = TrainConfig {
            split_seed: Some(1),
            ..quick(seed)
        };
        train(d, Some(pre), v, &cfg, &indicatif::ProgressBar::hidden()).unwrap()
    };
    let (a, ra) = member(1);
    let (b, rb) = member(2);
    assert_eq!(ra.split_sizes, rb.split_sizes, "one split");
    assert_ne!(ra.val.loss, rb.val.loss, "different weights");
    // One member: the mean is that member, and its losses are the report's.
    let cfg = TrainConfig {
        split_seed: Some(1),
        ..quick(1)
    };
    let [_, val_a, _] =
        tactile_training::train::evaluate_mean(d, std::slice::from_ref(&a), &cfg).unwrap();
    assert!(
        (val_a.loss - ra.val.loss).abs() < 1e-9,
        "{val_a:?} vs {:?}",
        ra.val
    );
    // Members trained on another split are refused.
    let (other, _) = train(
        d,
        Some(pre),
        v,
        &quick(3),
        &indicatif::ProgressBar::hidden(),
    )
    .unwrap();
    let refused = tactile_training::train::evaluate_mean(d, &[a, other], &cfg);
    assert!(refused.is_err(), "members of two splits");
    let (a, _) = member(1);

    let n = 4;
    let [c, h, w] = a.shape;
    let mut x = Vec::new();
    for i in 0..n {
        d.sample(a.repr, i * 5, &mut x);
    }
    let t = Tensor::from_slice(&x, (n, c, h, w), &Device::Cpu).unwrap();
    let pa = a.predict(&t).unwrap().to_vec2::<f32>().unwrap();
    let pb = b.predict(&t).unwrap().to_vec2::<f32>().unwrap();
    let pipeline = pipeline_for(a.repr);
    let nets = [a, b];
    let bytes =
        tactile_training::export::export(&nets, &pipeline, &serde_json::json!({"name": "mean"}))
            .unwrap();
    let mut policy =
        OnnxPolicy::from_bytes("mean", &bytes, &pipeline, &OnnxOptions::default()).unwrap();
    let got = policy.infer_batch(&x, n).unwrap();
    for i in 0..n {
        for k in 0..3 {
            let want = 0.5 * (pa[i][k] + pb[i][k]);
            assert!(
                (got[i][k] - want).abs() <= 1e-5,
                "sample {i}: ONNX Runtime {:?}, mean of members {want}",
                got[i]
            );
        }
        assert!(pa[i] != pb[i], "the members differ, so the mean is a test");
    }
    // The ensemble's validation loss is the mean prediction's, not a
    // member's.
    let [_, val, _] = tactile_training::train::evaluate_mean(d, &nets, &cfg).unwrap();
    assert!(val.loss != ra.val.loss && val.loss != rb.val.loss);
}
