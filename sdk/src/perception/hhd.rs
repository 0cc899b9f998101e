//! The natural Helmholtz-Hodge decomposition (Bhatia et al. 2014) on a grid.
//!
//! For a field `f` on an `rows × cols` grid this computes, as the reference
//! implementation (pynhhd) does:
//!
//! 1. divergence and curl with `numpy.gradient` differences (second-order
//!    central inside, first-order one-sided at the edges);
//! 2. potentials `D = A · G ⋆ div` and `R = A · G ⋆ curl` by direct summation
//!    over the grid with the free-space Green's function `G(r) = ln(r) / 2π`,
//!    `G(0)` taken at `r = (dy + dx) / 4`, `A = dy·dx` the cell area;
//! 3. irrotational `∇D`, solenoidal `(−∂R/∂y, ∂R/∂x)`, harmonic the rest.
//!
//! Everything is linear in `f` and depends only on the grid, so
//! [`NaturalHhd::new`] builds the dense Green's matrix once and
//! [`NaturalHhd::decompose`] is two gradient stencils and one matrix pass,
//! writing into caller-owned buffers (no allocation).
//!
//! Fields are stored `[y][x][component]` flattened, component 0 = u (along x),
//! 1 = v (along y), as in `reference/hhd/nhhd_cases.json`.

use num_traits::Float;

use crate::error::{Error, Result};

/// The decomposition operator for one grid geometry.
#[derive(Debug, Clone)]
pub struct NaturalHhd<T> {
    rows: usize,
    cols: usize,
    dy: T,
    dx: T,
    /// `green[i * n + k] = A · G(|p_i − p_k|)`, symmetric, `n = rows · cols`.
    green: Vec<T>,
}

/// The three parts of a decomposed field, each `[y][x][2]` flattened.
#[derive(Debug, Clone, PartialEq)]
pub struct HhdParts<T> {
    /// Curl-free part, the gradient of the divergence potential.
    pub irrotational: Vec<T>,
    /// Divergence-free part, the rotated gradient of the curl potential.
    pub solenoidal: Vec<T>,
    /// What is left: the field minus both.
    pub harmonic: Vec<T>,
}

impl<T: Float> HhdParts<T> {
    /// Zeroed parts for a grid of `cells` cells.
    pub fn zeros(cells: usize) -> Self {
        HhdParts {
            irrotational: vec![T::zero(); cells * 2],
            solenoidal: vec![T::zero(); cells * 2],
            harmonic: vec![T::zero(); cells * 2],
        }
    }
}

/// Scratch space for [`NaturalHhd::decompose`]: divergence, curl and the two
/// potentials. Kept by the caller so a decomposition allocates nothing.
#[derive(Debug, Clone)]
pub struct HhdScratch<T> {
    /// Divergence of the field, `[y][x]`.
    pub divergence: Vec<T>,
    /// Curl (z component) of the field, `[y][x]`.
    pub curl: Vec<T>,
    potential_d: Vec<T>,
    potential_r: Vec<T>,
}

impl<T: Float> HhdScratch<T> {
    /// Scratch for a grid of `cells` cells.
    pub fn new(cells: usize) -> Self {
        HhdScratch {
            divergence: vec![T::zero(); cells],
            curl: vec![T::zero(); cells],
            potential_d: vec![T::zero(); cells],
            potential_r: vec![T::zero(); cells],
        }
    }
}

/// The operator is dense, cells² values: 4096 cells (the grid of a
/// 1600x1600-pixel image) is 64 MiB in f32; the shipped 13x18 grid 0.2 MiB.
pub const MAX_HHD_CELLS: usize = 4096;

impl<T: Float> NaturalHhd<T> {
    /// Builds the operator for a `rows × cols` grid with spacing `[dy, dx]`.
    ///
    /// Errors: fewer than 2x2 or more than [`MAX_HHD_CELLS`] cells.
    pub fn new(rows: usize, cols: usize, spacing: [f64; 2]) -> Result<Self> {
        if rows < 2 || cols < 2 || rows.saturating_mul(cols) > MAX_HHD_CELLS {
            return Err(Error::invalid(
                "HHD grid",
                format!(
                    "{rows}x{cols}: need at least 2x2 cells for the differences and at most \
                     {MAX_HHD_CELLS} (the operator is dense)"
                ),
            ));
        }
        let [dy, dx] = spacing;
        if !(dy.is_finite() && dx.is_finite() && dy > 0.0 && dx > 0.0) {
            return Err(Error::invalid(
                "HHD spacing",
                format!("[{dy}, {dx}]: both must be finite and positive"),
            ));
        }
        let n = rows * cols;
        let area = dy * dx;
        let r0 = 0.5 * ((dy + dx) / 2.0);
        let inv_two_pi = 0.5 / std::f64::consts::PI;
        // The Green's function depends only on the offset between cells:
        // tabulate it per |Δrow|, |Δcol| and expand to the dense matrix.
        let mut kernel = vec![0.0f64; n];
        for ry in 0..rows {
            for rx in 0..cols {
                let r = if ry == 0 && rx == 0 {
                    r0
                } else {
                    (ry as f64 * dy).hypot(rx as f64 * dx)
                };
                kernel[ry * cols + rx] = r.ln() * inv_two_pi * area;
            }
        }
        let mut green = vec![T::zero(); n * n];
        for i in 0..n {
            let (iy, ix) = (i / cols, i % cols);
            let row = &mut green[i * n..(i + 1) * n];
            for (k, g) in row.iter_mut().enumerate() {
                let (ky, kx) = (k / cols, k % cols);
                *g = cast(kernel[iy.abs_diff(ky) * cols + ix.abs_diff(kx)]);
            }
        }
        Ok(NaturalHhd {
            rows,
            cols,
            dy: cast(dy),
            dx: cast(dx),
            green,
        })
    }

    /// Grid rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Grid columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Number of cells, `rows · cols`.
    pub fn cells(&self) -> usize {
        self.rows * self.cols
    }

    /// Decomposes `field` (`[y][x][2]`) into `out`, using `scratch`.
    ///
    /// Allocates nothing. Fails only when a buffer has the wrong length.
    pub fn decompose(
        &self,
        field: &[T],
        out: &mut HhdParts<T>,
        scratch: &mut HhdScratch<T>,
    ) -> Result<()> {
        let n = self.cells();
        check_len("HHD input field", field.len(), n * 2)?;
        check_len("HHD irrotational", out.irrotational.len(), n * 2)?;
        check_len("HHD solenoidal", out.solenoidal.len(), n * 2)?;
        check_len("HHD harmonic", out.harmonic.len(), n * 2)?;
        check_len("HHD scratch", scratch.divergence.len(), n)?;
        self.div_curl(field, &mut scratch.divergence, &mut scratch.curl);
        self.potentials(scratch);
        // irrotational = ∇D
        for y in 0..self.rows {
            for x in 0..self.cols {
                let i = y * self.cols + x;
                out.irrotational[i * 2] = self.ddx(&scratch.potential_d, y, x);
                out.irrotational[i * 2 + 1] = self.ddy(&scratch.potential_d, y, x);
                out.solenoidal[i * 2] = -self.ddy(&scratch.potential_r, y, x);
                out.solenoidal[i * 2 + 1] = self.ddx(&scratch.potential_r, y, x);
            }
        }
        for (((h, &f), &d), &r) in out
            .harmonic
            .iter_mut()
            .zip(field)
            .zip(&out.irrotational)
            .zip(&out.solenoidal)
        {
            // Same association as the reference: h = f − (d + r).
            *h = f - (d + r);
        }
        Ok(())
    }

    /// Divergence and curl of `field` by `numpy.gradient` differences.
    pub fn div_curl(&self, field: &[T], div: &mut [T], curl: &mut [T]) {
        let cols = self.cols;
        let u = |y: usize, x: usize| field[(y * cols + x) * 2];
        let v = |y: usize, x: usize| field[(y * cols + x) * 2 + 1];
        for y in 0..self.rows {
            for x in 0..cols {
                let dudx = self.gradient_x(&u, y, x);
                let dudy = self.gradient_y(&u, y, x);
                let dvdx = self.gradient_x(&v, y, x);
                let dvdy = self.gradient_y(&v, y, x);
                div[y * cols + x] = dudx + dvdy;
                curl[y * cols + x] = dvdx - dudy;
            }
        }
    }

    fn potentials(&self, scratch: &mut HhdScratch<T>) {
        let n = self.cells();
        let (div, curl) = (&scratch.divergence, &scratch.curl);
        // Eight independent partial sums per potential let the compiler keep
        // them in vector registers; the serial sum would not vectorise.
        const LANES: usize = 8;
        for (i, row) in self.green.chunks_exact(n).enumerate() {
            let mut d = [T::zero(); LANES];
            let mut r = [T::zero(); LANES];
            let mut g_chunks = row.chunks_exact(LANES);
            let mut a_chunks = div.chunks_exact(LANES);
            let mut b_chunks = curl.chunks_exact(LANES);
            for ((g, a), b) in (&mut g_chunks).zip(&mut a_chunks).zip(&mut b_chunks) {
                for l in 0..LANES {
                    d[l] = d[l] + g[l] * a[l];
                    r[l] = r[l] + g[l] * b[l];
                }
            }
            let (mut d_sum, mut r_sum) = (T::zero(), T::zero());
            for ((&g, &a), &b) in g_chunks
                .remainder()
                .iter()
                .zip(a_chunks.remainder())
                .zip(b_chunks.remainder())
            {
                d_sum = d_sum + g * a;
                r_sum = r_sum + g * b;
            }
            scratch.potential_d[i] = d.iter().fold(d_sum, |acc, &v| acc + v);
            scratch.potential_r[i] = r.iter().fold(r_sum, |acc, &v| acc + v);
        }
    }

    fn ddx(&self, s: &[T], y: usize, x: usize) -> T {
        self.gradient_x(&|y, x| s[y * self.cols + x], y, x)
    }

    fn ddy(&self, s: &[T], y: usize, x: usize) -> T {
        self.gradient_y(&|y, x| s[y * self.cols + x], y, x)
    }

    /// `numpy.gradient` along x at one cell, as numpy evaluates it.
    fn gradient_x(&self, f: &impl Fn(usize, usize) -> T, y: usize, x: usize) -> T {
        let last = self.cols - 1;
        if x == 0 {
            (f(y, 1) - f(y, 0)) / self.dx
        } else if x == last {
            (f(y, last) - f(y, last - 1)) / self.dx
        } else {
            (f(y, x + 1) - f(y, x - 1)) / (self.dx + self.dx)
        }
    }

    /// `numpy.gradient` along y at one cell.
    fn gradient_y(&self, f: &impl Fn(usize, usize) -> T, y: usize, x: usize) -> T {
        let last = self.rows - 1;
        if y == 0 {
            (f(1, x) - f(0, x)) / self.dy
        } else if y == last {
            (f(last, x) - f(last - 1, x)) / self.dy
        } else {
            (f(y + 1, x) - f(y - 1, x)) / (self.dy + self.dy)
        }
    }
}

fn cast<T: Float>(v: f64) -> T {
    T::from(v).unwrap_or_else(T::nan)
}

fn check_len(what: &'static str, got: usize, expected: usize) -> Result<()> {
    if got != expected {
        return Err(Error::shape(
            what,
            format!("{expected} values"),
            format!("{got} values"),
        ));
    }
    Ok(())
}
