//! Dense flow → coarse grid of block means.
//!
//! The reference pipeline pads the flow with zeros to a multiple of the block
//! (25 px) and averages each block, so 320×427 becomes 13×18 and the last row
//! and column of cells are diluted by the padding. [`GridReducer::block_mean`]
//! reproduces that exactly. [`GridReducer::upsampled_block_mean`] computes the
//! same cells from a flow at lower resolution, as if the flow had been
//! bilinearly upsampled first (for the fast mode).
//!
//! Both are separable weightings `cell = Σ_rows Σ_cols w_row · w_col · flow`,
//! built once; reducing a flow allocates nothing.

use crate::error::{Error, Result};

/// Per source index along one axis: up to two `(cell, weight)` contributions.
#[derive(Debug, Clone)]
struct AxisWeights {
    taps: Vec<[(usize, f64); 2]>,
    cells: usize,
}

impl AxisWeights {
    /// Each source index belongs to cell `i / block` with weight `1 / block`;
    /// cells past the end of the source count the missing indices as zeros.
    fn block_mean(len: usize, block: usize) -> Self {
        let w = 1.0 / block as f64;
        AxisWeights {
            taps: (0..len)
                .map(|i| [(i / block, w), (i / block, 0.0)])
                .collect(),
            cells: len.div_ceil(block),
        }
    }

    /// A source of `src_len` samples covering `full_len` pixels (sample `s`
    /// centred on pixel `(s + 0.5)·full/src − 0.5`), upsampled linearly
    /// (edge samples extended), then block-averaged over `full_len` pixels
    /// with zero padding.
    fn upsampled_block_mean(src_len: usize, full_len: usize, block: usize) -> Self {
        let cells = full_len.div_ceil(block);
        let mut dense = vec![vec![0.0f64; cells]; src_len];
        let ratio = src_len as f64 / full_len as f64;
        for p in 0..full_len {
            let f = ((p as f64 + 0.5) * ratio - 0.5).clamp(0.0, (src_len - 1) as f64);
            let s0 = f.floor() as usize;
            let s1 = (s0 + 1).min(src_len - 1);
            let a = f - s0 as f64;
            let cell = p / block;
            dense[s0][cell] += (1.0 - a) / block as f64;
            dense[s1][cell] += a / block as f64;
        }
        let taps = dense
            .iter()
            .map(|row| {
                let mut nz = row.iter().enumerate().filter(|(_, w)| **w != 0.0);
                let first = nz.next().map_or((0, 0.0), |(c, &w)| (c, w));
                let second = nz.next().map_or((first.0, 0.0), |(c, &w)| (c, w));
                [first, second]
            })
            .collect();
        AxisWeights { taps, cells }
    }
}

/// Reduces a dense two-component flow to a grid of cells.
#[derive(Debug, Clone)]
pub struct GridReducer {
    src_rows: usize,
    src_cols: usize,
    rows: AxisWeights,
    cols: AxisWeights,
    /// Multiplies u and v, for a flow measured in other pixels than the grid's.
    gain: [f64; 2],
    row_sums: Vec<f64>,
    acc: Vec<f64>,
}

impl GridReducer {
    /// Zero-padded `block × block` means of a `rows × cols` flow (the
    /// reference reduction).
    pub fn block_mean(rows: usize, cols: usize, block: usize) -> Result<Self> {
        check(rows, cols, block)?;
        Ok(Self::with_axes(
            rows,
            cols,
            AxisWeights::block_mean(rows, block),
            AxisWeights::block_mean(cols, block),
            [1.0, 1.0],
        ))
    }

    /// The cells of [`GridReducer::block_mean`] over a `full_rows × full_cols`
    /// image, computed from a flow at `src_rows × src_cols` (in that flow's
    /// pixels) that is upsampled bilinearly to the full size.
    pub fn upsampled_block_mean(
        src_rows: usize,
        src_cols: usize,
        full_rows: usize,
        full_cols: usize,
        block: usize,
    ) -> Result<Self> {
        check(full_rows, full_cols, block)?;
        if src_rows == 0 || src_cols == 0 || src_rows > full_rows || src_cols > full_cols {
            return Err(Error::invalid(
                "grid source size",
                format!("{src_rows}x{src_cols} for a {full_rows}x{full_cols} image"),
            ));
        }
        Ok(Self::with_axes(
            src_rows,
            src_cols,
            AxisWeights::upsampled_block_mean(src_rows, full_rows, block),
            AxisWeights::upsampled_block_mean(src_cols, full_cols, block),
            [
                full_cols as f64 / src_cols as f64,
                full_rows as f64 / src_rows as f64,
            ],
        ))
    }

    fn with_axes(
        src_rows: usize,
        src_cols: usize,
        rows: AxisWeights,
        cols: AxisWeights,
        gain: [f64; 2],
    ) -> Self {
        let cells = rows.cells * cols.cells;
        GridReducer {
            src_rows,
            src_cols,
            row_sums: vec![0.0; cols.cells * 2],
            acc: vec![0.0; cells * 2],
            rows,
            cols,
            gain,
        }
    }

    /// Grid rows.
    pub fn grid_rows(&self) -> usize {
        self.rows.cells
    }

    /// Grid columns.
    pub fn grid_cols(&self) -> usize {
        self.cols.cells
    }

    /// `(rows, cols)` of the flow this reducer takes.
    pub fn source_size(&self) -> (usize, usize) {
        (self.src_rows, self.src_cols)
    }

    /// Reduces `flow` (`[y][x][u, v]`) into `out` (`[row][col][u, v]`).
    pub fn reduce(&mut self, flow: &[f32], out: &mut [f32]) -> Result<()> {
        let (gr, gc) = (self.rows.cells, self.cols.cells);
        if flow.len() != self.src_rows * self.src_cols * 2 {
            return Err(Error::shape(
                "flow",
                format!("{}x{}x2", self.src_rows, self.src_cols),
                format!("{} values", flow.len()),
            ));
        }
        if out.len() != gr * gc * 2 {
            return Err(Error::shape(
                "grid",
                format!("{gr}x{gc}x2"),
                format!("{} values", out.len()),
            ));
        }
        self.acc.fill(0.0);
        let width = self.src_cols * 2;
        for (row, row_taps) in flow.chunks_exact(width).zip(&self.rows.taps) {
            self.row_sums.fill(0.0);
            for (px, col_taps) in row.chunks_exact(2).zip(&self.cols.taps) {
                for &(cell, w) in col_taps {
                    self.row_sums[cell * 2] += w * f64::from(px[0]);
                    self.row_sums[cell * 2 + 1] += w * f64::from(px[1]);
                }
            }
            for &(cell_row, w) in row_taps {
                if w == 0.0 {
                    continue;
                }
                let acc = &mut self.acc[cell_row * gc * 2..(cell_row + 1) * gc * 2];
                for (a, &s) in acc.iter_mut().zip(&self.row_sums) {
                    *a += w * s;
                }
            }
        }
        for (o, a) in out.chunks_exact_mut(2).zip(self.acc.chunks_exact(2)) {
            o[0] = (a[0] * self.gain[0]) as f32;
            o[1] = (a[1] * self.gain[1]) as f32;
        }
        Ok(())
    }
}

fn check(rows: usize, cols: usize, block: usize) -> Result<()> {
    if block == 0 || rows == 0 || cols == 0 {
        return Err(Error::invalid(
            "grid",
            format!("block {block} over {rows}x{cols}"),
        ));
    }
    Ok(())
}
