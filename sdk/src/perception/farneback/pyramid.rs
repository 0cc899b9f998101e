//! Building one pyramid level from the full-resolution image: OpenCV's
//! Gaussian kernel, a separable blur with its reflect-101 border, and its
//! `INTER_LINEAR` resampling coefficients.
//!
//! OpenCV blurs the *full-resolution* image for every level and then
//! resamples it, so at coarse levels most blurred pixels are never read;
//! [`blur_at`] evaluates the blur only at the rows and columns the resampling
//! reads.

/// OpenCV's `cvRound`: nearest integer, ties to even.
pub(super) fn round_half_even(v: f64) -> f64 {
    v.round_ties_even()
}

/// OpenCV's Gaussian kernel (`getGaussianKernel`, f32), including the fixed
/// binomial kernels it uses for small sizes when σ ≤ 0.
pub(super) fn gaussian_kernel(size: usize, sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 {
        match size {
            1 => return vec![1.0],
            3 => return vec![0.25, 0.5, 0.25],
            5 => return vec![0.0625, 0.25, 0.375, 0.25, 0.0625],
            7 => {
                return vec![
                    0.03125, 0.109375, 0.21875, 0.28125, 0.21875, 0.109375, 0.03125,
                ];
            }
            _ => {}
        }
    }
    let sigma = if sigma > 0.0 {
        sigma
    } else {
        size as f64 * 0.15 + 0.35
    };
    // OpenCV works in doubled coordinates, x = 2i − (n − 1), so the exponent
    // is −x²/(8σ²); the centre tap is exp(0) = 1.
    let scale = -0.125 / (sigma * sigma);
    let half = (size - 1) / 2;
    let mut values = Vec::with_capacity(half);
    let mut sum = 0.0f64;
    for i in 0..half {
        let x = 2 * i as i64 + 1 - size as i64;
        let t = ((x * x) as f64 * scale).exp();
        values.push(t);
        sum += t;
    }
    sum *= 2.0;
    sum += 1.0;
    if size % 2 == 0 {
        sum += 1.0;
    }
    let norm = 1.0 / sum;
    let mut kernel = vec![0.0f32; size];
    for (i, &v) in values.iter().enumerate() {
        kernel[i] = (v * norm) as f32;
        kernel[size - 1 - i] = (v * norm) as f32;
    }
    kernel[half] = norm as f32;
    if size % 2 == 0 {
        kernel[half + 1] = norm as f32;
    }
    kernel
}

/// Reflect-101 border index (OpenCV's default border): `-1 → 1`, `n → n − 2`.
pub(super) fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let mut i = i;
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * n - i - 2;
        } else {
            return i as usize;
        }
    }
}

/// Buffers for [`blur_at`], sized for the largest level at construction.
#[derive(Debug, Clone)]
pub(super) struct BlurScratch {
    /// One source row with the reflected border.
    padded_row: Vec<f32>,
    /// Horizontal pass at the needed columns, every row.
    horizontal: Vec<f32>,
}

impl BlurScratch {
    pub(super) fn new(rows: usize, cols: usize, max_kernel: usize) -> Self {
        BlurScratch {
            padded_row: vec![0.0; cols + max_kernel],
            horizontal: vec![0.0; rows * cols],
        }
    }
}

/// Where [`blur_at`] evaluates the blur.
#[derive(Debug, Clone, Copy)]
pub(super) enum Samples<'a> {
    /// Every pixel; the output is `rows × cols`.
    All,
    /// At the given sorted rows and columns; the output is compact,
    /// `rows.len() × cols.len()`.
    At {
        rows: &'a [usize],
        cols: &'a [usize],
    },
}

/// Separable blur of `src` (`rows × cols`) by `kernel`, horizontal pass
/// first as OpenCV's filter engine, evaluated at `samples` into `dst`.
pub(super) fn blur_at(
    src: &[f32],
    (rows, cols): (usize, usize),
    kernel: &[f32],
    samples: Samples<'_>,
    scratch: &mut BlurScratch,
    dst: &mut [f32],
) {
    let half = kernel.len() / 2;
    let (need_rows, need_cols) = match samples {
        Samples::All => (None, None),
        Samples::At { rows, cols } => (Some(rows), Some(cols)),
    };
    let nc = need_cols.map_or(cols, <[usize]>::len);
    let padded = &mut scratch.padded_row[..cols + 2 * half];
    for y in 0..rows {
        let srow = &src[y * cols..(y + 1) * cols];
        padded[half..half + cols].copy_from_slice(srow);
        for i in 0..half {
            padded[half - 1 - i] = srow[reflect101(-1 - i as isize, cols)];
            padded[half + cols + i] = srow[reflect101((cols + i) as isize, cols)];
        }
        let hrow = &mut scratch.horizontal[y * nc..(y + 1) * nc];
        if let Some(need_cols) = need_cols {
            for (h, &x) in hrow.iter_mut().zip(need_cols) {
                let window = &padded[x..x + kernel.len()];
                *h = window
                    .iter()
                    .zip(kernel)
                    .fold(0.0f32, |acc, (&s, &k)| acc + k * s);
            }
        } else {
            // Tap-outer order keeps each output's sum in tap order and lets
            // the inner loop vectorise.
            hrow.fill(0.0);
            for (j, &k) in kernel.iter().enumerate() {
                for (h, &s) in hrow.iter_mut().zip(&padded[j..j + cols]) {
                    *h += k * s;
                }
            }
        }
    }
    let out_rows = need_rows.map_or(rows, <[usize]>::len);
    for ri in 0..out_rows {
        let y = need_rows.map_or(ri, |r| r[ri]);
        let drow = &mut dst[ri * nc..(ri + 1) * nc];
        drow.fill(0.0);
        for (j, &k) in kernel.iter().enumerate() {
            let sy = reflect101(y as isize + j as isize - half as isize, rows);
            let hrow = &scratch.horizontal[sy * nc..(sy + 1) * nc];
            for (d, &h) in drow.iter_mut().zip(hrow) {
                *d += k * h;
            }
        }
    }
}

/// OpenCV `INTER_LINEAR` resampling along one axis.
#[derive(Debug, Clone)]
pub(super) struct Resample1d {
    /// First and second source index per output index.
    first: Vec<usize>,
    second: Vec<usize>,
    w0: Vec<f32>,
    w1: Vec<f32>,
    /// Sorted distinct source indices that are read.
    pub(super) needed: Vec<usize>,
    /// `first` and `second` as positions in `needed`.
    first_slot: Vec<usize>,
    second_slot: Vec<usize>,
}

impl Resample1d {
    /// OpenCV resets the weight at the borders of the horizontal axis only;
    /// vertically it clamps the row indices and keeps the weights.
    fn new(src: usize, dst: usize, horizontal: bool) -> Self {
        let scale = 1.0 / (dst as f64 / src as f64);
        let mut first = Vec::with_capacity(dst);
        let mut second = Vec::with_capacity(dst);
        let mut w0 = Vec::with_capacity(dst);
        let mut w1 = Vec::with_capacity(dst);
        for d in 0..dst {
            let mut f = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let mut s = f.floor() as isize;
            f -= s as f32;
            let last = src as isize - 1;
            if horizontal {
                if s < 0 {
                    f = 0.0;
                    s = 0;
                }
                if s >= last {
                    f = 0.0;
                    s = last;
                }
            }
            first.push(s.clamp(0, last) as usize);
            second.push((s + 1).clamp(0, last) as usize);
            w0.push(1.0 - f);
            w1.push(f);
        }
        let mut needed: Vec<usize> = first.iter().chain(&second).copied().collect();
        needed.sort_unstable();
        needed.dedup();
        let slot = |i: usize| needed.binary_search(&i).unwrap_or(0);
        let first_slot = first.iter().map(|&i| slot(i)).collect();
        let second_slot = second.iter().map(|&i| slot(i)).collect();
        Resample1d {
            first,
            second,
            w0,
            w1,
            needed,
            first_slot,
            second_slot,
        }
    }

    fn len(&self) -> usize {
        self.first.len()
    }
}

/// Bilinear resampling of an image, horizontal pass first (as OpenCV).
#[derive(Debug, Clone)]
pub(super) struct Resample2d {
    src_cols: usize,
    pub(super) x: Resample1d,
    pub(super) y: Resample1d,
}

/// Which source indices a resampling reads: the full image, or the compact
/// `needed rows × needed cols` output of [`blur_at`].
#[derive(Debug, Clone, Copy)]
pub(super) enum Source {
    Full,
    Compact,
}

impl Resample2d {
    pub(super) fn new(src_rows: usize, src_cols: usize, dst_rows: usize, dst_cols: usize) -> Self {
        Resample2d {
            src_cols,
            x: Resample1d::new(src_cols, dst_cols, true),
            y: Resample1d::new(src_rows, dst_rows, false),
        }
    }

    /// Resamples a `channels`-channel image into `dst`
    /// (`dst_rows × dst_cols × channels`), using `rows_buf` (two rows of at
    /// least `dst_cols × channels`).
    pub(super) fn apply(
        &self,
        src: &[f32],
        source: Source,
        channels: usize,
        dst: &mut [f32],
        rows_buf: &mut [Vec<f32>; 2],
    ) {
        let width = self.x.len() * channels;
        let (xs0, xs1, ys0, ys1, stride) = match source {
            Source::Full => (
                &self.x.first,
                &self.x.second,
                &self.y.first,
                &self.y.second,
                self.src_cols * channels,
            ),
            Source::Compact => (
                &self.x.first_slot,
                &self.x.second_slot,
                &self.y.first_slot,
                &self.y.second_slot,
                self.x.needed.len() * channels,
            ),
        };
        let [upper, lower] = rows_buf;
        for (dy, drow) in dst.chunks_exact_mut(width).enumerate() {
            for (buf, sy) in [(&mut *upper, ys0[dy]), (&mut *lower, ys1[dy])] {
                let srow = &src[sy * stride..(sy + 1) * stride];
                let out = &mut buf[..width];
                for (dx, ((&s0, &s1), (&a0, &a1))) in xs0
                    .iter()
                    .zip(xs1)
                    .zip(self.x.w0.iter().zip(&self.x.w1))
                    .enumerate()
                {
                    for c in 0..channels {
                        out[dx * channels + c] =
                            srow[s0 * channels + c] * a0 + srow[s1 * channels + c] * a1;
                    }
                }
            }
            let (b0, b1) = (self.y.w0[dy], self.y.w1[dy]);
            for ((d, &a), &b) in drow.iter_mut().zip(&upper[..width]).zip(&lower[..width]) {
                *d = a * b0 + b * b1;
            }
        }
    }
}
