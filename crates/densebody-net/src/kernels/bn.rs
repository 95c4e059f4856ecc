//! Batch normalisation over NHWC data (statistics per channel over N, H, W), with an
//! optional fused ReLU. Reductions accumulate in f64 per chunk.

use rayon::prelude::*;

fn rows_per_chunk(c: usize) -> usize {
    (super::par::CHUNK / c.max(1)).max(1)
}

/// Rows summed in f32 before the partial sums go into the f64 totals: short
/// enough that f32 rounding stays ~1e-6 relative, long enough that the inner loop
/// is pure f32 SIMD (an f64 conversion per element made these passes slow).
const BLOCK: usize = 64;

fn add_f32(acc: &mut [f64], part: &[f32]) {
    acc.iter_mut().zip(part).for_each(|(a, p)| *a += *p as f64);
}

/// Per-channel sums of `x` (rows of `c` values).
pub fn channel_sums(x: &[f32], c: usize) -> Vec<f64> {
    x.par_chunks(rows_per_chunk(c) * c)
        .map(|ch| {
            let mut s = vec![0f64; c];
            let mut f = vec![0f32; c];
            for blk in ch.chunks(BLOCK * c) {
                f.fill(0.0);
                for row in blk.chunks_exact(c) {
                    f.iter_mut().zip(row).for_each(|(s, &v)| *s += v);
                }
                add_f32(&mut s, &f);
            }
            s
        })
        .reduce(|| vec![0f64; c], add_vecs)
}

fn add_vecs(mut a: Vec<f64>, b: Vec<f64>) -> Vec<f64> {
    a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
    a
}

/// Batch mean and biased variance per channel.
///
/// Moments are taken around a pivot (the first row), so a mean that dwarfs the
/// spread does not cancel the variance away.
pub fn channel_stats(x: &[f32], c: usize) -> (Vec<f32>, Vec<f32>) {
    let m = (x.len() / c.max(1)).max(1) as f64;
    let pivot: Vec<f32> = x.get(..c).map(|p| p.to_vec()).unwrap_or(vec![0.0; c]);
    let (s, sq) = x
        .par_chunks(rows_per_chunk(c) * c)
        .map(|ch| {
            let mut s = vec![0f64; c];
            let mut q = vec![0f64; c];
            let (mut fs, mut fq) = (vec![0f32; c], vec![0f32; c]);
            for blk in ch.chunks(BLOCK * c) {
                fs.fill(0.0);
                fq.fill(0.0);
                for row in blk.chunks_exact(c) {
                    for (((s, q), &v), &p) in fs.iter_mut().zip(fq.iter_mut()).zip(row).zip(&pivot)
                    {
                        let d = v - p;
                        *s += d;
                        *q += d * d;
                    }
                }
                add_f32(&mut s, &fs);
                add_f32(&mut q, &fq);
            }
            (s, q)
        })
        .reduce(
            || (vec![0f64; c], vec![0f64; c]),
            |a, b| (add_vecs(a.0, b.0), add_vecs(a.1, b.1)),
        );
    let dmean: Vec<f64> = s.iter().map(|s| s / m).collect();
    let var = sq
        .iter()
        .zip(&dmean)
        .map(|(q, mu)| (q / m - mu * mu).max(0.0) as f32)
        .collect();
    let mean = dmean
        .iter()
        .zip(&pivot)
        .map(|(d, p)| (*p as f64 + d) as f32)
        .collect();
    (mean, var)
}

/// `y = x * scale + shift` per channel, then ReLU when `relu`.
pub fn scale_shift(x: &[f32], y: &mut [f32], scale: &[f32], shift: &[f32], relu: bool) {
    let c = scale.len();
    let rc = rows_per_chunk(c) * c;
    y.par_chunks_mut(rc)
        .zip(x.par_chunks(rc))
        .for_each(|(yc, xc)| {
            for (yr, xr) in yc.chunks_exact_mut(c).zip(xc.chunks_exact(c)) {
                for i in 0..c {
                    let v = xr[i] * scale[i] + shift[i];
                    yr[i] = if relu { v.max(0.0) } else { v };
                }
            }
        });
}

/// Training-mode forward: normalises with the batch statistics; returns (mean, invstd).
pub fn bn_train_forward(
    x: &[f32],
    y: &mut [f32],
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    relu: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let c = gamma.len();
    let (mean, var) = channel_stats(x, c);
    let invstd: Vec<f32> = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
    let scale: Vec<f32> = gamma.iter().zip(&invstd).map(|(g, s)| g * s).collect();
    let shift: Vec<f32> = beta
        .iter()
        .zip(&mean)
        .zip(&scale)
        .map(|((b, m), s)| b - m * s)
        .collect();
    scale_shift(x, y, &scale, &shift, relu);
    (mean, invstd, var)
}

/// What the training-mode forward pass leaves for [`bn_train_backward`]: the scale
/// and the batch's per-channel mean and 1 / std.
#[derive(Clone, Copy)]
pub struct Saved<'a> {
    pub gamma: &'a [f32],
    pub mean: &'a [f32],
    pub invstd: &'a [f32],
}

/// Where [`bn_train_backward`] writes: `gx` (overwritten), `ggamma` and `gbeta`
/// (added to).
pub struct BnGrads<'a> {
    pub gx: &'a mut [f32],
    pub ggamma: &'a mut [f32],
    pub gbeta: &'a mut [f32],
}

/// Training-mode backward. `x`: BN input, `y`: BN(+ReLU) output (for the ReLU mask),
/// `gy`: gradient of `y`.
pub fn bn_train_backward(
    x: &[f32],
    y: &[f32],
    gy: &[f32],
    saved: Saved,
    relu: bool,
    grads: BnGrads,
) {
    let Saved {
        gamma,
        mean,
        invstd,
    } = saved;
    let BnGrads { gx, ggamma, gbeta } = grads;
    let c = gamma.len();
    let m = (x.len() / c.max(1)).max(1) as f64;
    let rc = rows_per_chunk(c) * c;
    // Pass 1: sum(g) and sum(g * (x - mean)) per channel, g = masked gy.
    let (sg, sgx) = gy
        .par_chunks(rc)
        .zip(x.par_chunks(rc))
        .zip(y.par_chunks(rc))
        .map(|((gc, xc), yc)| {
            let mut a = vec![0f64; c];
            let mut b = vec![0f64; c];
            let (mut fa, mut fb) = (vec![0f32; c], vec![0f32; c]);
            let bl = BLOCK * c;
            for ((gb, xb), yb) in gc.chunks(bl).zip(xc.chunks(bl)).zip(yc.chunks(bl)) {
                fa.fill(0.0);
                fb.fill(0.0);
                for ((gr, xr), yr) in gb
                    .chunks_exact(c)
                    .zip(xb.chunks_exact(c))
                    .zip(yb.chunks_exact(c))
                {
                    for ((((a, b), &g), &x), (&y, &mu)) in fa
                        .iter_mut()
                        .zip(fb.iter_mut())
                        .zip(gr)
                        .zip(xr)
                        .zip(yr.iter().zip(mean))
                    {
                        let g = if relu && y <= 0.0 { 0.0 } else { g };
                        *a += g;
                        *b += g * (x - mu);
                    }
                }
                add_f32(&mut a, &fa);
                add_f32(&mut b, &fb);
            }
            (a, b)
        })
        .reduce(
            || (vec![0f64; c], vec![0f64; c]),
            |p, q| (add_vecs(p.0, q.0), add_vecs(p.1, q.1)),
        );
    // sum(g * xhat) = invstd * sum(g * (x - mean)).
    let sgx: Vec<f64> = sgx.iter().zip(invstd).map(|(v, s)| v * *s as f64).collect();
    for i in 0..c {
        gbeta[i] += sg[i] as f32;
        ggamma[i] += sgx[i] as f32;
    }
    // gx = k (g - mean(g) - xhat mean(g xhat)) with k = gamma invstd, rewritten as
    // k g + alpha (x - mean) + beta per channel.
    let kk: Vec<f32> = gamma.iter().zip(invstd).map(|(g, s)| g * s).collect();
    let mut alpha = vec![0f32; c];
    let mut beta = vec![0f32; c];
    for i in 0..c {
        let (mg, mgx) = (sg[i] / m, sgx[i] / m);
        let (k, is) = (kk[i] as f64, invstd[i] as f64);
        alpha[i] = (-k * is * mgx) as f32;
        beta[i] = (-k * mg) as f32;
    }
    gx.par_chunks_mut(rc)
        .zip(gy.par_chunks(rc))
        .zip(x.par_chunks(rc).zip(y.par_chunks(rc)))
        .for_each(|((oc, gc), (xc, yc))| {
            for (((or, gr), xr), yr) in oc
                .chunks_exact_mut(c)
                .zip(gc.chunks_exact(c))
                .zip(xc.chunks_exact(c))
                .zip(yc.chunks_exact(c))
            {
                for ((((o, &g), &x), (&y, &k)), ((&al, &be), &mu)) in or
                    .iter_mut()
                    .zip(gr)
                    .zip(xr)
                    .zip(yr.iter().zip(&kk))
                    .zip(alpha.iter().zip(&beta).zip(mean))
                {
                    let g = if relu && y <= 0.0 { 0.0 } else { g };
                    *o = k * g + al * (x - mu) + be;
                }
            }
        });
}
