//! The DenseBody network on the fast path: ResNet-18 encoder (torchvision layout, no
//! avgpool/fc) + 5 decoder stages [nearest x2, conv3x3, BN, ReLU] (256..16 channels)
//! + conv3x3 -> 3 with bias. Input N x R x R x 3 (NHWC), output N x R x R x 3.

use crate::infer::InferNet;
use crate::input::InputKind;
use crate::kernels::conv::Workspace;
use crate::layers::{
    BasicBlock, BatchNorm2d, Conv2d, ConvSpec, MaxPool2d, NamedParam, Param, Upsample, UpsampleMode,
};
use crate::tensor::Tensor;
use crate::NetError;
use rand::SeedableRng;
use std::sync::OnceLock;

/// Architecture options.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NetConfig {
    /// Nominal input (= output) resolution, recorded in checkpoints. Any square or
    /// non-square input whose sides are multiples of 32 runs.
    pub resolution: usize,
    /// Decoder upsampling (the reference uses nearest).
    pub upsample: UpsampleMode,
    /// What the network sees (the first conv's input channels).
    pub input: InputKind,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            resolution: 256,
            upsample: UpsampleMode::Nearest,
            input: InputKind::Rgb,
        }
    }
}

/// Architecture name stored in checkpoint metadata.
pub const ARCHITECTURE: &str = "densebody-resnet18-dec5";

/// Decoder channel widths.
pub const DECODER_CHANNELS: [usize; 5] = [256, 128, 64, 32, 16];

/// One decoder stage: upsample x2, conv3x3 (no bias), BN, ReLU. With nearest
/// upsampling the upsample is fused into the conv (`conv.up == 2`).
#[derive(Clone, Debug)]
pub struct DecStage {
    pub up: Option<Upsample>,
    pub conv: Conv2d,
    pub bn: BatchNorm2d,
}

/// A module of the network, for (de)serialisation.
pub enum Module<C, B> {
    Conv(C),
    Bn(B),
}

/// The trainable network. See the crate docs for the training API.
pub struct DenseBodyNet {
    pub cfg: NetConfig,
    pub stem: Conv2d,
    pub stem_bn: BatchNorm2d,
    pub pool: MaxPool2d,
    /// layer1.0, layer1.1, ..., layer4.1.
    pub blocks: Vec<BasicBlock>,
    pub decoder: Vec<DecStage>,
    pub head: Conv2d,
    ws: Workspace,
    input: Tensor,
    g1: Tensor,
    g2: Tensor,
    g3: Tensor,
    trained_forward: bool,
    folded: OnceLock<InferNet>,
}

impl DenseBodyNet {
    /// A freshly initialised network (deterministic for a given seed).
    pub fn new(cfg: NetConfig, seed: u64) -> Result<Self, NetError> {
        if cfg.resolution == 0 || !cfg.resolution.is_multiple_of(32) {
            return Err(NetError::Config(format!(
                "resolution {} is not a positive multiple of 32",
                cfg.resolution
            )));
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let stem = Conv2d::new(
            ConvSpec {
                cin: cfg.input.channels(),
                cout: 64,
                k: 7,
                stride: 2,
                pad: 3,
                up: 1,
            },
            false,
            &mut rng,
        );
        let mut blocks = Vec::new();
        let mut cin = 64;
        for (c, s) in [(64, 1), (128, 2), (256, 2), (512, 2)] {
            blocks.push(BasicBlock::new(cin, c, s, &mut rng));
            blocks.push(BasicBlock::new(c, c, 1, &mut rng));
            cin = c;
        }
        let mut decoder = Vec::new();
        for c in DECODER_CHANNELS {
            let (up, fused) = match cfg.upsample {
                UpsampleMode::Nearest => (None, 2),
                UpsampleMode::Bilinear => (Some(Upsample::new(UpsampleMode::Bilinear, 2)), 1),
            };
            decoder.push(DecStage {
                up,
                conv: Conv2d::new(
                    ConvSpec {
                        cin,
                        cout: c,
                        k: 3,
                        stride: 1,
                        pad: 1,
                        up: fused,
                    },
                    false,
                    &mut rng,
                ),
                bn: BatchNorm2d::new(c, true),
            });
            cin = c;
        }
        let head = Conv2d::new(
            ConvSpec {
                cin,
                cout: 3,
                k: 3,
                stride: 1,
                pad: 1,
                up: 1,
            },
            true,
            &mut rng,
        );
        Ok(DenseBodyNet {
            cfg,
            stem,
            stem_bn: BatchNorm2d::new(64, true),
            pool: MaxPool2d::new(3, 2, 1),
            blocks,
            decoder,
            head,
            ws: Workspace::new(),
            input: Tensor::default(),
            g1: Tensor::default(),
            g2: Tensor::default(),
            g3: Tensor::default(),
            trained_forward: false,
            folded: OnceLock::new(),
        })
    }

    /// Changes what the network sees, keeping every learned weight: the first conv's
    /// RGB channels stay where both kinds use RGB, the evidence channels where both
    /// use the evidence, and new channels start at zero, so a widened network computes
    /// exactly what the old one did until training teaches it the new inputs.
    pub fn set_input(&mut self, kind: InputKind) {
        let old = self.cfg.input;
        if old == kind {
            return;
        }
        let (cin_old, cin_new, cout) = (old.channels(), kind.channels(), self.stem.cout);
        // For each new channel, the old channel it takes over (if any).
        let source = |c: usize| -> Option<usize> {
            let rgb = |k: InputKind| if k.uses_rgb() { 3 } else { 0 };
            if c < rgb(kind) {
                (old.uses_rgb()).then_some(c)
            } else {
                (old.uses_pose()).then(|| c - rgb(kind) + rgb(old))
            }
        };
        let taps = self.stem.k * self.stem.k;
        let mut w = vec![0.0f32; taps * cin_new * cout];
        for t in 0..taps {
            for c in 0..cin_new {
                if let Some(o) = source(c) {
                    let dst = (t * cin_new + c) * cout;
                    let src = (t * cin_old + o) * cout;
                    w[dst..dst + cout].copy_from_slice(&self.stem.weight.data[src..src + cout]);
                }
            }
        }
        self.stem.cin = cin_new;
        self.stem.weight = Param::new(w);
        self.cfg.input = kind;
        self.folded = OnceLock::new();
        self.trained_forward = false;
    }

    fn check_input(&self, x: &Tensor) -> Result<(), NetError> {
        let c = self.cfg.input.channels();
        if x.c != c
            || x.n == 0
            || x.h == 0
            || x.w == 0
            || !x.h.is_multiple_of(32)
            || !x.w.is_multiple_of(32)
        {
            return Err(NetError::Shape(format!(
                "network input ({}) must be N x H x W x {c} with H, W multiples of 32, got {}x{}x{}x{}",
                self.cfg.input.name(), x.n, x.h, x.w, x.c
            )));
        }
        Ok(())
    }

    /// Training-mode forward (batch-statistics BN, running stats updated). Keeps
    /// what `backward` needs. Returns the output, N x H x W x 3.
    pub fn forward_train(&mut self, x: &Tensor) -> Result<&Tensor, NetError> {
        self.check_input(x)?;
        self.folded = OnceLock::new();
        self.trained_forward = false;
        self.input.resize(x.n, x.h, x.w, x.c);
        self.input.data.copy_from_slice(&x.data);
        let ws = &mut self.ws;
        self.stem.forward(&self.input, ws)?;
        self.stem_bn.forward_train(&self.stem.out)?;
        self.pool.forward(&self.stem_bn.out)?;
        for i in 0..self.blocks.len() {
            let (prev, rest) = self.blocks.split_at_mut(i);
            let x = prev.last().map(|b| &b.out).unwrap_or(&self.pool.out);
            rest[0].forward_train(x, ws)?;
        }
        for i in 0..self.decoder.len() {
            let (prev, rest) = self.decoder.split_at_mut(i);
            let x = prev
                .last()
                .map(|d| &d.bn.out)
                .unwrap_or(&self.blocks[self.blocks.len() - 1].out);
            let st = &mut rest[0];
            match st.up.as_mut() {
                Some(up) => {
                    up.forward(x)?;
                    st.conv.forward(&up.out, ws)?;
                }
                None => st.conv.forward(x, ws)?,
            }
            st.bn.forward_train(&st.conv.out)?;
        }
        let last = &self.decoder[self.decoder.len() - 1].bn.out;
        self.head.forward(last, ws)?;
        self.trained_forward = true;
        Ok(&self.head.out)
    }

    /// Backward of the last `forward_train`: accumulates parameter gradients (call
    /// `zero_grad` between steps). No gradient is computed for the input image.
    pub fn backward(&mut self, grad_out: &Tensor) -> Result<(), NetError> {
        if !self.trained_forward {
            return Err(NetError::State(
                "backward called without a preceding forward_train".into(),
            ));
        }
        if grad_out.shape() != self.head.out.shape() {
            return Err(NetError::Shape(format!(
                "output gradient is {:?}, the output is {:?}",
                grad_out.shape(),
                self.head.out.shape()
            )));
        }
        self.folded = OnceLock::new();
        let ws = &mut self.ws;
        let (g1, g2, g3) = (&mut self.g1, &mut self.g2, &mut self.g3);
        let nd = self.decoder.len();
        self.head
            .backward(&self.decoder[nd - 1].bn.out, grad_out, Some(g1), ws)?;
        for i in (0..nd).rev() {
            let (prev, rest) = self.decoder.split_at_mut(i);
            let x = prev
                .last()
                .map(|d| &d.bn.out)
                .unwrap_or(&self.blocks[self.blocks.len() - 1].out);
            let st = &mut rest[0];
            st.bn.backward(&st.conv.out, g1, g2)?;
            match st.up.as_mut() {
                Some(up) => {
                    st.conv.backward(&up.out, g2, Some(g3), ws)?;
                    up.backward(x, g3, g1)?;
                }
                None => st.conv.backward(x, g2, Some(g1), ws)?,
            }
        }
        for i in (0..self.blocks.len()).rev() {
            let (prev, rest) = self.blocks.split_at_mut(i);
            let x = prev.last().map(|b| &b.out).unwrap_or(&self.pool.out);
            rest[0].backward(x, g1, g2, ws)?;
            std::mem::swap(g1, g2);
        }
        self.pool.backward(&self.stem_bn.out, g1, g2)?;
        self.stem_bn.backward(&self.stem.out, g2, g1)?;
        self.stem.backward(&self.input, g1, None, ws)?;
        Ok(())
    }

    /// All modules with their PyTorch state-dict prefixes, in state-dict order.
    pub fn modules(&self) -> Vec<(String, Module<&Conv2d, &BatchNorm2d>)> {
        let mut v = vec![
            ("encoder.conv1".to_string(), Module::Conv(&self.stem)),
            ("encoder.bn1".to_string(), Module::Bn(&self.stem_bn)),
        ];
        for (i, b) in self.blocks.iter().enumerate() {
            let p = format!("encoder.layer{}.{}", i / 2 + 1, i % 2);
            v.push((format!("{p}.conv1"), Module::Conv(&b.conv1)));
            v.push((format!("{p}.bn1"), Module::Bn(&b.bn1)));
            v.push((format!("{p}.conv2"), Module::Conv(&b.conv2)));
            v.push((format!("{p}.bn2"), Module::Bn(&b.bn2)));
            if let Some((c, n)) = &b.down {
                v.push((format!("{p}.downsample.0"), Module::Conv(c)));
                v.push((format!("{p}.downsample.1"), Module::Bn(n)));
            }
        }
        for (s, d) in self.decoder.iter().enumerate() {
            v.push((format!("decoder.{}", 4 * s + 1), Module::Conv(&d.conv)));
            v.push((format!("decoder.{}", 4 * s + 2), Module::Bn(&d.bn)));
        }
        v.push((
            format!("decoder.{}", 4 * self.decoder.len()),
            Module::Conv(&self.head),
        ));
        v
    }

    /// Mutable twin of [`Self::modules`] (same names and order).
    pub fn modules_mut(&mut self) -> Vec<(String, Module<&mut Conv2d, &mut BatchNorm2d>)> {
        self.folded = OnceLock::new();
        let mut v = vec![
            ("encoder.conv1".to_string(), Module::Conv(&mut self.stem)),
            ("encoder.bn1".to_string(), Module::Bn(&mut self.stem_bn)),
        ];
        for (i, b) in self.blocks.iter_mut().enumerate() {
            let p = format!("encoder.layer{}.{}", i / 2 + 1, i % 2);
            v.push((format!("{p}.conv1"), Module::Conv(&mut b.conv1)));
            v.push((format!("{p}.bn1"), Module::Bn(&mut b.bn1)));
            v.push((format!("{p}.conv2"), Module::Conv(&mut b.conv2)));
            v.push((format!("{p}.bn2"), Module::Bn(&mut b.bn2)));
            if let Some((c, n)) = &mut b.down {
                v.push((format!("{p}.downsample.0"), Module::Conv(c)));
                v.push((format!("{p}.downsample.1"), Module::Bn(n)));
            }
        }
        let nd = self.decoder.len();
        for (s, d) in self.decoder.iter_mut().enumerate() {
            v.push((format!("decoder.{}", 4 * s + 1), Module::Conv(&mut d.conv)));
            v.push((format!("decoder.{}", 4 * s + 2), Module::Bn(&mut d.bn)));
        }
        v.push((format!("decoder.{}", 4 * nd), Module::Conv(&mut self.head)));
        v
    }

    /// Every trainable parameter with its gradient, named as in PyTorch's
    /// state dict. Conv weights are stored HWIO here (see `Conv2d`).
    pub fn params_and_grads(&mut self) -> Vec<NamedParam<'_>> {
        let mut out = Vec::new();
        for (name, m) in self.modules_mut() {
            match m {
                Module::Conv(c) => c.params_mut(&name, &mut out),
                Module::Bn(b) => b.params_mut(&name, &mut out),
            }
        }
        out
    }

    /// Clears all accumulated gradients.
    pub fn zero_grad(&mut self) {
        for (_, p) in self.params_and_grads() {
            p.zero_grad();
        }
    }

    /// Number of trainable values.
    pub fn num_params(&mut self) -> usize {
        self.params_and_grads()
            .iter()
            .map(|(_, p)| p.data.len())
            .sum()
    }

    /// Forward multiply-adds for one H x W image.
    pub fn forward_macs(&self, h: usize, w: usize) -> u64 {
        self.conv_macs(h, w).iter().sum()
    }

    /// Multiply-adds of one training step per image: forward, weight gradient and
    /// input gradient of every conv except the stem's input gradient.
    pub fn train_macs(&self, h: usize, w: usize) -> u64 {
        let m = self.conv_macs(h, w);
        3 * m.iter().sum::<u64>() - m[0]
    }

    fn conv_macs(&self, h: usize, w: usize) -> Vec<u64> {
        // Walk the shapes without running anything.
        let mut out = Vec::new();
        let mut shape = (h, w);
        let mut step = |c: &Conv2d, s: (usize, usize)| -> (usize, usize) {
            match crate::kernels::conv::ConvGeom::new(1, s.0, s.1, c.spec()) {
                Some(g) => {
                    out.push(g.macs());
                    (g.ho, g.wo)
                }
                None => (0, 0),
            }
        };
        shape = step(&self.stem, shape);
        shape = self.pool.out_size(shape.0, shape.1).unwrap_or((0, 0));
        for b in &self.blocks {
            let s1 = step(&b.conv1, shape);
            if let Some((d, _)) = &b.down {
                step(d, shape);
            }
            shape = step(&b.conv2, s1);
        }
        for d in &self.decoder {
            let s = if d.up.is_some() {
                (shape.0 * 2, shape.1 * 2)
            } else {
                shape
            };
            shape = step(&d.conv, s);
        }
        step(&self.head, shape);
        out
    }

    /// Inference (running-statistics BN folded into the convs, ReLU fused). The
    /// folded network is built on first use and rebuilt after any change.
    pub fn infer(&self, x: &Tensor) -> Result<Tensor, NetError> {
        self.check_input(x)?;
        self.folded.get_or_init(|| InferNet::from_net(self)).run(x)
    }

    /// A standalone folded copy for inference-only use (drop the trainable net to
    /// halve the memory).
    pub fn to_inference(&self) -> InferNet {
        InferNet::from_net(self)
    }
}
