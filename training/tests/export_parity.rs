//! The exported graph computes what candle computes: every architecture,
//! run by ONNX Runtime through the SDK's policy, matches the candle model
//! to 1e-5 on random inputs at batch 1 and in a batch.

use candle_core::{Device, Tensor};
use candle_nn::Optimizer;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile::perception::{Mode, PipelineConfig, Representation};
use tactile::policy::{OnnxOptions, OnnxPolicy, Policy};
use tactile_training::dataset::Repr;
use tactile_training::export::export;
use tactile_training::nets::{
    Dense, Encoder, EncoderKind, Head, Mlp, Normalisation, Params, PolicyNet,
};

fn random_inputs(n: usize, shape: [usize; 3], seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * shape.iter().product::<usize>())
        .map(|_| rng.random_range(-3.0f32..3.0))
        .collect()
}

fn net(repr: Repr, kind: Option<EncoderKind>, shape: [usize; 3], seed: u64) -> PolicyNet {
    let mut p = Params::new(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 1);
    let norm = Normalisation {
        input_scale: (0..shape[0])
            .map(|_| rng.random_range(0.2f32..3.0))
            .collect(),
        output_scale: [0.11, 0.07, 0.05],
    };
    let (encoder, head) = match kind {
        Some(k) => {
            let e = Encoder::new(&mut p, k, shape).unwrap();
            let m = Mlp::new(&mut p, e.width(shape[0])).unwrap();
            (Some(e), Head::Mlp(m))
        }
        None => (
            None,
            Head::Linear(p.dense(shape.iter().product(), 3).unwrap()),
        ),
    };
    let net = PolicyNet {
        repr,
        shape,
        norm,
        encoder,
        head,
    };
    if kind == Some(EncoderKind::Resnet) {
        // Move batch norm away from its identity start: training steps
        // update the running statistics and the affine parameters, so the
        // export's folding is exercised.
        let mut opt = candle_nn::SGD::new(p.vars.clone(), 0.05).unwrap();
        for k in 0..3 {
            let x = Tensor::from_vec(
                random_inputs(8, shape, 100 + k),
                (8, shape[0], shape[1], shape[2]),
                &Device::Cpu,
            )
            .unwrap();
            let y = net.forward(&x, true).unwrap();
            opt.backward_step(&y.sqr().unwrap().mean_all().unwrap())
                .unwrap();
        }
    }
    net
}

fn check(net: &PolicyNet, pipeline: PipelineConfig) {
    let card = serde_json::json!({"test": "parity"});
    let bytes = export(std::slice::from_ref(net), &pipeline, &card).unwrap();
    let mut policy =
        OnnxPolicy::from_bytes("parity", &bytes, &pipeline, &OnnxOptions::default()).unwrap();
    let shape = net.shape;
    let n = 5;
    let x = random_inputs(n, shape, 42);
    let candle = net
        .predict(&Tensor::from_slice(&x, (n, shape[0], shape[1], shape[2]), &Device::Cpu).unwrap())
        .unwrap()
        .to_vec2::<f32>()
        .unwrap();
    let ort = policy.infer_batch(&x, n).unwrap();
    let per = shape.iter().product::<usize>();
    let one = tactile::perception::Tensor::from_vec(shape, x[..per].to_vec()).unwrap();
    let single = policy.infer(&one).unwrap();
    let mut worst = 0.0f32;
    for (a, b) in candle.iter().zip(&ort) {
        for k in 0..3 {
            worst = worst.max((a[k] - b[k]).abs());
        }
    }
    for k in 0..3 {
        worst = worst.max((candle[0][k] - single[k]).abs());
    }
    let scale = candle.iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(scale > 1e-3, "outputs too small to compare: {scale}");
    assert!(
        worst <= 1e-5,
        "ONNX Runtime differs from candle by {worst} (outputs up to {scale})"
    );
}

fn grid(repr: Representation) -> PipelineConfig {
    PipelineConfig {
        mode: Mode::Fast,
        representation: repr,
        ..PipelineConfig::default()
    }
}

#[test]
fn sfe_mlp_matches() {
    check(
        &net(Repr::Hhd, Some(EncoderKind::Sfe), [8, 13, 18], 1),
        grid(Representation::Hhd),
    );
    check(
        &net(Repr::Sf, Some(EncoderKind::Sfe), [4, 13, 18], 2),
        grid(Representation::ShearField),
    );
}

#[test]
fn linear_map_matches() {
    check(
        &net(Repr::Sf, None, [4, 13, 18], 3),
        grid(Representation::ShearField),
    );
}

#[test]
fn cnn_matches() {
    check(
        &net(Repr::Tac, Some(EncoderKind::Cnn), [6, 40, 53], 4),
        grid(Representation::Tactile { rows: 40, cols: 53 }),
    );
}

#[test]
fn resnet18_with_batch_norm_matches() {
    check(
        &net(Repr::Hhd, Some(EncoderKind::Resnet), [8, 13, 18], 5),
        grid(Representation::Hhd),
    );
}

#[test]
fn dense_layer_is_x_w_transposed_plus_b() {
    let mut p = Params::new(9);
    let d: Dense = p.dense(2, 3).unwrap();
    let w = d.w.as_tensor().to_vec2::<f32>().unwrap();
    let b = d.b.as_tensor().to_vec1::<f32>().unwrap();
    let y = d
        .forward(&Tensor::new(&[[1.0f32, 2.0]], &Device::Cpu).unwrap())
        .unwrap()
        .to_vec2::<f32>()
        .unwrap();
    for k in 0..3 {
        let want = w[k][0] + 2.0 * w[k][1] + b[k];
        assert!((y[0][k] - want).abs() < 1e-6);
    }
}
