//! Upsampling of NHWC tensors: nearest (integer factor) and bilinear
//! (`align_corners = false`, PyTorch's default), forward and backward.

use super::Nhwc;
use rayon::prelude::*;

/// Nearest-neighbour upsampling by an integer factor `s`.
pub fn nearest_forward(x: &[f32], n: usize, h: usize, w: usize, c: usize, s: usize, y: &mut [f32]) {
    assert_eq!(x.len(), n * h * w * c);
    assert_eq!(y.len(), n * h * s * w * s * c);
    let wo = w * s;
    y.par_chunks_mut(wo * c).enumerate().for_each(|(r, row)| {
        let (b, oh) = (r / (h * s), r % (h * s));
        let src = &x[(b * h + oh / s) * w * c..][..w * c];
        for ow in 0..wo {
            row[ow * c..(ow + 1) * c].copy_from_slice(&src[(ow / s) * c..(ow / s + 1) * c]);
        }
    });
}

/// Backward of nearest upsampling: each input pixel sums its `s x s` block.
pub fn nearest_backward(
    gy: &[f32],
    n: usize,
    h: usize,
    w: usize,
    c: usize,
    s: usize,
    gx: &mut [f32],
) {
    assert_eq!(gx.len(), n * h * w * c);
    assert_eq!(gy.len(), n * h * s * w * s * c);
    let wo = w * s;
    gx.par_chunks_mut(w * c).enumerate().for_each(|(r, row)| {
        let (b, ih) = (r / h, r % h);
        row.fill(0.0);
        for dy in 0..s {
            let src = &gy[(b * h * s + ih * s + dy) * wo * c..][..wo * c];
            for ow in 0..wo {
                let d = &mut row[(ow / s) * c..(ow / s + 1) * c];
                d.iter_mut()
                    .zip(&src[ow * c..(ow + 1) * c])
                    .for_each(|(d, v)| *d += v);
            }
        }
    });
}

/// Source taps of one output coordinate: (i0, i1, weight of i1).
fn taps(o: usize, in_len: usize, out_len: usize) -> (usize, usize, f32) {
    let scale = in_len as f64 / out_len as f64;
    let src = ((o as f64 + 0.5) * scale - 0.5).max(0.0);
    let i0 = (src.floor() as usize).min(in_len - 1);
    let i1 = (i0 + 1).min(in_len - 1);
    (i0, i1, (src - i0 as f64) as f32)
}

/// Bilinear resize of `dims` (n, h, w, c) to (n, ho, wo, c).
pub fn bilinear_forward(x: &[f32], dims: Nhwc, (ho, wo): (usize, usize), y: &mut [f32]) {
    let Nhwc { n, h, w, c } = dims;
    assert_eq!(x.len(), n * h * w * c);
    assert_eq!(y.len(), n * ho * wo * c);
    let tw: Vec<_> = (0..wo).map(|o| taps(o, w, wo)).collect();
    y.par_chunks_mut(wo * c).enumerate().for_each(|(r, row)| {
        let (b, oh) = (r / ho, r % ho);
        let (y0, y1, ly) = taps(oh, h, ho);
        let r0 = &x[(b * h + y0) * w * c..][..w * c];
        let r1 = &x[(b * h + y1) * w * c..][..w * c];
        for (ow, &(x0, x1, lx)) in tw.iter().enumerate() {
            let out = &mut row[ow * c..(ow + 1) * c];
            for ch in 0..c {
                let top = r0[x0 * c + ch] * (1.0 - lx) + r0[x1 * c + ch] * lx;
                let bot = r1[x0 * c + ch] * (1.0 - lx) + r1[x1 * c + ch] * lx;
                out[ch] = top * (1.0 - ly) + bot * ly;
            }
        }
    });
}

/// Backward of [`bilinear_forward`]: the adjoint linear map (gx overwritten).
pub fn bilinear_backward(gy: &[f32], dims: Nhwc, (ho, wo): (usize, usize), gx: &mut [f32]) {
    let Nhwc { n, h, w, c } = dims;
    assert_eq!(gx.len(), n * h * w * c);
    assert_eq!(gy.len(), n * ho * wo * c);
    let tw: Vec<_> = (0..wo).map(|o| taps(o, w, wo)).collect();
    // Images are independent; within one the taps overlap, so it runs serially.
    gx.par_chunks_mut(h * w * c)
        .enumerate()
        .for_each(|(b, gi)| {
            gi.fill(0.0);
            for oh in 0..ho {
                let (y0, y1, ly) = taps(oh, h, ho);
                let g = &gy[(b * ho + oh) * wo * c..][..wo * c];
                for (ow, &(x0, x1, lx)) in tw.iter().enumerate() {
                    for ch in 0..c {
                        let v = g[ow * c + ch];
                        gi[(y0 * w + x0) * c + ch] += v * (1.0 - ly) * (1.0 - lx);
                        gi[(y0 * w + x1) * c + ch] += v * (1.0 - ly) * lx;
                        gi[(y1 * w + x0) * c + ch] += v * ly * (1.0 - lx);
                        gi[(y1 * w + x1) * c + ch] += v * ly * lx;
                    }
                }
            }
        });
}
