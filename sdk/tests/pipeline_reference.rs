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
        assert!(sf_err < 1e-3, "{name}: shear field off by {sf_err:e} px");
        assert!(hhd_err < 1e-3, "{name}: HHD off by {hhd_err:e}");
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
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let diff: Vec<f64> = compat.iter().zip(&fast).map(|(a, b)| a - b).collect();
        let rel = rms(&diff) / rms(&compat);
        eprintln!(
            "{name}: fast vs compat shear field, relative RMS {:.2} %",
            rel * 100.0
        );
        assert!(
            rel < 0.1,
            "{name}: fast differs from compat by {:.1} % RMS",
            rel * 100.0
        );
    }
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
