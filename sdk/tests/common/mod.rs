//! Shared helpers for the SDK's integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

use serde_json::Value;
#[cfg(feature = "record")]
use tactile::frame::RgbImage;
#[cfg(feature = "record")]
use tactile::image_io::read_png;

/// The repository's copy of the lab's reference data.
pub fn reference_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/reference")
}

pub fn load_json(rel: &str) -> Value {
    let path = reference_dir().join(rel);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Flattens nested JSON arrays of numbers, row-major.
pub fn flatten(v: &Value) -> Vec<f64> {
    let mut out = Vec::new();
    fn walk(v: &Value, out: &mut Vec<f64>) {
        match v {
            Value::Array(items) => items.iter().for_each(|i| walk(i, out)),
            Value::Number(n) => out.push(n.as_f64().expect("finite number")),
            other => panic!("unexpected JSON value {other}"),
        }
    }
    walk(v, &mut out);
    out
}

/// One reference pair: `[(base, current); 2]`, left then right.
#[cfg(feature = "record")]
pub fn reference_pair(name: &str) -> [(RgbImage, RgbImage); 2] {
    let dir = reference_dir().join("pipeline");
    let load = |side: &str, which: &str| {
        read_png(dir.join(format!("{name}_{side}_{which}.png"))).expect("reference PNG")
    };
    [
        (load("left", "base"), load("left", "current")),
        (load("right", "base"), load("right", "current")),
    ]
}

pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}
