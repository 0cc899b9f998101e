//! `tactile eval`: the closed-loop task with metrics, recordings and pictures.

use std::process::Command;

use nalgebra::Vector3;
use serde_json::Value;
use tactile::record::Recording;
use tactile_sim::{GoalSeeking, GraspedObject};

fn tactile(args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_tactile"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn eval_reports_metrics_records_trials_and_draws_them() {
    let dir = std::env::temp_dir().join(format!("tactile-eval-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let report = tactile(&[
        "eval",
        "--embodiment",
        "sim:duaro1",
        "--goal",
        "1",
        "--trials",
        "2",
        "--seconds",
        "4",
        "--mode",
        "fast",
        "--policy",
        "reference",
        "--out",
        d,
        "--json",
    ]);
    let trials = report["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2);
    for key in [
        "frechet_m",
        "rmse_m",
        "path_inefficiency",
        "resistive_force_n",
        "duration_s",
        "success",
    ] {
        assert!(trials[0].get(key).is_some(), "trial has {key}");
        assert!(
            report["aggregate"].get(key).is_some() || key == "success",
            "aggregate has {key}"
        );
    }
    assert_eq!(report["aggregate"]["trials"], 2);
    // Without --operator and --object: the typical operator, the default
    // object, and the report says so.
    assert!(
        report["operator"]["seed"].is_null(),
        "{}",
        report["operator"]
    );
    assert_eq!(report["operator"]["stiffness_n_per_m"], 60.0);
    assert_eq!(report["operator"]["max_force_n"], 8.0);
    assert_eq!(report["operator"]["release"]["style"], "within");
    assert!(report["object"]["index"].is_null());
    assert_close(
        &report["object"]["mass_kg"],
        GraspedObject::default().mass_kg,
    );
    assert_eq!(
        report["aggregate"]["success_rate"], 1.0,
        "the reference policy reaches the goal: {report}"
    );
    // The trajectory file is the input of `tactile metrics`, which agrees.
    let metrics = tactile(&["metrics", dir.join("trial0.json").to_str().unwrap()]);
    assert_eq!(metrics["frechet_m"], trials[0]["frechet_m"]);
    assert_eq!(metrics["success"], trials[0]["success"]);
    // Each trial is recorded, with frames and robot state.
    let rec = Recording::open(dir.join("trial1.mcap")).unwrap();
    assert!(rec.truncated.is_none());
    assert!(
        rec.frames[0].len() >= 100 && rec.twists.len() >= 150,
        "{} frames",
        rec.frames[0].len()
    );
    // Pictures a person would rather look at.
    for svg in ["trajectories.svg", "metrics.svg"] {
        let text = std::fs::read_to_string(dir.join(svg)).unwrap();
        assert!(text.starts_with("<svg") && text.len() > 2000, "{svg}");
    }
    let fields = std::fs::read(dir.join("trial0_fields.png")).unwrap();
    assert!(
        fields.starts_with(b"\x89PNG") && fields.len() > 100_000,
        "the quiver picture"
    );
    let table = std::fs::read_to_string(dir.join("metrics.svg")).unwrap();
    assert!(table.contains("Fréchet"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `v` is `x` as JSON carries it (serde_json parses a float to within an
/// ulp or so).
fn assert_close(v: &Value, x: f64) {
    let got = v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"));
    assert!((got - x).abs() <= 1e-12 * x.abs(), "{got} against {x}");
}

#[test]
fn eval_takes_a_drawn_operator_and_an_evaluation_object() {
    let report = tactile(&[
        "eval",
        "--embodiment",
        "sim:gantry3d",
        "--goal",
        "2",
        "--trials",
        "1",
        "--seconds",
        "2",
        "--seed",
        "4",
        "--operator",
        "3",
        "--object",
        "1",
        "--mode",
        "fast",
        "--policy",
        "reference",
        "--json",
    ]);
    let goal: Vec<f64> = serde_json::from_value(report["goal"].clone()).unwrap();
    let drawn = GoalSeeking::draw(Vector3::from_column_slice(&goal), 3);
    let op = &report["operator"];
    assert_eq!(op["seed"], 3);
    assert_close(&op["stiffness_n_per_m"], drawn.stiffness_n_per_m);
    assert_close(&op["damping_n_s_per_m"], drawn.damping_n_s_per_m);
    assert_close(&op["max_force_n"], drawn.max_force_n);
    assert_close(&op["reaction_delay_s"], drawn.reaction_delay_s);
    assert_close(&op["noise_n"], drawn.noise_n);
    assert_close(&op["release_radius_m"], drawn.release_radius_m);
    assert_close(&op["lateral_gain_n_per_m"], drawn.lateral_gain_n_per_m);
    let release = serde_json::to_value(drawn.release).unwrap();
    assert_eq!(op["release"]["style"], release["style"]);
    for key in ["speed_mps", "dwell_s"] {
        if let Some(x) = release[key].as_f64() {
            assert_close(&op["release"][key], x);
        }
    }
    match drawn.regrab_radius_m {
        Some(r) => assert_close(&op["regrab_radius_m"], r),
        None => assert!(op["regrab_radius_m"].is_null()),
    }
    assert_eq!(op["goal"], report["goal"]);
    let object = GraspedObject::evaluation(1);
    assert_eq!(report["object"]["index"], 1);
    assert_close(&report["object"]["mass_kg"], object.mass_kg);
    assert_close(&report["object"]["friction"], object.friction);
    assert_eq!(report["trials"][0]["seed"], 4);
    assert!(report["trials"][0]["frechet_m"].as_f64().unwrap() >= 0.0);
    // An object that does not exist is refused, naming the range.
    let k = GraspedObject::EVALUATION.to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_tactile"))
        .args([
            "eval",
            "--embodiment",
            "sim:panda",
            "--goal",
            "0",
            "--object",
            &k,
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("evaluation objects are 0 to"), "{err}");
}

#[test]
fn eval_refuses_the_demonstration_robot_and_bad_goals() {
    for (args, needle) in [
        (
            vec!["eval", "--embodiment", "sim:lbr_med_viscous", "--goal", "0"],
            "demonstration robot",
        ),
        (
            vec!["eval", "--embodiment", "sim:panda", "--goal", "3"],
            "3",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_tactile"))
            .args(&args)
            .output()
            .unwrap();
        assert!(!out.status.success());
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(needle),
            "{args:?}"
        );
    }
}

/// `--policy reference` reads forces for the trial's own object: built for
/// the default object's contact patch, it misread the screwdriver's lever
/// couple as a push along another axis and ran the Panda 0.21 m off its
/// line, away from goal 0 (docs/src/world/grasp.md). For the object's
/// patch it reaches the goal (measured 1.05 s, Fréchet 28 mm).
#[test]
fn the_reference_policy_reads_forces_for_the_trials_object() {
    let report = tactile(&[
        "eval",
        "--embodiment",
        "sim:panda",
        "--goal",
        "0",
        "--trials",
        "1",
        "--seconds",
        "3",
        "--object",
        "1",
        "--policy",
        "reference",
        "--json",
    ]);
    let trial = &report["trials"][0];
    assert_eq!(trial["success"], true, "{trial}");
    assert!(trial["frechet_m"].as_f64().unwrap() < 0.06, "{trial}");
}

/// The HIL replay through the tools a user runs: `tactile eval --out`
/// records a closed loop in the realistic world (every nuisance on), and
/// `tactile replay` of that recording through the same model gives the
/// loop's own answers for every frame pair (measured: exactly, on an 8 s
/// gantry trial, 235 pairs; 2026-12-24). The robot's twist lags what the
/// policy said (shaping, latency, the firmware's moves): that comparison is
/// finite and not exact (RMSE 0.021 m/s, cosine 0.77, there).
#[test]
fn a_replay_of_an_eval_recording_gives_the_loops_answers() {
    let dir = std::env::temp_dir().join(format!("tactile-eval-replay-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    tactile(&[
        "eval",
        "--embodiment",
        "sim:gantry3d",
        "--goal",
        "1",
        "--trials",
        "1",
        "--seconds",
        "3",
        "--out",
        d,
        "--json",
    ]);
    let recording = dir.join("trial0.mcap");
    // The loop's answers, one per perceived pair, as the recording holds them.
    let answers = Recording::open(&recording).unwrap().policy_twists.len() as u64;
    let replay = tactile(&[
        "replay",
        recording.to_str().unwrap(),
        "--policy",
        "hhd-sfe-pt",
        "--fast",
        "--json",
    ]);
    std::fs::remove_dir_all(&dir).ok();
    let n = replay["frames"].as_u64().unwrap();
    // 3 s at the 29 pairs/s of the 8 s trial above (235): about 88 pairs.
    assert!(n > 50, "{replay}");
    assert_eq!(n, answers, "every recorded pair replayed: {replay}");
    assert_eq!(replay["policy_compared"].as_u64(), Some(n), "{replay}");
    let max = replay["policy_max_error"].as_f64().unwrap();
    assert!(max <= 1e-6, "the replay differs from the loop by {max} m/s");
    let rmse = replay["velocity_rmse"].as_f64().unwrap();
    assert!(rmse.is_finite() && rmse > 0.0, "{replay}");
}
