//! The whole network against a candle re-implementation built from our state dict:
//! training forward, every parameter gradient, and folded inference.

mod common;

use candle_core::{DType, Device, Tensor as CT, Var};
use common::*;
use densebody_net::layers::hwio_to_oihw;
use densebody_net::net::Module;
use densebody_net::weights::StateValue;
use densebody_net::{Adam, DenseBodyNet, NetConfig, Tensor, UpsampleMode};
use std::collections::HashMap;

struct Ref {
    vars: HashMap<String, Var>,
    consts: HashMap<String, CT>,
    /// ReLU decisions of our forward, by module name. A pre-activation within
    /// rounding of 0 can fall on either side in f32 vs f64, and one flipped unit
    /// changes every upstream gradient; using our decisions keeps the comparison
    /// about the arithmetic (the masks are piecewise constant, so gradients through
    /// `x * mask` are exactly ReLU's).
    masks: HashMap<String, CT>,
}

fn mask_of(t: &Tensor) -> CT {
    let m: Vec<f64> = t
        .to_nchw()
        .iter()
        .map(|v| if *v > 0.0 { 1.0 } else { 0.0 })
        .collect();
    CT::from_vec(m, (t.n, t.c, t.h, t.w), &Device::Cpu).unwrap()
}

/// Our ReLU decisions after a training forward.
fn masks(net: &DenseBodyNet) -> HashMap<String, CT> {
    let mut m = HashMap::new();
    m.insert("encoder.bn1".to_string(), mask_of(&net.stem_bn.out));
    for (i, b) in net.blocks.iter().enumerate() {
        let p = format!("encoder.layer{}.{}", i / 2 + 1, i % 2);
        m.insert(format!("{p}.bn1"), mask_of(&b.bn1.out));
        m.insert(p, mask_of(&b.out));
    }
    for (s, d) in net.decoder.iter().enumerate() {
        m.insert(format!("decoder.{}", 4 * s + 2), mask_of(&d.bn.out));
    }
    m
}

impl Ref {
    fn new(net: &DenseBodyNet) -> Self {
        let mut vars = HashMap::new();
        let mut consts = HashMap::new();
        for (name, v) in net.state_dict() {
            if let StateValue::F32 { shape, data } = v {
                // The reference runs in f64 so that only our f32 error is measured.
                let t = CT::from_vec(data, shape, &Device::Cpu)
                    .unwrap()
                    .to_dtype(DType::F64)
                    .unwrap();
                if name.ends_with("running_mean") || name.ends_with("running_var") {
                    consts.insert(name, t);
                } else {
                    vars.insert(name, Var::from_tensor(&t).unwrap());
                }
            }
        }
        Ref {
            vars,
            consts,
            masks: HashMap::new(),
        }
    }

    fn relu(&self, x: &CT, name: &str) -> CT {
        match self.masks.get(name) {
            Some(m) => (x * m).unwrap(),
            None => x.relu().unwrap(),
        }
    }

    fn conv(&self, x: &CT, name: &str, stride: usize, pad: usize) -> CT {
        let y = x
            .conv2d(&self.vars[&format!("{name}.weight")], pad, stride, 1, 1)
            .unwrap();
        match self.vars.get(&format!("{name}.bias")) {
            Some(b) => y.broadcast_add(&b.reshape((1, (), 1, 1)).unwrap()).unwrap(),
            None => y,
        }
    }

    fn bn(&self, x: &CT, name: &str, train: bool, relu: bool) -> CT {
        let (mean, var) = if train {
            let m = x.mean_keepdim((0, 2, 3)).unwrap();
            let v = x
                .broadcast_sub(&m)
                .unwrap()
                .sqr()
                .unwrap()
                .mean_keepdim((0, 2, 3))
                .unwrap();
            (m, v)
        } else {
            let r = |s: &str| {
                self.consts[&format!("{name}.{s}")]
                    .reshape((1, (), 1, 1))
                    .unwrap()
            };
            (r("running_mean"), r("running_var"))
        };
        let g = self.vars[&format!("{name}.weight")]
            .reshape((1, (), 1, 1))
            .unwrap();
        let b = self.vars[&format!("{name}.bias")]
            .reshape((1, (), 1, 1))
            .unwrap();
        let y = x
            .broadcast_sub(&mean)
            .unwrap()
            .broadcast_div(&(var + 1e-5).unwrap().sqrt().unwrap())
            .unwrap()
            .broadcast_mul(&g)
            .unwrap()
            .broadcast_add(&b)
            .unwrap();
        if relu {
            self.relu(&y, name)
        } else {
            y
        }
    }

    /// 3x3 / 2 / pad 1 max-pool as a maximum of 9 shifted, subsampled views (candle's
    /// own max-pool has neither padding nor this backward).
    fn maxpool(x: &CT) -> CT {
        let (n, c, h, w) = x.dims4().unwrap();
        let padrow = CT::full(-1e30f64, (n, c, 1, w), &Device::Cpu).unwrap();
        let xp = CT::cat(&[&padrow, x, &padrow], 2).unwrap();
        let padcol = CT::full(-1e30f64, (n, c, h + 2, 1), &Device::Cpu).unwrap();
        let xp = CT::cat(&[&padcol, &xp, &padcol], 3).unwrap();
        let (ho, wo) = (h / 2, w / 2);
        let mut out: Option<CT> = None;
        for ki in 0..3 {
            let r = xp
                .narrow(2, ki, 2 * ho)
                .unwrap()
                .reshape((n, c, ho, 2, w + 2))
                .unwrap()
                .narrow(3, 0, 1)
                .unwrap()
                .squeeze(3)
                .unwrap();
            for kj in 0..3 {
                let s = r
                    .narrow(3, kj, 2 * wo)
                    .unwrap()
                    .reshape((n, c, ho, wo, 2))
                    .unwrap()
                    .narrow(4, 0, 1)
                    .unwrap()
                    .squeeze(4)
                    .unwrap();
                out = Some(match out {
                    None => s,
                    Some(o) => o.maximum(&s).unwrap(),
                });
            }
        }
        out.unwrap()
    }

    fn forward(&self, x: &CT, train: bool) -> CT {
        let mut y = self.bn(
            &self.conv(x, "encoder.conv1", 2, 3),
            "encoder.bn1",
            train,
            true,
        );
        y = Self::maxpool(&y);
        for (l, s) in [(1, 1), (2, 2), (3, 2), (4, 2)] {
            for j in 0..2 {
                let p = format!("encoder.layer{l}.{j}");
                let st = if j == 0 { s } else { 1 };
                let a = self.bn(
                    &self.conv(&y, &format!("{p}.conv1"), st, 1),
                    &format!("{p}.bn1"),
                    train,
                    true,
                );
                let b = self.bn(
                    &self.conv(&a, &format!("{p}.conv2"), 1, 1),
                    &format!("{p}.bn2"),
                    train,
                    false,
                );
                let sc = if self.vars.contains_key(&format!("{p}.downsample.0.weight")) {
                    self.bn(
                        &self.conv(&y, &format!("{p}.downsample.0"), st, 0),
                        &format!("{p}.downsample.1"),
                        train,
                        false,
                    )
                } else {
                    y.clone()
                };
                y = self.relu(&(b + sc).unwrap(), &p);
            }
        }
        for s in 0..5 {
            let (_, _, h, w) = y.dims4().unwrap();
            let u = y.upsample_nearest2d(2 * h, 2 * w).unwrap();
            y = self.bn(
                &self.conv(&u, &format!("decoder.{}", 4 * s + 1), 1, 1),
                &format!("decoder.{}", 4 * s + 2),
                train,
                true,
            );
        }
        self.conv(&y, "decoder.20", 1, 1)
    }
}

fn check_net(n: usize, h: usize, w: usize, seed: u64) {
    let mut net = DenseBodyNet::new(
        NetConfig {
            resolution: 64,
            upsample: UpsampleMode::Nearest,
            ..Default::default()
        },
        seed,
    )
    .unwrap();
    let x = randn(n, h, w, 3, seed + 1);
    let mut r = Ref::new(&net);
    let y = net.forward_train(&x).unwrap().clone();
    r.masks = masks(&net);
    assert_eq!(y.shape(), (n, h, w, 3));
    let yc = r.forward(&to_candle(&x).to_dtype(DType::F64).unwrap(), true);
    assert_close(
        "net forward (train)",
        &y.data,
        &from_candle(&yc.to_dtype(DType::F32).unwrap()).data,
        1e-4,
    );

    let gy = randn(n, h, w, 3, seed + 2);
    let grads = (yc * to_candle(&gy).to_dtype(DType::F64).unwrap())
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    net.zero_grad();
    net.backward(&gy).unwrap();
    let mut checked = 0;
    let mut failures = Vec::new();
    for (name, m) in net.modules() {
        let mut pairs: Vec<(String, Vec<f32>)> = Vec::new();
        match m {
            Module::Conv(c) => {
                pairs.push((
                    format!("{name}.weight"),
                    hwio_to_oihw(&c.weight.grad, c.cout, c.cin, c.k),
                ));
                if let Some(b) = &c.bias {
                    pairs.push((format!("{name}.bias"), b.grad.clone()));
                }
            }
            Module::Bn(b) => {
                pairs.push((format!("{name}.weight"), b.gamma.grad.clone()));
                pairs.push((format!("{name}.bias"), b.beta.grad.clone()));
            }
        }
        for (pn, ours) in pairs {
            let want = flat(
                &grads
                    .get(&r.vars[&pn])
                    .unwrap()
                    .to_dtype(DType::F32)
                    .unwrap(),
            );
            // BN before a BN-normalised layer has near-zero true gradients in places;
            // compare relative to the tensor's largest gradient.
            let e = rel_err(&ours, &want);
            if e > 2e-4 {
                failures.push(format!("grad of {pn}: relative error {e:e}"));
            }
            checked += 1;
        }
    }
    assert!(
        failures.is_empty(),
        "gradient mismatches:\n{}",
        failures.join("\n")
    );
    // 26 conv weights + head bias + 25 BNs x (weight, bias).
    assert_eq!(checked, 77, "every parameter tensor is checked");

    // Inference with running statistics (updated by two more training forwards).
    net.forward_train(&randn(n, h, w, 3, seed + 3)).unwrap();
    let r2 = Ref::new(&net);
    let yi = net.infer(&x).unwrap();
    let yc = r2.forward(&to_candle(&x).to_dtype(DType::F64).unwrap(), false);
    assert_close(
        "net inference (folded BN)",
        &yi.data,
        &from_candle(&yc.to_dtype(DType::F32).unwrap()).data,
        1e-4,
    );
}

#[test]
fn net_matches_candle_batch2_square() {
    check_net(2, 64, 64, 1);
}

#[test]
fn net_matches_candle_batch1_non_square() {
    check_net(1, 64, 96, 2);
}

#[test]
fn net_rejects_bad_shapes_and_order() {
    let mut net = DenseBodyNet::new(
        NetConfig {
            resolution: 64,
            ..Default::default()
        },
        0,
    )
    .unwrap();
    assert!(
        net.backward(&Tensor::zeros(1, 64, 64, 3)).is_err(),
        "backward before forward"
    );
    assert!(
        net.forward_train(&Tensor::zeros(1, 60, 64, 3)).is_err(),
        "not a multiple of 32"
    );
    assert!(
        net.forward_train(&Tensor::zeros(1, 64, 64, 4)).is_err(),
        "4 channels"
    );
    assert!(net.infer(&Tensor::zeros(1, 48, 64, 3)).is_err());
    net.forward_train(&Tensor::zeros(1, 64, 64, 3)).unwrap();
    assert!(
        net.backward(&Tensor::zeros(1, 32, 32, 3)).is_err(),
        "wrong gradient shape"
    );
    assert!(DenseBodyNet::new(
        NetConfig {
            resolution: 100,
            ..Default::default()
        },
        0
    )
    .is_err());
}

#[test]
fn adam_reduces_a_regression_loss() {
    let mut net = DenseBodyNet::new(
        NetConfig {
            resolution: 32,
            ..Default::default()
        },
        5,
    )
    .unwrap();
    let x = randn(4, 32, 32, 3, 6);
    let t = randn(4, 32, 32, 3, 7);
    let mut adam = Adam::new(1e-3);
    let mut losses = vec![];
    for _ in 0..15 {
        net.zero_grad();
        let y = net.forward_train(&x).unwrap();
        let nel = y.len() as f32;
        let g: Vec<f32> = y
            .data
            .iter()
            .zip(&t.data)
            .map(|(a, b)| 2.0 * (a - b) / nel)
            .collect();
        losses.push(
            y.data
                .iter()
                .zip(&t.data)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f32>()
                / nel,
        );
        let g = Tensor::from_vec(4, 32, 32, 3, g).unwrap();
        net.backward(&g).unwrap();
        adam.step(&mut net.params_and_grads()).unwrap();
    }
    assert!(
        losses[14] < 0.7 * losses[0],
        "loss did not drop: {losses:?}"
    );
    // A parameter list of another shape is refused.
    let mut other = DenseBodyNet::new(
        NetConfig {
            resolution: 32,
            upsample: UpsampleMode::Bilinear,
            ..Default::default()
        },
        5,
    )
    .unwrap();
    let mut ps = other.params_and_grads();
    ps.pop();
    assert!(adam.step(&mut ps).is_err());
}

/// The shipped default weights through the folded fast path (every kernel the
/// product runs: the direct encoder convs, with f16 panels for the deep layers on
/// AVX-512 machines, upconv decoder, direct head) agree with the f64 candle reference.
#[test]
fn shipped_weights_infer_like_the_reference() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/weights/densebody_default.safetensors");
    if !path.is_file() {
        eprintln!("skipped: {} is not there", path.display());
        return;
    }
    let net = DenseBodyNet::load(&path).unwrap();
    // As many input channels as the weights see (21 for RGB + pose evidence).
    let c = net.cfg.input.channels();
    for (n, h, w) in [(1, 64, 96), (2, 64, 64)] {
        let x = randn(n, h, w, c, 11);
        let y = net.infer(&x).unwrap();
        let yc = Ref::new(&net).forward(&to_candle(&x).to_dtype(DType::F64).unwrap(), false);
        assert_close(
            &format!("shipped weights, {n}x{h}x{w}"),
            &y.data,
            &from_candle(&yc.to_dtype(DType::F32).unwrap()).data,
            1e-4,
        );
    }
}
