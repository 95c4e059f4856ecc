//! Shared helpers: random NHWC tensors, candle conversions, relative comparison.
#![allow(dead_code)]

use candle_core::{Device, Tensor as CT};
use densebody_net::Tensor;
use rand::{Rng, SeedableRng};

pub fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
    rand_chacha::ChaCha8Rng::seed_from_u64(seed)
}

pub fn randn(n: usize, h: usize, w: usize, c: usize, seed: u64) -> Tensor {
    let mut r = rng(seed);
    let data = (0..n * h * w * c)
        .map(|_| r.random_range(-1.0f32..1.0))
        .collect();
    Tensor::from_vec(n, h, w, c, data).unwrap()
}

pub fn randv(len: usize, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    (0..len).map(|_| r.random_range(-1.0f32..1.0)).collect()
}

/// NHWC -> candle NCHW.
pub fn to_candle(t: &Tensor) -> CT {
    CT::from_vec(t.to_nchw(), (t.n, t.c, t.h, t.w), &Device::Cpu).unwrap()
}

/// candle NCHW -> NHWC.
pub fn from_candle(t: &CT) -> Tensor {
    let (n, c, h, w) = t.dims4().unwrap();
    let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
    Tensor::from_nchw(n, c, h, w, &v).unwrap()
}

pub fn flat(t: &CT) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

/// max |a - b| / max |b| (norm-wise relative error).
pub fn rel_err(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-20);
    a.iter().zip(b).fold(0f32, |m, (x, y)| m.max((x - y).abs())) / scale
}

#[track_caller]
pub fn assert_close(what: &str, a: &[f32], b: &[f32], tol: f32) {
    let e = rel_err(a, b);
    assert!(e <= tol, "{what}: relative error {e:e} > {tol:e}");
}
