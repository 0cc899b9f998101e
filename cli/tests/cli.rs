//! The `tactile` binary as other tools call it: JSON out, one-line errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn tactile(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tactile"))
        .args(args)
        .output()
        .expect("run tactile")
}

fn reference() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/reference")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tactile-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn flatten(v: &Value, out: &mut Vec<f64>) {
    match v {
        Value::Array(items) => items.iter().for_each(|i| flatten(i, out)),
        Value::Number(n) => out.push(n.as_f64().unwrap()),
        other => panic!("unexpected {other}"),
    }
}

fn flat(v: &Value) -> Vec<f64> {
    let mut out = Vec::new();
    flatten(v, &mut out);
    out
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn stdout_json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "tactile failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

/// A failure is one `tactile: error:` line, exit code 1, never a panic.
fn assert_clean_error(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "exit code; stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr:?}");
    assert!(stderr.starts_with("tactile: error: "), "{stderr}");
    assert!(
        stderr.contains(needle),
        "{stderr:?} should mention {needle:?}"
    );
}

#[test]
fn shear_reproduces_every_reference_pair() {
    let dir = reference().join("pipeline");
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    for case in expected["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let p = |s: &str| {
            dir.join(format!("{name}_{s}.png"))
                .to_str()
                .unwrap()
                .to_owned()
        };
        let out = tactile(&[
            "shear",
            "--left-base",
            &p("left_base"),
            "--left",
            &p("left_current"),
            "--right-base",
            &p("right_base"),
            "--right",
            &p("right_current"),
        ]);
        let got = stdout_json(&out);
        assert_eq!(got["shear_field"].as_array().unwrap().len(), 4);
        assert_eq!(got["shear_field"][0].as_array().unwrap().len(), 13);
        assert_eq!(got["shear_field"][0][0].as_array().unwrap().len(), 18);
        assert_eq!(got["hhd"].as_array().unwrap().len(), 8);
        let sf = max_abs_diff(&flat(&got["shear_field"]), &flat(&case["shear_field"]));
        let hhd = max_abs_diff(&flat(&got["hhd"]), &flat(&case["hhd"]));
        // Measured 3.34e-6 px and 2.92e-6 at most (the SDK's
        // pipeline_reference test gives the same figures); 1.5x, rounded up.
        assert!(sf < 6e-6, "{name}: shear field off by {sf:e} px");
        assert!(hhd < 6e-6, "{name}: HHD off by {hhd:e}");
    }
}

#[test]
fn shear_fast_mode_is_close_to_compat() {
    let dir = reference().join("pipeline");
    let p = |s: &str| {
        dir.join(format!("pair01_{s}.png"))
            .to_str()
            .unwrap()
            .to_owned()
    };
    let args = |mode: &'static str| {
        vec![
            "shear".to_string(),
            "--left-base".into(),
            p("left_base"),
            "--left".into(),
            p("left_current"),
            "--right-base".into(),
            p("right_base"),
            "--right".into(),
            p("right_current"),
            "--mode".into(),
            mode.into(),
        ]
    };
    let run = |mode| {
        let a = args(mode);
        stdout_json(&tactile(&a.iter().map(String::as_str).collect::<Vec<_>>()))
    };
    let (compat, fast) = (run("compat"), run("fast"));
    assert_eq!(fast["mode"], "fast");
    let (c, f) = (flat(&compat["shear_field"]), flat(&fast["shear_field"]));
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let err: f64 = c.iter().zip(&f).map(|(a, b)| (a - b).powi(2)).sum();
    let (rel, gain) = ((err / dot(&c, &c)).sqrt(), dot(&f, &c) / dot(&c, &c));
    // Measured on pair01: 2.77 % relative RMS, gain 1.0021 (as in the
    // SDK's fast_mode_tracks_compat test); 1.5x each.
    assert!(rel < 0.042, "fast vs compat relative RMS {rel}");
    assert!((gain - 1.0).abs() < 0.0032, "fast over compat gain {gain}");
}

#[test]
fn hhd_reproduces_every_reference_case() {
    let text = std::fs::read_to_string(reference().join("hhd/nhhd_cases.json")).unwrap();
    let all: Value = serde_json::from_str(&text).unwrap();
    for case in all["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let file = scratch(&format!("{name}.json"));
        std::fs::write(&file, serde_json::to_string(case).unwrap()).unwrap();
        let got = stdout_json(&tactile(&["hhd", file.to_str().unwrap()]));
        for part in ["irrotational", "solenoidal", "harmonic"] {
            let e = max_abs_diff(&flat(&got[part]), &flat(&case[part]));
            assert!(e < 1e-9, "{name} {part}: off by {e:e}");
        }
    }
}

#[test]
fn hhd_input_errors_are_one_clear_line() {
    let missing = tactile(&["hhd", "/nonexistent/field.json"]);
    assert_clean_error(&missing, "/nonexistent/field.json");

    let cases = [
        ("garbage.json", "{not json", "spacing"),
        (
            "ragged.json",
            r#"{"spacing":[1,1],"field":[[[0,0],[1,1]],[[0,0]]]}"#,
            "row 1",
        ),
        (
            "three.json",
            r#"{"spacing":[1,1],"field":[[[0,0,0],[1,1,1]],[[0,0,0],[1,1,1]]]}"#,
            "three.json",
        ),
        ("tiny.json", r#"{"spacing":[1,1],"field":[[[0,0]]]}"#, "2x2"),
        (
            "spacing.json",
            r#"{"spacing":[0,1],"field":[[[0,0],[1,1]],[[0,0],[1,1]]]}"#,
            "spacing",
        ),
    ];
    for (name, text, needle) in cases {
        let file = scratch(name);
        std::fs::write(&file, text).unwrap();
        assert_clean_error(&tactile(&["hhd", file.to_str().unwrap()]), needle);
    }
}

#[test]
fn shear_input_errors_are_one_clear_line() {
    let dir = reference().join("pipeline");
    let good = |s: &str| {
        dir.join(format!("pair00_{s}.png"))
            .to_str()
            .unwrap()
            .to_owned()
    };
    let not_png = scratch("not.png");
    std::fs::write(&not_png, b"this is not a PNG").unwrap();
    let small = scratch("small.png");
    let file = std::fs::File::create(&small).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), 40, 30);
    enc.set_color(png::ColorType::Rgb);
    enc.write_header()
        .unwrap()
        .write_image_data(&vec![128u8; 40 * 30 * 3])
        .unwrap();
    let run = |left: &str| {
        tactile(&[
            "shear",
            "--left-base",
            &good("left_base"),
            "--left",
            left,
            "--right-base",
            &good("right_base"),
            "--right",
            &good("right_current"),
        ])
    };
    assert_clean_error(&run("/nonexistent/left.png"), "/nonexistent/left.png");
    assert_clean_error(&run(not_png.to_str().unwrap()), "not a readable PNG");
    assert_clean_error(&run(small.to_str().unwrap()), "must have one size");
    let bad_mode = tactile(&["shear", "--mode", "quick"]);
    assert_eq!(bad_mode.status.code(), Some(2), "usage errors exit 2");
}

#[test]
fn bench_json_has_both_ticks() {
    let out = tactile(&["bench", "--json", "--ticks", "3", "--warmup", "1"]);
    let report = stdout_json(&out);
    for key in ["tick_compat", "tick_fast"] {
        let p50 = report[key]["p50_us"].as_f64().unwrap();
        let p99 = report[key]["p99_us"].as_f64().unwrap();
        assert!(p50 > 0.0 && p99 >= p50, "{key}: {p50} {p99}");
        assert_eq!(report[key]["n"], 3);
    }
    for mode in ["compat", "fast"] {
        for stage in ["flow", "grid", "hhd"] {
            assert!(report["stages"][mode][stage]["p50_us"].as_f64().unwrap() > 0.0);
        }
    }
    assert_eq!(report["image"], serde_json::json!([320, 427]));
    let table = tactile(&["bench", "--ticks", "2", "--warmup", "0"]);
    assert!(String::from_utf8_lossy(&table.stdout).contains("compat tick (two sensors)"));
    assert_clean_error(&tactile(&["bench", "--ticks", "0"]), "--ticks");
}

#[test]
fn fields_writes_a_picture() {
    let out_file = scratch("fields.png");
    let out = tactile(&["fields", "--out", out_file.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&out_file).unwrap(),
    ));
    let info = decoder.read_info().unwrap();
    let (w, h) = (info.info().width, info.info().height);
    assert_eq!((w, h), (3 * 427 + 4 * 8, 2 * (320 + 28) + 3 * 8));
    assert_clean_error(
        &tactile(&[
            "fields",
            "--pair",
            "nope",
            "--out",
            out_file.to_str().unwrap(),
        ]),
        "pair00",
    );
}

#[test]
fn every_command_has_help() {
    for cmd in [
        &["--help"][..],
        &["hhd", "--help"],
        &["shear", "--help"],
        &["bench", "--help"],
        &["demo", "--help"],
        &["fields", "--help"],
    ] {
        let out = tactile(cmd);
        assert!(out.status.success(), "{cmd:?}");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("Usage"),
            "{cmd:?}"
        );
    }
}
