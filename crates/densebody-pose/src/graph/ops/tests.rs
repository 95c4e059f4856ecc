//! The kernels against a direct reference convolution and ONNX's definitions.

use super::*;

/// Direct NHWC convolution with `group` groups, weights `[cout][cin/group][kh][kw]`
/// (ONNX order): the reference the fast paths are checked against.
fn reference_conv(g: &ConvGeom, group: usize, x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
    let (cig, cog) = (g.cin / group, g.cout / group);
    let mut out = vec![0.0; g.oh * g.ow * g.cout];
    for oy in 0..g.oh {
        for ox in 0..g.ow {
            for co in 0..g.cout {
                let grp = co / cog;
                let mut s = b[co] as f64;
                for ky in 0..g.kh {
                    for kx in 0..g.kw {
                        let (Some(iy), Some(ix)) = (
                            ConvGeom::src(oy, g.sh, ky, g.pt, g.h),
                            ConvGeom::src(ox, g.sw, kx, g.pl, g.w),
                        ) else {
                            continue;
                        };
                        for ci in 0..cig {
                            let xv = x[(iy * g.w + ix) * g.cin + grp * cig + ci];
                            let wv = w[((co * cig + ci) * g.kh + ky) * g.kw + kx];
                            s += (xv * wv) as f64;
                        }
                    }
                }
                out[(oy * g.ow + ox) * g.cout + co] = s as f32;
            }
        }
    }
    out
}

/// Recycled buffers full of NaN: a kernel that leaves any output unwritten fails.
fn poisoned() -> Buffers {
    let mut b = Buffers::default();
    for _ in 0..3 {
        b.give(vec![f32::NAN; 1 << 16]);
    }
    b
}

fn values(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(2654435761).max(1);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s % 2001) as f32 / 1000.0 - 1.0
        })
        .collect()
}

fn geom(h: usize, w: usize, cin: usize, cout: usize, k: usize, s: usize, p: usize) -> ConvGeom {
    ConvGeom {
        h,
        w,
        cin,
        cout,
        kh: k,
        kw: k,
        sh: s,
        sw: s,
        pt: p,
        pl: p,
        oh: (h + 2 * p - k) / s + 1,
        ow: (w + 2 * p - k) / s + 1,
    }
}

fn assert_close(a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= 1e-4 * (1.0 + y.abs()), "{i}: {x} vs {y}");
    }
}

/// ONNX `[cout][cin][kh][kw]` to the direct kernel's `[cout][kh][kw][cin]`.
fn few_out_weights(w: &[f32], cout: usize, cin: usize, taps: usize) -> Vec<f32> {
    let mut r = vec![0.0; w.len()];
    for co in 0..cout {
        for ci in 0..cin {
            for t in 0..taps {
                r[(co * taps + t) * cin + ci] = w[(co * cin + ci) * taps + t];
            }
        }
    }
    r
}

#[test]
fn every_conv_path_matches_the_direct_convolution() {
    // (h, w, cin, cout, k, stride, pad, depthwise): channel counts off the
    // 16-lane block, strides, borders, the 3-channel stem.
    let cases = [
        (9, 7, 37, 37, 5, 1, 2, true),
        (10, 9, 24, 24, 3, 2, 1, true),
        (6, 6, 32, 32, 3, 1, 0, true),
        (8, 5, 13, 21, 1, 1, 0, false),
        (11, 12, 3, 16, 3, 2, 1, false),
        (7, 7, 5, 9, 2, 1, 0, false),
        (12, 10, 8, 1, 3, 1, 1, false),
        (9, 9, 6, 3, 3, 2, 1, false),
    ];
    for (i, &(h, w, cin, cout, k, s, p, dw)) in cases.iter().enumerate() {
        let g = geom(h, w, cin, cout, k, s, p);
        let x = values(h * w * cin, i as u32 + 1);
        let group = if dw { cin } else { 1 };
        let wo = values(cout * (cin / group) * k * k, i as u32 + 50);
        let b = values(cout, i as u32 + 99);
        let want = reference_conv(&g, group, &x, &wo, &b);
        let (kind, weights) = if dw {
            let mut r = vec![0.0; k * k * cin];
            for c in 0..cin {
                for t in 0..k * k {
                    r[t * cin + c] = wo[c * k * k + t];
                }
            }
            (ConvKind::Depthwise, r)
        } else {
            let mut r = vec![0.0; k * k * cin * cout];
            for co in 0..cout {
                for ci in 0..cin {
                    for t in 0..k * k {
                        r[(t * cin + ci) * cout + co] = wo[(co * cin + ci) * k * k + t];
                    }
                }
            }
            let kind = if k == 1 && s == 1 && p == 0 {
                ConvKind::Pointwise
            } else {
                ConvKind::General
            };
            (kind, r)
        };
        if !dw && cout <= FEW_OUT {
            let direct = Conv {
                geom: g.clone(),
                kind: ConvKind::FewOut,
                weights: few_out_weights(&wo, cout, cin, k * k),
                bias: b.clone(),
                clamp: None,
            };
            assert_close(&direct.forward(&x, 1, &mut poisoned()), &want);
        }
        let conv = Conv {
            geom: g,
            kind,
            weights,
            bias: b,
            clamp: None,
        };
        for threads in [1, 2] {
            assert_close(&conv.forward(&x, threads, &mut poisoned()), &want);
        }
    }
}

#[test]
fn resize_pool_pad_and_depth_to_space_follow_onnx() {
    // 2x2 -> 4x4 half_pixel: the first output row / column clamps to the edge,
    // the second is a quarter of the way.
    let x = [0.0, 1.0, 2.0, 3.0];
    let y = resize_bilinear(&x, (2, 2, 1), (4, 4), 1, &mut poisoned());
    assert_close(&y[..4], &[0.0, 0.25, 0.75, 1.0]);
    assert_close(&y[4..8], &[0.5, 0.75, 1.25, 1.5]);
    let p = max_pool(
        &[1.0, -2.0, 5.0, 3.0, 0.0, 4.0, -1.0, 2.0],
        (2, 2, 2),
        2,
        2,
        1,
        &mut poisoned(),
    );
    assert_eq!(p, vec![5.0, 4.0]);
    let q = pad(
        &[1.0, 2.0],
        (1, 1, 2),
        [1, 0, 1],
        [0, 1, 0],
        0.0,
        1,
        &mut poisoned(),
    );
    // 2 x 2 pixels of 3 channels: a new leading channel, a column on the left,
    // a row below.
    assert_eq!(
        q,
        vec![0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    );
    // One pixel of 8 channels (2 output channels x 2x2 sub-pixels).
    let d = depth_to_space(
        &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
        (1, 1, 8),
        2,
        &mut poisoned(),
    );
    assert_eq!(d, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    let mut a = vec![-3.0, 2.0, 9.0];
    add_into(
        &mut a,
        &[1.0, 1.0, 1.0],
        Some(Clamp { lo: 0.0, hi: 6.0 }),
        3,
        1,
    );
    assert_eq!(a, vec![0.0, 3.0, 6.0]);
}
