//! Max pooling (square window, PyTorch semantics: padding never wins, the first
//! maximum in window order is taken) and its backward through saved argmax indices.

use super::Nhwc;
use rayon::prelude::*;

/// A square pooling window: side, stride, padding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
}

/// Output size of a pooling window over `len` inputs; `None` when it does not fit.
pub fn pool_out(len: usize, k: usize, stride: usize, pad: usize) -> Option<usize> {
    if stride == 0 || len + 2 * pad < k || pad * 2 > k {
        return None;
    }
    Some((len + 2 * pad - k) / stride + 1)
}

/// Max pooling of NHWC `x` (n, h, w, c) into `y` (n, ho, wo, c). When `idx` is given it
/// receives, per output, the flat index of the chosen input within its image.
pub fn maxpool_forward(
    x: &[f32],
    dims: Nhwc,
    window: Window,
    y: &mut [f32],
    idx: Option<&mut [u32]>,
) {
    let Nhwc { n, h, w, c } = dims;
    let Window { k, stride, pad } = window;
    let ho = pool_out(h, k, stride, pad).expect("pool window larger than input");
    let wo = pool_out(w, k, stride, pad).expect("pool window larger than input");
    assert_eq!(x.len(), n * h * w * c);
    assert_eq!(y.len(), n * ho * wo * c);
    // One task per output row (batch 1 still uses every worker); the channel loops
    // are branch-free selects so they vectorise.
    let row = |r: usize, yr: &mut [f32], mut ir: Option<&mut [u32]>| {
        let (b, oh) = (r / ho, r % ho);
        let xi = &x[b * h * w * c..(b + 1) * h * w * c];
        yr.fill(f32::NEG_INFINITY);
        if let Some(ir) = ir.as_deref_mut() {
            ir.fill(0);
        }
        for ow in 0..wo {
            let yo = &mut yr[ow * c..(ow + 1) * c];
            let mut io = ir.as_deref_mut().map(|v| &mut v[ow * c..(ow + 1) * c]);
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
                    match io.as_deref_mut() {
                        Some(io) => {
                            for ((y, i), (ch, &v)) in
                                yo.iter_mut().zip(io.iter_mut()).zip(xr.iter().enumerate())
                            {
                                // NaN-propagating like PyTorch: a NaN always wins.
                                let take = v > *y || v.is_nan();
                                *y = if take { v } else { *y };
                                *i = if take { (s + ch) as u32 } else { *i };
                            }
                        }
                        None => yo.iter_mut().zip(xr).for_each(|(y, &v)| {
                            let take = v > *y || v.is_nan();
                            *y = if take { v } else { *y };
                        }),
                    }
                }
            }
        }
    };
    let per_row = wo * c;
    match idx {
        Some(idx) => y
            .par_chunks_mut(per_row)
            .zip(idx.par_chunks_mut(per_row))
            .enumerate()
            .for_each(|(r, (yr, ir))| row(r, yr, Some(ir))),
        None => y
            .par_chunks_mut(per_row)
            .enumerate()
            .for_each(|(r, yr)| row(r, yr, None)),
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
