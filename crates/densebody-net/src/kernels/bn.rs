//! Batch normalisation over NHWC data (statistics per channel over N, H, W), with an
//! optional fused ReLU. Reductions accumulate in f64 per chunk.

use rayon::prelude::*;

fn rows_per_chunk(c: usize) -> usize {
    (super::par::CHUNK / c.max(1)).max(1)
}

/// Per-channel sums of `x` (rows of `c` values).
pub fn channel_sums(x: &[f32], c: usize) -> Vec<f64> {
    x.par_chunks(rows_per_chunk(c) * c)
        .map(|ch| {
            let mut s = vec![0f64; c];
            for row in ch.chunks_exact(c) {
                s.iter_mut().zip(row).for_each(|(s, &v)| *s += v as f64);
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
pub fn channel_stats(x: &[f32], c: usize) -> (Vec<f32>, Vec<f32>) {
    let m = (x.len() / c.max(1)).max(1) as f64;
    let (s, sq) = x
        .par_chunks(rows_per_chunk(c) * c)
        .map(|ch| {
            let mut s = vec![0f64; c];
            let mut q = vec![0f64; c];
            for row in ch.chunks_exact(c) {
                for ((s, q), &v) in s.iter_mut().zip(q.iter_mut()).zip(row) {
                    let v = v as f64;
                    *s += v;
                    *q += v * v;
                }
            }
            (s, q)
        })
        .reduce(
            || (vec![0f64; c], vec![0f64; c]),
            |a, b| (add_vecs(a.0, b.0), add_vecs(a.1, b.1)),
        );
    let mean: Vec<f64> = s.iter().map(|s| s / m).collect();
    let var = sq
        .iter()
        .zip(&mean)
        .map(|(q, mu)| (q / m - mu * mu).max(0.0) as f32)
        .collect();
    (mean.into_iter().map(|v| v as f32).collect(), var)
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

/// Training-mode backward. `x`: BN input, `y`: BN(+ReLU) output (for the ReLU mask),
/// `gy`: gradient of `y`. Writes `gx`, adds to `ggamma` / `gbeta`.
#[allow(clippy::too_many_arguments)]
pub fn bn_train_backward(
    x: &[f32],
    y: &[f32],
    gy: &[f32],
    gamma: &[f32],
    mean: &[f32],
    invstd: &[f32],
    relu: bool,
    gx: &mut [f32],
    ggamma: &mut [f32],
    gbeta: &mut [f32],
) {
    let c = gamma.len();
    let m = (x.len() / c.max(1)).max(1) as f64;
    let rc = rows_per_chunk(c) * c;
    // Pass 1: sum(g) and sum(g * xhat) per channel, g = masked gy.
    let (sg, sgx) = gy
        .par_chunks(rc)
        .zip(x.par_chunks(rc))
        .zip(y.par_chunks(rc))
        .map(|((gc, xc), yc)| {
            let mut a = vec![0f64; c];
            let mut b = vec![0f64; c];
            for ((gr, xr), yr) in gc
                .chunks_exact(c)
                .zip(xc.chunks_exact(c))
                .zip(yc.chunks_exact(c))
            {
                for i in 0..c {
                    let g = if relu && yr[i] <= 0.0 { 0.0 } else { gr[i] };
                    a[i] += g as f64;
                    b[i] += (g * (xr[i] - mean[i]) * invstd[i]) as f64;
                }
            }
            (a, b)
        })
        .reduce(
            || (vec![0f64; c], vec![0f64; c]),
            |p, q| (add_vecs(p.0, q.0), add_vecs(p.1, q.1)),
        );
    for i in 0..c {
        gbeta[i] += sg[i] as f32;
        ggamma[i] += sgx[i] as f32;
    }
    let mg: Vec<f32> = sg.iter().map(|v| (v / m) as f32).collect();
    let mgx: Vec<f32> = sgx.iter().map(|v| (v / m) as f32).collect();
    let k: Vec<f32> = gamma.iter().zip(invstd).map(|(g, s)| g * s).collect();
    // Pass 2: gx = gamma * invstd * (g - mean(g) - xhat * mean(g * xhat)).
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
                for i in 0..c {
                    let g = if relu && yr[i] <= 0.0 { 0.0 } else { gr[i] };
                    let xh = (xr[i] - mean[i]) * invstd[i];
                    or[i] = k[i] * (g - mg[i] - xh * mgx[i]);
                }
            }
        });
}
