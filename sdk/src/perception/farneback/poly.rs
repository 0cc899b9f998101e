//! Polynomial expansion: each pixel's neighbourhood fitted by a quadratic
//! under a Gaussian weight (OpenCV's `FarnebackPolyExp`), as separable
//! filters: vertical in f32, horizontal accumulated in f64, exactly the
//! precision OpenCV uses at each step.

/// How [`PolyKernel::expand`] lays out its five coefficients.
#[derive(Debug)]
pub(super) enum Layout<'a> {
    /// `[channel][y][x]`: for the base image, read only at each pixel.
    Planar(&'a mut [f32]),
    /// `[y][x][channel]`: for the current image, sampled bilinearly at
    /// displaced positions, where one pixel's channels should share a line.
    Interleaved(&'a mut [f32]),
}

/// Row buffers for [`PolyKernel::expand`].
#[derive(Debug, Clone)]
pub(super) struct PolyScratch {
    /// Vertical sums (even, odd, squared filter), padded by `n` each side.
    vertical: [Vec<f32>; 3],
    /// The six horizontal accumulators, one row each.
    acc: [Vec<f64>; 6],
}

impl PolyScratch {
    pub(super) fn new(cols: usize, n: usize) -> Self {
        PolyScratch {
            vertical: std::array::from_fn(|_| vec![0.0; cols + 2 * n]),
            acc: std::array::from_fn(|_| vec![0.0; cols]),
        }
    }
}

/// The expansion filters and the inverse Gram entries that turn filter
/// responses into coefficients.
#[derive(Debug, Clone)]
pub(super) struct PolyKernel {
    n: usize,
    /// `g[k]`, `xg[k]`, `xxg[k]` for k = 0..=n (the filters are symmetric).
    g: Vec<f32>,
    xg: Vec<f32>,
    xxg: Vec<f32>,
    ig11: f64,
    ig03: f64,
    ig33: f64,
    ig55: f64,
}

impl PolyKernel {
    pub(super) fn new(n: usize, sigma: f64) -> Self {
        let sigma = if sigma < f64::from(f32::EPSILON) {
            n as f64 * 0.3
        } else {
            sigma
        };
        let ni = n as i64;
        let len = 2 * n + 1;
        let mut g = vec![0.0f32; len];
        let mut s = 0.0f64;
        for x in -ni..=ni {
            let v = ((-(x * x)) as f64 / (2.0 * sigma * sigma)).exp() as f32;
            g[(x + ni) as usize] = v;
            s += f64::from(v);
        }
        let s = 1.0 / s;
        let mut xg = vec![0.0f32; len];
        let mut xxg = vec![0.0f32; len];
        for x in -ni..=ni {
            let i = (x + ni) as usize;
            g[i] = (f64::from(g[i]) * s) as f32;
            xg[i] = x as f32 * g[i];
            xxg[i] = (x * x) as f32 * g[i];
        }
        let (mut g00, mut g11, mut g33, mut g55) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for y in -ni..=ni {
            for x in -ni..=ni {
                let gy = g[(y + ni) as usize];
                let gx = g[(x + ni) as usize];
                let (xf, yf) = (x as f32, y as f32);
                g00 += f64::from(gy * gx);
                g11 += f64::from(gy * gx * xf * xf);
                g33 += f64::from(gy * gx * xf * xf * xf * xf);
                g55 += f64::from(gy * gx * xf * xf * yf * yf);
            }
        }
        #[rustfmt::skip]
        let gram = nalgebra::Matrix6::<f64>::from_row_slice(&[
            g00, 0.0, 0.0, g11, g11, 0.0,
            0.0, g11, 0.0, 0.0, 0.0, 0.0,
            0.0, 0.0, g11, 0.0, 0.0, 0.0,
            g11, 0.0, 0.0, g33, g55, 0.0,
            g11, 0.0, 0.0, g55, g33, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0, g55,
        ]);
        // The Gram matrix of a Gaussian-weighted quadratic basis is positive
        // definite for any σ > 0, so Cholesky cannot fail; fall back to the
        // identity rather than panic if it somehow does.
        let inv = gram
            .cholesky()
            .map(|c| c.inverse())
            .unwrap_or_else(nalgebra::Matrix6::identity);
        PolyKernel {
            n,
            g: g[n..].to_vec(),
            xg: xg[n..].to_vec(),
            xxg: xxg[n..].to_vec(),
            ig11: inv[(1, 1)],
            ig03: inv[(0, 3)],
            ig33: inv[(3, 3)],
            ig55: inv[(5, 5)],
        }
    }

    /// Expands `src` (`rows × cols`) into five coefficients per pixel, in
    /// OpenCV's channel order: `[∂y, ∂x, yy, xx, xy]`.
    pub(super) fn expand(
        &self,
        src: &[f32],
        rows: usize,
        cols: usize,
        out: Layout<'_>,
        scratch: &mut PolyScratch,
    ) {
        let n = self.n;
        let (g, xg, xxg) = (&self.g, &self.xg, &self.xxg);
        let cells = rows * cols;
        let mut out = out;
        for y in 0..rows {
            let [v0, v1, v2] = &mut scratch.vertical;
            let (v0, v1, v2) = (
                &mut v0[..cols + 2 * n],
                &mut v1[..cols + 2 * n],
                &mut v2[..cols + 2 * n],
            );
            // Vertical part: even (1, y²) and odd (y) filters, rows clamped.
            let srow = &src[y * cols..(y + 1) * cols];
            for (x, &s) in srow.iter().enumerate() {
                v0[n + x] = s * g[0];
            }
            v1[n..n + cols].fill(0.0);
            v2[n..n + cols].fill(0.0);
            for k in 1..=n {
                let (g0, g1, g2) = (g[k], xg[k], xxg[k]);
                let above = &src[y.saturating_sub(k) * cols..][..cols];
                let below = &src[(y + k).min(rows - 1) * cols..][..cols];
                let (c0, c1, c2) = (
                    &mut v0[n..n + cols],
                    &mut v1[n..n + cols],
                    &mut v2[n..n + cols],
                );
                for x in 0..cols {
                    let p = above[x] + below[x];
                    c0[x] += g0 * p;
                    c1[x] += g1 * (below[x] - above[x]);
                    c2[x] += g2 * p;
                }
            }
            // Replicate the border columns for the horizontal part.
            for v in [&mut *v0, &mut *v1, &mut *v2] {
                let (left, right) = (v[n], v[n + cols - 1]);
                v[..n].fill(left);
                v[n + cols..].fill(right);
            }
            // Horizontal part, k outer so the x loop vectorises; each
            // accumulator still sums its terms in OpenCV's order.
            let [b1, b2, b3, b4, b5, b6] = &mut scratch.acc;
            let (b1, b2, b3, b4, b5, b6) = (
                &mut b1[..cols],
                &mut b2[..cols],
                &mut b3[..cols],
                &mut b4[..cols],
                &mut b5[..cols],
                &mut b6[..cols],
            );
            let g0 = g[0];
            for x in 0..cols {
                b1[x] = f64::from(v0[n + x] * g0);
                b2[x] = 0.0;
                b3[x] = f64::from(v1[n + x] * g0);
                b4[x] = 0.0;
                b5[x] = f64::from(v2[n + x] * g0);
                b6[x] = 0.0;
            }
            for k in 1..=n {
                let (gk, xgk) = (g[k], xg[k]);
                let (gk64, xxgk64) = (f64::from(g[k]), f64::from(xxg[k]));
                let (p0, m0) = (&v0[n + k..n + k + cols], &v0[n - k..n - k + cols]);
                let (p1, m1) = (&v1[n + k..n + k + cols], &v1[n - k..n - k + cols]);
                let (p2, m2) = (&v2[n + k..n + k + cols], &v2[n - k..n - k + cols]);
                for x in 0..cols {
                    let tg = f64::from(p0[x] + m0[x]);
                    b1[x] += tg * gk64;
                    b4[x] += tg * xxgk64;
                    b2[x] += f64::from((p0[x] - m0[x]) * xgk);
                    b3[x] += f64::from((p1[x] + m1[x]) * gk);
                    b6[x] += f64::from((p1[x] - m1[x]) * xgk);
                    b5[x] += f64::from((p2[x] + m2[x]) * gk);
                }
            }
            let (ig11, ig03, ig33, ig55) = (self.ig11, self.ig03, self.ig33, self.ig55);
            match &mut out {
                Layout::Planar(planes) => {
                    let at = |c: usize| c * cells + y * cols;
                    for x in 0..cols {
                        planes[at(0) + x] = (b3[x] * ig11) as f32;
                        planes[at(1) + x] = (b2[x] * ig11) as f32;
                        planes[at(2) + x] = (b1[x] * ig03 + b5[x] * ig33) as f32;
                        planes[at(3) + x] = (b1[x] * ig03 + b4[x] * ig33) as f32;
                        planes[at(4) + x] = (b6[x] * ig55) as f32;
                    }
                }
                Layout::Interleaved(dst) => {
                    let drow = &mut dst[y * cols * 5..(y + 1) * cols * 5];
                    for (x, d) in drow.chunks_exact_mut(5).enumerate() {
                        d[0] = (b3[x] * ig11) as f32;
                        d[1] = (b2[x] * ig11) as f32;
                        d[2] = (b1[x] * ig03 + b5[x] * ig33) as f32;
                        d[3] = (b1[x] * ig03 + b4[x] * ig33) as f32;
                        d[4] = (b6[x] * ig55) as f32;
                    }
                }
            }
        }
    }
}
