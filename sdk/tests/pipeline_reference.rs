//! End to end: the reference image pairs through the pipeline against the
//! tensors the lab's Python pipeline produced.

mod common;

use common::{flatten, load_json, max_abs_diff, reference_pair};
use tactile::frame::{RgbImage, SensorId};
use tactile::perception::{Mode, Pipeline, PipelineConfig, Representation};

fn run(config: PipelineConfig, name: &str) -> (Vec<f64>, Vec<f64>) {
    let mut pipeline = Pipeline::new(config).unwrap();
    let [(lb, lc), (rb, rc)] = reference_pair(name);
    pipeline.set_base(SensorId::Left, &lb).unwrap();
    pipeline.set_base(SensorId::Right, &rb).unwrap();
    pipeline.process(&lc, &rc).unwrap();
    let sf = pipeline
        .shear_field()
        .as_slice()
        .iter()
        .map(|&v| f64::from(v))
        .collect();
    let hhd = pipeline
        .hhd()
        .map(|t| t.as_slice().iter().map(|&v| f64::from(v)).collect())
        .unwrap_or_default();
    (sf, hhd)
}

/// Compat mode against the lab's tensors (OpenCV 4.6 from Python, pynhhd),
/// measured here: at most 3.34e-6 px (shear field) and 2.92e-6 (HHD) off,
/// relative RMS at most 3.7e-7 and 4.5e-7. The bounds are 1.5x those,
/// rounded up to one figure (as in the C, C++ and Python tests): float
/// rounding between two builds of OpenCV, no more.
const MAX_ABS: f64 = 6e-6;
const REL_RMS: f64 = 7e-7;

#[test]
fn compat_mode_reproduces_the_reference_tensors() {
    let expected = load_json("pipeline/expected.json");
    let cases = expected["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 3);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let (sf, hhd) = run(PipelineConfig::default(), name);
        let want_sf = flatten(&case["shear_field"]);
        let want_hhd = flatten(&case["hhd"]);
        assert_eq!(sf.len(), 4 * 13 * 18);
        assert_eq!(hhd.len(), 8 * 13 * 18);
        let sf_err = max_abs_diff(&sf, &want_sf);
        let hhd_err = max_abs_diff(&hhd, &want_hhd);
        let (sf_rel, _) = relative_rms_and_gain(&sf, &want_sf);
        let (hhd_rel, _) = relative_rms_and_gain(&hhd, &want_hhd);
        eprintln!(
            "{name}: shear field off by {sf_err:.2e} px at most, {sf_rel:.2e} relative RMS; \
             HHD by {hhd_err:.2e}, {hhd_rel:.2e}"
        );
        assert!(sf_err < MAX_ABS, "{name}: shear field off by {sf_err:e} px");
        assert!(hhd_err < MAX_ABS, "{name}: HHD off by {hhd_err:e}");
        assert!(
            sf_rel < REL_RMS,
            "{name}: shear field relative RMS {sf_rel:e}"
        );
        assert!(hhd_rel < REL_RMS, "{name}: HHD relative RMS {hhd_rel:e}");
        // The pairs carry a real deformation, so the match is not vacuous.
        let peak = want_sf.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(peak > 0.5, "{name}: reference field peak {peak}");
    }
}

#[test]
fn serial_and_parallel_pipelines_agree_bit_for_bit() {
    let parallel = run(PipelineConfig::default(), "pair01");
    let serial = run(
        PipelineConfig {
            parallel: false,
            ..PipelineConfig::default()
        },
        "pair01",
    );
    assert_eq!(parallel, serial);
}

#[test]
fn shear_field_representation_is_the_sf_tensor() {
    let config = PipelineConfig {
        representation: Representation::ShearField,
        ..PipelineConfig::default()
    };
    let mut pipeline = Pipeline::new(config).unwrap();
    let [(lb, lc), (rb, rc)] = reference_pair("pair02");
    pipeline.set_base(SensorId::Left, &lb).unwrap();
    pipeline.set_base(SensorId::Right, &rb).unwrap();
    let tensor = pipeline.process(&lc, &rc).unwrap().clone();
    assert_eq!(tensor.shape(), [4, 13, 18]);
    assert_eq!(tensor.as_slice(), pipeline.shear_field().as_slice());
    assert!(pipeline.hhd().is_none());
}

#[test]
fn fast_mode_tracks_compat_on_the_reference_pairs() {
    for name in ["pair00", "pair01", "pair02"] {
        let (compat, _) = run(PipelineConfig::default(), name);
        let (fast, _) = run(
            PipelineConfig {
                mode: Mode::Fast,
                ..PipelineConfig::default()
            },
            name,
        );
        let (rel, gain) = relative_rms_and_gain(&fast, &compat);
        eprintln!(
            "{name}: fast vs compat shear field: relative RMS {:.2} %, gain {gain:.4}",
            rel * 100.0
        );
        // Measured 2.28, 2.77 and 2.31 % (pairs 00-02); 1.5x the largest.
        assert!(
            rel < 0.042,
            "{name}: fast differs from compat by {:.1} % RMS",
            rel * 100.0
        );
        // The fitted gain sees a fast mode that scales the flow.
        assert!(
            (gain - 1.0).abs() < GAIN_TOLERANCE,
            "{name}: gain {gain:.4}"
        );
    }
}

/// Fast over compat, fitted: measured 1.0004, 1.0021 and 1.0006 (pairs
/// 00-02); 1.5x the largest offset from 1. A fast mode whose flow is 1 %
/// too large stays inside the RMS bound but not this one.
const GAIN_TOLERANCE: f64 = 0.0032;

/// `got` against `want`: the relative RMS error, and the least-squares
/// gain g minimising |got - g want|.
fn relative_rms_and_gain(got: &[f64], want: &[f64]) -> (f64, f64) {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let err: f64 = got.iter().zip(want).map(|(g, w)| (g - w).powi(2)).sum();
    (
        (err / dot(want, want)).sqrt(),
        dot(got, want) / dot(want, want),
    )
}

#[test]
fn misuse_gives_typed_errors() {
    let mut pipeline = Pipeline::new(PipelineConfig::default()).unwrap();
    let image = RgbImage::new(320, 427);
    let err = pipeline.process(&image, &image).unwrap_err();
    assert_eq!(err.kind(), tactile::ErrorKind::NotTared);
    let small = RgbImage::new(100, 100);
    let err = pipeline.set_base(SensorId::Left, &small).unwrap_err();
    assert_eq!(err.kind(), tactile::ErrorKind::Shape);
    assert!(err.to_string().contains("320x427"), "{err}");
    pipeline.set_base(SensorId::Left, &image).unwrap();
    pipeline.set_base(SensorId::Right, &image).unwrap();
    let err = pipeline.process(&image, &small).unwrap_err();
    assert!(err.to_string().contains("right image"), "{err}");
    // The failed call lost nothing: the next good pair still works.
    pipeline.process(&image, &image).unwrap();
    assert!(
        Pipeline::new(PipelineConfig {
            image_rows: 10,
            ..PipelineConfig::default()
        })
        .is_err()
    );
}
