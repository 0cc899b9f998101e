//! The raw-image representation (TAC): an RGB image resized to the model's
//! size, as planar f32 in [0, 1].
//!
//! Shrinking averages each output pixel's footprint weighted by overlap (as
//! OpenCV's `INTER_AREA`); enlarging interpolates linearly. The weights are
//! built once per size, so resizing allocates nothing.

use crate::error::{Error, Result};
use crate::frame::RgbImage;

/// Resampling weights along one axis: for each output index, the source
/// range it reads and one weight per source index in that range.
#[derive(Debug, Clone)]
struct Axis {
    start: Vec<usize>,
    weights: Vec<Vec<f32>>,
}

impl Axis {
    fn new(src: usize, dst: usize) -> Self {
        let mut start = Vec::with_capacity(dst);
        let mut weights = Vec::with_capacity(dst);
        let scale = src as f64 / dst as f64;
        for o in 0..dst {
            if scale >= 1.0 {
                let (lo, hi) = (o as f64 * scale, (o + 1) as f64 * scale);
                let first = lo.floor() as usize;
                let last = (hi.ceil() as usize).min(src);
                let w: Vec<f32> = (first..last)
                    .map(|s| {
                        let overlap = (hi.min((s + 1) as f64) - lo.max(s as f64)).max(0.0);
                        (overlap / scale) as f32
                    })
                    .collect();
                start.push(first);
                weights.push(w);
            } else {
                let f = ((o as f64 + 0.5) * scale - 0.5).clamp(0.0, (src - 1) as f64);
                let s0 = f.floor() as usize;
                let a = (f - s0 as f64) as f32;
                start.push(s0);
                if s0 + 1 < src {
                    weights.push(vec![1.0 - a, a]);
                } else {
                    weights.push(vec![1.0]);
                }
            }
        }
        Axis { start, weights }
    }
}

/// Resizes RGB images of one size into `[3, rows, cols]` planes.
#[derive(Debug, Clone)]
pub struct TacResizer {
    src_rows: usize,
    src_cols: usize,
    rows: usize,
    cols: usize,
    x: Axis,
    y: Axis,
    /// One source row resampled horizontally, `[cols][3]`.
    row_buf: Vec<f32>,
}

impl TacResizer {
    /// A resizer from `src_rows × src_cols` to `rows × cols`.
    pub fn new(src_rows: usize, src_cols: usize, rows: usize, cols: usize) -> Result<Self> {
        if rows == 0 || cols == 0 || src_rows == 0 || src_cols == 0 {
            return Err(Error::invalid(
                "TAC size",
                format!("{src_rows}x{src_cols} -> {rows}x{cols}"),
            ));
        }
        Ok(TacResizer {
            src_rows,
            src_cols,
            rows,
            cols,
            x: Axis::new(src_cols, cols),
            y: Axis::new(src_rows, rows),
            row_buf: vec![0.0; cols * 3],
        })
    }

    /// Writes `image` resized into `out` (`3 × rows × cols`, R, G, B planes).
    pub fn resize(&mut self, image: &RgbImage, out: &mut [f32]) -> Result<()> {
        image.check_size("TAC input image", self.src_rows, self.src_cols)?;
        let plane = self.rows * self.cols;
        if out.len() != 3 * plane {
            return Err(Error::shape(
                "TAC output",
                format!("3x{}x{}", self.rows, self.cols),
                format!("{} values", out.len()),
            ));
        }
        out.fill(0.0);
        let src = image.as_bytes();
        let stride = self.src_cols * 3;
        for (oy, (&sy0, wy)) in self.y.start.iter().zip(&self.y.weights).enumerate() {
            for (j, &wyj) in wy.iter().enumerate() {
                let srow = &src[(sy0 + j) * stride..(sy0 + j + 1) * stride];
                for (ox, (&sx0, wx)) in self.x.start.iter().zip(&self.x.weights).enumerate() {
                    let mut px = [0.0f32; 3];
                    for (i, &wxi) in wx.iter().enumerate() {
                        let s = &srow[(sx0 + i) * 3..(sx0 + i) * 3 + 3];
                        for c in 0..3 {
                            px[c] += wxi * f32::from(s[c]);
                        }
                    }
                    self.row_buf[ox * 3..ox * 3 + 3].copy_from_slice(&px);
                }
                for ox in 0..self.cols {
                    for c in 0..3 {
                        out[c * plane + oy * self.cols + ox] +=
                            wyj * self.row_buf[ox * 3 + c] * (1.0 / 255.0);
                    }
                }
            }
        }
        Ok(())
    }
}
