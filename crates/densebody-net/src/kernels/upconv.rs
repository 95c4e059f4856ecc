//! Nearest x2 upsampling followed by a 3x3 / stride 1 / pad 1 convolution (every
//! decoder stage), computed on the low-resolution grid.
//!
//! Output pixel `(2i + a, 2j + b)` only ever sees input rows `i - 1 + a .. i + a`
//! and columns `j - 1 + b .. j + b` (the upsampled 3x3 window covers two distinct
//! input rows and columns), so each of the four output phases `(a, b)` is a 2x2
//! convolution of the input whose taps are sums of the original 3x3 taps. With
//! patch `P(p, q)` = the 2x2 input window whose top-left is `(p - 1, q - 1)`
//! (zero outside), output `(2p - a, 2q - b)` is `P(p, q) . Wc[a][b]` for
//! `p in 0..=h, q in 0..=w`: one im2col of `(h+1)(w+1)` rows x `4 Cin` and one GEMM
//! with the four phases side by side (`4 Cin x 4 Cout`), then a scatter into the
//! output with the epilogue. That is 16/9 fewer multiply-adds per output than the
//! 3x3 conv on the upsampled image (x `(h+1)(w+1) / hw` for the border patches), a
//! 4x smaller im2col, and GEMMs four times wider (16 output channels become 64).
//! Backward: gather `dY` into the same `4 Cout` patch layout, `dWc = P^T dZ`
//! (mapped back onto the 3x3 taps), `dP = dZ Wc^T` and a 2x2 col2im.

use super::conv::{split_bands, ConvGeom, Epilogue, ThreadBufs, Workspace};
use super::gemm::{gemm, Mat};
use super::par::{run_units, SyncPtr};
use rayon::prelude::*;

/// `TAPS[a][t]`: the 3x3 kernel rows (or columns) that land on patch row `t` for
/// output phase `a`. Phase 0 (even output row `2i`) reads upsampled rows
/// `2i-1, 2i, 2i+1` = input rows `i-1, i, i`; phase 1 reads `i, i, i+1`.
const TAPS: [[&[usize]; 2]; 2] = [[&[0], &[1, 2]], [&[0, 1], &[2]]];

/// Whether `g` is a nearest-x2 + 3x3/1/1 convolution this module computes
/// (`DENSEBODY_UPCONV=0` turns it off, for A/B timings against the generic path).
pub fn applies(g: &ConvGeom) -> bool {
    use std::sync::OnceLock;
    static ON: OnceLock<bool> = OnceLock::new();
    g.k == 3
        && g.stride == 1
        && g.pad == 1
        && g.up == 2
        && *ON.get_or_init(|| std::env::var("DENSEBODY_UPCONV").as_deref() != Ok("0"))
}

/// The phase weights `Wc` (`4 Cin x 4 Cout`, row `(th, tw, c)`, column `(a, b, o)`)
/// from HWIO 3x3 weights (`9 Cin x Cout`).
pub fn combine_weights(w: &[f32], cin: usize, cout: usize, wc: &mut Vec<f32>) {
    assert_eq!(w.len(), 9 * cin * cout, "upconv weights: wrong length");
    wc.clear();
    wc.resize(16 * cin * cout, 0.0);
    wc.par_chunks_mut(4 * cout)
        .enumerate()
        .for_each(|(row, out)| {
            let (t, c) = (row / cin, row % cin);
            let (th, tw) = (t / 2, t % 2);
            for a in 0..2 {
                for b in 0..2 {
                    let dst = &mut out[(a * 2 + b) * cout..][..cout];
                    for &ki in TAPS[a][th] {
                        for &kj in TAPS[b][tw] {
                            let src = &w[((ki * 3 + kj) * cin + c) * cout..][..cout];
                            dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
                        }
                    }
                }
            }
        });
}

/// `gw (9 Cin x Cout) += ` the 3x3 weight gradient from the phase-weight gradient.
fn split_weight_grad(gwc: &[f32], cin: usize, cout: usize, gw: &mut [f32]) {
    gw.par_chunks_mut(cout).enumerate().for_each(|(row, dst)| {
        let (kk, c) = (row / cin, row % cin);
        let (ki, kj) = (kk / 3, kk % 3);
        for a in 0..2 {
            for th in 0..2 {
                if !TAPS[a][th].contains(&ki) {
                    continue;
                }
                for b in 0..2 {
                    for tw in 0..2 {
                        if !TAPS[b][tw].contains(&kj) {
                            continue;
                        }
                        let src = &gwc[((th * 2 + tw) * cin + c) * 4 * cout + (a * 2 + b) * cout..]
                            [..cout];
                        dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
                    }
                }
            }
        }
    });
}

/// Patch rows of one image: `p0..p1` (of `0..=h`).
#[derive(Clone, Copy, Debug)]
struct Band {
    b: usize,
    p0: usize,
    p1: usize,
}

/// The im2col rows of patches `(p, q)`, `p in p0..p1`, `q in 0..=w`, of image `b`.
fn patches(g: &ConvGeom, x: &[f32], band: Band, out: &mut [f32]) {
    let (h, w, cin) = (g.h, g.w, g.cin);
    let img = &x[band.b * h * w * cin..][..h * w * cin];
    let kd = 4 * cin;
    for p in band.p0..band.p1 {
        for q in 0..=w {
            let row = &mut out[((p - band.p0) * (w + 1) + q) * kd..][..kd];
            for th in 0..2 {
                let dst = &mut row[th * 2 * cin..][..2 * cin];
                let ih = (p + th) as isize - 1;
                if ih < 0 || ih >= h as isize {
                    dst.fill(0.0);
                    continue;
                }
                let src = &img[ih as usize * w * cin..][..w * cin];
                if q >= 1 && q < w {
                    dst.copy_from_slice(&src[(q - 1) * cin..(q + 1) * cin]);
                    continue;
                }
                let (l, r) = dst.split_at_mut(cin);
                if q >= 1 {
                    l.copy_from_slice(&src[(q - 1) * cin..q * cin]);
                } else {
                    l.fill(0.0);
                }
                if q < w {
                    r.copy_from_slice(&src[q * cin..(q + 1) * cin]);
                } else {
                    r.fill(0.0);
                }
            }
        }
    }
}

/// Output pixels fed by patch row `p`, phase `a`: output row `2p - a` if it exists.
fn out_row(g: &ConvGeom, p: usize, a: usize) -> Option<usize> {
    (2 * p).checked_sub(a).filter(|&r| r < 2 * g.h)
}

/// Writes the phase results `z` (patch rows of `band`, `4 Cout` each) into the
/// output rows they produce, applying the epilogue.
///
/// # Safety
/// No one else may write output rows `2 p0 - 1 .. 2 p1 - 1` of image `band.b`.
unsafe fn scatter(g: &ConvGeom, z: &[f32], band: Band, ep: &Epilogue, y: SyncPtr) {
    let (w, cout) = (g.w, g.cout);
    let (ho, wo) = (2 * g.h, 2 * g.w);
    for p in band.p0..band.p1 {
        for a in 0..2 {
            let Some(oh) = out_row(g, p, a) else { continue };
            let base = (band.b * ho + oh) * wo * cout;
            // SAFETY: this output row belongs to this band (caller contract).
            let yr = unsafe { y.slice(base, wo * cout) };
            for ow in 0..wo {
                // ow = 2q - b: even columns are phase 0 of patch ow/2, odd ones
                // phase 1 of patch (ow+1)/2.
                let q = ow.div_ceil(2);
                let b = 2 * q - ow;
                let src =
                    &z[((p - band.p0) * (w + 1) + q) * 4 * cout + (a * 2 + b) * cout..][..cout];
                let dst = &mut yr[ow * cout..(ow + 1) * cout];
                write_out(dst, src, ep, base + ow * cout);
            }
        }
    }
}

/// `dst = relu?(src + bias + residual)`.
#[inline]
fn write_out(dst: &mut [f32], src: &[f32], ep: &Epilogue, off: usize) {
    dst.copy_from_slice(src);
    if let Some(bias) = ep.bias {
        dst.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
    }
    if let Some(res) = ep.residual {
        let n = dst.len();
        dst.iter_mut()
            .zip(&res[off..off + n])
            .for_each(|(v, r)| *v += r);
    }
    if ep.relu {
        dst.iter_mut().for_each(|v| *v = v.max(0.0));
    }
}

/// The output gradient in patch layout (`4 Cout` per patch, zero where a phase
/// falls outside the output).
fn gather(g: &ConvGeom, gy: &[f32], band: Band, gz: &mut [f32]) {
    let (w, cout) = (g.w, g.cout);
    let (ho, wo) = (2 * g.h, 2 * g.w);
    for p in band.p0..band.p1 {
        for q in 0..=w {
            let row = &mut gz[((p - band.p0) * (w + 1) + q) * 4 * cout..][..4 * cout];
            for a in 0..2 {
                for b in 0..2 {
                    let dst = &mut row[(a * 2 + b) * cout..][..cout];
                    let ow = (2 * q).checked_sub(b).filter(|&c| c < wo);
                    match (out_row(g, p, a), ow) {
                        (Some(oh), Some(ow)) => dst
                            .copy_from_slice(&gy[((band.b * ho + oh) * wo + ow) * cout..][..cout]),
                        _ => dst.fill(0.0),
                    }
                }
            }
        }
    }
}

/// Adds the patch gradients `d` (patch rows of `band`, `4 Cin` each) into `gx`.
///
/// # Safety
/// No one else may write input rows `p0 - 1 ..= p1 - 1` of image `band.b` meanwhile.
unsafe fn col2im(g: &ConvGeom, d: &[f32], band: Band, gx: SyncPtr) {
    let (h, w, cin) = (g.h, g.w, g.cin);
    for p in band.p0..band.p1 {
        for th in 0..2 {
            let ih = (p + th) as isize - 1;
            if ih < 0 || ih >= h as isize {
                continue;
            }
            let base = (band.b * h + ih as usize) * w * cin;
            // SAFETY: this input row is exclusive to this band (caller contract).
            let gr = unsafe { gx.slice(base, w * cin) };
            for q in 0..=w {
                let src = &d[((p - band.p0) * (w + 1) + q) * 4 * cin + th * 2 * cin..][..2 * cin];
                let (c0, s0) = if q == 0 { (0, cin) } else { ((q - 1) * cin, 0) };
                let c1 = if q == w { w * cin } else { (q + 1) * cin };
                gr[c0..c1]
                    .iter_mut()
                    .zip(&src[s0..s0 + (c1 - c0)])
                    .for_each(|(o, s)| *o += s);
            }
        }
    }
}

fn grow(v: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if v.len() < len {
        v.resize(len, 0.0);
    }
    &mut v[..len]
}

/// Patch rows over the batch small enough for one im2col and a GEMM split over
/// the workers (deep decoder stages at small batch).
fn use_full(g: &ConvGeom) -> bool {
    let rows = g.n * (g.h + 1) * (g.w + 1);
    rows <= 2048 && rows * 4 * g.cin <= 1 << 22
}

/// Bands of patch rows of about `target` im2col floats, at least `min_h` rows;
/// returned as (even bands, odd bands) per image.
fn plan(g: &ConvGeom, min_h: usize) -> (Vec<Band>, Vec<Band>) {
    let kd = 4 * g.cin;
    let target_rows = 192usize.max((96 * 1024) / kd);
    let rows = g.h + 1;
    let mut bh = target_rows.div_ceil(g.w + 1).max(min_h);
    let want = 4 * super::par::threads();
    while bh > min_h && g.n * rows.div_ceil(bh) < want {
        bh = (bh / 2).max(min_h);
    }
    split_bands(g.n, rows, bh, |b, p0, p1| Band { b, p0, p1 })
}

/// Forward with precomputed phase weights `wc` ([`combine_weights`]).
pub fn forward(
    g: &ConvGeom,
    x: &[f32],
    wc: &[f32],
    ep: &Epilogue,
    y: &mut [f32],
    ws: &mut Workspace,
) {
    // FLOP figures are those of the 3x3 conv it replaces, comparable with PyTorch.
    let _t = crate::profile::scope(|| (format!("upconv fwd {}", g.label()), 2.0 * g.macs() as f64));
    assert!(applies(g), "upconv: not a nearest-x2 3x3/1/1 conv");
    let (kd, nd) = (4 * g.cin, 4 * g.cout);
    assert_eq!(wc.len(), kd * nd, "upconv phase weights: wrong length");
    let yp = SyncPtr(y.as_mut_ptr());
    let per = (g.h + 1) * (g.w + 1);
    if use_full(g) {
        let m = g.n * per;
        let bufs = &mut ws.bufs[0];
        let a = grow(&mut bufs.a, m * kd);
        a.par_chunks_mut((g.w + 1) * kd)
            .enumerate()
            .for_each(|(r, chunk)| {
                let band = Band {
                    b: r / (g.h + 1),
                    p0: r % (g.h + 1),
                    p1: r % (g.h + 1) + 1,
                };
                patches(g, x, band, chunk);
            });
        let z = grow(&mut bufs.z, m * nd);
        gemm(
            m,
            nd,
            kd,
            Mat::rows(a, kd),
            Mat::rows(wc, nd),
            z,
            nd,
            false,
            true,
        );
        let z = &*z;
        (0..g.n * (g.h + 1)).into_par_iter().for_each(|r| {
            let band = Band {
                b: r / (g.h + 1),
                p0: r % (g.h + 1),
                p1: r % (g.h + 1) + 1,
            };
            // SAFETY: one patch row writes its own two output rows.
            unsafe { scatter(g, &z[r * (g.w + 1) * nd..][..(g.w + 1) * nd], band, ep, yp) };
        });
        return;
    }
    let (even, odd) = plan(g, 1);
    let units: Vec<Band> = even.into_iter().chain(odd).collect();
    run_units(&mut ws.bufs, &units, |tb: &mut ThreadBufs, band| {
        let m = (band.p1 - band.p0) * (g.w + 1);
        let a = grow(&mut tb.a, m * kd);
        patches(g, x, *band, a);
        let z = grow(&mut tb.z, m * nd);
        gemm(
            m,
            nd,
            kd,
            Mat::rows(a, kd),
            Mat::rows(wc, nd),
            z,
            nd,
            false,
            false,
        );
        // SAFETY: bands own disjoint output rows.
        unsafe { scatter(g, z, *band, ep, yp) };
    });
}

/// Backward with the phase weights `wc` of the forward: `gw += dL/dw` (HWIO 3x3),
/// `gx = dL/dx` (overwritten) when given. The bias gradient is the caller's.
pub fn backward(
    g: &ConvGeom,
    x: &[f32],
    wc: &[f32],
    gy: &[f32],
    gw: &mut [f32],
    gx: Option<&mut [f32]>,
    ws: &mut Workspace,
) {
    let _t = crate::profile::scope(|| {
        let f = if gx.is_some() { 4.0 } else { 2.0 };
        (format!("upconv bwd {}", g.label()), f * g.macs() as f64)
    });
    assert!(applies(g), "upconv: not a nearest-x2 3x3/1/1 conv");
    let (kd, nd) = (4 * g.cin, 4 * g.cout);
    assert_eq!(wc.len(), kd * nd, "upconv phase weights: wrong length");
    let per = (g.h + 1) * (g.w + 1);
    let mut gwc = std::mem::take(&mut ws.wc_grad);
    grow(&mut gwc, kd * nd);
    if use_full(g) {
        let m = g.n * per;
        let bufs = &mut ws.bufs[0];
        let a = grow(&mut bufs.a, m * kd);
        let z = grow(&mut bufs.z, m * nd);
        let band_of = |r: usize| Band {
            b: r / (g.h + 1),
            p0: r % (g.h + 1),
            p1: r % (g.h + 1) + 1,
        };
        a.par_chunks_mut((g.w + 1) * kd)
            .zip(z.par_chunks_mut((g.w + 1) * nd))
            .enumerate()
            .for_each(|(r, (ac, zc))| {
                patches(g, x, band_of(r), ac);
                gather(g, gy, band_of(r), zc);
            });
        let (a, z) = (&*a, &*z);
        gemm(
            kd,
            nd,
            m,
            Mat::trans(a, kd),
            Mat::rows(z, nd),
            &mut gwc[..kd * nd],
            nd,
            false,
            true,
        );
        if let Some(gx) = gx {
            let d = grow(&mut bufs.d, m * kd);
            gemm(
                m,
                kd,
                nd,
                Mat::rows(z, nd),
                Mat::trans(wc, nd),
                d,
                kd,
                false,
                true,
            );
            let d = &*d;
            let img = g.h * g.w * g.cin;
            gx.par_chunks_mut(img).enumerate().for_each(|(b, gxi)| {
                gxi.fill(0.0);
                let p = SyncPtr(gxi.as_mut_ptr());
                let band = Band {
                    b: 0,
                    p0: 0,
                    p1: g.h + 1,
                };
                // SAFETY: each task owns its image's gradient (image 0 of `p`).
                unsafe { col2im(g, &d[b * per * kd..][..per * kd], band, p) };
            });
        }
    } else {
        let (even, odd) = plan(g, 1);
        let gxp = gx.map(|gx| {
            super::par::zero(gx);
            SyncPtr(gx.as_mut_ptr())
        });
        for tb in ws.bufs.iter_mut() {
            grow(&mut tb.gw, kd * nd).fill(0.0);
        }
        for phase in [&even, &odd] {
            run_units(&mut ws.bufs, phase, |tb: &mut ThreadBufs, band| {
                let m = (band.p1 - band.p0) * (g.w + 1);
                let a = grow(&mut tb.a, m * kd);
                patches(g, x, *band, a);
                let z = grow(&mut tb.z, m * nd);
                gather(g, gy, *band, z);
                let (a, z) = (&*a, &*z);
                // Transposed (`4 Cout x 4 Cin`, dZ^T P): reads P row-major, as in
                // the conv backward.
                let gwt = &mut tb.gw[..kd * nd];
                gemm(
                    nd,
                    kd,
                    m,
                    Mat::trans(z, nd),
                    Mat::rows(a, kd),
                    gwt,
                    kd,
                    true,
                    false,
                );
                if let Some(gxp) = gxp {
                    let d = grow(&mut tb.d, m * kd);
                    gemm(
                        m,
                        kd,
                        nd,
                        Mat::rows(z, nd),
                        Mat::trans(wc, nd),
                        d,
                        kd,
                        false,
                        false,
                    );
                    // SAFETY: same-phase bands are >= 1 patch row apart, so the
                    // input rows p0-1..=p1-1 they touch are disjoint.
                    unsafe { col2im(g, d, *band, gxp) };
                }
            });
        }
        let bufs = &ws.bufs;
        gwc[..kd * nd]
            .par_chunks_mut(nd)
            .enumerate()
            .for_each(|(kk, row)| {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = bufs.iter().map(|tb| tb.gw[j * kd + kk]).sum();
                }
            });
    }
    split_weight_grad(&gwc[..kd * nd], g.cin, g.cout, gw);
    ws.wc_grad = gwc;
}
