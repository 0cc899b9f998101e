//! The shipped models (`models/`, produced by `make train`): they honour
//! the model contract, name their preprocessing so a pipeline running
//! another one is refused, and do what they were trained to: a push along
//! a tool axis on a robot they never saw moves it along that axis, and no
//! push does not move it.

use std::path::PathBuf;

use nalgebra::Vector3;
use tactile::perception::{Mode, PipelineConfig, Representation};
use tactile::policy::{
    LoadOptions, OnnxOptions, OnnxPolicy, Policy, load, pipeline_for_model, read_metadata_props,
};
use tactile_sim::{Operator, Profile, WorldConfig, run_closed_loop};
use tactile_training::recipe::SHIPPED;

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
    // Made by the shipped recipe, which `make train` runs.
    assert_eq!(card["data"]["demonstrations"]["episodes"], SHIPPED.episodes);
    let demos = &card["data"]["demonstrations"]["config"];
    assert_eq!(
        serde_json::from_value::<[f64; 2]>(demos["effort_n"].clone()).ok(),
        Some(SHIPPED.effort_n)
    );
    assert_eq!(
        serde_json::from_value::<(f64, f64)>(demos["pauses"].clone()).ok(),
        Some(SHIPPED.pauses)
    );
    assert_eq!(
        card["training"]["ensemble"]["members"].as_u64(),
        Some(SHIPPED.members)
    );
    assert_eq!(
        card["training"]["config"]["filter_factor"].as_f64(),
        Some(f64::from(SHIPPED.filter_factor))
    );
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

/// Each push along a tool axis, N (the last: nobody pushing).
const PUSHES: [[f64; 3]; 6] = [
    [4.0, 0.0, 0.0],
    [-4.0, 0.0, 0.0],
    [0.0, 4.0, 0.0],
    [0.0, -4.0, 0.0],
    [0.0, 0.0, 4.0],
    [0.0, 0.0, 0.0],
];

/// The demonstration robot's damping: the viscous law v = f / B.
const DAMPING_NS_PER_M: f64 = 30.0;

/// Seconds of each push.
const SECONDS: f64 = 2.0;

/// A push along a tool axis on a robot the model never saw (the Panda:
/// softer gels, brighter light, its own limits), in the world it is
/// deployed in (creep, hysteresis, lever arms, camera noise), moves the
/// robot along that push by about the distance the viscous law gives,
/// and no push does not move it. Bounds: the figures measured below with
/// a margin of about 1.5x.
///
/// The shipped recipe's model reads the realistic gel, not the ideal
/// one: on the ideal sensor a static 4 N press along tool -y read 0.017
/// m/s (the law: 0.133) and one along -x turned 26° (2026-12-18), while in
/// this world both yield as the reference does (docs/src/training.md).
#[test]
fn the_default_policy_follows_a_push_on_a_robot_it_never_saw() {
    let (path, _) = model("hhd-sfe-pt.onnx");
    let profile = Profile::by_name("panda").unwrap();
    for force in PUSHES {
        let loaded = load(&path, &LoadOptions::default()).unwrap();
        let push = Vector3::from(force);
        let config = WorldConfig::new(
            profile.clone(),
            Operator::Push { force_tool: push },
            loaded.pipeline,
        );
        let report = run_closed_loop(config, loaded.policy, SECONDS).unwrap();
        let moved = Vector3::from(report.final_position) - Vector3::from(report.start_position);
        eprintln!(
            "push {force:?} N: moved {:?} m ({:.4} m), peak {:.3} m/s",
            moved.as_slice(),
            moved.norm(),
            report.max_speed
        );
        assert!(report.faults.is_empty(), "{force:?}: {:?}", report.faults);
        if push.norm() == 0.0 {
            // Measured: not at all (2026-12-18).
            assert!(moved.norm() < 0.005, "at rest: moved {moved:?}");
            continue;
        }
        let along = profile.robot.tool_to_base * push.normalize();
        // Measured within 6.3 degrees (+x) of the push (2026-12-18).
        let angle = moved.angle(&along).to_degrees();
        assert!(
            angle < 10.0,
            "{force:?}: moved {moved:?}, {angle:.1} deg off"
        );
        // Measured 0.74 (+z) to 0.95 of the law's f / B x t (the robot's
        // acceleration limit and the gel's take-up are the rest; 2026-12-18);
        // the reference viscous policy 0.78-0.86 along x and y.
        let law = push.norm() / DAMPING_NS_PER_M * SECONDS;
        let ratio = moved.dot(&along) / law;
        assert!(
            (0.6..1.4).contains(&ratio),
            "{force:?}: {ratio:.2} of the viscous law's distance"
        );
    }
}
