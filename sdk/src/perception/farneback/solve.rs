//! The flow iterations at one level: per-pixel 2×2 systems from both
//! expansions (OpenCV's `FarnebackUpdateMatrices`), averaged over a box
//! window and solved (`FarnebackUpdateFlow_Blur`).
//!
//! OpenCV keeps a full-size matrix image and rebuilds it in stripes behind
//! the solve. Each matrix row enters the box window `m = win/2` rows before
//! its own row is solved and leaves `m + 1` rows after, so here the rows live
//! in a ring of `2m + 2` and are built from the previous iteration's flow
//! just before they enter — the same numbers, a fraction of the memory
//! traffic.

/// Weights that damp the systems in the outermost five pixels (OpenCV's).
const BORDER_WEIGHT: [f32; 5] = [0.14, 0.14, 0.4472, 0.4472, 0.4472];

/// The inputs of one level's iterations.
pub(super) struct LevelView<'a> {
    pub(super) rows: usize,
    pub(super) cols: usize,
    /// Base image expansion, planar `[5][rows][cols]`.
    pub(super) base: &'a [f32],
    /// Current image expansion, interleaved `[rows][cols][5]`.
    pub(super) current: &'a [f32],
}

/// Buffers for [`iterate`], sized once for the largest level.
#[derive(Debug, Clone)]
pub(super) struct SolveScratch {
    ring_rows: usize,
    /// `[slot][channel][x]`.
    ring: Vec<f32>,
    /// Bilinear samples of the current expansion at the displaced positions,
    /// `[channel][x]`, and whether the position was inside.
    sampled: Vec<f32>,
    inside: Vec<f32>,
    /// The flow row as `[dx…][dy…]`.
    flow_planes: Vec<f32>,
    /// Running vertical sums `[channel][pad + x + pad]`, f64 as in OpenCV.
    vsum: Vec<f64>,
    /// Border damping per column (left and right factors multiplied).
    col_weight: Vec<f32>,
}

impl SolveScratch {
    pub(super) fn new(cols: usize, win_size: usize) -> Self {
        let m = win_size / 2;
        let ring_rows = 2 * m + 2;
        SolveScratch {
            ring_rows,
            ring: vec![0.0; ring_rows * 5 * cols],
            sampled: vec![0.0; 5 * cols],
            inside: vec![0.0; cols],
            flow_planes: vec![0.0; 2 * cols],
            vsum: vec![0.0; 5 * (cols + 2 * (m + 1))],
            col_weight: vec![1.0; cols],
        }
    }
}

/// Runs `iterations` box-filter iterations on `flow` (`[y][x][dx, dy]`).
pub(super) fn iterate(
    level: &LevelView<'_>,
    flow: &mut [f32],
    win_size: usize,
    iterations: usize,
    s: &mut SolveScratch,
) {
    let (w, h) = (level.cols, level.rows);
    for (x, cw) in s.col_weight[..w].iter_mut().enumerate() {
        let left = if x < 5 { BORDER_WEIGHT[x] } else { 1.0 };
        let right = if x + 5 >= w {
            BORDER_WEIGHT[w - x - 1]
        } else {
            1.0
        };
        *cw = left * right;
    }
    let m = win_size / 2;
    let scale = 1.0 / (win_size * win_size) as f64;
    let pad = m + 1;
    let vstride = w + 2 * pad;
    let plane = 5 * w;
    for _ in 0..iterations {
        // Matrix rows are built lazily in row order, each from the flow of
        // the previous iteration: row r is built before flow row r is solved.
        let mut next_row = 0;
        let mut ensure = |r: usize, flow: &[f32], s: &mut SolveScratch| {
            while next_row <= r {
                let slot = next_row % s.ring_rows;
                build_row(level, flow, next_row, slot, s);
                next_row += 1;
            }
        };
        ensure(m.saturating_sub(1).min(h - 1), flow, s);
        {
            let first = &s.ring[0..plane];
            for c in 0..5 {
                let vs = &mut s.vsum[c * vstride + pad..c * vstride + pad + w];
                for (v, &a) in vs.iter_mut().zip(&first[c * w..(c + 1) * w]) {
                    *v = f64::from(a * (m + 2) as f32);
                }
            }
            for y in 1..m {
                let slot = y.min(h - 1) % s.ring_rows;
                let row = &s.ring[slot * plane..(slot + 1) * plane];
                for c in 0..5 {
                    let vs = &mut s.vsum[c * vstride + pad..c * vstride + pad + w];
                    for (v, &a) in vs.iter_mut().zip(&row[c * w..(c + 1) * w]) {
                        *v += f64::from(a);
                    }
                }
            }
        }
        for y in 0..h {
            let entering = (y + m).min(h - 1);
            ensure(entering, flow, s);
            let leaving = y.saturating_sub(m + 1);
            let (es, ls) = (entering % s.ring_rows, leaving % s.ring_rows);
            for c in 0..5 {
                let e = &s.ring[es * plane + c * w..es * plane + (c + 1) * w];
                let l = &s.ring[ls * plane + c * w..ls * plane + (c + 1) * w];
                let vs = &mut s.vsum[c * vstride..(c + 1) * vstride];
                for ((v, &a), &b) in vs[pad..pad + w].iter_mut().zip(e).zip(l) {
                    // OpenCV subtracts in f32, then accumulates in f64.
                    *v += f64::from(a - b);
                }
                let (first, last) = (vs[pad], vs[pad + w - 1]);
                vs[..pad].fill(first);
                vs[pad + w..].fill(last);
            }
            solve_row(
                &s.vsum,
                vstride,
                m,
                scale,
                &mut flow[y * w * 2..(y + 1) * w * 2],
            );
        }
    }
}

/// Horizontal running box sums of the five channels and the 2×2 solve.
fn solve_row(vsum: &[f64], vstride: usize, m: usize, scale: f64, flow: &mut [f32]) {
    let pad = m + 1;
    let ch: [&[f64]; 5] = std::array::from_fn(|c| &vsum[c * vstride..(c + 1) * vstride]);
    let mut acc = [0.0f64; 5];
    for c in 0..5 {
        acc[c] = ch[c][pad] * (m + 2) as f64;
        for x in 1..m {
            acc[c] += ch[c][pad + x];
        }
    }
    for (x, f) in flow.chunks_exact_mut(2).enumerate() {
        // Window [x − m, x + m]: add column x + m, drop column x − m − 1.
        let (add, sub) = (pad + x + m, pad + x - m - 1);
        for c in 0..5 {
            acc[c] += ch[c][add] - ch[c][sub];
        }
        let g11 = acc[0] * scale;
        let g12 = acc[1] * scale;
        let g22 = acc[2] * scale;
        let h1 = acc[3] * scale;
        let h2 = acc[4] * scale;
        let idet = 1.0 / (g11 * g22 - g12 * g12 + 1e-3);
        f[0] = ((g11 * h2 - g12 * h1) * idet) as f32;
        f[1] = ((g22 * h1 - g12 * h2) * idet) as f32;
    }
}

/// Builds matrix row `y` into ring `slot` from the flow at that row.
fn build_row(level: &LevelView<'_>, flow: &[f32], y: usize, slot: usize, s: &mut SolveScratch) {
    let (w, h) = (level.cols, level.rows);
    let cells = w * h;
    let stride = w * 5;
    let frow = &flow[y * w * 2..(y + 1) * w * 2];
    let r1 = level.current;
    let (wf, hf) = ((w - 1) as f32, (h - 1) as f32);
    // Pass 1: bilinear samples of the current expansion (a gather, scalar),
    // and the flow split into planes for pass 2.
    {
        let sampled = &mut s.sampled[..5 * w];
        let (dxs, dys) = s.flow_planes.split_at_mut(w);
        for (x, d) in frow.chunks_exact(2).enumerate() {
            dxs[x] = d[0];
            dys[x] = d[1];
            let fx = x as f32 + d[0];
            let fy = y as f32 + d[1];
            // floor(fx) in [0, w − 2] ⇔ fx in [0, w − 1); NaN is outside.
            let inside = fx >= 0.0 && fy >= 0.0 && fx < wf && fy < hf;
            s.inside[x] = if inside { 1.0 } else { 0.0 };
            let mut v = [0.0f32; 5];
            if inside {
                let (xi, yi) = (fx as usize, fy as usize);
                let (ax, ay) = (fx - xi as f32, fy - yi as f32);
                let a00 = (1.0 - ax) * (1.0 - ay);
                let a01 = ax * (1.0 - ay);
                let a10 = (1.0 - ax) * ay;
                let a11 = ax * ay;
                let at = yi * stride + xi * 5;
                if let (Some(p), Some(q)) =
                    (r1.get(at..at + 10), r1.get(at + stride..at + stride + 10))
                {
                    for c in 0..5 {
                        v[c] = a00 * p[c] + a01 * p[5 + c] + a10 * q[c] + a11 * q[5 + c];
                    }
                }
            }
            for c in 0..5 {
                sampled[c * w + x] = v[c];
            }
        }
    }
    // Pass 2: the systems, elementwise (vectorises).
    let top = if y < 5 { BORDER_WEIGHT[y] } else { 1.0 };
    let bottom = if y + 5 >= h {
        BORDER_WEIGHT[h - y - 1]
    } else {
        1.0
    };
    let base: [&[f32]; 5] =
        std::array::from_fn(|c| &level.base[c * cells + y * w..c * cells + (y + 1) * w]);
    let [b0, b1, b2, b3, b4] = base;
    let sampled = &s.sampled[..5 * w];
    let (i0, rest) = sampled.split_at(w);
    let (i1, rest) = rest.split_at(w);
    let (i2, rest) = rest.split_at(w);
    let (i3, i4) = rest.split_at(w);
    let plane = 5 * w;
    let out = &mut s.ring[slot * plane..(slot + 1) * plane];
    let (o0, rest) = out.split_at_mut(w);
    let (o1, rest) = rest.split_at_mut(w);
    let (o2, rest) = rest.split_at_mut(w);
    let (o3, o4) = rest.split_at_mut(w);
    let (dxs, dys) = s.flow_planes.split_at(w);
    systems_row(
        [b0, b1, b2, b3, b4],
        [i0, i1, i2, i3, i4],
        &dxs[..w],
        &dys[..w],
        &s.inside[..w],
        &s.col_weight[..w],
        [top, bottom],
        [o0, o1, o2, o3, o4],
    );
}

/// Pass 2 of [`build_row`]: the five system entries per pixel. A function of
/// its own so every slice is a distinct argument, which lets the compiler
/// vectorise the loop.
#[allow(clippy::too_many_arguments)]
fn systems_row(
    base: [&[f32]; 5],
    sampled: [&[f32]; 5],
    dxs: &[f32],
    dys: &[f32],
    inside: &[f32],
    col_weight: &[f32],
    [top, bottom]: [f32; 2],
    out: [&mut [f32]; 5],
) {
    let w = dxs.len();
    let [b0, b1, b2, b3, b4] = base.map(|b| &b[..w]);
    let [i0, i1, i2, i3, i4] = sampled.map(|v| &v[..w]);
    let [o0, o1, o2, o3, o4] = out.map(|o| &mut o[..w]);
    let (dys, inside, col_weight) = (&dys[..w], &inside[..w], &col_weight[..w]);
    for x in 0..w {
        let (dx, dy) = (dxs[x], dys[x]);
        // Selects rather than branches, so the loop vectorises.
        let is_in = inside[x] > 0.5;
        let mut p4 = if is_in { (b2[x] + i2[x]) * 0.5 } else { b2[x] };
        let mut p5 = if is_in { (b3[x] + i3[x]) * 0.5 } else { b3[x] };
        let mut p6 = if is_in {
            (b4[x] + i4[x]) * 0.25
        } else {
            b4[x] * 0.5
        };
        let mut p2 = (b0[x] - i0[x]) * 0.5;
        let mut p3 = (b1[x] - i1[x]) * 0.5;
        p2 += p4 * dy + p6 * dx;
        p3 += p6 * dy + p5 * dx;
        // OpenCV multiplies left, right, top, bottom factors in that order,
        // and only at the border; ×1 elsewhere is exact.
        let k = col_weight[x] * top * bottom;
        p2 *= k;
        p3 *= k;
        p4 *= k;
        p5 *= k;
        p6 *= k;
        o0[x] = p4 * p4 + p6 * p6;
        o1[x] = (p4 + p5) * p6;
        o2[x] = p5 * p5 + p6 * p6;
        o3[x] = p4 * p2 + p6 * p3;
        o4[x] = p6 * p2 + p5 * p3;
    }
}
