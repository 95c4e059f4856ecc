//! Max pooling (square window, PyTorch semantics: padding never wins, the first
//! maximum in window order is taken) and its backward through saved argmax indices.

use rayon::prelude::*;

/// Output size of a pooling window over `len` inputs; `None` when it does not fit.
pub fn pool_out(len: usize, k: usize, stride: usize, pad: usize) -> Option<usize> {
    if stride == 0 || len + 2 * pad < k || pad * 2 > k {
        return None;
    }
    Some((len + 2 * pad - k) / stride + 1)
}

/// Max pooling of NHWC `x` (n, h, w, c) into `y` (n, ho, wo, c). When `idx` is given it
/// receives, per output, the flat index of the chosen input within its image.
#[allow(clippy::too_many_arguments)]
pub fn maxpool_forward(
    x: &[f32],
    n: usize,
    h: usize,
    w: usize,
    c: usize,
    k: usize,
    stride: usize,
    pad: usize,
    y: &mut [f32],
    idx: Option<&mut [u32]>,
) {
    let ho = pool_out(h, k, stride, pad).expect("pool window larger than input");
    let wo = pool_out(w, k, stride, pad).expect("pool window larger than input");
    assert_eq!(x.len(), n * h * w * c);
    assert_eq!(y.len(), n * ho * wo * c);
    let one = |b: usize, yi: &mut [f32], mut ii: Option<&mut [u32]>| {
        let xi = &x[b * h * w * c..(b + 1) * h * w * c];
        for oh in 0..ho {
            for ow in 0..wo {
                let o = (oh * wo + ow) * c;
                let yr = &mut yi[o..o + c];
                yr.fill(f32::NEG_INFINITY);
                let mut ir = ii.as_deref_mut().map(|v| &mut v[o..o + c]);
                if let Some(ir) = ir.as_deref_mut() {
                    ir.fill(0);
                }
                for ki in 0..k {
                    let ih = (oh * stride + ki) as isize - pad as isize;
                    if ih < 0 || ih >= h as isize {
                        continue;
                    }
                    for kj in 0..k {
                        let iw = (ow * stride + kj) as isize - pad as isize;
                        if iw < 0 || iw >= w as isize {
                            continue;
                        }
                        let s = (ih as usize * w + iw as usize) * c;
                        let xr = &xi[s..s + c];
                        match ir.as_deref_mut() {
                            Some(ir) => {
                                for ch in 0..c {
                                    // NaN-propagating like PyTorch: a NaN always wins.
                                    if xr[ch] > yr[ch] || xr[ch].is_nan() {
                                        yr[ch] = xr[ch];
                                        ir[ch] = (s + ch) as u32;
                                    }
                                }
                            }
                            None => yr.iter_mut().zip(xr).for_each(|(y, &v)| {
                                if v > *y || v.is_nan() {
                                    *y = v
                                }
                            }),
                        }
                    }
                }
            }
        }
    };
    let per_out = ho * wo * c;
    match idx {
        Some(idx) => y
            .par_chunks_mut(per_out)
            .zip(idx.par_chunks_mut(per_out))
            .enumerate()
            .for_each(|(b, (yi, ii))| one(b, yi, Some(ii))),
        None => y
            .par_chunks_mut(per_out)
            .enumerate()
            .for_each(|(b, yi)| one(b, yi, None)),
    }
}

/// Backward of max pooling: `gx` (n, h, w, c, overwritten) gets `gy` scattered to the
/// saved argmax positions.
pub fn maxpool_backward(gy: &[f32], idx: &[u32], n: usize, in_per_image: usize, gx: &mut [f32]) {
    assert_eq!(gy.len(), idx.len());
    assert_eq!(gx.len(), n * in_per_image);
    let out_per = gy.len() / n.max(1);
    gx.par_chunks_mut(in_per_image)
        .enumerate()
        .for_each(|(b, gxi)| {
            gxi.fill(0.0);
            let g = &gy[b * out_per..(b + 1) * out_per];
            let ii = &idx[b * out_per..(b + 1) * out_per];
            for (&g, &i) in g.iter().zip(ii) {
                gxi[i as usize] += g;
            }
        });
}
