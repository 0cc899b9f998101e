//! OpenCV's own Farneback, through the `opencv` crate.
//!
//! The native engine ([`super::farneback`]) is what the pipeline runs; this is
//! the reference it is checked against, and a backend for users who want
//! OpenCV's exact code path. It allocates on every call (OpenCV does).

use opencv::core::{CV_8UC1, Mat, MatTraitConst};
use opencv::prelude::*;

use super::farneback::FarnebackParams;
use crate::error::{Error, Result};

/// Dense flow from `base` to `current` (8-bit gray, `rows × cols`) by
/// `cv::calcOpticalFlowFarneback`; returns `[y][x][dx, dy]`.
pub fn farneback_opencv(
    base: &[u8],
    current: &[u8],
    rows: usize,
    cols: usize,
    params: &FarnebackParams,
) -> Result<Vec<f32>> {
    let to_mat = |data: &[u8]| -> Result<Mat> {
        if data.len() != rows * cols {
            return Err(Error::shape("gray image", rows * cols, data.len()));
        }
        let flat = Mat::from_slice(data).map_err(cv_err)?;
        let shaped = flat.reshape(1, rows as i32).map_err(cv_err)?;
        let mut owned = Mat::default();
        shaped.copy_to(&mut owned).map_err(cv_err)?;
        debug_assert_eq!(owned.typ(), CV_8UC1);
        Ok(owned)
    };
    let prev = to_mat(base)?;
    let next = to_mat(current)?;
    let mut flow = Mat::default();
    opencv::video::calc_optical_flow_farneback(
        &prev,
        &next,
        &mut flow,
        params.pyr_scale,
        params.levels as i32,
        params.win_size as i32,
        params.iterations as i32,
        params.poly_n as i32,
        params.poly_sigma,
        0,
    )
    .map_err(cv_err)?;
    let data = flow.data_typed::<opencv::core::Vec2f>().map_err(cv_err)?;
    Ok(data.iter().flat_map(|v| [v[0], v[1]]).collect())
}

fn cv_err(e: opencv::Error) -> Error {
    Error::Sensor {
        sensor: "opencv".into(),
        reason: e.to_string(),
    }
}
