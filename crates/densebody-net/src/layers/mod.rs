//! Stateful layers of the fast path. Each owns its parameters (with gradients), its
//! output buffer and whatever its backward needs; buffers are reused across steps.
//! `forward` writes `self.out`; `backward` takes the layer's input (kept by the
//! caller: it is the previous layer's `out`) and accumulates parameter gradients.

mod block;

pub use block::BasicBlock;

use crate::kernels::{bn, conv, pool, upsample};
use crate::tensor::Tensor;
use crate::NetError;
use conv::{ConvGeom, Epilogue, Workspace};

pub use crate::kernels::conv::ConvSpec;
use rand::Rng;
use rand_distr::{Distribution, Normal, Uniform};

/// A trainable parameter and its accumulated gradient (same layout).
#[derive(Clone, Debug, Default)]
pub struct Param {
    pub data: Vec<f32>,
    pub grad: Vec<f32>,
}

impl Param {
    pub fn new(data: Vec<f32>) -> Self {
        let grad = vec![0.0; data.len()];
        Param { data, grad }
    }
    pub fn zero_grad(&mut self) {
        self.grad.fill(0.0);
    }
}

/// A named mutable parameter, as handed to optimisers.
pub type NamedParam<'a> = (String, &'a mut Param);

/// 2-D convolution, weights kept HWIO (`K x Cout`), optionally preceded by a fused
/// nearest-neighbour upsampling of its input by `up`.
#[derive(Clone, Debug)]
pub struct Conv2d {
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
    pub up: usize,
    pub weight: Param,
    pub bias: Option<Param>,
    pub out: Tensor,
}

impl Conv2d {
    /// A convolution with weights drawn from `rng`: Kaiming-normal (fan-out, ReLU gain)
    /// as torchvision does for BN-followed convs, or PyTorch's default uniform bound
    /// `1/sqrt(fan_in)` when it has a bias (the output head).
    pub fn new(spec: ConvSpec, bias: bool, rng: &mut impl Rng) -> Self {
        let ConvSpec {
            cin,
            cout,
            k,
            stride,
            pad,
            up,
        } = spec;
        let n = k * k * cin * cout;
        let (weight, b) = if bias {
            let bound = 1.0 / ((cin * k * k) as f32).sqrt();
            let u = Uniform::new_inclusive(-bound, bound).expect("valid bound");
            let w: Vec<f32> = (0..n).map(|_| u.sample(rng)).collect();
            let b: Vec<f32> = (0..cout).map(|_| u.sample(rng)).collect();
            (w, Some(Param::new(b)))
        } else {
            let std = (2.0 / (cout * k * k) as f32).sqrt();
            let d = Normal::new(0.0, std).expect("valid std");
            ((0..n).map(|_| d.sample(rng)).collect(), None)
        };
        Conv2d {
            cin,
            cout,
            k,
            stride,
            pad,
            up,
            weight: Param::new(weight),
            bias: b,
            out: Tensor::default(),
        }
    }

    /// The layer's shape.
    pub fn spec(&self) -> ConvSpec {
        ConvSpec {
            cin: self.cin,
            cout: self.cout,
            k: self.k,
            stride: self.stride,
            pad: self.pad,
            up: self.up,
        }
    }

    /// The geometry for input `x`.
    pub fn geom(&self, x: &Tensor) -> Result<ConvGeom, NetError> {
        if x.c != self.cin {
            return Err(NetError::Shape(format!(
                "conv expects {} input channels, got {}",
                self.cin, x.c
            )));
        }
        ConvGeom::new(x.n, x.h, x.w, self.spec()).ok_or_else(|| {
            NetError::Shape(format!(
                "{}x{} input is too small for a {}x{} kernel",
                x.h, x.w, self.k, self.k
            ))
        })
    }

    /// `self.out = conv(x) (+ bias)`.
    pub fn forward(&mut self, x: &Tensor, ws: &mut Workspace) -> Result<(), NetError> {
        let g = self.geom(x)?;
        self.out.resize(g.n, g.ho, g.wo, g.cout);
        let ep = Epilogue {
            bias: self.bias.as_ref().map(|b| b.data.as_slice()),
            ..Default::default()
        };
        conv::conv_forward(&g, &x.data, &self.weight.data, &ep, &mut self.out.data, ws);
        Ok(())
    }

    /// Accumulates weight (and bias) gradients; writes the input gradient if asked.
    pub fn backward(
        &mut self,
        x: &Tensor,
        gy: &Tensor,
        gx: Option<&mut Tensor>,
        ws: &mut Workspace,
    ) -> Result<(), NetError> {
        let g = self.geom(x)?;
        if gy.shape() != (g.n, g.ho, g.wo, g.cout) {
            return Err(NetError::Shape(
                "conv output gradient has the wrong shape".into(),
            ));
        }
        let gx = gx.map(|t| {
            t.resize(x.n, x.h, x.w, x.c);
            t.data.as_mut_slice()
        });
        let gb = self.bias.as_mut().map(|b| b.grad.as_mut_slice());
        let grads = conv::ConvGrads {
            gw: &mut self.weight.grad,
            gb,
            gx,
        };
        conv::conv_backward(&g, &x.data, &self.weight.data, &gy.data, grads, ws);
        Ok(())
    }

    /// PyTorch's OIHW weight shape.
    pub fn torch_shape(&self) -> Vec<usize> {
        vec![self.cout, self.cin, self.k, self.k]
    }

    /// The weights in PyTorch's OIHW order.
    pub fn weight_oihw(&self) -> Vec<f32> {
        hwio_to_oihw(&self.weight.data, self.cout, self.cin, self.k)
    }

    /// Sets the weights from PyTorch's OIHW order.
    pub fn set_weight_oihw(&mut self, w: &[f32]) -> Result<(), NetError> {
        if w.len() != self.weight.data.len() {
            return Err(NetError::Shape(format!(
                "conv weight needs {} values, got {}",
                self.weight.data.len(),
                w.len()
            )));
        }
        let (co, ci, k) = (self.cout, self.cin, self.k);
        for o in 0..co {
            for i in 0..ci {
                for kk in 0..k * k {
                    self.weight.data[(kk * ci + i) * co + o] = w[(o * ci + i) * k * k + kk];
                }
            }
        }
        Ok(())
    }

    pub fn params_mut<'a>(&'a mut self, prefix: &str, out: &mut Vec<NamedParam<'a>>) {
        out.push((format!("{prefix}.weight"), &mut self.weight));
        if let Some(b) = self.bias.as_mut() {
            out.push((format!("{prefix}.bias"), b));
        }
    }
}

/// `HxWxC nN` for profiles.
pub(crate) fn shape_label(x: &Tensor) -> String {
    format!("{}x{}x{} n{}", x.h, x.w, x.c, x.n)
}

/// HWIO (`K x Cout`) to OIHW.
pub fn hwio_to_oihw(w: &[f32], co: usize, ci: usize, k: usize) -> Vec<f32> {
    let mut o_ = vec![0.0; w.len()];
    for o in 0..co {
        for i in 0..ci {
            for kk in 0..k * k {
                o_[(o * ci + i) * k * k + kk] = w[(kk * ci + i) * co + o];
            }
        }
    }
    o_
}

/// Batch normalisation (PyTorch defaults: eps 1e-5, momentum 0.1) with optional ReLU.
#[derive(Clone, Debug)]
pub struct BatchNorm2d {
    pub gamma: Param,
    pub beta: Param,
    pub running_mean: Vec<f32>,
    pub running_var: Vec<f32>,
    pub num_batches_tracked: i64,
    pub eps: f32,
    pub momentum: f32,
    pub relu: bool,
    pub out: Tensor,
    mean: Vec<f32>,
    invstd: Vec<f32>,
}

impl BatchNorm2d {
    pub fn new(c: usize, relu: bool) -> Self {
        BatchNorm2d {
            gamma: Param::new(vec![1.0; c]),
            beta: Param::new(vec![0.0; c]),
            running_mean: vec![0.0; c],
            running_var: vec![1.0; c],
            num_batches_tracked: 0,
            eps: 1e-5,
            momentum: 0.1,
            relu,
            out: Tensor::default(),
            mean: vec![],
            invstd: vec![],
        }
    }

    pub fn channels(&self) -> usize {
        self.gamma.data.len()
    }

    /// Training forward (batch statistics; updates the running statistics).
    pub fn forward_train(&mut self, x: &Tensor) -> Result<(), NetError> {
        if x.c != self.channels() {
            return Err(NetError::Shape(format!(
                "batch norm expects {} channels, got {}",
                self.channels(),
                x.c
            )));
        }
        let _t = crate::profile::scope(|| (format!("bn fwd {}", shape_label(x)), 0.0));
        self.out.resize(x.n, x.h, x.w, x.c);
        let (mean, invstd, var) = bn::bn_train_forward(
            &x.data,
            &mut self.out.data,
            &self.gamma.data,
            &self.beta.data,
            self.eps,
            self.relu,
        );
        let m = (x.n * x.h * x.w) as f32;
        let unbias = if m > 1.0 { m / (m - 1.0) } else { 1.0 };
        for c in 0..mean.len() {
            self.running_mean[c] =
                (1.0 - self.momentum) * self.running_mean[c] + self.momentum * mean[c];
            self.running_var[c] =
                (1.0 - self.momentum) * self.running_var[c] + self.momentum * var[c] * unbias;
        }
        self.num_batches_tracked += 1;
        self.mean = mean;
        self.invstd = invstd;
        Ok(())
    }

    /// Backward of the last `forward_train`; `x` is the input it was given.
    pub fn backward(&mut self, x: &Tensor, gy: &Tensor, gx: &mut Tensor) -> Result<(), NetError> {
        if gy.shape() != x.shape() || self.out.shape() != x.shape() || self.mean.len() != x.c {
            return Err(NetError::Shape(
                "batch norm backward without a matching forward".into(),
            ));
        }
        let _t = crate::profile::scope(|| (format!("bn bwd {}", shape_label(x)), 0.0));
        gx.resize(x.n, x.h, x.w, x.c);
        let saved = bn::Saved {
            gamma: &self.gamma.data,
            mean: &self.mean,
            invstd: &self.invstd,
        };
        let grads = bn::BnGrads {
            gx: &mut gx.data,
            ggamma: &mut self.gamma.grad,
            gbeta: &mut self.beta.grad,
        };
        bn::bn_train_backward(&x.data, &self.out.data, &gy.data, saved, self.relu, grads);
        Ok(())
    }

    /// Inference affine map from the running statistics: `y = x * scale + shift`.
    pub fn fold(&self) -> (Vec<f32>, Vec<f32>) {
        let scale: Vec<f32> = self
            .gamma
            .data
            .iter()
            .zip(&self.running_var)
            .map(|(g, v)| g / (v + self.eps).sqrt())
            .collect();
        let shift = self
            .beta
            .data
            .iter()
            .zip(&self.running_mean)
            .zip(&scale)
            .map(|((b, m), s)| b - m * s)
            .collect();
        (scale, shift)
    }

    pub fn params_mut<'a>(&'a mut self, prefix: &str, out: &mut Vec<NamedParam<'a>>) {
        out.push((format!("{prefix}.weight"), &mut self.gamma));
        out.push((format!("{prefix}.bias"), &mut self.beta));
    }
}

/// Max pooling that remembers its argmax for backward.
#[derive(Clone, Debug)]
pub struct MaxPool2d {
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
    pub out: Tensor,
    idx: Vec<u32>,
}

impl MaxPool2d {
    pub fn new(k: usize, stride: usize, pad: usize) -> Self {
        MaxPool2d {
            k,
            stride,
            pad,
            out: Tensor::default(),
            idx: vec![],
        }
    }

    pub fn out_size(&self, h: usize, w: usize) -> Result<(usize, usize), NetError> {
        match (
            pool::pool_out(h, self.k, self.stride, self.pad),
            pool::pool_out(w, self.k, self.stride, self.pad),
        ) {
            (Some(a), Some(b)) => Ok((a, b)),
            _ => Err(NetError::Shape(format!(
                "{h}x{w} input is too small for max pooling"
            ))),
        }
    }

    pub fn forward(&mut self, x: &Tensor) -> Result<(), NetError> {
        let _t = crate::profile::scope(|| (format!("pool fwd {}", shape_label(x)), 0.0));
        let (ho, wo) = self.out_size(x.h, x.w)?;
        self.out.resize(x.n, ho, wo, x.c);
        self.idx.resize(self.out.len(), 0);
        let window = pool::Window {
            k: self.k,
            stride: self.stride,
            pad: self.pad,
        };
        pool::maxpool_forward(
            &x.data,
            x.dims(),
            window,
            &mut self.out.data,
            Some(&mut self.idx),
        );
        Ok(())
    }

    pub fn backward(&self, x: &Tensor, gy: &Tensor, gx: &mut Tensor) -> Result<(), NetError> {
        if gy.shape() != self.out.shape() || self.idx.len() != gy.len() {
            return Err(NetError::Shape(
                "max-pool backward without a matching forward".into(),
            ));
        }
        let _t = crate::profile::scope(|| (format!("pool bwd {}", shape_label(x)), 0.0));
        gx.resize(x.n, x.h, x.w, x.c);
        pool::maxpool_backward(&gy.data, &self.idx, x.n, x.h * x.w * x.c, &mut gx.data);
        Ok(())
    }
}

/// How the decoder upsamples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpsampleMode {
    Nearest,
    Bilinear,
}

/// Upsampling by an integer factor (used standalone for bilinear; nearest is usually
/// fused into the following convolution).
#[derive(Clone, Debug)]
pub struct Upsample {
    pub mode: UpsampleMode,
    pub factor: usize,
    pub out: Tensor,
}

impl Upsample {
    pub fn new(mode: UpsampleMode, factor: usize) -> Self {
        Upsample {
            mode,
            factor,
            out: Tensor::default(),
        }
    }

    pub fn forward(&mut self, x: &Tensor) -> Result<(), NetError> {
        let (ho, wo) = (x.h * self.factor, x.w * self.factor);
        self.out.resize(x.n, ho, wo, x.c);
        match self.mode {
            UpsampleMode::Nearest => upsample::nearest_forward(
                &x.data,
                x.n,
                x.h,
                x.w,
                x.c,
                self.factor,
                &mut self.out.data,
            ),
            UpsampleMode::Bilinear => {
                upsample::bilinear_forward(&x.data, x.dims(), (ho, wo), &mut self.out.data)
            }
        }
        Ok(())
    }

    pub fn backward(&self, x: &Tensor, gy: &Tensor, gx: &mut Tensor) -> Result<(), NetError> {
        let (ho, wo) = (x.h * self.factor, x.w * self.factor);
        if gy.shape() != (x.n, ho, wo, x.c) {
            return Err(NetError::Shape(
                "upsample gradient has the wrong shape".into(),
            ));
        }
        gx.resize(x.n, x.h, x.w, x.c);
        match self.mode {
            UpsampleMode::Nearest => {
                upsample::nearest_backward(&gy.data, x.n, x.h, x.w, x.c, self.factor, &mut gx.data)
            }
            UpsampleMode::Bilinear => {
                upsample::bilinear_backward(&gy.data, x.dims(), (ho, wo), &mut gx.data)
            }
        }
        Ok(())
    }
}
