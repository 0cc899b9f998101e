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

/// Open loop on sensors fitted as on the panda (softer gels, brighter
/// light than the demonstration robot's): pushes of 4 N along each tool
/// axis give velocities along that axis.
#[test]
fn the_default_policy_follows_a_push_on_a_robot_it_never_saw() {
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
    for (axis, push) in [
        Vector3::x(),
        -Vector3::x(),
        Vector3::z(),
        -Vector3::y(),
        Vector3::x() * 0.0,
        Vector3::x() * 0.25,
    ]
    .into_iter()
    .enumerate()
    {
        let (mut left, mut right) = (sensor(SensorId::Left, 11), sensor(SensorId::Right, 12));
        let mut pipeline = Pipeline::new(config).unwrap();
        let (mut l, mut r) = (
            Frame::blank(SensorId::Left, 320, 427),
            Frame::blank(SensorId::Right, 320, 427),
        );
        apply_wrench(
            &mut left,
            &mut right,
            &grasp,
            &Wrench {
                force: Vector3::zeros(),
                torque: Vector3::zeros(),
            },
        );
        left.read_into(&mut l).unwrap();
        right.read_into(&mut r).unwrap();
        pipeline.set_base(SensorId::Left, &l.image).unwrap();
        pipeline.set_base(SensorId::Right, &r.image).unwrap();
        let force = push * 4.0;
        apply_wrench(
            &mut left,
            &mut right,
            &grasp,
            &Wrench {
                force,
                torque: Vector3::zeros(),
            },
        );
        left.read_into(&mut l).unwrap();
        right.read_into(&mut r).unwrap();
        let v = policy
            .infer(pipeline.process(&l.image, &r.image).unwrap())
            .unwrap();
        let v = Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64);
        eprintln!("push {axis} {push:?}: v = {v:?} ({:.3} m/s)", v.norm());
        if push.norm() == 0.0 {
            // Nobody pushing: the robot stays put (within sensor noise).
            assert!(v.norm() < 0.01, "at rest: {v:?}");
            continue;
        }
        let cosine = v.dot(&push) / (v.norm() * push.norm());
        assert!(
            cosine > 0.9,
            "push {push:?}: velocity {v:?}, cosine {cosine}"
        );
        // The demonstration robot's law: 4 N / 30 N s/m = 0.13 m/s.
        let law = 4.0 * push.norm() / 30.0;
        assert!(
            v.norm() > 0.4 * law && v.norm() < 2.5 * law,
            "push {push:?}: speed {}",
            v.norm()
        );
    }
}
