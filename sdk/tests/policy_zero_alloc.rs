//! A warm batch-1 policy inference allocates nothing on the Rust heap, and
//! still computes this call's answer: a counting global allocator watches
//! 50 warm `infer` calls on 50 different inputs, and every output is then
//! compared with the forward pass computed here in f64 (a stale input or
//! output binding would repeat an earlier answer and fail).
//!
//! What is counted is Rust's global allocator only. ONNX Runtime is C++ and
//! allocates through its own allocators (its CPU arena, `operator new`,
//! `malloc`), which a Rust `#[global_allocator]` never sees; whatever it
//! does per run inside `OrtRun` is outside this test. The requirement is
//! that our side (the SDK and the `ort` bindings) allocates nothing.
//!
//! Its own test binary without the libtest harness, so no other test or
//! harness thread allocates while it counts.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile::ErrorKind;
use tactile::perception::{PipelineConfig, Representation, Tensor};
use tactile::policy::{
    ModelMetadata, OnnxOptions, OnnxPolicy, Policy, SfeMlpWeights, mlp_model, sfe_mlp_model,
};

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations;

const CALLS: usize = 50;

fn card() -> serde_json::Value {
    serde_json::json!({"architecture": "zero-alloc test", "seed": 7})
}

fn random(rng: &mut ChaCha8Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-scale..scale)).collect()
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

fn relu(v: &mut [f64]) {
    v.iter_mut().for_each(|x| *x = x.max(0.0));
}

/// The SFE+MLP forward pass in f64, from the weights alone.
fn sfe_forward(weights: &SfeMlpWeights, shape: [usize; 3], x: &[f32]) -> Vec<f64> {
    let [c, h, w] = shape;
    let plane = h * w;
    let width = weights.encoder_width;
    let mut features = Vec::with_capacity(c * width);
    for ch in 0..c {
        let xs: Vec<f64> = x[ch * plane..(ch + 1) * plane]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        // encoder[ch] is [plane][width] row-major.
        let enc = &weights.encoder[ch * plane * width..(ch + 1) * plane * width];
        for k in 0..width {
            let s: f64 = (0..plane)
                .map(|p| f64::from(enc[p * width + k]) * xs[p])
                .sum();
            features.push((s + f64::from(weights.encoder_bias[ch * width + k])).max(0.0));
        }
    }
    let mut h1 = dense(&weights.layers[0].0, &weights.layers[0].1, &features);
    relu(&mut h1);
    let mut h2 = dense(&weights.layers[1].0, &weights.layers[1].1, &h1);
    relu(&mut h2);
    dense(&weights.layers[2].0, &weights.layers[2].1, &h2)
}

/// Runs `CALLS` warm inferences under the counter; returns the count.
fn check(name: &str, policy: &mut OnnxPolicy, forward: &dyn Fn(&[f32]) -> Vec<f64>, seed: u64) {
    let shape = policy.contract().input_shape;
    let n: usize = shape.iter().product();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Inputs and answers are made before counting.
    let inputs: Vec<Tensor> = (0..CALLS)
        .map(|_| Tensor::from_vec(shape, random(&mut rng, n, 2.0)).unwrap())
        .collect();
    let want: Vec<Vec<f64>> = inputs.iter().map(|t| forward(t.as_slice())).collect();
    let mut got = [[0f32; 3]; CALLS];
    // Warm up: the first runs may touch lazily initialised state.
    for t in inputs.iter().take(3) {
        policy.infer(t).unwrap();
    }
    let before = allocations();
    for (t, out) in inputs.iter().zip(got.iter_mut()) {
        // An error would allocate its message; it shows as NaN below.
        *out = policy.infer(t).unwrap_or([f32::NAN; 3]);
    }
    let during = allocations() - before;
    println!("{name}: {during} Rust heap allocations in {CALLS} warm infer calls");
    assert_eq!(during, 0, "{name}: a warm infer allocated");
    // Every call gave its own input's answer.
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        for k in 0..3 {
            assert!(
                (f64::from(g[k]) - w[k]).abs() < 1e-5,
                "{name}: call {i} component {k}: {} vs {}",
                g[k],
                w[k]
            );
        }
    }
    // The answers differ from call to call, so a stale binding could not pass.
    for pair in want.windows(2) {
        assert!(
            (0..3).any(|k| (pair[0][k] - pair[1][k]).abs() > 1e-3),
            "{name}: consecutive inputs must give different outputs"
        );
    }
    // A refused call leaves the bound tensors usable.
    let err = policy.infer(&Tensor::zeros([shape[0] + 1, shape[1], shape[2]]));
    assert_eq!(err.map(|_| ()).unwrap_err().kind(), ErrorKind::Shape);
    let again = policy.infer(&inputs[7]).unwrap();
    for k in 0..3 {
        assert!((f64::from(again[k]) - want[7][k]).abs() < 1e-5, "{name}");
    }
    // Batches take the plain path and agree with single calls.
    let batch: Vec<f32> = inputs[..4]
        .iter()
        .flat_map(|t| t.as_slice().iter().copied())
        .collect();
    let batched = policy.infer_batch(&batch, 4).unwrap();
    for (b, w) in batched.iter().zip(&want) {
        for k in 0..3 {
            assert!((f64::from(b[k]) - w[k]).abs() < 1e-5, "{name}: batch");
        }
    }
}

fn main() {
    let config = PipelineConfig::default();
    let shape = config.tensor_shape();
    let n: usize = shape.iter().product();
    let meta = ModelMetadata::for_pipeline(&config, &card());

    // A two-layer MLP with ReLU.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let layers = vec![
        (random(&mut rng, 16 * n, 0.05), random(&mut rng, 16, 0.1)),
        (random(&mut rng, 3 * 16, 0.3), random(&mut rng, 3, 0.1)),
    ];
    let bytes = mlp_model(shape, &meta, &layers);
    let before = allocations();
    let mut policy =
        OnnxPolicy::from_bytes("mlp.onnx", &bytes, &config, &OnnxOptions::default()).unwrap();
    // The counter works: loading a model allocates.
    assert!(allocations() - before > 10, "the allocator is not counting");
    let forward = |x: &[f32]| {
        let mut h = dense(
            &layers[0].0,
            &layers[0].1,
            &x.iter().map(|&v| f64::from(v)).collect::<Vec<_>>(),
        );
        relu(&mut h);
        dense(&layers[1].0, &layers[1].1, &h)
    };
    check("mlp/hhd", &mut policy, &forward, 12);

    // The paper's SFE+MLP, on the shear field.
    let sf = PipelineConfig {
        representation: Representation::ShearField,
        ..config
    };
    let shape = sf.tensor_shape();
    let weights = SfeMlpWeights::random(shape, 13);
    let bytes = sfe_mlp_model(shape, &ModelMetadata::for_pipeline(&sf, &card()), &weights);
    let mut policy =
        OnnxPolicy::from_bytes("sfe.onnx", &bytes, &sf, &OnnxOptions::default()).unwrap();
    check(
        "sfe-mlp/sf",
        &mut policy,
        &|x| sfe_forward(&weights, shape, x),
        14,
    );
    println!("policy_zero_alloc: ok");
}
