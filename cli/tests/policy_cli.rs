//! `tactile policy` as other tools call it: models written here with the
//! SDK's model builder, JSON out, one-line errors naming the field.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use tactile::perception::{Mode, PipelineConfig, Representation};
use tactile::policy::{ModelBuilder, ModelMetadata, metadata_keys, mlp_model};

fn tactile(args: &[&str]) -> Output {
    tactile_with(args, None)
}

/// `tactile` with `TACTILE_MODELS_DIR` set to `models_dir`, or unset.
fn tactile_with(args: &[&str], models_dir: Option<&Path>) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_tactile"));
    command.args(args).env_remove("TACTILE_MODELS_DIR");
    if let Some(dir) = models_dir {
        command.env("TACTILE_MODELS_DIR", dir);
    }
    command.output().expect("run tactile")
}

/// The repository's `models/`.
fn shipped_models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .join("models")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tactile-policy-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn path_str(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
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
    assert!(out.stdout.is_empty(), "nothing on stdout on failure");
}

fn card() -> Value {
    serde_json::json!({"architecture": "cli test", "seed": 5, "metrics": {"rmse": 0.1}})
}

fn random(rng: &mut ChaCha8Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-scale..scale)).collect()
}

/// A one-layer model for `config`, with `edit` applied to its builder.
fn linear_model(config: &PipelineConfig, edit: impl FnOnce(&mut ModelBuilder)) -> Vec<u8> {
    let shape = config.tensor_shape();
    let n: usize = shape.iter().product();
    let mut b = ModelBuilder::new(shape, &ModelMetadata::for_pipeline(config, &card()));
    edit(&mut b);
    let x = b.input();
    let x = b.flatten(&x);
    let x = b.dense(&x, &vec![0.001; 3 * n], &[0.0; 3]);
    b.finish(&x)
}

fn write(name: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn sf_config() -> PipelineConfig {
    PipelineConfig {
        representation: Representation::ShearField,
        ..PipelineConfig::default()
    }
}

#[test]
fn check_passes_on_a_good_model_and_prints_the_contract() {
    let model = write(
        "good.onnx",
        &linear_model(&PipelineConfig::default(), |_| {}),
    );
    let out = tactile(&["policy", "check", path_str(&model)]);
    let summary = stdout_json(&out);
    assert_eq!(summary["conforms"], true);
    assert_eq!(summary["representation"], "hhd");
    assert_eq!(summary["grid"], "13x18");
    assert_eq!(summary["preprocessing"], "compat");
    assert_eq!(summary["input_shape"], serde_json::json!([8, 13, 18]));
    assert_eq!(
        summary["input"],
        serde_json::json!({"name": "tactile", "shape": ["N", 8, 13, 18]})
    );
    assert_eq!(
        summary["output"],
        serde_json::json!({"name": "velocity", "shape": ["N", 3]})
    );
    assert_eq!(summary["velocity_frame"], "tool");
    assert_eq!(summary["velocity_units"], "m/s");
    assert_eq!(summary["model_card"], card());
    assert_eq!(summary["pipeline"]["mode"], "compat");
    assert_eq!(summary["pipeline"]["image"], serde_json::json!([320, 427]));
    // Explicit options that agree with the model change nothing.
    let again = tactile(&[
        "policy",
        "check",
        path_str(&model),
        "--mode",
        "compat",
        "--representation",
        "hhd",
    ]);
    assert_eq!(stdout_json(&again), summary);
}

#[test]
fn check_takes_the_representation_from_the_model_unless_told() {
    let model = write("sf.onnx", &linear_model(&sf_config(), |_| {}));
    let summary = stdout_json(&tactile(&["policy", "check", path_str(&model)]));
    assert_eq!(summary["representation"], "sf");
    assert_eq!(summary["pipeline"]["representation"], "sf");
    assert_eq!(summary["input_shape"], serde_json::json!([4, 13, 18]));
    let out = tactile(&[
        "policy",
        "check",
        path_str(&model),
        "--representation",
        "hhd",
    ]);
    assert_clean_error(&out, "tactile.representation");
    // A TAC model is checked against a TAC pipeline of its own image size.
    let tac = PipelineConfig {
        representation: Representation::Tactile { rows: 20, cols: 30 },
        ..PipelineConfig::default()
    };
    let model = write("tac.onnx", &linear_model(&tac, |_| {}));
    let summary = stdout_json(&tactile(&["policy", "check", path_str(&model)]));
    assert_eq!(summary["grid"], "20x30");
    assert_eq!(summary["input_shape"], serde_json::json!([6, 20, 30]));
}

#[test]
fn check_fails_naming_a_missing_key() {
    for key in metadata_keys() {
        let model = write(
            &format!("missing-{key}.onnx"),
            &linear_model(&PipelineConfig::default(), |b| {
                b.set_metadata(key, None);
            }),
        );
        let out = tactile(&["policy", "check", path_str(&model)]);
        assert_clean_error(&out, key);
        assert_clean_error(&out, "missing");
    }
}

#[test]
fn check_takes_the_mode_from_the_model_and_fails_naming_the_preprocessing_when_told_otherwise() {
    // Trained on `fast`: checked against a fast pipeline by default ...
    let fast = PipelineConfig {
        mode: Mode::Fast,
        ..PipelineConfig::default()
    };
    let model = write("fast.onnx", &linear_model(&fast, |_| {}));
    let summary = stdout_json(&tactile(&["policy", "check", path_str(&model)]));
    assert_eq!(summary["preprocessing"], "fast");
    assert_eq!(summary["pipeline"]["mode"], "fast");
    let told = stdout_json(&tactile(&[
        "policy",
        "check",
        path_str(&model),
        "--mode",
        "fast",
    ]));
    assert_eq!(
        told, summary,
        "an explicit mode that agrees changes nothing"
    );
    // ... and refused against a compat one, naming the key and both modes.
    let out = tactile(&["policy", "check", path_str(&model), "--mode", "compat"]);
    assert_clean_error(&out, "tactile.preprocessing");
    assert_clean_error(&out, "\"fast\"");
    assert_clean_error(&out, "\"compat\"");
    // A preprocessing this SDK does not know.
    let model = write(
        "unknown-preprocessing.onnx",
        &linear_model(&PipelineConfig::default(), |b| {
            b.set_metadata("tactile.preprocessing", Some("opencv-gpu"));
        }),
    );
    let out = tactile(&["policy", "check", path_str(&model)]);
    assert_clean_error(&out, "tactile.preprocessing");
    assert_clean_error(&out, "opencv-gpu");
}

#[test]
fn check_fails_cleanly_on_files_that_are_not_models() {
    assert_clean_error(
        &tactile(&["policy", "check", "/nonexistent/model.onnx"]),
        "/nonexistent/model.onnx",
    );
    let junk = write("junk.onnx", b"not a model \xff\xff\xff");
    assert_clean_error(
        &tactile(&["policy", "check", path_str(&junk)]),
        "not an ONNX model",
    );
    let wrong_mode = tactile(&["policy", "check", path_str(&junk), "--mode", "turbo"]);
    assert_eq!(wrong_mode.status.code(), Some(2), "a usage error");
}

#[test]
fn the_shipped_policy_checks_by_default_in_its_own_fast_mode() {
    let shipped = shipped_models().join("hhd-sfe-pt.onnx");
    let by_path = stdout_json(&tactile(&["policy", "check", path_str(&shipped)]));
    assert_eq!(by_path["preprocessing"], "fast");
    assert_eq!(by_path["pipeline"]["mode"], "fast");
    assert_eq!(by_path["representation"], "hhd");
    assert_eq!(by_path["input_shape"], serde_json::json!([8, 13, 18]));
    let out = tactile(&["policy", "check", path_str(&shipped), "--mode", "compat"]);
    assert_clean_error(&out, "tactile.preprocessing");
    // No argument, or its name: the same model, found in the source tree
    // above the test's binary (target/debug/tactile).
    for args in [&["policy", "check"][..], &["policy", "check", "hhd-sfe-pt"]] {
        let summary = stdout_json(&tactile(args));
        let found = PathBuf::from(summary["model"].as_str().unwrap());
        assert_eq!(
            found.canonicalize().unwrap(),
            shipped.canonicalize().unwrap(),
            "{args:?}"
        );
        assert_eq!(summary["preprocessing"], "fast", "{args:?}");
    }
}

#[test]
fn models_are_found_by_name_in_tactile_models_dir_first() {
    let dir = scratch("models-dir");
    std::fs::create_dir_all(&dir).unwrap();
    let sf = linear_model(&sf_config(), |_| {});
    std::fs::write(dir.join("mine.onnx"), &sf).unwrap();
    std::fs::write(dir.join("hhd-sfe-pt.onnx"), &sf).unwrap();
    let summary = stdout_json(&tactile_with(&["policy", "check", "mine"], Some(&dir)));
    assert_eq!(summary["model"], path_str(&dir.join("mine.onnx")));
    assert_eq!(summary["representation"], "sf");
    // The variable's folder comes before the source tree's.
    let summary = stdout_json(&tactile_with(&["policy", "check"], Some(&dir)));
    assert_eq!(summary["model"], path_str(&dir.join("hhd-sfe-pt.onnx")));
    // An unknown name: every place looked, on one line.
    let out = tactile_with(&["policy", "check", "no-such-model"], Some(&dir));
    assert_clean_error(&out, "no-such-model.onnx");
    assert_clean_error(&out, &format!("TACTILE_MODELS_DIR {}", dir.display()));
    assert_clean_error(&out, "install prefix ");
    assert_clean_error(
        &out,
        &format!(
            "source tree {}",
            shipped_models().canonicalize().unwrap().display()
        ),
    );
}

/// `W x + b` in f64, `w` row-major `[3][n]`.
fn linear(w: &[f32], b: &[f32], x: &[f32]) -> [f64; 3] {
    let n = x.len();
    std::array::from_fn(|o| {
        f64::from(b[o])
            + w[o * n..(o + 1) * n]
                .iter()
                .zip(x)
                .map(|(&wi, &xi)| f64::from(wi) * f64::from(xi))
                .sum::<f64>()
    })
}

fn nested(x: &[f32], [c, h, w]: [usize; 3]) -> Value {
    let t: Vec<Vec<Vec<f32>>> = (0..c)
        .map(|ci| {
            (0..h)
                .map(|y| x[(ci * h + y) * w..(ci * h + y + 1) * w].to_vec())
                .collect()
        })
        .collect();
    serde_json::json!({ "tactile": t })
}

#[test]
fn run_prints_the_velocity_of_a_linear_model() {
    let config = PipelineConfig::default();
    let shape = config.tensor_shape();
    let n: usize = shape.iter().product();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (w, b) = (random(&mut rng, 3 * n, 0.01), random(&mut rng, 3, 0.1));
    let model = write(
        "linear.onnx",
        &mlp_model(
            shape,
            &ModelMetadata::for_pipeline(&config, &card()),
            &[(w.clone(), b.clone())],
        ),
    );
    for i in 0..2 {
        let x = random(&mut rng, n, 2.0);
        let want = linear(&w, &b, &x);
        let input = scratch(&format!("input{i}.json"));
        std::fs::write(&input, nested(&x, shape).to_string()).unwrap();
        let out = tactile(&[
            "policy",
            "run",
            path_str(&model),
            "--input",
            path_str(&input),
        ]);
        let v = stdout_json(&out);
        let got: Vec<f64> = v["velocity"]
            .as_array()
            .expect("velocity is an array")
            .iter()
            .map(|c| c.as_f64().unwrap())
            .collect();
        assert_eq!(got.len(), 3);
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() < 1e-5,
                "component {k}: {} vs {}",
                got[k],
                want[k]
            );
        }
    }
}

#[test]
fn run_input_errors_are_one_clear_line() {
    let config = PipelineConfig::default();
    let model = write("run-errors.onnx", &linear_model(&config, |_| {}));
    let run = |input: &str| tactile(&["policy", "run", path_str(&model), "--input", input]);
    let case = |name: &str, text: &str| {
        let path = scratch(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let sf_shaped = case(
        "sf-shaped.json",
        &nested(&vec![0.0; 4 * 13 * 18], [4, 13, 18]).to_string(),
    );
    assert_clean_error(&run(path_str(&sf_shaped)), "4 channels");
    assert_clean_error(&run(path_str(&sf_shaped)), "[8][13][18]");
    let mut ragged = nested(&vec![0.0; 8 * 13 * 18], [8, 13, 18]);
    ragged["tactile"][2][5] = serde_json::json!([0.0, 1.0]);
    let ragged = case("ragged.json", &ragged.to_string());
    assert_clean_error(&run(path_str(&ragged)), "tactile[2][5] has 2 values");
    let bad = case("bad.json", "{\"tactile\": [[[1, 2], ");
    assert_clean_error(&run(path_str(&bad)), "bad.json");
    let no_key = case("no-key.json", "{\"field\": []}");
    assert_clean_error(&run(path_str(&no_key)), "`tactile`");
    assert_clean_error(&run("/nonexistent/input.json"), "/nonexistent/input.json");
    let good = case(
        "zeros.json",
        &nested(&vec![0.0; 8 * 13 * 18], [8, 13, 18]).to_string(),
    );
    assert_clean_error(
        &tactile(&[
            "policy",
            "run",
            "/nonexistent/model.onnx",
            "--input",
            path_str(&good),
        ]),
        "/nonexistent/model.onnx",
    );
    // A broken model is refused by `run` too, naming the field.
    let broken = write(
        "run-broken.onnx",
        &linear_model(&config, |b| {
            b.set_metadata("tactile.velocity_units", Some("mm/s"));
        }),
    );
    assert_clean_error(
        &tactile(&[
            "policy",
            "run",
            path_str(&broken),
            "--input",
            path_str(&good),
        ]),
        "tactile.velocity_units",
    );
}

#[test]
fn example_models_pass_check_and_run() {
    for (kind, repr, extra, shape) in [
        ("linear", "hhd", &[][..], [8, 13, 18]),
        ("sfe-mlp", "hhd", &[][..], [8, 13, 18]),
        ("sfe-mlp", "sf", &[][..], [4, 13, 18]),
        ("linear", "tac", &["--tac-size", "16x20"][..], [6, 16, 20]),
    ] {
        let model = scratch(&format!("example-{kind}-{repr}.onnx"));
        let mut args = vec![
            "policy",
            "example",
            path_str(&model),
            "--kind",
            kind,
            "--representation",
            repr,
            "--seed",
            "4",
        ];
        args.extend_from_slice(extra);
        let written = stdout_json(&tactile(&args));
        assert_eq!(written["kind"], kind);
        assert_eq!(written["input_shape"], serde_json::json!(shape));
        let summary = stdout_json(&tactile(&["policy", "check", path_str(&model)]));
        assert_eq!(summary["representation"], repr);
        assert_eq!(summary["input_shape"], serde_json::json!(shape));
        assert_eq!(summary["model_card"]["seed"], 4);
        // Deterministic in the seed.
        let bytes = std::fs::read(&model).unwrap();
        stdout_json(&tactile(&args));
        assert_eq!(std::fs::read(&model).unwrap(), bytes, "{kind} {repr}");
        let n: usize = shape.iter().product();
        let x: Vec<f32> = (0..n).map(|i| ((i % 7) as f32 - 3.0) * 0.5).collect();
        let input = scratch(&format!("example-{kind}-{repr}.json"));
        std::fs::write(&input, nested(&x, shape).to_string()).unwrap();
        let v = stdout_json(&tactile(&[
            "policy",
            "run",
            path_str(&model),
            "--input",
            path_str(&input),
        ]));
        let v = v["velocity"].as_array().unwrap();
        assert_eq!(v.len(), 3);
        assert!(v.iter().all(|c| c.as_f64().unwrap().is_finite()));
    }
    assert_clean_error(
        &tactile(&[
            "policy",
            "example",
            path_str(&scratch("x.onnx")),
            "--tac-size",
            "3x3",
        ]),
        "--tac-size",
    );
}

#[test]
fn every_policy_command_has_help() {
    for cmd in [
        &["policy", "--help"][..],
        &["policy", "check", "--help"],
        &["policy", "run", "--help"],
        &["policy", "example", "--help"],
    ] {
        let out = tactile(cmd);
        assert!(out.status.success(), "{cmd:?}");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("Usage"),
            "{cmd:?}"
        );
    }
}
