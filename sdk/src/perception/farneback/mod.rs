//! Dense optical flow by Farneback's polynomial expansion, computed the way
//! OpenCV 4.6's `calcOpticalFlowFarneback` computes it (flags 0: box window,
//! no initial flow), so its output is the reference pipeline's.
//!
//! Why not call OpenCV: the reference pipeline flows from a *fixed* base image
//! to each new frame, and OpenCV recomputes the base image's pyramid and
//! polynomial expansion on every call and allocates its buffers every call.
//! Here [`Farneback::set_base`] expands the base once; [`Farneback::compute`]
//! expands only the current image, reuses buffers built at construction and
//! allocates nothing. The OpenCV implementation stays available
//! (`crate::perception::opencv_flow`, feature `opencv`) and the tests compare
//! the two directly.
//!
//! The algorithm, per pyramid level from coarse to fine:
//! 1. blur the full-resolution image with a Gaussian of σ = (1/scale − 1)/2
//!    (kernel size `round(5σ) | 1`, at least 3; OpenCV's kernel and
//!    reflect-101 border), resample it bilinearly to the level size
//!    (OpenCV's `INTER_LINEAR` coefficients), and expand it into the five
//!    quadratic coefficients per pixel;
//! 2. start from the coarser level's flow, upsampled and scaled;
//! 3. build the 2×2 systems from both expansions at the displaced positions,
//!    average them over a `win_size` box and solve, `iterations` times.

mod poly;
mod pyramid;
mod solve;

use crate::error::{Error, Result};
use poly::{Layout, PolyKernel, PolyScratch};
use pyramid::{
    BlurScratch, Resample2d, Samples, Source, blur_at, gaussian_kernel, round_half_even,
};
use solve::{LevelView, SolveScratch};

/// Farneback parameters, named as in OpenCV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FarnebackParams {
    /// Scale between pyramid levels, in (0, 1).
    pub pyr_scale: f64,
    /// Number of levels above the input (coarser levels are dropped when
    /// smaller than 32 pixels, as OpenCV does).
    pub levels: usize,
    /// Side of the averaging window, pixels.
    pub win_size: usize,
    /// Iterations per level.
    pub iterations: usize,
    /// Half-size of the polynomial-expansion neighbourhood.
    pub poly_n: usize,
    /// Gaussian σ of the polynomial expansion.
    pub poly_sigma: f64,
}

impl FarnebackParams {
    /// The reference pipeline's parameters (docs/src/model-contract.md "shear field").
    pub const REFERENCE: FarnebackParams = FarnebackParams {
        pyr_scale: 0.5,
        levels: 3,
        win_size: 45,
        iterations: 3,
        poly_n: 5,
        poly_sigma: 1.2,
    };

    fn validate(&self) -> Result<()> {
        if !(self.pyr_scale > 0.0 && self.pyr_scale < 1.0) {
            return Err(Error::invalid(
                "Farneback pyr_scale",
                format!("{} is not in (0, 1)", self.pyr_scale),
            ));
        }
        if self.levels > 16 {
            return Err(Error::invalid(
                "Farneback levels",
                format!("{} is more than 16", self.levels),
            ));
        }
        if self.win_size < 3 || self.win_size > 255 {
            return Err(Error::invalid(
                "Farneback win_size",
                format!("{} is not in 3..=255", self.win_size),
            ));
        }
        if self.iterations == 0 || self.iterations > 100 {
            return Err(Error::invalid(
                "Farneback iterations",
                format!("{} is not in 1..=100", self.iterations),
            ));
        }
        if !(3..=11).contains(&self.poly_n) {
            return Err(Error::invalid(
                "Farneback poly_n",
                format!("{} is not in 3..=11", self.poly_n),
            ));
        }
        if !(self.poly_sigma.is_finite() && self.poly_sigma >= 0.0) {
            return Err(Error::invalid(
                "Farneback poly_sigma",
                format!("{} is not a finite non-negative number", self.poly_sigma),
            ));
        }
        Ok(())
    }
}

/// The flow engine for one image size, with the base image's expansion cached.
#[derive(Debug, Clone)]
pub struct Farneback {
    params: FarnebackParams,
    rows: usize,
    cols: usize,
    poly: PolyKernel,
    /// Index 0 is the input resolution; the last is the coarsest.
    levels: Vec<Level>,
    has_base: bool,
    scratch: Scratch,
}

#[derive(Debug, Clone)]
struct Level {
    rows: usize,
    cols: usize,
    /// Gaussian applied to the full-resolution image before resampling.
    smooth: Vec<f32>,
    /// Full resolution → this level, when the sizes differ.
    from_input: Option<Resample2d>,
    /// Next coarser level → this level, for the flow.
    from_coarser: Option<Resample2d>,
    /// Base image expansion, planar `[5][rows][cols]`.
    base: Vec<f32>,
    /// Current image expansion, interleaved `[rows][cols][5]`.
    current: Vec<f32>,
    /// `[y][x][dx, dy]`.
    flow: Vec<f32>,
}

#[derive(Debug, Clone)]
struct Scratch {
    /// The input as f32.
    input: Vec<f32>,
    blur: BlurScratch,
    /// The blurred image at the rows and columns a level reads.
    blurred: Vec<f32>,
    /// One pyramid level image.
    level_image: Vec<f32>,
    poly: PolyScratch,
    /// Two resampled rows.
    resample_rows: [Vec<f32>; 2],
    solve: SolveScratch,
}

impl Farneback {
    /// Builds the engine for `rows × cols` images, allocating every buffer.
    pub fn new(params: FarnebackParams, rows: usize, cols: usize) -> Result<Self> {
        params.validate()?;
        if rows < 8 || cols < 8 {
            return Err(Error::invalid(
                "flow image size",
                format!("{rows}x{cols}: need at least 8x8"),
            ));
        }
        // Level count and sizes exactly as OpenCV derives them.
        const MIN_SIZE: f64 = 32.0;
        let mut top = 0;
        let mut scale = 1.0f64;
        while top < params.levels {
            scale *= params.pyr_scale;
            if cols as f64 * scale < MIN_SIZE || rows as f64 * scale < MIN_SIZE {
                break;
            }
            top += 1;
        }
        let mut levels: Vec<Level> = Vec::with_capacity(top + 1);
        for k in 0..=top {
            let mut scale = 1.0f64;
            for _ in 0..k {
                scale *= params.pyr_scale;
            }
            let sigma = (1.0 / scale - 1.0) * 0.5;
            let smooth_size = ((round_half_even(sigma * 5.0) as usize) | 1).max(3);
            let lcols = round_half_even(cols as f64 * scale) as usize;
            let lrows = round_half_even(rows as f64 * scale) as usize;
            let from_input =
                ((lrows, lcols) != (rows, cols)).then(|| Resample2d::new(rows, cols, lrows, lcols));
            let cells = lrows * lcols;
            levels.push(Level {
                rows: lrows,
                cols: lcols,
                smooth: gaussian_kernel(smooth_size, sigma),
                from_input,
                from_coarser: None,
                base: vec![0.0; cells * 5],
                current: vec![0.0; cells * 5],
                flow: vec![0.0; cells * 2],
            });
        }
        for k in 0..top {
            let (r1, c1) = (levels[k + 1].rows, levels[k + 1].cols);
            let (r0, c0) = (levels[k].rows, levels[k].cols);
            levels[k].from_coarser = Some(Resample2d::new(r1, c1, r0, c0));
        }
        let max_kernel = levels.iter().map(|l| l.smooth.len()).max().unwrap_or(3);
        let scratch = Scratch {
            input: vec![0.0; rows * cols],
            blur: BlurScratch::new(rows, cols, max_kernel),
            blurred: vec![0.0; rows * cols],
            level_image: vec![0.0; rows * cols],
            poly: PolyScratch::new(cols, params.poly_n),
            resample_rows: std::array::from_fn(|_| vec![0.0; cols * 2]),
            solve: SolveScratch::new(cols, params.win_size),
        };
        Ok(Farneback {
            params,
            rows,
            cols,
            poly: PolyKernel::new(params.poly_n, params.poly_sigma),
            levels,
            has_base: false,
            scratch,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &FarnebackParams {
        &self.params
    }

    /// `(rows, cols)` of the images this engine takes.
    pub fn size(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Whether a base image has been set.
    pub fn has_base(&self) -> bool {
        self.has_base
    }

    /// Sets the base (undeformed) image, 8-bit gray, row-major, and expands
    /// it at every level once.
    pub fn set_base(&mut self, gray: &[u8]) -> Result<()> {
        self.load_input(gray)?;
        for k in 0..self.levels.len() {
            self.expand_level(k, true);
        }
        self.has_base = true;
        Ok(())
    }

    /// Flow from the base image to `gray`; read it with [`Farneback::flow`].
    /// Allocates nothing.
    pub fn compute(&mut self, gray: &[u8]) -> Result<()> {
        if !self.has_base {
            return Err(Error::NotTared { side: "flow" });
        }
        self.load_input(gray)?;
        let coarsest = self.levels.len() - 1;
        for k in (0..=coarsest).rev() {
            self.expand_level(k, false);
            let (fine, coarse) = self.levels.split_at_mut(k + 1);
            let level = &mut fine[k];
            match (&level.from_coarser, coarse.first()) {
                (Some(map), Some(coarser)) => {
                    map.apply(
                        &coarser.flow,
                        Source::Full,
                        2,
                        &mut level.flow,
                        &mut self.scratch.resample_rows,
                    );
                    let gain = (1.0 / self.params.pyr_scale) as f32;
                    for f in &mut level.flow {
                        *f *= gain;
                    }
                }
                _ => level.flow.fill(0.0),
            }
            let view = LevelView {
                rows: level.rows,
                cols: level.cols,
                base: &level.base,
                current: &level.current,
            };
            solve::iterate(
                &view,
                &mut level.flow,
                self.params.win_size,
                self.params.iterations,
                &mut self.scratch.solve,
            );
        }
        Ok(())
    }

    /// The last computed flow, `[y][x][dx, dy]` in pixels, `rows × cols × 2`.
    pub fn flow(&self) -> &[f32] {
        &self.levels[0].flow
    }

    fn load_input(&mut self, gray: &[u8]) -> Result<()> {
        if gray.len() != self.rows * self.cols {
            return Err(Error::shape(
                "gray image",
                format!(
                    "{} pixels ({}x{})",
                    self.rows * self.cols,
                    self.rows,
                    self.cols
                ),
                format!("{} pixels", gray.len()),
            ));
        }
        for (d, &s) in self.scratch.input.iter_mut().zip(gray) {
            *d = f32::from(s);
        }
        Ok(())
    }

    fn expand_level(&mut self, k: usize, base: bool) {
        let (rows, cols) = (self.rows, self.cols);
        let level = &mut self.levels[k];
        let s = &mut self.scratch;
        let (lrows, lcols) = (level.rows, level.cols);
        let image = &mut s.level_image[..lrows * lcols];
        match &level.from_input {
            None => blur_at(
                &s.input,
                (rows, cols),
                &level.smooth,
                Samples::All,
                &mut s.blur,
                image,
            ),
            Some(map) => {
                let samples = Samples::At {
                    rows: &map.y.needed,
                    cols: &map.x.needed,
                };
                blur_at(
                    &s.input,
                    (rows, cols),
                    &level.smooth,
                    samples,
                    &mut s.blur,
                    &mut s.blurred,
                );
                map.apply(&s.blurred, Source::Compact, 1, image, &mut s.resample_rows);
            }
        }
        let out = if base {
            Layout::Planar(&mut level.base)
        } else {
            Layout::Interleaved(&mut level.current)
        };
        self.poly.expand(image, lrows, lcols, out, &mut s.poly);
    }
}
