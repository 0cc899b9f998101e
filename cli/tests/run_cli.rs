//! `tactile run`: closed loop in the simulated world, as tools call it.

use std::process::{Command, Output};

use serde_json::Value;

fn tactile(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tactile"))
        .args(args)
        .output()
        .expect("run tactile")
}

fn json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn a_push_run_reports_the_contract_fields_and_moves_along_tool_x() {
    // gantry3d: tool x is base y.
    let report = json(&tactile(&[
        "run",
        "--embodiment",
        "sim:gantry3d",
        "--push",
        "3,0,0",
        "--seconds",
        "1.0",
        "--mode",
        "fast",
        // The realistic world (the default), where the shipped policy
        // qualifies.
        "--json",
    ]));
    for key in [
        "ticks",
        "missed_deadlines",
        "final_position",
        "max_speed",
        "tick_p99_us",
        "faults",
    ] {
        assert!(!report[key].is_null(), "missing {key}: {report}");
    }
    assert_eq!(report["ticks"], 20, "20 Hz for 1 s");
    // Without --policy the shipped, learned policy runs, in its own mode.
    let policy = report["policy"].as_str().unwrap();
    assert!(policy.ends_with("models/hhd-sfe-pt.onnx"), "{policy}");
    assert_eq!(report["mode"], "fast");
    let start: Vec<f64> = serde_json::from_value(report["start_position"].clone()).unwrap();
    let end: Vec<f64> = serde_json::from_value(report["final_position"].clone()).unwrap();
    assert!(
        end[1] - start[1] > 0.02,
        "moved along base y: {start:?} -> {end:?}"
    );
    // Across the push: measured 4.8 mm (x -2.2, z -4.3 mm; 2026-12-18,
    // 66 mm along it), bound 1.5x.
    let across = (end[0] - start[0]).hypot(end[2] - start[2]);
    assert!(across < 0.0075, "{across} m across: {start:?} -> {end:?}");
    // The Panda's derived operating speed (profiles/panda.toml).
    assert!(report["max_speed"].as_f64().unwrap() <= 0.415 + 1e-9);
    assert_eq!(report["faults"], serde_json::json!([]));
    assert!(report["flight_log"].is_null(), "no fault, no flight log");
}

#[test]
fn a_stale_sensor_fault_is_reported_with_its_stopping_time_and_flight_log() {
    let dir = std::env::temp_dir().join(format!("tactile-flight-{}", std::process::id()));
    let path = dir.join("log.json");
    let report = json(&tactile(&[
        "run",
        "--flight-log",
        path.to_str().unwrap(),
        "--embodiment",
        "sim:panda",
        "--push",
        "0,0,-3",
        "--seconds",
        "1.0",
        "--mode",
        "fast",
        "--fault",
        "stale-sensor@0.6",
        "--seed",
        "3",
        "--json",
    ]));
    let fault = &report["faults"][0];
    assert_eq!(fault["kind"], "stale-sensor");
    assert_eq!(fault["at_s"], 0.6);
    let ms = fault["stopped_within_ms"].as_f64().expect("stopped");
    assert!(ms <= 100.0, "stopped after {ms} ms");
    // The flight log shows the last frame, the ramp and the stop.
    assert_eq!(report["flight_log"], path.to_str().unwrap());
    let log: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(log["hold"], "stale");
    let records = log["records"].as_array().unwrap();
    let last = records.last().unwrap();
    assert_eq!(last["sent"], "stop");
    assert_eq!(last["hold"], "stale");
    let capture = |r: &Value| r["capture_ns"].as_u64().unwrap();
    let newest_frame = records.iter().map(capture).max().unwrap();
    // The stop came more than 60 ms (the staleness limit) after the newest
    // frame, and within the 100 ms the fault report says.
    let after = last["now_ns"].as_u64().unwrap() - newest_frame;
    assert!(
        after > 60_000_000 && after < 60_000_000 + 110_000_000,
        "{after} ns"
    );
    let moving = records
        .iter()
        .filter(|r| r["hold"] == "none" && r["sent"] == "delta_pose")
        .count();
    assert!(moving > 10, "{moving} moving ticks before the stop");
}

#[test]
fn bad_arguments_are_one_clear_line() {
    for (args, needle) in [
        (
            vec!["run", "--embodiment", "sim:ur5", "--push", "1,0,0"],
            "gantry3d",
        ),
        (
            vec!["run", "--embodiment", "panda", "--push", "1,0,0"],
            "sim:PROFILE",
        ),
        (
            vec!["run", "--embodiment", "sim:panda", "--push", "1,0"],
            "three",
        ),
        (
            vec!["run", "--embodiment", "sim:panda", "--goal", "9,9,9"],
            "outside",
        ),
        (vec!["run", "--embodiment", "sim:panda"], "--push"),
        (
            vec![
                "run",
                "--embodiment",
                "sim:panda",
                "--push",
                "1,0,0",
                "--fault",
                "gremlins@1",
            ],
            "stale-sensor",
        ),
        (
            vec![
                "run",
                "--embodiment",
                "sim:panda",
                "--push",
                "1,0,0",
                "--policy",
                "/nonexistent.onnx",
            ],
            "/nonexistent.onnx",
        ),
    ] {
        let out = tactile(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}
