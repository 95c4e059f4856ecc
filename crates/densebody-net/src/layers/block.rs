//! The ResNet basic block: conv3x3-BN-ReLU-conv3x3-BN + shortcut, ReLU.

use super::{BatchNorm2d, Conv2d, ConvSpec, NamedParam};
use crate::kernels::conv::Workspace;
use crate::kernels::par;
use crate::tensor::Tensor;
use crate::NetError;
use rand::Rng;

/// torchvision's `BasicBlock` (expansion 1).
#[derive(Clone, Debug)]
pub struct BasicBlock {
    pub conv1: Conv2d,
    pub bn1: BatchNorm2d,
    pub conv2: Conv2d,
    pub bn2: BatchNorm2d,
    /// 1x1 strided conv + BN when the shape changes.
    pub down: Option<(Conv2d, BatchNorm2d)>,
    pub out: Tensor,
    g_sum: Tensor,
    g_a: Tensor,
    g_b: Tensor,
    g_c: Tensor,
}

impl BasicBlock {
    pub fn new(cin: usize, cout: usize, stride: usize, rng: &mut impl Rng) -> Self {
        let down = (stride != 1 || cin != cout).then(|| {
            (
                Conv2d::new(
                    ConvSpec {
                        cin,
                        cout,
                        k: 1,
                        stride,
                        pad: 0,
                        up: 1,
                    },
                    false,
                    rng,
                ),
                BatchNorm2d::new(cout, false),
            )
        });
        BasicBlock {
            conv1: Conv2d::new(
                ConvSpec {
                    cin,
                    cout,
                    k: 3,
                    stride,
                    pad: 1,
                    up: 1,
                },
                false,
                rng,
            ),
            bn1: BatchNorm2d::new(cout, true),
            conv2: Conv2d::new(
                ConvSpec {
                    cin: cout,
                    cout,
                    k: 3,
                    stride: 1,
                    pad: 1,
                    up: 1,
                },
                false,
                rng,
            ),
            bn2: BatchNorm2d::new(cout, false),
            down,
            out: Tensor::default(),
            g_sum: Tensor::default(),
            g_a: Tensor::default(),
            g_b: Tensor::default(),
            g_c: Tensor::default(),
        }
    }

    /// Training forward into `self.out`.
    pub fn forward_train(&mut self, x: &Tensor, ws: &mut Workspace) -> Result<(), NetError> {
        self.conv1.forward(x, ws)?;
        self.bn1.forward_train(&self.conv1.out)?;
        self.conv2.forward(&self.bn1.out, ws)?;
        self.bn2.forward_train(&self.conv2.out)?;
        let sc: &Tensor = match self.down.as_mut() {
            Some((c, b)) => {
                c.forward(x, ws)?;
                b.forward_train(&c.out)?;
                &b.out
            }
            None => x,
        };
        if sc.shape() != self.bn2.out.shape() {
            return Err(NetError::Shape("residual shapes differ".into()));
        }
        let _t = crate::profile::scope(|| (format!("add+relu {}", super::shape_label(x)), 0.0));
        let y = &self.bn2.out;
        self.out.resize(y.n, y.h, y.w, y.c);
        self.out.data.copy_from_slice(&y.data);
        par::zip_inplace(&mut self.out.data, &sc.data, |a, b| (a + b).max(0.0));
        Ok(())
    }

    /// Backward; `x` is the input of the last forward, `gx` receives its gradient.
    pub fn backward(
        &mut self,
        x: &Tensor,
        gy: &Tensor,
        gx: &mut Tensor,
        ws: &mut Workspace,
    ) -> Result<(), NetError> {
        if gy.shape() != self.out.shape() {
            return Err(NetError::Shape("block gradient has the wrong shape".into()));
        }
        let (n, h, w, c) = gy.shape();
        let t = crate::profile::scope(|| (format!("relu bwd {}", super::shape_label(gy)), 0.0));
        self.g_sum.resize(n, h, w, c);
        // Through the final ReLU.
        self.g_sum.data.copy_from_slice(&gy.data);
        par::zip_inplace(&mut self.g_sum.data, &self.out.data, |g, y| {
            if y > 0.0 {
                g
            } else {
                0.0
            }
        });
        drop(t);
        self.bn2
            .backward(&self.conv2.out, &self.g_sum, &mut self.g_a)?;
        self.conv2
            .backward(&self.bn1.out, &self.g_a, Some(&mut self.g_b), ws)?;
        self.bn1
            .backward(&self.conv1.out, &self.g_b, &mut self.g_c)?;
        self.conv1.backward(x, &self.g_c, Some(gx), ws)?;
        match self.down.as_mut() {
            Some((dc, db)) => {
                db.backward(&dc.out, &self.g_sum, &mut self.g_a)?;
                dc.backward(x, &self.g_a, Some(&mut self.g_b), ws)?;
                let _t =
                    crate::profile::scope(|| (format!("grad add {}", super::shape_label(x)), 0.0));
                par::zip_inplace(&mut gx.data, &self.g_b.data, |a, b| a + b);
            }
            None => {
                let _t =
                    crate::profile::scope(|| (format!("grad add {}", super::shape_label(x)), 0.0));
                par::zip_inplace(&mut gx.data, &self.g_sum.data, |a, b| a + b)
            }
        }
        Ok(())
    }

    pub fn params_mut<'a>(&'a mut self, prefix: &str, out: &mut Vec<NamedParam<'a>>) {
        self.conv1.params_mut(&format!("{prefix}.conv1"), out);
        self.bn1.params_mut(&format!("{prefix}.bn1"), out);
        self.conv2.params_mut(&format!("{prefix}.conv2"), out);
        self.bn2.params_mut(&format!("{prefix}.bn2"), out);
        if let Some((c, b)) = self.down.as_mut() {
            c.params_mut(&format!("{prefix}.downsample.0"), out);
            b.params_mut(&format!("{prefix}.downsample.1"), out);
        }
    }
}
