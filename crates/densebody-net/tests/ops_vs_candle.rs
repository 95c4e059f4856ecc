//! Every fast op against candle's reference (forward and gradients), or against exact
//! finite differences where candle has no backward. Tolerance: 1e-4 norm-wise relative.

mod common;

use candle_core::{Device, Tensor as CT, Var};
use common::*;
use densebody_net::kernels::conv::Workspace;
use densebody_net::kernels::{bn, pool, upsample, Nhwc};
use densebody_net::layers::{hwio_to_oihw, BatchNorm2d, Conv2d, ConvSpec, MaxPool2d};
use densebody_net::Tensor;

const TOL: f32 = 1e-4;

// One call per tested shape, on one line each: positional reads best in the table.
#[allow(clippy::too_many_arguments)]
fn check_conv(
    n: usize,
    h: usize,
    w: usize,
    cin: usize,
    cout: usize,
    k: usize,
    s: usize,
    p: usize,
    up: usize,
    bias: bool,
    seed: u64,
) {
    let what = format!("conv n{n} {h}x{w} {cin}->{cout} k{k} s{s} p{p} up{up} bias{bias}");
    let spec = ConvSpec {
        cin,
        cout,
        k,
        stride: s,
        pad: p,
        up,
    };
    let mut conv = Conv2d::new(spec, bias, &mut rng(seed));
    let x = randn(n, h, w, cin, seed + 1);
    let mut ws = Workspace::new();
    conv.forward(&x, &mut ws).unwrap();
    let (_, ho, wo, _) = conv.out.shape();
    let gy = randn(n, ho, wo, cout, seed + 2);

    let xv = Var::from_tensor(&to_candle(&x)).unwrap();
    let wv = Var::from_vec(conv.weight_oihw(), (cout, cin, k, k), &Device::Cpu).unwrap();
    let xin = if up > 1 {
        xv.upsample_nearest2d(h * up, w * up).unwrap()
    } else {
        xv.as_tensor().clone()
    };
    let mut y = xin.conv2d(&wv, p, s, 1, 1).unwrap();
    let bv = conv
        .bias
        .as_ref()
        .map(|b| Var::from_vec(b.data.clone(), cout, &Device::Cpu).unwrap());
    if let Some(b) = &bv {
        y = y
            .broadcast_add(&b.reshape((1, cout, 1, 1)).unwrap())
            .unwrap();
    }
    assert_close(
        &format!("{what} forward"),
        &conv.out.data,
        &from_candle(&y).data,
        TOL,
    );

    let loss = (y * to_candle(&gy)).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    let mut gx = Tensor::default();
    conv.backward(&x, &gy, Some(&mut gx), &mut ws).unwrap();
    let ref_gx = from_candle(grads.get(&xv).unwrap());
    assert_close(&format!("{what} input grad"), &gx.data, &ref_gx.data, TOL);
    let gw = hwio_to_oihw(&conv.weight.grad, cout, cin, k);
    assert_close(
        &format!("{what} weight grad"),
        &gw,
        &flat(grads.get(&wv).unwrap()),
        TOL,
    );
    if let Some(b) = &bv {
        let gb = &conv.bias.as_ref().unwrap().grad;
        assert_close(
            &format!("{what} bias grad"),
            gb,
            &flat(grads.get(b).unwrap()),
            TOL,
        );
    }
    // Gradients accumulate: a second backward doubles them.
    let before = conv.weight.grad.clone();
    conv.backward(&x, &gy, None, &mut ws).unwrap();
    let twice: Vec<f32> = before.iter().map(|v| 2.0 * v).collect();
    assert_close(
        &format!("{what} accumulated weight grad"),
        &conv.weight.grad,
        &twice,
        TOL,
    );
}

#[test]
fn conv_small_shapes_match_candle() {
    check_conv(1, 7, 9, 3, 5, 3, 2, 1, 1, false, 10); // stride 2, odd, non-square
    check_conv(2, 8, 6, 4, 6, 1, 2, 0, 1, false, 20); // 1x1 stride 2 (downsample)
    check_conv(3, 5, 5, 8, 4, 3, 1, 1, 1, true, 30); // batch 3, bias
    check_conv(2, 4, 5, 3, 4, 3, 1, 1, 2, false, 40); // fused nearest x2
    check_conv(1, 11, 13, 3, 8, 7, 2, 3, 1, false, 50); // the stem's 7x7/2
    check_conv(2, 6, 6, 4, 4, 1, 1, 0, 1, true, 60); // pointwise
    check_conv(1, 1, 1, 2, 3, 3, 1, 1, 1, false, 70); // 1x1 image, all padding
    check_conv(2, 9, 7, 5, 3, 3, 2, 1, 1, true, 140); // 3 outputs, strided
    check_conv(1, 6, 7, 4, 2, 5, 1, 2, 1, false, 150); // 5x5, 2 outputs
}

#[test]
fn conv_banded_shapes_match_candle() {
    // Large enough to split into many bands per image (both backward phases).
    check_conv(2, 40, 36, 16, 8, 3, 1, 1, 1, false, 80);
    check_conv(1, 64, 48, 8, 16, 3, 2, 1, 1, true, 90);
    check_conv(3, 24, 20, 8, 6, 3, 1, 1, 2, false, 100);
    check_conv(2, 66, 34, 3, 16, 7, 2, 3, 1, false, 110);
    check_conv(2, 64, 64, 16, 3, 3, 1, 1, 1, true, 120); // the head
    check_conv(2, 32, 32, 32, 16, 3, 1, 1, 2, false, 130); // last decoder stage
}

/// Nearest x2 + 3x3/1/1 runs through `kernels::upconv` (phase decomposition on the
/// low-resolution grid); other upsampling convs keep the generic fused im2col.
#[test]
fn upsampling_conv_matches_candle() {
    check_conv(1, 1, 1, 3, 5, 3, 1, 1, 2, false, 200); // 1x1 input: all border
    check_conv(1, 3, 7, 5, 9, 3, 1, 1, 2, true, 210); // odd, non-square, bias
    check_conv(4, 2, 3, 16, 3, 3, 1, 1, 2, false, 220); // batch 4, 3 outputs
    check_conv(1, 50, 47, 4, 5, 3, 1, 1, 2, false, 230); // banded, batch 1
    check_conv(3, 30, 22, 6, 7, 3, 1, 1, 2, true, 240); // banded, batch 3
    check_conv(2, 8, 8, 64, 32, 3, 1, 1, 2, false, 250); // wide channels
    check_conv(1, 5, 6, 3, 4, 3, 1, 0, 2, false, 260); // pad 0: generic path
    check_conv(2, 4, 5, 3, 4, 1, 1, 0, 2, false, 270); // 1x1 kernel: generic path
    check_conv(1, 6, 5, 3, 4, 3, 2, 1, 2, false, 280); // stride 2: generic path
}

#[test]
fn conv_rejects_bad_input() {
    let spec = ConvSpec {
        cin: 4,
        cout: 4,
        k: 3,
        stride: 1,
        pad: 0,
        up: 1,
    };
    let mut conv = Conv2d::new(spec, false, &mut rng(1));
    let mut ws = Workspace::new();
    assert!(
        conv.forward(&randn(1, 5, 5, 3, 1), &mut ws).is_err(),
        "wrong channel count"
    );
    assert!(
        conv.forward(&randn(1, 2, 5, 4, 1), &mut ws).is_err(),
        "kernel larger than input"
    );
    conv.forward(&randn(1, 5, 5, 4, 1), &mut ws).unwrap();
    let bad_gy = randn(1, 4, 4, 4, 2);
    assert!(conv
        .backward(&randn(1, 5, 5, 4, 1), &bad_gy, None, &mut ws)
        .is_err());
}

fn candle_bn(x: &CT, gamma: &CT, beta: &CT, eps: f64, relu: bool) -> CT {
    let c = gamma.dims1().unwrap();
    let mean = x.mean_keepdim((0, 2, 3)).unwrap();
    let xc = x.broadcast_sub(&mean).unwrap();
    let var = xc.sqr().unwrap().mean_keepdim((0, 2, 3)).unwrap();
    let xh = xc
        .broadcast_div(&(var + eps).unwrap().sqrt().unwrap())
        .unwrap();
    let y = xh
        .broadcast_mul(&gamma.reshape((1, c, 1, 1)).unwrap())
        .unwrap()
        .broadcast_add(&beta.reshape((1, c, 1, 1)).unwrap())
        .unwrap();
    if relu {
        y.relu().unwrap()
    } else {
        y
    }
}

fn check_bn(n: usize, h: usize, w: usize, c: usize, relu: bool, seed: u64) {
    let what = format!("bn n{n} {h}x{w}x{c} relu{relu}");
    let mut layer = BatchNorm2d::new(c, relu);
    layer.gamma.data = randv(c, seed);
    layer.beta.data = randv(c, seed + 1);
    // A channel offset and scale make the statistics non-trivial.
    let mut x = randn(n, h, w, c, seed + 2);
    for (i, v) in x.data.iter_mut().enumerate() {
        *v = *v * (1.0 + (i % c) as f32) + (i % c) as f32;
    }
    layer.forward_train(&x).unwrap();
    let xv = Var::from_tensor(&to_candle(&x)).unwrap();
    let gv = Var::from_vec(layer.gamma.data.clone(), c, &Device::Cpu).unwrap();
    let bv = Var::from_vec(layer.beta.data.clone(), c, &Device::Cpu).unwrap();
    let y = candle_bn(&xv, &gv, &bv, 1e-5, relu);
    assert_close(
        &format!("{what} forward"),
        &layer.out.data,
        &from_candle(&y).data,
        TOL,
    );
    let gy = randn(n, h, w, c, seed + 3);
    let grads = (y * to_candle(&gy))
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    let mut gx = Tensor::default();
    layer.backward(&x, &gy, &mut gx).unwrap();
    assert_close(
        &format!("{what} input grad"),
        &gx.data,
        &from_candle(grads.get(&xv).unwrap()).data,
        TOL,
    );
    assert_close(
        &format!("{what} gamma grad"),
        &layer.gamma.grad,
        &flat(grads.get(&gv).unwrap()),
        TOL,
    );
    assert_close(
        &format!("{what} beta grad"),
        &layer.beta.grad,
        &flat(grads.get(&bv).unwrap()),
        TOL,
    );
    // Running statistics: momentum 0.1, unbiased variance (PyTorch).
    let m = (n * h * w) as f64;
    let xc = to_candle(&x);
    let mean = flat(&xc.mean_keepdim((0, 2, 3)).unwrap());
    let var = flat(
        &xc.broadcast_sub(&xc.mean_keepdim((0, 2, 3)).unwrap())
            .unwrap()
            .sqr()
            .unwrap()
            .mean_keepdim((0, 2, 3))
            .unwrap(),
    );
    let want_mean: Vec<f32> = mean.iter().map(|v| 0.1 * v).collect();
    let want_var: Vec<f32> = var
        .iter()
        .map(|v| 0.9 + 0.1 * (*v as f64 * m / (m - 1.0)) as f32)
        .collect();
    assert_close(
        &format!("{what} running mean"),
        &layer.running_mean,
        &want_mean,
        TOL,
    );
    assert_close(
        &format!("{what} running var"),
        &layer.running_var,
        &want_var,
        TOL,
    );
}

#[test]
fn batch_norm_matches_candle() {
    check_bn(1, 3, 5, 4, false, 1);
    check_bn(3, 7, 4, 6, true, 2);
    check_bn(2, 33, 17, 64, true, 3); // more rows than one parallel chunk
    check_bn(4, 1, 1, 5, false, 4);
}

#[test]
fn batch_norm_backward_requires_forward() {
    let mut layer = BatchNorm2d::new(3, false);
    let x = randn(1, 2, 2, 3, 1);
    assert!(layer.backward(&x, &x, &mut Tensor::default()).is_err());
    assert!(
        layer.forward_train(&randn(1, 2, 2, 4, 1)).is_err(),
        "wrong channel count"
    );
}

/// Distinct, well-separated values so the argmax never changes under a +-0.25 step.
fn spaced(n: usize, h: usize, w: usize, c: usize, seed: u64) -> Tensor {
    let len = n * h * w * c;
    let mut idx: Vec<usize> = (0..len).collect();
    let mut r = rng(seed);
    for i in (1..len).rev() {
        let j = rand::Rng::random_range(&mut r, 0..=i);
        idx.swap(i, j);
    }
    Tensor::from_vec(
        n,
        h,
        w,
        c,
        idx.into_iter()
            .map(|v| v as f32 - len as f32 / 2.0)
            .collect(),
    )
    .unwrap()
}

fn check_maxpool(n: usize, h: usize, w: usize, c: usize, seed: u64) {
    let what = format!("maxpool n{n} {h}x{w}x{c}");
    let x = spaced(n, h, w, c, seed);
    let mut mp = MaxPool2d::new(3, 2, 1);
    mp.forward(&x).unwrap();
    // candle has no padded max-pool: pad with a very negative value by hand.
    let xc = to_candle(&x);
    let neg = |d: usize, len: usize, t: &CT| {
        let mut s = t.dims().to_vec();
        s[d] = len;
        CT::full(-1e30f32, s, &Device::Cpu).unwrap()
    };
    let xc = CT::cat(&[&neg(2, 1, &xc), &xc, &neg(2, 1, &xc)], 2).unwrap();
    let xc = CT::cat(&[&neg(3, 1, &xc), &xc, &neg(3, 1, &xc)], 3).unwrap();
    let y = xc.max_pool2d_with_stride(3, 2).unwrap();
    assert_close(
        &format!("{what} forward"),
        &mp.out.data,
        &from_candle(&y).data,
        0.0,
    );
    // Backward against exact finite differences of L = sum(y * r).
    let r = randn(mp.out.n, mp.out.h, mp.out.w, mp.out.c, seed + 1);
    let mut gx = Tensor::default();
    mp.backward(&x, &r, &mut gx).unwrap();
    let loss = |t: &Tensor| -> f64 {
        let mut m = MaxPool2d::new(3, 2, 1);
        m.forward(t).unwrap();
        m.out
            .data
            .iter()
            .zip(&r.data)
            .map(|(a, b)| *a as f64 * *b as f64)
            .sum()
    };
    let mut fd = vec![0f32; x.len()];
    for (i, f) in fd.iter_mut().enumerate() {
        let mut xp = x.clone();
        xp.data[i] += 0.25;
        let mut xm = x.clone();
        xm.data[i] -= 0.25;
        *f = ((loss(&xp) - loss(&xm)) / 0.5) as f32;
    }
    assert_close(
        &format!("{what} backward vs finite differences"),
        &gx.data,
        &fd,
        TOL,
    );
}

#[test]
fn maxpool_matches_candle_and_finite_differences() {
    check_maxpool(1, 8, 8, 3, 1);
    check_maxpool(2, 7, 10, 2, 2); // odd, non-square
    check_maxpool(1, 2, 3, 4, 3);
}

#[test]
fn maxpool_takes_first_max_and_ignores_padding() {
    let x = Tensor::from_vec(1, 2, 2, 1, vec![-5.0, -5.0, -7.0, -9.0]).unwrap();
    let mut y = vec![0.0; 1];
    let mut idx = vec![9u32; 1];
    pool::maxpool_forward(
        &x.data,
        x.dims(),
        pool::Window {
            k: 3,
            stride: 2,
            pad: 1,
        },
        &mut y,
        Some(&mut idx),
    );
    assert_eq!(y, vec![-5.0], "padding must not win over negative inputs");
    assert_eq!(idx, vec![0], "the first of equal maxima wins");
}

#[test]
fn nearest_upsample_matches_candle() {
    for (n, h, w, c, s) in [(1, 3, 5, 2, 2), (2, 4, 4, 3, 2), (1, 2, 3, 1, 3)] {
        let x = randn(n, h, w, c, 7);
        let mut y = vec![0.0; n * h * s * w * s * c];
        upsample::nearest_forward(&x.data, n, h, w, c, s, &mut y);
        let xv = Var::from_tensor(&to_candle(&x)).unwrap();
        let yc = xv.upsample_nearest2d(h * s, w * s).unwrap();
        assert_close("nearest forward", &y, &from_candle(&yc).data, 0.0);
        let gy = randn(n, h * s, w * s, c, 8);
        let grads = (yc * to_candle(&gy))
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let mut gx = vec![0.0; x.len()];
        upsample::nearest_backward(&gy.data, n, h, w, c, s, &mut gx);
        assert_close(
            "nearest backward",
            &gx,
            &from_candle(grads.get(&xv).unwrap()).data,
            TOL,
        );
    }
}

#[test]
fn bilinear_upsample_matches_candle_and_exact_jacobian() {
    for (n, h, w, c, ho, wo) in [(1, 3, 5, 2, 6, 10), (2, 4, 4, 3, 8, 8), (1, 5, 3, 2, 7, 4)] {
        let x = randn(n, h, w, c, 9);
        let mut y = vec![0.0; n * ho * wo * c];
        upsample::bilinear_forward(&x.data, x.dims(), (ho, wo), &mut y);
        let yc = to_candle(&x).upsample_bilinear2d(ho, wo, false).unwrap();
        assert_close(
            &format!("bilinear forward {h}x{w}->{ho}x{wo}"),
            &y,
            &from_candle(&yc).data,
            TOL,
        );
        // The op is linear: column j of the Jacobian is the output for the unit input e_j.
        let gy = randn(n, ho, wo, c, 10);
        let mut gx = vec![0.0; x.len()];
        upsample::bilinear_backward(&gy.data, Nhwc { n, h, w, c }, (ho, wo), &mut gx);
        let mut jac = vec![0f32; x.len()];
        let mut e = vec![0f32; x.len()];
        let mut out = vec![0f32; y.len()];
        for (j, v) in jac.iter_mut().enumerate() {
            e[j] = 1.0;
            upsample::bilinear_forward(&e, Nhwc { n, h, w, c }, (ho, wo), &mut out);
            *v = out
                .iter()
                .zip(&gy.data)
                .map(|(a, b)| *a as f64 * *b as f64)
                .sum::<f64>() as f32;
            e[j] = 0.0;
        }
        assert_close("bilinear backward vs Jacobian", &gx, &jac, TOL);
    }
}

#[test]
fn channel_stats_are_accurate_with_large_offsets() {
    // One-pass f64 moments stay accurate when the mean dwarfs the spread.
    let c = 3;
    let x: Vec<f32> = (0..3000)
        .map(|i| 1000.0 + ((i * 7919) % 13) as f32 * 0.01)
        .collect();
    let (mean, var) = bn::channel_stats(&x, c);
    for ch in 0..c {
        let vals: Vec<f64> = x.iter().skip(ch).step_by(c).map(|v| *v as f64).collect();
        let m = vals.iter().sum::<f64>() / vals.len() as f64;
        let v = vals.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / vals.len() as f64;
        assert!((mean[ch] as f64 - m).abs() < 1e-3);
        assert!(
            (var[ch] as f64 - v).abs() / v < 1e-3,
            "var {} vs {v}",
            var[ch]
        );
    }
}
