"""The densebody network in PyTorch: the one Python definition of it.

Mirrors crates/densebody-net (net.rs, layers/): a ResNet-18 encoder in torchvision's
layout without avgpool / fc, 5 decoder stages [nearest x2, conv3x3 (no bias), BN,
ReLU] with 256, 128, 64, 32, 16 channels, and a conv3x3 -> 3 head with bias. Input
N x 3 x R x R (RGB / 255), output N x 3 x R x R (a UV position map, docs/uvmap.md);
R a multiple of 32. BatchNorm uses PyTorch's defaults (eps 1e-5, momentum 0.1), as
the Rust layers do.

State-dict names are those of densebody's safetensors weights
(`encoder.layer1.0.conv1.weight`, `decoder.1.weight`, `decoder.20.bias`, ...), so
`DenseBody().load_state_dict(...)` reads assets/weights/densebody_default.safetensors
(f16 tensors cast to f32) with strict=True.

Imported by tools/bench/torch_reference.py (benchmarks) and
tools/train/gpu/torch_train.py (GPU training). Needs torch only.
"""
import json

import torch
import torch.nn as nn
import torch.nn.functional as F

# Checkpoint metadata `architecture` (densebody_net::net::ARCHITECTURE).
ARCHITECTURE = "densebody-resnet18-dec5"
# Encoder stages (channels, stride) and decoder widths (densebody_net::net::DECODER_CHANNELS).
ENCODER_STAGES = [(64, 1), (128, 2), (256, 2), (512, 2)]
DECODER_CHANNELS = [256, 128, 64, 32, 16]


class Block(nn.Module):
    """ResNet basic block, torchvision names (conv1, bn1, conv2, bn2, downsample)."""

    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.downsample is None else self.downsample(x)))


class Encoder(nn.Module):
    """ResNet-18 trunk: conv7x7/2 + BN + ReLU + max-pool 3x3/2, layer1..layer4."""

    def __init__(self, in_channels=3):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        cin = 64
        for i, (c, s) in enumerate(ENCODER_STAGES):
            setattr(self, f"layer{i + 1}", nn.Sequential(Block(cin, c, s), Block(c, c, 1)))
            cin = c

    def forward(self, x):
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


class DenseBody(nn.Module):
    """encoder.* + decoder.{4s+1 conv, 4s+2 bn} for 5 stages + decoder.20 head.

    `upsample="bilinear"` is the Rust option `UpsampleMode::Bilinear`
    (align_corners=False); the shipped weights use "nearest". `in_channels` is the
    Rust `InputKind::channels()` (metadata `input_kind`): 3 for `rgb`, 21 for
    `rgb+pose`, 18 for `pose`.
    """

    def __init__(self, upsample="nearest", in_channels=3):
        super().__init__()
        self.encoder = Encoder(in_channels)
        layers, cin = [], 512
        for c in DECODER_CHANNELS:
            up = (nn.Upsample(scale_factor=2, mode="nearest") if upsample == "nearest"
                  else nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False))
            layers += [up, nn.Conv2d(cin, c, 3, 1, 1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
            cin = c
        layers.append(nn.Conv2d(cin, 3, 3, 1, 1, bias=True))
        self.decoder = nn.Sequential(*layers)

    def forward(self, x):
        return self.decoder(self.encoder(x))


def num_params(net):
    """Trainable values (densebody_net::DenseBodyNet::num_params): 12,749,267."""
    return sum(p.numel() for p in net.parameters() if p.requires_grad)


def conv_macs(net, res, batch=1):
    """Multiply-adds of every convolution for one res x res image, counted as PyTorch
    computes them (decoder convs on the upsampled image), as
    densebody_net::DenseBodyNet::forward_macs: 3.907 G at 256^2."""
    total = [0]

    def hook(m, _inp, out):
        total[0] += out.numel() // out.shape[0] * (m.in_channels // m.groups) * m.kernel_size[0] * m.kernel_size[1]

    hooks = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, nn.Conv2d)]
    was_training = net.training
    net.eval()
    try:
        with torch.inference_mode():
            net(torch.zeros(batch, net.encoder.conv1.in_channels, res, res))
    finally:
        for h in hooks:
            h.remove()
        net.train(was_training)
    return total[0]


_DTYPES = {"F32": torch.float32, "F16": torch.float16, "BF16": torch.bfloat16,
           "F64": torch.float64, "I64": torch.int64, "I32": torch.int32, "U8": torch.uint8}


def read_safetensors(path):
    """(tensors, metadata) of a safetensors file, without the safetensors package."""
    with open(path, "rb") as f:
        n = int.from_bytes(f.read(8), "little")
        header = json.loads(f.read(n))
        data = f.read()
    meta = header.pop("__metadata__", {}) or {}
    out = {}
    for name, t in header.items():
        start, end = t["data_offsets"]
        raw = bytearray(data[start:end])
        dt = _DTYPES[t["dtype"]]
        out[name] = (torch.frombuffer(raw, dtype=dt) if raw else torch.empty(0, dtype=dt)).reshape(t["shape"])
    return out, meta


def _load_state(net, state, meta, path):
    if meta.get("architecture", ARCHITECTURE) != ARCHITECTURE:
        raise SystemExit(f"{path}: architecture {meta.get('architecture')!r}, expected {ARCHITECTURE}")
    net.load_state_dict({k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}, strict=True)


def load_weights(net, path):
    """Loads densebody weights (any float dtype) into `net`, strict; returns the metadata."""
    state, meta = read_safetensors(path)
    _load_state(net, state, meta, path)
    return meta


def open_weights(path):
    """(network, metadata) of a weights file, the network built for it: its first conv's
    input channels (3 `rgb`, 21 `rgb+pose`, 18 `pose`) and its `upsample`."""
    state, meta = read_safetensors(path)
    stem = state.get("encoder.conv1.weight")
    if stem is None or stem.dim() != 4:
        raise SystemExit(f"{path}: no 4-D encoder.conv1.weight")
    net = DenseBody(upsample=meta.get("upsample", "nearest"), in_channels=stem.shape[1])
    _load_state(net, state, meta, path)
    return net, meta
