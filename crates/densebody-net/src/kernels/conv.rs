//! NHWC convolution through im2col + GEMM, forward and backward.
//!
//! Work is split in units of (image, band of output rows). Each worker builds the
//! im2col tile of its band in its own reusable buffer and multiplies it with the
//! weight matrix (HWIO, i.e. `K x Cout` with `K = kh * kw * Cin`), so the im2col
//! matrix never exists whole. The input gradient is `dY * W^T` per tile followed by
//! a col2im scatter-add; bands of one image overlap in the input, so even and odd
//! bands run in two phases. An optional nearest-neighbour upsampling of the input
//! (`up`) is folded into the index arithmetic: the decoder never materialises it.

use super::gemm::{gemm, Mat};
use super::par::{run_units, threads, SyncPtr};
use rayon::prelude::*;

/// Shape of one convolution (square kernel, equal strides and padding).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeom {
    pub n: usize,
    /// Stored input height and width (before the `up` factor).
    pub h: usize,
    pub w: usize,
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
    /// Nearest-neighbour upsampling factor applied to the input first (1 = none).
    pub up: usize,
    pub ho: usize,
    pub wo: usize,
}

/// A convolution layer's own shape, whatever its input: channels, square kernel,
/// stride, padding and the nearest-neighbour upsampling of its input (1 = none).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvSpec {
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
    pub up: usize,
}

impl ConvGeom {
    /// Geometry of a convolution `spec` over an `n x h x w` input; `None` when the
    /// kernel does not fit the input.
    pub fn new(n: usize, h: usize, w: usize, spec: ConvSpec) -> Option<Self> {
        let ConvSpec {
            cin,
            cout,
            k,
            stride,
            pad,
            up,
        } = spec;
        let (lh, lw) = (h * up, w * up);
        if stride == 0 || up == 0 || lh + 2 * pad < k || lw + 2 * pad < k {
            return None;
        }
        let ho = (lh + 2 * pad - k) / stride + 1;
        let wo = (lw + 2 * pad - k) / stride + 1;
        Some(ConvGeom {
            n,
            h,
            w,
            cin,
            cout,
            k,
            stride,
            pad,
            up,
            ho,
            wo,
        })
    }
    /// Inner GEMM dimension.
    pub fn kdim(&self) -> usize {
        self.k * self.k * self.cin
    }
    /// Output rows (pixels) over the batch.
    pub fn rows(&self) -> usize {
        self.n * self.ho * self.wo
    }
    /// Multiply-adds of the forward pass.
    pub fn macs(&self) -> u64 {
        (self.rows() * self.kdim() * self.cout) as u64
    }
    /// Short description for profiles.
    pub fn label(&self) -> String {
        format!(
            "{}x{} {}->{} s{} up{} {}x{} n{}",
            self.k, self.k, self.cin, self.cout, self.stride, self.up, self.ho, self.wo, self.n
        )
    }
    fn is_pointwise(&self) -> bool {
        self.k == 1 && self.stride == 1 && self.pad == 0 && self.up == 1
    }
}

/// Per-worker reusable buffers.
#[derive(Default)]
pub struct ThreadBufs {
    pub(crate) a: Vec<f32>,
    pub(crate) d: Vec<f32>,
    pub(crate) gw: Vec<f32>,
    /// GEMM result / output gradient in patch layout (`upconv`).
    pub(crate) z: Vec<f32>,
}

/// Scratch shared by all layers of a network: one set of buffers per worker.
pub struct Workspace {
    pub(crate) bufs: Vec<ThreadBufs>,
    /// Phase weights of an upsampling conv run through the generic entry points.
    pub(crate) wc: Vec<f32>,
    /// Phase-weight gradient of an upsampling conv.
    pub(crate) wc_grad: Vec<f32>,
    /// An upsampled input, where a small map's upsampling conv runs direct.
    pub(crate) upsampled: Vec<f32>,
}

impl Default for Workspace {
    fn default() -> Self {
        Self::new()
    }
}

impl Workspace {
    pub fn new() -> Self {
        Workspace {
            bufs: (0..threads()).map(|_| ThreadBufs::default()).collect(),
            wc: Vec::new(),
            wc_grad: Vec::new(),
            upsampled: Vec::new(),
        }
    }
    /// Bytes currently held.
    pub fn bytes(&self) -> usize {
        self.bufs
            .iter()
            .map(|b| 4 * (b.a.capacity() + b.d.capacity() + b.gw.capacity() + b.z.capacity()))
            .sum::<usize>()
            + 4 * (self.wc.capacity() + self.wc_grad.capacity() + self.upsampled.capacity())
    }
}

fn grow(v: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if v.len() < len {
        v.resize(len, 0.0);
    }
    &mut v[..len]
}

/// What to apply to each output tile while it is still in cache.
#[derive(Clone, Copy, Default)]
pub struct Epilogue<'a> {
    /// Per-output-channel bias.
    pub bias: Option<&'a [f32]>,
    /// A tensor of the output's shape to add (a residual connection).
    pub residual: Option<&'a [f32]>,
    pub relu: bool,
}

impl Epilogue<'_> {
    fn apply(&self, y: &mut [f32], off: usize, cout: usize) {
        if self.bias.is_none() && self.residual.is_none() && !self.relu {
            return;
        }
        for (r, row) in y.chunks_exact_mut(cout).enumerate() {
            if let Some(b) = self.bias {
                row.iter_mut().zip(b).for_each(|(v, b)| *v += b);
            }
            if let Some(res) = self.residual {
                let s = &res[off + r * cout..off + (r + 1) * cout];
                row.iter_mut().zip(s).for_each(|(v, s)| *v += s);
            }
            if self.relu {
                row.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
    }
}

/// A band of output rows of one image.
#[derive(Clone, Copy, Debug)]
struct Unit {
    b: usize,
    oh0: usize,
    oh1: usize,
}

/// Splits the output into bands of roughly `target` im2col floats, at least `min_h`
/// rows each; returns (even bands, odd bands).
fn plan(g: &ConvGeom, min_h: usize) -> (Vec<Unit>, Vec<Unit>) {
    // Big enough that the GEMM amortises packing the weights, small enough for L2.
    let target_rows = 192usize.max((96 * 1024) / g.kdim().max(1));
    let mut bh = target_rows.div_ceil(g.wo).max(min_h).max(1);
    // Keep every worker busy when the batch is small, with spare units so a
    // descheduled worker's share can be taken over.
    let want_units = 4 * threads();
    while bh > min_h.max(1) && g.n * g.ho.div_ceil(bh) < want_units {
        bh = (bh / 2).max(min_h.max(1));
    }
    split_bands(g.n, g.ho, bh, |b, oh0, oh1| Unit { b, oh0, oh1 })
}

/// Cuts `rows` rows of each of `n` images into bands of `bh` rows (the last one
/// shorter) and deals them alternately into (even, odd): same-phase bands of one
/// image never touch, so each phase can scatter into shared gradients in parallel.
pub(super) fn split_bands<T>(
    n: usize,
    rows: usize,
    bh: usize,
    band: impl Fn(usize, usize, usize) -> T,
) -> (Vec<T>, Vec<T>) {
    let (mut even, mut odd) = (Vec::new(), Vec::new());
    for b in 0..n {
        for (i, r0) in (0..rows).step_by(bh).enumerate() {
            let u = band(b, r0, (r0 + bh).min(rows));
            if i % 2 == 0 {
                even.push(u)
            } else {
                odd.push(u)
            }
        }
    }
    (even, odd)
}

/// Writes the im2col rows of output rows `oh0..oh1` of image `b` into `a` (row stride K).
fn im2col(g: &ConvGeom, x: &[f32], b: usize, oh0: usize, oh1: usize, a: &mut [f32]) {
    let (kd, cin, up) = (g.kdim(), g.cin, g.up);
    let (lh, lw) = ((g.h * up) as isize, (g.w * up) as isize);
    let img = &x[b * g.h * g.w * cin..(b + 1) * g.h * g.w * cin];
    for oh in oh0..oh1 {
        for ow in 0..g.wo {
            let row = &mut a[((oh - oh0) * g.wo + ow) * kd..][..kd];
            let iw0 = (ow * g.stride) as isize - g.pad as isize;
            let inner = iw0 >= 0 && iw0 + g.k as isize <= lw && up == 1;
            for ki in 0..g.k {
                let ih = (oh * g.stride + ki) as isize - g.pad as isize;
                if inner && ih >= 0 && ih < lh {
                    // The whole kernel row is one contiguous NHWC run.
                    let src = (ih as usize * g.w + iw0 as usize) * cin;
                    row[ki * g.k * cin..(ki + 1) * g.k * cin]
                        .copy_from_slice(&img[src..src + g.k * cin]);
                    continue;
                }
                for kj in 0..g.k {
                    let iw = (ow * g.stride + kj) as isize - g.pad as isize;
                    let dst = &mut row[(ki * g.k + kj) * cin..][..cin];
                    if ih < 0 || iw < 0 || ih >= lh || iw >= lw {
                        dst.fill(0.0);
                    } else {
                        let src = ((ih as usize / up) * g.w + iw as usize / up) * cin;
                        dst.copy_from_slice(&img[src..src + cin]);
                    }
                }
            }
        }
    }
}

/// Whether the whole im2col matrix is small enough, and the problem too thin in
/// rows, to do it in one piece.
fn use_full(g: &ConvGeom) -> bool {
    g.rows() <= 2048 && g.rows() * g.kdim() <= 1 << 22
}

/// im2col of the whole batch, parallel over output rows.
fn full_im2col(g: &ConvGeom, x: &[f32], a: &mut [f32]) {
    let row = g.wo * g.kdim();
    a.par_chunks_mut(row).enumerate().for_each(|(r, chunk)| {
        let (b, oh) = (r / g.ho, r % g.ho);
        im2col(g, x, b, oh, oh + 1, chunk);
    });
}

/// `y = a * w` (`a`: m x k, `w`: k x n), with a dot-product kernel when n is tiny
/// (the 3-channel head), where a GEMM wastes most of its register tile.
fn small_or_gemm(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    w: &[f32],
    y: &mut [f32],
    parallel: bool,
) {
    if n > 4 {
        gemm(
            m,
            n,
            k,
            Mat::rows(a, k),
            Mat::rows(w, n),
            y,
            n,
            false,
            parallel,
        );
        return;
    }
    let mut wt = vec![0f32; n * k];
    for kk in 0..k {
        for o in 0..n {
            wt[o * k + kk] = w[kk * n + o];
        }
    }
    let rows = |ys: &mut [f32], r0: usize| {
        for (i, yr) in ys.chunks_exact_mut(n).enumerate() {
            let ar = &a[(r0 + i) * k..(r0 + i + 1) * k];
            for (o, v) in yr.iter_mut().enumerate() {
                *v = dot(ar, &wt[o * k..(o + 1) * k]);
            }
        }
    };
    if parallel {
        y.par_chunks_mut(256 * n)
            .enumerate()
            .for_each(|(i, ys)| rows(ys, i * 256));
    } else {
        rows(y, 0);
    }
}

/// `gw (k x n) += a^T * gy` (`a`: m x k, `gy`: m x n).
fn wgrad(m: usize, n: usize, k: usize, a: &[f32], gy: &[f32], gw: &mut [f32], parallel: bool) {
    if n > 4 {
        gemm(
            k,
            n,
            m,
            Mat::trans(a, k),
            Mat::rows(gy, n),
            gw,
            n,
            true,
            parallel,
        );
        return;
    }
    // Tiny n: accumulate transposed (n x k) with vectorised axpys.
    let mut t = vec![0f32; n * k];
    for r in 0..m {
        let ar = &a[r * k..(r + 1) * k];
        for o in 0..n {
            let s = gy[r * n + o];
            t[o * k..(o + 1) * k]
                .iter_mut()
                .zip(ar)
                .for_each(|(t, a)| *t += s * a);
        }
    }
    for kk in 0..k {
        for o in 0..n {
            gw[kk * n + o] += t[o * k + kk];
        }
    }
}

/// `d (m x k) = gy * w^T` (`gy`: m x n, `w`: k x n).
fn dgrad(m: usize, n: usize, k: usize, gy: &[f32], w: &[f32], d: &mut [f32], parallel: bool) {
    if n > 4 {
        gemm(
            m,
            k,
            n,
            Mat::rows(gy, n),
            Mat::trans(w, n),
            d,
            k,
            false,
            parallel,
        );
        return;
    }
    let mut wt = vec![0f32; n * k];
    for kk in 0..k {
        for o in 0..n {
            wt[o * k + kk] = w[kk * n + o];
        }
    }
    for (r, dr) in d[..m * k].chunks_exact_mut(k).enumerate() {
        dr.fill(0.0);
        for o in 0..n {
            let s = gy[r * n + o];
            dr.iter_mut()
                .zip(&wt[o * k..(o + 1) * k])
                .for_each(|(d, w)| *d += s * w);
        }
    }
}

/// Dot product with 16 independent accumulators (vectorises without fast-math).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..16 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// Adds the columns `d` (rows of output rows `oh0..oh1`, image `b`) back into `gx`.
///
/// # Safety
/// No other thread may write the input rows this band reads meanwhile.
unsafe fn col2im_add(g: &ConvGeom, d: &[f32], b: usize, oh0: usize, oh1: usize, gx: SyncPtr) {
    let (kd, cin, up) = (g.kdim(), g.cin, g.up);
    let (lh, lw) = ((g.h * up) as isize, (g.w * up) as isize);
    let base = b * g.h * g.w * cin;
    for oh in oh0..oh1 {
        for ow in 0..g.wo {
            let row = &d[((oh - oh0) * g.wo + ow) * kd..][..kd];
            for ki in 0..g.k {
                let ih = (oh * g.stride + ki) as isize - g.pad as isize;
                if ih < 0 || ih >= lh {
                    continue;
                }
                for kj in 0..g.k {
                    let iw = (ow * g.stride + kj) as isize - g.pad as isize;
                    if iw < 0 || iw >= lw {
                        continue;
                    }
                    let off = base + ((ih as usize / up) * g.w + iw as usize / up) * cin;
                    // SAFETY: in bounds by the checks above; exclusivity per the contract.
                    let dst = unsafe { gx.slice(off, cin) };
                    let src = &row[(ki * g.k + kj) * cin..][..cin];
                    dst.iter_mut().zip(src).for_each(|(o, s)| *o += s);
                }
            }
        }
    }
}

fn check_len(what: &str, got: usize, want: usize) {
    assert_eq!(got, want, "conv {what}: {got} values, expected {want}");
}

/// `y = epilogue(conv(x, w))`. `x`: NHWC input, `w`: `K x Cout`, `y`: NHWC output.
pub fn conv_forward(
    g: &ConvGeom,
    x: &[f32],
    w: &[f32],
    ep: &Epilogue,
    y: &mut [f32],
    ws: &mut Workspace,
) {
    // upconv records its own time.
    let _t = (!super::upconv::applies(g))
        .then(|| {
            crate::profile::scope(|| (format!("conv fwd {}", g.label()), 2.0 * g.macs() as f64))
        })
        .flatten();
    let kd = g.kdim();
    check_len("input", x.len(), g.n * g.h * g.w * g.cin);
    check_len("weight", w.len(), kd * g.cout);
    check_len("output", y.len(), g.rows() * g.cout);
    if let Some(b) = ep.bias {
        check_len("bias", b.len(), g.cout);
    }
    if let Some(r) = ep.residual {
        check_len("residual", r.len(), y.len());
    }
    if super::upconv::applies(g) {
        let mut wc = std::mem::take(&mut ws.wc);
        super::upconv::combine_weights(w, g.cin, g.cout, &mut wc);
        super::upconv::forward(g, x, &wc, ep, y, ws);
        ws.wc = wc;
        return;
    }
    if g.is_pointwise() {
        gemm(
            g.rows(),
            g.cout,
            kd,
            Mat::rows(x, kd),
            Mat::rows(w, g.cout),
            y,
            g.cout,
            false,
            true,
        );
        y.par_chunks_mut(g.cout * 256)
            .enumerate()
            .for_each(|(i, t)| ep.apply(t, i * g.cout * 256, g.cout));
        return;
    }
    if super::few_channel_conv::applies(g) && ep.residual.is_none() {
        super::few_channel_conv::forward(g, x, w, ep.bias, y);
        if ep.relu {
            super::par::map_inplace(y, |v| v.max(0.0));
        }
        return;
    }
    if use_full(g) {
        // Few output rows (deep layers, small batches): one im2col, then a GEMM
        // split over the output channels.
        let a = grow(&mut ws.bufs[0].a, g.rows() * kd);
        full_im2col(g, x, a);
        small_or_gemm(g.rows(), g.cout, kd, a, w, y, true);
        ep.apply(y, 0, g.cout);
        return;
    }
    let (even, odd) = plan(g, 1);
    let units: Vec<Unit> = even.into_iter().chain(odd).collect();
    let yp = SyncPtr(y.as_mut_ptr());
    run_units(&mut ws.bufs, &units, |tb, u| {
        let m = (u.oh1 - u.oh0) * g.wo;
        let a = grow(&mut tb.a, m * kd);
        im2col(g, x, u.b, u.oh0, u.oh1, a);
        let off = ((u.b * g.ho) + u.oh0) * g.wo * g.cout;
        // SAFETY: bands cover disjoint output rows.
        let yt = unsafe { yp.slice(off, m * g.cout) };
        small_or_gemm(m, g.cout, kd, a, w, yt, false);
        ep.apply(yt, off, g.cout);
    });
}

/// Where [`conv_backward`] writes: `gw += dL/dw`, `gb += dL/db` when given, and
/// `gx = dL/dx` (overwritten) when given.
pub struct ConvGrads<'a> {
    pub gw: &'a mut [f32],
    pub gb: Option<&'a mut [f32]>,
    pub gx: Option<&'a mut [f32]>,
}

/// Gradients of a convolution into `grads` ([`ConvGrads`]). `gy` is dL/dy (NHWC).
pub fn conv_backward(
    g: &ConvGeom,
    x: &[f32],
    w: &[f32],
    gy: &[f32],
    grads: ConvGrads,
    ws: &mut Workspace,
) {
    let ConvGrads { gw, gb, gx } = grads;
    let _t = (!super::upconv::applies(g))
        .then(|| {
            crate::profile::scope(|| {
                let f = if gx.is_some() { 4.0 } else { 2.0 };
                (format!("conv bwd {}", g.label()), f * g.macs() as f64)
            })
        })
        .flatten();
    let kd = g.kdim();
    check_len("input", x.len(), g.n * g.h * g.w * g.cin);
    check_len("weight", w.len(), kd * g.cout);
    check_len("weight grad", gw.len(), kd * g.cout);
    check_len("output grad", gy.len(), g.rows() * g.cout);
    if let Some(gb) = gb {
        check_len("bias grad", gb.len(), g.cout);
        let sums = super::bn::channel_sums(gy, g.cout);
        gb.iter_mut().zip(&sums).for_each(|(o, s)| *o += *s as f32);
    }
    if let Some(gx) = &gx {
        check_len("input grad", gx.len(), x.len());
    }
    if super::upconv::applies(g) {
        let mut wc = std::mem::take(&mut ws.wc);
        super::upconv::combine_weights(w, g.cin, g.cout, &mut wc);
        super::upconv::backward(g, x, &wc, gy, gw, gx, ws);
        ws.wc = wc;
        return;
    }
    if g.is_pointwise() {
        gemm(
            kd,
            g.cout,
            g.rows(),
            Mat::trans(x, kd),
            Mat::rows(gy, g.cout),
            gw,
            g.cout,
            true,
            true,
        );
        if let Some(gx) = gx {
            gemm(
                g.rows(),
                kd,
                g.cout,
                Mat::rows(gy, g.cout),
                Mat::trans(w, g.cout),
                gx,
                kd,
                false,
                true,
            );
        }
        return;
    }
    if super::few_channel_conv::applies(g) {
        super::few_channel_conv::backward(g, x, w, gy, gw, gx);
        return;
    }
    if use_full(g) {
        let m = g.rows();
        let tb = &mut ws.bufs[0];
        let a = grow(&mut tb.a, m * kd);
        full_im2col(g, x, a);
        wgrad(m, g.cout, kd, a, gy, gw, true);
        if let Some(gx) = gx {
            let d = grow(&mut tb.d, m * kd);
            dgrad(m, g.cout, kd, gy, w, d, true);
            let per = g.ho * g.wo * kd;
            let img = g.h * g.w * g.cin;
            gx.par_chunks_mut(img).enumerate().for_each(|(b, gxi)| {
                gxi.fill(0.0);
                let p = SyncPtr(gxi.as_mut_ptr());
                // SAFETY: each task owns its image's gradient; the band is image 0 of `p`.
                unsafe { col2im_add(g, &d[b * per..(b + 1) * per], 0, 0, g.ho, p) };
            });
        }
        return;
    }
    let (even, odd) = plan(g, g.k + g.up);
    // Per-worker weight gradients are accumulated transposed (`Cout x K`,
    // `dY^T A`): the GEMM then reads the im2col tile in its row-major layout,
    // measured ~15 % faster than `A^T dY` (docs/kernels.md).
    let wgrad_t = g.cout > 4;
    let gxp = gx.map(|gx| {
        super::par::zero(gx);
        SyncPtr(gx.as_mut_ptr())
    });
    for tb in ws.bufs.iter_mut() {
        grow(&mut tb.gw, kd * g.cout).fill(0.0);
    }
    for phase in [&even, &odd] {
        run_units(&mut ws.bufs, phase, |tb, u| {
            let m = (u.oh1 - u.oh0) * g.wo;
            let a = grow(&mut tb.a, m * kd);
            let t = crate::profile::scope(|| ("  bwd im2col".into(), 0.0));
            im2col(g, x, u.b, u.oh0, u.oh1, a);
            drop(t);
            let gyt = &gy[((u.b * g.ho) + u.oh0) * g.wo * g.cout..][..m * g.cout];
            let gwt = &mut tb.gw[..kd * g.cout];
            let t =
                crate::profile::scope(|| ("  bwd wgrad".into(), 2.0 * (m * kd * g.cout) as f64));
            if wgrad_t {
                gemm(
                    g.cout,
                    kd,
                    m,
                    Mat::trans(gyt, g.cout),
                    Mat::rows(a, kd),
                    gwt,
                    kd,
                    true,
                    false,
                );
            } else {
                wgrad(m, g.cout, kd, a, gyt, gwt, false);
            }
            drop(t);
            if let Some(gxp) = gxp {
                let d = grow(&mut tb.d, m * kd);
                let t = crate::profile::scope(|| {
                    ("  bwd dgrad".into(), 2.0 * (m * kd * g.cout) as f64)
                });
                dgrad(m, g.cout, kd, gyt, w, d, false);
                drop(t);
                let _t = crate::profile::scope(|| ("  bwd col2im".into(), 0.0));
                // SAFETY: bands of one phase are >= k + up rows apart, so their
                // input rows are disjoint; other images are disjoint anyway.
                unsafe { col2im_add(g, d, u.b, u.oh0, u.oh1, gxp) };
            }
        });
    }
    let n = kd * g.cout;
    for tb in ws.bufs.iter() {
        if wgrad_t {
            let cout = g.cout;
            gw.par_chunks_mut(cout).enumerate().for_each(|(kk, row)| {
                for (o, v) in row.iter_mut().enumerate() {
                    *v += tb.gw[o * kd + kk];
                }
            });
        } else {
            gw.par_chunks_mut(4096)
                .zip(tb.gw[..n].par_chunks(4096))
                .for_each(|(o, p)| o.iter_mut().zip(p).for_each(|(o, p)| *o += p));
        }
    }
}
