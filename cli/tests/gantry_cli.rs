//! `tactile gantry` and `tactile run --embodiment gcode:PORT` against
//! OctoPrint's virtual printer behind a pty (a separate process).

#[path = "../../sdk/tests/gcode_common/mod.rs"]
mod gcode_common;

use std::process::{Command, Output};

use gcode_common::VirtualPrinter;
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

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().expect("array");
    [0, 1, 2].map(|i| a[i].as_f64().expect("number"))
}

#[test]
fn jog_into_the_box_then_a_closed_loop_push_moves_the_gantry_along_tool_x() {
    let vp = VirtualPrinter::start(&[]);
    // The virtual printer starts at the origin, outside the gantry3d box:
    // the jog may approach the box (to its centre).
    let jog = json(&tactile(&[
        "gantry",
        &vp.path,
        "--jog",
        "110,110,100",
        "--feed",
        "6000",
        "--json",
    ]));
    let at = vec3(&jog["position_m"]);
    for (got, want) in at.iter().zip([0.11, 0.11, 0.10]) {
        assert!((got - want).abs() < 1e-6, "{jog}");
    }
    assert_eq!(vec3(&jog["commanded_m"]), at);
    // The same closed loop as sim:gantry3d, on the printer: a 1 N push
    // along tool x (base y on the gantry3d) with the reference policy.
    let spec = format!("gcode:{},cadence_ms=50,window=3", vp.path);
    // A flight log (if a fault stopped the gantry) goes to the temp dir.
    let log =
        std::env::temp_dir().join(format!("tactile-gantry-flight-{}.json", std::process::id()));
    let run = json(&tactile(&[
        "run",
        "--flight-log",
        log.to_str().unwrap(),
        "--embodiment",
        &spec,
        "--push",
        "1,0,0",
        "--seconds",
        "1.5",
        "--policy",
        "reference",
        "--mode",
        "fast",
        "--json",
    ]));
    assert_eq!(run["embodiment"], format!("gcode:{}", vp.path));
    let (start, end) = (vec3(&run["start_position"]), vec3(&run["final_position"]));
    assert!((start[1] - 0.11).abs() < 1e-6, "{run}");
    // How far depends on perception's rate: 34 mm idle, 12-22 mm with both
    // cores busy, under 10 mm at worst (2026-12-17). Reported; the test asks that the
    // push moved the gantry along base y and nowhere else.
    let moved = end[1] - start[1];
    eprintln!("moved {:.1} mm along base y", moved * 1e3);
    assert!(moved > 0.003, "moved along base y: {run}");
    assert!((end[0] - start[0]).abs() < 0.005, "{run}");
    assert!((end[2] - start[2]).abs() < 0.005, "{run}");
    assert_eq!(run["left_workspace"], false);
    assert!(run["ticks"].as_u64().unwrap_or(0) >= 25, "{run}");
    // The printer received the motion as numbered moves, mostly along Y.
    let got = vp.received();
    let axis_sum = |axis: char| -> f64 {
        got.iter()
            .filter(|l| l.contains(" G1 "))
            .filter_map(|l| {
                let at = l.find(&format!(" {axis}"))? + 2;
                l[at..].split([' ', '*']).next()?.parse::<f64>().ok()
            })
            .sum()
    };
    let (dx, dy) = (axis_sum('X') - 110.0, axis_sum('Y') - 110.0);
    assert!(
        dy > 10.0 && dx.abs() < 5.0,
        "dx {dx} mm, dy {dy} mm: {got:?}"
    );
}

#[test]
fn bad_gcode_specs_and_ports_are_reported_on_one_line() {
    let out = tactile(&[
        "run",
        "--embodiment",
        "gcode:/dev/tactile-no-such-port",
        "--push",
        "1,0,0",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.starts_with("tactile: error: connecting to /dev/tactile-no-such-port"),
        "{err}"
    );
    let out = tactile(&[
        "run",
        "--embodiment",
        "gcode:/dev/null,window=9",
        "--push",
        "1,0,0",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("window"), "{err}");
    let out = tactile(&["gantry", "/dev/null", "--jog", "1,2", "--feed", "100"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--jog"), "{err}");
}

/// `tactile gantry` jogging the printer `settings` describe to the box's
/// centre: what it printed on stderr (it must succeed).
fn jog_stderr(settings: &[(&str, &str)]) -> String {
    let vp = VirtualPrinter::start(settings);
    let out = tactile(&[
        "gantry",
        &vp.path,
        "--jog",
        "110,110,100",
        "--feed",
        "6000",
        "--json",
    ]);
    json(&out);
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn firmware_without_the_emergency_parser_is_warned_about_on_stderr() {
    let err = jog_stderr(&[("capabilities", r#"{"EMERGENCY_PARSER": false}"#)]);
    assert!(
        err.starts_with("tactile: warn: ")
            && err.contains("no emergency parser")
            && err.contains("EMERGENCY_PARSER"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    // With it, nothing is said.
    assert_eq!(jog_stderr(&[]), "");
}
