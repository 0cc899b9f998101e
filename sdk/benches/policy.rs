//! Criterion benches of policy inference through ONNX Runtime at batch 1
//! (the control path) on the HHD tensor `[8, 13, 18]`: the paper's SFE+MLP
//! (target: under 50 µs at the median) and a linear model for reference
//! (the floor that the runtime's per-call overhead sets).
//!
//! After the criterion groups it prints per-call percentiles from timing
//! every call one by one, which criterion's batched samples do not show.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile::perception::{PipelineConfig, Tensor};
use tactile::policy::{
    ModelMetadata, OnnxOptions, OnnxPolicy, Policy, SfeMlpWeights, mlp_model, sfe_mlp_model,
};

fn card() -> serde_json::Value {
    serde_json::json!({"architecture": "bench", "seed": 1})
}

/// `(name, policy)` for the SFE+MLP and the linear model on HHD.
fn policies() -> Vec<(&'static str, OnnxPolicy)> {
    let config = PipelineConfig::default();
    let shape = config.tensor_shape();
    let meta = ModelMetadata::for_pipeline(&config, &card());
    let n: usize = shape.iter().product();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let w: Vec<f32> = (0..3 * n).map(|_| rng.random_range(-0.01..0.01)).collect();
    let linear = mlp_model(shape, &meta, &[(w, vec![0.0; 3])]);
    let sfe = sfe_mlp_model(shape, &meta, &SfeMlpWeights::random(shape, 1));
    let load = |name: &str, bytes: &[u8]| {
        OnnxPolicy::from_bytes(name, bytes, &config, &OnnxOptions::default())
            .expect("load the bench model")
    };
    vec![
        ("sfe-mlp", load("sfe-mlp.onnx", &sfe)),
        ("linear", load("linear.onnx", &linear)),
    ]
}

fn input(shape: [usize; 3], seed: u64) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = shape.iter().product();
    Tensor::from_vec(shape, (0..n).map(|_| rng.random_range(-2.0..2.0)).collect())
        .expect("input tensor")
}

fn infer(c: &mut Criterion) {
    for (name, mut policy) in policies() {
        let x = input(policy.contract().input_shape, 5);
        c.bench_function(&format!("policy infer {name} hhd 8x13x18"), |b| {
            b.iter(|| policy.infer(black_box(&x)).expect("infer"))
        });
        // The same call through the batch path (a borrowed input tensor and
        // outputs allocated per run), to show what preallocating saves.
        c.bench_function(&format!("policy infer_batch n=1 {name} hhd 8x13x18"), |b| {
            b.iter(|| {
                policy
                    .infer_batch(black_box(x.as_slice()), 1)
                    .expect("infer")
            })
        });
    }
    let (_, mut policy) = policies().remove(0);
    let shape = policy.contract().input_shape;
    let batch: Vec<f32> = (0..32)
        .flat_map(|i| input(shape, 100 + i).as_slice().to_vec())
        .collect();
    c.bench_function("policy infer_batch sfe-mlp hhd 8x13x18 x32", |b| {
        b.iter(|| policy.infer_batch(black_box(&batch), 32).expect("batch"))
    });
}

/// Per-call p50 / p99 over 20 000 timed calls after 2 000 warm-up calls.
fn percentiles(_: &mut Criterion) {
    for (name, mut policy) in policies() {
        let x = input(policy.contract().input_shape, 7);
        for _ in 0..2_000 {
            policy.infer(&x).expect("infer");
        }
        let mut times: Vec<Duration> = (0..20_000)
            .map(|_| {
                let t = Instant::now();
                black_box(policy.infer(black_box(&x)).expect("infer"));
                t.elapsed()
            })
            .collect();
        times.sort();
        let at = |q: f64| times[((times.len() - 1) as f64 * q) as usize];
        println!(
            "policy infer {name} hhd 8x13x18 per call: p50 {:.1} µs, p99 {:.1} µs",
            at(0.5).as_secs_f64() * 1e6,
            at(0.99).as_secs_f64() * 1e6
        );
    }
}

criterion_group!(benches, infer, percentiles);
criterion_main!(benches);
