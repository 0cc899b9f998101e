//! The shipped models (`models/`, produced by `make train`): they honour
//! the model contract, name their preprocessing so a pipeline running
//! another one is refused, and do what they were trained to: a push along
//! a tool axis on a robot they never saw moves it along that axis, and no
//! push does not move it.

use std::path::PathBuf;

use nalgebra::Vector3;
use tactile::frame::{Frame, SensorId};
use tactile::perception::{Mode, Pipeline, PipelineConfig, Representation};
use tactile::policy::{OnnxOptions, OnnxPolicy, Policy, pipeline_for_model, read_metadata_props};
use tactile::sensor::TactileSensor;
use tactile_sim::synthetic::{
    Grasp, Mounting, SyntheticConfig, SyntheticGelSlim, Wrench, apply_wrench,
};

fn model(name: &str) -> (PathBuf, Vec<u8>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name);
    let bytes = std::fs::read(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (run `make train`)", path.display()));
    (path, bytes)
}

#[test]
fn the_default_policy_honours_the_contract_and_says_what_it_is() {
    let (path, bytes) = model("hhd-sfe-pt.onnx");
    let meta = read_metadata_props(&bytes).unwrap();
    assert_eq!(meta["tactile.representation"], "hhd");
    assert_eq!(meta["tactile.grid"], "13x18");
    assert_eq!(meta["tactile.preprocessing"], "fast");
    assert_eq!(meta["tactile.velocity_frame"], "tool");
    assert_eq!(meta["tactile.velocity_units"], "m/s");
    let card: serde_json::Value = serde_json::from_str(&meta["tactile.model_card"]).unwrap();
    assert_eq!(card["name"], "hhd-sfe-pt");
    assert_eq!(card["architecture"]["encoder"]["kind"], "sfe");
    assert!(
        card["training"]["val"]["loss"]
            .as_f64()
            .is_some_and(f64::is_finite)
    );
    assert!(card["time_s"].as_f64().is_some_and(|t| t > 0.0));
    assert_eq!(card["data"]["demonstrations"]["episodes"], 62);
    // The card beside the model is the one inside it.
    let beside: serde_json::Value =
        serde_json::from_slice(&std::fs::read(path.with_extension("json")).unwrap()).unwrap();
    assert_eq!(beside, card);

    let pipeline = pipeline_for_model(&meta, PipelineConfig::default());
    assert_eq!(
        (pipeline.mode, pipeline.representation),
        (Mode::Fast, Representation::Hhd)
    );
    let policy =
        OnnxPolicy::from_bytes("hhd-sfe-pt", &bytes, &pipeline, &OnnxOptions::default()).unwrap();
    assert_eq!(policy.contract().input_shape, [8, 13, 18]);
}

#[test]
fn a_pipeline_with_other_preprocessing_is_refused_by_name() {
    for name in ["hhd-sfe-pt.onnx", "linear-sf.onnx"] {
        let (_, bytes) = model(name);
        let meta = read_metadata_props(&bytes).unwrap();
        let mut pipeline = pipeline_for_model(&meta, PipelineConfig::default());
        pipeline.mode = Mode::Compat;
        let err = OnnxPolicy::from_bytes(name, &bytes, &pipeline, &OnnxOptions::default())
            .err()
            .unwrap_or_else(|| panic!("{name}: a compat pipeline must be refused"));
        match &err {
            tactile::Error::Model { field, reason, .. } => {
                assert_eq!(field, "tactile.preprocessing", "{err}");
                assert!(
                    reason.contains("fast") && reason.contains("compat"),
                    "{err}"
                );
            }
            other => panic!("{name}: wrong error {other}"),
        }
    }
}

/// The shipped model's answer to each of `PUSHES` (a 4 N push along a
/// tool axis, none, a 1 N push) on sensors fitted as on the panda (softer
/// gels, brighter light than the demonstration robot's), the sensors'
/// noise seeded with `seeds`.
fn answers_on_the_panda(seeds: (u64, u64)) -> Vec<Vector3<f64>> {
    let (_, bytes) = model("hhd-sfe-pt.onnx");
    let meta = read_metadata_props(&bytes).unwrap();
    let config = PipelineConfig {
        parallel: false,
        ..pipeline_for_model(&meta, PipelineConfig::default())
    };
    let mut policy =
        OnnxPolicy::from_bytes("hhd-sfe-pt", &bytes, &config, &OnnxOptions::default()).unwrap();
    let panda = tactile_sim::profile::Profile::by_name("panda").unwrap();
    let sensor = |side: SensorId, seed: u64| {
        let mut c = SyntheticConfig::new(side, seed);
        c.mounting = Mounting::for_side(side);
        c.gain.shear_px_per_n *= panda.sensor_gain;
        c.gain.dilation_px_per_n *= panda.sensor_gain;
        c.gain.torsion_rad_per_nm *= panda.sensor_gain;
        c.lighting = panda.lighting;
        SyntheticGelSlim::new(c).unwrap()
    };
    let grasp = Grasp {
        grip_force_n: 20.0,
        finger_separation_m: 0.04,
    };
    let mut answers = Vec::new();
    for &(push, force_n) in &PUSHES {
        let (mut left, mut right) = (
            sensor(SensorId::Left, seeds.0),
            sensor(SensorId::Right, seeds.1),
        );
        let mut pipeline = Pipeline::new(config).unwrap();
        let (mut l, mut r) = (
            Frame::blank(SensorId::Left, 320, 427),
            Frame::blank(SensorId::Right, 320, 427),
        );
        let mut press = |force: Vector3<f64>, l: &mut Frame, r: &mut Frame| {
            let torque = Vector3::zeros();
            apply_wrench(&mut left, &mut right, &grasp, &Wrench { force, torque });
            left.read_into(l).unwrap();
            right.read_into(r).unwrap();
        };
        press(Vector3::zeros(), &mut l, &mut r);
        pipeline.set_base(SensorId::Left, &l.image).unwrap();
        pipeline.set_base(SensorId::Right, &r.image).unwrap();
        press(push * force_n, &mut l, &mut r);
        let v = policy
            .infer(pipeline.process(&l.image, &r.image).unwrap())
            .unwrap();
        answers.push(Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64));
    }
    answers
}

/// Each push: its direction and force (N).
const PUSHES: [(Vector3<f64>, f64); 6] = [
    (Vector3::new(1.0, 0.0, 0.0), 4.0),
    (Vector3::new(-1.0, 0.0, 0.0), 4.0),
    (Vector3::new(0.0, 0.0, 1.0), 4.0),
    (Vector3::new(0.0, -1.0, 0.0), 4.0),
    (Vector3::new(1.0, 0.0, 0.0), 0.0),
    (Vector3::new(1.0, 0.0, 0.0), 1.0),
];

/// The demonstration robot's damping: the viscous law v = f / B.
const DAMPING_NS_PER_M: f64 = 30.0;

/// A push along a tool axis on a robot the model never saw moves it along
/// that axis, at about the speed the demonstrations' viscous law gives,
/// and no push does not move it. The bounds are the figures measured
/// below with a margin of 1.5x (their spread over sensor-noise seeds is
/// well inside it).
#[test]
fn the_default_policy_follows_a_push_on_a_robot_it_never_saw() {
    let answers = answers_on_the_panda((11, 12));
    for (&(push, force_n), v) in PUSHES.iter().zip(&answers) {
        eprintln!(
            "push {force_n} N along {:?}: v = {:?} ({:.4} m/s, law {:.4}, angle {:.2} deg)",
            push.as_slice(),
            v.as_slice(),
            v.norm(),
            force_n / DAMPING_NS_PER_M,
            v.angle(&push).to_degrees()
        );
    }
    // One gain over the 4 N pushes, fitted by least squares along each
    // push: measured 1.277 here, 1.260-1.277 over five seeds (11..52).
    let (mut along, mut law_sq) = (0.0, 0.0);
    for (&(push, force_n), v) in PUSHES.iter().zip(&answers).filter(|((_, f), _)| *f == 4.0) {
        let law = force_n / DAMPING_NS_PER_M;
        along += v.dot(&push) * law;
        law_sq += law * law;
        // Measured <= 6.3 deg here, <= 9.2 deg over the five seeds.
        let angle = v.angle(&push).to_degrees();
        assert!(
            angle < 10.0,
            "push {push:?}: velocity {v:?}, {angle:.1} deg off"
        );
    }
    let gain = along / law_sq;
    assert!(
        (gain - 1.27).abs() < 0.04,
        "gain over the viscous law {gain:.3}"
    );
    // 1 N: faster per newton than 4 N (the policy is not linear in force):
    // measured 1.69 times the law here, 1.68-1.74 over the seeds.
    let (push, force_n) = PUSHES[5];
    let gain_1n = answers[5].dot(&push) / (force_n / DAMPING_NS_PER_M);
    assert!((gain_1n - 1.70).abs() < 0.1, "1 N: gain {gain_1n:.3}");
    assert!(
        answers[5].angle(&push).to_degrees() < 10.0,
        "1 N: {:?}",
        answers[5]
    );
    // Nobody pushing: measured 0.0072 m/s here (sensor noise), 0.0016-0.0072
    // over the seeds.
    assert!(answers[4].norm() < 0.011, "at rest: {:?}", answers[4]);
}
