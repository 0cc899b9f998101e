//! `tactile profile` and description files in runs, as users call them.

mod common;

#[path = "../../sdk/tests/gcode_common/mod.rs"]
mod gcode_common;

use std::path::{Path, PathBuf};

use common::{ok, tactile};

use serde_json::Value;

/// Held by the demo (which keeps both cores busy) and the gantry run
/// (which runs in real time and needs its frames on time), so the one does
/// not starve the other: under the demo, the gantry's perception fell to 7
/// of 30 frames, every answer stale, and the robot never moved.
static CPU_HEAVY_OR_REAL_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn shipped(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../profiles/{name}.toml"));
    std::fs::read_to_string(path).unwrap()
}

/// A scratch folder for this test.
fn scratch(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("tactile-profile-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The panda file with `extra` appended (a [shaping] section) in place of
/// its own [shaping] (the shipped file states the robot's derived limits),
/// written.
fn panda_with(dir: &Path, extra: &str) -> PathBuf {
    let path = dir.join("panda-mine.toml");
    std::fs::write(&path, without_shaping(&shipped("panda")) + extra).unwrap();
    path
}

/// `text` without its [shaping] table (up to the next table header).
fn without_shaping(text: &str) -> String {
    let mut out = String::new();
    let mut skipping = false;
    for line in text.lines() {
        if line.starts_with('[') {
            skipping = line.trim() == "[shaping]";
        }
        if !skipping {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

#[test]
fn show_prints_the_shipped_file() {
    for name in ["panda", "gantry3d", "lbr_med", "duaro1", "lbr_med_viscous"] {
        assert_eq!(
            ok(&tactile(&["profile", "show", name])),
            shipped(name),
            "{name}"
        );
    }
    let out = tactile(&["profile", "show", "ur5"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("panda"));
}

#[test]
fn check_prints_the_derived_operating_limits_and_the_mounting() {
    let dir = scratch("check");
    // Shaping caps above the Panda's speed (1.7 m/s) and below its
    // acceleration (13 m/s^2): the operating limit is the tighter of each.
    let path = dir.join("panda-turned.toml");
    let text = without_shaping(&shipped("panda")).replacen(
        "rotation = \"0 deg\"",
        "rotation = \"30 deg\"",
        1,
    );
    let shaping = "\n[shaping]\nmax_speed = \"2 m/s\"\nmax_accel = \"500 mm/s^2\"\n";
    std::fs::write(&path, text + shaping).unwrap();
    let file = path.to_str().unwrap();
    let report: Value =
        serde_json::from_str(&ok(&tactile(&["profile", "check", file, "--json"]))).unwrap();
    assert_eq!(report["valid"], true);
    let robot = &report["robot"]["limits"];
    let shaping = &report["shaping"]["limits"];
    let operating = &report["operating_limits"];
    for key in ["max_speed", "max_accel", "max_jerk"] {
        let want = robot[key]
            .as_f64()
            .unwrap()
            .min(shaping[key].as_f64().unwrap());
        assert_eq!(operating[key].as_f64().unwrap(), want, "{key}: {report}");
    }
    assert_eq!(operating["max_speed"], 1.7);
    assert_eq!(operating["max_accel"], 0.5);
    // The default shaping's jerk (100 m/s^3) under the Panda's 6500.
    assert_eq!(operating["max_jerk"], 100.0);
    assert_eq!(report["sensors"][0]["rotation_rad"], 30f64.to_radians());
    assert_eq!(report["sensors"][1]["gain"], 1.0);
    let text = ok(&tactile(&["profile", "check", file]));
    assert!(
        text.contains("operating limits (min of robot and shaping): speed 1.7 m/s, accel 0.5 m/s^2, jerk 100 m/s^3"),
        "{text}"
    );
    assert!(
        text.contains(
            "sensor left: no source (simulated), 320x427 images; mounting rotation 30.000 deg"
        ),
        "{text}"
    );
    // A malformed file: the error names the file, line and key.
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        shipped("panda").replacen("\"13 m/s^2\"", "\"13 m/s\"", 1),
    )
    .unwrap();
    let line = shipped("panda")
        .lines()
        .position(|l| l.contains("\"13 m/s^2\""))
        .unwrap()
        + 1;
    let out = tactile(&["profile", "check", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let want = format!(
        "{}:{line}:13: robot.limits.max_accel: \"13 m/s\"",
        bad.display()
    );
    assert!(err.contains(&want), "{err}\nwant {want}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_run_on_a_description_file_completes_with_its_shaping() {
    let dir = scratch("run");
    // A 3 N push on the reference policy asks 3 / 30 = 0.1 m/s; the file caps it at 20 mm/s.
    let file = panda_with(&dir, "\n[shaping]\nmax_speed = \"20 mm/s\"\n");
    let spec = format!("sim:{}", file.display());
    // A fault's flight log goes to the scratch dir, not the source tree.
    let log = dir.join("flight.json");
    for embodiment in [spec.as_str(), file.to_str().unwrap()] {
        let out = ok(&tactile(&[
            "run",
            "--flight-log",
            log.to_str().unwrap(),
            "--embodiment",
            embodiment,
            "--policy",
            "reference",
            "--push",
            "3,0,0",
            "--seconds",
            "1",
            "--json",
        ]));
        let report: Value = serde_json::from_str(&out).unwrap();
        assert_eq!(report["ticks"], 100, "100 Hz for 1 s: {report}");
        let speed = report["max_speed"].as_f64().unwrap();
        assert!(
            speed > 0.01 && speed <= 0.02 + 1e-9,
            "{embodiment}: {speed}"
        );
    }
    // A file without [simulation] cannot be simulated.
    let text = shipped("panda");
    let cut = text.find("[simulation]").unwrap();
    let real = dir.join("real.toml");
    std::fs::write(&real, &text[..cut]).unwrap();
    let out = tactile(&[
        "run",
        "--embodiment",
        &format!("sim:{}", real.display()),
        "--push",
        "1,0,0",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no [simulation] section"));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn demo_takes_its_robots_from_files() {
    let _cpu = CPU_HEAVY_OR_REAL_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let dir = scratch("demo");
    let mine = dir.join("printer.toml");
    std::fs::write(
        &mine,
        shipped("gantry3d").replacen("name = \"gantry3d\"", "name = \"printer\"", 1),
    )
    .unwrap();
    let out_dir = dir.join("out");
    let embodiment = format!("{},sim:panda", mine.display());
    ok(&tactile(&[
        "demo",
        "--no-baselines",
        "--seconds",
        "0.3",
        "--jobs",
        "2",
        "--embodiment",
        &embodiment,
        "--out",
        out_dir.to_str().unwrap(),
    ]));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("report.json")).unwrap())
            .unwrap();
    let cells: Vec<&str> = report["tables"][0]["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["embodiment"].as_str().unwrap())
        .collect();
    assert_eq!(cells, ["printer", "panda"]);
    assert_eq!(
        report["trials"].as_array().unwrap().len(),
        6,
        "2 robots x 3 goals"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_profile_in_the_profiles_dir_is_found_by_name() {
    let dir = scratch("dir");
    std::fs::write(
        dir.join("mine.toml"),
        shipped("duaro1").replacen("name = \"duaro1\"", "name = \"mine\"", 1),
    )
    .unwrap();
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_tactile"))
            .args(args)
            .env("TACTILE_PROFILES_DIR", &dir)
            .output()
            .unwrap()
    };
    let shown = ok(&run(&["profile", "show", "mine"]));
    assert!(shown.contains("name = \"mine\""), "{shown}");
    let checked = ok(&run(&["profile", "check", "mine"]));
    assert!(
        checked.contains("robot mine: delta_pose commands at 50 Hz"),
        "{checked}"
    );
    let log = dir.join("flight.json");
    let out = ok(&run(&[
        "run",
        "--flight-log",
        log.to_str().unwrap(),
        "--embodiment",
        "sim:mine",
        "--policy",
        "reference",
        "--push",
        "1,0,0",
        "--seconds",
        "0.2",
        "--json",
    ]));
    let report: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(report["embodiment"], "mine");
    assert_eq!(report["ticks"], 10, "50 Hz for 0.2 s");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_gcode_gantry_runs_from_its_description_file() {
    let _cpu = CPU_HEAVY_OR_REAL_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let vp = gcode_common::VirtualPrinter::start(&[]);
    let dir = scratch("gcode");
    // gantry3d's file, reached over the pty as its [robot.interface] says.
    let text = shipped("gantry3d").replacen(
        "kind = \"sim\"",
        &format!(
            "kind = \"gcode\"\nport = \"{}\"\ncadence = \"50 ms\"\nwindow = 3",
            vp.path
        ),
        1,
    );
    let file = dir.join("printer.toml");
    std::fs::write(&file, text).unwrap();
    let file = file.to_str().unwrap();
    // The virtual printer starts at its origin, outside the box: jog to
    // the box's centre with the file's robot (PORT as given).
    ok(&tactile(&[
        "gantry",
        &vp.path,
        "--profile",
        file,
        "--jog",
        "110,110,100",
        "--feed",
        "6000",
    ]));
    let log = dir.join("flight.json");
    let out = ok(&tactile(&[
        "run",
        "--flight-log",
        log.to_str().unwrap(),
        "--embodiment",
        file,
        "--push",
        "1,0,0",
        "--seconds",
        "1",
        "--policy",
        "reference",
        "--mode",
        "fast",
        "--json",
    ]));
    let run: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(run["embodiment"], format!("gcode:{}", vp.path));
    // 20 Hz for 1 s is 20 ticks; a busy host may miss a few.
    assert!(run["ticks"].as_u64().unwrap() >= 15, "{run}");
    // A 1 N push along tool x, base y on the gantry3d (the file's tool frame).
    let at = |k: &str| -> Vec<f64> { serde_json::from_value(run[k].clone()).unwrap() };
    let (start, end) = (at("start_position"), at("final_position"));
    // Along base y, not x. How far depends on how many frames a loaded
    // host perceives in the second (6 of 30 under two parallel builds gave
    // 1.3 mm; an idle one, 30 and over 10 mm), so the bound is 1 mm.
    let (dx, dy) = (end[0] - start[0], end[1] - start[1]);
    assert!(dy > 0.001, "{run}");
    assert!(dx.abs() < dy / 3.0, "{run}");
    std::fs::remove_dir_all(dir).ok();
}
