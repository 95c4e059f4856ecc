//! Inference network: BN folded into conv weights and biases, ReLU and residual adds
//! fused into the GEMM epilogue, activations in a few reused ping-pong buffers.

use crate::kernels::conv::{self, ConvGeom, ConvSpec, Epilogue, Workspace};
use crate::kernels::direct_conv::{self, PackedWeights};
use crate::kernels::{pool, upconv, upsample};
use crate::layers::{BatchNorm2d, Conv2d, UpsampleMode};
use crate::net::DenseBodyNet;
use crate::tensor::Tensor;
use crate::NetError;
use std::sync::Mutex;

/// A conv with its BN folded in.
struct FConv {
    spec: ConvSpec,
    w: Vec<f32>,
    b: Vec<f32>,
    relu: bool,
    /// Phase weights when this is a nearest-x2 3x3 conv (`kernels::upconv`).
    wc: Option<Vec<f32>>,
    /// Panel-packed weights when the direct kernel runs this layer.
    direct: Option<PackedWeights>,
}

impl FConv {
    fn new(c: &Conv2d, bn: Option<&BatchNorm2d>, relu: bool) -> Self {
        let mut b = c
            .bias
            .as_ref()
            .map(|b| b.data.clone())
            .unwrap_or_else(|| vec![0.0; c.cout]);
        let fold = bn.map(|bn| bn.fold());
        if let Some((scale, shift)) = &fold {
            for o in 0..c.cout {
                b[o] = b[o] * scale[o] + shift[o];
            }
        }
        let upconv = conv::ConvGeom::new(1, 1, 1, c.spec()).is_some_and(|g| upconv::applies(&g));
        // The direct kernel applies the BN scale to the sums, so that weights stored
        // in f16 stay exact (`kernels::direct_conv`). An upsampling layer whose
        // weights stream from memory also keeps them for small maps (`run`).
        let kd = c.k * c.k * c.cin;
        let direct = (if upconv {
            direct_conv::applies(c.cin, c.cout, 1) && direct_conv::streams_weights(kd, c.cout)
        } else {
            direct_conv::applies(c.cin, c.cout, c.up)
        })
        .then(|| {
            let scale = fold.as_ref().map(|f| f.0.as_slice());
            PackedWeights::new(&c.weight.data, c.k, c.cin, c.cout, scale)
        })
        .flatten();
        let mut w = Vec::new();
        if direct.is_none() || upconv {
            w = c.weight.data.clone();
            if let Some((scale, _)) = &fold {
                for row in w.chunks_exact_mut(c.cout) {
                    row.iter_mut().zip(scale).for_each(|(v, s)| *v *= s);
                }
            }
        }
        let wc = upconv.then(|| {
            let mut wc = Vec::new();
            upconv::combine_weights(&w, c.cin, c.cout, &mut wc);
            // Only the phase weights are used from here on (`applies` is fixed per
            // geometry and process).
            w = Vec::new();
            wc
        });
        FConv {
            wc,
            direct,
            spec: c.spec(),
            w,
            b,
            relu,
        }
    }

    fn run(
        &self,
        x: &Tensor,
        out: &mut Tensor,
        residual: Option<&Tensor>,
        ws: &mut Workspace,
    ) -> Result<(), NetError> {
        let g = ConvGeom::new(x.n, x.h, x.w, self.spec)
            .filter(|_| x.c == self.spec.cin)
            .ok_or_else(|| {
                NetError::Shape(format!(
                    "inference conv cannot take a {}x{}x{} input",
                    x.h, x.w, x.c
                ))
            })?;
        out.resize(g.n, g.ho, g.wo, g.cout);
        let ep = Epilogue {
            bias: Some(&self.b),
            residual: residual.map(|r| r.data.as_slice()),
            relu: self.relu,
        };
        match (&self.wc, &self.direct) {
            // Maps of <= 4x4: the phase weights (16/9 as many as the 3x3 ones) are
            // read for 25 or fewer windows; upsampled, the direct kernel reads only
            // the 3x3 weights (f16 where exact) for 64 pixels.
            (Some(_), Some(p)) if g.up == 2 && g.h * g.w <= 16 => {
                let (h, w) = (2 * x.h, 2 * x.w);
                let mut up = std::mem::take(&mut ws.upsampled);
                up.resize(x.n * h * w * x.c, 0.0);
                upsample::nearest_forward(&x.data, x.n, x.h, x.w, x.c, 2, &mut up);
                let gu = ConvGeom { h, w, up: 1, ..g };
                direct_conv::forward(&gu, &up, p, &ep, &mut out.data, ws);
                ws.upsampled = up;
            }
            (Some(wc), _) if upconv::applies(&g) => {
                upconv::forward(&g, &x.data, wc, &ep, &mut out.data, ws)
            }
            (_, Some(p)) if g.up == 1 => {
                direct_conv::forward(&g, &x.data, p, &ep, &mut out.data, ws)
            }
            _ => conv::conv_forward(&g, &x.data, &self.w, &ep, &mut out.data, ws),
        }
        Ok(())
    }
}

struct FBlock {
    c1: FConv,
    c2: FConv,
    down: Option<FConv>,
}

struct Bufs {
    ws: Workspace,
    a: Tensor,
    b: Tensor,
    c: Tensor,
    d: Tensor,
}

/// A folded, inference-only DenseBody network. Safe to share between threads
/// (calls are serialised on its buffers).
pub struct InferNet {
    stem: FConv,
    blocks: Vec<FBlock>,
    decoder: Vec<FConv>,
    bilinear: bool,
    head: FConv,
    bufs: Mutex<Bufs>,
}

impl InferNet {
    pub fn from_net(net: &DenseBodyNet) -> Self {
        InferNet {
            stem: FConv::new(&net.stem, Some(&net.stem_bn), true),
            blocks: net
                .blocks
                .iter()
                .map(|b| FBlock {
                    c1: FConv::new(&b.conv1, Some(&b.bn1), true),
                    c2: FConv::new(&b.conv2, Some(&b.bn2), true),
                    down: b.down.as_ref().map(|(c, n)| FConv::new(c, Some(n), false)),
                })
                .collect(),
            decoder: net
                .decoder
                .iter()
                .map(|d| FConv::new(&d.conv, Some(&d.bn), true))
                .collect(),
            bilinear: net.cfg.upsample == UpsampleMode::Bilinear,
            head: FConv::new(&net.head, None, false),
            bufs: Mutex::new(Bufs {
                ws: Workspace::new(),
                a: Tensor::default(),
                b: Tensor::default(),
                c: Tensor::default(),
                d: Tensor::default(),
            }),
        }
    }

    /// Runs the network on an N x H x W x 3 batch.
    pub fn run(&self, x: &Tensor) -> Result<Tensor, NetError> {
        // The buffers are locked here, on the calling thread, before entering the
        // pool: a pool worker holding the lock could, while it waits inside a
        // layer's parallel split, steal another caller's pass and block on the same
        // lock forever (several `batch` workers share one network).
        let mut guard = self.bufs.lock().unwrap_or_else(|e| e.into_inner());
        let bufs = &mut *guard;
        // The whole pass on one pool worker: each layer then splits its work from
        // inside the pool instead of being handed in from outside and waited for
        // (about 20 hand-offs and wake-ups per pass).
        rayon::scope(|_| self.run_with(x, bufs))
    }

    fn run_with(&self, x: &Tensor, bufs: &mut Bufs) -> Result<Tensor, NetError> {
        let Bufs { ws, a, b, c, d } = bufs;
        self.stem.run(x, a, None, ws)?;
        let (ho, wo) = match (pool::pool_out(a.h, 3, 2, 1), pool::pool_out(a.w, 3, 2, 1)) {
            (Some(h), Some(w)) => (h, w),
            _ => {
                return Err(NetError::Shape(
                    "input too small for the stem pooling".into(),
                ))
            }
        };
        b.resize(a.n, ho, wo, a.c);
        let t =
            crate::profile::scope(|| (format!("pool fwd {}", crate::layers::shape_label(a)), 0.0));
        let window = pool::Window {
            k: 3,
            stride: 2,
            pad: 1,
        };
        pool::maxpool_forward(&a.data, a.dims(), window, &mut b.data, None);
        drop(t);
        // Invariant: the current activation is in `b`.
        for blk in &self.blocks {
            blk.c1.run(b, c, None, ws)?;
            match &blk.down {
                Some(dn) => {
                    dn.run(b, d, None, ws)?;
                    blk.c2.run(c, a, Some(d), ws)?;
                }
                None => blk.c2.run(c, a, Some(b), ws)?,
            }
            std::mem::swap(a, b);
        }
        for dc in &self.decoder {
            if self.bilinear {
                c.resize(b.n, b.h * 2, b.w * 2, b.c);
                upsample::bilinear_forward(&b.data, b.dims(), (b.h * 2, b.w * 2), &mut c.data);
                dc.run(c, a, None, ws)?;
            } else {
                dc.run(b, a, None, ws)?;
            }
            std::mem::swap(a, b);
        }
        let mut out = Tensor::default();
        self.head.run(b, &mut out, None, ws)?;
        Ok(out)
    }
}
