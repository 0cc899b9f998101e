//! The ONNX Runtime policy on real models written by the SDK's model
//! builder, with weights that make the expected output computable here.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile::ErrorKind;
use tactile::perception::{Mode, PipelineConfig, Representation, Tensor};
use tactile::policy::{ModelBuilder, ModelMetadata, OnnxOptions, OnnxPolicy, Policy, mlp_model};

fn card() -> serde_json::Value {
    serde_json::json!({"architecture": "test", "seed": 1})
}

fn hhd_config() -> PipelineConfig {
    PipelineConfig::default()
}

fn random(rng: &mut ChaCha8Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-scale..scale)).collect()
}

fn load(bytes: &[u8], config: &PipelineConfig) -> tactile::Result<OnnxPolicy> {
    OnnxPolicy::from_bytes("test.onnx", bytes, config, &OnnxOptions::default())
}

/// `W x + b` in f64, `w` row-major `[out][in]`.
fn dense(w: &[f32], b: &[f32], x: &[f64]) -> Vec<f64> {
    b.iter()
        .enumerate()
        .map(|(o, &bo)| {
            f64::from(bo)
                + w[o * x.len()..(o + 1) * x.len()]
                    .iter()
                    .zip(x)
                    .map(|(&wi, &xi)| f64::from(wi) * xi)
                    .sum::<f64>()
        })
        .collect()
}

#[test]
fn a_linear_model_computes_w_x_plus_b() {
    let config = hhd_config();
    let n = 8 * 13 * 18;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (w, b) = (random(&mut rng, 3 * n, 0.01), random(&mut rng, 3, 0.1));
    let bytes = mlp_model(
        [8, 13, 18],
        &ModelMetadata::for_pipeline(&config, &card()),
        &[(w.clone(), b.clone())],
    );
    let mut policy = load(&bytes, &config).unwrap();
    assert_eq!(policy.contract().input_shape, [8, 13, 18]);
    assert_eq!(policy.contract().model_card["architecture"], "test");
    for _ in 0..3 {
        let x = random(&mut rng, n, 3.0);
        let want = dense(&w, &b, &x.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
        let got = policy
            .infer(&Tensor::from_vec([8, 13, 18], x).unwrap())
            .unwrap();
        for k in 0..3 {
            assert!(
                (f64::from(got[k]) - want[k]).abs() < 1e-5,
                "component {k}: {} vs {}",
                got[k],
                want[k]
            );
        }
    }
}

#[test]
fn an_mlp_with_relu_matches_a_hand_computation_single_and_batched() {
    let config = PipelineConfig {
        representation: Representation::ShearField,
        ..PipelineConfig::default()
    };
    let n = 4 * 13 * 18;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let layers = vec![
        (random(&mut rng, 16 * n, 0.05), random(&mut rng, 16, 0.1)),
        (random(&mut rng, 16 * 16, 0.3), random(&mut rng, 16, 0.1)),
        (random(&mut rng, 3 * 16, 0.3), random(&mut rng, 3, 0.1)),
    ];
    let bytes = mlp_model(
        [4, 13, 18],
        &ModelMetadata::for_pipeline(&config, &card()),
        &layers,
    );
    let mut policy = load(&bytes, &config).unwrap();
    let forward = |x: &[f32]| {
        let mut h: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        for (i, (w, b)) in layers.iter().enumerate() {
            h = dense(w, b, &h);
            if i + 1 < layers.len() {
                h.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        h
    };
    let batch: Vec<f32> = random(&mut rng, 5 * n, 2.0);
    let got = policy.infer_batch(&batch, 5).unwrap();
    assert_eq!(got.len(), 5);
    for (i, v) in got.iter().enumerate() {
        let x = &batch[i * n..(i + 1) * n];
        let want = forward(x);
        let single = policy
            .infer(&Tensor::from_vec([4, 13, 18], x.to_vec()).unwrap())
            .unwrap();
        for k in 0..3 {
            assert!(
                (f64::from(v[k]) - want[k]).abs() < 1e-5,
                "batch {i} component {k}"
            );
            assert!((single[k] - v[k]).abs() < 1e-6, "single and batched agree");
        }
    }
    let err = policy.infer_batch(&batch[..n + 1], 1).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Shape);
    let err = policy.infer(&Tensor::zeros([8, 13, 18])).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Shape);
}

/// A model for `config` with one layer, then `edit` applied.
fn model_with(
    config: &PipelineConfig,
    shape: [usize; 3],
    edit: impl FnOnce(&mut ModelBuilder),
) -> Vec<u8> {
    let n: usize = shape.iter().product();
    let mut b = ModelBuilder::new(shape, &ModelMetadata::for_pipeline(config, &card()));
    edit(&mut b);
    let x = b.input();
    let x = b.flatten(&x);
    let x = b.dense(&x, &vec![0.001; 3 * n], &[0.0; 3]);
    b.finish(&x)
}

fn refusal(bytes: &[u8], config: &PipelineConfig) -> String {
    let err = load(bytes, config)
        .err()
        .expect("the model must be refused");
    assert_eq!(err.kind(), ErrorKind::Model, "{err}");
    err.to_string()
}

#[test]
fn every_broken_contract_is_refused_with_its_own_message() {
    let config = hhd_config();
    let mut messages = Vec::new();
    // Wrong input shape: an SF-shaped input under HHD metadata.
    let m = refusal(&model_with(&config, [4, 13, 18], |_| {}), &config);
    assert!(
        m.contains("input shape") && m.contains("[N, 8, 13, 18]"),
        "{m}"
    );
    messages.push(m);
    // Each required key missing.
    for key in tactile::policy::metadata_keys() {
        let m = refusal(
            &model_with(&config, [8, 13, 18], |b| {
                b.set_metadata(key, None);
            }),
            &config,
        );
        assert!(m.contains(key) && m.contains("missing"), "{m}");
        messages.push(m);
    }
    // Another representation than the pipeline's.
    let sf = PipelineConfig {
        representation: Representation::ShearField,
        ..config
    };
    let m = refusal(&model_with(&sf, [4, 13, 18], |_| {}), &config);
    assert!(
        m.contains("tactile.representation") && m.contains("\"sf\""),
        "{m}"
    );
    messages.push(m);
    // Another preprocessing than the pipeline's mode.
    let fast = PipelineConfig {
        mode: Mode::Fast,
        ..config
    };
    let m = refusal(&model_with(&fast, [8, 13, 18], |_| {}), &config);
    assert!(
        m.contains("tactile.preprocessing") && m.contains("\"fast\""),
        "{m}"
    );
    messages.push(m);
    // An unknown preprocessing name, another grid, other units.
    let m = refusal(
        &model_with(&config, [8, 13, 18], |b| {
            b.set_metadata("tactile.preprocessing", Some("opencv-gpu"));
        }),
        &config,
    );
    assert!(m.contains("not a perception mode"), "{m}");
    messages.push(m);
    let m = refusal(
        &model_with(&config, [8, 13, 18], |b| {
            b.set_metadata("tactile.grid", Some("12x18"));
        }),
        &config,
    );
    assert!(m.contains("tactile.grid"), "{m}");
    messages.push(m);
    let m = refusal(
        &model_with(&config, [8, 13, 18], |b| {
            b.set_metadata("tactile.velocity_units", Some("mm/s"));
        }),
        &config,
    );
    assert!(m.contains("tactile.velocity_units"), "{m}");
    messages.push(m);
    let m = refusal(
        &model_with(&config, [8, 13, 18], |b| {
            b.set_metadata("tactile.model_card", Some("{oops"));
        }),
        &config,
    );
    assert!(m.contains("tactile.model_card"), "{m}");
    messages.push(m);
    // NaN weights.
    let n = 8 * 13 * 18;
    let mut w = vec![0.001f32; 3 * n];
    w[17] = f32::NAN;
    let bytes = mlp_model(
        [8, 13, 18],
        &ModelMetadata::for_pipeline(&config, &card()),
        &[(w, vec![0.0; 3])],
    );
    let m = refusal(&bytes, &config);
    assert!(m.contains("initializer") && m.contains("NaN"), "{m}");
    messages.push(m);
    // Not a model at all.
    let m = refusal(b"definitely not protobuf \xff\xff\xff", &config);
    assert!(m.contains("file"), "{m}");
    messages.push(m);
    // Every message is distinct: each names its own field.
    let mut unique = messages.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), messages.len(), "{messages:#?}");
}

#[test]
fn a_non_finite_velocity_is_an_error_not_a_velocity() {
    // sqrt(W x + b) is finite at the zero warm-up input and NaN once W x + b < 0.
    let config = hhd_config();
    let n = 8 * 13 * 18;
    let mut b = ModelBuilder::new([8, 13, 18], &ModelMetadata::for_pipeline(&config, &card()));
    let x = b.input();
    let x = b.flatten(&x);
    let x = b.dense(&x, &vec![0.01; 3 * n], &[0.5; 3]);
    let x = b.node("Sqrt", &[&x], vec![]);
    let mut policy = load(&b.finish(&x), &config).unwrap();
    let ok = policy
        .infer(&Tensor::from_vec([8, 13, 18], vec![0.1; n]).unwrap())
        .unwrap();
    assert!((ok[0] - (0.5f32 + 0.01 * 0.1 * n as f32).sqrt()).abs() < 1e-5);
    let err = policy
        .infer(&Tensor::from_vec([8, 13, 18], vec![-1.0; n]).unwrap())
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::NonFinite, "{err}");
}

#[test]
fn the_library_is_found_from_configuration_first() {
    use tactile::policy::find_onnxruntime;
    // What the environment (or the setup folder) gives.
    let found = find_onnxruntime(None).unwrap();
    assert!(found.is_file());
    // A configured library elsewhere (a link to the same file, under a
    // name nothing else looks for) is the one returned, not `found`.
    let dir = std::env::temp_dir().join(format!("tactile-ort-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let configured = dir.join("libonnxruntime-configured.so");
    let _ = std::fs::remove_file(&configured);
    std::os::unix::fs::symlink(&found, &configured).unwrap();
    let got = find_onnxruntime(Some(&configured));
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(got.unwrap(), configured);
    assert_ne!(configured, found);
    // A configured library that is not there is an error naming it, not a
    // silent fall-back to `found`, also when loading a model.
    let missing = dir.join("libonnxruntime-missing.so");
    let err = find_onnxruntime(Some(&missing)).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Runtime, "{err}");
    assert!(
        err.to_string().contains(&missing.display().to_string()),
        "{err}"
    );
    let n = 8 * 13 * 18;
    let model = mlp_model(
        [8, 13, 18],
        &ModelMetadata::for_pipeline(&hhd_config(), &card()),
        &[(vec![0.0; 3 * n], vec![0.0; 3])],
    );
    let err = OnnxPolicy::from_bytes(
        "test.onnx",
        &model,
        &hhd_config(),
        &OnnxOptions {
            library: Some(missing.clone()),
            ..OnnxOptions::default()
        },
    )
    .err()
    .unwrap();
    assert_eq!(err.kind(), ErrorKind::Runtime, "{err}");
    assert!(
        err.to_string().contains(&missing.display().to_string()),
        "{err}"
    );
    let err = OnnxPolicy::load(
        "/nonexistent/model.onnx",
        &hhd_config(),
        &OnnxOptions::default(),
    )
    .err()
    .unwrap();
    assert_eq!(err.kind(), ErrorKind::Io);
    assert!(err.to_string().contains("/nonexistent/model.onnx"));
}

/// The paper's SFE+MLP in f64 from its weights: each channel's flattened
/// field through its own dense layer and ReLU, the features concatenated
/// channel by channel, then dense-ReLU-dense-ReLU-dense.
fn sfe_mlp_forward(
    weights: &tactile::policy::SfeMlpWeights,
    shape: [usize; 3],
    x: &[f32],
) -> Vec<f64> {
    let [c, h, w] = shape;
    let plane = h * w;
    let width = weights.encoder_width;
    let mut features = Vec::with_capacity(c * width);
    for ch in 0..c {
        let field = &x[ch * plane..(ch + 1) * plane];
        for k in 0..width {
            let s: f64 = field
                .iter()
                .enumerate()
                .map(|(p, &v)| {
                    f64::from(weights.encoder[(ch * plane + p) * width + k]) * f64::from(v)
                })
                .sum();
            features.push((s + f64::from(weights.encoder_bias[ch * width + k])).max(0.0));
        }
    }
    let mut h = features;
    for (i, (w, b)) in weights.layers.iter().enumerate() {
        h = dense(w, b, &h);
        if i + 1 < weights.layers.len() {
            h.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }
    h
}

#[test]
fn the_sfe_mlp_model_matches_its_forward_pass_in_f64() {
    use tactile::policy::{SFE_MLP_HIDDEN, SFE_WIDTH, SfeMlpWeights, sfe_mlp_model};
    for config in [
        hhd_config(),
        PipelineConfig {
            representation: Representation::ShearField,
            ..hhd_config()
        },
    ] {
        let shape = config.tensor_shape();
        let [c, h, w] = shape;
        let weights = SfeMlpWeights::random(shape, 21);
        // The paper's sizes: 32 features per channel, then 256 → 256 → 3.
        assert_eq!(weights.encoder.len(), c * h * w * SFE_WIDTH);
        assert_eq!(weights.encoder_bias.len(), c * SFE_WIDTH);
        let widths: Vec<(usize, usize)> = weights
            .layers
            .iter()
            .map(|(w, b)| (w.len() / b.len(), b.len()))
            .collect();
        assert_eq!(
            widths,
            [
                (c * SFE_WIDTH, SFE_MLP_HIDDEN),
                (SFE_MLP_HIDDEN, SFE_MLP_HIDDEN),
                (SFE_MLP_HIDDEN, 3)
            ]
        );
        // Deterministic in the seed.
        assert_eq!(weights, SfeMlpWeights::random(shape, 21));
        assert_ne!(weights, SfeMlpWeights::random(shape, 22));
        let bytes = sfe_mlp_model(
            shape,
            &ModelMetadata::for_pipeline(&config, &card()),
            &weights,
        );
        let mut policy = load(&bytes, &config).unwrap();
        assert_eq!(policy.contract().input_shape, shape);
        let n = c * h * w;
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let batch = random(&mut rng, 4 * n, 3.0);
        let batched = policy.infer_batch(&batch, 4).unwrap();
        let mut largest = 0f64;
        for (i, x) in batch.chunks_exact(n).enumerate() {
            let want = sfe_mlp_forward(&weights, shape, x);
            let got = policy
                .infer(&Tensor::from_vec(shape, x.to_vec()).unwrap())
                .unwrap();
            for k in 0..3 {
                assert!(
                    (f64::from(got[k]) - want[k]).abs() < 1e-5,
                    "{} input {i} component {k}: {} vs {}",
                    config.representation.name(),
                    got[k],
                    want[k]
                );
                assert!(
                    (batched[i][k] - got[k]).abs() < 1e-6,
                    "batched and single agree"
                );
                largest = largest.max(want[k].abs());
            }
        }
        // The comparison is not vacuous: the outputs are well away from zero.
        assert!(largest > 1e-3, "outputs {largest} are too small to compare");
    }
}
