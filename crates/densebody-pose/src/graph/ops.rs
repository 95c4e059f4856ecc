//! The kernels of the pose models' op set over NHWC f32 activations: convolution
//! (depthwise, 1x1 and im2col through the `gemm` crate), channel / spatial
//! padding, 2x2 max-pooling, bilinear resize, depth-to-space, and element-wise
//! ops. Rows of the output are independent, so every kernel runs them on rayon
//! when the graph runs on more than one thread.

use rayon::prelude::*;

/// A clamp fused into the op that produces a value (ONNX `Clip` after a `Conv`
/// or `Add`: ReLU6 and ReLU in these models).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Clamp {
    pub lo: f32,
    pub hi: f32,
}

impl Clamp {
    #[inline(always)]
    fn apply(self, v: &mut [f32]) {
        for x in v {
            // `max` then `min` as ONNX Clip does; NaN stays NaN.
            *x = if *x < self.lo {
                self.lo
            } else if *x > self.hi {
                self.hi
            } else {
                *x
            };
        }
    }
}

#[inline(always)]
fn clamp_opt(c: Option<Clamp>, v: &mut [f32]) {
    if let Some(c) = c {
        c.apply(v);
    }
}

/// Output buffers recycled within one graph run. A buffer at least as large as
/// asked for is cut to size, its stale values left for the kernel to overwrite
/// (every kernel writes all of its output), so no op pays for a fresh
/// allocation or for zeroing.
#[derive(Default)]
pub(crate) struct Buffers(Vec<Vec<f32>>);

impl Buffers {
    /// A buffer of `n` floats (contents unspecified).
    pub(crate) fn take(&mut self, n: usize) -> Vec<f32> {
        let best = (self.0.iter().enumerate())
            .filter(|(_, b)| b.capacity() >= n)
            .min_by_key(|(_, b)| b.capacity())
            .map(|(i, _)| i);
        match best {
            Some(i) => {
                let mut b = self.0.swap_remove(i);
                if b.len() >= n {
                    b.truncate(n);
                } else {
                    b.resize(n, 0.0);
                }
                b
            }
            None => vec![0.0; n],
        }
    }

    /// Returns a buffer for reuse.
    pub(crate) fn give(&mut self, b: Vec<f32>) {
        if b.capacity() > 0 {
            self.0.push(b);
        }
    }
}

/// Outputs below this many floats run on one thread.
const PARALLEL_MIN_FLOATS: usize = 32 * 1024;
/// Matrix products below this many multiply-adds run on one thread.
const PARALLEL_MIN_MACS: usize = 4 << 20;

/// A kernel that fills one output row at a time. `row` is `#[inline(always)]` in
/// every implementation, so that it is compiled inside `pulp`'s dispatch for the
/// CPU's vector width (AVX2 / AVX-512): its plain loops vectorise there.
trait Rows: Sync {
    fn row(&self, index: usize, row: &mut [f32]);
}

/// Rows `first..` of one contiguous run, inside the dispatch.
struct RowRun<'a, K> {
    kernel: &'a K,
    first: usize,
    out: &'a mut [f32],
    row_len: usize,
}

impl<K: Rows> pulp::WithSimd for RowRun<'_, K> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        for (i, row) in self.out.chunks_mut(self.row_len).enumerate() {
            self.kernel.row(self.first + i, row);
        }
    }
}

/// Runs `kernel` over the `row_len`-float rows of `out`, in parallel when
/// `threads > 1`.
fn for_rows<K: Rows>(out: &mut [f32], row_len: usize, threads: usize, kernel: &K) {
    if row_len == 0 {
        return;
    }
    let arch = pulp::Arch::new();
    // Splitting a small op costs more in hand-offs than it gains.
    if threads > 1 && out.len() >= PARALLEL_MIN_FLOATS && out.len() > row_len {
        out.par_chunks_mut(row_len)
            .enumerate()
            .for_each(|(i, row)| {
                arch.dispatch(RowRun {
                    kernel,
                    first: i,
                    out: row,
                    row_len,
                })
            });
    } else {
        arch.dispatch(RowRun {
            kernel,
            first: 0,
            out,
            row_len,
        });
    }
}

/// Geometry of one convolution: input `h x w x cin`, output `oh x ow x cout`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct ConvGeom {
    pub h: usize,
    pub w: usize,
    pub cin: usize,
    pub cout: usize,
    pub kh: usize,
    pub kw: usize,
    pub sh: usize,
    pub sw: usize,
    /// Top and left padding (bottom / right follow from the output size).
    pub pt: usize,
    pub pl: usize,
    pub oh: usize,
    pub ow: usize,
}

impl ConvGeom {
    /// The input row / column tap `k` of output row / column `o` reads, if inside.
    #[inline(always)]
    fn src(o: usize, s: usize, k: usize, pad: usize, len: usize) -> Option<usize> {
        (o * s + k).checked_sub(pad).filter(|&i| i < len)
    }
}

#[derive(Clone, Debug)]
pub(crate) enum ConvKind {
    /// One filter per channel (`group == cin == cout`): weights `[kh][kw][c]`.
    Depthwise,
    /// 1x1, stride 1, no padding: one matrix product. Weights `[cin][cout]`.
    Pointwise,
    /// Anything else with `group == 1`: im2col, then a matrix product. Weights
    /// `[kh][kw][cin][cout]`.
    General,
    /// `group == 1` with at most [`FEW_OUT`] outputs: direct. Weights
    /// `[cout][kh][kw][cin]`.
    FewOut,
}

#[derive(Clone, Debug)]
pub(crate) struct Conv {
    pub geom: ConvGeom,
    pub kind: ConvKind,
    pub weights: Vec<f32>,
    pub bias: Vec<f32>,
    pub clamp: Option<Clamp>,
}

/// Output channels up to which a convolution runs direct ([`ConvKind::FewOut`]).
pub(crate) const FEW_OUT: usize = 4;

/// Lanes a depthwise accumulator block holds: two AVX2 registers, the compiler
/// keeps the fixed-size arrays in registers across the taps.
const DW_BLOCK: usize = 16;

impl Conv {
    /// `out = clamp(bias + a * weights)` (`a`: m x k).
    fn product(&self, m: usize, k: usize, a: &[f32], out: &mut [f32], threads: usize) {
        matmul_bias(
            (m, self.geom.cout, k),
            a,
            &self.weights,
            &self.bias,
            out,
            threads,
        );
        if let Some(c) = self.clamp {
            clamp_into(out, c, self.geom.ow * self.geom.cout, threads);
        }
    }

    pub(crate) fn forward(&self, x: &[f32], threads: usize, bufs: &mut Buffers) -> Vec<f32> {
        let g = &self.geom;
        let mut out = bufs.take(g.oh * g.ow * g.cout);
        match self.kind {
            ConvKind::Depthwise => {
                for_rows(
                    &mut out,
                    g.ow * g.cout,
                    threads,
                    &DepthwiseRows { conv: self, x },
                );
            }
            ConvKind::Pointwise => {
                self.product(g.oh * g.ow, g.cin, x, &mut out, threads);
            }
            ConvKind::FewOut => {
                for_rows(
                    &mut out,
                    g.ow * g.cout,
                    threads,
                    &FewOutRows { conv: self, x },
                );
            }
            ConvKind::General => {
                let kdim = g.kh * g.kw * g.cin;
                let mut cols = bufs.take(g.oh * g.ow * kdim);
                for_rows(&mut cols, g.ow * kdim, threads, &Im2colRows { g, x });
                self.product(g.oh * g.ow, kdim, &cols, &mut out, threads);
                bufs.give(cols);
            }
        }
        out
    }
}

struct DepthwiseRows<'a> {
    conv: &'a Conv,
    x: &'a [f32],
}

impl Rows for DepthwiseRows<'_> {
    #[inline(always)]
    fn row(&self, oy: usize, row: &mut [f32]) {
        let c = self.conv;
        depthwise_row(&c.geom, self.x, &c.weights, &c.bias, oy, row);
        clamp_opt(c.clamp, row);
    }
}

#[inline(always)]
fn depthwise_row(g: &ConvGeom, x: &[f32], wt: &[f32], bias: &[f32], oy: usize, row: &mut [f32]) {
    let c = g.cin;
    let mut c0 = 0;
    while c0 + DW_BLOCK <= c {
        depthwise_block::<DW_BLOCK>(g, x, wt, bias, oy, row, c0);
        c0 += DW_BLOCK;
    }
    if c0 + 8 <= c {
        depthwise_block::<8>(g, x, wt, bias, oy, row, c0);
        c0 += 8;
    }
    while c0 < c {
        depthwise_block::<1>(g, x, wt, bias, oy, row, c0);
        c0 += 1;
    }
}

/// Channels `c0..c0 + B` of one output row. The block's weights and the input
/// rows it reads stay in L1 across the row; the accumulator stays in registers
/// across the taps.
#[inline(always)]
fn depthwise_block<const B: usize>(
    g: &ConvGeom,
    x: &[f32],
    wt: &[f32],
    bias: &[f32],
    oy: usize,
    row: &mut [f32],
    c0: usize,
) {
    let c = g.cin;
    // Every read below is at `(iy * w + ix) * c + c0 + l` with iy < h, ix < w,
    // l < B (the tap ranges are clipped to the input), or at
    // `(ky * kw + kx) * c + c0 + l` with ky < kh, kx < kw: these bounds make
    // all of them in range.
    assert!(
        c0 + B <= c
            && x.len() >= g.h * g.w * c
            && wt.len() >= g.kh * g.kw * c
            && row.len() >= g.ow * c
            && bias.len() >= c
    );
    let ky0 = g.pt.saturating_sub(oy * g.sh);
    let ky1 = g.kh.min((g.h + g.pt).saturating_sub(oy * g.sh));
    let mut init = [0.0f32; B];
    init.copy_from_slice(&bias[c0..c0 + B]);
    for ox in 0..g.ow {
        let kx0 = g.pl.saturating_sub(ox * g.sw);
        let kx1 = g.kw.min((g.w + g.pl).saturating_sub(ox * g.sw));
        let mut acc = init;
        for ky in ky0..ky1 {
            let iy = oy * g.sh + ky - g.pt;
            for kx in kx0..kx1 {
                let ix = ox * g.sw + kx - g.pl;
                let xi = (iy * g.w + ix) * c + c0;
                let wi = (ky * g.kw + kx) * c + c0;
                for (l, a) in acc.iter_mut().enumerate() {
                    // SAFETY: in range by the assert above (iy < h, ix < w, l < B).
                    let (xv, wv) = unsafe { (*x.get_unchecked(xi + l), *wt.get_unchecked(wi + l)) };
                    *a += xv * wv;
                }
            }
        }
        row[ox * c + c0..ox * c + c0 + B].copy_from_slice(&acc);
    }
}

/// Direct convolution for few output channels (a 1-channel head on a full-size
/// map), where im2col would write a large matrix for a one-column product.
/// Weights `[cout][kh][kw][cin]`.
struct FewOutRows<'a> {
    conv: &'a Conv,
    x: &'a [f32],
}

impl Rows for FewOutRows<'_> {
    #[inline(always)]
    fn row(&self, oy: usize, row: &mut [f32]) {
        let (c, g, x) = (self.conv, &self.conv.geom, self.x);
        let ky0 = g.pt.saturating_sub(oy * g.sh);
        let ky1 = g.kh.min((g.h + g.pt).saturating_sub(oy * g.sh));
        for ox in 0..g.ow {
            let kx0 = g.pl.saturating_sub(ox * g.sw);
            let kx1 = g.kw.min((g.w + g.pl).saturating_sub(ox * g.sw));
            for co in 0..g.cout {
                // Lane-wise partial sums (vectorised), added up at the end.
                let mut lanes = [0.0f32; 8];
                let mut tail = 0.0f32;
                for ky in ky0..ky1 {
                    let iy = oy * g.sh + ky - g.pt;
                    for kx in kx0..kx1 {
                        let ix = ox * g.sw + kx - g.pl;
                        let xs = &x[(iy * g.w + ix) * g.cin..][..g.cin];
                        let ws = &c.weights[((co * g.kh + ky) * g.kw + kx) * g.cin..][..g.cin];
                        let (xc, wc) = (xs.chunks_exact(8), ws.chunks_exact(8));
                        for (a, b) in xc.remainder().iter().zip(wc.remainder()) {
                            tail += a * b;
                        }
                        for (a, b) in xc.zip(wc) {
                            for l in 0..8 {
                                lanes[l] += a[l] * b[l];
                            }
                        }
                    }
                }
                row[ox * g.cout + co] = lanes.iter().sum::<f32>() + tail + c.bias[co];
            }
        }
        clamp_opt(c.clamp, row);
    }
}

struct Im2colRows<'a> {
    g: &'a ConvGeom,
    x: &'a [f32],
}

impl Rows for Im2colRows<'_> {
    #[inline(always)]
    fn row(&self, oy: usize, row: &mut [f32]) {
        im2col_row(self.g, self.x, oy, row);
    }
}

#[inline(always)]
fn im2col_row(g: &ConvGeom, x: &[f32], oy: usize, row: &mut [f32]) {
    let kdim = g.kh * g.kw * g.cin;
    for ox in 0..g.ow {
        let dst = &mut row[ox * kdim..(ox + 1) * kdim];
        for ky in 0..g.kh {
            let iy = ConvGeom::src(oy, g.sh, ky, g.pt, g.h);
            for kx in 0..g.kw {
                let d = &mut dst[(ky * g.kw + kx) * g.cin..(ky * g.kw + kx + 1) * g.cin];
                match (iy, ConvGeom::src(ox, g.sw, kx, g.pl, g.w)) {
                    (Some(iy), Some(ix)) => {
                        d.copy_from_slice(&x[(iy * g.w + ix) * g.cin..][..g.cin])
                    }
                    _ => d.fill(0.0),
                }
            }
        }
    }
}

/// `out (m x n) = a (m x k) * b (k x n) + bias` (row-major, bias per column).
fn matmul_bias(
    (m, n, k): (usize, usize, usize),
    a: &[f32],
    b: &[f32],
    bias: &[f32],
    out: &mut [f32],
    threads: usize,
) {
    assert!(a.len() >= m * k && b.len() >= k * n && out.len() >= m * n && bias.len() == n);
    for r in out.chunks_mut(n).take(m) {
        r.copy_from_slice(bias);
    }
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    let par = if threads > 1 && m * n * k >= PARALLEL_MIN_MACS {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // Computed as out^T = b^T a^T: every operand is then column-major with unit
    // row stride, the layout the `gemm` crate reads without repacking, so the
    // weights (`b`, the large operand) are not copied on every call.
    // SAFETY: the assert above bounds every operand for the shapes and strides
    // passed; `out` is borrowed mutably, so nothing else writes it.
    unsafe {
        gemm::gemm(
            n,
            m,
            k,
            out.as_mut_ptr(),
            n as isize,
            1,
            true,
            b.as_ptr(),
            n as isize,
            1,
            a.as_ptr(),
            k as isize,
            1,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        )
    }
}

/// Constant padding of an `h x w x c` activation: `before` / `after` are
/// `[c, h, w]` counts.
pub(crate) fn pad(
    x: &[f32],
    (h, w, c): (usize, usize, usize),
    before: [usize; 3],
    after: [usize; 3],
    value: f32,
    threads: usize,
    bufs: &mut Buffers,
) -> Vec<f32> {
    let (oc, oh, ow) = (
        before[0] + c + after[0],
        before[1] + h + after[1],
        before[2] + w + after[2],
    );
    let mut out = bufs.take(oh * ow * oc);
    out.fill(value);
    let k = PadRows {
        x,
        hwc: (h, w, c),
        before,
        oc,
    };
    for_rows(&mut out, ow * oc, threads, &k);
    out
}

struct PadRows<'a> {
    x: &'a [f32],
    hwc: (usize, usize, usize),
    before: [usize; 3],
    oc: usize,
}

impl Rows for PadRows<'_> {
    #[inline(always)]
    fn row(&self, oy: usize, row: &mut [f32]) {
        let (h, w, c) = self.hwc;
        let Some(iy) = oy.checked_sub(self.before[1]).filter(|&y| y < h) else {
            return;
        };
        for ix in 0..w {
            let o = (self.before[2] + ix) * self.oc + self.before[0];
            row[o..o + c].copy_from_slice(&self.x[(iy * w + ix) * c..][..c]);
        }
    }
}

/// Max-pooling with a `k x k` window and stride `s`, no padding.
pub(crate) fn max_pool(
    x: &[f32],
    (h, w, c): (usize, usize, usize),
    k: usize,
    s: usize,
    threads: usize,
    bufs: &mut Buffers,
) -> Vec<f32> {
    let (oh, ow) = ((h - k) / s + 1, (w - k) / s + 1);
    let mut out = bufs.take(oh * ow * c);
    for_rows(
        &mut out,
        ow * c,
        threads,
        &PoolRows {
            x,
            wc: (w, c),
            ow,
            k,
            s,
        },
    );
    out
}

struct PoolRows<'a> {
    x: &'a [f32],
    wc: (usize, usize),
    ow: usize,
    k: usize,
    s: usize,
}

impl Rows for PoolRows<'_> {
    #[inline(always)]
    fn row(&self, oy: usize, row: &mut [f32]) {
        let ((w, c), (k, s)) = (self.wc, (self.k, self.s));
        for ox in 0..self.ow {
            let o = &mut row[ox * c..(ox + 1) * c];
            o.fill(f32::NEG_INFINITY);
            for ky in 0..k {
                for kx in 0..k {
                    let xs = &self.x[((oy * s + ky) * w + ox * s + kx) * c..][..c];
                    for (o, &v) in o.iter_mut().zip(xs) {
                        *o = o.max(v);
                    }
                }
            }
        }
    }
}

/// Source index and weight of output coordinate `o` under ONNX's `half_pixel`
/// mapping, clamped to the input as linear resizing does.
fn half_pixel(o: usize, out_len: usize, in_len: usize) -> (usize, usize, f32) {
    let scale = out_len as f32 / in_len as f32;
    let s = ((o as f32 + 0.5) / scale - 0.5).clamp(0.0, (in_len - 1) as f32);
    let i0 = s.floor() as usize;
    let i1 = (i0 + 1).min(in_len - 1);
    (i0, i1, s - i0 as f32)
}

/// Bilinear resize (`half_pixel`) of an `h x w x c` activation to `oh x ow`.
pub(crate) fn resize_bilinear(
    x: &[f32],
    (h, w, c): (usize, usize, usize),
    (oh, ow): (usize, usize),
    threads: usize,
    bufs: &mut Buffers,
) -> Vec<f32> {
    let k = ResizeRows {
        x,
        hwc: (h, w, c),
        oh,
        cols: (0..ow).map(|o| half_pixel(o, ow, w)).collect(),
    };
    let mut out = bufs.take(oh * ow * c);
    for_rows(&mut out, ow * c, threads, &k);
    out
}

struct ResizeRows<'a> {
    x: &'a [f32],
    hwc: (usize, usize, usize),
    oh: usize,
    cols: Vec<(usize, usize, f32)>,
}

impl Rows for ResizeRows<'_> {
    #[inline(always)]
    fn row(&self, oy: usize, row: &mut [f32]) {
        let (h, w, c) = self.hwc;
        let x = self.x;
        let (y0, y1, fy) = half_pixel(oy, self.oh, h);
        for (ox, &(x0, x1, fx)) in self.cols.iter().enumerate() {
            let o = &mut row[ox * c..(ox + 1) * c];
            let p00 = &x[(y0 * w + x0) * c..][..c];
            let p01 = &x[(y0 * w + x1) * c..][..c];
            let p10 = &x[(y1 * w + x0) * c..][..c];
            let p11 = &x[(y1 * w + x1) * c..][..c];
            for i in 0..c {
                let top = p00[i] + (p01[i] - p00[i]) * fx;
                let bottom = p10[i] + (p11[i] - p10[i]) * fx;
                o[i] = top + (bottom - top) * fy;
            }
        }
    }
}

/// ONNX DepthToSpace, `DCR` order: output channel `c` of sub-pixel `(i, j)` is
/// input channel `(i * b + j) * (c_in / b^2) + c`.
pub(crate) fn depth_to_space(
    x: &[f32],
    (h, w, c): (usize, usize, usize),
    b: usize,
    bufs: &mut Buffers,
) -> Vec<f32> {
    let oc = c / (b * b);
    let (oh, ow) = (h * b, w * b);
    let mut out = bufs.take(oh * ow * oc);
    for y in 0..h {
        for xx in 0..w {
            let src = &x[(y * w + xx) * c..][..c];
            for i in 0..b {
                for j in 0..b {
                    let o = ((y * b + i) * ow + xx * b + j) * oc;
                    out[o..o + oc].copy_from_slice(&src[(i * b + j) * oc..][..oc]);
                }
            }
        }
    }
    out
}

/// `a + b` (same shape), then the fused clamp, in place in `a`.
pub(crate) fn add_into(a: &mut [f32], b: &[f32], clamp: Option<Clamp>, row: usize, threads: usize) {
    let row = row.max(1);
    for_rows(a, row, threads, &AddRows { b, clamp, row });
}

struct AddRows<'a> {
    b: &'a [f32],
    clamp: Option<Clamp>,
    row: usize,
}

impl Rows for AddRows<'_> {
    #[inline(always)]
    fn row(&self, i: usize, r: &mut [f32]) {
        let bs = &self.b[i * self.row..i * self.row + r.len()];
        for (x, y) in r.iter_mut().zip(bs) {
            *x += y;
        }
        clamp_opt(self.clamp, r);
    }
}

pub(crate) fn clamp_into(a: &mut [f32], clamp: Clamp, row: usize, threads: usize) {
    for_rows(a, row.max(1), threads, &clamp);
}

impl Rows for Clamp {
    #[inline(always)]
    fn row(&self, _: usize, r: &mut [f32]) {
        self.apply(r);
    }
}

pub(crate) fn sigmoid_into(a: &mut [f32]) {
    for x in a {
        *x = 1.0 / (1.0 + (-*x).exp());
    }
}

#[cfg(test)]
mod tests;
