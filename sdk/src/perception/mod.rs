//! Perception: GelSlim images → shear field → natural HHD → policy tensors.
//!
//! [`Pipeline`] is the entry point: give it each sensor's base (undeformed)
//! image once with [`Pipeline::set_base`], then a left/right pair per tick
//! with [`Pipeline::process`]; it returns the tensor of the configured
//! [`Representation`] in the contract layout of docs/src/model-contract.md.
//!
//! The stages are modules of their own, usable alone:
//! [`gray`] (OpenCV's RGB→gray), [`farneback`] (dense flow, OpenCV's
//! algorithm with the base image's expansion cached), [`grid`] (block means),
//! [`hhd`] (the natural Helmholtz-Hodge decomposition as a prebuilt linear
//! operator) and [`tac`] (the raw-image representation).
//!
//! ```
//! use tactile::frame::{RgbImage, SensorId};
//! use tactile::perception::{Pipeline, PipelineConfig};
//!
//! let mut pipeline = Pipeline::new(PipelineConfig::default())?;
//! let base = RgbImage::new(320, 427);
//! pipeline.set_base(SensorId::Left, &base)?;
//! pipeline.set_base(SensorId::Right, &base)?;
//! let tensor = pipeline.process(&base, &base)?;
//! assert_eq!(tensor.shape(), [8, 13, 18]);
//! # Ok::<(), tactile::Error>(())
//! ```

pub mod farneback;
pub mod gray;
pub mod grid;
pub mod hhd;
mod mounting;
#[cfg(feature = "opencv")]
pub mod opencv_flow;
mod pipeline;
pub mod tac;
mod worker;

use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};
use crate::frame::{GELSLIM_COLS, GELSLIM_ROWS};

pub use mounting::{GAIN_RANGE, SensorMounting};
pub use pipeline::{Pipeline, StageTimes};

/// Side of the square blocks the dense flow is averaged over.
pub const BLOCK: usize = 25;

/// How the shear field is computed. The name of a mode is what a model's
/// `tactile.preprocessing` metadata must say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Mode {
    /// The reference pipeline: Farneback with the reference parameters on the
    /// full image, zero-padded 25×25 block means. Matches the lab's Python
    /// pipeline to float rounding.
    #[default]
    Compat,
    /// Farneback on the image halved by 2×2 averaging, with the window and
    /// pyramid scaled to match (levels 2, window 23), cells computed from the
    /// upsampled flow. About four times less work; its agreement with
    /// `compat` is measured in the tests and `tactile bench`.
    Fast,
}

impl Mode {
    /// Both modes.
    pub const ALL: [Mode; 2] = [Mode::Compat, Mode::Fast];

    /// The name used in model metadata and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Compat => "compat",
            Mode::Fast => "fast",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Mode {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Mode::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                Error::invalid(
                    "perception mode",
                    format!("{s:?} (expected compat or fast)"),
                )
            })
    }
}

/// What the pipeline hands to a policy (docs/src/model-contract.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Representation {
    /// Shear field, `[4, 13, 18]`: left u, left v, right u, right v (pixels).
    ShearField,
    /// HHD, `[8, 13, 18]`: per side solenoidal u, v then irrotational u, v.
    Hhd,
    /// Both RGB images resized to `rows × cols`, `[6, rows, cols]` in [0, 1].
    Tactile {
        /// Rows of the resized images.
        rows: usize,
        /// Columns of the resized images.
        cols: usize,
    },
}

impl Representation {
    /// The metadata name: `sf`, `hhd` or `tac`.
    pub fn name(self) -> &'static str {
        match self {
            Representation::ShearField => "sf",
            Representation::Hhd => "hhd",
            Representation::Tactile { .. } => "tac",
        }
    }

    /// Whether the representation needs the optical flow (and base images).
    pub fn needs_flow(self) -> bool {
        !matches!(self, Representation::Tactile { .. })
    }
}

/// Pipeline settings. `Default` is the reference setup: compat mode, HHD,
/// 320×427 GelSlim images, both sensors processed in parallel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PipelineConfig {
    /// How the shear field is computed.
    pub mode: Mode,
    /// The tensor [`Pipeline::process`] returns.
    pub representation: Representation,
    /// Rows of every input image.
    pub image_rows: usize,
    /// Columns of every input image.
    pub image_cols: usize,
    /// Process the right sensor on a worker thread of the pipeline's own
    /// while the caller's thread processes the left. Off: everything runs on
    /// the caller's thread, and the pipeline starts no thread.
    pub parallel: bool,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            mode: Mode::Compat,
            representation: Representation::Hhd,
            image_rows: GELSLIM_ROWS,
            image_cols: GELSLIM_COLS,
            parallel: true,
        }
    }
}

impl PipelineConfig {
    /// `(rows, cols)` of the shear-field grid for this image size.
    pub fn grid_size(&self) -> (usize, usize) {
        (
            self.image_rows.div_ceil(BLOCK),
            self.image_cols.div_ceil(BLOCK),
        )
    }

    /// The shape of the tensor [`Pipeline::process`] returns.
    pub fn tensor_shape(&self) -> [usize; 3] {
        let (gr, gc) = self.grid_size();
        match self.representation {
            Representation::ShearField => [4, gr, gc],
            Representation::Hhd => [8, gr, gc],
            Representation::Tactile { rows, cols } => [6, rows, cols],
        }
    }
}

/// A dense f32 tensor `[channels, rows, cols]`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    shape: [usize; 3],
    data: Vec<f32>,
}

impl Tensor {
    /// A zero tensor.
    pub fn zeros(shape: [usize; 3]) -> Self {
        Tensor {
            shape,
            data: vec![0.0; shape.iter().product()],
        }
    }

    /// Wraps data, checking its length.
    pub fn from_vec(shape: [usize; 3], data: Vec<f32>) -> Result<Self> {
        let len: usize = shape.iter().product();
        if data.len() != len {
            return Err(Error::shape(
                "tensor data",
                format!("{len} values for {shape:?}"),
                format!("{} values", data.len()),
            ));
        }
        Ok(Tensor { shape, data })
    }

    /// `[channels, rows, cols]`.
    pub fn shape(&self) -> [usize; 3] {
        self.shape
    }

    /// The values, channel-major.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// The values, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// One channel, `rows × cols`.
    pub fn channel(&self, c: usize) -> &[f32] {
        let plane = self.shape[1] * self.shape[2];
        &self.data[c * plane..(c + 1) * plane]
    }

    /// The value at `[c][y][x]`.
    pub fn at(&self, c: usize, y: usize, x: usize) -> f32 {
        self.data[(c * self.shape[1] + y) * self.shape[2] + x]
    }

    /// Nested `[c][y][x]` vectors, for JSON output.
    pub fn to_nested(&self) -> Vec<Vec<Vec<f32>>> {
        let [c, r, w] = self.shape;
        (0..c)
            .map(|ci| {
                (0..r)
                    .map(|y| self.data[(ci * r + y) * w..(ci * r + y + 1) * w].to_vec())
                    .collect()
            })
            .collect()
    }
}
