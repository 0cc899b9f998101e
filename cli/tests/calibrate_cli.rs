//! `tactile calibrate` as a user runs it: a simulated robot whose sensors
//! are turned and softer than the reference, the guided procedure's lines,
//! the file it writes, and a closed-loop trial from that file.

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn tactile(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tactile"))
        .args(args)
        .output()
        .expect("run tactile")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "tactile-calibrate-cli-{}-{name}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn calibrate_finds_a_turned_softer_sensor_and_writes_it_into_the_file() {
    let dir = scratch("duaro1");
    let out = dir.join("duaro1-calibrated.toml");
    let out_s = out.to_str().unwrap();
    let run = tactile(&[
        "calibrate",
        "--embodiment",
        "sim:duaro1",
        "--sim-turn-deg",
        "90,-45",
        "--sim-gain",
        "1.5",
        "--out",
        out_s,
    ]);
    ok(&run);
    // The person was told what to do, step by step.
    let said = String::from_utf8_lossy(&run.stderr);
    for line in [
        "step 1/3: Hang the 1.000 kg weight",
        "step 2/3: Push the object towards",
        "step 3/3: Push the object towards",
        "good enough: left turn",
        "wrote ",
    ] {
        assert!(said.contains(line), "{line:?} missing from:\n{said}");
    }
    // The file reads back, and the controller will apply what was found:
    // the truth (90 deg, -45 deg, gain 1.5) within the acceptance bounds.
    let check: Value =
        serde_json::from_str(&ok(&tactile(&["profile", "check", out_s, "--json"]))).unwrap();
    let sensors = check["sensors"].as_array().unwrap();
    for (sensor, truth_deg) in sensors.iter().zip([90.0f64, -45.0]) {
        let turn = sensor["rotation_rad"].as_f64().unwrap().to_degrees();
        let gain = sensor["gain"].as_f64().unwrap();
        assert!((turn - truth_deg).abs() < 3.0, "{sensor}");
        assert!((gain - 1.5).abs() < 0.075, "{sensor}");
    }
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.starts_with("# Calibrated by `tactile calibrate`"),
        "{text}"
    );
    assert!(text.contains("gain 1.") && text.contains(" ± "), "{text}");
    // A trial from the calibrated file reaches its goal.
    let eval: Value = serde_json::from_str(&ok(&tactile(&[
        "eval",
        "--embodiment",
        &format!("sim:{out_s}"),
        "--goal",
        "0",
        "--trials",
        "1",
        "--json",
    ])))
    .unwrap();
    assert_eq!(eval["aggregate"]["success_rate"], 1.0, "{eval}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn calibrate_refuses_what_it_cannot_do() {
    let dir = scratch("refusals");
    let out = dir.join("x.toml");
    let out_s = out.to_str().unwrap();
    for (args, says) in [
        (
            vec!["--embodiment", "gcode:/dev/null"],
            "calibration runs on simulated robots",
        ),
        (
            vec!["--embodiment", "sim:panda", "--weight-kg=-1"],
            "must be positive",
        ),
        (
            vec!["--embodiment", "sim:panda", "--sim-turn-deg", "90"],
            "expected two finite numbers",
        ),
    ] {
        let mut all = vec!["calibrate", "--out", out_s];
        all.extend(args);
        let run = tactile(&all);
        assert!(!run.status.success());
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(err.contains(says), "{says:?} not in {err}");
    }
    assert!(!out.exists(), "nothing is written when calibration fails");
    let _ = std::fs::remove_dir_all(&dir);
}
