//! `tactile eval`: the closed-loop task with metrics, recordings and pictures.

use std::process::Command;

use serde_json::Value;
use tactile::record::Recording;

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
