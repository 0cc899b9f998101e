//! The natural HHD against the reference implementation's cases.

mod common;

use common::{flatten, load_json, max_abs_diff};
use tactile::perception::hhd::{HhdParts, HhdScratch, NaturalHhd};

struct Case {
    name: String,
    rows: usize,
    cols: usize,
    spacing: [f64; 2],
    field: Vec<f64>,
    irrotational: Vec<f64>,
    solenoidal: Vec<f64>,
    harmonic: Vec<f64>,
    divergence: Vec<f64>,
    curl: Vec<f64>,
}

fn cases() -> Vec<Case> {
    let doc = load_json("hhd/nhhd_cases.json");
    doc["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .map(|c| {
            let grid = flatten(&c["grid"]);
            let spacing = flatten(&c["spacing"]);
            Case {
                name: c["name"].as_str().expect("name").to_owned(),
                rows: grid[0] as usize,
                cols: grid[1] as usize,
                spacing: [spacing[0], spacing[1]],
                field: flatten(&c["field"]),
                irrotational: flatten(&c["irrotational"]),
                solenoidal: flatten(&c["solenoidal"]),
                harmonic: flatten(&c["harmonic"]),
                divergence: flatten(&c["divergence"]),
                curl: flatten(&c["curl"]),
            }
        })
        .collect()
}

#[test]
fn there_are_cases_of_both_grids_and_spacings() {
    let cases = cases();
    assert_eq!(cases.len(), 10);
    assert!(cases.iter().any(|c| (c.rows, c.cols) == (9, 11)));
    assert!(cases.iter().any(|c| c.spacing != [1.0, 1.0]));
}

#[test]
fn f64_operator_matches_every_reference_case_to_1e9() {
    for case in cases() {
        let op = NaturalHhd::<f64>::new(case.rows, case.cols, case.spacing).unwrap();
        let mut parts = HhdParts::zeros(op.cells());
        let mut scratch = HhdScratch::new(op.cells());
        op.decompose(&case.field, &mut parts, &mut scratch).unwrap();
        let checks = [
            ("irrotational", &parts.irrotational, &case.irrotational),
            ("solenoidal", &parts.solenoidal, &case.solenoidal),
            ("harmonic", &parts.harmonic, &case.harmonic),
            ("divergence", &scratch.divergence, &case.divergence),
            ("curl", &scratch.curl, &case.curl),
        ];
        for (what, got, want) in checks {
            let err = max_abs_diff(got, want);
            assert!(err < 1e-9, "{}: {what} differs by {err:e}", case.name);
        }
    }
}

#[test]
fn f32_operator_matches_to_1e4_relative() {
    for case in cases() {
        let op = NaturalHhd::<f32>::new(case.rows, case.cols, case.spacing).unwrap();
        let field: Vec<f32> = case.field.iter().map(|&v| v as f32).collect();
        let mut parts = HhdParts::zeros(op.cells());
        let mut scratch = HhdScratch::new(op.cells());
        op.decompose(&field, &mut parts, &mut scratch).unwrap();
        for (what, got, want) in [
            ("irrotational", &parts.irrotational, &case.irrotational),
            ("solenoidal", &parts.solenoidal, &case.solenoidal),
            ("harmonic", &parts.harmonic, &case.harmonic),
        ] {
            let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
            let got: Vec<f64> = got.iter().map(|&v| f64::from(v)).collect();
            let rel = max_abs_diff(&got, want) / scale;
            assert!(
                rel < 1e-4,
                "{}: f32 {what} relative error {rel:e}",
                case.name
            );
        }
    }
}

/// Curl of the irrotational part and divergence of the solenoidal part,
/// with the same differences, vanish at every interior cell.
#[test]
fn parts_are_curl_and_divergence_free_inside() {
    let mut nontrivial = 0;
    for case in cases() {
        let op = NaturalHhd::<f64>::new(case.rows, case.cols, case.spacing).unwrap();
        let n = op.cells();
        let mut parts = HhdParts::zeros(n);
        let mut scratch = HhdScratch::new(n);
        op.decompose(&case.field, &mut parts, &mut scratch).unwrap();
        let (mut div, mut curl) = (vec![0.0; n], vec![0.0; n]);
        let mut worst = 0.0f64;
        op.div_curl(&parts.irrotational, &mut div, &mut curl);
        for y in 1..case.rows - 1 {
            for x in 1..case.cols - 1 {
                worst = worst.max(curl[y * case.cols + x].abs());
            }
        }
        op.div_curl(&parts.solenoidal, &mut div, &mut curl);
        for y in 1..case.rows - 1 {
            for x in 1..case.cols - 1 {
                worst = worst.max(div[y * case.cols + x].abs());
            }
        }
        assert!(worst < 1e-9, "{}: interior residual {worst:e}", case.name);
        let energy: f64 = parts
            .irrotational
            .iter()
            .chain(&parts.solenoidal)
            .map(|v| v * v)
            .sum();
        if energy > 1e-6 {
            nontrivial += 1;
        }
    }
    // Uniform shear is all harmonic; the other cases must exercise the check.
    assert!(
        nontrivial >= 8,
        "only {nontrivial} cases have irrotational or solenoidal parts"
    );
}

#[test]
fn bad_grids_and_buffers_are_refused() {
    assert!(NaturalHhd::<f64>::new(1, 5, [1.0, 1.0]).is_err());
    assert!(NaturalHhd::<f64>::new(5, 5, [0.0, 1.0]).is_err());
    assert!(NaturalHhd::<f64>::new(5, 5, [f64::NAN, 1.0]).is_err());
    let op = NaturalHhd::<f64>::new(4, 4, [1.0, 1.0]).unwrap();
    let mut parts = HhdParts::zeros(16);
    let mut scratch = HhdScratch::new(16);
    let err = op
        .decompose(&[0.0; 31], &mut parts, &mut scratch)
        .unwrap_err();
    assert_eq!(err.kind(), tactile::ErrorKind::Shape);
    assert!(err.to_string().contains("32"), "{err}");
}
