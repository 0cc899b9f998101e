//! The native stages against OpenCV itself, through the `opencv` crate.
#![cfg(feature = "opencv")]

mod common;

use common::reference_pair;
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual};
use opencv::imgproc;
use tactile::perception::farneback::{Farneback, FarnebackParams};
use tactile::perception::gray::rgb_to_gray;
use tactile::perception::opencv_flow::farneback_opencv;

#[test]
fn gray_matches_cvtcolor_for_every_colour() {
    // All 2^24 colours as one 4096 x 4096 image.
    let rgb: Vec<u8> = (0u32..1 << 24)
        .flat_map(|c| [(c >> 16) as u8, (c >> 8) as u8, c as u8])
        .collect();
    let mut ours = vec![0u8; 1 << 24];
    rgb_to_gray(&rgb, &mut ours);
    let src = Mat::from_slice(&rgb).unwrap();
    let src = src.reshape(3, 4096).unwrap();
    let mut gray = Mat::default();
    imgproc::cvt_color_def(&src, &mut gray, imgproc::COLOR_RGB2GRAY).unwrap();
    let theirs = gray.data_bytes().unwrap();
    let mismatches = ours.iter().zip(theirs).filter(|(a, b)| a != b).count();
    assert_eq!(mismatches, 0);
}

fn gray_pair(name: &str, side: usize) -> (Vec<u8>, Vec<u8>, usize, usize) {
    let pair = reference_pair(name);
    let (base, current) = &pair[side];
    let (rows, cols) = base.size();
    let mut gb = vec![0u8; rows * cols];
    let mut gc = vec![0u8; rows * cols];
    rgb_to_gray(base.as_bytes(), &mut gb);
    rgb_to_gray(current.as_bytes(), &mut gc);
    (gb, gc, rows, cols)
}

fn compare(params: FarnebackParams, base: &[u8], current: &[u8], rows: usize, cols: usize) -> f32 {
    let theirs = farneback_opencv(base, current, rows, cols, &params).unwrap();
    let mut engine = Farneback::new(params, rows, cols).unwrap();
    engine.set_base(base).unwrap();
    engine.compute(current).unwrap();
    let ours = engine.flow();
    assert_eq!(ours.len(), theirs.len());
    let peak = theirs.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(peak > 0.5, "flow too small to be a test ({peak})");
    ours.iter()
        .zip(&theirs)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max)
}

#[test]
fn native_farneback_matches_opencv_on_the_reference_pairs() {
    for name in ["pair00", "pair01", "pair02"] {
        for side in 0..2 {
            let (gb, gc, rows, cols) = gray_pair(name, side);
            let err = compare(FarnebackParams::REFERENCE, &gb, &gc, rows, cols);
            assert!(
                err < 1e-4,
                "{name} side {side}: max |flow difference| {err:e} px"
            );
        }
    }
}

#[test]
fn native_farneback_matches_opencv_with_other_parameters() {
    let (gb, gc, rows, cols) = gray_pair("pair01", 0);
    let variants = [
        FarnebackParams {
            pyr_scale: 0.6,
            levels: 4,
            win_size: 15,
            iterations: 5,
            poly_n: 7,
            poly_sigma: 1.5,
        },
        FarnebackParams {
            pyr_scale: 0.5,
            levels: 2,
            win_size: 23,
            iterations: 2,
            poly_n: 5,
            poly_sigma: 1.1,
        },
        FarnebackParams {
            pyr_scale: 0.4,
            levels: 6,
            win_size: 31,
            iterations: 1,
            poly_n: 3,
            poly_sigma: 0.9,
        },
    ];
    for params in variants {
        let err = compare(params, &gb, &gc, rows, cols);
        assert!(err < 1e-3, "{params:?}: max |flow difference| {err:e} px");
    }
    // An odd size, so no level divides evenly.
    let (r, c) = (201, 263);
    let crop = |img: &[u8]| -> Vec<u8> {
        (0..r)
            .flat_map(|y| img[y * cols..y * cols + c].to_vec())
            .collect()
    };
    let err = compare(FarnebackParams::REFERENCE, &crop(&gb), &crop(&gc), r, c);
    assert!(err < 1e-4, "cropped: max |flow difference| {err:e} px");
}
